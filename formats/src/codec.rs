//! Payload encoding of every message: bincode 2 through serde, fixed-width little-endian
//! integers, with a decode size limit. The configuration lives here only, so writer, reader
//! and tests cannot disagree.

use bincode::config::{Configuration, Fixint, Limit, LittleEndian};
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::FormatError;
use crate::messages::{
    Checkpoint, ContactFrame, EnergySample, ParticleFrame, RunEnd, RunHeader, FORMAT_MAJOR,
    FORMAT_MINOR,
};

/// MCAP message encoding (and schema encoding) name of every channel.
pub const MESSAGE_ENCODING: &str = "bincode2-fixint-le";

/// Largest payload a reader decodes (2 GiB): a length prefix asking for more is refused
/// before any allocation. A 10⁶-particle checkpoint is about 0.1 GB, far below. Within the
/// limit, decoding reads from the payload slice only, and serde preallocates at most 1 MiB
/// per `Vec` before elements arrive, so memory never runs ahead of the record's own bytes.
pub const MAX_MESSAGE_BYTES: usize = 2 << 30;

type Config = Configuration<LittleEndian, Fixint, Limit<MAX_MESSAGE_BYTES>>;

/// The one bincode configuration of the format.
const fn config() -> Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
        .with_limit::<MAX_MESSAGE_BYTES>()
}

/// One message kind of the format: its channel topic, schema name and field list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageKind {
    /// Rust type name, for error messages.
    pub type_name: &'static str,
    /// Channel topic (see [`crate::channels`]).
    pub topic: &'static str,
    /// MCAP schema name, for example `chute.ParticleFrame`.
    pub schema_name: &'static str,
    /// Field list in encoding order, one `name: type` per line.
    pub fields: &'static str,
}

impl MessageKind {
    /// Schema record data: the format version and the field list, as text.
    pub fn schema_text(&self) -> String {
        format!(
            "{} format {}.{}\nencoding {} (serde; integers fixed-width little-endian; Vec and \
             String: u64 length prefix; enum: u32 variant index; Option: u8 tag)\n{}",
            self.schema_name, FORMAT_MAJOR, FORMAT_MINOR, MESSAGE_ENCODING, self.fields
        )
    }
}

/// [`RunHeader`].
pub const HEADER: MessageKind = MessageKind {
    type_name: "RunHeader",
    topic: crate::channels::HEADER,
    schema_name: "chute.RunHeader",
    fields: "format_major: u16\nformat_minor: u16\nsoftware_version: String\nrun_id: u64\n\
part: u32\nscene_text: String\nunits: {length: String, time: String, mass: String}\n\
box_size: [f64; 3]\nperiodic: [bool; 3]\ngravity: [f64; 3]\ninclination_deg: f64\ndt: f64\n\
seed: u64\ncontact_law: {k_n, k_t, gamma_n, gamma_t, mu, e_n: f64}\ncontact_time: f64\n\
species: Vec<{radius, core_length, density, mass, inertia_parallel, inertia_perpendicular: f64}>\n\
particle_species: Vec<u16>\nbase: {centres: Vec<[f32; 3]>, radii: Vec<f32>}\n\
wall_y: Option<f64>\nparticle_interval: u64\ncontact_interval: u64\n",
};

/// [`ParticleFrame`].
pub const PARTICLES: MessageKind = MessageKind {
    type_name: "ParticleFrame",
    topic: crate::channels::PARTICLES,
    schema_name: "chute.ParticleFrame",
    fields:
        "step: u64\ntime: f64\npositions: Vec<[f32; 3]>\norientations: Vec<[f32; 4]> (x, y, z, w)\n\
velocities: Vec<[f32; 3]>\nangular_velocities: Vec<[f32; 3]>\n",
};

/// [`ContactFrame`].
pub const CONTACTS: MessageKind = MessageKind {
    type_name: "ContactFrame",
    topic: crate::channels::CONTACTS,
    schema_name: "chute.ContactFrame",
    fields: "step: u64\ntime: f64\ni: Vec<u32>\nj: Vec<u32> (partner code)\nforce: Vec<[f32; 3]>\n\
point: Vec<[f32; 3]>\n",
};

