//! The rotation part of the drift (model.md §4), the f64 reference the CPU engine calls.
//!
//! Rods: the symmetric free-rotor splitting of Dullweber, Leimkuhler and McLachlan: the
//! body-frame angular momentum π = Rᵀ L is turned by exact rotations about body x by Δt/2,
//! y by Δt/2, z by Δt, y by Δt/2, x by Δt/2 ([`SPLITTING`]), and q is multiplied by the same
//! five rotations. World L is untouched (no torque acts during a drift). A sphere's
//! orientation has no effect on its motion and is not integrated.
//!
//! [`free_rotor_drift`] turns a block of rods stage by stage across the block: each rod's
//! five sub-rotations form one dependency chain, and interleaving the chains of several
//! rods lets them overlap in the out-of-order window. One rod is a block of one.

use glam::{DQuat, DVec3};

/// Rods per block of [`free_rotor_drift`]: enough independent rotation chains to fill the
/// out-of-order window, few enough for the block to stay in L1.
pub const ROTOR_BLOCK: usize = 16;

/// The symmetric splitting: (body axis, fraction of Δt) of each sub-rotation, in order.
pub const SPLITTING: [(usize, f64); 5] = [(0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)];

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

/// The free-rotor drift over `dt` of up to [`ROTOR_BLOCK`] rods (the first `rotors.len()`
/// entries of `out` receive the results). Every rod gets exactly the operations of a
/// block of one.
#[inline(always)]
pub fn free_rotor_drift(rotors: &[Rotor], dt: f64, out: &mut [Turned]) {
    let n = rotors.len().min(ROTOR_BLOCK);
    let mut pi = [DVec3::ZERO; ROTOR_BLOCK];
    let mut halves = [[(0.0, 1.0); 5]; ROTOR_BLOCK];
    for k in 0..n {
        pi[k] = rotors[k].q.inverse() * rotors[k].l;
    }
    // The axis of each stage is a constant (a run-time axis index cost the drift speed).
    macro_rules! stage {
        ($s:literal) => {
            for k in 0..n {
                let r = &rotors[k];
                let inv = if SPLITTING[$s].0 == 0 {
                    r.inv_inertia_parallel
                } else {
                    r.inv_inertia_perpendicular
                };
                halves[k][$s] =
                    free_rotation::<{ SPLITTING[$s].0 }>(&mut pi[k], SPLITTING[$s].1 * dt * inv);
            }
        };
    }
    stage!(0);
    stage!(1);
    stage!(2);
    stage!(3);
    stage!(4);
    for k in 0..n {
        out[k] = turned(&rotors[k], halves[k], pi[k]);
    }
}

/// The end of a rod's drift: q ← q R from the five half-angle quaternions `halves` of its
/// sub-rotations, then u and ω from the final body-frame angular momentum `pi`.
#[inline(always)]
fn turned(rotor: &Rotor, halves: [(f64, f64); 5], pi: DVec3) -> Turned {
    let [h0, h1, h2, h3, h4] = halves;
    // The half-angle quaternions compose as a tree off the chain of π,
    // ((R_x R_y)(R_z R_y)) R_x, the same product as five successive ones.
    let r = axis_product(h0, 0, h1, 1) * axis_product(h2, 2, h3, 1) * axis_quat(h4, 0);
    let q = unit(rotor.q * r);
    // π is now the body-frame angular momentum of the new orientation (world L is
    // untouched): ω = R I⁻¹ π without rotating L back into the body frame.
    let w = q * DVec3::new(
        pi.x * rotor.inv_inertia_parallel,
        pi.y * rotor.inv_inertia_perpendicular,
        pi.z * rotor.inv_inertia_perpendicular,
    );
    Turned {
        q,
        u: axis_of(q),
        w,
    }
}

