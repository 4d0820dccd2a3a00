//! The sweep table: one row per point from its run files, written as `sweep.csv` and
//! `sweep.json`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use chute_formats::{TimeWindow, TrajectoryReader};
use serde::Serialize;

use super::chain::{chosen_file, continued_from, verdict_name, verdict_of};
use super::dir::{parts_of, state_of, PointState, SweepDir};
use super::file::{Point, Sweep};
use super::measure::{measure_frame, Cell, FrameMeasures};
use super::SweepError;
use crate::stats::{block_length, block_mean, correlation_samples, Estimate};

/// One point's results. Values that the run does not give (no statistics in its RunEnd, no
/// averaging window, an unfinished run) are `None`, written empty.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Row {
    /// Array index.
    pub point: usize,
    /// Point name.
    pub name: String,
    /// Inclination θ in degrees.
    pub theta_deg: f64,
    /// Aspect ratio ζ.
    pub zeta: f64,
    /// Seed.
    pub seed: u64,
    /// Scene file the point was made from.
    pub scene: String,
    /// Regime verdict of the run; `blow-up`, `unfinished` or `missing` otherwise.
    pub verdict: String,
    /// Start of the steady flow found by the regime monitor.
    pub steady_start: Option<f64>,
    /// Time window averaged over.
    pub averaging_window: Option<[f64; 2]>,
    /// Particle frames in the averaging window.
    pub frames: usize,
    /// Mean down-slope velocity ⟨v_x⟩ (from the regime monitor).
    pub mean_velocity_x: Option<Estimate>,
    /// ⟨v_x⟩ / √(g d), d = 2r the particle diameter.
    pub scaled_velocity: Option<Estimate>,
    /// Bulk solid fraction φ.
    pub solid_fraction: Option<Estimate>,
    /// Flow height h.
    pub flow_height: Option<Estimate>,
    /// Solid volume flux per unit width q.
    pub flow_rate: Option<Estimate>,
    /// Froude number ⟨v_x⟩ / √(g h cos θ).
    pub froude: Option<Estimate>,
    /// End of the initial transient the plateau test found (MSER-5 / max N_eff).
    pub transient_end: Option<f64>,
    /// Relative drift of ⟨v_x⟩ per window over the judged window.
    pub velocity_drift: Option<Estimate>,
    /// Relative drift of the kinetic energy per window over the judged window.
    pub kinetic_energy_drift: Option<Estimate>,
    /// Plateau v∞ of the fitted approach v∞ − A e^(−t/T) (relaxing runs).
    pub plateau_velocity: Option<Estimate>,
    /// When the fitted approach would give a steady window (relaxing runs).
    pub steady_by: Option<f64>,
    /// Simulated time the run reached.
    pub end_time: Option<f64>,
    /// Wall-clock seconds of the point's runs (its fresh check included) whose parts
    /// ended properly.
    pub wall_seconds: f64,
    /// First part of the run the row's values come from, relative to the sweep folder.
    pub file: String,
    /// How that run started: `fresh`, or `continued from NAME` (a continuation sweep).
    pub start: String,
    /// The verdict of the point's continued run where a fresh check replaced it (at an
    /// edge of a continuation chain).
    pub continued_verdict: Option<String>,
}

/// Builds the row of every point from the run files in `dir`.
pub fn collect(sweep: &Sweep, dir: &SweepDir) -> Result<Vec<Row>, SweepError> {
    sweep.points.iter().map(|p| row_of(p, dir)).collect()
}

