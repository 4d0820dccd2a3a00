//! `[output]`: what the trajectory file records and how often (intervals rounded to whole
//! steps), its compression and its chunk size.

use std::ops::Range;

use serde::Deserialize;
use toml::Spanned;

use super::locate::Source;
use super::read::POSITIVE;
use super::{whole, ConfigError, KeyAt, MAX_STEPS};

/// Block compression of the output file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CompressionKind {
    /// zstd (default: best ratio at streaming speed).
    Zstd,
    /// lz4 (fastest).
    Lz4,
    /// Uncompressed.
    None,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct OutputSection {
    particles: Option<bool>,
    particle_interval: Option<Spanned<f64>>,
    contacts: Option<bool>,
    contact_interval: Option<Spanned<f64>>,
    energy_interval: Option<Spanned<f64>>,
    checkpoint_interval: Option<Spanned<f64>>,
    compression: Option<CompressionKind>,
    chunk_size: Option<Spanned<i64>>,
}

impl OutputSection {
    /// Where `output.energy_interval` is given, if it is.
    pub(super) fn energy_span(&self) -> Option<Range<usize>> {
        self.energy_interval.as_ref().map(|v| v.span())
    }
}

/// Output cadence, in steps (0: not recorded).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence {
    /// Steps between particle frames.
    pub particles: u64,
    /// Steps between contact frames (a multiple of `particles`).
    pub contacts: u64,
    /// Steps between kinetic-energy samples.
    pub energy: u64,
    /// Steps between checkpoints.
    pub checkpoint: u64,
}

/// What the output section sets, in steps, with the keys of the intervals.
pub(super) struct Output {
    pub cadence: Cadence,
    pub compression: CompressionKind,
    pub chunk_size: u64,
    pub particle_interval: KeyAt,
    pub contact_interval: KeyAt,
    pub checkpoint_interval: KeyAt,
}

const PARTICLE_KEY: &str = "output.particle_interval";
const CONTACT_KEY: &str = "output.contact_interval";
const CHECKPOINT_KEY: &str = "output.checkpoint_interval";

/// The output cadence: interval times rounded to whole steps of `dt`.
pub(super) fn output_cadence(
    src: &Source,
    o: &OutputSection,
    dt: f64,
) -> Result<Output, ConfigError> {
    let particles_on = o.particles.unwrap_or(true);
    let contacts_on = o.contacts.unwrap_or(true);
    let particle_time = interval(src, &o.particle_interval, PARTICLE_KEY, 0.5)?;
    let particle_steps = steps(src, &o.particle_interval, PARTICLE_KEY, particle_time, dt)?;
    let contact_steps = contact_steps(src, o, particle_time, particle_steps)?;
    if contacts_on && !particles_on {
        return Err(src.at(
            None,
            "output.contacts",
            "contact frames need particle frames (set output.particles = true)".into(),
        ));
    }
    let timed = |v: &Option<Spanned<f64>>, key: &str, default: f64| {
        steps(src, v, key, interval(src, v, key, default)?, dt)
    };
    let energy = timed(&o.energy_interval, "output.energy_interval", 0.05)?;
    let checkpoint = timed(&o.checkpoint_interval, CHECKPOINT_KEY, 10.0)?;
    let chunk_size = match &o.chunk_size {
        Some(c) => src.count(c, "output.chunk_size", 1024)?,
        None => 4 << 20,
    };
    let key_of = |v: &Option<Spanned<f64>>, key: &str| {
        src.key_at(key, v.as_ref().map_or(0..0, |s| s.span()))
    };
    Ok(Output {
        cadence: Cadence {
            particles: if particles_on { particle_steps } else { 0 },
            contacts: if contacts_on { contact_steps } else { 0 },
            energy,
            checkpoint,
        },
        compression: o.compression.unwrap_or(CompressionKind::Zstd),
        chunk_size,
        particle_interval: key_of(&o.particle_interval, PARTICLE_KEY),
        contact_interval: key_of(&o.contact_interval, CONTACT_KEY),
        checkpoint_interval: key_of(&o.checkpoint_interval, CHECKPOINT_KEY),
    })
}

/// An interval time, positive, `default` when not given.
fn interval(
    src: &Source,
    v: &Option<Spanned<f64>>,
    key: &str,
    default: f64,
) -> Result<f64, ConfigError> {
    src.real(v, key, Some(default), |x| x > 0.0, POSITIVE)
}

/// The interval `t` (given at `v`) in whole steps of `dt`. An interval below half a step
/// would round to zero steps: rather than writing every step (a volume the user did not
/// ask for), the interval is refused.
fn steps(
    src: &Source,
    v: &Option<Spanned<f64>>,
    key: &str,
    t: f64,
    dt: f64,
) -> Result<u64, ConfigError> {
    let span = v.as_ref().map(|s| s.span());
    match whole(t / dt, MAX_STEPS) {
        Some(0) => Err(src.at(
            span,
            key,
            format!("value {t} rounds to 0 steps of Δt = {dt:.4e} (it is shorter than the time step): give at least Δt"),
        )),
        Some(k) => Ok(k),
        None => Err(src.at(
            span,
            key,
            format!("value {t} is beyond the {MAX_STEPS} steps of Δt = {dt:.4e} a run can count"),
        )),
    }
}

/// Steps between contact frames: a whole multiple of the particle interval, since contact
/// frames must fall on particle frames (the stress needs both at one step).
fn contact_steps(
    src: &Source,
    o: &OutputSection,
    particle_time: f64,
    particle_steps: u64,
) -> Result<u64, ConfigError> {
    let v = &o.contact_interval;
    let span = v.as_ref().map(|s| s.span());
    let t = interval(src, v, CONTACT_KEY, particle_time)?;
    let ratio = t / particle_time;
    let whole_multiple = ratio.round() >= 1.0 && (ratio - ratio.round()).abs() <= 1e-6 * ratio;
    if o.contacts.unwrap_or(true) && !whole_multiple {
        return Err(src.at(
            span,
            CONTACT_KEY,
            format!(
                "value {t} must be a whole multiple of output.particle_interval ({particle_time})"
            ),
        ));
    }
    whole(ratio, MAX_STEPS)
        .and_then(|k| k.checked_mul(particle_steps))
        .ok_or_else(|| {
            src.at(
                span,
                CONTACT_KEY,
                format!("value {t} is beyond the {MAX_STEPS} steps a run can count"),
            )
        })
}
