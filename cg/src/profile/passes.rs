//! The two passes over the frames: pass one sums every field but T^k_direct; pass two, given
//! pass one's velocity, the fluctuations about it at each particle centre. The frames are
//! read and decoded on a thread of their own, one frame pair ahead, while the particles and
//! contacts of the frame before are summed at once, their widths in parallel (see
//! `accumulate`): one set of sums in all, and at
//! most three frame pairs held (one decoding, one queued, one summed).

use super::results::WidthProfile;
use super::sources::{stride_phases, FramePair, FrameSource, PairStream};
use crate::accumulate::Accumulator;
use crate::direct::DirectBands;
use crate::error::CgError;
use crate::field_set::{add_into, ContactSums, DirectSums, FieldSums};
use crate::params::Grid;
use chute_formats::{ParticleFrame, TimeWindow};
use glam::DVec3;
use indicatif::ProgressBar;

/// The sums of pass one.
pub(super) struct PassOneSums {
    /// The field sums of every width.
    pub sums: Vec<Vec<FieldSums>>,
    /// The contact sums of every width (linear in each frame's contacts, so summed
    /// straight into the total also with the per-frame kinetic stress).
    pub contacts: Vec<Vec<ContactSums>>,
    /// One frame's sums, for the per-frame kinetic stress (empty otherwise).
    scratch: Vec<Vec<FieldSums>>,
    /// Orientation-angle counts.
    pub histogram: Vec<f64>,
    /// Particle frames summed.
    pub frames: u64,
    /// Contact frames summed.
    pub contact_frames: u64,
    /// Particle centres (summed over frames) outside the span of the grids.
    outside: u64,
    /// The sums of T^k_direct, when it is summed in this pass (see [`crate::direct`]);
    /// empty otherwise.
    pub bands: Vec<DirectBands>,
    /// Particle centres summed over frames.
    centres: u64,
}

impl PassOneSums {
    /// Zero sums; with room for one frame's sums when the kinetic stress is per frame, and
    /// the sums of T^k_direct when it is summed in this pass (`direct`).
    fn new(acc: &Accumulator, per_frame: bool, direct: bool) -> Self {
        let zero = || acc.zero_sums();
        PassOneSums {
            bands: if direct {
                acc.zero_direct_bands()
            } else {
                Vec::new()
            },
            sums: zero(),
            contacts: acc.zero_contact_sums(),
            scratch: if per_frame { zero() } else { Vec::new() },
            histogram: vec![0.0; acc.orientation_bins],
            frames: 0,
            contact_frames: 0,
            outside: 0,
            centres: 0,
        }
    }

    /// Adds one frame pair: its particles' fields, its contacts' stress and force density
    /// (the two at once: while the finest width's particles are summed, the other thread
    /// takes the contacts), and (per-frame kinetic stress) that frame's M − P⊗P/ρ.
    fn add_pair(
        &mut self,
        acc: &Accumulator,
        pair: &FramePair,
        source: &str,
        span: (f64, f64),
        per_frame: bool,
    ) -> Result<(), CgError> {
        acc.check_frame(&pair.particles, source)?;
        self.outside += outside(&pair.particles, span) as u64;
        self.centres += pair.particles.positions.len() as u64;
        let target = if per_frame {
            for s in self.scratch.iter_mut() {
                s.fill(FieldSums::default());
            }
            &mut self.scratch
        } else {
            &mut self.sums
        };
        let (histogram, bands, contact_sums) =
            (&mut self.histogram, &mut self.bands, &mut self.contacts);
        let ((), contacts) = rayon::join(
            || acc.add_particles(&pair.particles, target, histogram, bands),
            || {
                pair.contacts
                    .as_ref()
                    .map(|c| acc.add_contacts(&pair.particles, c, contact_sums, source))
            },
        );
        if let Some(summed) = contacts {
            summed?;
            self.contact_frames += 1;
        }
        if per_frame {
            acc.add_frame_kinetic_stress(&self.scratch, &mut self.sums);
            add_into(&mut self.sums, &self.scratch);
        }
        self.frames += 1;
        Ok(())
    }
}

/// Lowest and highest grid point over all widths (of the whole width set, also when some
/// are read back rather than summed: the count of centres outside it is that of a run of
/// all widths at once).
pub(super) fn grid_span<'a>(grids: impl Iterator<Item = &'a Grid>) -> (f64, f64) {
    grids.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), g| {
        let top = g.y_min + g.spacing * g.count.saturating_sub(1) as f64;
        (lo.min(g.y_min), hi.max(top))
    })
}

/// Number of particle centres of `frame` outside `span` in y.
fn outside(frame: &ParticleFrame, span: (f64, f64)) -> usize {
    frame
        .positions
        .iter()
        .filter(|p| !(f64::from(p[1]) >= span.0 && f64::from(p[1]) <= span.1))
        .count()
}

