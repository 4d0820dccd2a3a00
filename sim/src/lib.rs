//! chute-sim: spherocylinder DEM for granular chute flows.
//!
//! A validated [`scene::Scene`] runs on an [`engine::Engine`]: the f64 CPU engine (rayon)
//! or the GPU engine (wgpu compute, f32). Each engine runs only the effects
//! ([`plan::Effects`]) its scene needs.

pub mod engine;
pub mod plan;
pub mod scene;
pub mod state;
