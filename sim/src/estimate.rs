//! What a run writes, estimated from its scene alone: the number and encoded size of its
//! frames, samples and checkpoints. `plan` reports it; the limit checks weigh it against
//! `--max-output` and count the frames in flight against `--max-memory`.

use serde::Serialize;

use crate::config::{whole, RunConfig};

/// Contacts per flowing particle assumed for the size estimate: a dense frictional flow has
/// a coordination number of about 4–6 with each pair stored once, i.e. 2–3 per particle,
/// plus the base contacts of the bottom layer; 3 is a round upper figure.
pub const CONTACTS_PER_PARTICLE: f64 = 3.0;

/// Expected output of a run, uncompressed (encoded sizes of the format's messages).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct OutputEstimate {
    /// Particle frames.
    pub particle_frames: u64,
    /// Contact frames.
    pub contact_frames: u64,
    /// Kinetic-energy samples.
    pub energy_samples: u64,
    /// Checkpoints.
    pub checkpoints: u64,
    /// Bytes of one particle frame.
    pub particle_frame_bytes: u64,
    /// Bytes of one contact frame at [`CONTACTS_PER_PARTICLE`].
    pub contact_frame_bytes: u64,
    /// Bytes of one checkpoint (springs at [`CONTACTS_PER_PARTICLE`]).
    pub checkpoint_bytes: u64,
    /// Total bytes.
    pub total_bytes: u64,
}

/// Encoded size of a `Vec` of `n` elements of `size` bytes (u64 length prefix).
/// Saturating, like every figure of the estimate, so that no scene overflows it.
fn vec_bytes(n: u64, size: u64) -> u64 {
    n.saturating_mul(size).saturating_add(8)
}

/// Sum of saturating products.
fn sum_of(terms: &[(u64, u64)]) -> u64 {
    terms
        .iter()
        .fold(0u64, |s, &(k, b)| s.saturating_add(k.saturating_mul(b)))
}

/// Sizes and counts of what the run writes (`steps` from step 0).
pub fn estimate_output(cfg: &RunConfig, particles: u64) -> OutputEstimate {
    let count = |k: u64| cfg.steps.checked_div(k).map_or(0, |q| q.saturating_add(1));
    let contacts =
        whole(particles as f64 * CONTACTS_PER_PARTICLE, u64::MAX >> 11).unwrap_or(u64::MAX >> 11);
    // step + time, then positions, orientations, velocities, angular velocities.
    let particle_frame_bytes = sum_of(&[
        (1, 16),
        (3, vec_bytes(particles, 12)),
        (1, vec_bytes(particles, 16)),
    ]);
    // step + time, then i, j, force, point.
    let contact_frame_bytes = sum_of(&[
        (1, 16),
        (2, vec_bytes(contacts, 4)),
        (2, vec_bytes(contacts, 12)),
    ]);
    let checkpoint_bytes = sum_of(&[
        (1, 32),
        (3, vec_bytes(particles, 24)),
        (1, vec_bytes(particles, 32)),
        (1, vec_bytes(contacts, 32)),
    ]);
    let (pf, cf, es) = (
        count(cfg.cadence.particles),
        count(cfg.cadence.contacts).saturating_sub(1),
        count(cfg.cadence.energy),
    );
    let ck = cfg.steps / cfg.cadence.checkpoint.max(1);
    OutputEstimate {
        particle_frames: pf,
        contact_frames: cf,
        energy_samples: es,
        checkpoints: ck,
        particle_frame_bytes,
        contact_frame_bytes,
        checkpoint_bytes,
        total_bytes: sum_of(&[
            (pf, particle_frame_bytes),
            (cf, contact_frame_bytes),
            (ck, checkpoint_bytes),
            (es, 40),
        ]),
    }
}
