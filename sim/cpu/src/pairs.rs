//! The pair-force stage: one task per chunk of the sorted pair list, each listed pair of
//! flowing particles once. The force and torque on i are written in pair order
//! ([`OwnSide`]), those on j at the pair's partner slot ([`PartnerSide`]), with the updated
//! spring and a touch flag; the gather sums them per particle.

use glam::DVec3;

use chute_model::geometry::{
    closest_core_points, contact_at_closest_points, sphere_contact, surfaces_overlap,
    ContactGeometry,
};
use chute_model::lanes::{F64x4, LaneMask, Real, LANES, V3};

use crate::contact::{contact_force_on, Context, MaxOverlap};
use crate::dispatch::Kernel;
use crate::particles::Props;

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

/// Keeps the geometry of contact `k` for the contact records, when they are asked for
/// (`geometry` is empty otherwise): the records then reuse the force pass's geometry.
#[inline(always)]
fn keep_geometry(geometry: &mut [Option<ContactGeometry>], k: usize, g: Option<ContactGeometry>) {
    if !geometry.is_empty() {
        geometry[k] = g;
    }
}

/// One task of the pair stage: the pairs `offset..offset + own.forces.len()` of the list,
/// with the task's share of the own side, the shared partner side, and the pairs' springs
/// (empty without friction) and kept geometry (empty unless recording).
pub struct PairTask<'t, 'a, 'p> {
    /// What the kernels read.
    pub ctx: &'t Context<'a>,
    /// Index of the task's first pair.
    pub offset: usize,
    /// Force, torque and touch flag on i of the task's pairs.
    pub own: OwnSide<'t>,
    /// Force and torque on j, by partner slot.
    pub partner: &'t PartnerSide<'p>,
    /// The task's springs.
    pub springs: &'t mut [DVec3],
    /// The task's kept contact geometry.
    pub geometry: &'t mut [Option<ContactGeometry>],
}

impl Kernel for PairTask<'_, '_, '_> {
    type Output = MaxOverlap;

    #[inline(always)]
    fn run<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
        self,
    ) -> MaxOverlap {
        pair_chunk::<RODS, FRICTION, ROTATION, DAMPING>(
            self.ctx,
            self.offset,
            self.own,
            self.partner,
            self.springs,
            self.geometry,
        )
    }
}

/// Pair forces of `pairs[offset..offset + forces.len()]`: writes the force on i, the
/// torques on i and j (`ROTATION`), updates the springs (`FRICTION`) and, when
/// `geometry` is not empty, keeps each pair's contact geometry; returns the largest
/// overlap. Rods are screened four pairs at a time ([`screen_rod_pairs`]): about a third of
/// their listed pairs touch, and the vector pass tells the rest apart at less cost than
/// one pair at a time. Spheres, whose listed pairs mostly touch, go one at a time.
#[inline(always)]
fn pair_chunk<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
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
