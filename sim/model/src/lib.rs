//! chute-model: what a DEM run is, independent of the engine that runs it.
//!
//! The [`scene::Scene`] an engine runs (its [`scene::Physics`]: every constant of a run in
//! one place), the [`state::State`] engines import and export, the [`engine::Engine`]
//! interface both engines implement, the [`plan::Plan`] of effects and buffers, the contact
//! law as sub-models with their registry ([`contact`]: the f64 force, and the WGSL the GPU
//! engine compiles), the f64 [`geometry`] of contacts and the f64 [`rotation`] integrator of
//! the drift. The scene builders of the engine tests and benches are in `testing`, behind
//! the `testing` feature.

pub mod contact;
pub mod engine;
pub mod geometry;
pub mod lanes;
pub mod plan;
pub mod random;
pub mod rotation;
pub mod scene;
pub mod state;
#[cfg(feature = "testing")]
pub mod testing;
