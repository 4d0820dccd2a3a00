//! Continuation along θ (`continuation = "ascending"` or `"descending"` in a sweep file).
//!
//! The angles of a chain (the points that differ only in θ) run one after the other, each
//! from the final state of the angle before it when that one flowed (steady or relaxing),
//! so that it starts near its own plateau instead of climbing to it from rest. History
//! matters at the edges of the flowing range (a layer set flowing keeps flowing a little
//! below the angle at which one from rest arrests), so where a chain's verdict changes the
//! points on both sides of the change are run again from the scene's own start (the
//! "fresh check", `NAME.fresh.mcap`), going back along the chain until a fresh run agrees
//! with the continued one; the table takes the fresh verdicts and shows the continued ones
//! beside them.

use std::path::{Path, PathBuf};

use chute_formats::{EndReason, RunEnd, TrajectoryReader};
use chute_model::scene::Scene;
use chute_model::state::State;

use super::dir::{state_of, PointState, SweepDir};
use super::exec::{run_to_end, Event, Outcome, Settings};
use super::file::Point;
use super::SweepError;
use crate::regime::regime_name;
use crate::resume::final_checkpoint;
use crate::setup::{base_spheres, default_cache_dir, scene_from};

/// First line of the scene text a continued run stores, naming the run it continues.
pub const CONTINUED_MARKER: &str = "# chute-sim sweep: continued from";

/// How a point's run starts.
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// As its scene says (inserted, at rest or with Bagnold's profile).
    Fresh,
    /// From the final state of this point's run.
    After(&'a Point),
}

impl Start<'_> {
    /// What the progress line says about a run of `first` starting so.
    pub fn describe(&self, first: &Path, dir: &SweepDir) -> String {
        let what = match self {
            Start::After(source) => format!("continuing from {}", source.name),
            Start::Fresh if is_check(first) => "checking from a fresh start".to_string(),
            Start::Fresh => "starting".to_string(),
        };
        format!("{what} ({})", dir.relative(first))
    }
}

fn is_check(first: &Path) -> bool {
    first
        .file_stem()
        .is_some_and(|s| s.to_string_lossy().ends_with(".fresh"))
}

/// Runs the points of `chain` in order, each continuing from the one before when the sweep
/// asks for it and that one flowed, with the fresh checks where the verdict changes.
pub fn run_chain(
    chain: &[&Point],
    dir: &SweepDir,
    settings: &Settings,
    report: &(dyn Fn(&Point, Event) + Sync),
) -> Result<Outcome, SweepError> {
    let mut runner = Runner {
        dir,
        settings,
        report,
        outcome: Outcome::Skipped,
    };
    for (k, point) in chain.iter().enumerate() {
        let source = k
            .checked_sub(1)
            .map(|j| chain[j])
            .filter(|s| settings.continuation && chosen_end(s, dir).is_some_and(|e| flows(&e)));
        let start = source.map_or(Start::Fresh, Start::After);
        if runner.stopped_after(&dir.run_file(point), point, start)? {
            break;
        }
        let changed =
            source.is_some_and(|s| verdict_of(&dir.run_file(point)) != chosen_verdict(s, dir));
        if changed && runner.check_edge(chain, k)? {
            break;
        }
    }
    Ok(runner.outcome)
}

/// The runs of one chain and how they went so far.
struct Runner<'a> {
    dir: &'a SweepDir,
    settings: &'a Settings,
    report: &'a (dyn Fn(&Point, Event) + Sync),
    outcome: Outcome,
}

impl Runner<'_> {
    /// Runs (or resumes, or skips) the run at `first`; whether an interrupt stopped it.
    fn stopped_after(
        &mut self,
        first: &Path,
        point: &Point,
        start: Start,
    ) -> Result<bool, SweepError> {
        let ran = run_to_end(first, point, start, self.dir, self.settings, self.report)?;
        self.outcome = self.outcome.and(ran);
        Ok(self.outcome == Outcome::Interrupted)
    }

    /// The chain's verdict changed at point `k`: runs the continued points from `k` back
    /// fresh, until one below `k` agrees with its continued run; whether an interrupt
    /// stopped it.
    fn check_edge(&mut self, chain: &[&Point], k: usize) -> Result<bool, SweepError> {
        for j in (0..=k).rev() {
            let (point, run) = (chain[j], self.dir.run_file(chain[j]));
            if !is_continued(&run) {
                break;
            }
            let check = self.dir.check_file(point);
            (self.report)(point, Event::Added);
            if self.stopped_after(&check, point, Start::Fresh)? {
                return Ok(true);
            }
            if j < k && verdict_of(&check) == verdict_of(&run) {
                break;
            }
        }
        Ok(false)
    }
}

