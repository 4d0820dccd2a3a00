//! Whether a window still drifts, and the plateau it drifts towards.
//!
//! The relative drift of a series over a window is its least-squares slope times the
//! window's length over its mean: the fraction by which it changes across the window. Its
//! standard error comes from the slope's error over blocks longer than the correlation time
//! of the residuals ([`crate::stats::block_slope`]), so correlated noise is not mistaken
//! for a trend, nor a trend hidden in naive errors.
//!
//! A dense flow released from rest approaches its plateau as v(t) ≈ v∞ − A e^(−t/T) (the
//! slowest mode of the layer's momentum diffusion). [`fit_approach`] fits that curve by
//! least squares: linear in v∞ and A for each T, and a golden-section search on ln T.

use chute_formats::Estimate;

use crate::stats::{block_slope, correlation_samples, least_squares};

/// Relative drift of `x` over the span of `t` (slope × span / mean), with its error from
/// blocks of `block` samples. NaN error with too few blocks.
pub fn relative_drift(t: &[f64], x: &[f64], block: usize) -> Estimate {
    let span = t.last().copied().unwrap_or(0.0) - t.first().copied().unwrap_or(0.0);
    let mean = (x.iter().sum::<f64>() / x.len().max(1) as f64).abs();
    let slope = block_slope(t, x, block);
    let k = span / mean.max(f64::MIN_POSITIVE);
    Estimate {
        value: slope.value * k,
        error: slope.error * k,
    }
}

/// Standard error of the least-squares slope over `n` samples `dt` apart of noise with
/// variance `variance` and autocorrelation φ^|k| at lag k (exponential correlation):
/// Var b = σ² Σ_ij u_i u_j φ^|i−j| / (Σ u_i²)², u_i = (i − ī) dt, summed in O(n) by the
/// two one-sided geometric sums.
///
/// The block error of a slope sees only the correlation inside its window; the slow wander
/// of a small system's mean velocity (its correlation time measured over the whole
/// stationary part of the run) is longer, and inside one window it looks like a trend.
/// This is the slope's error under that longer correlation.
pub fn correlated_slope_error(n: usize, dt: f64, variance: f64, phi: f64) -> f64 {
    if n < 3 || variance.is_nan() || variance < 0.0 {
        return f64::NAN;
    }
    let centre = (n - 1) as f64 / 2.0;
    let u: Vec<f64> = (0..n).map(|i| (i as f64 - centre) * dt).collect();
    let mut forward = vec![0.0; n];
    let mut acc = 0.0;
    for i in 0..n {
        acc = u[i] + phi * acc;
        forward[i] = acc;
    }
    let (mut backward, mut quad) = (0.0, 0.0);
    for i in (0..n).rev() {
        backward = u[i] + phi * backward;
        quad += u[i] * (forward[i] + backward - u[i]);
    }
    let suu: f64 = u.iter().map(|u| u * u).sum();
    (variance * quad.max(0.0)).sqrt() / suu
}

/// φ of exponentially correlated samples with integrated autocorrelation time `tau`
/// samples: τ = (1 + φ)/(2(1 − φ)), so φ = (2τ − 1)/(2τ + 1).
pub fn lag_one_correlation(tau: f64) -> f64 {
    ((2.0 * tau - 1.0) / (2.0 * tau + 1.0)).clamp(0.0, 1.0 - 1e-12)
}

/// The exponential approach v∞ − A e^(−(t − t₀)/T) fitted to a series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// The plateau v∞, with its standard error (the fit's, scaled by the residuals'
    /// statistical inefficiency).
    pub plateau: Estimate,
    /// The amplitude A at t₀ (positive when the series rises to its plateau).
    pub amplitude: f64,
    /// The relaxation time T.
    pub relaxation_time: f64,
    /// The time origin t₀ (the first sample).
    pub origin: f64,
}

impl Approach {
    /// The fitted curve at time `t`.
    pub fn at(&self, t: f64) -> f64 {
        self.plateau.value - self.amplitude * (-(t - self.origin) / self.relaxation_time).exp()
    }

