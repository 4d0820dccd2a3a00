//! Where the initial transient of a series ends: the truncation point after which the
//! series is as stationary as its noise lets one tell.
//!
//! The rule is White's marginal standard error rule on batches of five samples (MSER-5;
//! White, Simulation 69, 323, 1997; Franklin and White, 2008): cut the first d batch means
//! Z_0 … Z_{d−1} off the k of a series and keep the d that minimises
//!
//!   MSER(d) = Σ_{j≥d} (Z_j − Z̄_d)² / (k − d)²,
//!
//! the squared standard error of the truncated mean as if the batches were independent.
//! Cutting a transient removes its bias from the sum faster than the shorter series loses
//! precision; cutting into stationary noise only loses precision. A minimum in the second
//! half of the series says that it has not yet become stationary (White's rule), and
//! [`mser`] returns `None`. The last quarter of the d's is not searched: there MSER(d) is
//! the scatter of a handful of batches, which by chance can be near zero and would make
//! a stationary series look unfinished (implementations of MSER leave out the end for
//! the same reason).
//!
//! [`max_effective_samples`] is the rule of Chodera (J. Chem. Theory Comput. 12, 1799,
//! 2016; pymbar's `detect_equilibration`): the truncation that maximises the number of
//! effectively independent samples left, (n − t₀)/g(t₀) with g = 2τ the statistical
//! inefficiency of the rest.
//!
//! [`truncation`], the rule the verdict uses, takes the later of the two. MSER treats its
//! batch means as independent, and on strongly correlated noise it cuts early: on an
//! approach e^(−k/400) under AR(1) noise of g ≈ 7.5 it cut at 1 125 samples where pymbar
//! and red-molsim cut at 1 340 and 1 382, and the mean after its cut was still 3.8
//! standard errors below the plateau (formats/regime/tests/standard_tools.rs). The later
//! cut of the two is the conservative one; on clear transients they agree.

use crate::stats::correlation_samples;

/// Samples per batch of MSER-5.
pub const MSER_BATCH: usize = 5;

/// Fewest batches MSER is applied to (below this, a minimum says nothing).
pub const MSER_MIN_BATCHES: usize = 4;

/// The truncation point of `x` by MSER-`batch`, in samples (a multiple of `batch`):
/// `None` when the series is shorter than [`MSER_MIN_BATCHES`] batches or its minimum lies
/// in the second half (the transient is not over: the series is too short to tell).
pub fn mser(x: &[f64], batch: usize) -> Option<usize> {
    let batch = batch.max(1);
    let k = x.len() / batch;
    if k < MSER_MIN_BATCHES {
        return None;
    }
    // Batches are taken from the end, so that a trailing partial batch is the oldest
    // samples, which a truncation would cut anyway.
    let offset = x.len() - k * batch;
    let z: Vec<f64> = x[offset..]
        .chunks_exact(batch)
        .map(|c| c.iter().sum::<f64>() / batch as f64)
        .collect();
    let searched = k - k / 4;
    let (d, _) = mser_curve(&z)[..searched.min(k - 1)]
        .iter()
        .copied()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |best, (d, m)| {
                if m < best.1 {
                    (d, m)
                } else {
                    best
                }
            },
        );
    (d <= k / 2).then_some(offset + d * batch)
}

/// MSER(d) for every d from 0 to k − 2 (at least two batches kept), by suffix sums.
fn mser_curve(z: &[f64]) -> Vec<f64> {
    let k = z.len();
    // Deviations from the overall mean keep the suffix sums well conditioned.
    let centre = z.iter().sum::<f64>() / k as f64;
    let (mut s1, mut s2) = (0.0, 0.0);
    let mut out = vec![0.0; k.saturating_sub(1)];
    for d in (0..k).rev() {
        let v = z[d] - centre;
        s1 += v;
        s2 += v * v;
        let n = (k - d) as f64;
        if d + 1 < k {
            out[d] = (s2 - s1 * s1 / n).max(0.0) / (n * n);
        }
    }
    out
}

/// Candidate starts of [`max_effective_samples`] in [`truncation`].
pub const EFFECTIVE_SAMPLE_CANDIDATES: usize = 100;

