//! The rotation part of the drift (model.md §4), the f64 reference the CPU engine calls.
//!
//! A spherocylinder is a symmetric top (I_y = I_z = I_⊥ about body axes across the rod,
//! I_∥ about its axis x), and its torque-free motion over a drift is known exactly: with
//! world L fixed and u = q x̂ the axis, ω = L/I_⊥ + Ω u with Ω = (L·u)(1/I_∥ − 1/I_⊥), and
//! L·u is constant, so
//!
//!   q(Δt) = exp(Δt L / (2 I_⊥)) · q · exp(Δt Ω x̂ / 2),
//!
//! a precession about L by |L|Δt/I_⊥ (world frame) after a spin about the rod's own axis
//! by ΩΔt (body frame); the two commute. Exact, so no splitting error, and two rotations
//! instead of the five of a general splitting. A sphere's orientation has no effect on its
//! motion and is not integrated.

use glam::{DQuat, DVec3};

use crate::lanes::{F64x4, Quat, Real, V3};

/// One rod as the drift turns it: orientation, world angular momentum, inverse inertias.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rotor {
    /// Orientation q (body x = rod axis).
    pub q: DQuat,
    /// World angular momentum L.
    pub l: DVec3,
    /// 1/I_∥ about the axis.
    pub inv_inertia_parallel: f64,
    /// 1/I_⊥ about a body axis perpendicular to the rod.
    pub inv_inertia_perpendicular: f64,
}

/// A rod after its drift: the new orientation, its axis u = q x̂ and ω = R I⁻¹ Rᵀ L.
#[derive(Debug, Clone, Copy, Default)]
pub struct Turned {
    /// Orientation.
    pub q: DQuat,
    /// Axis q x̂.
    pub u: DVec3,
    /// World angular velocity.
    pub w: DVec3,
}

/// The exact torque-free motion of a symmetric top over `dt` (module docs).
#[inline(always)]
pub fn free_top(rotor: &Rotor, dt: f64) -> Turned {
    let (q, u, w) = turn::<f64>(
        rotor.q.into(),
        rotor.l.into(),
        (rotor.inv_inertia_parallel, rotor.inv_inertia_perpendicular),
        dt,
    );
    Turned {
        q: q.lane(0),
        u: u.lane(0),
        w: w.lane(0),
    }
}

/// [`free_top`] of four rods at once, lane by lane ([`crate::lanes`]), from their
/// orientations `q`, world angular momenta `l` and (1/I_∥, 1/I_⊥): the orientations, axes
/// and angular velocities after `dt`, the bits of four calls.
#[inline(always)]
pub fn free_tops(
    q: Quat<F64x4>,
    l: V3<F64x4>,
    inverse_inertias: (F64x4, F64x4),
    dt: f64,
) -> (Quat<F64x4>, V3<F64x4>, V3<F64x4>) {
    turn(q, l, inverse_inertias, dt)
}

/// The motion of [`free_top`] over lanes: orientation q, axis u and ω after `dt`, from q,
/// the world L and (1/I_∥, 1/I_⊥).
#[inline(always)]
fn turn<R: Real>(
    q: Quat<R>,
    l: V3<R>,
    (inv_par, inv_perp): (R, R),
    dt: f64,
) -> (Quat<R>, V3<R>, V3<R>) {
    let dt = R::splat(dt);
    let spin_rate = l.dot(axis_of_in(q)) * (inv_par - inv_perp);
    let (s, c) = sin_cos(R::splat(0.5) * dt * spin_rate);
    let zero = R::splat(0.0);
    let spin = Quat {
        x: s,
        y: zero,
        z: zero,
        w: c,
    };
    let precession = rotation_by(l.scaled(dt * inv_perp));
    let q = unit(precession * q * spin);
    let u = axis_of_in(q);
    (q, u, top_angular_velocity_in(l, u, inv_par, inv_perp))
}

/// ω = R I⁻¹ Rᵀ L of a symmetric top with axis u: L/I_⊥ + (L·u)(1/I_∥ − 1/I_⊥) u.
#[inline(always)]
pub fn top_angular_velocity(l: DVec3, u: DVec3, inv_par: f64, inv_perp: f64) -> DVec3 {
    top_angular_velocity_in(l.into(), u.into(), inv_par, inv_perp).into()
}

/// [`top_angular_velocity`] over lanes.
#[inline(always)]
fn top_angular_velocity_in<R: Real>(l: V3<R>, u: V3<R>, inv_par: R, inv_perp: R) -> V3<R> {
    l.scaled(inv_perp) + u.scaled(l.dot(u) * (inv_par - inv_perp))
}

/// The body x axis q x̂ of a unit quaternion, from the rotation matrix's first column.
#[inline(always)]
pub fn axis_of(q: DQuat) -> DVec3 {
    axis_of_in(q.into()).into()
}

