//! Binary collisions: restitution, contact duration, conservation laws, continuity through
//! the parallel configuration.

mod common;

use chute_model::engine::Engine;
use chute_model::random::RandomGeometry;
use chute_model::testing::{two_particles, Placement};
use common::*;
use glam::DVec3;

/// Head-on collision of two equal particles at relative speed 2 v0 along x; returns
/// (measured restitution, contact steps, Δt, t_c).
fn head_on(zeta: f64, e_n: f64, a_axis: DVec3, dt_fraction: f64) -> (f64, u64, f64, f64) {
    let shape = chute_model::testing::paper_shape(zeta);
    // Gap along x between the surfaces: rods side by side (axis ⟂ x) or spheres.
    let half_extent = if a_axis.x.abs() > 0.5 {
        0.5 * shape.length()
    } else {
        shape.radius
    };
    let gap = 0.01 * shape.radius;
    let v0 = 0.1;
    let a = Placement::at(DVec3::new(1.0 - half_extent - gap, 1.0, 1.0), a_axis)
        .moving(DVec3::new(v0, 0.0, 0.0));
    let b = Placement::at(DVec3::new(1.0 + half_extent + gap, 1.0, 1.0), a_axis)
        .moving(DVec3::new(-v0, 0.0, 0.0));
    let mut scene = two_particles(zeta, zeta, e_n, 0.0, a, b);
    let t_c = scene.physics.contact_time();
    scene.physics.dt = t_c * dt_fraction;
    let mut e = engine(&scene);
    let steps = collide(&mut e, (10.0 / dt_fraction) as u64 + 1000);
    let s = e.state();
    let v_rel = (s.velocities[0] - s.velocities[1]).x;
    (-v_rel / (2.0 * v0), steps, scene.physics.dt, t_c)
}

/// The largest error the discretisation allows: the last step of the contact may miss up
/// to one step of the exit dashpot impulse γ_n m_r v Δt, so |e − e_n| ≤ γ_n Δt to first
/// order (10% margin for the second-order terms). It vanishes linearly with Δt.
fn restitution_bound(dt: f64, t_c: f64) -> f64 {
    let gamma_n = -2.0 * 0.88f64.ln() / t_c;
    1.1 * gamma_n * dt
}

#[test]
fn restitution_and_contact_time_spheres_and_rods() {
    // Spheres, rods side by side (axis ⟂ motion), rods tip to tip (collinear, axis ∥ motion).
    for (zeta, axis) in [
        (1.0, DVec3::X),
        (3.0, DVec3::Z),
        (3.0, DVec3::X),
        (1.5, DVec3::Y),
    ] {
        let (e, steps, dt, t_c) = head_on(zeta, 0.88, axis, 1.0 / 50.0);
        assert!(
            (e - 0.88).abs() < 0.01 * 0.88,
            "ζ {zeta} axis {axis}: e = {e}"
        );
        // The contact is counted in whole steps: its duration is t_c within one step.
        let duration = steps as f64 * dt;
        assert!(
            (duration - t_c).abs() <= dt * (1.0 + 1e-9),
            "ζ {zeta}: duration {duration} vs {t_c}"
        );
        for fraction in [1.0 / 25.0, 1.0 / 100.0, 1.0 / 200.0, 1.0 / 400.0] {
            let (e, steps, dt, t_c) = head_on(zeta, 0.88, axis, fraction);
            let bound = restitution_bound(dt, t_c);
            assert!(
                (e - 0.88).abs() <= bound,
                "ζ {zeta} Δt = t_c/{}: e = {e}, bound {bound}",
                1.0 / fraction
            );
            assert!((steps as f64 * dt - t_c).abs() <= dt * (1.0 + 1e-9));
        }
    }
}

