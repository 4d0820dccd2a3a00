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
use crate::sweep::table::BulkMeasures;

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

/// One replica of [`judge_replicas`]: its file, seed and verdict over the common stretch.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Member {
    /// The run file.
    pub file: std::path::PathBuf,
    /// Its seed.
    pub seed: u64,
    /// End of its transient over its run up to the common end.
    pub transient_end: Option<f64>,
    /// Its own verdict over the common stretch (none when there was no stretch).
    pub regime: Option<chute_formats::Regime>,
    /// Its statistics over the common stretch.
    pub statistics: Option<chute_formats::RegimeStatistics>,
    /// Its bulk φ, flow height and flow rate over the common stretch.
    pub bulk: Option<BulkMeasures>,
}

/// What `chute-sim judge` of several replicas found (`--json` prints it).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplicaReplay {
    /// The verdict of the mean flow.
    pub regime: chute_formats::Regime,
    /// Its reason.
    pub detail: String,
    /// The pooled statistics over the common stretch (its averaging window when steady).
    pub statistics: Option<chute_formats::RegimeStatistics>,
    /// The common stretch after every transient, up to the earliest end.
    pub stretch: Option<[f64; 2]>,
    /// ⟨v_x⟩ / √(g d) of the mean flow (d = 2r), pooled as ⟨v_x⟩ is.
    pub velocity_over_sqrt_gd: Option<Estimate>,
    /// The replicas' bulk solid fraction over the stretch, pooled.
    pub solid_fraction: Option<Estimate>,
    /// The replicas' flow height over the stretch, pooled.
    pub flow_height: Option<Estimate>,
    /// The window length, tolerance and drift tolerance judged with.
    pub window: f64,
    /// Tolerance on |a| / (g sin θ).
    pub tolerance: f64,
    /// Largest drift per window.
    pub drift_tolerance: f64,
    /// Each replica.
    pub members: Vec<Member>,
}

/// Judges the runs `inputs` (replicas of one scene with different seeds) together by the
/// plateau test over replicas (model.md §7), with the first run's settings changed by
/// `overrides`. Refuses files that are not replicas of one scene (other gravity, time step,
/// particles or contact law) or that share a seed (they would not be independent).
pub fn replay_replicas(
    inputs: &[std::path::PathBuf],
    overrides: &Overrides,
) -> anyhow::Result<ReplicaReplay> {
    use chute_regime::replicas::{judge_replicas, pooled};
    let mut runs = Vec::new();
    let mut headers: Vec<chute_formats::RunHeader> = Vec::new();
    let mut settings = None;
    for input in inputs {
        let reader = TrajectoryReader::open(input)?;
        let header = reader.header().clone();
        let name = input.display().to_string();
        if settings.is_none() {
            let config = RunConfig::parse(&name, &header.scene_text, None)?;
            settings = Some(settings_of(&config.monitor, overrides)?);
        }
        if let Some(k) = headers.iter().position(|h| h.seed == header.seed) {
            anyhow::bail!(
                "{name}: has seed {}, as {} has: replicas judged together need different seeds",
                header.seed,
                inputs[k].display()
            );
        }
        if let Some(first) = headers.first() {
            if let Some(what) = scene_difference(first, &header) {
                anyhow::bail!(
                    "{name}: is not a replica of {}: {what}",
                    inputs[0].display()
                );
            }
        }
        let cadence = RunConfig::parse(&name, &header.scene_text, None)?
            .cadence
            .energy;
        let energy = energy_of_run(input, cadence)?;
        if energy.is_empty() {
            anyhow::bail!("{name}: no energy samples: nothing to judge");
        }
        runs.push(Sample::all_of(&energy, header.particle_species.len()));
        headers.push(header);
    }
    let settings = settings.expect("at least one input");
    let drive = Drive::of_run(&headers[0]);
    let r = judge_replicas(&runs, &drive, &settings);
    let mut members = Vec::new();
    for (k, (file, h)) in inputs.iter().zip(&headers).enumerate() {
        let bulk = match r.stretch {
            Some(window) if !r.members.is_empty() => Some(bulk_of(file, h, window)?),
            _ => None,
        };
        members.push(Member {
            file: file.clone(),
            seed: h.seed,
            transient_end: r.transients[k],
            regime: r.members.get(k).map(|v| v.regime),
            statistics: r.members.get(k).and_then(|v| v.statistics.clone()),
            bulk,
        });
    }
    let bulk_pool = |f: fn(&BulkMeasures) -> Estimate| {
        members
            .iter()
            .map(|m| m.bulk.as_ref().map(f))
            .collect::<Option<Vec<Estimate>>>()
            .map(|x| pooled(&x))
    };
    let config = RunConfig::parse(
        &inputs[0].display().to_string(),
        &headers[0].scene_text,
        None,
    )?;
    let sqrt_gd = (config.physics.gravity.length() * 2.0 * config.shape().radius).sqrt();
    let velocity = r.verdict.statistics.as_ref().map(|st| Estimate {
        value: st.mean_velocity_x.value / sqrt_gd,
        error: st.mean_velocity_x.error / sqrt_gd,
    });
    Ok(ReplicaReplay {
        regime: r.verdict.regime,
        detail: r.verdict.detail,
        statistics: r.verdict.statistics,
        stretch: r.stretch,
        velocity_over_sqrt_gd: velocity,
        solid_fraction: bulk_pool(|b| b.solid_fraction),
        flow_height: bulk_pool(|b| b.flow_height),
        window: settings.window,
        tolerance: settings.tolerance,
        drift_tolerance: settings.drift_tolerance,
        members,
    })
}