/// [`axis_of`] over lanes.
#[inline(always)]
fn axis_of_in<R: Real>(q: Quat<R>) -> V3<R> {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let (one, two) = (R::splat(1.0), R::splat(2.0));
    V3 {
        x: one - two * (y * y + z * z),
        y: two * (x * y + w * z),
        z: two * (x * z - w * y),
    }
}

/// q scaled to unit length. A quaternion that was unit before one rotation by a unit
/// quaternion is off by ε = |q|² − 1 ~ 1e-16: one Newton step for 1/|q|, (3 − |q|²)/2,
/// is then exact to 3ε²/8 < 1e-33, round-off of the true normalisation, without its square
/// root and division (both on the drift's dependency chain). Anything further from unit
/// is normalised in full.
#[inline(always)]
fn unit<R: Real>(q: Quat<R>) -> Quat<R> {
    let n2 = q.length_squared();
    let near_unit = (n2 - R::splat(1.0)).abs().lt(R::splat(1e-9));
    let mut unit = q.scaled(R::splat(1.5) - R::splat(0.5) * n2);
    R::for_lanes_without(near_unit, |k| unit.set_lane(k, q.lane(k).normalize()));
    unit
}

/// Below this angle (radians) sine and cosine come from their Taylor series, exact to
/// round-off there (the first neglected terms are below 1e-30 relative): the rotation
/// angles of a step are ~ω Δt ≈ 1e-4, and libm's sin_cos dominated the drift.
const SERIES_ANGLE: f64 = 1e-2;

/// sin(x)/x from x² by its Taylor series to x⁸, in Estrin's form: the terms pair up
/// (1 − x²/3!, 1/5! − x²/7!, 1/9!) and combine with x⁴, a dependency chain of five
/// operations instead of Horner's twelve (the rotations of a drift are latency-bound).
/// The coefficients are reciprocals folded at compile time (multiplying instead of
/// dividing); both moves change a term by at most an ulp of itself, ~1e-25 here, far below
/// an ulp of the sum.
#[inline(always)]
fn sin_series<R: Real>(x2: R) -> R {
    let c = R::splat;
    let x4 = x2 * x2;
    let low = c(1.0) - x2 * c(1.0 / 6.0);
    let mid = c(1.0 / 120.0) - x2 * c(1.0 / 5040.0);
    low + x4 * (mid + x4 * c(1.0 / 362_880.0))
}

/// cos(x) from x² by its Taylor series to x¹⁰, in Estrin's form as [`sin_series`].
#[inline(always)]
fn cos_series<R: Real>(x2: R) -> R {
    let c = R::splat;
    let x4 = x2 * x2;
    let low = c(1.0) - x2 * c(0.5);
    let mid = c(1.0 / 24.0) - x2 * c(1.0 / 720.0);
    let high = c(1.0 / 40_320.0) - x2 * c(1.0 / 3_628_800.0);
    low + x4 * (mid + x4 * high)
}

/// (sin x, cos x): the series below [`SERIES_ANGLE`], libm's beyond.
#[inline(always)]
fn sin_cos<R: Real>(x: R) -> (R, R) {
    let x2 = x * x;
    let (mut s, mut c) = (x * sin_series(x2), cos_series(x2));
    let small = x.abs().lt(R::splat(SERIES_ANGLE));
    R::for_lanes_without(small, |k| {
        let (sk, ck) = x.lane(k).sin_cos();
        s.set_lane(k, sk);
        c.set_lane(k, ck);
    });
    (s, c)
}

