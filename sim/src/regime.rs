//! Flow-regime monitor (SPEC §7): arrested, steady or accelerating, from the kinetic-energy
//! time series of the flowing particles.
//!
//! The verdict looks at the last third of the run (the start is the fall from the
//! insertion layer and the transient): a least-squares line through ln(KE) against time
//! gives the change of ln(KE) across that window, Δ = slope · window.
//! - arrested: the mean KE per particle in the window is below `1e-5 m g l` (speeds below
//!   0.5 % of sqrt(g l): a bed at rest, only contact vibrations left), or KE fell by more
//!   than half across the window (Δ < −ln 2) — an exponential decay to rest;
//! - accelerating: KE grew by more than 25 % across the window (Δ > ln 1.25 = 0.223). A
//!   flow that accelerates uniformly has KE ∝ t², so over a last third (t from 2T/3 to T)
//!   Δ = 2 ln 1.5 = 0.81, far above the threshold (the 28° variant of the default scene
//!   gave +0.70). A steady flow of a few hundred particles fluctuates by tens of per cent
//!   over a few time units (one 26° run of the default scene: KE per particle between 0.032 and
//!   0.085 from t = 15 to 30, with momentum balance |σ_xy/σ_yy| = tan θ to 5 %), which
//!   moved the fit by +0.15 without a trend, hence the margin;
//! - steady: |Δ| ≤ 0.223;
//! - undetermined: fewer than 8 samples in the window, or a slow decay between the two
//!   (Δ in [−ln 2, −0.223]) that has not come to rest yet.

use chute_formats::Regime;

/// Growth of ln(KE) across the window above which the flow accelerates: ln 1.25.
pub const ACCELERATING_LOG_GROWTH: f64 = 0.223;
/// Decay of ln(KE) across the window below which the flow is arresting: −ln 2.
pub const ARRESTING_LOG_DECAY: f64 = -std::f64::consts::LN_2;
/// KE per particle, in units of m g l, below which the bed is at rest.
pub const REST_LEVEL: f64 = 1e-5;
/// Fewest samples in the window for a verdict.
pub const MIN_SAMPLES: usize = 8;

/// The regime with the numbers behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The regime.
    pub regime: Regime,
    /// Change of ln(KE) across the window from the least-squares fit.
    pub log_change: f64,
    /// Mean KE per particle in the window, in units of m g l.
    pub mean_level: f64,
    /// Window start and end time.
    pub window: (f64, f64),
    /// One line explaining the verdict.
    pub detail: String,
}

/// Classifies the series `kinetic` (KE per particle) sampled at `times`, with
/// `energy_scale` = m g l of one particle.
pub fn classify(times: &[f64], kinetic: &[f64], energy_scale: f64) -> Verdict {
    let n = times.len().min(kinetic.len());
    let undetermined = |detail: String| Verdict {
        regime: Regime::Undetermined,
        log_change: f64::NAN,
        mean_level: f64::NAN,
        window: (f64::NAN, f64::NAN),
        detail,
    };
    if n < 2 {
        return undetermined(format!("{n} kinetic-energy samples: too few to say"));
    }
    let (t0, t1) = (times[0], times[n - 1]);
    let start = t1 - (t1 - t0) / 3.0;
    let idx: Vec<usize> = (0..n).filter(|&k| times[k] >= start).collect();
    if idx.len() < MIN_SAMPLES {
        return undetermined(format!(
            "{} samples in the last third of the run (need {MIN_SAMPLES}): too short to say",
            idx.len()
        ));
    }
    let mean_level = idx.iter().map(|&k| kinetic[k]).sum::<f64>() / idx.len() as f64 / energy_scale;
    // The floor keeps ln finite for a bed exactly at rest.
    let floor = 1e-30 * energy_scale;
    let xs: Vec<f64> = idx.iter().map(|&k| times[k]).collect();
    let ys: Vec<f64> = idx.iter().map(|&k| kinetic[k].max(floor).ln()).collect();
    let slope = least_squares_slope(&xs, &ys);
    let window = (xs[0], xs[xs.len() - 1]);
    let log_change = slope * (window.1 - window.0);
    let regime = if mean_level < REST_LEVEL || log_change < ARRESTING_LOG_DECAY {
        Regime::Arrested
    } else if log_change > ACCELERATING_LOG_GROWTH {
        Regime::Accelerating
    } else if log_change >= -ACCELERATING_LOG_GROWTH {
        Regime::Steady
    } else {
        Regime::Undetermined
    };
    let detail = format!(
        "{regime:?}: over t = {:.3}..{:.3} ln KE changed by {log_change:+.3} (thresholds {:+.3} accelerating, {:+.3} arresting), mean KE per particle {mean_level:.3e} m g l (rest below {REST_LEVEL:e})",
        window.0, window.1, ACCELERATING_LOG_GROWTH, ARRESTING_LOG_DECAY
    );
    Verdict {
        regime,
        log_change,
        mean_level,
        window,
        detail,
    }
}

/// Mean acceleration of the flow over the verdict's window (the last third of `times`):
/// the least-squares slope of the mean x velocity `mean_velocity_x` against time; `None`
/// with fewer than [`MIN_SAMPLES`] samples there. Divided by the drive g sin θ it says how
/// far the flow is from the momentum balance of steady flow: a flow accelerating at a of
/// g sin θ has its basal stress ratio 1 − a below tan θ, which the KE verdict cannot tell.
pub fn mean_acceleration(times: &[f64], mean_velocity_x: &[f64]) -> Option<f64> {
    let n = times.len().min(mean_velocity_x.len());
    if n < 2 {
        return None;
    }
    let (t0, t1) = (times[0], times[n - 1]);
    let start = t1 - (t1 - t0) / 3.0;
    let idx: Vec<usize> = (0..n).filter(|&k| times[k] >= start).collect();
    if idx.len() < MIN_SAMPLES {
        return None;
    }
    let xs: Vec<f64> = idx.iter().map(|&k| times[k]).collect();
    let ys: Vec<f64> = idx.iter().map(|&k| mean_velocity_x[k]).collect();
    Some(least_squares_slope(&xs, &ys))
}

fn least_squares_slope(xs: &[f64], ys: &[f64]) -> f64 {
    let n = xs.len() as f64;
    let mx = xs.iter().sum::<f64>() / n;
    let my = ys.iter().sum::<f64>() / n;
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}