/// 24 rod–rod configurations, none spinning through the parallel one (see
/// `spinning_through_parallel_energy_converges_first_order`): (axis i, axis j, direction from i to j, spin of i).
fn configurations() -> Vec<(DVec3, DVec3, DVec3, DVec3)> {
    let (x, y, z) = (DVec3::X, DVec3::Y, DVec3::Z);
    let mut v = vec![
        (z, z, x, DVec3::ZERO),                          // parallel, side by side
        (z, -z, x, DVec3::ZERO),                         // antiparallel
        (z, y, x, DVec3::ZERO),                          // crossing at 90°
        (x, z, x, DVec3::ZERO),                          // tip to side (T)
        (x, x, x, DVec3::ZERO),                          // tip to tip, collinear
        (x, -x, x, DVec3::ZERO),                         // tip to tip, antiparallel
        (x, x, (z + 0.3 * x).normalize(), DVec3::ZERO),  // parallel, staggered overlap
        (x, (x + y).normalize(), y, DVec3::ZERO),        // crossing at 45°
        (x, (x + 1e-7 * y).normalize(), z, DVec3::ZERO), // almost parallel
    ];
    let mut rng = chute_model::testing::SplitMix64::new(11);
    while v.len() < 24 {
        let u_i = rng.orientation() * DVec3::X;
        let u_j = rng.orientation() * DVec3::X;
        let dir = (rng.orientation() * DVec3::X).normalize();
        v.push((u_i, u_j, dir, rng.vector(5.0)));
        // A random pair is never within 1e-3 rad of parallel (probability ~1e-6).
    }
    v
}

/// A rod spinning through the parallel configuration while in contact: the closest-point
/// model puts the contact point at one end, the midpoint, then the other end, so the
/// torque is discontinuous there (the force is not) and the integration error of the
/// energy is first order in Δt instead of second.
#[test]
fn spinning_through_parallel_energy_converges_first_order() {
    let shape = chute_model::testing::paper_shape(3.0);
    let centre = DVec3::splat(1.0);
    let a = Placement::at(centre, DVec3::Z)
        .moving(DVec3::new(0.2, 0.0, 0.0))
        .spinning(DVec3::new(0.0, 3.0, 0.0));
    let b = Placement::at(
        centre + DVec3::new(2.002 * shape.radius, 0.0, 0.0),
        DVec3::Z,
    )
    .moving(DVec3::new(-0.2, 0.0, 0.0));
    let base = two_particles(3.0, 3.0, 1.0, 0.0, a, b);
    let errors: Vec<f64> = [1.0, 0.1, 0.01]
        .iter()
        .map(|&f| {
            let mut scene = base.clone();
            scene.physics.dt *= f;
            let mut e = engine(&scene);
            let k0 = kinetic(&mut e);
            assert!(collide(&mut e, 2_000_000) > 0);
            (kinetic(&mut e) / k0 - 1.0).abs()
        })
        .collect();
    // Measured 7.8e-2, 3.4e-3, 5.9e-4: each tenfold smaller Δt must gain at least a factor 4
    // (first order gives 10, a non-converging scheme 1), and the finest must be below 1e-3.
    assert!(
        errors[1] < errors[0] / 4.0 && errors[2] < errors[1] / 4.0,
        "{errors:?}"
    );
    assert!(errors[2] < 1e-3, "{errors:?}");
}