/// Unit quaternion of the rotation by the vector `v` (angle |v| about v/|v|): exp(v/2),
/// with sin(|v|/2)/|v| from its series at small angles, so no division by |v| → 0.
#[inline(always)]
fn rotation_by<R: Real>(v: V3<R>) -> Quat<R> {
    let angle2 = v.length_squared();
    let h2 = R::splat(0.25) * angle2;
    // sin(h)/h with h = |v|/2, and cos h.
    let (sinc, cos) = (sin_series(h2), cos_series(h2));
    let xyz = v.scaled(R::splat(0.5) * sinc);
    let mut q = Quat {
        x: xyz.x,
        y: xyz.y,
        z: xyz.z,
        w: cos,
    };
    let small = angle2.lt(R::splat(SERIES_ANGLE * SERIES_ANGLE));
    R::for_lanes_without(small, |k| q.set_lane(k, DQuat::from_scaled_axis(v.lane(k))));
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_sine_and_cosine_match_libm() {
        for x in [0.0, 1e-12, 1e-6, -3e-4, 5e-3, 9.99e-3, -9.99e-3] {
            let (s, c) = sin_cos(x);
            // Series truncated after x⁹ and x¹⁰: exact to round-off (2 ulp) below 1e-2.
            assert!((s - x.sin()).abs() <= 2.0 * f64::EPSILON * x.abs(), "{x}");
            assert!((c - x.cos()).abs() <= 2.0 * f64::EPSILON, "{x}");
        }
    }

    const INV_PAR: f64 = 1.0 / 0.2;
    const INV_PERP: f64 = 1.0 / 1.3;

    /// ω = R I⁻¹ Rᵀ L computed the long way, through the body frame.
    fn angular_velocity_via_body_frame(q: DQuat, l: DVec3) -> DVec3 {
        let body_l = q.inverse() * l;
        q * DVec3::new(body_l.x * INV_PAR, body_l.y * INV_PERP, body_l.z * INV_PERP)
    }

    /// The orientation of a torque-free symmetric top (I_∥ = 0.2, I_⊥ = 1.3) after time 2
    /// by `steps` drifts, against the exact motion (Landau–Lifshitz §33): the axis
    /// precesses about the fixed L at |L|/I_⊥ while the rod spins about its axis at
    /// (L·u)(1/I_∥ − 1/I_⊥). Returns the largest |q − q_exact| (sign fixed), and checks
    /// ω = R I⁻¹ Rᵀ L at every step.
    fn top_error(steps: u32) -> f64 {
        let l = DVec3::new(0.3, 1.1, -0.4);
        let q0 = DQuat::from_rotation_z(0.4) * DQuat::from_rotation_y(0.2);
        let mut rotor = Rotor {
            q: q0,
            l,
            inv_inertia_parallel: INV_PAR,
            inv_inertia_perpendicular: INV_PERP,
        };
        let spin_rate = l.dot(axis_of(q0)) * (INV_PAR - INV_PERP);
        let dt = 2.0 / steps as f64;
        let mut worst: f64 = 0.0;
        for k in 1..=steps {
            let turned = free_top(&rotor, dt);
            rotor.q = turned.q;
            let w = angular_velocity_via_body_frame(turned.q, l);
            assert!(
                (turned.w - w).length() < 1e-14 * w.length(),
                "{} vs {w}",
                turned.w
            );
            let t = k as f64 * dt;
            let exact = DQuat::from_axis_angle(l.normalize(), l.length() * INV_PERP * t)
                * q0
                * DQuat::from_rotation_x(spin_rate * t);
            let e = (turned.q - exact).length().min((turned.q + exact).length());
            worst = worst.max(e);
        }
        worst
    }

    /// Four rods turned at once give the bits of four turns, also where a lane leaves the
    /// series' range (a fast spin, a large precession) or starts off unit length, and so
    /// takes the scalar fallback while its neighbours do not.
    #[test]
    fn four_tops_turn_as_four_single_ones() {
        use crate::lanes::{F64x4, Quat, LANES, V3};
        use crate::random::RandomGeometry;
        use chute_formats::rng::SplitMix64;
        let mut rng = SplitMix64::new(5);
        for block in 0..500 {
            let rotors: [Rotor; LANES] = std::array::from_fn(|l| {
                let scale = match (block + l) % 4 {
                    0 => 1e3,
                    1 => 1e-3,
                    _ => 1.0,
                };
                let q = rng.orientation();
                Rotor {
                    q: if (block + l) % 9 == 0 { q * 1.001 } else { q },
                    l: scale * rng.vector(1.0),
                    inv_inertia_parallel: rng.range(1.0, 30.0),
                    inv_inertia_perpendicular: rng.range(0.5, 3.0),
                }
            });
            let dt = 1e-3;
            let (q, u, w) = free_tops(
                Quat::from_fn(|l| rotors[l].q),
                V3::from_fn(|l| rotors[l].l),
                (
                    F64x4::from_fn(|l| rotors[l].inv_inertia_parallel),
                    F64x4::from_fn(|l| rotors[l].inv_inertia_perpendicular),
                ),
                dt,
            );
            for (l, rotor) in rotors.iter().enumerate() {
                let one = free_top(rotor, dt);
                assert_eq!(
                    (q.lane(l), u.lane(l), w.lane(l)),
                    (one.q, one.u, one.w),
                    "{l}"
                );
            }
        }
    }

    /// The drift is the exact torque-free motion: after time 2 the orientation agrees with
    /// the closed form to round-off whether it took 10 steps of rotation angle ~0.3 or
    /// 2000 of ~1e-3 (round-off grows with the step count: 1e-13 allows ~10³ ulp).
    #[test]
    fn free_symmetric_top_is_exact_at_any_time_step() {
        for steps in [10, 2000] {
            let e = top_error(steps);
            assert!(e < 1e-13, "{steps} steps: {e}");
        }
    }
}
