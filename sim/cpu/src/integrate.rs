//! The integration stage (model.md §4, `chute_model::engine`): half kicks, the drift with
//! the exact free-top turn of the rods, the core tips and their shift since the last
//! neighbour build, and the kick–drift that starts a call.

use glam::DVec3;

use chute_model::geometry::MinimumImage;
use chute_model::lanes::{F64x4, Quat, LANES, V3};
use chute_model::rotation::{free_top, free_tops, top_angular_velocity, Rotor};

use crate::contact::Context;
use crate::dispatch::Kernel;
use crate::particles::{end_offsets, Body, Kinds, Load, Props, Spin};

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

/// The turn of the drift of the rods among `bodies` and `spins` (at most [`LANES`], from
/// scene slot `first`): [`free_top`] for four at once ([`free_tops`]; lanes past the end
/// repeat the last particle). Spheres, which do not turn, keep their state.
#[inline(always)]
pub fn turn_rods(
    ctx: &Context,
    first: usize,
    (bodies, spins): (&mut [Body], &mut [Spin]),
    dt: f64,
) {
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
pub fn tip_shifts2(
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

/// The first half kick (by the end-of-call forces and torques) and the drift of a chunk of
/// bodies and their spins, one task of the kick–drift that starts a call; returns the
/// largest squared tip shift. The same operations as the kick and drift the gather ends
/// with.
pub struct KickDriftTask<'t> {
    /// The chunk's bodies and spins.
    pub particles: (&'t mut [Body], &'t mut [Spin]),
    /// Their end-of-call forces and torques (empty without rotation).
    pub loads: (&'t [DVec3], &'t [DVec3]),
    /// Their properties (`of` for the same slots).
    pub kinds: Kinds<'t>,
    /// Their core tips at the last build.
    pub tips: &'t [[DVec3; 2]],
    /// Time step.
    pub dt: f64,
    /// Gravity.
    pub gravity: DVec3,
    /// Box size.
    pub box_size: DVec3,
    /// Periodic axes.
    pub periodic: [bool; 3],
}

impl Kernel for KickDriftTask<'_> {
    type Output = f64;

    #[inline(always)]
    fn run<const RODS: bool, const FRICTION: bool, const ROTATION: bool, const DAMPING: bool>(
        self,
    ) -> f64 {
        let KickDriftTask {
            particles: (bodies, spins),
            loads: (forces, torques),
            kinds,
            tips,
            dt,
            gravity,
            box_size,
            periodic,
        } = self;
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
}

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
pub fn shifted(body: &Body, dt: f64, box_size: DVec3, periodic: [bool; 3]) -> DVec3 {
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
    use crate::particles::testing::rod_and_sphere;
    use chute_formats::rng::SplitMix64;
    use chute_model::random::RandomGeometry;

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
}
