//! The per-pair force kernel and the per-particle gather + integration kernel.
//!
//! Both are monomorphised on the scene's effects (`RODS`, `FRICTION`, `ROTATION`,
//! `DAMPING`), so that a frictionless sphere scene compiles to a loop with no segment
//! geometry, no springs and no torques.

use glam::{DQuat, DVec3};

use chute_model::contact::contact_force;
use chute_model::geometry::{
    closest_core_points, contact_at_closest_points, segment_sphere_contact, sphere_contact,
    surfaces_overlap, wall_contact, ContactGeometry, MinimumImage,
};
use chute_model::lanes::{F64x4, LaneMask, Quat, Real, LANES, V3};
use chute_model::rotation::{free_top, free_tops, top_angular_velocity, Rotor};
use chute_model::scene::{BaseSphere, ContactLaw};

use crate::neighbours::NeighbourList;

/// What of a flowing particle changes every step and what the pair pass reads of it: its
/// centre, velocity and angular velocity, 72 bytes, so that loading a partner touches one
/// or two cache lines. The rest of its state is in [`Spin`] and in the engine's end-of-call
/// forces, read only where an effect needs it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Body {
    /// Centre of mass.
    pub x: DVec3,
    /// Velocity.
    pub v: DVec3,
    /// World angular velocity ω.
    pub w: DVec3,
}

/// Orientation of a flowing particle. Only a rod's changes during a step (its L is kicked
/// by the torque, q and u turn in the drift); a sphere's q stays as loaded (it has no
/// effect on a sphere's motion) and its ω is integrated in [`Body`] instead of L.
#[derive(Debug, Clone, Copy, Default)]
pub struct Spin {
    /// Orientation.
    pub q: DQuat,
    /// Rods: world angular momentum L (spheres: unused, zero).
    pub l: DVec3,
    /// Axis u = q x̂.
    pub u: DVec3,
}

/// Force (without gravity) and torque on a particle that a half kick applies.
#[derive(Debug, Clone, Copy, Default)]
pub struct Load {
    /// Force.
    pub f: DVec3,
    /// Torque.
    pub tau: DVec3,
}

/// Fixed properties of one flowing particle.
#[derive(Debug, Clone, Copy)]
pub struct Props {
    /// Sphero-radius r.
    pub radius: f64,
    /// Half core length L_c/2.
    pub half_core: f64,
    /// Mass.
    pub mass: f64,
    /// 1/m (the kicks multiply instead of dividing).
    pub inv_mass: f64,
    /// Inverse inertia about the axis (body x), 1/I_∥.
    pub inv_inertia_par: f64,
    /// Inverse inertia about a body axis perpendicular to the rod, 1/I_⊥.
    pub inv_inertia_perp: f64,
}

/// The properties of the particles: one [`Props`] per species and the species of each
/// slot, so that a partner's properties cost a 2-byte load instead of a cache line.
#[derive(Clone, Copy)]
pub struct Kinds<'a> {
    /// Properties of each species.
    pub props: &'a [Props],
    /// Species of each slot (of a chunk, for the kick–drift pass).
    pub of: &'a [u16],
}

impl<'a> Kinds<'a> {
    /// The properties of slot `i` (without reading its species where there is only one:
    /// the lookup was a tenth of the rods' pair pass).
    #[inline(always)]
    pub fn props(&self, i: usize) -> &'a Props {
        if let [only] = self.props {
            only
        } else {
            &self.props[self.of[i] as usize]
        }
    }
}

impl Props {
    /// Rods integrate angular momentum with the full tensor; spheres integrate ω.
    #[inline]
    pub fn is_rod(&self) -> bool {
        self.half_core > 0.0
    }
}

impl Kinds<'_> {
    /// A copy of the properties of slot `i` in a scene with rods (`RODS`) or without one:
    /// there every half core is zero, and saying so as a constant lets the compiler drop
    /// the rod branches of the wall contacts, kicks and drift from the sphere kernels.
    #[inline(always)]
    fn props_in<const RODS: bool>(&self, i: usize) -> Props {
        let p = *self.props(i);
        if RODS {
            p
        } else {
            Props {
                half_core: 0.0,
                ..p
            }
        }
    }
}

/// Largest overlap ratio δ / min(r_i, r_j) of a set of contacts, with its particle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaxOverlap {
    /// δ / min(r_i, r_j).
    pub ratio: f64,
    /// Flowing particle of that contact.
    pub particle: u32,
    /// Partner code of that contact.
    pub partner: u32,
}

impl MaxOverlap {
    /// No contact.
    pub const NONE: MaxOverlap = MaxOverlap {
        ratio: 0.0,
        particle: 0,
        partner: 0,
    };
    /// The larger of two (ties: the smaller particle index, for determinism).
    pub fn max(self, other: MaxOverlap) -> MaxOverlap {
        if other.ratio > self.ratio || (other.ratio == self.ratio && other.particle < self.particle)
        {
            other
        } else {
            self
        }
    }
    /// Offers the overlap `overlap` of a contact whose smaller radius is `radius`: the
    /// ratio δ/r is divided out only when it can exceed the current largest (δ above
    /// ratio·r less a margin of 1e-12 relative, far above the rounding of that product),
    /// so the result is that of dividing for every contact, without a division per pair.
    #[inline]
    fn offer(&mut self, overlap: f64, radius: f64, particle: u32, partner: u32) {
        if overlap < self.ratio * radius * (1.0 - 1e-12) {
            return;
        }
        let ratio = overlap / radius;
        if ratio > self.ratio {
            *self = MaxOverlap {
                ratio,
                particle,
                partner,
            };
        }
    }
}

/// Whether the CPU has AVX2: the kernels then run compiled for it (VEX encoding, wider
/// registers), which changes no result: Rust never contracts a·b + c into a fused
/// multiply-add, so every operation rounds as in the portable build.
#[cfg(target_arch = "x86_64")]
#[inline]
fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// What the force kernels read.
pub struct Context<'a> {
    /// Bodies at the new positions, half-step velocities.
    pub bodies: &'a [Body],
    /// Their orientations (read for the rods' axes).
    pub spins: &'a [Spin],
    /// Particle properties.
    pub kinds: Kinds<'a>,
    /// Contact law (held by value, so that its constants can stay in registers across
    /// the pair loop).
    pub law: ContactLaw,
    /// Reduced mass m_a m_b / (m_a + m_b) of each pair of species, row-major.
    pub reduced_masses: &'a [f64],
    /// Base spheres.
    pub base: &'a [BaseSphere],
    /// Neighbour lists.
    pub list: &'a NeighbourList,
    /// Box size.
    pub box_size: DVec3,
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// The minimum-image convention of that box.
    pub image: MinimumImage,
    /// Time over which springs stretch in a step (Δt); `None` for the evaluation that
    /// starts a run, which reads the springs of the state without changing them.
    pub spring_dt: Option<f64>,
}

