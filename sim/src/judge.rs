//! `chute-sim judge`: the regime monitor (model.md §7) replayed on the energy samples of a
//! run file, with the run's own settings or others. An archived run can be judged again
//! under a tighter tolerance or a longer window, and shows where it would then have
//! become steady and stopped, without running it again.

use std::path::Path;

use chute_formats::TrajectoryReader;

use crate::config::RunConfig;
use crate::regime::{Check, Drive, Monitor, Sample, Settings, Verdict};
use crate::resume::energy_through;

/// Settings given on the command line; `None` keeps the run's.
#[derive(Debug, Clone, Copy, Default)]
pub struct Overrides {
    /// Tolerance on |a| / (g sin θ) (`run.steady_tolerance`).
    pub tolerance: Option<f64>,
    /// Largest relative drift per window of ⟨v_x⟩ and KE (`run.drift_tolerance`).
    pub drift_tolerance: Option<f64>,
    /// Length of a judged window (`run.window`).
    pub window: Option<f64>,
    /// Flow recorded after the first steady window before stopping (`run.average_duration`).
    pub average_duration: Option<f64>,
}

/// What the replay found.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The settings it used.
    pub settings: Settings,
    /// Number of energy samples and the time of the last.
    pub samples: usize,
    /// Time of the last energy sample.
    pub last_time: f64,
    /// The energy sample at which a run with `until = "steady"` and these settings would
    /// have stopped (steady confirmed, or at rest); `None`: it would have run past the end
    /// of the file.
    pub stop: Option<f64>,
    /// The final verdict at the stop (or at the end of the file).
    pub verdict: Verdict,
    /// Every check's window and verdict, in time order.
    pub checks: Vec<Check>,
    /// End of the initial transient of each channel over the replayed run, by name.
    pub transients: Vec<(&'static str, Option<f64>)>,
    /// Earlier parts of the run that are not beside the file: the replay starts later than
    /// the run did.
    pub missing_parts: Vec<std::path::PathBuf>,
}

/// Replays the energy samples of `input` (and of its earlier parts) through the monitor
/// with the run's settings changed by `overrides`, as a run with `until = "steady"`.
pub fn replay(input: &Path, overrides: &Overrides) -> anyhow::Result<Replay> {
    let reader = TrajectoryReader::open(input)?;
    let header = reader.header().clone();
    let name = input.display().to_string();
    let config = RunConfig::parse(&name, &header.scene_text, None)?;
    let settings = settings_of(&config.monitor, overrides)?;
    let energy_interval = config.cadence.energy as f64 * header.dt;
    if let Some(message) = crate::config::window_too_short(settings.window, energy_interval) {
        let key = match overrides.window {
            Some(_) => "--window",
            None => "run.window (the run's)",
        };
        anyhow::bail!("{name}: {key} {:?} {message}", settings.window);
    }
    let energy = energy_through(input, &reader)?;
    let first = crate::resume::first_part_path(input);
    let missing_parts = (0..header.part)
        .map(|k| crate::resume::part_path(&first, k))
        .filter(|p| !p.exists())
        .collect();
    let Some(last) = energy.last() else {
        anyhow::bail!("{name}: no energy samples: nothing to judge");
    };
    let last_time = last.time;
    let n = header.particle_species.len();
    let samples = Sample::all_of(&energy, n);
    let drive = Drive::of_run(&header);
    let mut monitor = Monitor::new(drive, settings);
    // A run stops at the first energy sample at or after the monitor's stop time: the
    // sample whose push made the stop known, at the time step · Δt the run gives its end.
    let mut stop = None;
    for (&s, e) in samples.iter().zip(&energy) {
        monitor.push(s);
        if monitor.stop_time().is_some() {
            stop = Some(e.step as f64 * header.dt);
            break;
        }
    }
    let end = stop.unwrap_or(last_time);
    Ok(Replay {
        settings,
        samples: samples.len(),
        last_time,
        stop,
        verdict: monitor.finish(end),
        checks: monitor.checks().to_vec(),
        transients: crate::regime::channel_transient_ends(&samples, end),
        missing_parts,
    })
}

/// The run's monitor settings with the overrides applied, checked as the scene parser
/// checks them; the replay always stops as `until = "steady"` would.
fn settings_of(run: &Settings, o: &Overrides) -> anyhow::Result<Settings> {
    let window = o.window.unwrap_or(run.window);
    let tolerance = o.tolerance.unwrap_or(run.tolerance);
    let drift_tolerance = o.drift_tolerance.unwrap_or(run.drift_tolerance);
    if !(drift_tolerance > 0.0 && drift_tolerance < 1.0) {
        anyhow::bail!(
            "--drift-tolerance {drift_tolerance}: must lie in (0, 1) (a relative change per window)"
        );
    }
    if !(window > 0.0 && window.is_finite()) {
        anyhow::bail!("--window {window}: must be a positive time");
    }
    if !(tolerance > 0.0 && tolerance < 1.0) {
        anyhow::bail!("--tolerance {tolerance}: must lie in (0, 1) (a fraction of g sin θ)");
    }
    // Without --average: the run's, but never shorter than the window (a longer --window
    // alone must not make the run's own averaging duration an error).
    let average = o
        .average_duration
        .unwrap_or_else(|| run.average_duration.map_or(window, |a| a.max(window)));
    if !(average >= window && average.is_finite()) {
        anyhow::bail!("--average {average}: must be at least the window ({window})");
    }
    Ok(Settings {
        window,
        tolerance,
        drift_tolerance,
        average_duration: Some(average),
    })
}
