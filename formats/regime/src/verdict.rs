//! Flow-regime monitor: arrested, steady, relaxing or accelerating, judged with error bars
//! on moving windows of the energy channel (mean velocity, kinetic energy and base
//! traction).
//!
//! # What is measured on a window
//! The momentum balance of the flowing mass M is exact: M d⟨v_x⟩/dt = M g sin θ − F_x, with
//! F the force the flow exerts on the base spheres and the wall (the base traction). So the
//! mean acceleration a has two estimates: the least-squares slope of the mean x velocity,
//! and the mean of g sin θ − F_x/M over the samples. Their errors are independent (the first
//! is set by the slow velocity fluctuations, the second by the sampling of fast contact
//! forces), so they are combined with inverse-variance weights, after a check that they
//! agree within 3σ. Beside a: the traction ratio F_x/|F_y| (tan θ in steady flow), ⟨v_x⟩
//! and the mean kinetic energy, each with a standard error from block averages
//! ([`crate::stats`], blocks of 5 correlation times, measured on each window), and the
//! plateau test:
//! - the end of the initial transient ([`crate::transient`]: the later of MSER-5 and the
//!   maximum effective sample size) on ⟨v_x⟩, the kinetic energy and the traction ratio
//!   over the run up to the window's end, the latest of the three;
//! - the relative drift of ⟨v_x⟩ and of the kinetic energy per window length
//!   ([`crate::drift`]), with standard errors from the correlated residuals.
//!
//! The balance alone is not enough: in a dense flow, an acceleration of 1 % of g sin θ
//! held over one window changes ⟨v_x⟩ by 10–25 %, so a flow that balances its stresses to
//! the tolerance can still be far from its plateau.
//!
//! # The verdict (a in units of g sin θ, tolerance `tol`, default 1 %; drift tolerance
//! `dtol`, default 2 % per window)
//! - arrested: the kinetic energy per particle of the last block is below
//!   [`REST_LEVEL`] m g l (speeds below 0.5 % of √(g l)), or the flow decelerates
//!   (a + 2σ < −tol) at a rate that stops it within one more window;
//! - accelerating: a − 2σ > tol;
//! - relaxing: |a| + 2σ ≤ tol, but the transient ends after the window starts, or ⟨v_x⟩ or
//!   the kinetic energy drift significantly (|drift| > 2σ) or beyond dtol; the verdict
//!   then carries the fitted approach v∞ − A e^(−t/T) and when the run would be flat;
//! - steady: |a| + 2σ ≤ tol, the transient ended before the window, and both drifts are
//!   consistent with zero at 2σ, within dtol, and resolved (σ ≤ [`DRIFT_RESOLUTION`] dtol).
//!   The drifts' errors count the slow wander of the flow: the slope error under the
//!   variance and correlation time of each channel over the whole stationary part of the
//!   run, where that exceeds the error from the window's own blocks;
//! - undetermined: anything else, with the reason (a window too short to resolve tol at
//!   2σ, fewer than 5 blocks, a slow deceleration, estimates of a that disagree, a drift
//!   too noisy to resolve).
//!
//! 2σ is a 95 % two-sided test per channel: a window of an exactly steady flow is refused
//! by one of the two drift tests (or a chance MSER cut) in about 1 window in 7 (86 of 100
//! synthetic stationary windows were steady in the test
//! `drifting_windows_are_refused_and_stationary_ones_accepted_at_the_stated_rate`, whose
//! drifting windows of 5 % per window were all refused), and is then judged again a
//! quarter window later.
//!
//! # Moving windows
//! Windows of length `window` end at the check times k · window/4. A run with
//! `until = "steady"` stops once the first steady window and at least `average_duration`
//! after it are judged steady together (or at the first check that finds the bed at rest);
//! the flow recorded after that window is the averaging window.
//! The monitor's state is a pure function of the samples, so a resumed run, which replays
//! the samples of its earlier parts, reaches the same decisions at the same steps.

use chute_formats::{Estimate, PlateauApproach, PlateauTest, Regime, RegimeStatistics};
use glam::DVec3;

use crate::drift::{correlated_slope_error, fit_approach, lag_one_correlation, relative_drift};
use crate::stats::{self, MIN_BLOCKS};
use crate::transient::truncation;

