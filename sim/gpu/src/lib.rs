//! The wgpu GPU engine.
