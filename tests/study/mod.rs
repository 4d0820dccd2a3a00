//! The studies of `accuracy-cost`, one module each, and what they share.

pub mod cg;
pub mod common;
pub mod effects;
pub mod measure;
pub mod plateau;
pub mod plot;
pub mod pool;
pub mod precision;
pub mod report;
pub mod sections;
pub mod skin;
pub mod timestep;