/// Kinetic energy per particle, in units of m g l, below which the bed is at rest.
pub const REST_LEVEL: f64 = 1e-5;
/// Default tolerance on |a| / (g sin θ) for a steady verdict.
pub const STEADY_TOLERANCE: f64 = 0.01;
/// Default largest relative drift of ⟨v_x⟩ and of the kinetic energy per window length
/// for a steady verdict (`run.drift_tolerance`).
pub const DRIFT_TOLERANCE: f64 = 0.02;
/// Default window of the regime monitor, in units of √(l/g): long enough for 5 blocks of
/// the correlation times of the flows tried and to resolve a creep of 1 % of g sin θ at 2σ.
pub const DEFAULT_WINDOW: f64 = 40.0;
/// Largest standard error of a drift, in units of the drift tolerance, for a steady
/// verdict: with σ ≤ 2 dtol, a drift of 4 dtol (8 % per window by default, against the
/// 10–25 % that a balanced but relaxing dense flow shows) is found at 2σ. (σ ≤ dtol was
/// tried on 24 December: the e2e thin layer, whose KE drift errors are twice its ⟨v_x⟩'s,
/// then never resolves its 10 % tolerance in 100 time units.)
pub const DRIFT_RESOLUTION: f64 = 2.0;
/// Number of standard errors of the tests (two-sided 95 %).
pub const SIGNIFICANCE: f64 = 2.0;
/// Checks per window length (windows overlap by three quarters).
pub const CHECKS_PER_WINDOW: f64 = 4.0;
/// Window lengths of the run's end that the approach v∞ − A e^(−t/T) is fitted over.
pub const APPROACH_WINDOWS: f64 = 3.0;

/// One energy sample as the monitor sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Simulated time.
    pub time: f64,
    /// Kinetic energy per flowing particle (translational + rotational).
    pub kinetic: f64,
    /// Mean x velocity of the flowing particles.
    pub velocity_x: f64,
    /// Force of the flow on the base and wall, when the file records it.
    pub traction: Option<DVec3>,
}

impl Sample {
    /// The sample of an energy record of a run of `particles` flowing particles.
    pub fn of(e: &chute_formats::EnergySample, particles: usize) -> Sample {
        Sample {
            time: e.time,
            kinetic: (e.translational + e.rotational) / particles.max(1) as f64,
            velocity_x: e.mean_velocity_x,
            traction: e.base_traction.map(DVec3::from_array),
        }
    }

    /// The samples of a file's energy records.
    pub fn all_of(energy: &[chute_formats::EnergySample], particles: usize) -> Vec<Sample> {
        energy.iter().map(|e| Sample::of(e, particles)).collect()
    }
}

/// What drives the flow: the constants the verdict needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Total flowing mass M.
    pub mass: f64,
    /// Gravity vector.
    pub gravity: DVec3,
    /// m g l of one particle (the energy unit of [`REST_LEVEL`]).
    pub energy_scale: f64,
    /// √(l/g), the time unit of [`DEFAULT_WINDOW`].
    pub time_unit: f64,
}

impl Drive {
    /// The drive of the run a file header describes: its flowing mass, its gravity and the
    /// m g l of its first species (the run loop, `chute-sim judge` and chute-cg all take it
    /// from the header, so a replayed verdict uses the same constants as the live one).
    pub fn of_run(header: &chute_formats::RunHeader) -> Drive {
        let mass = header
            .particle_species
            .iter()
            .map(|&k| header.species[k as usize].mass)
            .sum();
        let gravity = DVec3::from_array(header.gravity);
        let first = &header.species[0];
        let length = first.core_length + 2.0 * first.radius;
        let g = gravity.length().max(f64::MIN_POSITIVE);
        Drive {
            mass,
            gravity,
            energy_scale: first.mass * g * length,
            time_unit: (length / g).sqrt(),
        }
    }

    /// The unit of accelerations: g sin θ, or |g| on a horizontal base.
    pub fn acceleration_unit(&self) -> f64 {
        if self.gravity.x > 0.0 {
            self.gravity.x
        } else {
            self.gravity.length().max(f64::MIN_POSITIVE)
        }
    }
}

/// When to judge and what the run stops on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Length of a judged window (time).
    pub window: f64,
    /// Tolerance on |a| / (g sin θ) for steady flow.
    pub tolerance: f64,
    /// Largest relative drift of ⟨v_x⟩ and KE per window length for steady flow.
    pub drift_tolerance: f64,
    /// Stop this long after the first steady window (`until = "steady"`); `None` runs to
    /// the end.
    pub average_duration: Option<f64>,
}

impl Settings {
    /// The default settings of a run of this drive ([`DEFAULT_WINDOW`], the default
    /// tolerances), running to its end: what chute-cg judges a file by when it has no end
    /// record.
    pub fn default_for(drive: &Drive) -> Settings {
        Settings {
            window: DEFAULT_WINDOW * drive.time_unit,
            tolerance: STEADY_TOLERANCE,
            drift_tolerance: DRIFT_TOLERANCE,
            average_duration: None,
        }
    }
}