/// Pass one over every source's frame pairs: everything but T^k_direct, and its sums too
/// when `direct`; the centres outside `span` (the grids of the whole width set, see
/// [`grid_span`]) are counted.
pub(super) fn pass_one(
    acc: &Accumulator,
    sources: &[&dyn FrameSource],
    window: TimeWindow,
    stride: usize,
    span: (f64, f64),
    (per_frame, direct): (bool, bool),
    bar: &ProgressBar,
) -> Result<PassOneSums, CgError> {
    let mut total = PassOneSums::new(acc, per_frame, direct);
    let phases = stride_phases(sources, window, stride)?;
    for (source, skip) in sources.iter().zip(phases) {
        let name = source.name();
        read_ahead(source.pairs(window, (skip, stride), true)?, |pair| {
            total.add_pair(acc, &pair, &name, span, per_frame)?;
            bar.inc(1);
            Ok(())
        })?;
    }
    Ok(total)
}

/// Calls `sum` on each frame pair of `stream` in order, the next pair read and decoded on
/// another thread meanwhile; stops at the first error of either.
fn read_ahead(
    stream: PairStream<'_>,
    mut sum: impl FnMut(FramePair) -> Result<(), CgError>,
) -> Result<(), CgError> {
    std::thread::scope(|scope| {
        let (sender, receiver) = std::sync::mpsc::sync_channel(1);
        scope.spawn(move || {
            for pair in stream {
                // The summing side stopped (an error): nothing more is wanted.
                if sender.send(pair).is_err() {
                    break;
                }
            }
        });
        // Returning drops the receiver, which stops the reader.
        receiver.into_iter().try_for_each(|pair| sum(pair?))
    })
}

/// The error of a time window that holds no particle frame, naming every file's range.
pub(super) fn empty_window(sources: &[&dyn FrameSource], window: TimeWindow) -> CgError {
    let ranges: Vec<String> = sources
        .iter()
        .map(|s| match s.time_range() {
            Some((a, b)) => format!("{} has particle frames from t = {a} to {b}", s.name()),
            None => format!("{} has no particle frames", s.name()),
        })
        .collect();
    let names: Vec<String> = sources.iter().map(|s| s.name()).collect();
    CgError::input(
        names.join(", "),
        format!(
            "no particle frames in the time window [{}, {}]; {}",
            window.t_min,
            window.t_max,
            ranges.join("; ")
        ),
    )
}

/// Notes on what pass one could not count: centres outside the grid, missing contacts.
pub(super) fn note_missing(
    total: &PassOneSums,
    sources: &[&dyn FrameSource],
    span: (f64, f64),
    notes: &mut Vec<String>,
) {
    if total.outside > 0 {
        notes.push(format!(
            "{} of {} particle centres over the frames used ({:.3} %) lie outside the grid y = {:.4}..{:.4} (above the box top or below the wall): their mass is missing from the profiles",
            total.outside,
            total.centres,
            100.0 * total.outside as f64 / total.centres.max(1) as f64,
            span.0,
            span.1
        ));
    }
    if total.contact_frames == 0 {
        let recorded = sources.iter().any(|s| s.has_contacts());
        notes.push(if recorded {
            "no contact frame at the steps of the particle frames used: skipped σ^c, IFD and total σ".to_string()
        } else {
            "no contacts recorded (channel /contacts missing): skipped σ^c, IFD and total σ".to_string()
        });
    }
}

/// The first pass's CG velocity of every width at its grid points.
fn velocity_fields(widths: &[WidthProfile]) -> Vec<Vec<Option<DVec3>>> {
    widths
        .iter()
        .map(|w| {
            w.rows
                .iter()
                .map(|r| r.velocity.map(DVec3::from_array))
                .collect()
        })
        .collect()
}

/// The first pass's `Σ m v⊗v φ` of every width (taken before its sums become rows).
pub(super) fn momentum_flux(total: &PassOneSums) -> Vec<Vec<[f64; 6]>> {
    total
        .sums
        .iter()
        .map(|sums| sums.iter().map(|s| s.momentum_flux).collect())
        .collect()
}

/// T^k_direct's sums from those of pass one (`bands`, `flux`) and its velocity, and the
/// frames summed (see [`crate::direct`]).
pub(super) fn direct_from_pass_one(
    bands: &[DirectBands],
    flux: &[Vec<[f64; 6]>],
    widths: &[WidthProfile],
    frames: u64,
) -> (DirectSums, u64) {
    let velocity = velocity_fields(widths);
    let sums = bands
        .iter()
        .zip(flux)
        .zip(&velocity)
        .map(|((bands, flux), velocity)| bands.direct_sums(flux, velocity))
        .collect();
    (sums, frames)
}

/// Pass two: the sums of the fluctuations about the pass-one CG velocity at each particle
/// centre, per width, and the frames summed.
pub(super) fn pass_two(
    acc: &Accumulator,
    sources: &[&dyn FrameSource],
    window: TimeWindow,
    stride: usize,
    widths: &[WidthProfile],
    bar: &ProgressBar,
) -> Result<(DirectSums, u64), CgError> {
    let velocity = velocity_fields(widths);
    let mut sums = acc.zero_direct_sums();
    let mut frames = 0u64;
    let phases = stride_phases(sources, window, stride)?;
    for (source, skip) in sources.iter().zip(phases) {
        let name = source.name();
        read_ahead(source.pairs(window, (skip, stride), false)?, |pair| {
            acc.check_frame(&pair.particles, &name)?;
            acc.add_direct_kinetic_stress(&pair.particles, &velocity, &mut sums);
            frames += 1;
            bar.inc(1);
            Ok(())
        })?;
    }
    Ok((sums, frames))
}