/// The spring a contact updates: the stored one during a step; at the start of a run a
/// copy (`start_copy`), so that loading a state leaves its springs exactly as they were.
#[inline]
fn spring_slot<'s, const FRICTION: bool>(
    springs: &'s mut [DVec3],
    k: usize,
    start_copy: &'s mut DVec3,
    stretch: bool,
) -> Option<&'s mut DVec3> {
    if !FRICTION {
        None
    } else if stretch {
        Some(&mut springs[k])
    } else {
        *start_copy = springs[k];
        Some(start_copy)
    }
}

/// Marks pair k (partner-side slot `slot`) as not in contact: zero force, torques and
/// spring, and its touch flag false. Keeps the invariant "zero force ⇒ zero torques" (a
/// touching pair's torques are lever arms × its force), so the gather sums every listed
/// pair without a test; reads and writes the pair's entries only where its touch flag says
/// one may not be zero, so that a listed pair that has not touched since it was cleared
/// costs a 1-byte read (most listed pairs of a flow).
#[inline(always)]
fn clear_pair<const FRICTION: bool, const ROTATION: bool>(
    own: &mut OwnSide,
    partner: &PartnerSide,
    springs: &mut [DVec3],
    (k, slot): (usize, usize),
) {
    if !own.touch[k] {
        return;
    }
    own.touch[k] = false;
    if own.forces[k] != DVec3::ZERO {
        own.forces[k] = DVec3::ZERO;
        if ROTATION {
            own.torques[k] = DVec3::ZERO;
        }
        partner.set::<ROTATION>(slot, DVec3::ZERO, DVec3::ZERO);
    }
    if FRICTION && springs[k] != DVec3::ZERO {
        springs[k] = DVec3::ZERO;
    }
}

/// A pair task's share of the results for the first particle i of each pair: the force on
/// i and its torque, in pair order.
pub struct OwnSide<'a> {
    /// Force on i.
    pub forces: &'a mut [DVec3],
    /// Torque on i (empty without rotation).
    pub torques: &'a mut [DVec3],
    /// Per pair: false only where its force, torques (both sides) and spring are all zero.
    pub touch: &'a mut [bool],
}

/// The results for the second particle j of each pair (the force on j, −F, and its
/// torque), stored in j's order (slot `partner_slot[k]` of the list) so that the gather
/// reads them in sequence instead of hunting them through the pair list. The pair tasks
/// share it; each slot has one writer (see [`PartnerSide::set`]).
pub struct PartnerSide<'a> {
    forces: *mut DVec3,
    torques: *mut DVec3,
    len: usize,
    rotation: bool,
    _borrow: std::marker::PhantomData<&'a mut [DVec3]>,
}

// SAFETY: the tasks that share it write disjoint slots (see `set`), nothing reads it
// while they run, and it borrows its arrays mutably for its whole life.
unsafe impl Sync for PartnerSide<'_> {}
unsafe impl Send for PartnerSide<'_> {}

impl<'a> PartnerSide<'a> {
    /// The partner side over `forces` and `torques` (empty without rotation, else as long).
    pub fn new(forces: &'a mut [DVec3], torques: &'a mut [DVec3]) -> PartnerSide<'a> {
        let rotation = !torques.is_empty();
        assert!(!rotation || torques.len() == forces.len());
        PartnerSide {
            forces: forces.as_mut_ptr(),
            torques: torques.as_mut_ptr(),
            len: forces.len(),
            rotation,
            _borrow: std::marker::PhantomData,
        }
    }

    /// Stores the force and torque of slot `slot`. Each pair's slot is its own
    /// (`partner_slot` is a permutation of the pairs, [`crate::neighbours`]), and each
    /// pair is computed by one task, so no two writes to one slot ever race.
    #[inline(always)]
    fn set<const ROTATION: bool>(&self, slot: usize, force: DVec3, torque: DVec3) {
        assert!(slot < self.len);
        // SAFETY: in bounds (just checked); one writer per slot and no reader during the
        // pair pass (above), so this is the only access to the entry.
        unsafe {
            *self.forces.add(slot) = force;
            if ROTATION && self.rotation {
                *self.torques.add(slot) = torque;
            }
        }
    }
}

/// The closest core points of a block of up to [`LANES`] listed pairs of rods (lane l:
/// pair l; lanes past the block repeat its last pair), and which of them touch: the part
/// of the pair geometry every listed pair needs, four pairs to a vector
/// (`chute_model::lanes`), handed back lane by lane (only the lanes that touch are read).
/// Rods whose bounding spheres do not overlap count as apart, as before their segment
/// geometry.
struct Screened {
    /// d0 = x_i − x_j at minimum image.
    d0: [DVec3; LANES],
    /// d = p_i − p_j of the closest core points.
    d: [DVec3; LANES],
    /// p_j − x_j.
    point_j: [DVec3; LANES],
    /// |d|².
    dist2: [f64; LANES],
    /// Where the two surfaces overlap.
    touching: [bool; LANES],
}

#[inline(always)]
fn screen_rod_pairs(ctx: &Context, block: &[[u32; 2]]) -> Screened {
    let last = block.len() - 1;
    // Filled in loops: `array::map` with a closure was left out of line, and so without
    // AVX2 (1 % of the rods' run).
    let mut ids = [[0; 2]; LANES];
    let mut kinds = [[&ctx.kinds.props[0]; 2]; LANES];
    for l in 0..LANES {
        let [i, j] = block[l.min(last)];
        ids[l] = [i as usize, j as usize];
        kinds[l] = [ctx.kinds.props(ids[l][0]), ctx.kinds.props(ids[l][1])];
    }
    let props = |side: usize, field: fn(&Props) -> f64| F64x4::from_fn(|l| field(kinds[l][side]));
    let centre = |side: usize| V3::from_fn(|l| ctx.bodies[ids[l][side]].x);
    let d0 = ctx.image.of_lanes(centre(0) - centre(1));
    let (r_i, r_j) = (props(0, |p| p.radius), props(1, |p| p.radius));
    let apart = || Screened {
        d0: [DVec3::ZERO; LANES],
        d: [DVec3::ZERO; LANES],
        point_j: [DVec3::ZERO; LANES],
        dist2: [0.0; LANES],
        touching: [false; LANES],
    };
    let (h_i, h_j) = (props(0, |p| p.half_core), props(1, |p| p.half_core));
    let reach = h_i + r_i + h_j + r_j;
    let near = !d0.length_squared().ge(reach * reach);
    if !near.any() {
        return apart();
    }
    let axis = |side: usize| V3::from_fn(|l| ctx.spins[ids[l][side]].u);
    let (d, point_j) = closest_core_points(d0, axis(0), h_i, axis(1), h_j);
    let dist2 = d.length_squared();
    let touching = near & surfaces_overlap(dist2, r_i, r_j);
    if !touching.any() {
        return apart();
    }
    Screened {
        d0: d0.to_array(),
        d: d.to_array(),
        point_j: point_j.to_array(),
        dist2: dist2.to_array(),
        touching: touching.to_array(),
    }
}