/// A verdict with the statistics behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The regime.
    pub regime: Regime,
    /// What was measured (window, estimates, errors, steady start).
    pub statistics: Option<RegimeStatistics>,
    /// One line explaining the verdict.
    pub detail: String,
    /// The bed is at rest (its kinetic energy below [`REST_LEVEL`]): a final arrest.
    pub at_rest: bool,
}

/// Judges the samples with times in `[t0, t1]`; the transient is located on every sample
/// up to `t1`.
pub fn judge(samples: &[Sample], window: (f64, f64), drive: &Drive, s: &Settings) -> Verdict {
    judge_blocks(samples, window, drive, s, false)
}

/// [`judge`], with the block length capped at a [`MIN_BLOCKS`]th of the window when
/// `capped`: a replica judged with others ([`crate::replicas`]) then always has estimates,
/// its errors possibly low where its correlation time outgrew the window, which the
/// replicas' scatter covers.
pub(crate) fn judge_blocks(
    samples: &[Sample],
    (t0, t1): (f64, f64),
    drive: &Drive,
    s: &Settings,
    capped: bool,
) -> Verdict {
    let tol = s.tolerance;
    let w: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.time >= t0 && s.time <= t1)
        .collect();
    let undetermined = |detail: String| Verdict {
        regime: Regime::Undetermined,
        statistics: None,
        detail,
        at_rest: false,
    };
    if w.len() < 2 * MIN_BLOCKS {
        return undetermined(format!(
            "{} energy samples in t = {t0:.3}..{t1:.3} (need {}): too short to say",
            w.len(),
            2 * MIN_BLOCKS
        ));
    }
    let t: Vec<f64> = w.iter().map(|s| s.time).collect();
    let ke: Vec<f64> = w.iter().map(|s| s.kinetic).collect();
    let vx: Vec<f64> = w.iter().map(|s| s.velocity_x).collect();
    let unit = drive.acceleration_unit();
    let traction: Option<Vec<DVec3>> = w.iter().map(|s| s.traction).collect();
    let a_traction: Option<Vec<f64>> = traction.as_ref().map(|f| {
        f.iter()
            .map(|f| (drive.gravity.x - f.x / drive.mass) / unit)
            .collect()
    });

    // The kinetic energy fluctuates with the velocity, and its curvature in an
    // accelerating flow (KE ∝ t²) would read as a long correlation: τ from v_x and a only.
    let mut tau = stats::residual_correlation_samples(&t, &vx);
    if let Some(a) = &a_traction {
        tau = tau.max(stats::correlation_samples(a));
    }
    let mut block = stats::block_length(tau);
    if capped {
        block = block.min(t.len() / MIN_BLOCKS).max(1);
    }
    let dt_sample = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    let blocks = t.len() / block;
    let last_block_ke =
        ke[ke.len() - block.min(ke.len())..].iter().sum::<f64>() / block.min(ke.len()) as f64;
    let at_rest = last_block_ke < REST_LEVEL * drive.energy_scale;
    if blocks < MIN_BLOCKS && at_rest {
        return Verdict {
            regime: Regime::Arrested,
            statistics: None,
            at_rest: true,
            detail: format!(
                "Arrested (at rest): KE per particle {:.3e} m g l at t = {t1:.3} (rest below {REST_LEVEL:e}); window too short for error bars",
                last_block_ke / drive.energy_scale
            ),
        };
    }
    if blocks < MIN_BLOCKS {
        return undetermined(format!(
            "window t = {t0:.3}..{t1:.3} holds {blocks} blocks of {block} samples (5 correlation times of {:.3}); need {MIN_BLOCKS}: lengthen run.window",
            tau * dt_sample
        ));
    }

    let slope = stats::block_slope(&t, &vx, block);
    let velocity_slope = scaled(slope, 1.0 / unit);
    let from_traction = a_traction.as_ref().map(|a| stats::block_mean(a, block));
    let acceleration = from_traction.map_or(velocity_slope, |f| combine(velocity_slope, f));
    let mean_ke = stats::block_mean(&ke, block);
    let ke_slope = stats::block_slope(&t, &ke, block);
    let trend = scaled(ke_slope, (t1 - t0) / mean_ke.value.max(f64::MIN_POSITIVE));
    let traction_ratio = traction
        .as_ref()
        .map_or(nan_estimate(), |f| traction_ratio(f, block));
    let plateau = plateau_test(
        samples,
        &Channels {
            bounds: (t0, t1),
            t: &t,
            vx: &vx,
            ke: &ke,
        },
        (block, dt_sample),
        trend,
        s,
    );

    let mut statistics = RegimeStatistics {
        window: [t0, t1],
        steady_start: None,
        averaging_window: None,
        acceleration,
        velocity_slope,
        traction_ratio,
        kinetic_energy_trend: trend,
        mean_velocity_x: stats::block_mean(&vx, block),
        kinetic_energy: mean_ke,
        correlation_time: tau * dt_sample,
        blocks: blocks as u32,
        plateau: Some(plateau),
    };
    let v_end = vx.iter().sum::<f64>() / vx.len() as f64 + slope.value * (t1 - t0) / 2.0;
    let (regime, why) = match classify(&Evidence {
        acceleration,
        velocity_slope,
        from_traction,
        plateau,
        window_start: t0,
        at_rest,
        stops_within: v_end.abs() / (acceleration.value.abs() * unit).max(f64::MIN_POSITIVE),
        window: t1 - t0,
        tol,
    }) {
        // Nothing sustains a flow without a downslope drive: a balanced layer at θ = 0 is
        // settling (it was called steady, with F_x/|F_y| = 0 ± NaN).
        (Regime::Steady, _) if drive.gravity.x <= 0.0 => (
            Regime::Arrested,
            "no downslope drive at θ = 0: the layer settles to rest",
        ),
        judged => judged,
    };
    if regime == Regime::Relaxing {
        if let Some(p) = statistics.plateau.as_mut() {
            p.approach = approach_of(samples, t1, s);
        }
    }
    let detail = format!(
        "{regime:?} ({why}): over t = {t0:.3}..{t1:.3}, a/(g sin θ) = {} (v_x slope {}, traction {}), {}, F_x/|F_y| = {}, ⟨v_x⟩ = {}, KE/N = {:.4e} m g l; tolerance {tol}, {blocks} blocks of {:.3} time units",
        show(acceleration),
        show(velocity_slope),
        from_traction.map_or("not recorded".into(), show),
        plateau_summary(statistics.plateau.as_ref().expect("set above")),
        show(traction_ratio),
        show(statistics.mean_velocity_x),
        mean_ke.value / drive.energy_scale,
        block as f64 * dt_sample,
    );
    Verdict {
        regime,
        statistics: Some(statistics),
        detail,
        at_rest,
    }
}