/// [`EnergySample`].
pub const ENERGY: MessageKind = MessageKind {
    type_name: "EnergySample",
    topic: crate::channels::ENERGY,
    schema_name: "chute.EnergySample",
    fields: "step: u64\ntime: f64\ntranslational: f64\nrotational: f64\nmean_velocity_x: f64\n\
base_traction: Option<[f64; 3]> (1.1)\n",
};

/// [`Checkpoint`].
pub const CHECKPOINT: MessageKind = MessageKind {
    type_name: "Checkpoint",
    topic: crate::channels::CHECKPOINT,
    schema_name: "chute.Checkpoint",
    fields: "step: u64\ntime: f64\nbackend: String\npositions: Vec<[f64; 3]>\n\
orientations: Vec<[f64; 4]>\nvelocities: Vec<[f64; 3]>\nangular_velocities: Vec<[f64; 3]>\n\
tangential_springs: Vec<{i: u32, j: u32, xi: [f64; 3]}>\nengine_state: Vec<u8>\n",
};

/// [`RunEnd`].
pub const RUN_END: MessageKind = MessageKind {
    type_name: "RunEnd",
    topic: crate::channels::RUN_END,
    schema_name: "chute.RunEnd",
    fields: "step: u64\ntime: f64\nreason: enum u32 {0 Completed, 1 Interrupted, \
2 BlowUp {step: u64, particle: u32, message: String}}\nregime: enum u32 {0 Arrested, 1 Steady, \
2 Accelerating, 3 Undetermined}\nregime_detail: String\nwall_seconds: f64\n\
statistics: Option<RegimeStatistics> (1.1, see FORMAT.md)\n",
};

/// Every message kind, in channel registration order.
pub const ALL_KINDS: [MessageKind; 6] = [HEADER, PARTICLES, CONTACTS, ENERGY, CHECKPOINT, RUN_END];

/// Appends the encoding of `value` to `out` (cleared first), reusing its allocation.
pub(crate) fn encode_into<T: Serialize>(
    kind: &MessageKind,
    value: &T,
    out: &mut Vec<u8>,
) -> Result<(), FormatError> {
    out.clear();
    bincode::serde::encode_into_std_write(value, out, config()).map_err(|e| {
        FormatError::Payload {
            message: kind.type_name,
            what: e.to_string(),
        }
    })?;
    Ok(())
}

fn encode<T: Serialize>(kind: &MessageKind, value: &T) -> Result<Vec<u8>, FormatError> {
    let mut out = Vec::new();
    encode_into(kind, value, &mut out)?;
    Ok(out)
}

/// Decodes one payload. Trailing bytes are ignored: a newer minor version may append fields.
pub(crate) fn decode<T: DeserializeOwned>(
    kind: &MessageKind,
    bytes: &[u8],
) -> Result<T, FormatError> {
    bincode::serde::decode_from_slice::<T, _>(bytes, config())
        .map(|(value, _consumed)| value)
        .map_err(|e| FormatError::Payload {
            message: kind.type_name,
            what: format!("{e} (payload of {} bytes)", bytes.len()),
        })
}

/// A 4-byte little-endian scalar of a flat array.
trait LeScalar: bytemuck::Pod + Default {
    fn from_le(bytes: [u8; 4]) -> Self;
}
impl LeScalar for f32 {
    fn from_le(bytes: [u8; 4]) -> Self {
        f32::from_le_bytes(bytes)
    }
}
impl LeScalar for u32 {
    fn from_le(bytes: [u8; 4]) -> Self {
        u32::from_le_bytes(bytes)
    }
}

