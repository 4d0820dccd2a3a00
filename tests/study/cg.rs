//! Study 5: coarse-graining settings (w, cutoff, n_q, frame stride) and the output cadence,
//! on a trajectory file of the reduced chute.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use chute_cg::{MassModel, Params, Profiler, Profiles};
use chute_formats::EndReason;
use chute_model::scene::Scene;
use chute_sim::config::RunConfig;
use chute_sim::run::{run as run_sim, RunOptions};

use crate::study::common::{bulk_layer, chute_config, standard_error, timed, Mode};

/// One coarse-graining setting's result.
pub struct CgRow {
    /// The setting.
    pub label: String,
    /// The x value to plot (w, c, n_q or stride).
    pub setting: f64,
    /// Statistical error of the bulk mean velocity: standard error over time blocks.
    pub velocity_error: f64,
    /// Statistical error of the solid-fraction profile: bulk mean of the pointwise standard
    /// error over time blocks, relative to the bulk solid fraction.
    pub profile_error: f64,
    /// Momentum-balance residual: RMS over the bulk of σ_yy − g_y-weight above, relative to
    /// the weight at the bottom of the bulk.
    pub balance_residual: f64,
    /// Difference to the reference setting of its group (see the report), relative; `None`
    /// for a group without a reference.
    pub difference: Option<f64>,
    /// Wall seconds of the profile run over all frames.
    pub seconds: f64,
    /// File bytes this setting implies (stride: the file written at that cadence).
    pub bytes: Option<u64>,
}

/// One output cadence's file size and run cost.
pub struct CadenceRow {
    /// Time between particle (and contact) frames.
    pub interval: f64,
    /// File megabytes per simulated time unit.
    pub mb_per_time: f64,
    /// Wall seconds per simulated time unit of the run writing it.
    pub seconds_per_time: f64,
}

/// All results of study 5.
pub struct CgStudy {
    /// Kernel widths.
    pub widths: Vec<CgRow>,
    /// Cutoff 3w against 6w.
    pub cutoffs: Vec<CgRow>,
    /// Mass elements.
    pub elements: Vec<CgRow>,
    /// Frame strides.
    pub strides: Vec<CgRow>,
    /// Output cadences.
    pub cadences: Vec<CadenceRow>,
    /// Frames in the file, simulated time, file bytes.
    pub frames: u64,
    /// Simulated time of the file.
    pub time: f64,
    /// File size.
    pub file_bytes: u64,
    /// Bulk layer used for the bulk means.
    pub bulk: (f64, f64),
    /// Time blocks of the block averaging.
    pub blocks: usize,
}

/// Writes a trajectory of `time` from the spun-up `chute` with frames every `interval`.
fn simulate(
    cfg: &RunConfig,
    chute: &Scene,
    path: &Path,
    time: f64,
    interval: f64,
) -> Result<(u64, f64)> {
    let mut cfg = cfg.clone();
    cfg.physics.dt = chute.physics.dt;
    cfg.steps = (time / chute.physics.dt).round() as u64;
    let frame_steps = ((interval / chute.physics.dt).round() as u64).max(1);
    cfg.cadence.particles = frame_steps;
    cfg.cadence.contacts = frame_steps;
    cfg.cadence.checkpoint = 0;
    let mut engine = chute_cpu::CpuEngine::new(chute)?;
    let mut opts = RunOptions::new(path, cfg.text.clone());
    opts.warnings = false;
    let summary = run_sim(&cfg, chute, &mut engine, &opts)?;
    if summary.reason != EndReason::Completed {
        return Err(anyhow!(
            "study run into {} ended: {:?}",
            path.display(),
            summary.error
        ));
    }
    Ok((summary.file_bytes, summary.wall_seconds / time))
}

fn profile(path: &Path, params: Params) -> Result<Profiles> {
    Ok(Profiler::new(params).quiet(true).run(&[path])?)
}

fn in_bulk(y: f64, bulk: (f64, f64)) -> bool {
    y >= bulk.0 && y <= bulk.1
}

/// Mass-weighted mean x velocity over the bulk.
fn bulk_velocity(p: &Profiles, bulk: (f64, f64)) -> f64 {
    let rows = p.widths[0].rows.iter().filter(|r| in_bulk(r.y, bulk));
    let (mut momentum, mut mass) = (0.0, 0.0);
    for r in rows {
        if let Some(v) = r.velocity {
            momentum += r.density * v[0];
            mass += r.density;
        }
    }
    momentum / mass
}