/// The force on `a` of one contact of geometry `g`: the relative velocity of the two
/// surfaces at the contact point (the partner's is zero when it is fixed: a base sphere or
/// the wall), the contact's spring slot `k` of `springs`, and the contact law
/// (model.md §3) for the reduced mass `reduced_mass`. Pairs, base spheres and the wall
/// all come through here.
#[inline(always)]
fn contact_force_on<const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
    ctx: &Context,
    a: &Body,
    partner: Option<&Body>,
    g: &ContactGeometry,
    reduced_mass: f64,
    springs: &mut [DVec3],
    k: usize,
) -> DVec3 {
    let mut v_rel = match partner {
        Some(b) => a.v - b.v,
        None => a.v,
    };
    if ROTATION {
        v_rel += match partner {
            Some(b) => a.w.cross(g.lever_i) - b.w.cross(g.lever_j),
            None => a.w.cross(g.lever_i),
        };
    }
    let mut start_copy = DVec3::ZERO;
    let xi = spring_slot::<FRICTION>(springs, k, &mut start_copy, ctx.spring_dt.is_some());
    contact_force(
        &ctx.law,
        g.normal,
        g.overlap,
        v_rel,
        reduced_mass,
        ctx.spring_dt.unwrap_or(0.0),
        DAMPING,
        xi,
    )
}

/// Keeps the geometry of contact `k` for the contact records, when they are asked for
/// (`geometry` is empty otherwise): the records then reuse the force pass's geometry.
#[inline(always)]
fn keep_geometry(geometry: &mut [Option<ContactGeometry>], k: usize, g: Option<ContactGeometry>) {
    if !geometry.is_empty() {
        geometry[k] = g;
    }
}

/// Pair forces of `pairs[offset..offset + forces.len()]`: writes the force on i, the
/// torques on i and j (`ROTATION`), updates the springs (`FRICTION`) and, when
/// `geometry` is not empty, keeps each pair's contact geometry; returns the largest
/// overlap. Rods are screened four pairs at a time ([`screen_rod_pairs`]): about a third of
/// their listed pairs touch, and the vector pass tells the rest apart at less cost than
/// one pair at a time. Spheres, whose listed pairs mostly touch, go one at a time.
#[inline(always)]
fn pair_chunk_portable<
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    ctx: &Context,
    offset: usize,
    own: OwnSide,
    partner: &PartnerSide,
    springs: &mut [DVec3],
    geometry: &mut [Option<ContactGeometry>],
) -> MaxOverlap {
    let range = offset..offset + own.forces.len();
    let pairs = &ctx.list.pairs[range.clone()];
    let slots = &ctx.list.partner_slot[range];
    let mut out = PairOut {
        own,
        partner,
        springs,
        geometry,
        worst: MaxOverlap::NONE,
    };
    if !RODS {
        for (k, (&pair, &slot)) in pairs.iter().zip(slots).enumerate() {
            let (i, j) = (pair[0] as usize, pair[1] as usize);
            let d0 = ctx.image.of(ctx.bodies[i].x - ctx.bodies[j].x);
            let (r_i, r_j) = (ctx.kinds.props(i).radius, ctx.kinds.props(j).radius);
            let contact = sphere_contact(d0, r_i, r_j);
            out.record::<FRICTION, ROTATION, DAMPING>(ctx, (k, slot as usize, pair), contact);
        }
        return out.worst;
    }
    for (b, block) in pairs.chunks(LANES).enumerate() {
        let screened = screen_rod_pairs(ctx, block);
        for (l, &pair) in block.iter().enumerate() {
            let k = b * LANES + l;
            let (i, j) = (pair[0] as usize, pair[1] as usize);
            let contact = if screened.touching[l] {
                let (r_i, r_j) = (ctx.kinds.props(i).radius, ctx.kinds.props(j).radius);
                Some(contact_at_closest_points(
                    screened.d[l],
                    screened.dist2[l],
                    screened.point_j[l],
                    screened.d0[l],
                    (r_i, r_j),
                    (ctx.spins[i].u, ctx.spins[j].u),
                ))
            } else {
                None
            };
            out.record::<FRICTION, ROTATION, DAMPING>(ctx, (k, slots[k] as usize, pair), contact);
        }
    }
    out.worst
}

/// Where the pair pass writes: pair k's own side, its partner slot, its spring, its kept
/// geometry, and the largest overlap.
struct PairOut<'o, 'a, 'p> {
    own: OwnSide<'a>,
    partner: &'o PartnerSide<'p>,
    springs: &'o mut [DVec3],
    geometry: &'o mut [Option<ContactGeometry>],
    worst: MaxOverlap,
}

impl PairOut<'_, '_, '_> {
    /// The outcome of listed pair `k` (partner slot `slot`, particles `[i, j]`) of contact
    /// `contact`: its force and torques, or, out of contact, zeros and a cleared spring.
    #[inline(always)]
    fn record<const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
        &mut self,
        ctx: &Context,
        (k, slot, [i, j]): (usize, usize, [u32; 2]),
        contact: Option<ContactGeometry>,
    ) {
        keep_geometry(self.geometry, k, contact);
        let Some(g) = contact else {
            clear_pair::<FRICTION, ROTATION>(&mut self.own, self.partner, self.springs, (k, slot));
            return;
        };
        let (a, b) = (&ctx.bodies[i as usize], &ctx.bodies[j as usize]);
        let (sa, sb) = (ctx.kinds.of[i as usize], ctx.kinds.of[j as usize]);
        let (pa, pb) = (&ctx.kinds.props[sa as usize], &ctx.kinds.props[sb as usize]);
        let reduced_mass = ctx.reduced_masses[sa as usize * ctx.kinds.props.len() + sb as usize];
        let f = contact_force_on::<FRICTION, ROTATION, DAMPING>(
            ctx,
            a,
            Some(b),
            &g,
            reduced_mass,
            self.springs,
            k,
        );
        self.own.forces[k] = f;
        self.own.touch[k] = true;
        let torque_j = if ROTATION {
            self.own.torques[k] = g.lever_i.cross(f);
            -g.lever_j.cross(f)
        } else {
            DVec3::ZERO
        };
        self.partner.set::<ROTATION>(slot, -f, torque_j);
        self.worst.offer(g.overlap, pa.radius.min(pb.radius), i, j);
    }
}

/// The core ends of a particle relative to its centre: one for a sphere, two for a rod
/// (only a rod's axis is read).
#[inline(always)]
pub fn end_offsets(spin: &Spin, props: &Props) -> ([DVec3; 2], usize) {
    if props.is_rod() {
        let h = props.half_core * spin.u;
        ([-h, h], 2)
    } else {
        ([DVec3::ZERO; 2], 1)
    }
}

/// What the gather does after summing the forces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum After {
    /// Only store F and τ (the evaluation that starts a run).
    Store,
    /// Second half kick (the last step of a call).
    Kick,
    /// Second half kick, then the first half kick and the drift of the next step.
    KickDrift,
}

/// Settings of the integration.
pub struct Integration {
    /// Time step.
    pub dt: f64,
    /// Gravity.
    pub gravity: DVec3,
    /// Height of the flat wall.
    pub wall_y: Option<f64>,
    /// What to do after the forces.
    pub after: After,
}