/// The end of the transient of `x`, in samples: the later of [`mser`] (batches of
/// [`MSER_BATCH`]) and [`max_effective_samples`]; `None` when MSER finds it has not ended
/// in the first half.
pub fn truncation(x: &[f64]) -> Option<usize> {
    let cut = mser(x, MSER_BATCH)?;
    Some(cut.max(max_effective_samples(x, EFFECTIVE_SAMPLE_CANDIDATES)))
}

/// Chodera's truncation point of `x` (in samples): the t₀ among `candidates` evenly spaced
/// starts in the first half that maximises (n − t₀) / g(t₀), g = 2τ of `x[t₀..]`.
pub fn max_effective_samples(x: &[f64], candidates: usize) -> usize {
    let n = x.len();
    let step = (n / 2 / candidates.max(1)).max(1);
    (0..=n / 2)
        .step_by(step)
        .map(|t0| {
            let g = 2.0 * correlation_samples(&x[t0..]);
            (t0, (n - t0) as f64 / g)
        })
        .fold((0, f64::NEG_INFINITY), |best, (t0, neff)| {
            if neff > best.1 {
                (t0, neff)
            } else {
                best
            }
        })
        .0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::ar1;

    /// x(k) = 1 − e^(−k/T) under AR(1) noise of standard deviation `noise`.
    fn approach(n: usize, relax: f64, noise: f64, seed: u64) -> Vec<f64> {
        ar1(n, 0.7, seed)
            .iter()
            .enumerate()
            .map(|(k, e)| 1.0 - (-(k as f64) / relax).exp() + noise * e)
            .collect()
    }

    #[test]
    fn mser_cuts_an_exponential_transient_after_a_few_relaxation_times() {
        // With the noise at 5 % of the jump, the bias of the mean stays below the noise's
        // error once e^(−t/T) < 0.05/√(n_eff): MSER cuts at 2–6 T (T = 400 samples) in
        // each of 20 series.
        for seed in 0..20 {
            let d = mser(&approach(8_000, 400.0, 0.05, seed), MSER_BATCH).expect("found");
            assert!((800..2_400).contains(&d), "seed {seed}: cut at {d}");
        }
    }

    #[test]
    fn mser_keeps_all_of_pure_noise_most_of_the_time() {
        // Stationary noise has no transient: the cut lies in the first tenth of the series
        // in at least 90 of 100 series (it lands later when an early excursion happens to
        // lift the full mean's scatter; measured: 96 of 100).
        let early = (0..100)
            .filter(|&s| mser(&ar1(4_000, 0.7, 1_000 + s), MSER_BATCH).is_some_and(|d| d < 400))
            .count();
        assert!(early >= 90, "{early} of 100 cut in the first tenth");
    }

    #[test]
    fn mser_refuses_a_series_that_drifts_to_its_end() {
        // A steady climb (10 noise σ over the series) never settles: the minimum lies in
        // the second half, and MSER says the transient is not over.
        let x: Vec<f64> = ar1(4_000, 0.7, 7)
            .iter()
            .enumerate()
            .map(|(k, e)| k as f64 / 400.0 + e)
            .collect();
        assert_eq!(mser(&x, MSER_BATCH), None);
    }

    #[test]
    fn mser_finds_a_step() {
        // A step of 20 noise σ at sample 1 500: the cut falls within a batch or two of it.
        let x: Vec<f64> = ar1(6_000, 0.5, 9)
            .iter()
            .enumerate()
            .map(|(k, e)| if k < 1_500 { 20.0 + e } else { *e })
            .collect();
        let d = mser(&x, MSER_BATCH).expect("found");
        assert!((1_495..1_515).contains(&d), "cut at {d}");
    }

    #[test]
    fn effective_samples_agree_with_mser_on_a_clear_transient() {
        let x = approach(8_000, 400.0, 0.05, 3);
        let (a, b) = (
            mser(&x, MSER_BATCH).unwrap(),
            max_effective_samples(&x, 200),
        );
        assert!(a.abs_diff(b) < 800, "MSER {a}, N_eff {b}");
    }

    #[test]
    fn short_series_have_no_truncation() {
        assert_eq!(mser(&[1.0; 19], MSER_BATCH), None);
        assert_eq!(mser(&[1.0; 20], MSER_BATCH), Some(0));
    }
}
