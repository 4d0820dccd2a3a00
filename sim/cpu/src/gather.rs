//! The gather stage: per particle, in a fixed order, the sum of its pair results (own
//! pairs, then partner slots), its base and wall contacts (`fixed`), then the integration
//! its evaluation asks for (`integrate`), one task per chunk of bodies.

use glam::DVec3;

use chute_model::lanes::LANES;

use crate::contact::{Context, MaxOverlap};
use crate::dispatch::Kernel;
use crate::fixed::{base_forces, wall_forces, Sums, Touch};
use crate::integrate::{
    kick, kick_momenta, shifted, tip_shift2, tip_shifts2, turn_rods, After, Integration,
};
use crate::particles::{Body, Load, Props, Spin};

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

/// One task of the gather stage: a chunk of bodies with what it owns, the pair results it
/// sums, and the core tips at the last build (of every slot).
pub struct GatherTask<'t, 'a> {
    /// What the kernels read.
    pub ctx: &'t Context<'a>,
    /// The pair stage's results.
    pub results: &'t PairResults<'t>,
    /// What to integrate after the sums.
    pub int: &'t Integration,
    /// The chunk.
    pub chunk: GatherChunk<'t>,
    /// Core tips at the last build, by slot.
    pub tips: &'t [[DVec3; 2]],
}

impl Kernel for GatherTask<'_, '_> {
    type Output = GatherResult;

    #[inline(always)]
    fn run<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
        self,
    ) -> GatherResult {
        gather_chunk::<RODS, FRICTION, ROTATION, DAMPING>(
            self.ctx,
            self.results,
            self.int,
            self.chunk,
            self.tips,
        )
    }
}

/// Sums the forces on the particles of `chunk` in a fixed order (own pairs, partner
/// pairs, base spheres, wall), computing the base and wall contacts on the way, then
/// integrates as `int.after` says. `tips` holds the core tips at the last build.
#[inline(always)]
fn gather_chunk<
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
            // Rods turn four at a time once their block is shifted (gather_chunk).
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
