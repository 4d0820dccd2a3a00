//! Streaming trajectory writer: one MCAP file, one channel per message kind, messages
//! written chunk by chunk so a run is never held in memory.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use crate::codec::{self, MessageKind, MESSAGE_ENCODING};
use crate::error::FormatError;
use crate::messages::{
    Checkpoint, ContactFrame, EnergySample, ParticleFrame, RunEnd, RunHeader, FORMAT_MAJOR,
};

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Uncompressed chunks (fastest to write, largest files).
    None,
    /// LZ4 frames (fast, moderate ratio).
    Lz4,
    /// Zstandard (best ratio; the default).
    #[default]
    Zstd,
}

/// Writer settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: Compression,
    /// Target uncompressed chunk size in bytes: a chunk is closed once it grows past this
    /// (a single larger message makes a chunk of its own).
    pub chunk_size: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: Compression::Zstd,
            chunk_size: 4 << 20,
        }
    }
}

/// Channel ids of the writer, in [`codec::ALL_KINDS`] order.
struct Channel {
    kind: MessageKind,
    id: u16,
    next_sequence: u32,
    /// Log time of the last message, to refuse time running backwards.
    last_log_time: Option<u64>,
}

/// Streams one run into an MCAP file. Call [`TrajectoryWriter::finish`] at the end; a
/// process killed before that leaves every chunk closed so far readable (see
/// [`TrajectoryWriter::flush`]).
pub struct TrajectoryWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    path: PathBuf,
    channels: Vec<Channel>,
    particle_count: usize,
    /// Reused encoding buffer: frames are large, one allocation serves the whole run.
    scratch: Vec<u8>,
}

impl TrajectoryWriter<BufWriter<File>> {
    /// Creates (or truncates) `path` and writes the header.
    pub fn create(
        path: &Path,
        header: &RunHeader,
        opts: WriterOptions,
    ) -> Result<Self, FormatError> {
        let file = File::create(path).map_err(|source| FormatError::Io {
            path: path.to_path_buf(),
            offset: 0,
            source,
        })?;
        Self::with_path(
            BufWriter::with_capacity(1 << 20, file),
            path.to_path_buf(),
            header,
            opts,
        )
    }
}

/// Indices into `TrajectoryWriter::channels`, matching [`codec::ALL_KINDS`].
const PARTICLES: usize = 1;
const CONTACTS: usize = 2;
const ENERGY: usize = 3;
const CHECKPOINT: usize = 4;
const RUN_END: usize = 5;

impl<W: Write + Seek> TrajectoryWriter<W> {
    /// Starts a file on `out` and writes the header (log time 0) as its first message.
    pub fn new(out: W, header: &RunHeader, opts: WriterOptions) -> Result<Self, FormatError> {
        Self::with_path(out, PathBuf::new(), header, opts)
    }

    fn with_path(
        out: W,
        path: PathBuf,
        header: &RunHeader,
        opts: WriterOptions,
    ) -> Result<Self, FormatError> {
        if header.format_major != FORMAT_MAJOR {
            return Err(FormatError::InvalidInput {
                path,
                what: format!(
                    "RunHeader.format_major = {} but this writer writes major version {}",
                    header.format_major, FORMAT_MAJOR
                ),
            });
        }
        if opts.chunk_size == 0 {
            return Err(FormatError::InvalidInput {
                path,
                what: "WriterOptions.chunk_size = 0; use a positive byte count".into(),
            });
        }
        let compression = match opts.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let mcap_err = |path: &PathBuf| {
            let path = path.clone();
            move |source| FormatError::Mcap { path, source }
        };
        let mut mcap = mcap::WriteOptions::new()
            .compression(compression)
            .chunk_size(Some(opts.chunk_size))
            .profile("chute")
            .library(format!("chute-formats {}", env!("CARGO_PKG_VERSION")))
            .calculate_chunk_crcs(true)
            .create(out)
            .map_err(mcap_err(&path))?;
        // Every schema and channel goes into the first chunk, before the header, so a
        // recovered file knows all channels and message sizes follow from index offsets.
        let mut channels = Vec::with_capacity(codec::ALL_KINDS.len());
        for kind in codec::ALL_KINDS {
            let schema = mcap
                .add_schema(
                    kind.schema_name,
                    MESSAGE_ENCODING,
                    kind.schema_text().as_bytes(),
                )
                .map_err(mcap_err(&path))?;
            let id = mcap
                .add_channel(schema, kind.topic, MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mcap_err(&path))?;
            channels.push(Channel {
                kind,
                id,
                next_sequence: 0,
                last_log_time: None,
            });
        }
        let mut writer = TrajectoryWriter {
            mcap,
            path,
            channels,
            particle_count: header.particle_species.len(),
            scratch: Vec::new(),
        };
        codec::encode_into(&codec::HEADER, header, &mut writer.scratch)?;
        writer.put(0, 0)?;
        Ok(writer)
    }

    fn invalid(&self, what: String) -> FormatError {
        FormatError::InvalidInput {
            path: self.path.clone(),
            what,
        }
    }