/// The series of a judged window and its bounds.
struct Channels<'a> {
    bounds: (f64, f64),
    t: &'a [f64],
    vx: &'a [f64],
    ke: &'a [f64],
}

/// The plateau test of the window `w` of `samples` (blocks of `block` samples `dt` apart),
/// with the KE trend already measured; the approach is fitted later, for relaxing windows
/// only. Drifts are per window length `s.window`, so that the tolerance means the same on
/// the longer windows that confirm a steady stretch.
fn plateau_test(
    samples: &[Sample],
    w: &Channels,
    (block, dt): (usize, f64),
    ke_trend: Estimate,
    s: &Settings,
) -> PlateauTest {
    let (t0, t1) = w.bounds;
    let per_window = s.window / (t1 - t0).max(f64::MIN_POSITIVE);
    let transient = transient_end(samples, t1);
    let stationary_from = transient.unwrap_or(t0).min(t0);
    let drift_of = |within: Estimate, channel: fn(&Sample) -> f64, x: &[f64]| {
        let mean = (x.iter().sum::<f64>() / x.len() as f64).abs();
        let wander = wander_slope_error(samples, (stationary_from, t1), channel, x.len(), dt);
        let wander = wander * (t1 - t0) / mean.max(f64::MIN_POSITIVE);
        scaled(
            Estimate {
                value: within.value,
                error: within.error.max(wander),
            },
            per_window,
        )
    };
    PlateauTest {
        drift_tolerance: s.drift_tolerance,
        transient_end: transient,
        velocity_drift: drift_of(relative_drift(w.t, w.vx, block), |s| s.velocity_x, w.vx),
        kinetic_energy_drift: drift_of(ke_trend, |s| s.kinetic, w.ke),
        approach: None,
    }
}

/// The end of the initial transient of the run up to `t1`: the latest of
/// [`channel_transient_ends`]; `None` when one of them has not ended in the first half.
pub fn transient_end(samples: &[Sample], t1: f64) -> Option<f64> {
    channel_transient_ends(samples, t1)
        .iter()
        .try_fold(f64::NEG_INFINITY, |latest, (_, t)| t.map(|t| latest.max(t)))
}

