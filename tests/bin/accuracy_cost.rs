//! `accuracy-cost`: what accuracy costs in time. Runs the studies of time step, precision,
//! neighbour skin, physical effects and coarse-graining settings, and writes
//! `docs/accuracy-cost.md` with tables and log–log plots (PNG and SVG) under
//! `docs/accuracy-cost/`.

#[path = "../study/mod.rs"]
mod study;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;

use study::common::{spun_up_chute, Mode};
use study::plot::{save, Curve, Figure};
use study::report::{sig, Report};
use study::{cg, effects, precision, skin, timestep};

/// Measured accuracy against cost of chute's settings.
#[derive(Parser)]
struct Args {
    /// Small scenes and short runs (under 10 minutes on 2 CPU cores).
    #[arg(long)]
    quick: bool,
    /// The report to write; plots go into `<stem>/` beside it.
    #[arg(long, default_value = "docs/accuracy-cost.md")]
    output: PathBuf,
}

/// Tolerances the defaults are held to. Restitution: 0.1%, an order below the percent to
/// which e_n of real particles is known, so that Δt never competes with the material
/// parameter. The chute: the first-order Δt bias of the fit over the five runs within 10%
/// (velocity) and 1% (solid fraction) of the Δt → 0 limit, shown at 2σ (bias + 2σ below
/// the tolerance). The mean velocity of the default run differs between seeds by tens of
/// per cent (0.4–0.75 at t = 40), so a Δt bias below 10% is below what a user can see, and
/// 10% is what runs of affordable length resolve at 2σ.
const RESTITUTION_TOLERANCE: f64 = 1e-3;
const DRIFT_TOLERANCE: f64 = 1e-3;
const VELOCITY_TOLERANCE: f64 = 0.10;
const SOLID_FRACTION_TOLERANCE: f64 = 0.01;
/// Standard errors added to a fitted bias before it is compared with its tolerance.
const SIGMAS: f64 = 2.0;
const CG_TOLERANCE: f64 = 0.01;

/// CPU seconds (user + system, all threads) this process has used, from /proc/self/stat
/// (clock ticks of 1/100 s, the Linux default); `None` where that cannot be read.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after_name = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// The 1-minute load average, as a measure of how busy the shared machine was.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".into())
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {threads} hardware threads available to this process")
}

/// The cheapest setting whose error is within `tolerance` together with every more
/// expensive one after it (`rows` ordered from the cheapest); `None` when not even the most
/// expensive one is.
fn cheapest<T>(
    rows: &[T],
    setting: impl Fn(&T) -> f64,
    error: impl Fn(&T) -> f64,
    tolerance: f64,
) -> Option<f64> {
    let first_within = rows
        .iter()
        .rposition(|r| error(r) > tolerance)
        .map_or(0, |k| k + 1);
    rows.get(first_within).map(setting)
}