/// ω = R I⁻¹ Rᵀ L for a rod of orientation q.
#[inline(always)]
pub fn rod_angular_velocity(
    q: DQuat,
    l: DVec3,
    inv_inertia_parallel: f64,
    inv_inertia_perpendicular: f64,
) -> DVec3 {
    let body_l = q.inverse() * l;
    q * DVec3::new(
        body_l.x * inv_inertia_parallel,
        body_l.y * inv_inertia_perpendicular,
        body_l.z * inv_inertia_perpendicular,
    )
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

/// The quaternion (sin(φ/2) e_axis, cos(φ/2)) of a rotation about a body axis.
#[inline(always)]
fn axis_quat((sh, ch): (f64, f64), axis: usize) -> DQuat {
    let mut v = [0.0; 3];
    v[axis] = sh;
    DQuat::from_xyzw(v[0], v[1], v[2], ch)
}

/// The product of two rotations about different body axes a then b, written out: each
/// factor has two non-zero components, so the product has four terms.
#[inline(always)]
fn axis_product((sa, ca): (f64, f64), a: usize, (sb, cb): (f64, f64), b: usize) -> DQuat {
    // (sa e_a, ca)(sb e_b, cb) = (ca sb e_b + cb sa e_a + sa sb e_a × e_b, ca cb).
    let mut v = [0.0; 3];
    v[a] = sa * cb;
    v[b] = ca * sb;
    let c = 3 - a - b;
    // e_a × e_b = +e_c for a cyclic pair (a, b, c), −e_c otherwise.
    v[c] = if (a + 1) % 3 == b { sa * sb } else { -sa * sb };
    DQuat::from_xyzw(v[0], v[1], v[2], ca * cb)
}

/// Exact flow of the free-rotor Hamiltonian term of body axis `AXIS` over the rotation
/// angle φ = `rate` π_AXIS (`rate` = time × 1/I about that axis): body angular momentum
/// π ← R_axis(−φ) π; returns (sin(φ/2), cos(φ/2)) of the quaternion R_axis(φ) the
/// orientation is multiplied by. cos φ and sin φ come from the half angle: one series per
/// sub-rotation (with the rods' chains interleaved, the drift is bound by operations, not
/// by the length of one chain).
#[inline(always)]
fn free_rotation<const AXIS: usize>(pi: &mut DVec3, rate: f64) -> (f64, f64) {
    let phi = rate * pi[AXIS];
    let (sh, ch) = sin_cos(0.5 * phi);
    let (c, s) = (ch * ch - sh * sh, 2.0 * sh * ch);
    let (a, b) = ((AXIS + 1) % 3, (AXIS + 2) % 3);
    let (pa, pb) = (pi[a], pi[b]);
    pi[a] = c * pa + s * pb;
    pi[b] = -s * pa + c * pb;
    (sh, ch)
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

    /// The axis of a torque-free symmetric top (I_∥ = 0.2, I_⊥ = 1.3) after time 2 by
    /// `steps` drifts, and its exact value: the axis precesses about the fixed L at the
    /// rate |L|/I_⊥ (Landau–Lifshitz §33).
    fn top_axis_error(steps: u32) -> f64 {
        let (inv_par, inv_perp) = (1.0 / 0.2, 1.0 / 1.3);
        let l = DVec3::new(0.3, 1.1, -0.4);
        let mut rotor = Rotor {
            q: DQuat::from_rotation_z(0.4) * DQuat::from_rotation_y(0.2),
            l,
            inv_inertia_parallel: inv_par,
            inv_inertia_perpendicular: inv_perp,
        };
        let u0 = axis_of(rotor.q);
        let dt = 2.0 / steps as f64;
        let mut out = [Turned::default()];
        for _ in 0..steps {
            free_rotor_drift(std::slice::from_ref(&rotor), dt, &mut out);
            rotor.q = out[0].q;
        }
        // ω stays R I⁻¹ Rᵀ L of the new orientation.
        let w = rod_angular_velocity(rotor.q, l, inv_par, inv_perp);
        assert!((out[0].w - w).length() < 1e-12 * w.length());
        let exact = DQuat::from_axis_angle(l.normalize(), l.length() * inv_perp * 2.0) * u0;
        (out[0].u - exact).length()
    }

    /// The splitting is second order: the axis error after a fixed time falls 4× when Δt
    /// halves (3.5–4.5 allows the next order), and it is below 1e-8 at the ~1e-3 rotation
    /// angle per step of a chute run.
    #[test]
    fn free_symmetric_top_precesses_about_l_to_second_order() {
        let (coarse, fine) = (top_axis_error(1000), top_axis_error(2000));
        assert!(fine < 1e-8, "{fine}");
        let order = coarse / fine;
        assert!((3.5..4.5).contains(&order), "{coarse} / {fine} = {order}");
    }
}
