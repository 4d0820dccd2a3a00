//! chute-formats: the trajectory file format shared by `chute-sim` and `chute-cg`.
//!
//! One MCAP file per run (or per part of a resumed run), one channel per message kind
//! (see [`channels`]), bincode 2 payloads (fixed-width little-endian integers) described in
//! `FORMAT.md`. MCAP log time is simulated time in nanoseconds of simulated seconds.
//! Write with [`TrajectoryWriter`], read with [`TrajectoryReader`]:
//!
//! ```
//! use chute_formats::*;
//! # fn header() -> RunHeader {
//! #     let law = ContactLaw { k_n: 1.0, k_t: 1.0, gamma_n: 0.0, gamma_t: 0.0, mu: 0.5, e_n: 1.0 };
//! #     let units = Units { length: "l".into(), time: "t".into(), mass: "m".into() };
//! #     RunHeader { format_major: FORMAT_MAJOR, format_minor: FORMAT_MINOR, software_version: "doc".into(),
//! #         run_id: 1, part: 0, scene_text: String::new(), units, box_size: [1.0; 3], periodic: [true, false, true],
//! #         gravity: [0.0, -1.0, 0.0], inclination_deg: 0.0, dt: 1e-3, seed: 0, contact_law: law, contact_time: 1.0, species: vec![],
//! #         particle_species: vec![0], base: BaseParticles::default(), wall_y: None, particle_interval: 10, contact_interval: 10 }
//! # }
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("run.mcap");
//! let mut writer = TrajectoryWriter::create(&path, &header(), WriterOptions::default())?;
//! for k in 0..10 {
//!     let frame = ParticleFrame {
//!         step: 10 * k,
//!         time: 0.01 * k as f64,
//!         positions: vec![[0.5, 0.1 * k as f32, 0.5]],
//!         orientations: vec![[0.0, 0.0, 0.0, 1.0]],
//!         velocities: vec![[1.0, 0.0, 0.0]],
//!         angular_velocities: vec![[0.0; 3]],
//!     };
//!     writer.write_particles(&frame)?;
//! }
//! writer.finish()?;
//!
//! let reader = TrajectoryReader::open(&path)?;
//! let steps: Vec<u64> = reader
//!     .particle_frames(TimeWindow::new(0.02, 0.06), 2)?
//!     .map(|f| f.map(|f| f.step))
//!     .collect::<Result<_, _>>()?;
//! assert_eq!(steps, [20, 40, 60]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod codec;
pub mod error;
pub mod host;
pub mod lock;
pub mod messages;
pub mod parts;
pub mod reader;
mod records;
pub mod rng;
#[cfg(feature = "testing")]
pub mod testing;
pub mod writer;

pub use codec::{
    decode_checkpoint, decode_contacts, decode_energy, decode_header, decode_particles,
    decode_run_end, encode_checkpoint, encode_contacts, encode_energy, encode_header,
    encode_particles, encode_run_end,
};
pub use error::FormatError;
pub use messages::*;
pub use reader::{ChannelInfo, RecoveryReport, TimeWindow, TrajectoryReader, Verification};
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