/// The truncation time ([`truncation`]: MSER-5 or the maximum effective sample size, the
/// later) of each channel over the run up to `t1`, by name: ⟨v_x⟩, the kinetic energy
/// and, where recorded, the traction ratio F_x/|F_y|.
pub fn channel_transient_ends(samples: &[Sample], t1: f64) -> Vec<(&'static str, Option<f64>)> {
    let run: Vec<&Sample> = samples.iter().take_while(|s| s.time <= t1).collect();
    let mut channels = vec![
        (
            "⟨v_x⟩",
            run.iter().map(|s| s.velocity_x).collect::<Vec<f64>>(),
        ),
        ("KE", run.iter().map(|s| s.kinetic).collect()),
    ];
    if let Some(ratio) = run
        .iter()
        .map(|s| s.traction.map(|f| f.x / f.y.abs().max(f64::MIN_POSITIVE)))
        .collect::<Option<Vec<f64>>>()
    {
        channels.push(("F_x/|F_y|", ratio));
    }
    channels
        .into_iter()
        .map(|(name, x)| (name, truncation(&x).map(|k| run[k].time)))
        .collect()
}

/// The error of a window's slope (`n` samples `dt` apart) under the fluctuations of one
/// channel over the stationary part `[from, t1]` of the run: their variance about the
/// least-squares line and their correlation time, measured over that whole part, so that a
/// slow wander longer than the window counts as noise, not as a trend (model.md §7). The
/// line is taken out first, as a regression measures its noise on its residuals: about the
/// mean, a steady decline would count as its own wander and hide itself (a 500-rod layer
/// losing 11 % of ⟨v_x⟩ over 100 time units read as a drift of 2.2σ, 10σ on its residuals).
fn wander_slope_error(
    samples: &[Sample],
    (from, t1): (f64, f64),
    channel: fn(&Sample) -> f64,
    n: usize,
    dt: f64,
) -> f64 {
    let (t, x): (Vec<f64>, Vec<f64>) = samples
        .iter()
        .filter(|s| s.time >= from && s.time <= t1)
        .map(|s| (s.time, channel(s)))
        .unzip();
    if x.len() < 2 * MIN_BLOCKS {
        return 0.0;
    }
    let (slope, intercept, _) = stats::least_squares(&t, &x);
    let residual: Vec<f64> = t
        .iter()
        .zip(&x)
        .map(|(t, x)| x - intercept - slope * t)
        .collect();
    let variance = residual.iter().map(|r| r * r).sum::<f64>() / (x.len() - 2).max(1) as f64;
    let phi = lag_one_correlation(stats::correlation_samples(&residual));
    correlated_slope_error(n, dt, variance, phi)
}

/// The fitted approach of ⟨v_x⟩ over the last [`APPROACH_WINDOWS`] window lengths up to
/// `t1`, with the start of its first flat window.
fn approach_of(samples: &[Sample], t1: f64, s: &Settings) -> Option<PlateauApproach> {
    let from = t1 - APPROACH_WINDOWS * s.window;
    let (t, v): (Vec<f64>, Vec<f64>) = samples
        .iter()
        .filter(|x| x.time >= from && x.time <= t1)
        .map(|x| (x.time, x.velocity_x))
        .unzip();
    let fit = fit_approach(&t, &v)?;
    Some(PlateauApproach {
        plateau: fit.plateau,
        amplitude: fit.amplitude,
        relaxation_time: fit.relaxation_time,
        origin: fit.origin,
        steady_by: fit.flat_from(s.window, s.drift_tolerance / 2.0) + s.window,
    })
}

/// The plateau test in a few words, for the verdict's detail line.
fn plateau_summary(p: &PlateauTest) -> String {
    let mut out = format!(
        "transient ends {}, drift per window ⟨v_x⟩ {} KE {} (tolerance {})",
        p.transient_end
            .map_or("after the first half of the run".into(), |t| format!(
                "at t = {t:.3}"
            )),
        show(p.velocity_drift),
        show(p.kinetic_energy_drift),
        p.drift_tolerance,
    );
    if let Some(a) = p.approach {
        out += &format!(
            ", approaching v∞ = {} with T = {:.3}",
            show(a.plateau),
            a.relaxation_time
        );
    }
    out
}

/// The measured quantities a verdict is drawn from.
pub(crate) struct Evidence {
    pub(crate) acceleration: Estimate,
    pub(crate) velocity_slope: Estimate,
    pub(crate) from_traction: Option<Estimate>,
    pub(crate) plateau: PlateauTest,
    pub(crate) window_start: f64,
    pub(crate) at_rest: bool,
    /// Time until the flow stops at its current deceleration.
    pub(crate) stops_within: f64,
    pub(crate) window: f64,
    pub(crate) tol: f64,
}

