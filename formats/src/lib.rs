//! chute-formats: the trajectory file format shared by `chute-sim` and `chute-cg`.
//!
//! One MCAP file per run (or per part of a resumed run), one channel per message kind
//! (see [`channels`]), bincode 2 payloads (fixed-width little-endian integers) described in
//! `FORMAT.md`. MCAP log time is simulated time in nanoseconds of simulated seconds.
//! Write with [`TrajectoryWriter`], read with [`TrajectoryReader`].

pub mod codec;
pub mod error;
pub mod messages;
pub mod reader;
mod records;
pub mod writer;

pub use codec::{
    decode_checkpoint, decode_contacts, decode_energy, decode_header, decode_particles,
    decode_run_end, encode_checkpoint, encode_contacts, encode_energy, encode_header,
    encode_particles, encode_run_end,
};
pub use error::FormatError;
pub use messages::*;
pub use reader::{ChannelInfo, RecoveryReport, TimeWindow, TrajectoryReader};
pub use writer::{Compression, TrajectoryWriter, WriterOptions};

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