fn row_of(point: &Point, dir: &SweepDir) -> Result<Row, SweepError> {
    let cfg = &point.config;
    let mut row = Row {
        point: point.index,
        name: point.name.clone(),
        theta_deg: cfg.inclination_deg,
        zeta: cfg.shape().aspect_ratio(),
        seed: cfg.seed,
        scene: point.scene.clone(),
        verdict: "missing".into(),
        steady_start: None,
        averaging_window: None,
        frames: 0,
        mean_velocity_x: None,
        scaled_velocity: None,
        solid_fraction: None,
        flow_height: None,
        flow_rate: None,
        froude: None,
        transient_end: None,
        velocity_drift: None,
        kinetic_energy_drift: None,
        plateau_velocity: None,
        steady_by: None,
        end_time: None,
        wall_seconds: 0.0,
        file: String::new(),
        start: "fresh".into(),
        continued_verdict: None,
    };
    let (run, chosen) = (dir.run_file(point), chosen_file(point, dir));
    row.file = dir.relative(&chosen);
    if let Some(source) = continued_from(&chosen) {
        row.start = format!("continued from {source}");
    }
    if chosen != run {
        row.continued_verdict = verdict_of(&run);
    }
    let end = match state_of(&chosen) {
        PointState::Missing => return Ok(row),
        PointState::Finished(end) => *end,
        PointState::Resumable(_) | PointState::Restart => {
            row.verdict = "unfinished".into();
            return Ok(row);
        }
    };
    let parts = parts_of(&chosen);
    row.wall_seconds =
        wall_seconds(&parts_of(&run)) + wall_seconds(&parts_of(&dir.check_file(point)));
    row.end_time = Some(end.time);
    row.verdict = verdict_name(&end);
    let Some(stats) = &end.statistics else {
        return Ok(row);
    };
    row.steady_start = stats.steady_start;
    row.mean_velocity_x = Some(stats.mean_velocity_x);
    if let Some(p) = &stats.plateau {
        row.transient_end = p.transient_end;
        row.velocity_drift = Some(p.velocity_drift);
        row.kinetic_energy_drift = Some(p.kinetic_energy_drift);
        row.plateau_velocity = p.approach.map(|a| a.plateau);
        row.steady_by = p.approach.map(|a| a.steady_by);
    }
    let g = cfg.physics.gravity.length();
    let d = 2.0 * cfg.shape().radius;
    row.scaled_velocity = Some(scaled(stats.mean_velocity_x, (g * d).sqrt()));
    let Some(window) = stats.averaging_window else {
        return Ok(row);
    };
    row.averaging_window = Some(window);
    let bulk = bulk_measures(&parts, cfg, window)?;
    row.frames = bulk.frames;
    row.solid_fraction = Some(bulk.solid_fraction);
    row.flow_height = Some(bulk.flow_height);
    row.flow_rate = Some(bulk.flow_rate);
    let cos = cfg.inclination_deg.to_radians().cos();
    row.froude = Some(froude(stats.mean_velocity_x, bulk.flow_height, g * cos));
    Ok(row)
}

/// The means over a time window of what each particle frame says about the layer
/// ([`measure_frame`]), with block-averaged errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BulkMeasures {
    /// Particle frames in the window.
    pub frames: usize,
    /// Bulk solid fraction φ.
    pub solid_fraction: Estimate,
    /// Flow height h.
    pub flow_height: Estimate,
    /// Solid volume flux per unit width q.
    pub flow_rate: Estimate,
}

/// The bulk measures of the run whose parts are `parts` (a run of the scene `cfg`) over
/// the frames in `window`: what a sweep row gives for its averaging window.
pub fn bulk_measures(
    parts: &[PathBuf],
    cfg: &crate::config::RunConfig,
    window: [f64; 2],
) -> Result<BulkMeasures, SweepError> {
    let cell = Cell {
        particle_volume: cfg.shape().mass() / cfg.shape().density,
        area: cfg.physics.box_size.x * cfg.physics.box_size.z,
    };
    let frames = frame_measures(parts, TimeWindow::new(window[0], window[1]), cell)?;
    let series = |f: fn(&FrameMeasures) -> f64| -> Vec<f64> { frames.iter().map(f).collect() };
    Ok(BulkMeasures {
        frames: frames.len(),
        solid_fraction: mean_of(&series(|m| m.solid_fraction)),
        flow_height: mean_of(&series(|m| m.flow_height)),
        flow_rate: mean_of(&series(|m| m.flow_rate)),
    })
}

fn wall_seconds(parts: &[PathBuf]) -> f64 {
    parts
        .iter()
        .filter_map(|p| TrajectoryReader::open(p).ok()?.run_end().ok()?)
        .map(|e| e.wall_seconds)
        .sum()
}

/// The measures of every particle frame of the run in `window`, one per step: a part's
/// frames after its last checkpoint are superseded by the next part's.
fn frame_measures(
    parts: &[PathBuf],
    window: TimeWindow,
    cell: Cell,
) -> Result<Vec<FrameMeasures>, SweepError> {
    let mut by_step = BTreeMap::new();
    for part in parts {
        let reader = TrajectoryReader::open(part)?;
        for frame in reader.particle_frames(window, 1)? {
            let f = frame?;
            let ys: Vec<f64> = f.positions.iter().map(|p| p[1] as f64).collect();
            let vx: Vec<f64> = f.velocities.iter().map(|v| v[0] as f64).collect();
            by_step.insert(f.step, measure_frame(&ys, &vx, cell));
        }
    }
    Ok(by_step.into_values().collect())
}

