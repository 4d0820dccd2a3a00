//! chute-gpu: the wgpu compute DEM engine of chute (f32 storage, WGSL kernels).
//!
//! Every GPU stage is a host-side `stages/<stage>.rs` beside its `stages/<stage>.wgsl`
//! (integrate, cells, neighbours, forces, traction), compiled after the WGSL declarations
//! that [`layout`] generates from its Rust definitions and after `common.wgsl`, and
//! specialised by the scene's [`chute_model::plan::Effects`] through WGSL `override`
//! constants; [`pipeline`] orders them into a time step and encodes many steps per
//! submission.
//! The neighbour search (cell list by counting sort, per-particle lists sorted by partner)
//! and its rebuild decision stay on the GPU; forces are gathered per particle without
//! float atomics, so runs are bit-identical on one device. See `docs/engine.md`.

pub mod buffers;
pub mod device;
mod engine;
pub mod layout;
pub mod pipeline;
pub mod stages;
pub mod timing;
pub mod wgsl;

pub use device::{gpu_available, preferred_adapter};
pub use engine::GpuEngine;