/// The regime and a few words of why.
pub(crate) fn classify(e: &Evidence) -> (Regime, &'static str) {
    let a = e.acceleration;
    let z = SIGNIFICANCE;
    if e.at_rest {
        return (Regime::Arrested, "at rest");
    }
    if let Some(f) = e.from_traction {
        let spread = (f.error.powi(2) + e.velocity_slope.error.powi(2)).sqrt();
        if (f.value - e.velocity_slope.value).abs() > 3.0 * spread {
            return (
                Regime::Undetermined,
                "the traction and the velocity slope disagree beyond 3σ",
            );
        }
    }
    if !a.error.is_finite() {
        return (Regime::Undetermined, "no error estimate");
    }
    if a.value - z * a.error > e.tol {
        return (Regime::Accelerating, "a above the tolerance at 2σ");
    }
    if a.value + z * a.error < -e.tol {
        return if e.stops_within < e.window {
            (Regime::Arrested, "decelerating to rest within one window")
        } else {
            (Regime::Undetermined, "decelerating")
        };
    }
    if a.value.abs() + z * a.error > e.tol {
        return (
            Regime::Undetermined,
            "a not resolved to the tolerance at 2σ",
        );
    }
    plateau_regime(&e.plateau, e.window_start)
}

/// The verdict of a balanced window: steady only on its plateau.
fn plateau_regime(p: &PlateauTest, window_start: f64) -> (Regime, &'static str) {
    let z = SIGNIFICANCE;
    let dtol = p.drift_tolerance;
    match p.transient_end {
        None => {
            return (
                Regime::Relaxing,
                "balanced, but the transient has not ended",
            )
        }
        Some(t) if t > window_start => {
            return (
                Regime::Relaxing,
                "balanced, but the transient ends inside the window",
            )
        }
        Some(_) => {}
    }
    let drifts = [p.velocity_drift, p.kinetic_energy_drift];
    if drifts.iter().any(|d| !d.error.is_finite()) {
        return (Regime::Undetermined, "no error estimate of the drift");
    }
    if drifts.iter().any(|d| d.value.abs() > z * d.error) {
        return (Regime::Relaxing, "balanced, but ⟨v_x⟩ or KE drifts at 2σ");
    }
    if drifts.iter().any(|d| d.error > DRIFT_RESOLUTION * dtol) {
        return (
            Regime::Undetermined,
            "drift not resolved to its tolerance (lengthen run.window)",
        );
    }
    if drifts.iter().any(|d| d.value.abs() > dtol) {
        return (
            Regime::Undetermined,
            "a drift within its noise but beyond its tolerance",
        );
    }
    (
        Regime::Steady,
        "|a| + 2σ within the tolerance, transient truncated, no drift at 2σ",
    )
}

/// Inverse-variance weighted mean of two independent estimates of one quantity.
fn combine(a: Estimate, b: Estimate) -> Estimate {
    let (wa, wb) = (a.error.powi(-2), b.error.powi(-2));
    if !(wa.is_finite() && wb.is_finite()) {
        return if a.error.is_finite() { a } else { b };
    }
    Estimate {
        value: (wa * a.value + wb * b.value) / (wa + wb),
        error: (wa + wb).powf(-0.5),
    }
}

/// F_x / |F_y| of the block sums, with the scatter of the block ratios.
fn traction_ratio(f: &[DVec3], block: usize) -> Estimate {
    let ratios: Vec<f64> = f
        .chunks_exact(block)
        .map(|c| {
            let s: DVec3 = c.iter().copied().sum();
            s.x / s.y.abs()
        })
        .collect();
    let total: DVec3 = f.iter().copied().sum();
    Estimate {
        value: total.x / total.y.abs(),
        error: stats::block_mean(&ratios, 1).error,
    }
}

fn scaled(e: Estimate, k: f64) -> Estimate {
    Estimate {
        value: e.value * k,
        error: e.error * k.abs(),
    }
}

fn nan_estimate() -> Estimate {
    Estimate {
        value: f64::NAN,
        error: f64::NAN,
    }
}

/// An estimate as `+value ± error`.
pub(crate) fn show(e: Estimate) -> String {
    format!("{:+.4} ± {:.4}", e.value, e.error)
}

/// One check of the monitor: the window that ends there and its verdict.
#[derive(Debug, Clone)]
pub struct Check {
    /// The judged window.
    pub window: (f64, f64),
    /// Its verdict.
    pub verdict: Verdict,
}

