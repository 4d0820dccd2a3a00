//! The f64 CPU engine.
