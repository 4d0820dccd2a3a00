//! `accuracy-cost`: what accuracy costs in time. Runs the studies of time step, precision,
//! neighbour skin, physical effects and coarse-graining settings, and writes
//! `docs/accuracy-cost.md` with tables and log–log plots (PNG and SVG) under
//! `docs/accuracy-cost/`.

#[path = "../study/mod.rs"]
mod study;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use chute_model::scene::Scene;
use clap::Parser;

use study::common::{spun_up_chute, Mode};
use study::plot::{save, Curve, Figure};
use study::report::{sig, Report};
use study::timestep::FirstOrderFit;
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

/// Simulated spin-up time of the sphere chute: it only serves the cost of effects (study 4),
/// for which a shorter spin-up than the rods' will do.
fn sphere_spin_up_time(mode: Mode) -> f64 {
    mode.pick(3.0, 10.0)
}

/// The time step of the defaults, t_c/k.
const DEFAULT_DIVISOR: f64 = 50.0;

/// The wall clock and machine load from the start of the run, for the report's provenance.
struct Clock {
    started: Instant,
    load_at_start: String,
}

/// The spun-up rod chute every study starts from, and the five studies' results.
struct Studies {
    rods: Scene,
    dt: timestep::TimeStepStudy,
    prec: precision::PrecisionStudy,
    skin: skin::SkinStudy,
    effects: effects::EffectsStudy,
    cg: cg::CgStudy,
}

impl Studies {
    /// Spins up the reduced chutes and runs studies 1 to 5 from them; `gpu`: whether there
    /// is an adapter for the GPU rows of study 4.
    fn run(mode: Mode, gpu: bool) -> Result<Studies> {
        let scratch = tempfile::tempdir().context("scratch folder")?;
        eprintln!("spinning up the reduced chutes");
        let rods = spun_up_chute(1.5, mode.chute_particles(), mode.spin_up_time())?;
        let spheres = spun_up_chute(1.0, mode.chute_particles(), sphere_spin_up_time(mode))?;
        eprintln!("study 1: time step");
        let dt = timestep::run(mode, &rods)?;
        eprintln!("study 2: precision");
        let prec = precision::run(mode, &rods)?;
        eprintln!("study 3: skin");
        let skin = skin::run(mode, &rods)?;
        eprintln!("study 4: effects");
        let effects = effects::run(mode, &spheres, &rods, gpu)?;
        eprintln!("study 5: coarse-graining");
        let cg = cg::run(mode, &rods, scratch.path())?;
        Ok(Studies {
            rods,
            dt,
            prec,
            skin,
            effects,
            cg,
        })
    }
}

/// First-order fits of the chute's mean velocity V and bulk solid fraction φ against Δt.
struct ChuteFits {
    velocity: Option<FirstOrderFit>,
    phi: Option<FirstOrderFit>,
}

impl ChuteFits {
    fn new(dt: &timestep::TimeStepStudy) -> ChuteFits {
        ChuteFits {
            velocity: dt.flow_fit(|f| (f.velocity, f.velocity_error)),
            phi: dt.flow_fit(|f| (f.solid_fraction, f.solid_fraction_error)),
        }
    }
}

/// The bias at t_c/k plus SIGMAS standard errors (what the tolerance is held to); without a
/// fit nothing is shown, so nothing meets a tolerance.
fn bound(fit: Option<FirstOrderFit>, k: f64) -> f64 {
    fit.map_or(f64::INFINITY, |fit| {
        let (bias, sigma) = fit.relative_bias(k);
        bias + SIGMAS * sigma
    })
}

/// The bias at t_c/k ± its standard error, in per cent.
fn bias_text(fit: Option<FirstOrderFit>, k: f64) -> String {
    fit.map_or("no fit".into(), |fit| {
        let (bias, sigma) = fit.relative_bias(k);
        format!("{}% ± {}%", sig(100.0 * bias), sig(100.0 * sigma))
    })
}

/// The fit of the quantity `name`: its Δt → 0 limit, slope and goodness.
fn fit_text(name: &str, fit: Option<FirstOrderFit>) -> String {
    fit.map_or(format!("{name}: too few runs to fit"), |fit| {
        format!(
            "{name} → {} as Δt → 0, slope {} per unit of Δt/t_c, χ²/dof = {}",
            sig(fit.limit),
            sig(fit.slope),
            sig(fit.chi2_per_dof)
        )
    })
}