/// Result of a gather chunk.
#[derive(Debug, Clone, Copy)]
pub struct GatherResult {
    /// Largest squared core-tip displacement since the last build (after a drift).
    pub max_tip_shift2: f64,
    /// Largest overlap with a base sphere or the wall.
    pub fixed_overlap: MaxOverlap,
    /// First particle with a non-finite force or position.
    pub non_finite: Option<u32>,
}

impl GatherResult {
    /// Combines two chunk results.
    pub fn merge(self, other: GatherResult) -> GatherResult {
        GatherResult {
            max_tip_shift2: self.max_tip_shift2.max(other.max_tip_shift2),
            fixed_overlap: self.fixed_overlap.max(other.fixed_overlap),
            non_finite: match (self.non_finite, other.non_finite) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            },
        }
    }
    /// Records particle i as non-finite (the smallest such index is kept).
    #[inline(always)]
    fn flag_non_finite(&mut self, i: u32) {
        self.non_finite = Some(self.non_finite.map_or(i, |j| j.min(i)));
    }
    /// Identity of [`GatherResult::merge`].
    pub const EMPTY: GatherResult = GatherResult {
        max_tip_shift2: 0.0,
        fixed_overlap: MaxOverlap::NONE,
        non_finite: None,
    };
}

/// Read-only per-pair results the gather sums: those of the first particle of each pair
/// in pair order, those of the second in its order (see [`PartnerSide`]).
pub struct PairResults<'a> {
    /// Force on i of each pair.
    pub forces: &'a [DVec3],
    /// Torque on i of each pair (empty without rotation).
    pub torques: &'a [DVec3],
    /// Force on j of each pair, by partner slot.
    pub partner_forces: &'a [DVec3],
    /// Torque on j of each pair, by partner slot (empty without rotation).
    pub partner_torques: &'a [DVec3],
}

/// A contact with a fixed partner (a base sphere, the wall), kept for the contact records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touch {
    /// Force on the particle.
    pub force: DVec3,
    /// Lever arm of the contact point from the particle's centre.
    pub lever: DVec3,
}

/// The state a gather task owns: a chunk of bodies and what belongs to them alone. Each
/// slice is empty when its effect is off (springs without friction, records when not
/// recording, fixed forces when the base traction is not summed, loads when the forces
/// do not outlast the step).
pub struct GatherChunk<'a> {
    /// Scene slot of the first body.
    pub offset: usize,
    /// The bodies, integrated in place.
    pub bodies: &'a mut [Body],
    /// Their orientations (rods turn in place).
    pub spins: &'a mut [Spin],
    /// Per body, the force of this evaluation, stored for the next call's first kick.
    pub load_forces: &'a mut [DVec3],
    /// Per body, the torque of this evaluation, likewise (empty without rotation).
    pub load_torques: &'a mut [DVec3],
    /// Two wall springs per body.
    pub wall_springs: &'a mut [[DVec3; 2]],
    /// The springs of the chunk's base pairs (they start at the first body's).
    pub base_springs: &'a mut [DVec3],
    /// Wall contacts per body and core end, for the records.
    pub wall_record: &'a mut [[Option<Touch>; 2]],
    /// Base contacts per base pair of the chunk, for the records.
    pub base_record: &'a mut [Option<Touch>],
    /// Per body, the force of the base spheres and the wall on it.
    pub fixed_forces: &'a mut [DVec3],
}

impl<'a> GatherChunk<'a> {
    /// The gather's tasks: chunks of `size` bodies of this one, each with the per-body
    /// entries and the base pairs (the list's `base_start` ranges) of its bodies. A slice
    /// that is empty (its effect is off) stays empty in every chunk.
    pub fn split(self, base_start: &[u32], size: usize) -> Vec<GatherChunk<'a>> {
        /// Splits the first `n` entries off `v` (none when `v` is empty).
        fn take<'a, T>(v: &mut &'a mut [T], n: usize) -> &'a mut [T] {
            let n = if v.is_empty() { 0 } else { n };
            let (head, tail) = std::mem::take(v).split_at_mut(n);
            *v = tail;
            head
        }
        let GatherChunk {
            mut offset,
            mut bodies,
            mut spins,
            mut load_forces,
            mut load_torques,
            mut wall_springs,
            mut base_springs,
            mut wall_record,
            mut base_record,
            mut fixed_forces,
        } = self;
        let mut chunks = Vec::with_capacity(bodies.len().div_ceil(size));
        while !bodies.is_empty() {
            let n = bodies.len().min(size);
            let pairs = (base_start[offset + n] - base_start[offset]) as usize;
            chunks.push(GatherChunk {
                offset,
                bodies: take(&mut bodies, n),
                spins: take(&mut spins, n),
                load_forces: take(&mut load_forces, n),
                load_torques: take(&mut load_torques, n),
                wall_springs: take(&mut wall_springs, n),
                base_springs: take(&mut base_springs, pairs),
                wall_record: take(&mut wall_record, n),
                base_record: take(&mut base_record, pairs),
                fixed_forces: take(&mut fixed_forces, n),
            });
            offset += n;
        }
        chunks
    }
}

/// What one particle's gather owns, cut from its [`GatherChunk`] (empty as there).
struct Owned<'a> {
    spin: &'a mut Spin,
    load_force: Option<&'a mut DVec3>,
    load_torque: Option<&'a mut DVec3>,
    base_pairs: &'a [[u32; 2]],
    base_springs: &'a mut [DVec3],
    base_record: &'a mut [Option<Touch>],
    wall_springs: &'a mut [DVec3],
    wall_record: &'a mut [Option<Touch>],
    fixed: Option<&'a mut DVec3>,
}

/// The per-particle parts of a [`GatherChunk`] that the gather hands out one particle at
/// a time as [`Owned`] (the chunk's base pairs start at `base0`).
struct OwnedParts<'a> {
    base0: usize,
    load_forces: std::slice::IterMut<'a, DVec3>,
    load_torques: std::slice::IterMut<'a, DVec3>,
    wall_springs: &'a mut [[DVec3; 2]],
    base_springs: &'a mut [DVec3],
    wall_record: &'a mut [[Option<Touch>; 2]],
    base_record: &'a mut [Option<Touch>],
    fixed_forces: &'a mut [DVec3],
}

impl OwnedParts<'_> {
    /// What the gather of the chunk's particle `k` (scene slot `i`), taken in order, owns.
    #[inline(always)]
    fn of<'s>(
        &'s mut self,
        ctx: &'s Context,
        (k, i): (usize, usize),
        spin: &'s mut Spin,
    ) -> Owned<'s> {
        let base_start = &ctx.list.base_start;
        let (lo, hi) = (base_start[i] as usize, base_start[i + 1] as usize);
        let base = lo - self.base0..hi - self.base0;
        Owned {
            spin,
            load_force: self.load_forces.next(),
            load_torque: self.load_torques.next(),
            base_pairs: &ctx.list.base_pairs[lo..hi],
            base_springs: cut(self.base_springs, base.clone()),
            base_record: cut(self.base_record, base),
            wall_springs: self.wall_springs.get_mut(k).map_or(&mut [], |w| &mut w[..]),
            wall_record: self.wall_record.get_mut(k).map_or(&mut [], |w| &mut w[..]),
            fixed: self.fixed_forces.get_mut(k),
        }
    }
}

