//! Helpers shared by the GPU engine tests.

use chute_gpu::GpuEngine;
use chute_model::scene::Scene;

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
