//! Statistics of correlated time series: the integrated autocorrelation time, and means and
//! least-squares slopes with standard errors from block averages.
//!
//! Samples of a granular flow taken every few hundred steps are correlated over several
//! samples (a cluster of particles keeps its velocity for a while), so the naive error
//! σ/√n is too small. Cutting the series into blocks longer than the correlation time makes
//! the block means nearly independent; the scatter of the block means then gives an honest
//! error (Flyvbjerg and Petersen, J. Chem. Phys. 91, 461, 1989).

pub use chute_formats::Estimate;

/// Fewest blocks an error is estimated from: with fewer the scatter of the block means says
/// little about the error (a standard deviation from 4 values is uncertain by ±40 %).
pub const MIN_BLOCKS: usize = 5;

/// Block length in units of the integrated autocorrelation time. Neighbouring block means
/// stay correlated over about τ at each block edge, so blocks of b samples underestimate the
/// variance of the mean by the fraction ≈ τ/b (for AR(1) noise, exactly
/// 2φ/((1 − φ)² b) / (2τ) → 1/k for b = k τ): blocks of 5 τ leave the error about 11 % low,
/// blocks of 2 τ 29 % (measured in the tests below).
pub const BLOCK_OVER_TAU: f64 = 5.0;

/// Integrated autocorrelation time of `x`, in samples: τ = 1/2 + Σ_{k≥1} ρ(k), summed up to
/// the first window M with M ≥ 5 τ(M) (Sokal's automatic window, which keeps the noise of
/// the tail of ρ out of the sum). At least 1/2 (uncorrelated samples); NaN for fewer than
/// two samples or a constant series gives 1/2.
pub fn correlation_samples(x: &[f64]) -> f64 {
    let n = x.len();
    if n < 2 {
        return f64::NAN;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let dev: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let c0 = dev.iter().map(|d| d * d).sum::<f64>() / n as f64;
    if c0 <= 0.0 {
        return 0.5;
    }
    let mut tau = 0.5;
    for k in 1..n / 2 {
        let ck = dev[..n - k]
            .iter()
            .zip(&dev[k..])
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / n as f64;
        tau += ck / c0;
        if k as f64 >= 5.0 * tau {
            break;
        }
    }
    tau.max(0.5)
}

/// Integrated autocorrelation time (samples) of the residuals of `x` about its
/// least-squares line in `t`: a trend would otherwise read as a long correlation.
pub fn residual_correlation_samples(t: &[f64], x: &[f64]) -> f64 {
    let (slope, intercept, _) = least_squares(t, x);
    let residuals: Vec<f64> = t
        .iter()
        .zip(x)
        .map(|(t, x)| x - intercept - slope * t)
        .collect();
    correlation_samples(&residuals)
}

/// Block length (samples) for a series of integrated autocorrelation time `tau` samples.
pub fn block_length(tau: f64) -> usize {
    if tau.is_finite() {
        ((BLOCK_OVER_TAU * tau).ceil() as usize).max(1)
    } else {
        1
    }
}

/// Means of consecutive blocks of `len` samples of `x` (a trailing partial block dropped),
/// with the mean of `t` over each block.
pub fn block_means(t: &[f64], x: &[f64], len: usize) -> (Vec<f64>, Vec<f64>) {
    let len = len.max(1);
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let blocks = t.len().min(x.len()) / len;
    (0..blocks)
        .map(|b| {
            (
                mean(&t[b * len..(b + 1) * len]),
                mean(&x[b * len..(b + 1) * len]),
            )
        })
        .unzip()
}

/// Mean of `x` with its standard error from blocks of `len` samples: the scatter of the
/// block means over √(blocks). The error is NaN with fewer than [`MIN_BLOCKS`] blocks.
pub fn block_mean(x: &[f64], len: usize) -> Estimate {
    let n = x.len();
    let value = if n > 0 {
        x.iter().sum::<f64>() / n as f64
    } else {
        f64::NAN
    };
    let (_, means) = block_means(x, x, len);
    let b = means.len();
    if b < MIN_BLOCKS {
        return Estimate {
            value,
            error: f64::NAN,
        };
    }
    let m = means.iter().sum::<f64>() / b as f64;
    let var = means.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (b - 1) as f64;
    Estimate {
        value,
        error: (var / b as f64).sqrt(),
    }
}

/// Least-squares slope of `x` against `t`, with its standard error from a straight-line fit
/// to the means of blocks of `len` samples (residual scatter with blocks − 2 degrees of
/// freedom). The slope itself is the fit to every sample. Error NaN with fewer than
/// [`MIN_BLOCKS`] blocks.
pub fn block_slope(t: &[f64], x: &[f64], len: usize) -> Estimate {
    let value = least_squares(t, x).0;
    let (bt, bx) = block_means(t, x, len);
    if bt.len() < MIN_BLOCKS {
        return Estimate {
            value,
            error: f64::NAN,
        };
    }
    let (slope, intercept, sxx) = least_squares(&bt, &bx);
    let residual: f64 = bt
        .iter()
        .zip(&bx)
        .map(|(t, x)| (x - intercept - slope * t).powi(2))
        .sum();
    let dof = (bt.len() - 2) as f64;
    Estimate {
        value,
        error: (residual / dof / sxx).sqrt(),
    }
}

/// Slope, intercept and Σ (t − t̄)² of the least-squares line x = intercept + slope t; slope
/// 0 when every t is the same.
pub fn least_squares(t: &[f64], x: &[f64]) -> (f64, f64, f64) {
    let n = t.len().min(x.len());
    if n == 0 {
        return (f64::NAN, f64::NAN, 0.0);
    }
    let mt = t[..n].iter().sum::<f64>() / n as f64;
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let sxx: f64 = t[..n].iter().map(|v| (v - mt).powi(2)).sum();
    let sxy: f64 = t[..n].iter().zip(x).map(|(a, b)| (a - mt) * (b - mx)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    (slope, mx - slope * mt, sxx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::ar1;

    #[test]
    fn correlation_time_of_ar1_noise() {
        // φ = 0.8: τ_int = 4.5 samples. Over 20 000 samples the estimate is good to about
        // √(2(2M+1)/n) τ ≈ 10 % (Sokal's error with the window M ≈ 5 τ).
        let tau = correlation_samples(&ar1(20_000, 0.8, 3));
        assert!((tau - 4.5).abs() < 0.45, "τ = {tau}");
        let white = correlation_samples(&ar1(20_000, 0.0, 4));
        assert!((white - 0.5).abs() < 0.05, "τ = {white}");
    }

    #[test]
    fn block_errors_cover_the_true_scatter() {
        // The error of the mean of n samples of AR(1) noise is √(2 τ / n). Over 200 series
        // the means scatter by it (within 15 %: the scatter of 200 values is itself
        // uncertain by 5 %), and the block errors average to it less the bias of blocks of
        // 5 τ (≈ 11 % low, see BLOCK_OVER_TAU), so within −25 % … +5 %.
        let (n, phi) = (4_000, 0.8);
        let truth = (2.0 * 4.5 / n as f64).sqrt();
        let (mut errors, mut means) = (0.0, Vec::new());
        for seed in 0..200 {
            let x = ar1(n, phi, 100 + seed);
            let e = block_mean(&x, block_length(correlation_samples(&x)));
            errors += e.error / 200.0;
            means.push(e.value);
        }
        let scatter = (means.iter().map(|m| m * m).sum::<f64>() / means.len() as f64).sqrt();
        let ratio = errors / truth;
        assert!((0.75..1.05).contains(&ratio), "{errors} vs {truth}");
        assert!((scatter / truth - 1.0).abs() < 0.15, "{scatter} vs {truth}");
    }

    #[test]
    fn slope_error_covers_the_true_slope() {
        // A line of slope 0.01 under AR(1) noise: the slope is found within 2.5 of its own
        // errors in at least 95 of 100 series (2.5σ: 98.8 % of a Gaussian, leaving room for
        // the block error's own uncertainty).
        let t: Vec<f64> = (0..2_000).map(|k| k as f64 * 0.05).collect();
        let mut inside = 0;
        for seed in 0..100 {
            let x: Vec<f64> = ar1(t.len(), 0.7, 500 + seed)
                .iter()
                .zip(&t)
                .map(|(e, t)| 0.01 * t + 0.1 * e)
                .collect();
            let s = block_slope(&t, &x, block_length(residual_correlation_samples(&t, &x)));
            if (s.value - 0.01).abs() < 2.5 * s.error {
                inside += 1;
            }
        }
        assert!(inside >= 95, "{inside} of 100 within 2.5σ");
    }

    #[test]
    fn too_few_blocks_give_no_error() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert!(block_mean(&x, 1).error.is_nan());
        assert_eq!(block_mean(&x, 1).value, 2.5);
        assert!(block_slope(&x, &x, 1).error.is_nan());
    }
}
