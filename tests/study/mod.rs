//! The studies of `accuracy-cost`, one module each, and what they share.

pub mod cg;
pub mod common;
pub mod effects;
pub mod plot;
pub mod precision;
pub mod report;
pub mod skin;
pub mod timestep;
