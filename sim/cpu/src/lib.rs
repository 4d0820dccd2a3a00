//! The f64 CPU DEM engine: the reference the GPU engine is compared against, and the CPU
//! backend of `chute-sim`.
//!
//! It follows the time step of `chute_model::engine` exactly. Per step:
//! 1. (first step of a [`Engine::step`](chute_model::engine::Engine::step) call only) half kick and drift of every particle;
//! 2. neighbour list rebuilt when a core tip moved more than skin/2 since the last build
//!    (particles renumbered into cell order, cell list by counting sort, half list of
//!    pairs whose cores are within the skin, springs carried over);
//! 3. pair forces, one task per chunk of the sorted pair list, each pair once: the force
//!    and torque on i in pair order, those on j at the pair's partner slot (the pairs
//!    grouped by j), the updated spring, and a touch flag (false only where all of these
//!    are zero, so a listed pair that stays apart costs a byte read);
//! 4. per-particle gather in a fixed order (own pairs, partner slots, base, wall), then
//!    the second half kick and — unless this is the last step of the call — the first half
//!    kick and the drift of the next step, fused into the same pass.
//!
//! Every result depends only on the input, not on the number of threads: each value is
//! written by one task and every sum runs in the order of the sorted lists.
//!
//! The force evaluation that starts a run ([`CpuEngine::new`], [`Engine::set_state`](chute_model::engine::Engine::set_state)) uses
//! the springs of the state as they are and leaves them unchanged (they are not stretched
//! by v_t Δt a second time). Scenes under 1,000 particles run on the calling thread.
//! `docs/engine.md` describes the engine, its tests and its measured speed.
//!
//! One file per stage, as in the GPU engine: the neighbour list (`neighbours`, driven by
//! `engine::rebuild`), the pair forces (`pairs`), the fixed contacts with the base spheres
//! and the wall (`fixed`), the gather (`gather`), the integration (`integrate`), and the
//! one dispatch of every kernel on the scene's effects (`dispatch`); `particles` and
//! `contact` hold what they share, `engine` the state and the step loop.

mod contact;
mod dispatch;
mod engine;
mod fixed;
mod gather;
mod integrate;
mod neighbours;
mod pairs;
mod particles;

pub use engine::CpuEngine;
