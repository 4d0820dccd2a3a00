//! chute-sim: the program a researcher runs — chute scenes from TOML, set-up of the rough
//! base and the flowing particles, streamed runs into MCAP files, safety and resume.
//!
//! The physics lives in the engine crates (`chute-cpu`, `chute-gpu`) behind the
//! `chute_model::engine::Engine` interface.

pub use chute_model::{engine, plan, scene, state};

pub mod config;
pub mod estimate;
pub mod info;
pub mod input;
pub mod interrupt;
pub mod judge;
pub mod limits;
pub mod messages;
pub mod plan_report;
pub use chute_regime::verdict as regime;
pub mod resume;
pub mod run;
pub mod setup;
pub use chute_regime::stats;
pub mod stream;
pub mod sweep;
