//! Helpers shared by the CPU engine tests.
#![allow(dead_code)]

use chute_cpu::CpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use glam::DVec3;

/// Engine for a scene that must be valid.
pub fn engine(scene: &Scene) -> CpuEngine {
    CpuEngine::new(&scene.clone().validate().expect("valid scene")).expect("engine starts")
}

/// Linear momentum Σ m v.
pub fn momentum(scene: &Scene, e: &mut CpuEngine) -> DVec3 {
    let s = e.state();
    (0..scene.len())
        .map(|i| scene.shape_of(i).mass() * s.velocities[i])
        .sum()
}

/// Angular momentum about the origin Σ m x × v + R I Rᵀ ω (non-periodic scenes).
pub fn angular_momentum(scene: &Scene, e: &mut CpuEngine) -> DVec3 {
    let s = e.state();
    (0..scene.len())
        .map(|i| {
            let sh = scene.shape_of(i);
            let q = s.orientations[i];
            let w = q.inverse() * s.angular_velocities[i];
            let spin = q * DVec3::new(
                sh.inertia_parallel() * w.x,
                sh.inertia_perpendicular() * w.y,
                sh.inertia_perpendicular() * w.z,
            );
            sh.mass() * s.positions[i].cross(s.velocities[i]) + spin
        })
        .sum()
}

/// Total kinetic energy.
pub fn kinetic(e: &mut CpuEngine) -> f64 {
    let (t, r) = e.kinetic_energy();
    t + r
}

/// Steps one at a time until the pair has touched and separated again (or `max_steps`);
/// returns the number of steps with at least one contact.
pub fn collide(e: &mut CpuEngine, max_steps: u64) -> u64 {
    let mut in_contact = 0;
    let mut touched = false;
    for _ in 0..max_steps {
        e.step(1, true).expect("step");
        let c = !e.contacts().is_empty();
        if c {
            in_contact += 1;
            touched = true;
        } else if touched {
            break;
        }
    }
    in_contact
}

/// Centre distance along `dir` at which two particles of the given shapes and axes first
/// touch (bisection on the reference geometry).
pub fn touching_distance(
    a: &chute_model::scene::Shape,
    u_a: DVec3,
    b: &chute_model::scene::Shape,
    u_b: DVec3,
    dir: DVec3,
) -> f64 {
    let touches = |s: f64| {
        chute_model::geometry::segment_contact(
            -s * dir,
            u_a.normalize(),
            0.5 * a.core_length,
            a.radius,
            u_b.normalize(),
            0.5 * b.core_length,
            b.radius,
        )
        .is_some()
    };
    let (mut lo, mut hi) = (0.0, a.length() + b.length());
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if touches(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}