/// Direct decoder of the frame layouts: the same bytes bincode reads (tests check the two
/// agree on arbitrary input), about five times faster, since frames are most of what a
/// coarse-graining pass reads. A `Vec` count is checked against the bytes left before
/// anything is allocated.
struct FlatPayload<'a> {
    kind: &'static MessageKind,
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> FlatPayload<'a> {
    fn new(kind: &'static MessageKind, bytes: &'a [u8]) -> Self {
        FlatPayload {
            kind,
            bytes,
            pos: 0,
        }
    }

    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], FormatError> {
        let left = self.bytes.len() - self.pos;
        match usize::try_from(n) {
            Ok(n) if n <= left => {
                let out = &self.bytes[self.pos..self.pos + n];
                self.pos += n;
                Ok(out)
            }
            _ => Err(FormatError::Payload {
                message: self.kind.type_name,
                what: format!(
                    "{what} needs {n} bytes at byte {} but the payload has {left} left (payload of {} bytes)",
                    self.pos,
                    self.bytes.len()
                ),
            }),
        }
    }

    fn word(&mut self, what: &str) -> Result<[u8; 8], FormatError> {
        Ok(self.take(8, what)?.try_into().expect("8 bytes"))
    }

    fn u64(&mut self) -> Result<u64, FormatError> {
        Ok(u64::from_le_bytes(self.word("u64")?))
    }

    fn f64(&mut self) -> Result<f64, FormatError> {
        Ok(f64::from_le_bytes(self.word("f64")?))
    }

    /// `Vec<[T; W]>`: u64 count, then the flat components.
    fn vec<T: LeScalar, const W: usize>(&mut self) -> Result<Vec<[T; W]>, FormatError> {
        let count = self.u64()?;
        let bytes = count.saturating_mul(4 * W as u64);
        let data = self.take(bytes, &format!("a Vec of {count} elements"))?;
        let mut out = vec![[T::default(); W]; data.len() / (4 * W)];
        if cfg!(target_endian = "little") {
            // The file layout is the in-memory layout: one copy.
            bytemuck::cast_slice_mut::<T, u8>(out.as_flattened_mut()).copy_from_slice(data);
        } else {
            for (element, raw) in out.iter_mut().zip(data.chunks_exact(4 * W)) {
                for (value, raw) in element.iter_mut().zip(raw.chunks_exact(4)) {
                    *value = T::from_le(raw.try_into().expect("4 bytes"));
                }
            }
        }
        Ok(out)
    }
}

/// Decodes a [`ParticleFrame`] with bincode, the reference the fast decoder is tested against.
#[doc(hidden)]
pub fn decode_particles_bincode(b: &[u8]) -> Result<ParticleFrame, FormatError> {
    decode(&PARTICLES, b)
}

/// Decodes a [`ContactFrame`] with bincode, the reference the fast decoder is tested against.
#[doc(hidden)]
pub fn decode_contacts_bincode(b: &[u8]) -> Result<ContactFrame, FormatError> {
    decode(&CONTACTS, b)
}

/// Major and minor version of an encoded [`RunHeader`], read from its first 4 bytes without
/// decoding the rest, so a newer major layout is refused before it is misread.
pub fn header_version(bytes: &[u8]) -> Option<(u16, u16)> {
    let major = u16::from_le_bytes(bytes.get(0..2)?.try_into().ok()?);
    let minor = u16::from_le_bytes(bytes.get(2..4)?.try_into().ok()?);
    Some((major, minor))
}

/// Encodes a [`RunHeader`].
pub fn encode_header(h: &RunHeader) -> Result<Vec<u8>, FormatError> {
    encode(&HEADER, h)
}
/// Decodes a [`RunHeader`] (without the major-version check; the reader does that).
pub fn decode_header(b: &[u8]) -> Result<RunHeader, FormatError> {
    decode(&HEADER, b)
}
/// Encodes a [`ParticleFrame`].
pub fn encode_particles(f: &ParticleFrame) -> Result<Vec<u8>, FormatError> {
    encode(&PARTICLES, f)
}
/// Decodes a [`ParticleFrame`] (the bulk of a file, so read directly, about 5x faster than bincode).
pub fn decode_particles(b: &[u8]) -> Result<ParticleFrame, FormatError> {
    let mut p = FlatPayload::new(&PARTICLES, b);
    Ok(ParticleFrame {
        step: p.u64()?,
        time: p.f64()?,
        positions: p.vec()?,
        orientations: p.vec()?,
        velocities: p.vec()?,
        angular_velocities: p.vec()?,
    })
}
/// Encodes a [`ContactFrame`].
pub fn encode_contacts(f: &ContactFrame) -> Result<Vec<u8>, FormatError> {
    encode(&CONTACTS, f)
}
/// Decodes a [`ContactFrame`] (the bulk of a file, so read directly, about 5x faster than bincode).
pub fn decode_contacts(b: &[u8]) -> Result<ContactFrame, FormatError> {
    let mut p = FlatPayload::new(&CONTACTS, b);
    Ok(ContactFrame {
        step: p.u64()?,
        time: p.f64()?,
        i: p.vec::<u32, 1>()?.into_iter().map(|[i]| i).collect(),
        j: p.vec::<u32, 1>()?.into_iter().map(|[j]| j).collect(),
        force: p.vec()?,
        point: p.vec()?,
    })
}
/// Encodes an [`EnergySample`].
pub fn encode_energy(e: &EnergySample) -> Result<Vec<u8>, FormatError> {
    encode(&ENERGY, e)
}
/// Decodes an [`EnergySample`], of format 1.1 or, without its base traction, 1.0.
pub fn decode_energy(b: &[u8]) -> Result<EnergySample, FormatError> {
    decode(&ENERGY, b).or_else(|e| {
        let v0: EnergySampleV0 = decode(&ENERGY, b).map_err(|_| e)?;
        Ok(EnergySample {
            step: v0.step,
            time: v0.time,
            translational: v0.translational,
            rotational: v0.rotational,
            mean_velocity_x: v0.mean_velocity_x,
            base_traction: None,
        })
    })
}