/// The slice `v[range]`, or `v` itself when it is empty (an effect that is off).
#[inline(always)]
fn cut<T>(v: &mut [T], range: std::ops::Range<usize>) -> &mut [T] {
    if v.is_empty() {
        v
    } else {
        &mut v[range]
    }
}

/// The slice `v[range]`, or `v` itself when it is empty (an effect that is off).
#[inline(always)]
fn part<T>(v: &[T], range: std::ops::Range<usize>) -> &[T] {
    if v.is_empty() {
        v
    } else {
        &v[range]
    }
}

/// Sums the forces on the particles of `chunk` in a fixed order (own pairs, partner
/// pairs, base spheres, wall), computing the base and wall contacts on the way, then
/// integrates as `int.after` says. `tips` holds the core tips at the last build.
#[inline(always)]
fn gather_chunk_portable<
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    ctx: &Context,
    results: &PairResults,
    int: &Integration,
    chunk: GatherChunk,
    tips: &[[DVec3; 2]],
) -> GatherResult {
    let mut out = GatherResult::EMPTY;
    let GatherChunk {
        offset,
        bodies,
        spins,
        load_forces,
        load_torques,
        wall_springs,
        base_springs,
        wall_record,
        base_record,
        fixed_forces,
    } = chunk;
    let mut owned = OwnedParts {
        base0: ctx.list.base_start[offset] as usize,
        load_forces: load_forces.iter_mut(),
        load_torques: load_torques.iter_mut(),
        wall_springs,
        base_springs,
        wall_record,
        base_record,
        fixed_forces,
    };
    if !turns_in_lanes::<RODS, ROTATION>(int) {
        for (k, (body, spin)) in bodies.iter_mut().zip(spins.iter_mut()).enumerate() {
            let i = offset + k;
            let own = owned.of(ctx, (k, i), spin);
            gather_one::<RODS, FRICTION, ROTATION, DAMPING>(
                ctx, results, int, i, &tips[i], body, own, &mut out,
            );
        }
        return out;
    }
    let blocks = bodies.chunks_mut(LANES).zip(spins.chunks_mut(LANES));
    for (b, (bodies, spins)) in blocks.enumerate() {
        let first = b * LANES;
        for (m, (body, spin)) in bodies.iter_mut().zip(spins.iter_mut()).enumerate() {
            let (k, i) = (first + m, offset + first + m);
            let own = owned.of(ctx, (k, i), spin);
            gather_one::<RODS, FRICTION, ROTATION, DAMPING>(
                ctx, results, int, i, &tips[i], body, own, &mut out,
            );
        }
        let first = offset + first;
        turn_rods(ctx, first, (bodies, spins), int.dt);
        let lookup = (&ctx.kinds, &ctx.image);
        let shifts2 = tip_shifts2(lookup, first, (bodies, spins), &tips[first..]);
        for (m, (body, spin)) in bodies.iter().zip(spins.iter()).enumerate() {
            let p = &ctx.kinds.props_in::<RODS>(first + m);
            end_drift(first + m, (body, spin), p, shifts2[m], &mut out);
        }
    }
    out
}

/// Whether the gather leaves the rods' turn (the rotation part of their drift) to
/// [`turn_rods`], four rods to a vector, after the kicks and the shift of every particle of
/// a block.
#[inline(always)]
fn turns_in_lanes<const RODS: bool, const ROTATION: bool>(int: &Integration) -> bool {
    RODS && ROTATION && matches!(int.after, After::KickDrift)
}

/// The turn of the drift of the rods among `bodies` and `spins` (at most [`LANES`], from
/// scene slot `first`): [`free_top`] for four at once ([`free_tops`]; lanes past the end
/// repeat the last particle). Spheres, which do not turn, keep their state.
#[inline(always)]
fn turn_rods(ctx: &Context, first: usize, (bodies, spins): (&mut [Body], &mut [Spin]), dt: f64) {
    let last = spins.len() - 1;
    let props = |m: usize| ctx.kinds.props(first + m.min(last));
    let spin = |m: usize| &spins[m.min(last)];
    let (q, u, w) = free_tops(
        Quat::from_fn(|m| spin(m).q),
        V3::from_fn(|m| spin(m).l),
        (
            F64x4::from_fn(|m| props(m).inv_inertia_par),
            F64x4::from_fn(|m| props(m).inv_inertia_perp),
        ),
        dt,
    );
    let (q, u, w) = (q.to_array(), u.to_array(), w.to_array());
    for (m, (body, spin)) in bodies.iter_mut().zip(spins.iter_mut()).enumerate() {
        if props(m).is_rod() {
            (spin.q, spin.u, body.w) = (q[m], u[m], w[m]);
        }
    }
}

/// The rotor of a rod's drift: its orientation, angular momentum and inverse inertias.
#[inline(always)]
fn rotor_of(spin: &Spin, p: &Props) -> Rotor {
    Rotor {
        q: spin.q,
        l: spin.l,
        inv_inertia_parallel: p.inv_inertia_par,
        inv_inertia_perpendicular: p.inv_inertia_perp,
    }
}

/// [`tip_shift2`] of the particles `bodies`, `spins` (at most [`LANES`], from scene slot
/// `first`; `tips_at_build` from that slot on), four to a vector; lanes past the end repeat
/// the last particle. A sphere's two tips are its centre, so its second lane value is its
/// first.
#[inline(always)]
fn tip_shifts2(
    (kinds, image): (&Kinds, &MinimumImage),
    first: usize,
    (bodies, spins): (&[Body], &[Spin]),
    tips_at_build: &[[DVec3; 2]],
) -> [f64; LANES] {
    let at = |m: usize| m.min(bodies.len() - 1);
    let x = V3::from_fn(|m| bodies[at(m)].x);
    let half_core = F64x4::from_fn(|m| kinds.props(first + at(m)).half_core);
    let half = V3::from_fn(|m| spins[at(m)].u).scaled(half_core);
    let shift2 = |tip: V3<F64x4>, e: usize| {
        let built = V3::from_fn(|m| tips_at_build[at(m)][e]);
        image.of_lanes(tip - built).length_squared().to_array()
    };
    // x + (−h u) rounds as x − h u: the same bits as the end offsets of tip_shift2.
    let (low, high) = (shift2(x - half, 0), shift2(x + half, 1));
    std::array::from_fn(|m| 0.0_f64.max(low[m]).max(high[m]))
}

/// After the drift of particle i: flags a non-finite position or orientation and takes its
/// core tips' squared shift since the last build, `shift2`, into `out`.
#[inline(always)]
fn end_drift(
    i: usize,
    (body, spin): (&Body, &Spin),
    p: &Props,
    shift2: f64,
    out: &mut GatherResult,
) {
    if !(body.x.is_finite() && (!p.is_rod() || spin.q.is_finite())) {
        out.flag_non_finite(i as u32);
    }
    out.max_tip_shift2 = out.max_tip_shift2.max(shift2);
}