fn bulk_solid_fraction(p: &Profiles, bulk: (f64, f64)) -> f64 {
    let values: Vec<f64> = p.widths[0]
        .rows
        .iter()
        .filter(|r| in_bulk(r.y, bulk))
        .map(|r| r.solid_fraction)
        .collect();
    values.iter().sum::<f64>() / values.len() as f64
}

/// RMS over the bulk of σ_yy(y) − (−g_y) ∫_y ρ dy', relative to the weight at the bulk bottom.
fn balance_residual(p: &Profiles, bulk: (f64, f64)) -> f64 {
    let rows = &p.widths[0].rows;
    let dy = rows[1].y - rows[0].y;
    let mut weight = vec![0.0; rows.len()];
    for k in (0..rows.len() - 1).rev() {
        weight[k] =
            weight[k + 1] - p.gravity[1] * 0.5 * (rows[k].density + rows[k + 1].density) * dy;
    }
    let bottom = rows
        .iter()
        .position(|r| r.y >= bulk.0)
        .map_or(1.0, |k| weight[k]);
    let residuals: Vec<f64> = rows
        .iter()
        .zip(&weight)
        .filter(|(r, _)| in_bulk(r.y, bulk))
        .filter_map(|(r, w)| r.total_stress.map(|s| s[4] - w))
        .collect();
    (residuals.iter().map(|d| d * d).sum::<f64>() / residuals.len() as f64).sqrt() / bottom
}

/// Block-averaging errors of the bulk velocity and the solid-fraction profile for `params`.
fn block_errors(
    path: &Path,
    params: &Params,
    time: f64,
    blocks: usize,
    bulk: (f64, f64),
) -> Result<(f64, f64)> {
    let mut velocities = Vec::new();
    let mut profiles: Vec<Vec<f64>> = Vec::new();
    for b in 0..blocks {
        let span = time / blocks as f64;
        let p = profile(
            path,
            Params {
                t_min: Some(b as f64 * span),
                t_max: Some((b as f64 + 1.0) * span - 1e-9),
                direct_pass: false,
                ..params.clone()
            },
        )?;
        velocities.push(bulk_velocity(&p, bulk));
        profiles.push(
            p.widths[0]
                .rows
                .iter()
                .filter(|r| in_bulk(r.y, bulk))
                .map(|r| r.solid_fraction)
                .collect(),
        );
    }
    let points = profiles[0].len();
    let pointwise: Vec<f64> = (0..points)
        .map(|k| standard_error(&profiles.iter().map(|p| p[k]).collect::<Vec<_>>()))
        .collect();
    let mean_profile: f64 = profiles.iter().flatten().sum::<f64>() / (points * blocks) as f64;
    let profile_error = pointwise.iter().sum::<f64>() / points as f64 / mean_profile;
    Ok((standard_error(&velocities), profile_error))
}

/// Largest difference of the bulk solid-fraction profile and of σ_yy between two profile
/// runs, relative to the bulk solid fraction and to the largest σ_yy of the reference.
fn difference(a: &Profiles, reference: &Profiles, bulk: (f64, f64)) -> f64 {
    let phi = bulk_solid_fraction(reference, bulk);
    let sigma_max = reference.widths[0]
        .rows
        .iter()
        .filter_map(|r| r.total_stress.map(|s| s[4].abs()))
        .fold(0.0, f64::max);
    a.widths[0]
        .rows
        .iter()
        .zip(&reference.widths[0].rows)
        .filter(|(r, _)| in_bulk(r.y, bulk))
        .map(|(x, r)| {
            let dphi = (x.solid_fraction - r.solid_fraction).abs() / phi;
            let dsigma = match (x.total_stress, r.total_stress) {
                (Some(s), Some(t)) => (s[4] - t[4]).abs() / sigma_max,
                _ => 0.0,
            };
            dphi.max(dsigma)
        })
        .fold(0.0, f64::max)
}

struct Setting {
    label: String,
    value: f64,
    params: Params,
}