/// [`EnergySample`] as format 1.0 wrote it.
#[derive(serde::Deserialize)]
struct EnergySampleV0 {
    step: u64,
    time: f64,
    translational: f64,
    rotational: f64,
    mean_velocity_x: f64,
}
/// Encodes a [`Checkpoint`].
pub fn encode_checkpoint(c: &Checkpoint) -> Result<Vec<u8>, FormatError> {
    encode(&CHECKPOINT, c)
}
/// Decodes a [`Checkpoint`].
pub fn decode_checkpoint(b: &[u8]) -> Result<Checkpoint, FormatError> {
    decode(&CHECKPOINT, b)
}
/// Encodes a [`RunEnd`].
pub fn encode_run_end(e: &RunEnd) -> Result<Vec<u8>, FormatError> {
    encode(&RUN_END, e)
}
/// Decodes a [`RunEnd`], of format 1.2, 1.1 (statistics without the plateau test) or 1.0
/// (no statistics).
pub fn decode_run_end(b: &[u8]) -> Result<RunEnd, FormatError> {
    decode(&RUN_END, b).or_else(|e| {
        // bincode lays a tuple out as its fields in order, so (1.0 record, 1.1 statistics)
        // reads a 1.1 record, and the 1.0 record alone a 1.0 one.
        let (v0, statistics) = decode::<(RunEndV0, Option<RegimeStatisticsV1>)>(&RUN_END, b)
            .or_else(|_| decode::<RunEndV0>(&RUN_END, b).map(|v0| (v0, None)))
            .map_err(|_| e)?;
        Ok(RunEnd {
            step: v0.step,
            time: v0.time,
            reason: v0.reason,
            regime: v0.regime,
            regime_detail: v0.regime_detail,
            wall_seconds: v0.wall_seconds,
            statistics: statistics.map(RegimeStatisticsV1::upgrade),
        })
    })
}

/// [`RunEnd`] as format 1.0 wrote it.
#[derive(serde::Deserialize)]
struct RunEndV0 {
    step: u64,
    time: f64,
    reason: crate::EndReason,
    regime: crate::Regime,
    regime_detail: String,
    wall_seconds: f64,
}

/// [`crate::RegimeStatistics`] as format 1.1 wrote it (no plateau test).
#[derive(serde::Deserialize)]
struct RegimeStatisticsV1 {
    window: [f64; 2],
    steady_start: Option<f64>,
    averaging_window: Option<[f64; 2]>,
    acceleration: crate::Estimate,
    velocity_slope: crate::Estimate,
    traction_ratio: crate::Estimate,
    kinetic_energy_trend: crate::Estimate,
    mean_velocity_x: crate::Estimate,
    kinetic_energy: crate::Estimate,
    correlation_time: f64,
    blocks: u32,
}

impl RegimeStatisticsV1 {
    fn upgrade(self) -> crate::RegimeStatistics {
        crate::RegimeStatistics {
            window: self.window,
            steady_start: self.steady_start,
            averaging_window: self.averaging_window,
            acceleration: self.acceleration,
            velocity_slope: self.velocity_slope,
            traction_ratio: self.traction_ratio,
            kinetic_energy_trend: self.kinetic_energy_trend,
            mean_velocity_x: self.mean_velocity_x,
            kinetic_energy: self.kinetic_energy,
            correlation_time: self.correlation_time,
            blocks: self.blocks,
            plateau: None,
        }
    }
}