    /// Log time of a message at simulated time `time`: round(time · 10⁹) ns, after checking
    /// that time is finite, non-negative and not earlier than the channel's last message.
    fn log_time(&self, channel: usize, step: u64, time: f64) -> Result<u64, FormatError> {
        let kind = &self.channels[channel].kind;
        let ns = time * 1e9;
        if !ns.is_finite() || ns < 0.0 || ns >= u64::MAX as f64 {
            return Err(self.invalid(format!(
                "{} at step {step}: time = {time} is not a finite non-negative time",
                kind.type_name
            )));
        }
        let log_time = ns.round() as u64;
        if let Some(last) = self.channels[channel].last_log_time {
            if log_time < last {
                return Err(self.invalid(format!(
                    "{} at step {step}: time = {time} is earlier than the previous one ({} s); \
                     messages of a channel must come in time order",
                    kind.type_name,
                    last as f64 / 1e9
                )));
            }
        }
        Ok(log_time)
    }

    /// Writes `self.scratch` as the next message of `channel`.
    fn put(&mut self, channel: usize, log_time: u64) -> Result<(), FormatError> {
        let ch = &mut self.channels[channel];
        let header = MessageHeader {
            channel_id: ch.id,
            sequence: ch.next_sequence,
            log_time,
            publish_time: log_time,
        };
        ch.next_sequence = ch.next_sequence.wrapping_add(1);
        ch.last_log_time = Some(log_time);
        let path = &self.path;
        self.mcap
            .write_to_known_channel(&header, &self.scratch)
            .map_err(|source| FormatError::Mcap {
                path: path.clone(),
                source,
            })
    }

    /// Each named array's length against `expected`: the first that differs is refused.
    fn check_lens(
        &self,
        what: &str,
        step: u64,
        expected: usize,
        lens: &[(&str, usize)],
    ) -> Result<(), FormatError> {
        for &(name, len) in lens {
            if len != expected {
                return Err(self.invalid(format!(
                    "{what} at step {step}: {name} has {len} entries, expected {expected}"
                )));
            }
        }
        Ok(())
    }

    /// The lengths of a message's four per-particle arrays (positions, orientations,
    /// velocities, angular velocities) against the header's particle count.
    fn check_particle_arrays(
        &self,
        what: &str,
        step: u64,
        lens: [usize; 4],
    ) -> Result<(), FormatError> {
        let names = [
            "positions",
            "orientations",
            "velocities",
            "angular_velocities",
        ];
        let named: [(&str, usize); 4] = std::array::from_fn(|k| (names[k], lens[k]));
        self.check_lens(what, step, self.particle_count, &named)
    }

    /// Encodes `value` as a message of `kind` and writes it to `channel` at `time`.
    fn write_message<T: serde::Serialize>(
        &mut self,
        channel: usize,
        kind: &codec::MessageKind,
        (step, time): (u64, f64),
        value: &T,
    ) -> Result<(), FormatError> {
        let t = self.log_time(channel, step, time)?;
        codec::encode_into(kind, value, &mut self.scratch)?;
        self.put(channel, t)
    }

    /// Writes a particle frame. Every array must hold one entry per flowing particle of the
    /// header.
    pub fn write_particles(&mut self, f: &ParticleFrame) -> Result<(), FormatError> {
        let lens = [
            f.positions.len(),
            f.orientations.len(),
            f.velocities.len(),
            f.angular_velocities.len(),
        ];
        self.check_particle_arrays("ParticleFrame", f.step, lens)?;
        self.write_message(PARTICLES, &codec::PARTICLES, (f.step, f.time), f)
    }

    /// Writes a contact frame; its four arrays must have equal lengths.
    pub fn write_contacts(&mut self, f: &ContactFrame) -> Result<(), FormatError> {
        let lens = [
            ("j", f.j.len()),
            ("force", f.force.len()),
            ("point", f.point.len()),
        ];
        self.check_lens("ContactFrame", f.step, f.i.len(), &lens)?;
        self.write_message(CONTACTS, &codec::CONTACTS, (f.step, f.time), f)
    }

    /// Writes a kinetic-energy sample.
    pub fn write_energy(&mut self, e: &EnergySample) -> Result<(), FormatError> {
        self.write_message(ENERGY, &codec::ENERGY, (e.step, e.time), e)
    }

    /// Writes a checkpoint (full state for an exact resume).
    pub fn write_checkpoint(&mut self, c: &Checkpoint) -> Result<(), FormatError> {
        let lens = [
            c.positions.len(),
            c.orientations.len(),
            c.velocities.len(),
            c.angular_velocities.len(),
        ];
        self.check_particle_arrays("Checkpoint", c.step, lens)?;
        self.write_message(CHECKPOINT, &codec::CHECKPOINT, (c.step, c.time), c)
    }

    /// Writes the end-of-run record (once, last).
    pub fn write_run_end(&mut self, e: &RunEnd) -> Result<(), FormatError> {
        self.write_message(RUN_END, &codec::RUN_END, (e.step, e.time), e)
    }

    /// Closes the open chunk and flushes to the OS: everything written so far survives a kill.
    pub fn flush(&mut self) -> Result<(), FormatError> {
        let path = &self.path;
        self.mcap.flush().map_err(|source| FormatError::Mcap {
            path: path.clone(),
            source,
        })
    }

    /// Writes the summary and chunk index.
    pub fn finish(mut self) -> Result<(), FormatError> {
        let path = self.path.clone();
        self.mcap.finish().map_err(|source| FormatError::Mcap {
            path: path.clone(),
            source,
        })?;
        // The summary sits in the buffered stream: flush it and report failures here,
        // not silently on drop.
        let mut out = self.mcap.into_inner();
        out.flush().map_err(|source| FormatError::Io {
            path,
            offset: 0,
            source,
        })
    }
}