/// Watches the energy samples of a run: judges moving windows, remembers where the flow
/// became steady, and gives the final verdict.
#[derive(Debug, Clone)]
pub struct Monitor {
    drive: Drive,
    settings: Settings,
    samples: Vec<Sample>,
    next_check: f64,
    /// Start of the stretch of consecutive steady windows that reaches the last check.
    steady_since: Option<f64>,
    /// End of the first steady window (`until = "steady"` stops `average_duration` later).
    found_at: Option<f64>,
    /// First check that found the bed at rest (`until = "steady"` stops there: a bed at
    /// rest on the incline stays at rest).
    rest_at: Option<f64>,
    /// Check at which the first steady window and the flow after it, at least
    /// `average_duration` of it, were judged steady together: the run stops there.
    confirmed_at: Option<f64>,
    /// First check at which the flow ran away: two consecutive disjoint windows both
    /// accelerating, the later no less than the earlier (`until = "steady"` stops there).
    runaway_at: Option<f64>,
    /// Every check so far, in time order (what `chute-sim judge --checks` lists).
    checks: Vec<Check>,
}

impl Monitor {
    /// A monitor with no samples yet.
    pub fn new(drive: Drive, settings: Settings) -> Monitor {
        Monitor {
            drive,
            settings,
            samples: Vec::new(),
            next_check: settings.window,
            steady_since: None,
            found_at: None,
            rest_at: None,
            confirmed_at: None,
            runaway_at: None,
            checks: Vec::new(),
        }
    }

    /// Adds a sample (in time order) and judges every window that ends by its time.
    pub fn push(&mut self, s: Sample) {
        self.samples.push(s);
        let step = self.settings.window / CHECKS_PER_WINDOW;
        // Check times are k · step, compared with a margin of a millionth of a step so
        // that a sample at exactly a check time (up to round-off of k Δt) is included.
        while s.time >= self.next_check - 1e-6 * step {
            let end = self.next_check;
            let start = end - self.settings.window;
            let v = judge(&self.samples, (start, end), &self.drive, &self.settings);
            let stops = self.settings.average_duration.is_some();
            if v.regime == Regime::Steady {
                self.steady_since.get_or_insert(start);
                if self.found_at.is_none() && stops {
                    self.found_at = Some(end);
                }
            } else {
                self.steady_since = None;
            }
            if v.at_rest && stops && self.found_at.is_none() && self.rest_at.is_none() {
                self.rest_at = Some(end);
            }
            self.confirm(end);
            if stops
                && self.found_at.is_none()
                && self.runaway_at.is_none()
                && self.runs_away(&v, start)
            {
                self.runaway_at = Some(end);
            }
            self.checks.push(Check {
                window: (start, end),
                verdict: v,
            });
            self.next_check += step;
        }
    }

    /// Once `average_duration` has passed since the first steady window, judges that
    /// window with the flow after it at every check: steady confirms it (the run stops);
    /// undetermined (too few blocks for a correlation time that grew, or not yet resolved)
    /// waits for the next check; accelerating or arrested means the first window was a
    /// lull, and the search for a steady window starts again.
    fn confirm(&mut self, end: f64) {
        let (Some(found), Some(average)) = (self.found_at, self.settings.average_duration) else {
            return;
        };
        if self.confirmed_at.is_some() || end < found + average - 1e-9 {
            return;
        }
        let start = found - self.settings.window;
        let v = judge(&self.samples, (start, end), &self.drive, &self.settings);
        match v.regime {
            Regime::Steady => self.confirmed_at = Some(end),
            Regime::Undetermined => {}
            Regime::Accelerating | Regime::Arrested | Regime::Relaxing => self.found_at = None,
        }
    }

    /// Whether `latest` (the window that starts at `start`) and the window that ended at
    /// `start` are both accelerating and the acceleration did not fall between them. A flow
    /// that approaches a plateau, however slowly, accelerates less and less (by e^{−W/T}
    /// per window W for a relaxation time T); one that keeps its acceleration over two
    /// windows is not approaching one, and running it longer only costs time.
    fn runs_away(&self, latest: &Verdict, start: f64) -> bool {
        let margin = 1e-6 * self.settings.window / CHECKS_PER_WINDOW;
        let Some(earlier) = self
            .checks
            .iter()
            .rev()
            .find(|c| (c.window.1 - start).abs() < margin)
        else {
            return false;
        };
        let accelerating = |v: &Verdict| {
            (v.regime == Regime::Accelerating)
                .then(|| v.statistics.as_ref().map(|s| s.acceleration.value))
                .flatten()
        };
        matches!(
            (accelerating(&earlier.verdict), accelerating(latest)),
            (Some(a0), Some(a1)) if a1 >= a0
        )
    }

