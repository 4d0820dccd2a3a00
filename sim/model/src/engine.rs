//! The engine interface shared by the CPU (f64, rayon) and GPU (wgpu, f32) engines.
//!
//! # The time step, identical in both engines
//! With forces F, torques τ of the current configuration:
//! 1. kick: `v += (Δt/2) (F/m + g)`; rods: world angular momentum `L += (Δt/2) τ`;
//!    spheres: `ω += (Δt/2) τ / I`;
//! 2. drift: `x += Δt v`, wrapped into [0, L) on periodic axes; rods: the exact
//!    torque-free motion of a symmetric top, a precession of q about the fixed L and a spin
//!    about the rod's axis ([`crate::rotation`] is the f64 reference), then renormalise q;
//!    a sphere's orientation is not integrated;
//! 3. neighbour list rebuilt if any core tip moved more than skin/2 since the last build;
//! 4. forces and torques at the new positions, with the half-step velocities (model.md §3);
//! 5. kick again as in 1; ω = R I⁻¹ Rᵀ L for rods.
//!
//! Tangential springs are updated in step 4, once per step. Contact records (for the file)
//! and the base traction come from step 4 of the last step taken.

use glam::DVec3;

use crate::plan::Plan;
use crate::state::State;

/// A contact of the last force evaluation: the force on flowing particle `i` from partner
/// `j` (a `chute_formats::Partner` code), acting at `point`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactRecord {
    /// Flowing particle i.
    pub i: u32,
    /// Partner code j.
    pub j: u32,
    /// Force on i.
    pub force: DVec3,
    /// Contact point c.
    pub point: DVec3,
}

/// Why an engine stopped.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// A non-finite value or an overlap beyond the guard: the run is blowing up.
    #[error("blow-up at step {step}, particle {particle}: {message}")]
    BlowUp {
        /// Step at which it was detected.
        step: u64,
        /// Particle concerned.
        particle: u32,
        /// What was seen and what to do (for example a smaller Δt).
        message: String,
    },
    /// The device or its driver failed.
    #[error("device error: {0}")]
    Device(String),
    /// A fixed capacity was exceeded and could not grow.
    #[error("capacity exceeded: {0}")]
    Capacity(String),
}

/// A DEM engine: advances a [`crate::scene::Scene`] in time.
pub trait Engine {
    /// "cpu" or "gpu".
    fn backend(&self) -> &'static str;
    /// Advances `n` time steps. With `record_last`, the force evaluation of the last step
    /// also writes contact records (read them with [`Engine::contacts`]); otherwise no
    /// contact data leaves the force loop.
    fn step(&mut self, n: u64, record_last: bool) -> Result<(), EngineError>;
    /// The current state (a read-back on the GPU).
    fn state(&mut self) -> State;
    /// Replaces the current state (used by resume).
    fn set_state(&mut self, state: &State);
    /// Contacts recorded by the last `step(_, true)`, each pair once.
    fn contacts(&mut self) -> Vec<ContactRecord>;
    /// Largest overlap δ / min(r_i, r_j) seen since the previous call (0 when none); the
    /// run loop warns above `Physics::overlap_warn`. Overlaps above `Physics::overlap_stop`
    /// make `step` return [`EngineError::BlowUp`].
    fn take_max_overlap(&mut self) -> f64;
    /// Base traction: the total force the flowing particles exert on the fixed base
    /// spheres and the wall (minus the sum of the forces those exert on the particles),
    /// from the last force evaluation (the last step of the last `step` call, or the
    /// evaluation of a new engine or of `set_state`). Only that evaluation sums it: the
    /// other steps of a call pay nothing for it. Its time average in steady flow, and its
    /// value in a bed at rest, is the weight M g of the flowing particles.
    fn base_traction(&mut self) -> DVec3;
    /// Translational and rotational kinetic energy of the flowing particles.
    fn kinetic_energy(&mut self) -> (f64, f64);
    /// The effects, buffers and step settings the engine runs with.
    fn plan(&self) -> &Plan;
}
