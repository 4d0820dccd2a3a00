//! `chute-sim judge`: the regime monitor (model.md §7) replayed on the energy samples of a
//! run file, with the run's own settings or others. An archived run can be judged again
//! under a tighter tolerance or a longer window, and shows where it would then have
//! become steady and stopped, without running it again.

use std::path::Path;

use chute_formats::TrajectoryReader;

use crate::config::RunConfig;
use crate::regime::{
    regime_name, statistics_lines, Check, Drive, Monitor, Sample, Settings, Verdict,
};
use crate::resume::energy_through;
use crate::stats::Estimate;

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

impl Replay {
    /// Prints what the replay of `input` found: a warning on stderr for the parts it went
    /// without, then on stdout the settings, with `checks` every check, the stop, the
    /// verdict with its statistics and each channel's transient end.
    pub fn print(&self, input: &Path, checks: bool) {
        self.warn_missing_parts(input);
        let s = &self.settings;
        println!(
            "{}: {} energy samples to t = {:.4}; window {:.4}, tolerance {}, drift tolerance {}, averaging {:.4}",
            input.display(),
            self.samples,
            self.last_time,
            s.window,
            s.tolerance,
            s.drift_tolerance,
            s.average_duration.unwrap_or(s.window)
        );
        if checks {
            self.print_checks();
        }
        match self.stop {
            Some(t) => println!("a run until steady would stop at t = {t:.4}"),
            None => println!(
                "a run until steady would not have stopped by t = {:.4} (the end of the file)",
                self.last_time
            ),
        }
        let v = &self.verdict;
        println!("verdict: {}: {}", regime_name(v.regime), v.detail);
        for line in v.statistics.iter().flat_map(statistics_lines) {
            println!("  {line}");
        }
        self.print_transients();
    }

    /// Says which earlier parts of the run the replay went without.
    fn warn_missing_parts(&self, input: &Path) {
        let names: Vec<String> = self
            .missing_parts
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        let (what, them) = match names.len() {
            0 => return,
            1 => ("(an earlier part of its run) is", "it"),
            _ => ("(earlier parts of its run) are", "them"),
        };
        eprintln!(
            "warning: {} {what} not beside {}: judged without {them}, from a later start than the run's",
            names.join(", "),
            input.display(),
        );
    }

    /// One line per check: its window, verdict, a/(g sin θ), ⟨v_x⟩, drifts and transient end.
    fn print_checks(&self) {
        println!("# t_start t_end verdict a/(g sin θ) error <v_x> v_x_drift error ke_drift error transient_end");
        let nan = Estimate {
            value: f64::NAN,
            error: f64::NAN,
        };
        for c in &self.checks {
            let st = c.verdict.statistics.as_ref();
            let a = st.map_or(nan, |st| st.acceleration);
            let v = st.map_or(f64::NAN, |st| st.mean_velocity_x.value);
            let p = st.and_then(|st| st.plateau);
            let dv = p.map_or(nan, |p| p.velocity_drift);
            let dk = p.map_or(nan, |p| p.kinetic_energy_drift);
            let te = p.and_then(|p| p.transient_end).unwrap_or(f64::NAN);
            let name = regime_name(c.verdict.regime);
            let (t0, t1) = c.window;
            println!(
                "{t0:.4} {t1:.4} {name} {:+.5} {:.5} {v:.5} {:+.5} {:.5} {:+.5} {:.5} {te:.4}",
                a.value, a.error, dv.value, dv.error, dk.value, dk.error
            );
        }
    }

    /// Where each channel's initial transient ends, up to the stop (or the end of the file).
    fn print_transients(&self) {
        let ends: Vec<String> = self
            .transients
            .iter()
            .map(|(name, t)| {
                let at = t.map_or("not in the first half".into(), |t| format!("t = {t:.4}"));
                format!("{name} {at}")
            })
            .collect();
        println!(
            "transient ends by channel over t ≤ {:.4}: {}",
            self.stop.unwrap_or(self.last_time),
            ends.join(", ")
        );
    }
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