/// |a/b − 1| of the values a ± σ_a and b ± σ_b, and its standard error.
fn relative_difference((a, sigma_a): (f64, f64), (b, sigma_b): (f64, f64)) -> (f64, f64) {
    ((a / b - 1.0).abs(), sigma_a.hypot(sigma_b) / b.abs())
}

/// The curve `label` of one point per row.
fn curve<T>(label: &str, rows: &[T], point: impl Fn(&T) -> (f64, f64)) -> Curve {
    Curve {
        label: label.into(),
        points: rows.iter().map(point).collect(),
    }
}

/// Saves `figure` under `plots` and shows it in the report as `alt`.
fn plot(r: &mut Report, plots: &Path, alt: &str, figure: &Figure) -> Result<()> {
    let png = save(plots, figure)?;
    r.image(alt, &png);
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mode = Mode { quick: args.quick };
    let clock = Clock {
        started: Instant::now(),
        load_at_start: load_average(),
    };
    let plots = args.output.with_extension("");
    let adapter = precision::adapter();
    let studies = Studies::run(mode, adapter.is_some())?;
    let fits = ChuteFits::new(&studies.dt);

    let mut r = Report::default();
    r.para("# What accuracy costs in time");
    provenance(&mut r, mode, &clock, adapter.as_ref());
    scene(&mut r, mode, &studies.rods)?;
    restitution_and_drift(&mut r, &studies.dt);
    chute_time_step(&mut r, &studies.dt, &fits);
    time_step_plots(&mut r, &plots, &studies.dt, &fits)?;
    precision_section(&mut r, &plots, &studies.prec)?;
    skin_section(&mut r, &plots, &studies.skin)?;
    effects_section(&mut r, &studies.effects);
    coarse_graining(&mut r, &studies.cg);
    coarse_graining_plots(&mut r, &plots, &studies.cg)?;
    let cheapest = Cheapest::new(&studies, &fits);
    tolerances(&mut r, &cheapest, &fits, &studies.skin);
    why_these_tolerances(&mut r, &cheapest, &fits, &studies);
    // Not a study: what the hard-case tests assert and measured, kept beside this program
    // so that regenerating the report keeps it.
    r.para(include_str!("hard_cases.md").trim_end());

    std::fs::write(&args.output, &r.text)
        .with_context(|| format!("write {}", args.output.display()))?;
    eprintln!(
        "wrote {} in {:.0} s",
        args.output.display(),
        clock.started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// How, where and at what load the report was made.
fn provenance(r: &mut Report, mode: Mode, clock: &Clock, adapter: Option<&precision::Adapter>) {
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
        clock.started.elapsed().as_secs_f64(),
        cpu_seconds().map_or("unknown".into(), |s| format!("{s:.0}")),
        clock.load_at_start,
        load_average(),
        machine(),
        adapter.map_or("none found (GPU rows left out)".into(), |a| a
            .description
            .clone()),
    ));
}

/// The scene the studies start from, spun up to `rods`.
fn scene(r: &mut Report, mode: Mode, rods: &Scene) -> Result<()> {
    let default = study::common::chute_config(1.5, rods.len())?;
    r.para(&format!(
        "Unless stated otherwise the scene is the built-in one (`scenes/default.toml`: the \
         paper's ζ = 1.5 rods, l = 1/8, k_n = 2×10⁵ m g/l, e_n = 0.88, μ = 0.5, θ = {}°, \
         {}l × {}l periodic cell on a settled rough base, g = 1; times in units of the scene, \
         t_c = {:.3e}) with {} particles, spun up for {} time units from insertion at \
         Δt = t_c/50 (the sphere chute of study 4 for {}); every study starts from that \
         flowing state.{}",
        default.inclination_deg,
        sig(default.physics.box_size.x / default.shape().length()),
        sig(default.physics.box_size.z / default.shape().length()),
        rods.physics.contact_time(),
        rods.len(),
        mode.spin_up_time(),
        sphere_spin_up_time(mode),
        if mode.quick {
            " In the quick mode the flow is not yet steady after the spin-up: differences \
             between runs include the drift of the transient, so they are upper bounds."
        } else {
            ""
        }
    ));
    Ok(())
}

/// Study 1, binary collisions and the elastic packing: restitution and energy drift against k.
fn restitution_and_drift(r: &mut Report, dt: &timestep::TimeStepStudy) {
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
                    sig(x.error()),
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
}