/// A time step t_c/k, or the reason there is none.
fn step_name(k: Option<f64>) -> String {
    k.map_or("none of the steps studied".into(), |k| format!("t_c/{k}"))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mode = Mode { quick: args.quick };
    let started = Instant::now();
    let load_at_start = load_average();
    let plots = args.output.with_extension("");
    let scratch = tempfile::tempdir().context("scratch folder")?;
    let adapter = precision::adapter();

    eprintln!("spinning up the reduced chutes");
    let rods = spun_up_chute(1.5, mode.chute_particles(), mode.spin_up_time())?;
    // The sphere chute only serves the cost of effects (study 4): a shorter spin-up will do.
    let spheres = spun_up_chute(1.0, mode.chute_particles(), mode.pick(3.0, 10.0))?;
    eprintln!("study 1: time step");
    let dt = timestep::run(mode, &rods)?;
    eprintln!("study 2: precision");
    let prec = precision::run(mode, &rods)?;
    eprintln!("study 3: skin");
    let sk = skin::run(mode, &rods)?;
    eprintln!("study 4: effects");
    let eff = effects::run(mode, &spheres, &rods, adapter.is_some())?;
    eprintln!("study 5: coarse-graining");
    let cgs = cg::run(mode, &rods, scratch.path())?;

    let default = study::common::chute_config(1.5, rods.len())?;
    let mut r = Report::default();
    r.para("# What accuracy costs in time");
    r.para(&format!(
        "Generated by `scripts/accuracy-cost{}` (mode: **{}**) in {:.0} s of wall time and {} \
         CPU seconds of this process (1-minute load average {} at the start, {} at the end: \
         the 2 cores are shared with other work, and wall time grows with the load). \
         Machine: {}. GPU engine adapter: {}. Every time below is wall-clock time on this \
         machine, so costs are good to some 10–20% at low load and worse when it is busy; the \
         CPU engine is f64 (rayon, but scenes under 1000 particles run on one thread), the \
         GPU engine f32.",
        if mode.quick { " --quick" } else { "" },
        if mode.quick { "quick" } else { "full" },
        started.elapsed().as_secs_f64(),
        cpu_seconds().map_or("unknown".into(), |s| format!("{s:.0}")),
        load_at_start,
        load_average(),
        machine(),
        adapter
            .as_ref()
            .map_or("none found (GPU rows left out)".into(), |a| a
                .description
                .clone()),
    ));
    r.para(&format!(
        "Unless stated otherwise the scene is the built-in one (`scenes/default.toml`: the \
         paper's ζ = 1.5 rods, l = 1/8, k_n = 2×10⁵ m g/l, e_n = 0.88, μ = 0.5, θ = {}°, \
         {}l × {}l periodic cell on a settled rough base, g = 1; times in units of the scene, \
         t_c = {:.3e}) with {} particles, spun up for {} time units from insertion at \
         Δt = t_c/50 (the sphere chute of study 4 for {}); every study starts from that \
         flowing state.{}",
        default.inclination_deg,
        sig(default.box_size.x / default.shape.length()),
        sig(default.box_size.z / default.shape.length()),
        rods.contact_time(),
        rods.len(),
        mode.spin_up_time(),
        mode.pick(3.0, 10.0),
        if mode.quick {
            " In the quick mode the flow is not yet steady after the spin-up: differences \
             between runs include the drift of the transient, so they are upper bounds."
        } else {
            ""
        }
    ));

    // Study 1.
    let finest = dt.flow.last().expect("flow rows").clone();
    let velocity_error = |f: &timestep::Flow| (f.velocity / finest.velocity - 1.0).abs();
    let phi_error = |f: &timestep::Flow| (f.solid_fraction / finest.solid_fraction - 1.0).abs();
    // First-order fits against Δt/t_c over the five runs: the bias at t_c/k is slope/k.
    let fit = |value: fn(&timestep::Flow) -> (f64, f64)| {
        timestep::FirstOrderFit::new(
            &dt.flow
                .iter()
                .map(|f| {
                    let (y, e) = value(f);
                    (1.0 / f.divisor, y, e)
                })
                .collect::<Vec<_>>(),
        )
    };
    let velocity_fit = fit(|f| (f.velocity, f.velocity_error));
    let phi_fit = fit(|f| (f.solid_fraction, f.solid_fraction_error));
    // The bias plus SIGMAS standard errors (what the tolerance is held to); without a fit
    // nothing is shown, so nothing meets a tolerance.
    let bound = |fit: &Option<timestep::FirstOrderFit>, k: f64| {
        fit.map_or(f64::INFINITY, |fit| {
            let (bias, sigma) = fit.relative_bias(k);
            bias + SIGMAS * sigma
        })
    };
    let bias_text = |fit: &Option<timestep::FirstOrderFit>, k: f64| {
        fit.map_or("no fit".into(), |fit| {
            let (bias, sigma) = fit.relative_bias(k);
            format!("{}% ± {}%", sig(100.0 * bias), sig(100.0 * sigma))
        })
    };
    let fit_text = |name: &str, fit: &Option<timestep::FirstOrderFit>| {
        fit.map_or(format!("{name}: too few runs to fit"), |fit| {
            format!(
                "{name} → {} as Δt → 0, slope {} per unit of Δt/t_c, χ²/dof = {}",
                sig(fit.limit),
                sig(fit.slope),
                sig(fit.chi2_per_dof)
            )
        })
    };
    let restitution_error = |x: &timestep::Restitution| {
        ((x.spheres / 0.88 - 1.0).abs()).max((x.rods / 0.88 - 1.0).abs())
    };
    let at_k50 = dt
        .flow
        .iter()
        .find(|f| f.divisor == 50.0)
        .expect("a k = 50 flow row")
        .clone();
    let repeat_difference = (dt.flow_repeat.velocity / at_k50.velocity - 1.0).abs();
    let repeat_sigma =
        dt.flow_repeat.velocity_error.hypot(at_k50.velocity_error) / at_k50.velocity.abs();
    let repeat_phi = (dt.flow_repeat.solid_fraction / at_k50.solid_fraction - 1.0).abs();
    let repeat_phi_sigma = dt
        .flow_repeat
        .solid_fraction_error
        .hypot(at_k50.solid_fraction_error)
        / at_k50.solid_fraction;
    r.heading(2, "1. Time step Δt = t_c/k");
    r.para(
        "Restitution: one head-on collision at relative speed 0.2 √(g l) of two spheres \
         (ζ = 1) and of two parallel ζ = 2 rods hitting broadside, e_n = 0.88, μ = 0; error = \
         |e_measured/e_n − 1| (the continuous-time linear spring-dashpot gives e_n exactly).",
    );
    r.table(
        &["k", "e spheres", "e rods", "error (worst)", "wall s (both)"],
        &dt.restitution
            .iter()
            .map(|x| {
                vec![
                    sig(x.divisor),
                    format!("{:.5}", x.spheres),
                    format!("{:.5}", x.rods),
                    sig(restitution_error(x)),
                    sig(x.seconds),
                ]
            })
            .collect::<Vec<_>>(),
    );
    r.para(&format!(
        "Energy drift: {} frictionless elastic (e_n = 1) ζ = 1.5 rods falling from a lattice \
         onto the rough base under vertical gravity, {} t_c. E = kinetic (translation and \
         rotation) + gravitational + elastic (k_n δ²/2). Drift = |E(T) − E(0)| / ⟨K⟩ scaled \
         linearly to 1000 t_c; excursion = max_t |E(t) − E(0)| / ⟨K⟩.",
        dt.packing_particles, dt.packing_contact_times
    ));
    r.table(
        &[
            "k",
            "drift per 1000 t_c",
            "max excursion",
            "wall s per time unit",
        ],
        &dt.drift
            .iter()
            .map(|d| {
                vec![
                    sig(d.divisor),
                    sig(d.drift_per_1000_tc),
                    sig(d.max_excursion),
                    sig(d.seconds_per_time),
                ]
            })
            .collect::<Vec<_>>(),
    );
    r.para(&format!(
        "Chute: the spun-up flow run {} time units at each Δt; V = mean particle x velocity, \
         φ = solid fraction of the bulk layer (2l above the base top to 2l below the highest \
         centre), sampled every {} time units; ± is the standard error by block averaging \
         over {} consecutive time blocks. Single differences to the finest step (|ΔV|/V, \
         |Δφ|/φ, relative to k = {}) are dominated by chaos, so the Δt effect is measured by \
         a weighted least-squares line through all five runs against Δt/t_c (first order in \
         Δt, as the restitution error is): {}; {}. The bias at t_c/k is the slope/k \
         relative to the limit, ± its standard error (scaled by √(χ²/dof) where that \
         exceeds 1). Check of the error bars: the k = 50 run repeated from positions \
         perturbed by 1e-9 l (chaos alone, same Δt) differs from it by |ΔV|/V = {} ({} of \
         their combined σ) and |Δφ|/φ = {} ({} of σ).",
        dt.flow_time,
        timestep::FLOW_SAMPLE_INTERVAL,
        timestep::FLOW_BLOCKS,
        sig(finest.divisor),
        fit_text("V", &velocity_fit),
        fit_text("φ", &phi_fit),
        sig(repeat_difference),
        sig(repeat_difference / repeat_sigma),
        sig(repeat_phi),
        sig(repeat_phi / repeat_phi_sigma),
    ));
    r.table(
        &[
            "k",
            "V",
            "|ΔV|/V",
            "Δt bias of V (fit)",
            "φ",
            "|Δφ|/φ",
            "Δt bias of φ (fit)",
            "wall s per time unit",
        ],
        &dt.flow
            .iter()
            .map(|f| {
                vec![
                    sig(f.divisor),
                    format!("{} ± {}", sig(f.velocity), sig(f.velocity_error)),
                    sig(velocity_error(f)),
                    bias_text(&velocity_fit, f.divisor),
                    format!(
                        "{} ± {}",
                        sig(f.solid_fraction),
                        sig(f.solid_fraction_error)
                    ),
                    sig(phi_error(f)),
                    bias_text(&phi_fit, f.divisor),
                    sig(f.seconds_per_time),
                ]
            })
            .collect::<Vec<_>>(),
    );
    // The chute's bias bounds against k; the cost plot puts the same points at the wall
    // time of their run.
    let chute_curves: Vec<Curve> = [("V", &velocity_fit), ("φ", &phi_fit)]
        .into_iter()
        .map(|(name, fit)| Curve {
            label: format!("chute {name}: bias + 2σ (fit)"),
            points: dt
                .flow
                .iter()
                .map(|f| (f.divisor, bound(fit, f.divisor)))
                .collect(),
        })
        .collect();
    let at_cost = |curve: &Curve| -> Vec<(f64, f64)> {
        curve
            .points
            .iter()
            .zip(&dt.flow)
            .map(|(&(_, y), f)| (f.seconds_per_time, y))
            .collect()
    };
    let png = save(
        &plots,
        &Figure {
            stem: "timestep-error".into(),
            title: "Time step: error against t_c/Δt".into(),
            x_label: "k = t_c / Δt".into(),
            y_label: "relative error".into(),
            curves: vec![
                Curve {
                    label: "restitution |e/e_n − 1|".into(),
                    points: dt
                        .restitution
                        .iter()
                        .map(|x| (x.divisor, restitution_error(x)))
                        .collect(),
                },
                Curve {
                    label: "energy drift per 1000 t_c".into(),
                    points: dt
                        .drift
                        .iter()
                        .map(|d| (d.divisor, d.drift_per_1000_tc))
                        .collect(),
                },
                chute_curves[0].clone(),
                chute_curves[1].clone(),
            ],
        },
    )?;
    r.image("time-step errors", &png);
    let png = save(
        &plots,
        &Figure {
            stem: "timestep-cost".into(),
            title: "Time step: error against wall time".into(),
            x_label: "wall seconds per simulated time unit".into(),
            y_label: "relative error".into(),
            curves: vec![
                Curve {
                    label: "energy drift (packing)".into(),
                    points: dt
                        .drift
                        .iter()
                        .map(|d| (d.seconds_per_time, d.drift_per_1000_tc))
                        .collect(),
                },
                Curve {
                    label: chute_curves[0].label.clone(),
                    points: at_cost(&chute_curves[0]),
                },
                Curve {
                    label: chute_curves[1].label.clone(),
                    points: at_cost(&chute_curves[1]),
                },
            ],
        },
    )?;
    r.image("time-step error against cost", &png);

    // Study 2.
    r.heading(2, "2. Precision: f32 GPU engine against the f64 CPU engine");
    match &prec.adapter {
        Some(a) => {
            r.para(&format!(
            "Adapter: {}; SHADER_F64: {}. The GPU engine has no f64 variant (its WGSL stages are \
             f32 only), so f64 runs on the CPU engine only.",
            a.description,
            if a.shader_f64 { "offered by the adapter" } else { "not offered" }
        ))
        }
        None => r.para("No wgpu adapter on this machine: the GPU rows are missing."),
    }
    r.para(&format!(
        "The spun-up chute ({} particles) run {} time units at Δt = t_c/50. Divergence = RMS over \
         particles of the minimum-image distance to the CPU f64 run, in l. The CPU run from \
         positions perturbed by 1e-7 l (about the f32 rounding of a position) shows how fast any \
         rounding difference grows (chaos); V and φ as in study 1, averaged over 40 samples; \
         profile = largest difference of the layer solid fractions (layers l/2 thick) to the \
         reference.",
        prec.particles, prec.time
    ));
    let reference = &prec.runs[0];
    r.table(
        &[
            "run",
            "divergence at end (l)",
            "V",
            "φ",
            "max |Δφ(y)|",
            "wall s per time unit",
        ],
        &prec
            .runs
            .iter()
            .map(|t| {
                let dphi = t
                    .profile
                    .iter()
                    .zip(&reference.profile)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                vec![
                    t.label.clone(),
                    sig(t.divergence.last().map_or(0.0, |d| d.1)),
                    sig(t.velocity),
                    sig(t.solid_fraction),
                    sig(dphi),
                    sig(t.seconds_per_time),
                ]
            })
            .collect::<Vec<_>>(),
    );
    let png = save(
        &plots,
        &Figure {
            stem: "precision-divergence".into(),
            title: "Divergence from the CPU f64 trajectory".into(),
            x_label: "time".into(),
            y_label: "RMS position difference / l".into(),
            curves: prec.runs[1..]
                .iter()
                .map(|t| Curve {
                    label: t.label.clone(),
                    points: t.divergence.clone(),
                })
                .collect(),
        },
    )?;
    r.image("divergence against time", &png);

    // Study 3.
    r.heading(2, "3. Neighbour skin");
    r.para(&format!(
        "CPU engine, spun-up chute ({} particles), {} steps per skin at Δt = t_c/50; every {} steps \
         the contacts of the engine's records are compared with a brute-force test of all \
         particle and base pairs (wall contacts need no list). Cost includes recording contacts \
         on every {}th step.",
        sk.particles, sk.steps, sk.check_every, sk.check_every
    ));
    r.table(
        &[
            "skin / l",
            "rebuilds per 1000 steps",
            "µs per step",
            "listed pairs",
            "contacts checked",
            "missed",
            "spurious",
        ],
        &sk.rows
            .iter()
            .map(|s| {
                vec![
                    sig(s.skin),
                    sig(s.rebuilds_per_1000),
                    sig(s.micros_per_step),
                    s.listed_pairs.to_string(),
                    s.checked.to_string(),
                    s.missed.to_string(),
                    s.spurious.to_string(),
                ]
            })
            .collect::<Vec<_>>(),
    );
    let png = save(
        &plots,
        &Figure {
            stem: "skin".into(),
            title: "Neighbour skin: rebuilds and cost".into(),
            x_label: "skin / l".into(),
            y_label: "µs per step; rebuilds per 1000 steps".into(),
            curves: vec![
                Curve {
                    label: "µs per step".into(),
                    points: sk
                        .rows
                        .iter()
                        .map(|s| (s.skin, s.micros_per_step))
                        .collect(),
                },
                Curve {
                    label: "rebuilds per 1000 steps".into(),
                    points: sk
                        .rows
                        .iter()
                        .map(|s| (s.skin, s.rebuilds_per_1000))
                        .collect(),
                },
            ],
        },
    )?;
    r.image("skin", &png);

    // Study 4.
    r.heading(2, "4. Cost of each effect");
    r.para(&format!(
        "Spun-up sphere (ζ = 1) and rod (ζ = 1.5) chutes of {} particles, the contact law \
         switched one effect at a time (Δt = t_c/50 of that law), {} steps after 20 warm-up steps. \
         Rotation cannot be switched on alone: the engines integrate it exactly when friction or \
         rods call for it.",
        eff.particles, eff.steps
    ));
    r.table(
        &[
            "configuration",
            "engine effects",
            "backend",
            "µs per step",
            "µs per particle-step",
        ],
        &eff.rows
            .iter()
            .map(|e| {
                vec![
                    e.label.clone(),
                    e.effects.clone(),
                    e.backend.clone(),
                    sig(e.micros_per_step),
                    sig(e.micros_per_step / eff.particles as f64),
                ]
            })
            .collect::<Vec<_>>(),
    );

    // Study 5.
    r.heading(2, "5. Coarse-graining");
    r.para(&format!(
        "One trajectory of the spun-up rod chute: {} time units, frames every 0.02 ({} frames, \
         {} bytes, zstd). Bulk = {:.3} ≤ y ≤ {:.3}. Statistical errors by block averaging over {} \
         time blocks (standard error of the block means): of the mass-weighted bulk mean V_x, and \
         of the solid-fraction profile (pointwise standard error averaged over the bulk, relative \
         to φ). Balance residual = RMS over the bulk of σ_yy(y) − g cos θ ∫_y ρ, relative to the \
         weight at the bulk bottom (exact for steady flow; in the quick mode the flow is still \
         developing). Difference = largest difference of φ(y) (relative to φ) or σ_yy(y) \
         (relative to its maximum) in the bulk to the group's reference. Time = one profile run \
         over all frames (no T^k_direct pass).",
        cgs.time, cgs.frames, cgs.file_bytes, cgs.bulk.0, cgs.bulk.1, cgs.blocks
    ));
    let cg_table = |r: &mut Report, title: &str, rows: &[cg::CgRow]| {
        r.para(title);
        r.table(
            &[
                "setting",
                "σ(V_x) blocks",
                "profile error",
                "balance residual",
                "difference",
                "CG s",
                "file bytes",
            ],
            &rows
                .iter()
                .map(|c| {
                    vec![
                        c.label.clone(),
                        sig(c.velocity_error),
                        sig(c.profile_error),
                        sig(c.balance_residual),
                        c.difference.map_or("—".into(), sig),
                        sig(c.seconds),
                        c.bytes.map_or("".into(), |b| b.to_string()),
                    ]
                })
                .collect::<Vec<_>>(),
        );
    };
    cg_table(
        &mut r,
        "Kernel width w (l = 0.125, r = l/3; no reference: narrower kernels resolve the \
         layering of the flow, wider ones smooth it, so their profiles differ by design):",
        &cgs.widths,
    );
    cg_table(&mut r, "Cutoff c·w (reference: c = 6):", &cgs.cutoffs);
    cg_table(
        &mut r,
        "Mass elements (reference: segment, n_q = 16):",
        &cgs.elements,
    );
    cg_table(
        &mut r,
        "Frame stride (file bytes: the size of a file written at that cadence, measured below and scaled to this run):",
        &cgs.strides,
    );
    r.para("Output cadence against file size (particle and contact frames at the same interval; short runs of the same chute, so the header and base are a larger share than in a long run):");
    r.table(
        &[
            "frame interval",
            "MB per time unit",
            "sim wall s per time unit",
        ],
        &cgs.cadences
            .iter()
            .map(|c| vec![sig(c.interval), sig(c.mb_per_time), sig(c.seconds_per_time)])
            .collect::<Vec<_>>(),
    );
    let png = save(
        &plots,
        &Figure {
            stem: "cg-width".into(),
            title: "CG width: statistical error and balance residual".into(),
            x_label: "w".into(),
            y_label: "relative error".into(),
            curves: vec![
                Curve {
                    label: "profile error (blocks)".into(),
                    points: cgs
                        .widths
                        .iter()
                        .map(|c| (c.setting, c.profile_error))
                        .collect(),
                },
                Curve {
                    label: "balance residual".into(),
                    points: cgs
                        .widths
                        .iter()
                        .map(|c| (c.setting, c.balance_residual))
                        .collect(),
                },
            ],
        },
    )?;
    r.image("CG width", &png);
    let png = save(
        &plots,
        &Figure {
            stem: "cg-stride".into(),
            title: "Frame stride: statistical error against CG time".into(),
            x_label: "CG wall seconds".into(),
            y_label: "statistical error".into(),
            curves: vec![
                Curve {
                    label: "σ(V_x) blocks".into(),
                    points: cgs
                        .strides
                        .iter()
                        .map(|c| (c.seconds, c.velocity_error))
                        .collect(),
                },
                Curve {
                    label: "profile error".into(),
                    points: cgs
                        .strides
                        .iter()
                        .map(|c| (c.seconds, c.profile_error))
                        .collect(),
                },
            ],
        },
    )?;
    r.image("CG stride", &png);

    // Tolerances and defaults.
    let k_restitution = cheapest(
        &dt.restitution,
        |x| x.divisor,
        restitution_error,
        RESTITUTION_TOLERANCE,
    );
    let k_drift = cheapest(
        &dt.drift,
        |d| d.divisor,
        |d| d.drift_per_1000_tc,
        DRIFT_TOLERANCE,
    );
    let k_velocity = cheapest(
        &dt.flow,
        |f| f.divisor,
        |f| bound(&velocity_fit, f.divisor),
        VELOCITY_TOLERANCE,
    );
    let k_phi = cheapest(
        &dt.flow,
        |f| f.divisor,
        |f| bound(&phi_fit, f.divisor),
        SOLID_FRACTION_TOLERANCE,
    );
    let skin_best = sk
        .rows
        .iter()
        .filter(|s| s.missed == 0)
        .min_by(|a, b| a.micros_per_step.total_cmp(&b.micros_per_step))
        .map(|s| s.skin);
    let cutoff3 = cgs
        .cutoffs
        .iter()
        .find(|c| c.setting == 3.0)
        .and_then(|c| c.difference)
        .unwrap_or(f64::NAN);
    let n_q = cheapest(
        &cgs.elements[1..],
        |c| c.setting,
        |c| c.difference.unwrap_or(f64::INFINITY),
        CG_TOLERANCE,
    );
    let skin_cost = |skin: Option<f64>| {
        sk.rows
            .iter()
            .find(|s| Some(s.skin) == skin)
            .map_or(f64::NAN, |s| s.micros_per_step)
    };
    let skin_ratio = skin_cost(skin_best) / skin_cost(Some(0.1));
    let default_k = 50.0;
    let at_default = |k: Option<f64>| yes(k.is_some_and(|k| k <= default_k));
    r.heading(2, "Tolerances and the cheapest setting that meets each");
    r.table(
        &[
            "quantity",
            "tolerance",
            "cheapest setting meeting it",
            "default",
            "default meets it",
        ],
        &[
            vec![
                "restitution (spheres and rods)".into(),
                "within 0.1%".into(),
                step_name(k_restitution),
                "t_c/50".into(),
                at_default(k_restitution),
            ],
            vec![
                "energy drift, elastic packing".into(),
                "< 1e-3 per 1000 t_c".into(),
                step_name(k_drift),
                "t_c/50".into(),
                at_default(k_drift),
            ],
            vec![
                "chute mean velocity".into(),
                format!(
                    "Δt bias + {SIGMAS}σ within {}% of Δt → 0 (at t_c/50: {})",
                    sig(100.0 * VELOCITY_TOLERANCE),
                    bias_text(&velocity_fit, 50.0)
                ),
                step_name(k_velocity),
                "t_c/50".into(),
                at_default(k_velocity),
            ],
            vec![
                "chute bulk solid fraction".into(),
                format!(
                    "Δt bias + {SIGMAS}σ within {}% of Δt → 0 (at t_c/50: {})",
                    sig(100.0 * SOLID_FRACTION_TOLERANCE),
                    bias_text(&phi_fit, 50.0)
                ),
                step_name(k_phi),
                "t_c/50".into(),
                at_default(k_phi),
            ],
            vec![
                "neighbour skin".into(),
                "zero missed contacts".into(),
                skin_best.map_or("none".into(), |s| format!("fastest: {} l", sig(s))),
                "0.1 l".into(),
                yes(sk.rows.iter().any(|s| s.skin == 0.1 && s.missed == 0)),
            ],
            vec![
                "CG cutoff".into(),
                "within 1% of 6w".into(),
                format!("3w (difference {})", sig(cutoff3)),
                "3w".into(),
                yes(cutoff3 <= CG_TOLERANCE),
            ],
            vec![
                "CG mass elements (segment mode)".into(),
                "within 1% of n_q = 16".into(),
                n_q.map_or("none".into(), |n| format!("n_q = {n}")),
                "point".into(),
                "n/a (point is the standard definition)".into(),
            ],
        ],
    );
    let k_all = [k_restitution, k_drift, k_velocity, k_phi]
        .into_iter()
        .try_fold(0.0_f64, |worst, k| k.map(|k| worst.max(k)));
    r.para(&format!(
        "Why these tolerances: restitution within 0.1% is an order below the percent to which \
         e_n of real particles is known, so that Δt never competes with the material \
         parameter; the chute tolerances are held to the bias plus twice its standard \
         error, so that a default is shown to meet them, not merely not shown to fail; the \
         mean velocity of the default run differs between seeds by tens of per cent (0.4–0.75 \
         at t = 40, `scenes/default.toml`), so a Δt bias below 10% is below what a user can \
         see, and 10% is what runs of affordable length resolve. \
         A Δt meets a tolerance when it and every smaller Δt studied do. Of the time steps studied, the cheapest \
         meeting every Δt tolerance above is {}; the default (model.md §3, used by the README and \
         the built-in scene) is t_c/50{}. The chute velocity bias at t_c/50 is resolved to \
         ±{}% (2σ) with runs of {} time units; a finer statement needs longer runs (σ falls \
         as the square root of the run length). The fastest skin costs {} of the default's time \
         per step{}.",
        step_name(k_all),
        match k_all {
            Some(k) if k == default_k => ": the cheapest",
            Some(k) if k < default_k => ": safe, but not the cheapest",
            _ => ": it misses a tolerance",
        },
        sig(100.0 * SIGMAS * velocity_fit.map_or(f64::NAN, |f| f.relative_bias(50.0).1)),
        dt.flow_time,
        sig(skin_ratio),
        if skin_ratio > 0.8 {
            ", within the timing noise (10–20%): not significantly cheaper"
        } else {
            ""
        },
    ));

    std::fs::write(&args.output, &r.text)
        .with_context(|| format!("write {}", args.output.display()))?;
    eprintln!(
        "wrote {} in {:.0} s",
        args.output.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn yes(b: bool) -> String {
    if b {
        "yes".into()
    } else {
        "no".into()
    }
}
