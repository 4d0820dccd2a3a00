//! The plan follows the effects; tangential springs survive neighbour-list rebuilds.

mod common;

use chute_model::engine::Engine;
use chute_model::testing::{dense_packing, free_scene, paper_law, paper_shape, Placement};
use common::*;
use glam::DVec3;

#[test]
fn plan_follows_effects() {
    let frictionless = engine(&dense_packing(50, 1.0, false, 1));
    let plan = frictionless.plan();
    assert_eq!(plan.backend, "cpu");
    assert!(!plan.effects.friction && !plan.effects.rotation && !plan.effects.rods);
    assert!(!plan.has_tangential_state(), "{:?}", plan.buffers);
    assert!(
        plan.buffers.iter().all(|b| !b.name.contains("torque")),
        "{:?}",
        plan.buffers
    );
    assert!(plan
        .stages
        .iter()
        .all(|s| !s.contains("tangential") && !s.contains("segment")));
    assert!((plan.dt - plan.contact_time / 50.0).abs() < 1e-18);
    let mut frictionless = frictionless;
    frictionless.step(100, false).expect("step");
    assert!(frictionless.state().springs.is_empty());

    let rods = engine(&dense_packing(50, 3.0, true, 1));
    let plan = rods.plan();
    assert!(plan.effects.friction && plan.effects.rotation && plan.effects.rods);
    assert!(plan.has_tangential_state());
    assert!(plan
        .stages
        .iter()
        .any(|s| s.contains("segment–segment") && s.contains("tangential")));
    assert!(plan.total_bytes() > 0);
}

/// Under vertical gravity, rod A (ζ = 3, along x) lies across two fixed base spheres and
/// slides along its axis; rod B lies across A (along z) and slides along its own axis:
/// one sliding particle–particle contact and two sliding base contacts.
fn sliding_pair() -> chute_model::scene::Scene {
    let shape = paper_shape(3.0);
    let r = shape.radius;
    let big = 0.5 * chute_model::testing::PAPER_LENGTH;
    let a = Placement::at(DVec3::new(1.0, 2.0 * big + r, 1.0), DVec3::X)
        .moving(DVec3::new(0.05, 0.0, 0.0));
    let b = Placement::at(DVec3::new(1.0, 2.0 * big + 3.0 * r, 1.0), DVec3::Z)
        .moving(DVec3::new(0.0, 0.0, 0.05));
    let mut scene = free_scene(
        vec![shape.clone()],
        &[(0, a), (0, b)],
        paper_law(shape.mass(), 0.88, 0.5),
        2.0,
    );
    scene.physics.gravity = DVec3::new(0.0, -1.0, 0.0);
    scene.base = [-0.3, 0.3]
        .iter()
        .map(|&dx| chute_model::scene::BaseSphere {
            centre: DVec3::new(1.0 + dx * chute_model::testing::PAPER_LENGTH, big, 1.0),
            radius: big,
        })
        .collect();
    scene
}

#[test]
fn spring_survives_forced_rebuild() {
    let scene = sliding_pair();
    let mut plain = engine(&scene);
    let mut rebuilt = engine(&scene);
    plain.step(200, false).expect("step");
    rebuilt.step(200, false).expect("step");
    let before = rebuilt.state().springs;
    // Rod–rod, and rod A on both base spheres, all sliding.
    assert_eq!(before.len(), 3, "{before:?}");
    assert!(before.iter().any(|s| s.i == 0 && s.j == 1));
    let builds = rebuilt.neighbour_builds();
    rebuilt.rebuild_neighbours();
    assert_eq!(rebuilt.neighbour_builds(), builds + 1);
    assert_eq!(rebuilt.state().springs, before, "ξ changed in the rebuild");
    // And the run goes on exactly as without the rebuild.
    plain.step(200, false).expect("step");
    rebuilt.step(200, false).expect("step");
    assert_eq!(plain.state(), rebuilt.state());
}

#[test]
fn state_round_trip_continues_the_run() {
    // Export a state with open springs and load it into a fresh engine: the springs come
    // back exactly, and the run continues as the original does except for the dashpot of
    // the first force evaluation, which sees the full-step velocity instead of the
    // half-step one: a force difference γ m (Δt/2) g, i.e. after 100 more steps a
    // displacement of about γ (Δt/2) g Δt · 100 Δt (1.6e-8 r here; measured 1.3e-8 r).
    let scene = sliding_pair();
    let mut a = engine(&scene);
    a.step(200, false).expect("step");
    let s = a.state();
    let mut b = engine(&scene);
    b.set_state(&s);
    assert_eq!(b.state().springs, s.springs);
    let loaded = b.state();
    assert_eq!(
        (&loaded.positions, &loaded.orientations, &loaded.velocities),
        (&s.positions, &s.orientations, &s.velocities)
    );
    // ω goes through L = R I Rᵀ ω and back: round-off only.
    for (w, w0) in loaded.angular_velocities.iter().zip(&s.angular_velocities) {
        assert!((*w - *w0).length() < 1e-14 * w0.length().max(1.0));
    }
    a.step(100, false).expect("step");
    b.step(100, false).expect("step");
    let (sa, sb) = (a.state(), b.state());
    let dt = scene.physics.dt;
    let estimate =
        scene.physics.contact.gamma_n * 0.5 * dt * scene.physics.gravity.length() * dt * 100.0 * dt;
    for i in 0..2 {
        let d = (sa.positions[i] - sb.positions[i]).length();
        assert!(
            d < 5.0 * estimate,
            "particle {i}: {d:e} vs estimate {estimate:e}"
        );
    }
    assert_eq!(sa.step, sb.step);
}