/// Study 1, the chute: V and φ against k, their first-order Δt bias, and the repeat that
/// checks the error bars.
fn chute_time_step(r: &mut Report, dt: &timestep::TimeStepStudy, fits: &ChuteFits) {
    let finest = dt.flow.last().expect("flow rows");
    let at_k50 = dt
        .flow
        .iter()
        .find(|f| f.divisor == 50.0)
        .expect("a k = 50 flow row");
    let repeat = &dt.flow_repeat;
    let (dv, dv_sigma) = relative_difference(
        (repeat.velocity, repeat.velocity_error),
        (at_k50.velocity, at_k50.velocity_error),
    );
    let (dphi, dphi_sigma) = relative_difference(
        (repeat.solid_fraction, repeat.solid_fraction_error),
        (at_k50.solid_fraction, at_k50.solid_fraction_error),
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
        fit_text("V", fits.velocity),
        fit_text("φ", fits.phi),
        sig(dv),
        sig(dv / dv_sigma),
        sig(dphi),
        sig(dphi / dphi_sigma),
    ));
    let to_finest = |value: f64, finest: f64| sig((value / finest - 1.0).abs());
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
                    to_finest(f.velocity, finest.velocity),
                    bias_text(fits.velocity, f.divisor),
                    format!(
                        "{} ± {}",
                        sig(f.solid_fraction),
                        sig(f.solid_fraction_error)
                    ),
                    to_finest(f.solid_fraction, finest.solid_fraction),
                    bias_text(fits.phi, f.divisor),
                    sig(f.seconds_per_time),
                ]
            })
            .collect::<Vec<_>>(),
    );
}

/// Study 1's plots: every error against k, and against the wall time of its run.
fn time_step_plots(
    r: &mut Report,
    plots: &Path,
    dt: &timestep::TimeStepStudy,
    fits: &ChuteFits,
) -> Result<()> {
    let chute = [("V", fits.velocity), ("φ", fits.phi)]
        .map(|(name, fit)| (format!("chute {name}: bias + 2σ (fit)"), fit));
    let mut curves = vec![
        curve("restitution |e/e_n − 1|", &dt.restitution, |x| {
            (x.divisor, x.error())
        }),
        curve("energy drift per 1000 t_c", &dt.drift, |d| {
            (d.divisor, d.drift_per_1000_tc)
        }),
    ];
    curves.extend(
        chute
            .iter()
            .map(|(label, fit)| curve(label, &dt.flow, |f| (f.divisor, bound(*fit, f.divisor)))),
    );
    let figure = Figure {
        stem: "timestep-error".into(),
        title: "Time step: error against t_c/Δt".into(),
        x_label: "k = t_c / Δt".into(),
        y_label: "relative error".into(),
        curves,
    };
    plot(r, plots, "time-step errors", &figure)?;
    // The same points at the wall time of their run.
    let mut curves = vec![curve("energy drift (packing)", &dt.drift, |d| {
        (d.seconds_per_time, d.drift_per_1000_tc)
    })];
    curves.extend(chute.iter().map(|(label, fit)| {
        curve(label, &dt.flow, |f| {
            (f.seconds_per_time, bound(*fit, f.divisor))
        })
    }));
    let figure = Figure {
        stem: "timestep-cost".into(),
        title: "Time step: error against wall time".into(),
        x_label: "wall seconds per simulated time unit".into(),
        y_label: "relative error".into(),
        curves,
    };
    plot(r, plots, "time-step error against cost", &figure)
}

/// Study 2: the f32 GPU engine and a perturbed CPU run against the f64 CPU engine.
fn precision_section(r: &mut Report, plots: &Path, prec: &precision::PrecisionStudy) -> Result<()> {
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
    let figure = Figure {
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
    };
    plot(r, plots, "divergence against time", &figure)
}

/// Study 3: the neighbour skin's rebuilds, cost and missed contacts.
fn skin_section(r: &mut Report, plots: &Path, sk: &skin::SkinStudy) -> Result<()> {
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
    let figure = Figure {
        stem: "skin".into(),
        title: "Neighbour skin: rebuilds and cost".into(),
        x_label: "skin / l".into(),
        y_label: "µs per step; rebuilds per 1000 steps".into(),
        curves: vec![
            curve("µs per step", &sk.rows, |s| (s.skin, s.micros_per_step)),
            curve("rebuilds per 1000 steps", &sk.rows, |s| {
                (s.skin, s.rebuilds_per_1000)
            }),
        ],
    };
    plot(r, plots, "skin", &figure)
}

