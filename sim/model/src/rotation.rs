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
    let (l, inv_par, inv_perp) = (
        rotor.l,
        rotor.inv_inertia_parallel,
        rotor.inv_inertia_perpendicular,
    );
    let spin_rate = l.dot(axis_of(rotor.q)) * (inv_par - inv_perp);
    let (s, c) = sin_cos(0.5 * dt * spin_rate);
    let spin = DQuat::from_xyzw(s, 0.0, 0.0, c);
    let precession = rotation_by(dt * inv_perp * l);
    let q = unit(precession * rotor.q * spin);
    let u = axis_of(q);
    Turned {
        q,
        u,
        w: top_angular_velocity(l, u, inv_par, inv_perp),
    }
}

/// ω = R I⁻¹ Rᵀ L of a symmetric top with axis u: L/I_⊥ + (L·u)(1/I_∥ − 1/I_⊥) u.
#[inline(always)]
pub fn top_angular_velocity(l: DVec3, u: DVec3, inv_par: f64, inv_perp: f64) -> DVec3 {
    inv_perp * l + (l.dot(u) * (inv_par - inv_perp)) * u
}

/// The body x axis q x̂ of a unit quaternion, from the rotation matrix's first column.
#[inline(always)]
pub fn axis_of(q: DQuat) -> DVec3 {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    DVec3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y + w * z),
        2.0 * (x * z - w * y),
    )
}

/// q scaled to unit length. A quaternion that was unit before one rotation by a unit
/// quaternion is off by ε = |q|² − 1 ~ 1e-16: one Newton step for 1/|q|, (3 − |q|²)/2,
/// is then exact to 3ε²/8 < 1e-33, round-off of the true normalisation, without its square
/// root and division (both on the drift's dependency chain). Anything further from unit
/// is normalised in full.
#[inline(always)]
fn unit(q: DQuat) -> DQuat {
    let n2 = q.length_squared();
    if (n2 - 1.0).abs() < 1e-9 {
        q * (1.5 - 0.5 * n2)
    } else {
        q.normalize()
    }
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
fn sin_series(x2: f64) -> f64 {
    let x4 = x2 * x2;
    let low = 1.0 - x2 * (1.0 / 6.0);
    let mid = 1.0 / 120.0 - x2 * (1.0 / 5040.0);
    low + x4 * (mid + x4 * (1.0 / 362_880.0))
}

/// cos(x) from x² by its Taylor series to x¹⁰, in Estrin's form as [`sin_series`].
#[inline(always)]
fn cos_series(x2: f64) -> f64 {
    let x4 = x2 * x2;
    let low = 1.0 - x2 * 0.5;
    let mid = 1.0 / 24.0 - x2 * (1.0 / 720.0);
    let high = 1.0 / 40_320.0 - x2 * (1.0 / 3_628_800.0);
    low + x4 * (mid + x4 * high)
}

/// (sin x, cos x).
#[inline(always)]
fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() < SERIES_ANGLE {
        let x2 = x * x;
        (x * sin_series(x2), cos_series(x2))
    } else {
        x.sin_cos()
    }
}

/// Unit quaternion of the rotation by the vector `v` (angle |v| about v/|v|): exp(v/2),
/// with sin(|v|/2)/|v| from its series at small angles, so no division by |v| → 0.
#[inline(always)]
fn rotation_by(v: DVec3) -> DQuat {
    let angle2 = v.length_squared();
    if angle2 < SERIES_ANGLE * SERIES_ANGLE {
        let h2 = 0.25 * angle2;
        // sin(h)/h with h = |v|/2, and cos h.
        let (sinc, cos) = (sin_series(h2), cos_series(h2));
        let xyz = 0.5 * sinc * v;
        DQuat::from_xyzw(xyz.x, xyz.y, xyz.z, cos)
    } else {
        DQuat::from_scaled_axis(v)
    }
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