    /// Every check so far: the window judged and its verdict, in time order.
    pub fn checks(&self) -> &[Check] {
        &self.checks
    }

    /// The time at which a run with `until = "steady"` should stop, once known: when the
    /// first steady window and at least `average_duration` after it were confirmed steady,
    /// when the bed came to rest, or when the flow ran away (two disjoint windows
    /// accelerating, the later no less).
    pub fn stop_time(&self) -> Option<f64> {
        self.settings.average_duration?;
        self.confirmed_at.or(self.rest_at).or(self.runaway_at)
    }

    /// The final verdict of a run that ended at `t_end`. With `until = "steady"` and a
    /// steady window found, it judges that window together with the averaging window after
    /// it (at least two window lengths, so that the errors have their blocks however the
    /// correlation time changed); otherwise the last window (at most half the run), and a
    /// steady verdict then averages from the start of the stretch of steady windows that
    /// reaches the end.
    pub fn finish(&self, t_end: f64) -> Verdict {
        let t_first = self.samples.first().map_or(0.0, |s| s.time);
        let (start, averaging_from) = match self.found_at {
            Some(found) => (found - self.settings.window, Some(found)),
            None => {
                let length = self.settings.window.min((t_end - t_first) / 2.0);
                (t_end - length, None)
            }
        };
        let mut v = judge(&self.samples, (start, t_end), &self.drive, &self.settings);
        if let Some(st) = v.statistics.as_mut() {
            if v.regime == Regime::Steady {
                let from = averaging_from.or(self.steady_since).unwrap_or(start);
                st.steady_start = Some(self.found_at.map_or(from, |_| start));
                st.averaging_window = Some([from, t_end]);
            }
        }
        v
    }
}

/// The statistics of a verdict as lines of text (for `chute-sim info`).
pub fn statistics_lines(st: &RegimeStatistics) -> Vec<String> {
    let window =
        |w: Option<[f64; 2]>| w.map_or("none".to_string(), |[a, b]| format!("t = {a:.4}..{b:.4}"));
    let mut lines = vec![
        format!(
            "judged window       t = {:.4}..{:.4}",
            st.window[0], st.window[1]
        ),
        format!(
            "steady start        {}",
            st.steady_start
                .map_or("none".into(), |t| format!("t = {t:.4}"))
        ),
        format!("averaging window    {}", window(st.averaging_window)),
        format!("a / (g sin θ)       {}", show(st.acceleration)),
        format!("  from v_x slope    {}", show(st.velocity_slope)),
        format!("F_x / |F_y|         {}", show(st.traction_ratio)),
        format!("KE trend / window   {}", show(st.kinetic_energy_trend)),
        format!("⟨v_x⟩               {}", show(st.mean_velocity_x)),
        format!("KE per particle     {}", show(st.kinetic_energy)),
        format!(
            "correlation time    {:.4} ({} blocks)",
            st.correlation_time, st.blocks
        ),
    ];
    if let Some(p) = &st.plateau {
        lines.extend(plateau_lines(p, st.window[1]));
    }
    lines
}

/// The plateau test as lines of text.
fn plateau_lines(p: &PlateauTest, t_end: f64) -> Vec<String> {
    let mut lines = vec![
        format!(
            "transient ends      {} (MSER-5 / max N_eff, latest of ⟨v_x⟩, KE, F_x/|F_y|)",
            p.transient_end
                .map_or("not in the run's first half".into(), |t| format!(
                    "t = {t:.4}"
                ))
        ),
        format!(
            "⟨v_x⟩ drift/window  {} (tolerance {})",
            show(p.velocity_drift),
            p.drift_tolerance
        ),
        format!(
            "KE drift / window   {} (tolerance {})",
            show(p.kinetic_energy_drift),
            p.drift_tolerance
        ),
    ];
    if let Some(a) = p.approach {
        lines.push(format!(
            "approach            ⟨v_x⟩ → v∞ = {} with T = {:.4} (fit from t = {:.4})",
            show(a.plateau),
            a.relaxation_time,
            a.origin
        ));
        lines.push(format!(
            "steady by           t = {:.4} (about {:.4} more time units, from the fit)",
            a.steady_by,
            (a.steady_by - t_end).max(0.0)
        ));
    }
    lines
}

/// Lower-case name of a regime.
pub fn regime_name(r: Regime) -> &'static str {
    match r {
        Regime::Arrested => "arrested",
        Regime::Steady => "steady",
        Regime::Accelerating => "accelerating",
        Regime::Undetermined => "undetermined",
        Regime::Relaxing => "relaxing",
    }
}
