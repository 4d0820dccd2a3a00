//! Helpers shared by the GPU engine tests.

use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::state::State;
use glam::DVec3;

/// A GPU engine for `scene`; fails the test (never skips it) when no adapter exists.
pub fn gpu(scene: &Scene) -> GpuEngine {
    match GpuEngine::new(scene) {
        Ok(e) => e,
        Err(e) => panic!(
            "cannot start the GPU engine ({e}); the GPU tests need a wgpu adapter: install \
             mesa-vulkan-drivers (llvmpipe) and libvulkan1"
        ),
    }
}

/// Relative velocity of particle 0 with respect to particle 1.
pub fn relative_velocity(s: &State) -> DVec3 {
    s.velocities[0] - s.velocities[1]
}

/// Steps `engine` until the two particles have stopped touching (no recorded contact and
/// separating), at most `max_steps`; returns the state.
pub fn run_until_apart(engine: &mut dyn Engine, chunk: u64, max_steps: u64) -> State {
    let mut taken = 0;
    let mut touched = false;
    while taken < max_steps {
        engine.step(chunk, true).expect("no blow-up");
        taken += chunk;
        let c = engine.contacts();
        if !c.is_empty() {
            touched = true;
        } else if touched {
            return engine.state();
        }
    }
    panic!("the particles did not collide and separate within {max_steps} steps");
}

/// Largest position difference (minimum image on periodic axes) between two states.
pub fn max_position_difference(scene: &Scene, a: &State, b: &State) -> f64 {
    a.positions
        .iter()
        .zip(&b.positions)
        .map(|(x, y)| {
            chute_model::geometry::minimum_image(*x - *y, scene.box_size, scene.periodic).length()
        })
        .fold(0.0, f64::max)
}