fn evaluate(
    path: &Path,
    settings: Vec<Setting>,
    reference: Option<&Params>,
    time: f64,
    blocks: usize,
    bulk: (f64, f64),
) -> Result<Vec<CgRow>> {
    let reference = reference.map(|p| profile(path, p.clone())).transpose()?;
    let mut rows = Vec::new();
    for s in settings {
        let (p, seconds) = timed(|| profile(path, s.params.clone()));
        let p = p?;
        let (velocity_error, profile_error) = block_errors(path, &s.params, time, blocks, bulk)?;
        rows.push(CgRow {
            label: s.label,
            setting: s.value,
            velocity_error,
            profile_error,
            balance_residual: balance_residual(&p, bulk),
            difference: reference.as_ref().map(|r| difference(&p, r, bulk)),
            seconds,
            bytes: None,
        });
    }
    Ok(rows)
}

fn base_params(w: f64) -> Params {
    Params {
        widths: vec![w],
        direct_pass: false,
        ..Params::default()
    }
}

/// Runs study 5 from the spun-up rod chute `chute` (ζ = 1.5), files under `dir`.
pub fn run(mode: Mode, chute: &Scene, dir: &Path) -> Result<CgStudy> {
    let cfg = chute_config(1.5, chute.len())?;
    let time = mode.pick(2.0, 10.0);
    let interval = 0.02;
    let path: PathBuf = dir.join("cg-study.mcap");
    let (file_bytes, _) = simulate(&cfg, chute, &path, time, interval)?;
    let frames = (time / interval).round() as u64 + 1;
    let blocks = 4;
    let bulk = bulk_layer(chute, &chute.initial);
    let w0 = 0.02;
    eprintln!("  trajectory written ({file_bytes} bytes)");

    let widths = evaluate(
        &path,
        [0.0025, 0.005, 0.01, 0.02, 0.04, 0.08]
            .into_iter()
            .map(|w| Setting {
                label: format!("w = {w}"),
                value: w,
                params: base_params(w),
            })
            .collect(),
        None,
        time,
        blocks,
        bulk,
    )?;
    eprintln!("  widths done");
    let cutoffs = evaluate(
        &path,
        [3.0, 6.0]
            .into_iter()
            .map(|c| Setting {
                label: format!("c = {c} (w = {w0})"),
                value: c,
                params: Params {
                    cutoff_factor: c,
                    ..base_params(w0)
                },
            })
            .collect(),
        Some(&Params {
            cutoff_factor: 6.0,
            ..base_params(w0)
        }),
        time,
        blocks,
        bulk,
    )?;
    let mut element_settings = vec![Setting {
        label: "point".into(),
        value: 0.5,
        params: base_params(w0),
    }];
    for n_q in [1, 2, 4, 8, 16] {
        element_settings.push(Setting {
            label: format!("segment, n_q = {n_q}"),
            value: n_q as f64,
            params: Params {
                mass_model: MassModel::Segment { elements: n_q },
                ..base_params(w0)
            },
        });
    }
    let elements = evaluate(
        &path,
        element_settings,
        Some(&Params {
            mass_model: MassModel::Segment { elements: 16 },
            ..base_params(w0)
        }),
        time,
        blocks,
        bulk,
    )?;
    eprintln!("  cutoff and mass elements done");
    let mut strides = evaluate(
        &path,
        [1usize, 2, 4, 8]
            .into_iter()
            .map(|s| Setting {
                label: format!("stride {s} ({} time units)", s as f64 * interval),
                value: s as f64,
                params: Params {
                    stride: s,
                    ..base_params(w0)
                },
            })
            .collect(),
        Some(&base_params(w0)),
        time,
        blocks,
        bulk,
    )?;
    let mut cadences = Vec::new();
    let short = mode.pick(0.5, 2.0);
    for (k, s) in [1u64, 2, 4, 8].into_iter().enumerate() {
        let interval = s as f64 * interval;
        let file = dir.join(format!("cadence-{s}.mcap"));
        let (bytes, seconds_per_time) = simulate(&cfg, chute, &file, short, interval)?;
        let mb_per_time = bytes as f64 / 1e6 / short;
        strides[k].bytes = Some((mb_per_time * 1e6 * time) as u64);
        cadences.push(CadenceRow {
            interval,
            mb_per_time,
            seconds_per_time,
        });
    }
    eprintln!("  strides and cadences done");
    Ok(CgStudy {
        widths,
        cutoffs,
        elements,
        strides,
        cadences,
        frames,
        time,
        file_bytes,
        bulk,
        blocks,
    })
}
