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