impl Outcome {
    /// The outcome of two runs in turn: interrupted over finished over skipped.
    fn and(self, next: Outcome) -> Outcome {
        match (self, next) {
            (Outcome::Interrupted, _) | (_, Outcome::Interrupted) => Outcome::Interrupted,
            (Outcome::Finished, _) | (_, Outcome::Finished) => Outcome::Finished,
            _ => Outcome::Skipped,
        }
    }
}

/// Whether a run flowed at its end, so that the next angle may start from its state.
fn flows(end: &RunEnd) -> bool {
    !matches!(end.reason, EndReason::BlowUp { .. })
        && matches!(regime_name(end.regime), "steady" | "relaxing")
}

/// The verdict of a finished run (`blow-up` for one that blew up); `None` while it has
/// not finished.
pub fn verdict_of(first: &Path) -> Option<String> {
    match state_of(first) {
        PointState::Finished(end) => Some(verdict_name(&end)),
        _ => None,
    }
}

/// The regime of a run's end, or `blow-up`.
pub fn verdict_name(end: &RunEnd) -> String {
    match end.reason {
        EndReason::BlowUp { .. } => "blow-up".into(),
        _ => regime_name(end.regime).into(),
    }
}

/// The run the table takes for `point`: its fresh check where one finished, else its run.
pub fn chosen_file(point: &Point, dir: &SweepDir) -> PathBuf {
    let check = dir.check_file(point);
    match state_of(&check) {
        PointState::Finished(_) => check,
        _ => dir.run_file(point),
    }
}

fn chosen_end(point: &Point, dir: &SweepDir) -> Option<RunEnd> {
    match state_of(&chosen_file(point, dir)) {
        PointState::Finished(end) => Some(*end),
        _ => None,
    }
}

fn chosen_verdict(point: &Point, dir: &SweepDir) -> Option<String> {
    chosen_end(point, dir).map(|e| verdict_name(&e))
}

/// The point a run continued from, by the marker in the scene text it stores.
pub fn continued_from(first: &Path) -> Option<String> {
    let reader = TrajectoryReader::open(first).ok()?;
    let line = reader.header().scene_text.lines().next()?.to_string();
    let rest = line.strip_prefix(CONTINUED_MARKER)?;
    Some(
        rest.split_whitespace()
            .next()?
            .trim_end_matches(".mcap")
            .to_string(),
    )
}

fn is_continued(first: &Path) -> bool {
    continued_from(first).is_some()
}

/// `point`'s scene started from the final state of `source`'s chosen run (same particles
/// and base, the clock set back to zero), and the scene text its run stores.
pub fn continued_scene(
    point: &Point,
    source: &Point,
    dir: &SweepDir,
) -> Result<(Scene, String), SweepError> {
    let file = chosen_file(source, dir);
    let checkpoint = final_checkpoint(&file)?;
    let mut state = State::from_checkpoint(&checkpoint);
    let cfg = &point.config;
    if state.positions.len() != cfg.count {
        return Err(SweepError::Mismatch(format!(
            "{}: holds {} particles, point {} has {}: it cannot continue from that run",
            file.display(),
            state.positions.len(),
            point.name,
            cfg.count
        )));
    }
    state.step = 0;
    state.time = 0.0;
    let base = base_spheres(cfg, default_cache_dir().as_deref())?;
    let scene = scene_from(cfg, base, state)?;
    let text = format!(
        "{CONTINUED_MARKER} {} (its state at t = {:.4})\n{}",
        dir.relative(&file).trim_start_matches("points/"),
        checkpoint.time,
        point.text
    );
    Ok((scene, text))
}
