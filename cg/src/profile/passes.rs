//! The two passes over the frames (rayon over the frames of each source, one set of sums per
//! thread): pass one sums every field but T^k_direct; pass two, given pass one's velocity,
//! the fluctuations about it at each particle centre.

use chute_formats::{ParticleFrame, TimeWindow};
use glam::DVec3;
use indicatif::ProgressBar;
use rayon::prelude::*;

use super::results::WidthProfile;
use super::sources::{FramePair, FrameSource};
use crate::accumulate::Accumulator;
use crate::error::CgError;
use crate::field_set::{add_into, DirectSums, FieldSums};
use crate::params::Grid;

/// Per-thread sums of pass one.
pub(super) struct PassOneSums {
    /// The field sums of every width.
    pub sums: Vec<Vec<FieldSums>>,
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
    /// Particle centres summed over frames.
    centres: u64,
}

impl PassOneSums {
    /// Zero sums; with room for one frame's sums when the kinetic stress is per frame.
    fn new(acc: &Accumulator, per_frame: bool) -> Self {
        let zero = || acc.zero_sums();
        PassOneSums {
            sums: zero(),
            scratch: if per_frame { zero() } else { Vec::new() },
            histogram: vec![0.0; acc.orientation_bins],
            frames: 0,
            contact_frames: 0,
            outside: 0,
            centres: 0,
        }
    }

    /// Adds one frame pair: its particles' fields, its contacts' stress and force density,
    /// and (per-frame kinetic stress) that frame's M − P⊗P/ρ.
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
        acc.add_particles(&pair.particles, target, &mut self.histogram);
        if let Some(contacts) = &pair.contacts {
            acc.add_contacts(&pair.particles, contacts, target, source)?;
            self.contact_frames += 1;
        }
        if per_frame {
            acc.add_frame_kinetic_stress(&self.scratch, &mut self.sums);
            add_into(&mut self.sums, &self.scratch);
        }
        self.frames += 1;
        Ok(())
    }

    /// The sums of two threads together.
    fn merge(mut self, other: PassOneSums) -> PassOneSums {
        add_into(&mut self.sums, &other.sums);
        for (a, b) in self.histogram.iter_mut().zip(&other.histogram) {
            *a += b;
        }
        self.frames += other.frames;
        self.contact_frames += other.contact_frames;
        self.outside += other.outside;
        self.centres += other.centres;
        self
    }
}

/// Lowest and highest grid point over all widths.
pub(super) fn grid_span(grids: &[Grid]) -> (f64, f64) {
    grids
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), g| {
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

/// Pass one over every source's frame pairs: everything but T^k_direct.
pub(super) fn pass_one(
    acc: &Accumulator,
    sources: &[&dyn FrameSource],
    window: TimeWindow,
    stride: usize,
    per_frame: bool,
    bar: &ProgressBar,
) -> Result<PassOneSums, CgError> {
    let span = grid_span(&acc.grids);
    // Merged without zero identities: the sums are kept once per thread and no more (at
    // 1,000 widths each copy is hundreds of megabytes).
    let mut total: Option<PassOneSums> = None;
    for source in sources {
        let name = source.name();
        let stream = source.pairs(window, stride, true)?;
        let part = stream
            .par_bridge()
            .try_fold(
                || PassOneSums::new(acc, per_frame),
                |mut sums, pair| -> Result<PassOneSums, CgError> {
                    sums.add_pair(acc, &pair?, &name, span, per_frame)?;
                    bar.inc(1);
                    Ok(sums)
                },
            )
            .try_reduce_with(|a, b| Ok(a.merge(b)))
            .transpose()?;
        total = match (total, part) {
            (Some(t), Some(p)) => Some(t.merge(p)),
            (t, p) => t.or(p),
        };
    }
    Ok(total.unwrap_or_else(|| PassOneSums::new(acc, false)))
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
    let velocity: Vec<Vec<Option<DVec3>>> = widths
        .iter()
        .map(|w| {
            w.rows
                .iter()
                .map(|r| r.velocity.map(DVec3::from_array))
                .collect()
        })
        .collect();
    let zero = || (acc.zero_direct_sums(), 0u64);
    let mut direct: Option<(DirectSums, u64)> = None;
    for source in sources {
        let name = source.name();
        let stream = source.pairs(window, stride, false)?;
        let part = stream
            .par_bridge()
            .try_fold(zero, |(mut sums, frames), pair| -> Result<_, CgError> {
                let pair = pair?;
                acc.check_frame(&pair.particles, &name)?;
                acc.add_direct_kinetic_stress(&pair.particles, &velocity, &mut sums);
                bar.inc(1);
                Ok((sums, frames + 1))
            })
            .try_reduce_with(|a, b| Ok(add_direct(a, b)))
            .transpose()?;
        direct = match (direct, part) {
            (Some(d), Some(p)) => Some(add_direct(d, p)),
            (d, p) => d.or(p),
        };
    }
    Ok(direct.unwrap_or_else(zero))
}

/// The direct sums and frame counts of two threads together.
fn add_direct((mut a, n): (DirectSums, u64), (b, m): (DirectSums, u64)) -> (DirectSums, u64) {
    add_into(&mut a, &b);
    (a, n + m)
}
