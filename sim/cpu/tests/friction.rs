//! Coulomb friction of a rod lying on the flat wall of a tilted chute.

mod common;

use chute_model::engine::Engine;
use chute_model::testing::{chute_gravity, free_scene, paper_law, paper_shape, Placement};
use common::*;
use glam::DVec3;

/// A ζ = 3 rod lying on the wall y = 0 along the slope (x), at rest, gravity tilted by θ;
/// along x it cannot roll, only slide or stick.
fn rod_on_incline(theta_deg: f64, mu: f64) -> chute_model::scene::Scene {
    let shape = paper_shape(3.0);
    let law = paper_law(shape.mass(), 0.88, mu);
    let rod = Placement::at(DVec3::new(1.0, shape.radius, 1.0), DVec3::X);
    let mut scene = free_scene(vec![shape], &[(0, rod)], law, 2.0);
    scene.physics.gravity = chute_gravity(theta_deg);
    scene.physics.wall_y = Some(0.0);
    scene
}

#[test]
fn sliding_rod_accelerates_at_coulomb_rate() {
    let (theta, mu) = (35.0f64, 0.5);
    let scene = rod_on_incline(theta, mu);
    let mut e = engine(&scene);
    // 200 t_c: the normal bounce of the release decays as exp(−γ_n t/2) = e^−25.
    e.step(10_000, false).expect("settle");
    let v1 = e.state().velocities[0];
    let steps = 20_000;
    e.step(steps, false).expect("slide");
    let s = e.state();
    let a = (s.velocities[0] - v1) / (steps as f64 * scene.physics.dt);
    let t = theta.to_radians();
    let expected = t.sin() - mu * t.cos();
    // Sliding: the tangential force sits on the cap μ|F_n| at both ends and F_n balances
    // g cos θ to the decayed bounce (e^−25): relative error below 1e-6.
    assert!(
        (a.x - expected).abs() < 1e-6 * expected,
        "a = {a}, expected {expected}"
    );
    assert!(a.y.abs() < 1e-6 && a.z.abs() < 1e-9, "a = {a}");
    // Still lying on the wall: no tumbling.
    assert!((s.orientations[0] * DVec3::X).x > 1.0 - 1e-6);
}

#[test]
fn resting_rod_sticks_below_friction_angle() {
    let (theta, mu) = (20.0f64, 0.5); // tan 20° = 0.36 < μ
    let scene = rod_on_incline(theta, mu);
    let mut e = engine(&scene);
    e.step(10_000, false).expect("settle");
    let x1 = e.state().positions[0];
    e.step(50_000, false).expect("rest");
    let s = e.state();
    // The mean elastic stretch that holds the rod: ξ = m g sin θ / (2 k_t) per end.
    let shape = paper_shape(3.0);
    let xi_eq = shape.mass() * theta.to_radians().sin() / (2.0 * scene.physics.contact.k_t);
    let creep = (s.positions[0] - x1).length();
    // No creep: over 50,000 steps the rod moves less than 0.1% of that stretch.
    assert!(
        creep < 1e-3 * xi_eq,
        "creep {creep:e}, elastic stretch {xi_eq:e}"
    );
    assert!(s.velocities[0].length() < 1e-9, "v = {}", s.velocities[0]);
    // Held by two springs, one per end, that together balance the slope force:
    // k_t (ξ_0 + ξ_1) = m g sin θ (static balance once the transient has decayed).
    assert_eq!(s.springs.len(), 2);
    let total: f64 = s.springs.iter().map(|sp| sp.xi.x).sum();
    assert!(
        (total - 2.0 * xi_eq).abs() < 1e-6 * xi_eq,
        "Σξ = {total:e}, expected {:e}",
        2.0 * xi_eq
    );
}