/// The bulk measures of the run `file` (with its earlier parts) over `window`.
/// The energy samples of the whole run that `input` is a part of, from its first part to
/// the latest beside it, as the uninterrupted run wrote them: those on the energy cadence
/// of `cadence` steps and the run's last. A replica named by its first part would otherwise
/// end where its run was first interrupted, and the extra sample each earlier part wrote at
/// its own last step would put the replicas' samples out of step.
fn energy_of_run(input: &Path, cadence: u64) -> anyhow::Result<Vec<chute_formats::EnergySample>> {
    let parts = crate::resume::parts_of(&crate::resume::first_part_path(input));
    let latest = parts
        .last()
        .map_or_else(|| input.to_path_buf(), Clone::clone);
    let reader = TrajectoryReader::open(&latest)?;
    let mut energy = energy_through(&latest, &reader)?;
    let end = energy.last().map(|e| e.step);
    energy.retain(|e| (cadence > 0 && e.step % cadence == 0) || Some(e.step) == end);
    Ok(energy)
}

fn bulk_of(
    file: &Path,
    header: &chute_formats::RunHeader,
    window: [f64; 2],
) -> anyhow::Result<BulkMeasures> {
    let name = file.display().to_string();
    let config = RunConfig::parse(&name, &header.scene_text, None)?;
    let parts = crate::resume::parts_of(&crate::resume::first_part_path(file));
    Ok(crate::sweep::table::bulk_measures(&parts, &config, window)?)
}

/// What makes `b` a run of another scene than `a` (the seed and the run's length and stop
/// rule aside), if anything.
fn scene_difference(a: &chute_formats::RunHeader, b: &chute_formats::RunHeader) -> Option<String> {
    [
        ("gravity", a.gravity == b.gravity),
        ("time step", a.dt == b.dt),
        ("box", a.box_size == b.box_size),
        (
            "particles",
            a.species == b.species && a.particle_species == b.particle_species,
        ),
        ("contact law", a.contact_law == b.contact_law),
        ("base", a.base.centres.len() == b.base.centres.len()),
    ]
    .into_iter()
    .find(|(_, equal)| !equal)
    .map(|(what, _)| format!("its {what} differs"))
}

impl ReplicaReplay {
    /// Prints the replicas' verdict: one line per replica, then the pooled verdict with its
    /// statistics.
    pub fn print(&self) {
        println!(
            "{} replicas; window {:.4}, tolerance {}, drift tolerance {}",
            self.members.len(),
            self.window,
            self.tolerance,
            self.drift_tolerance
        );
        println!("# file seed transient_end regime <v_x> v_x_drift error ke_drift error");
        for m in &self.members {
            let st = m.statistics.as_ref();
            let p = st.and_then(|s| s.plateau);
            let f = |e: Option<Estimate>| {
                e.map_or("-".to_string(), |e| {
                    format!("{:+.5} {:.5}", e.value, e.error)
                })
            };
            println!(
                "{} {} {} {} {} {} {}",
                m.file.display(),
                m.seed,
                m.transient_end.map_or("-".into(), |t| format!("{t:.4}")),
                m.regime.map_or("-", regime_name),
                st.map_or("-".into(), |s| format!("{:.5}", s.mean_velocity_x.value)),
                f(p.map(|p| p.velocity_drift)),
                f(p.map(|p| p.kinetic_energy_drift)),
            );
        }
        println!("verdict: {}: {}", regime_name(self.regime), self.detail);
        for line in self.statistics.iter().flat_map(statistics_lines) {
            println!("  {line}");
        }
        let show = |e: Estimate| format!("{:+.4} ± {:.4}", e.value, e.error);
        for (name, value) in [
            ("⟨v_x⟩ / √(g d)", self.velocity_over_sqrt_gd),
            ("bulk φ", self.solid_fraction),
            ("flow height", self.flow_height),
        ] {
            if let Some(v) = value {
                println!("  {name:<19} {}", show(v));
            }
        }
    }
}
