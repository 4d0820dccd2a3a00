//! Degenerate geometry, deep overlaps, mixed sizes, a single particle.

mod common;

use chute_model::engine::{ContactRecord, Engine, EngineError};
use chute_model::scene::{Scene, Shape};
use chute_model::testing::{
    free_scene, paper_law, paper_shape, two_particles, Placement, PAPER_LENGTH,
};
use common::*;
use glam::DVec3;

/// Contacts of a static configuration: one step of Δt = 1e-6 t_c, so that nothing moves
/// or turns beyond relative round-off (1e-12 (ω Δt)²), with the guard raised so that deep
/// overlaps can be inspected.
fn first_contacts(mut scene: Scene) -> (Vec<ContactRecord>, f64) {
    scene.physics.overlap_stop = 10.0;
    scene.physics.dt = 1e-6 * scene.physics.contact_time();
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    let c = e.contacts();
    for r in &c {
        assert!(r.force.is_finite() && r.point.is_finite(), "{r:?}");
    }
    let s = e.state();
    assert!(s
        .positions
        .iter()
        .chain(&s.velocities)
        .chain(&s.angular_velocities)
        .all(|v| v.is_finite()));
    (c, e.take_max_overlap())
}

/// Two ζ = 3 rods, elastic and frictionless, so that a static contact force is k_n δ n
/// exactly (no dashpot or spring acting on the velocities of the first half step).
fn rods(a: Placement, b: Placement) -> Scene {
    two_particles(3.0, 3.0, 1.0, 0.0, a, b)
}

#[test]
fn exactly_parallel_and_antiparallel_rods() {
    let shape = paper_shape(3.0);
    let r = shape.radius;
    let h = 0.5 * shape.core_length;
    for axis_b in [DVec3::Z, -DVec3::Z] {
        // Side by side, j shifted along the axis by h/2: overlap interval [−h/2, h] in
        // i's frame, midpoint z = h/4 from i's centre.
        let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
        let b = Placement::at(DVec3::new(1.0 + 1.9 * r, 1.0, 1.0 + 0.5 * h), axis_b);
        let (c, overlap) = first_contacts(rods(a, b));
        assert_eq!(c.len(), 1);
        let f = c[0].force;
        // The normal is x exactly: no y or z component beyond round-off of the force.
        assert!(
            f.x < 0.0 && f.y.abs() < 1e-9 * f.length() && f.z.abs() < 1e-9 * f.length(),
            "{f}"
        );
        assert!(
            (c[0].point.z - (1.0 + 0.25 * h)).abs() < 1e-12,
            "point {}",
            c[0].point
        );
        assert!((overlap - 0.1).abs() < 1e-9, "overlap {overlap}");
    }
}

#[test]
fn crossing_axes_with_zero_distance() {
    for (offset, expected) in [
        (DVec3::new(0.0, 0.0, 1e-13), DVec3::Z),
        (DVec3::new(0.0, 0.0, -1e-13), -DVec3::Z),
        (DVec3::ZERO, DVec3::Z),
    ] {
        // Cores cross through each other: |d| = 0, n = ±normalize(u_i × u_j) = ±z.
        let a = Placement::at(DVec3::splat(1.0) + offset, DVec3::X);
        let b = Placement::at(DVec3::splat(1.0), DVec3::Y);
        let (c, overlap) = first_contacts(rods(a, b));
        assert_eq!(c.len(), 1);
        let n = c[0].force.normalize();
        assert!((n - expected).length() < 1e-9, "offset {offset}: n {n}");
        // δ = 2r: overlap ratio 2, finite forces, reported.
        assert!((overlap - 2.0).abs() < 1e-9, "{overlap}");
    }
}

#[test]
fn collinear_rods_end_to_end_and_overlapping() {
    let shape = paper_shape(3.0);
    let (r, l) = (shape.radius, shape.length());
    // Tip to tip with overlap 0.05 r: force along the common axis, k_n δ.
    let a = Placement::at(DVec3::splat(1.0), DVec3::X);
    let b = Placement::at(DVec3::new(1.0 + l - 0.05 * r, 1.0, 1.0), DVec3::X);
    let scene = rods(a, b);
    let k_n = scene.physics.contact.k_n;
    let (c, _) = first_contacts(scene);
    assert_eq!(c.len(), 1);
    let f = c[0].force;
    assert!(
        f.y.abs() < 1e-12 * f.length() && f.z.abs() < 1e-12 * f.length(),
        "{f}"
    );
    assert!((-f.x - k_n * 0.05 * r).abs() < 1e-9 * k_n * 0.05 * r, "{f}");
    // Cores overlapping on one line (d = 0 and parallel): n falls back to x_i − x_j.
    let b = Placement::at(
        DVec3::new(1.0 + 0.5 * shape.core_length, 1.0, 1.0),
        DVec3::X,
    );
    let (c, overlap) = first_contacts(rods(a, b));
    assert_eq!(c.len(), 1);
    assert!(c[0].force.x < 0.0 && c[0].force.normalize().x < -1.0 + 1e-12);
    assert!((overlap - 2.0).abs() < 1e-9);
}