/// Study 4: the cost of each effect of the contact law, per engine.
fn effects_section(r: &mut Report, eff: &effects::EffectsStudy) {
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
}

/// Study 5: the coarse-graining settings' errors and cost, and the output cadence's file size.
fn coarse_graining(r: &mut Report, cgs: &cg::CgStudy) {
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
    cg_table(
        r,
        "Kernel width w (l = 0.125, r = l/3; no reference: narrower kernels resolve the \
         layering of the flow, wider ones smooth it, so their profiles differ by design):",
        &cgs.widths,
    );
    cg_table(r, "Cutoff c·w (reference: c = 6):", &cgs.cutoffs);
    cg_table(
        r,
        "Mass elements (reference: segment, n_q = 16):",
        &cgs.elements,
    );
    cg_table(
        r,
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
}

/// One group of coarse-graining settings under `title`.
fn cg_table(r: &mut Report, title: &str, rows: &[cg::CgRow]) {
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
}

/// Study 5's plots: the errors against the kernel width, and against the CG time of a stride.
fn coarse_graining_plots(r: &mut Report, plots: &Path, cgs: &cg::CgStudy) -> Result<()> {
    let figure = Figure {
        stem: "cg-width".into(),
        title: "CG width: statistical error and balance residual".into(),
        x_label: "w".into(),
        y_label: "relative error".into(),
        curves: vec![
            curve("profile error (blocks)", &cgs.widths, |c| {
                (c.setting, c.profile_error)
            }),
            curve("balance residual", &cgs.widths, |c| {
                (c.setting, c.balance_residual)
            }),
        ],
    };
    plot(r, plots, "CG width", &figure)?;
    let figure = Figure {
        stem: "cg-stride".into(),
        title: "Frame stride: statistical error against CG time".into(),
        x_label: "CG wall seconds".into(),
        y_label: "statistical error".into(),
        curves: vec![
            curve("σ(V_x) blocks", &cgs.strides, |c| {
                (c.seconds, c.velocity_error)
            }),
            curve("profile error", &cgs.strides, |c| {
                (c.seconds, c.profile_error)
            }),
        ],
    };
    plot(r, plots, "CG stride", &figure)
}

/// The cheapest setting of each study that meets its tolerance.
struct Cheapest {
    /// The divisor k of the time step t_c/k for the restitution of binary collisions,
    restitution: Option<f64>,
    /// for the energy drift of the elastic packing,
    drift: Option<f64>,
    /// for the chute's mean velocity V,
    velocity: Option<f64>,
    /// and for its bulk solid fraction φ.
    phi: Option<f64>,
    /// The fastest skin with no missed contact.
    skin: Option<f64>,
    /// The difference of the CG cutoff 3w to 6w.
    cutoff3_difference: f64,
    /// The fewest segment mass elements n_q within CG_TOLERANCE of n_q = 16.
    n_q: Option<f64>,
}

impl Cheapest {
    fn new(studies: &Studies, fits: &ChuteFits) -> Cheapest {
        let (dt, cgs) = (&studies.dt, &studies.cg);
        Cheapest {
            restitution: cheapest(
                &dt.restitution,
                |x| x.divisor,
                timestep::Restitution::error,
                RESTITUTION_TOLERANCE,
            ),
            drift: cheapest(
                &dt.drift,
                |d| d.divisor,
                |d| d.drift_per_1000_tc,
                DRIFT_TOLERANCE,
            ),
            velocity: cheapest(
                &dt.flow,
                |f| f.divisor,
                |f| bound(fits.velocity, f.divisor),
                VELOCITY_TOLERANCE,
            ),
            phi: cheapest(
                &dt.flow,
                |f| f.divisor,
                |f| bound(fits.phi, f.divisor),
                SOLID_FRACTION_TOLERANCE,
            ),
            skin: studies
                .skin
                .rows
                .iter()
                .filter(|s| s.missed == 0)
                .min_by(|a, b| a.micros_per_step.total_cmp(&b.micros_per_step))
                .map(|s| s.skin),
            cutoff3_difference: cgs
                .cutoffs
                .iter()
                .find(|c| c.setting == 3.0)
                .and_then(|c| c.difference)
                .unwrap_or(f64::NAN),
            n_q: cheapest(
                &cgs.elements[1..],
                |c| c.setting,
                |c| c.difference.unwrap_or(f64::INFINITY),
                CG_TOLERANCE,
            ),
        }
    }

    /// The cheapest time step meeting every Δt tolerance: the smallest of the divisors.
    fn step(&self) -> Option<f64> {
        [self.restitution, self.drift, self.velocity, self.phi]
            .into_iter()
            .try_fold(0.0_f64, |worst, k| k.map(|k| worst.max(k)))
    }
}

/// A row of the tolerance table for a time step: the cheapest t_c/k meeting `tolerance`.
fn step_row(quantity: &str, tolerance: String, k: Option<f64>) -> Vec<String> {
    vec![
        quantity.into(),
        tolerance,
        step_name(k),
        "t_c/50".into(),
        yes(k.is_some_and(|k| k <= DEFAULT_DIVISOR)),
    ]
}

/// The tolerance of a chute quantity's Δt bias, and the bias at the default.
fn bias_tolerance(tolerance: f64, fit: Option<FirstOrderFit>) -> String {
    format!(
        "Δt bias + {SIGMAS}σ within {}% of Δt → 0 (at t_c/50: {})",
        sig(100.0 * tolerance),
        bias_text(fit, DEFAULT_DIVISOR)
    )
}

/// The summary: each tolerance, the cheapest setting meeting it, and whether the default does.
fn tolerances(r: &mut Report, c: &Cheapest, fits: &ChuteFits, sk: &skin::SkinStudy) {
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
            step_row(
                "restitution (spheres and rods)",
                "within 0.1%".into(),
                c.restitution,
            ),
            step_row(
                "energy drift, elastic packing",
                "< 1e-3 per 1000 t_c".into(),
                c.drift,
            ),
            step_row(
                "chute mean velocity",
                bias_tolerance(VELOCITY_TOLERANCE, fits.velocity),
                c.velocity,
            ),
            step_row(
                "chute bulk solid fraction",
                bias_tolerance(SOLID_FRACTION_TOLERANCE, fits.phi),
                c.phi,
            ),
            vec![
                "neighbour skin".into(),
                "zero missed contacts".into(),
                c.skin
                    .map_or("none".into(), |s| format!("fastest: {} l", sig(s))),
                "0.1 l".into(),
                yes(sk.rows.iter().any(|s| s.skin == 0.1 && s.missed == 0)),
            ],
            vec![
                "CG cutoff".into(),
                "within 1% of 6w".into(),
                format!("3w (difference {})", sig(c.cutoff3_difference)),
                "3w".into(),
                yes(c.cutoff3_difference <= CG_TOLERANCE),
            ],
            vec![
                "CG mass elements (segment mode)".into(),
                "within 1% of n_q = 16".into(),
                c.n_q.map_or("none".into(), |n| format!("n_q = {n}")),
                "point".into(),
                "n/a (point is the standard definition)".into(),
            ],
        ],
    );
}

/// Why the tolerances are what they are, and what the defaults come to against them.
fn why_these_tolerances(r: &mut Report, c: &Cheapest, fits: &ChuteFits, studies: &Studies) {
    let skin_cost = |skin: Option<f64>| {
        studies
            .skin
            .rows
            .iter()
            .find(|s| Some(s.skin) == skin)
            .map_or(f64::NAN, |s| s.micros_per_step)
    };
    let skin_ratio = skin_cost(c.skin) / skin_cost(Some(0.1));
    let k_all = c.step();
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
            Some(k) if k == DEFAULT_DIVISOR => ": the cheapest",
            Some(k) if k < DEFAULT_DIVISOR => ": safe, but not the cheapest",
            _ => ": it misses a tolerance",
        },
        sig(100.0 * SIGMAS * fits.velocity.map_or(f64::NAN, |f| f.relative_bias(DEFAULT_DIVISOR).1)),
        studies.dt.flow_time,
        sig(skin_ratio),
        if skin_ratio > 0.8 {
            ", within the timing noise (10–20%): not significantly cheaper"
        } else {
            ""
        },
    ));
}

fn yes(b: bool) -> String {
    if b {
        "yes".into()
    } else {
        "no".into()
    }
}