/// Mean of a frame series with its block-averaged error.
fn mean_of(x: &[f64]) -> Estimate {
    block_mean(x, block_length(correlation_samples(x)))
}

fn scaled(e: Estimate, scale: f64) -> Estimate {
    Estimate {
        value: e.value / scale,
        error: e.error / scale,
    }
}

/// Fr = v / √(g cos θ h), its error from those of v and h (independent, first order).
fn froude(v: Estimate, h: Estimate, g_cos: f64) -> Estimate {
    let root = (g_cos * h.value).sqrt();
    let value = v.value / root;
    Estimate {
        value,
        error: ((v.error / root).powi(2) + (value * h.error / (2.0 * h.value)).powi(2)).sqrt(),
    }
}

/// Column names of `sweep.csv`, in order.
pub const CSV_COLUMNS: &[&str] = &[
    "point",
    "name",
    "theta_deg",
    "zeta",
    "seed",
    "scene",
    "verdict",
    "steady_start",
    "average_from",
    "average_to",
    "frames",
    "vx",
    "vx_err",
    "vx_over_sqrt_gd",
    "vx_over_sqrt_gd_err",
    "phi",
    "phi_err",
    "h",
    "h_err",
    "q",
    "q_err",
    "froude",
    "froude_err",
    "end_time",
    "wall_s",
    "file",
    "transient_end",
    "vx_drift",
    "vx_drift_err",
    "ke_drift",
    "ke_drift_err",
    "v_plateau",
    "v_plateau_err",
    "steady_by",
    "start",
    "continued_verdict",
];

/// A number as the CSV writes it: shortest text that reads back exactly; empty for none.
fn number(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v}"),
        _ => String::new(),
    }
}

fn estimate(e: Option<Estimate>) -> [String; 2] {
    [number(e.map(|e| e.value)), number(e.map(|e| e.error))]
}

/// A text field, quoted when it holds a comma or a quote.
fn text(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The table as CSV, one header line and one line per row.
pub fn to_csv(rows: &[Row]) -> String {
    let mut out = CSV_COLUMNS.join(",");
    out.push('\n');
    for r in rows {
        let window = r.averaging_window;
        let mut fields = vec![
            r.point.to_string(),
            text(&r.name),
            number(Some(r.theta_deg)),
            number(Some(r.zeta)),
            r.seed.to_string(),
            text(&r.scene),
            r.verdict.clone(),
            number(r.steady_start),
            number(window.map(|w| w[0])),
            number(window.map(|w| w[1])),
            r.frames.to_string(),
        ];
        for e in [
            r.mean_velocity_x,
            r.scaled_velocity,
            r.solid_fraction,
            r.flow_height,
            r.flow_rate,
            r.froude,
        ] {
            fields.extend(estimate(e));
        }
        fields.extend([
            number(r.end_time),
            number(Some(r.wall_seconds)),
            text(&r.file),
            number(r.transient_end),
        ]);
        for e in [r.velocity_drift, r.kinetic_energy_drift, r.plateau_velocity] {
            fields.extend(estimate(e));
        }
        fields.extend([
            number(r.steady_by),
            text(&r.start),
            r.continued_verdict.clone().unwrap_or_default(),
        ]);
        let _ = writeln!(out, "{}", fields.join(","));
    }
    out
}

/// Writes `sweep.csv` and `sweep.json` into `dir`; returns their paths.
pub fn write_table(rows: &[Row], dir: &Path) -> Result<Vec<PathBuf>, SweepError> {
    let csv = dir.join("sweep.csv");
    let json = dir.join("sweep.json");
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SweepError::Io { path, source }
    };
    std::fs::write(&csv, to_csv(rows)).map_err(io(&csv))?;
    let text = serde_json::to_string_pretty(rows).map_err(SweepError::Json)?;
    std::fs::write(&json, text + "\n").map_err(io(&json))?;
    Ok(vec![csv, json])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn froude_error_combines_velocity_and_height() {
        let v = Estimate {
            value: 2.0,
            error: 0.2,
        };
        let h = Estimate {
            value: 4.0,
            error: 0.4,
        };
        let fr = froude(v, h, 1.0);
        assert!((fr.value - 1.0).abs() < 1e-12);
        // 10 % from v, 5 % from h (h enters as its square root).
        assert!((fr.error - (0.01f64 + 0.0025).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn missing_values_are_empty_fields() {
        assert_eq!(number(None), "");
        assert_eq!(number(Some(f64::NAN)), "");
        assert_eq!(number(Some(0.1)), "0.1");
        assert_eq!(text("a,b"), "\"a,b\"");
    }
}
