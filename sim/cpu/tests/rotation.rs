//! Free rigid-body rotation and the sphere limit of rods.

mod common;

use chute_model::engine::Engine;
use chute_model::scene::Shape;
use chute_model::testing::{free_scene, paper_law, paper_shape, Placement};
use common::*;
use glam::DVec3;

/// Largest relative energy error and angular momentum error of a free ζ = 3 rod tumbling
/// about a non-principal axis for `steps` steps of `dt`.
fn tumble(dt: f64, steps: u64) -> (f64, f64) {
    let rod = Placement::at(DVec3::splat(1.0), DVec3::new(1.0, 0.2, -0.3))
        .spinning(DVec3::new(2.0, 5.0, -1.0));
    let shape = paper_shape(3.0);
    let mut scene = free_scene(
        vec![shape.clone()],
        &[(0, rod)],
        paper_law(shape.mass(), 0.88, 0.5),
        2.0,
    );
    scene.physics.dt = dt;
    let mut e = engine(&scene);
    let (k0, l0) = (kinetic(&mut e), angular_momentum(&scene, &mut e));
    let (mut dk, mut dl): (f64, f64) = (0.0, 0.0);
    for _ in 0..steps / 100 {
        e.step(100, false).expect("step");
        dk = dk.max((kinetic(&mut e) / k0 - 1.0).abs());
        dl = dl.max((angular_momentum(&scene, &mut e) - l0).length() / l0.length());
    }
    (dk, dl)
}

#[test]
fn free_tumbling_rod_conserves_energy_and_angular_momentum() {
    // Δt = 2e-3 turns the rod by ~0.01 rad per step (|ω| ≈ 5.5), 10⁵ steps ≈ 90 turns.
    let (dk, dl) = tumble(2e-3, 100_000);
    // The drift leaves the world angular momentum unchanged: round-off only.
    assert!(dl < 1e-12, "ΔL/L = {dl:e}");
    // The drift is the exact torque-free motion of the symmetric top (model.md §4), so the
    // energy is kept to round-off too (measured 4e-14 over 10⁵ steps; a second-order
    // splitting gave 1.4e-6 here), at this Δt and at twice it.
    assert!(dk < 1e-12, "ΔK/K = {dk:e}");
    let (dk_double, _) = tumble(4e-3, 50_000);
    assert!(dk_double < 1e-12, "ΔK/K = {dk_double:e} at 2Δt");
}

/// Post-collision velocities and angular velocities of an oblique frictional collision of
/// two equal particles of shape `shape` (axes `u_a`, `u_b`), impact parameter `b` (in r).
fn oblique(shape: &Shape, u_a: DVec3, u_b: DVec3, b: f64) -> [DVec3; 4] {
    let r = shape.radius;
    let law = paper_law(paper_shape(1.0).mass(), 0.88, 0.5);
    let a = Placement::at(DVec3::new(1.0 - 1.2 * r, 1.0, 1.0), u_a)
        .moving(DVec3::new(0.3, 0.0, 0.0))
        .spinning(DVec3::new(0.0, 0.0, 4.0));
    let p = Placement::at(DVec3::new(1.0 + 1.2 * r, 1.0 + b * r, 1.0), u_b)
        .moving(DVec3::new(-0.3, 0.0, 0.0));
    let scene = free_scene(vec![shape.clone()], &[(0, a), (0, p)], law, 2.0);
    let mut e = engine(&scene);
    assert!(collide(&mut e, 100_000) > 0, "no collision");
    let s = e.state();
    [
        s.velocities[0],
        s.velocities[1],
        s.angular_velocities[0] * r,
        s.angular_velocities[1] * r,
    ]
}

#[test]
fn nearly_spherical_rods_behave_like_spheres() {
    let rod = paper_shape(1.01);
    let sphere = Shape {
        radius: rod.radius,
        core_length: 0.0,
        density: rod.density,
    };
    for (k, (u_a, u_b, b)) in [
        (DVec3::X, DVec3::X, 0.0),
        (DVec3::X, DVec3::Y, 0.5),
        (DVec3::Y, DVec3::Z, 1.0),
        (DVec3::new(1.0, 1.0, 0.0), DVec3::new(0.0, 1.0, 1.0), 1.5),
    ]
    .into_iter()
    .enumerate()
    {
        let with_rods = oblique(&rod, u_a, u_b, b);
        let with_spheres = oblique(&sphere, u_a, u_b, b);
        for (x, y) in with_rods.iter().zip(&with_spheres) {
            // The ζ = 1.01 core is L_c = 0.0198 r long: 1.5% more mass and lever arms
            // shifted by up to L_c/2, so outcomes differ by O(L_c/r) ≈ 2% of the impact
            // speed 0.6; allow 3%.
            assert!(
                (*x - *y).length() < 0.03 * 0.6,
                "case {k}: rod {x} vs sphere {y}"
            );
        }
    }
}