    /// The earliest start s of a window of length `window` over which the fitted curve
    /// changes by at most `tolerance` of its plateau: |A| e^(−(s−t₀)/T) (1 − e^(−W/T)) ≤
    /// tol |v∞|.
    pub fn flat_from(&self, window: f64, tolerance: f64) -> f64 {
        let change = self.amplitude.abs() * (1.0 - (-window / self.relaxation_time).exp());
        let allowed = tolerance * self.plateau.value.abs();
        if change <= allowed {
            return self.origin;
        }
        self.origin + self.relaxation_time * (change / allowed).ln()
    }
}

/// Fits v∞ − A e^(−(t − t₀)/T) to (`t`, `x`), with T between a fiftieth of the span and
/// twenty spans. `None` when the best T lies at either end of that range (no exponential
/// is resolved: the series is flat or still straight) or when there are fewer than 8
/// samples.
pub fn fit_approach(t: &[f64], x: &[f64]) -> Option<Approach> {
    let n = t.len().min(x.len());
    if n < 8 {
        return None;
    }
    let origin = t[0];
    let span = t[n - 1] - origin;
    if span <= 0.0 {
        return None;
    }
    let cost = |ln_t: f64| linear_fit(t, x, origin, ln_t.exp()).2;
    let (lo, hi) = ((span / 50.0).ln(), (20.0 * span).ln());
    let ln_t = golden_minimum(cost, lo, hi, 60);
    let edge = 1e-3 * (hi - lo);
    if ln_t - lo < edge || hi - ln_t < edge {
        return None;
    }
    let relaxation_time = ln_t.exp();
    let (plateau, amplitude, rss) = linear_fit(t, x, origin, relaxation_time);
    let mut fit = Approach {
        plateau: Estimate {
            value: plateau,
            error: f64::NAN,
        },
        amplitude,
        relaxation_time,
        origin,
    };
    // The residuals are correlated like the noise: the plain least-squares variance is
    // too small by their statistical inefficiency g = 2τ.
    let residuals: Vec<f64> = t[..n].iter().zip(x).map(|(&t, &x)| x - fit.at(t)).collect();
    let inefficiency = 2.0 * correlation_samples(&residuals);
    let sigma2 = rss / (n - 3).max(1) as f64;
    fit.plateau.error = (sigma2 * plateau_variance(&t[..n], &fit) * inefficiency).sqrt();
    Some(fit)
}

/// For a fixed T: v∞, A and the residual sum of squares of the linear fit of x on
/// [1, −e^(−(t−t₀)/T)].
fn linear_fit(t: &[f64], x: &[f64], origin: f64, relax: f64) -> (f64, f64, f64) {
    let e: Vec<f64> = t.iter().map(|&t| -(-(t - origin) / relax).exp()).collect();
    let (slope, intercept, _) = least_squares(&e, x);
    let rss = e
        .iter()
        .zip(x)
        .map(|(e, x)| (x - intercept - slope * e).powi(2))
        .sum();
    (intercept, slope, rss)
}

/// (JᵀJ)⁻¹₀₀ of the fit's Jacobian J = ∂v/∂(v∞, A, T) = [1, −e, −A (t−t₀) e / T²],
/// e = e^(−(t−t₀)/T): the plateau's variance per unit residual variance, with the
/// uncertainty of A and T (strongly correlated with v∞) included.
fn plateau_variance(t: &[f64], fit: &Approach) -> f64 {
    let mut m = [[0.0f64; 3]; 3];
    for &t in t {
        let dt = t - fit.origin;
        let e = (-dt / fit.relaxation_time).exp();
        let j = [
            1.0,
            -e,
            -fit.amplitude * dt * e / fit.relaxation_time.powi(2),
        ];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += j[r] * j[c];
            }
        }
    }
    // (M⁻¹)₀₀ = cofactor₀₀ / det.
    let cof00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
    let det = m[0][0] * cof00 - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det > 0.0 {
        cof00 / det
    } else {
        f64::INFINITY
    }
}