/// Collides rod pairs in every configuration; returns the relative changes of linear
/// momentum, angular momentum and kinetic energy of each.
fn collide_configurations(zeta: f64, e_n: f64, mu: f64) -> Vec<(f64, f64, f64)> {
    let shape = chute_model::testing::paper_shape(zeta);
    configurations()
        .into_iter()
        .map(|(u_i, u_j, dir, spin)| {
            let s = touching_distance(&shape, u_i, &shape, u_j, dir) + 0.002 * shape.radius;
            let centre = DVec3::splat(1.0);
            let v0 = 0.2 * dir;
            let a = Placement::at(centre, u_i).moving(v0).spinning(spin);
            let b = Placement::at(centre + s * dir, u_j).moving(-v0);
            let scene = two_particles(zeta, zeta, e_n, mu, a, b);
            let mut e = engine(&scene);
            let (p0, l0, k0) = (
                momentum(&scene, &mut e),
                angular_momentum(&scene, &mut e),
                kinetic(&mut e),
            );
            let steps = collide(&mut e, 20_000);
            assert!(steps > 0, "configuration {u_i} {u_j} {dir}: no contact");
            let (p1, l1, k1) = (
                momentum(&scene, &mut e),
                angular_momentum(&scene, &mut e),
                kinetic(&mut e),
            );
            let m = shape.mass();
            let p_scale = m * 0.2;
            let l_scale = p_scale * (centre.length() + shape.length());
            (
                (p1 - p0).length() / p_scale,
                (l1 - l0).length() / l_scale,
                (k1 - k0) / k0,
            )
        })
        .collect()
}

#[test]
fn rod_collisions_conserve_momentum_and_elastic_energy() {
    for (zeta, mu, e_n) in [(3.0, 0.0, 1.0), (3.0, 0.5, 0.88), (1.5, 0.5, 1.0)] {
        for (k, (dp, dl, dk)) in collide_configurations(zeta, e_n, mu)
            .into_iter()
            .enumerate()
        {
            println!("ζ {zeta} μ {mu} e {e_n} #{k}: dp {dp:e} dl {dl:e} dK {dk:e}");
            // Each pair force enters i and j with opposite signs and the torques are the
            // lever arms of the same force: exact up to round-off of ~10³ summed steps.
            assert!(dp < 1e-12 && dl < 1e-12, "#{k}: dp {dp:e} dl {dl:e}");
            // Velocity Verlet conserves energy to O((Δt ω)²) over a collision:
            // (π/50)² ≈ 4e-3 is the scale; measured errors stay below 7e-4.
            if e_n == 1.0 && mu == 0.0 {
                assert!(dk.abs() < 2e-3, "#{k}: dK/K {dk:e}");
            } else if e_n == 1.0 {
                // An undamped tangential spring stores and returns energy; sliding only
                // dissipates: no gain beyond the integration error.
                assert!(dk < 2e-3, "#{k}: friction gained energy {dk:e}");
            } else {
                assert!(dk < 0.0, "#{k}: dissipative contact gained energy {dk:e}");
            }
        }
    }
}

#[test]
fn force_is_continuous_through_parallel() {
    // Two parallel rods side by side overlapping by δ0; rod j tilted by ε in the plane of
    // its axis and the normal. The overlap then changes by at most h |ε| (one end moves by
    // h sin ε), so |F(ε) − F(0)| ≤ k_n h |ε| plus round-off, and F(ε) → F(0).
    let shape = chute_model::testing::paper_shape(3.0);
    let h = 0.5 * shape.core_length;
    let delta0 = 0.01 * shape.radius;
    let force = |eps: f64| {
        let axis_j = DVec3::new(eps.sin(), 0.0, eps.cos());
        let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
        let b = Placement::at(
            DVec3::new(1.0 + 2.0 * shape.radius - delta0, 1.0, 1.0),
            axis_j,
        );
        let scene = two_particles(3.0, 3.0, 1.0, 0.0, a, b);
        let mut e = engine(&scene);
        e.step(1, true).expect("step");
        let c = e.contacts();
        assert_eq!(c.len(), 1);
        (c[0].force, scene.physics.contact.k_n)
    };
    let (f0, k_n) = force(0.0);
    for eps in [1e-9, 1e-7, 1e-5, 1e-3, -1e-9, -1e-7, -1e-5, -1e-3] {
        let (f, _) = force(eps);
        let bound = k_n * h * eps.abs() * 1.01 + 1e-9 * f0.length();
        assert!(
            (f - f0).length() <= bound,
            "ε {eps}: |ΔF| {} > {bound}",
            (f - f0).length()
        );
    }
}