/// The gather of particle i (`body`, core tips `tips_at_build` at the last build, its own
/// springs and records in `owned`) up to its kicks and its drift. Its base and wall force
/// is also summed apart from the total (into `owned.fixed`, for the base traction), so
/// that the total rounds exactly as without it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn gather_one<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
    ctx: &Context,
    results: &PairResults,
    int: &Integration,
    i: usize,
    tips_at_build: &[DVec3; 2],
    body: &mut Body,
    owned: Owned,
    out: &mut GatherResult,
) {
    let list = ctx.list;
    let p = &ctx.kinds.props_in::<RODS>(i);
    let own = list.pair_start[i] as usize..list.pair_start[i + 1] as usize;
    let theirs = list.partner_start[i] as usize..list.partner_start[i + 1] as usize;
    // Pairs out of contact hold zero force and torques: summed without a test, in pair
    // order, then partner order. Adding −F (the partner side) rounds exactly as
    // subtracting F. Force and torque are summed in one loop (each in its own order).
    let (mut f, mut tau) = (DVec3::ZERO, DVec3::ZERO);
    let mut add_in_order = |forces: &[DVec3], torques: &[DVec3]| {
        if ROTATION {
            for (&x, &t) in forces.iter().zip(torques) {
                f += x;
                tau += t;
            }
        } else {
            for &x in forces {
                f += x;
            }
        }
    };
    add_in_order(&results.forces[own.clone()], part(results.torques, own));
    add_in_order(
        &results.partner_forces[theirs.clone()],
        part(results.partner_torques, theirs),
    );
    let mut fixed = DVec3::ZERO;
    let traction = owned.fixed.is_some();
    base_forces::<RODS, FRICTION, ROTATION, DAMPING>(
        ctx,
        i,
        (body, owned.spin),
        owned.base_pairs,
        owned.base_springs,
        owned.base_record,
        Sums {
            force: &mut f,
            torque: &mut tau,
            fixed: traction.then_some(&mut fixed),
        },
        &mut out.fixed_overlap,
    );
    if let Some(wall_y) = int.wall_y {
        wall_forces::<RODS, FRICTION, ROTATION, DAMPING>(
            ctx,
            i,
            (body, owned.spin),
            wall_y,
            owned.wall_springs,
            owned.wall_record,
            Sums {
                force: &mut f,
                torque: &mut tau,
                fixed: traction.then_some(&mut fixed),
            },
            &mut out.fixed_overlap,
        );
    }
    if let Some(slot) = owned.fixed {
        *slot = fixed;
    }
    if !(f.is_finite() && tau.is_finite()) {
        out.flag_non_finite(i as u32);
    }
    if let Some(slot) = owned.load_force {
        *slot = f;
    }
    if let Some(slot) = owned.load_torque {
        *slot = tau;
    }
    let load = Load { f, tau };
    // The integration works on copies held in registers, written back once: updating
    // the body in memory field by field made the drift reload values just stored in
    // pieces (a store-forwarding stall per field). Only rods read or change their spin.
    let mut b = *body;
    let mut s = if RODS { *owned.spin } else { Spin::default() };
    let h = 0.5 * int.dt;
    match int.after {
        After::Store => {}
        After::Kick => kick::<ROTATION>((&mut b, &mut s), &load, p, h, int.gravity),
        After::KickDrift => {
            kick_momenta::<ROTATION>((&mut b, &mut s), &load, p, h, int.gravity);
            kick_momenta::<ROTATION>((&mut b, &mut s), &load, p, h, int.gravity);
            b.x = shifted(&b, int.dt, ctx.box_size, ctx.periodic);
            // Rods turn four at a time once their block is shifted (gather_chunk_portable).
            if !turns_in_lanes::<RODS, ROTATION>(int) {
                let shift2 = tip_shift2((&b, &s), p, tips_at_build, &ctx.image);
                end_drift(i, (&b, &s), p, shift2, out);
            }
        }
    }
    *body = b;
    if RODS {
        *owned.spin = s;
    }
}

/// The sums of a particle's gather that its fixed contacts add to (`fixed`: the base and
/// wall share, for the base traction, when it is summed).
struct Sums<'a> {
    force: &'a mut DVec3,
    torque: &'a mut DVec3,
    fixed: Option<&'a mut DVec3>,
}

impl Sums<'_> {
    /// Adds the force `f` of a fixed partner acting at `lever` from the centre.
    #[inline(always)]
    fn add<const ROTATION: bool>(&mut self, f: DVec3, lever: DVec3) {
        *self.force += f;
        if let Some(fixed) = self.fixed.as_deref_mut() {
            *fixed += f;
        }
        if ROTATION {
            *self.torque += lever.cross(f);
        }
    }
}

/// One contact of particle i (`body`) with a fixed partner (a base sphere, the wall),
/// `contact` its geometry when they touch; `partner` is (the partner, the smaller radius
/// of the two). Adds the force to `sums`, offers the overlap to `worst`, keeps the contact in
/// `record[k]` (when recording) and clears spring `k` when they no longer touch.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fixed_contact<const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
    ctx: &Context,
    i: usize,
    body: &Body,
    contact: Option<ContactGeometry>,
    (partner, smaller_radius): (chute_formats::Partner, f64),
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    k: usize,
    sums: &mut Sums,
    worst: &mut MaxOverlap,
) {
    let mass = ctx.kinds.props(i).mass;
    // Most particles touch neither: the partner code is made only for a contact.
    let touch = if let Some(g) = contact {
        let f =
            contact_force_on::<FRICTION, ROTATION, DAMPING>(ctx, body, None, &g, mass, springs, k);
        sums.add::<ROTATION>(f, g.lever_i);
        worst.offer(g.overlap, smaller_radius, i as u32, partner.encode());
        Some(Touch {
            force: f,
            lever: g.lever_i,
        })
    } else {
        None
    };
    match touch {
        None => clear_fixed_contact::<FRICTION>(springs, record, k),
        Some(_) if !record.is_empty() => record[k] = touch,
        Some(_) => {}
    }
}

/// Fixed contact `k` out of touch: its spring (with friction) zero, its record (when
/// recording) empty.
#[inline(always)]
fn clear_fixed_contact<const FRICTION: bool>(
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    k: usize,
) {
    if FRICTION && springs[k] != DVec3::ZERO {
        springs[k] = DVec3::ZERO;
    }
    if !record.is_empty() {
        record[k] = None;
    }
}

/// Whether a particle whose centre stands `height` above the wall is out of its reach
/// with both core ends: above twice its reach h + r, so that the rounding of
/// [`wall_contact`]'s height (a few ulps of the coordinates) cannot put an end within r.
/// Most particles of a bed are: they skip the end points and the two wall tests.
#[inline(always)]
fn clear_of_wall(height: f64, p: &Props) -> bool {
    height > 2.0 * (p.half_core + p.radius)
}

