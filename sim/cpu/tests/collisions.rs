//! Binary collisions: restitution, contact duration, conservation laws, continuity through
//! the parallel configuration.

mod common;

use chute_model::engine::Engine;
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
    let t_c = scene.contact_time();
    scene.dt = t_c * dt_fraction;
    let mut e = engine(&scene);
    let steps = collide(&mut e, (10.0 / dt_fraction) as u64 + 1000);
    let s = e.state();
    let v_rel = (s.velocities[0] - s.velocities[1]).x;
    (-v_rel / (2.0 * v0), steps, scene.dt, t_c)
}

#[test]
fn sphere_restitution_and_contact_time() {
    let (e, steps, dt, t_c) = head_on(1.0, 0.88, DVec3::X, 1.0 / 50.0);
    println!("e = {e}, contact {} vs t_c {t_c}", steps as f64 * dt);
    assert!((e - 0.88).abs() < 0.01 * 0.88, "e = {e}");
    assert!(
        (steps as f64 * dt - t_c).abs() <= 1.5 * dt,
        "duration {} vs {t_c}",
        steps as f64 * dt
    );
}