/// Minimum of a unimodal `f` on [a, b] by golden-section search.
fn golden_minimum(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, iterations: usize) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d);
        }
    }
    (a + b) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use chute_formats::rng::SplitMix64;

    fn noisy(t: &[f64], f: impl Fn(f64) -> f64, noise: f64, seed: u64) -> Vec<f64> {
        let mut rng = SplitMix64::new(seed);
        let mut e = 0.0;
        t.iter()
            .map(|&t| {
                e = 0.7 * e + (1.0f64 - 0.49).sqrt() * rng.normal();
                f(t) + noise * e
            })
            .collect()
    }

    #[test]
    fn fit_recovers_plateau_and_relaxation_time() {
        // v = 0.66 − 0.3 e^(−t/20) over t = 0..100 under AR(1) noise of 0.01, 20 series:
        // the plateau within 1 % and T within 15 % in each, and the plateau's errors
        // calibrated: every |z| below 3.5 and the rms z within 0.6–1.5 (the rms of 20
        // standard normals lies in 0.7–1.3 with 95 % probability; the error's own scatter
        // widens that).
        let t: Vec<f64> = (0..5_000).map(|k| k as f64 * 0.02).collect();
        let mut z2 = 0.0;
        for seed in 0..20 {
            let x = noisy(&t, |t| 0.66 - 0.3 * (-t / 20.0).exp(), 0.01, seed);
            let a = fit_approach(&t, &x).expect("resolved");
            let z = (a.plateau.value - 0.66) / a.plateau.error;
            assert!(z.abs() < 3.5, "{a:?}");
            assert!((a.plateau.value / 0.66 - 1.0).abs() < 0.01, "{a:?}");
            assert!((a.relaxation_time / 20.0 - 1.0).abs() < 0.15, "{a:?}");
            z2 += z * z / 20.0;
        }
        assert!((0.6..1.5).contains(&z2.sqrt()), "rms z {}", z2.sqrt());
    }

    #[test]
    fn flat_or_straight_series_have_no_exponential() {
        let t: Vec<f64> = (0..2_000).map(|k| k as f64 * 0.05).collect();
        let line = noisy(&t, |t| 1.0 + 1e-2 * t, 1e-4, 2);
        assert!(fit_approach(&t, &line).is_none());
    }

    #[test]
    fn flat_from_solves_the_window_change() {
        let a = Approach {
            plateau: Estimate {
                value: 1.0,
                error: 0.0,
            },
            amplitude: 0.5,
            relaxation_time: 10.0,
            origin: 0.0,
        };
        let s = a.flat_from(5.0, 0.02);
        let change = a.at(s + 5.0) - a.at(s);
        assert!((change - 0.02).abs() < 1e-12, "{change}");
        assert_eq!(a.flat_from(5.0, 0.9), 0.0);
    }

    #[test]
    fn correlated_slope_error_covers_the_scatter_of_slopes() {
        // 400 windows of 300 samples of AR(1) noise with φ = 0.98 (τ = 49.5 samples, a
        // sixth of the window): the rms slope matches the formula within 10 % (the rms of
        // 400 values is uncertain by 3.5 %), where white-noise errors would be 10× small.
        let (n, phi) = (300, 0.98);
        let mut rng = SplitMix64::new(77);
        let mut x = 0.0;
        let mut sum2 = 0.0;
        let t: Vec<f64> = (0..n).map(|k| k as f64).collect();
        for _ in 0..400 {
            let w: Vec<f64> = (0..n)
                .map(|_| {
                    x = phi * x + (1.0f64 - phi * phi).sqrt() * rng.normal();
                    x
                })
                .collect();
            sum2 += least_squares(&t, &w).0.powi(2) / 400.0;
        }
        let predicted = correlated_slope_error(n, 1.0, 1.0, phi);
        assert!(
            (sum2.sqrt() / predicted - 1.0).abs() < 0.1,
            "{} vs {predicted}",
            sum2.sqrt()
        );
        let white = correlated_slope_error(n, 1.0, 1.0, 0.0);
        assert!(predicted > 5.0 * white);
        assert!((lag_one_correlation(49.5) - phi).abs() < 1e-12);
    }

    #[test]
    fn relative_drift_of_a_line() {
        // x = 2 + 0.01 t over t = 0..100: mean 2.5, change 1.0, relative drift 0.4.
        let t: Vec<f64> = (0..1_001).map(|k| k as f64 * 0.1).collect();
        let x: Vec<f64> = t.iter().map(|t| 2.0 + 0.01 * t).collect();
        let d = relative_drift(&t, &x, 10);
        assert!((d.value - 0.4).abs() < 1e-9, "{d:?}");
    }
}