/// The contacts of particle i (`body`) with the base spheres of its list entries
/// `base_pairs`, added pair by pair to `sums`; `springs` and `record` (when not empty)
/// are those pairs' springs and records, `worst` receives the largest overlap.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn base_forces<
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    ctx: &Context,
    i: usize,
    (body, spin): (&Body, &Spin),
    base_pairs: &[[u32; 2]],
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    mut sums: Sums,
    worst: &mut MaxOverlap,
) {
    let p = ctx.kinds.props(i);
    for (k, &[_, bi]) in base_pairs.iter().enumerate() {
        let sphere = &ctx.base[bi as usize];
        let d0 = ctx.image.of(body.x - sphere.centre);
        let h = if RODS { p.half_core } else { 0.0 };
        let contact = segment_sphere_contact(d0, spin.u, h, p.radius, sphere.radius);
        let partner = chute_formats::Partner::Base(bi);
        let smaller = p.radius.min(sphere.radius);
        fixed_contact::<FRICTION, ROTATION, DAMPING>(
            ctx,
            i,
            body,
            contact,
            (partner, smaller),
            springs,
            record,
            k,
            &mut sums,
            worst,
        );
    }
}

/// The flat wall's contacts with particle i (`body`), one per core end, added end by end
/// to `sums`; `springs` are its two wall springs (empty without friction), `record` (when
/// not empty) receives each end's contact, `worst` the largest overlap.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn wall_forces<
    const RODS: bool,
    const FRICTION: bool,
    const ROTATION: bool,
    const DAMPING: bool,
>(
    ctx: &Context,
    i: usize,
    (body, spin): (&Body, &Spin),
    wall_y: f64,
    springs: &mut [DVec3],
    record: &mut [Option<Touch>],
    mut sums: Sums,
    worst: &mut MaxOverlap,
) {
    let p = &ctx.kinds.props_in::<RODS>(i);
    let (ends, count) = end_offsets(spin, p);
    if clear_of_wall(body.x.y - wall_y, p) {
        for e in 0..count {
            clear_fixed_contact::<FRICTION>(springs, record, e);
        }
        return;
    }
    for (e, &end) in ends[..count].iter().enumerate() {
        let contact = wall_contact(body.x.y, end, p.radius, wall_y);
        let partner = chute_formats::Partner::Wall(e as u8);
        fixed_contact::<FRICTION, ROTATION, DAMPING>(
            ctx,
            i,
            body,
            contact,
            (partner, p.radius),
            springs,
            record,
            e,
            &mut sums,
            worst,
        );
    }
}

/// The first half kick (by the end-of-call `forces` and `torques`) and the drift of a
/// chunk of `bodies` and their `spins` (`kinds` and `tips`, the core tips at the last
/// build, for the same slots); returns the largest squared tip shift. The same operations
/// as the kick and drift the gather ends with.
#[allow(clippy::too_many_arguments)]
pub fn kick_drift_chunk<const ROTATION: bool>(
    (bodies, spins): (&mut [Body], &mut [Spin]),
    (forces, torques): (&[DVec3], &[DVec3]),
    kinds: Kinds,
    tips: &[[DVec3; 2]],
    dt: f64,
    gravity: DVec3,
    box_size: DVec3,
    periodic: [bool; 3],
) -> f64 {
    let image = MinimumImage::new(box_size, periodic);
    let mut shift2: f64 = 0.0;
    let props = kinds.of.iter().map(|&s| &kinds.props[s as usize]);
    let particles = bodies
        .iter_mut()
        .zip(spins)
        .zip(forces)
        .zip(props)
        .zip(tips);
    for (k, ((((b, s), &f), p), tips)) in particles.enumerate() {
        let tau = if ROTATION { torques[k] } else { DVec3::ZERO };
        let load = &Load { f, tau };
        kick_momenta::<ROTATION>((b, s), load, p, 0.5 * dt, gravity);
        drift::<ROTATION>((b, s), p, dt, box_size, periodic);
        shift2 = shift2.max(tip_shift2((b, s), p, tips, &image));
    }
    shift2
}