#[test]
fn sphere_limits_zeta_one_and_one_plus_1e_6() {
    // ζ = 1 exactly is a sphere (L_c = 0, no division by it); ζ = 1 + 1e-6 a rod with a
    // core of 2e-6 r: the same head-on restitution as spheres to O(L_c/r).
    let restitution = |zeta: f64| {
        let s = paper_shape(zeta);
        let a = Placement::at(DVec3::splat(1.0), DVec3::new(0.3, 1.0, 0.2))
            .moving(DVec3::new(0.1, 0.0, 0.0));
        let b = Placement::at(DVec3::new(1.0 + 2.01 * s.radius, 1.0, 1.0), DVec3::Z)
            .moving(DVec3::new(-0.1, 0.0, 0.0));
        let scene = two_particles(zeta, zeta, 0.88, 0.5, a, b);
        assert_eq!(scene.physics.shapes[0].is_sphere(), zeta == 1.0);
        let mut e = engine(&scene);
        assert!(collide(&mut e, 10_000) > 0);
        let st = e.state();
        assert!(st.angular_velocities.iter().all(|w| w.is_finite()));
        (st.velocities[1] - st.velocities[0]).x / 0.2
    };
    let (sphere, near) = (restitution(1.0), restitution(1.0 + 1e-6));
    assert!((sphere - 0.88).abs() < 0.01 * 0.88, "{sphere}");
    assert!((near - sphere).abs() < 1e-5, "{near} vs {sphere}");
}

#[test]
fn deep_overlaps_are_finite_and_reported() {
    for zeta in [1.0, 3.0] {
        let s = paper_shape(zeta);
        for depth in [0.1, 0.5] {
            let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
            let b = Placement::at(
                DVec3::new(1.0 + (2.0 - depth) * s.radius, 1.0, 1.0),
                DVec3::Z,
            );
            let (c, overlap) = first_contacts(two_particles(zeta, zeta, 0.88, 0.5, a, b));
            assert_eq!(c.len(), 1);
            assert!(
                (overlap - depth).abs() < 1e-9 * depth,
                "ζ {zeta}: {overlap} vs {depth}"
            );
        }
    }
    // Beyond the guard the engine stops with a blow-up naming the remedy.
    let s = paper_shape(1.0);
    let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
    let b = Placement::at(DVec3::new(1.0 + 1.0 * s.radius, 1.0, 1.0), DVec3::Z);
    let scene = two_particles(1.0, 1.0, 0.88, 0.5, a, b)
        .validate()
        .expect("valid");
    match chute_cpu::CpuEngine::new(&scene) {
        Err(EngineError::BlowUp { message, .. }) => {
            assert!(message.contains("time step"), "{message}")
        }
        other => panic!("expected a blow-up, got {:?}", other.err()),
    }
}

#[test]
fn rods_of_very_different_lengths() {
    // A long rod (l = 4/8, ζ = 8) and short spheres and rods (l = 1/8) around it.
    let long = Shape::from_aspect_ratio(4.0 * PAPER_LENGTH, 8.0, 2500.0);
    let shapes = vec![long.clone(), paper_shape(1.0), paper_shape(3.0)];
    let mut particles = vec![(0u16, Placement::at(DVec3::splat(1.0), DVec3::X))];
    for k in 0..6 {
        let x = 1.0 - 0.2 + 0.08 * k as f64;
        let y = 1.0 + long.radius + 0.98 * shapes[1 + k % 2].radius;
        particles.push((
            (1 + k % 2) as u16,
            Placement::at(DVec3::new(x, y, 1.0), DVec3::Z),
        ));
    }
    let scene = free_scene(
        shapes,
        &particles,
        paper_law(paper_shape(3.0).mass(), 0.88, 0.5),
        2.0,
    );
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    // Every short particle touches the long one, wherever along it (the cell size follows
    // the longest particle).
    let touching: std::collections::BTreeSet<u32> = e
        .contacts()
        .iter()
        .filter(|c| c.i == 0)
        .map(|c| c.j)
        .collect();
    assert_eq!(touching.len(), 6, "{:?}", e.contacts());
    e.step(2000, false).expect("runs");
}

#[test]
fn single_particle_falls_exactly() {
    // One sphere, no contacts: velocity Verlet is exact for constant gravity.
    let p = Placement::at(DVec3::new(1.0, 1.0, 1.0), DVec3::X).moving(DVec3::new(0.1, 0.2, 0.0));
    let shape = paper_shape(1.0);
    let mut scene = free_scene(
        vec![shape.clone()],
        &[(0, p)],
        paper_law(shape.mass(), 0.88, 0.5),
        2.0,
    );
    scene.physics.gravity = DVec3::new(0.3, -1.0, 0.0);
    let mut e = engine(&scene);
    e.step(1000, true).expect("step");
    let t = 1000.0 * scene.physics.dt;
    let expected = p.position + p.velocity * t + 0.5 * scene.physics.gravity * t * t;
    let s = e.state();
    assert!(
        (s.positions[0] - expected).length() < 1e-12,
        "{} vs {expected}",
        s.positions[0]
    );
    assert!(e.contacts().is_empty());
    assert!((s.time - t).abs() < 1e-15 && s.step == 1000);
}
