//! chute-formats: the trajectory file format shared by `chute-sim` and `chute-cg`.
//!
//! One MCAP file per run (or per part of a resumed run), one channel per message kind
//! (see [`channels`]), bincode 2 payloads (fixed-width little-endian integers) described in
//! `FORMAT.md`. MCAP log time is simulated time in nanoseconds of simulated seconds.

pub mod messages;

pub use messages::*;

/// Channel topics, one per message kind.
pub mod channels {
    /// [`crate::RunHeader`], once, first.
    pub const HEADER: &str = "/header";
    /// [`crate::ParticleFrame`].
    pub const PARTICLES: &str = "/particles";
    /// [`crate::ContactFrame`].
    pub const CONTACTS: &str = "/contacts";
    /// [`crate::EnergySample`].
    pub const ENERGY: &str = "/energy";
    /// [`crate::Checkpoint`].
    pub const CHECKPOINT: &str = "/checkpoint";
    /// [`crate::RunEnd`], once, last.
    pub const RUN_END: &str = "/run_end";
}