/// Defines `$name`, which runs `$portable` compiled for AVX2 when the CPU has it (see
/// [`has_avx2`]) and as it is otherwise, with the same const effect parameters and
/// arguments: one function per kernel, so the dispatch is written once.
macro_rules! avx2_dispatch {
    ($(#[$doc:meta])* $name:ident, $avx2:ident, $portable:ident,
     ($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        pub fn $name<
            const RODS: bool,
            const FRICTION: bool,
            const ROTATION: bool,
            const DAMPING: bool,
        >($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            if has_avx2() {
                // SAFETY: the CPU supports AVX2 (checked at run time just above).
                return unsafe { $avx2::<RODS, FRICTION, ROTATION, DAMPING>($($arg),*) };
            }
            $portable::<RODS, FRICTION, ROTATION, DAMPING>($($arg),*)
        }

        /// The portable kernel with AVX2 enabled.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $avx2<
            const RODS: bool,
            const FRICTION: bool,
            const ROTATION: bool,
            const DAMPING: bool,
        >($($arg: $ty),*) -> $ret {
            $portable::<RODS, FRICTION, ROTATION, DAMPING>($($arg),*)
        }
    };
}

avx2_dispatch!(
    /// [`pair_chunk_portable`], compiled for AVX2 when the CPU has it (see [`has_avx2`]).
    pair_chunk, pair_chunk_avx2, pair_chunk_portable,
    (
        ctx: &Context,
        offset: usize,
        own: OwnSide,
        partner: &PartnerSide,
        springs: &mut [DVec3],
        geometry: &mut [Option<ContactGeometry>],
    ) -> MaxOverlap
);

avx2_dispatch!(
    /// [`gather_chunk_portable`], compiled for AVX2 when the CPU has it (see [`has_avx2`]).
    gather_chunk, gather_chunk_avx2, gather_chunk_portable,
    (
        ctx: &Context,
        results: &PairResults,
        int: &Integration,
        chunk: GatherChunk,
        tips: &[[DVec3; 2]],
    ) -> GatherResult
);

/// Largest squared displacement of the core tips of a particle from `tips_at_build`.
#[inline(always)]
pub fn tip_shift2(
    (body, spin): (&Body, &Spin),
    p: &Props,
    tips_at_build: &[DVec3; 2],
    image: &MinimumImage,
) -> f64 {
    let (ends, count) = end_offsets(spin, p);
    let mut m: f64 = 0.0;
    for e in 0..count {
        let d = image.of(body.x + ends[e] - tips_at_build[e]);
        m = m.max(d.length_squared());
    }
    m
}

/// Core tips of a particle (both the centre for a sphere).
#[inline(always)]
pub fn tips((body, spin): (&Body, &Spin), p: &Props) -> [DVec3; 2] {
    let h = if p.is_rod() {
        p.half_core * spin.u
    } else {
        DVec3::ZERO
    };
    [body.x - h, body.x + h]
}

/// Half kick by `load`: v += h (F/m + g); rods L += h τ (then ω = R I⁻¹ Rᵀ L); spheres
/// ω += h τ / I.
#[inline(always)]
pub fn kick<const ROTATION: bool>(
    (body, spin): (&mut Body, &mut Spin),
    load: &Load,
    p: &Props,
    h: f64,
    gravity: DVec3,
) {
    kick_momenta::<ROTATION>((body, spin), load, p, h, gravity);
    if ROTATION && p.is_rod() {
        body.w = rod_angular_velocity(spin, p);
    }
}

/// [`kick`] without the rod's ω = R I⁻¹ Rᵀ L, for a kick followed by a [`drift`]: the
/// rod drift reads only (q, L) and sets ω from them at its end, so the ω of the kick (two
/// quaternion rotations) would never be read.
#[inline(always)]
pub fn kick_momenta<const ROTATION: bool>(
    (body, spin): (&mut Body, &mut Spin),
    load: &Load,
    p: &Props,
    h: f64,
    gravity: DVec3,
) {
    body.v += h * (load.f * p.inv_mass + gravity);
    if ROTATION {
        if p.is_rod() {
            spin.l += h * load.tau;
        } else {
            body.w += h * p.inv_inertia_perp * load.tau;
        }
    }
}

/// ω = R I⁻¹ Rᵀ L of a rod (model.md §4), from its axis u and world L.
#[inline(always)]
pub fn rod_angular_velocity(spin: &Spin, p: &Props) -> DVec3 {
    top_angular_velocity(spin.l, spin.u, p.inv_inertia_par, p.inv_inertia_perp)
}

/// Drift over `dt`: x += dt v wrapped into the box; rods (`ROTATION`) turn by the exact
/// torque-free motion of a symmetric top (model.md §4); a sphere's orientation is not
/// integrated (it has no effect on a sphere's motion).
#[inline(always)]
pub fn drift<const ROTATION: bool>(
    (body, spin): (&mut Body, &mut Spin),
    p: &Props,
    dt: f64,
    box_size: DVec3,
    periodic: [bool; 3],
) {
    body.x = shifted(body, dt, box_size, periodic);
    if ROTATION && p.is_rod() {
        let turned = free_top(&rotor_of(spin, p), dt);
        (spin.q, spin.u, body.w) = (turned.q, turned.u, turned.w);
    }
}

/// The centre after the shift of a drift over `dt`: x + dt v, wrapped into the box across
/// the periodic axes.
#[inline(always)]
fn shifted(body: &Body, dt: f64, box_size: DVec3, periodic: [bool; 3]) -> DVec3 {
    let mut x = body.x + dt * body.v;
    for k in 0..3 {
        if periodic[k] {
            x[k] = wrap(x[k], box_size[k]);
        }
    }
    x
}

/// x wrapped into [0, l).
#[inline(always)]
pub fn wrap(x: f64, l: f64) -> f64 {
    if (0.0..l).contains(&x) {
        return x;
    }
    let mut y = x - l * (x / l).floor();
    if y >= l {
        y -= l;
    }
    if y < 0.0 {
        y = 0.0;
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use chute_formats::rng::SplitMix64;
    use chute_model::random::RandomGeometry;

    /// A rod (ζ = 3 paper proportions) and a sphere, as two species.
    fn rod_and_sphere() -> [Props; 2] {
        let rod = Props {
            radius: 0.0625,
            half_core: 0.125,
            mass: 1.0,
            inv_mass: 1.0,
            inv_inertia_par: 1.0,
            inv_inertia_perp: 1.0,
        };
        let sphere = Props {
            half_core: 0.0,
            ..rod
        };
        [rod, sphere]
    }

    /// tip_shifts2 over blocks of 1 to 4 particles of a rod–sphere mixture (centres
    /// anywhere in a periodic box, so that some shifts cross it) gives, lane by lane, the
    /// bits of tip_shift2: the rebuild decision cannot depend on the lanes.
    #[test]
    fn four_tip_shifts_are_four_single_ones() {
        let props = rod_and_sphere();
        let box_size = DVec3::new(3.0, 50.0, 2.0);
        let image = MinimumImage::new(box_size, [true, false, true]);
        let mut rng = SplitMix64::new(7);
        for trial in 0..5_000 {
            let len = 1 + trial % LANES;
            let of: Vec<u16> = (0..len).map(|_| (rng.next_u64() % 2) as u16).collect();
            let kinds = Kinds {
                props: &props,
                of: &of,
            };
            let mut bodies = vec![Body::default(); len];
            let mut spins = vec![Spin::default(); len];
            let mut tips = vec![[DVec3::ZERO; 2]; len];
            for m in 0..len {
                let x = DVec3::new(
                    rng.range(0.0, box_size.x),
                    rng.range(0.0, 10.0),
                    rng.range(0.0, box_size.z),
                );
                bodies[m].x = x;
                spins[m].u = rng.orientation() * DVec3::X;
                let moved = Body {
                    x: x + rng.vector(0.1),
                    ..bodies[m]
                };
                let built = Spin {
                    u: rng.orientation() * DVec3::X,
                    ..spins[m]
                };
                tips[m] = super::tips((&moved, &built), kinds.props(m));
            }
            let lanes = tip_shifts2((&kinds, &image), 0, (&bodies, &spins), &tips);
            for m in 0..len {
                let one = tip_shift2((&bodies[m], &spins[m]), kinds.props(m), &tips[m], &image);
                assert_eq!(lanes[m].to_bits(), one.to_bits(), "trial {trial}, lane {m}");
            }
        }
    }

    /// Wherever `clear_of_wall` lets a particle skip the wall, neither core end touches it,
    /// also far from the origin (a wall at y = ±1e6, where an ulp of the height is 1e-10)
    /// and just past the skip height; just below the reach the lowest end does touch.
    #[test]
    fn particles_clear_of_the_wall_touch_it_with_neither_end() {
        let mut rng = SplitMix64::new(11);
        for p in rod_and_sphere() {
            let reach = p.half_core + p.radius;
            for wall_y in [0.0, 1e6, -1e6, 0.3] {
                for _ in 0..2_000 {
                    let u = rng.orientation() * DVec3::X;
                    let spin = Spin {
                        u,
                        ..Spin::default()
                    };
                    let (ends, count) = end_offsets(&spin, &p);
                    let skip = wall_y + 2.0 * reach;
                    for y in [skip.next_up(), skip + rng.range(0.0, 1.0)] {
                        if !clear_of_wall(y - wall_y, &p) {
                            continue;
                        }
                        for &end in &ends[..count] {
                            assert!(wall_contact(y, end, p.radius, wall_y).is_none());
                        }
                    }
                    let lowest = ends[..count]
                        .iter()
                        .map(|e| e.y)
                        .fold(f64::INFINITY, f64::min);
                    let y = wall_y + 0.99 * p.radius - lowest;
                    assert!(!clear_of_wall(y - wall_y, &p));
                    assert!(ends[..count]
                        .iter()
                        .any(|&e| wall_contact(y, e, p.radius, wall_y).is_some()));
                }
            }
        }
    }
}
