//! The regime classifier on synthetic kinetic-energy series (SPEC §7).

use chute_formats::Regime;
use chute_sim::regime::classify;
use chute_sim::rng::SplitMix64;

/// m g l of the synthetic particle.
const SCALE: f64 = 1.0;

fn series(mut f: impl FnMut(f64) -> f64) -> (Vec<f64>, Vec<f64>) {
    let t: Vec<f64> = (0..200).map(|k| k as f64 * 0.1).collect();
    let e = t.iter().map(|&t| f(t)).collect();
    (t, e)
}

#[test]
fn plateau_with_noise_is_steady() {
    let mut rng = SplitMix64::new(5);
    // Transient rise then a plateau at 0.5 with ±5 % white noise (a few hundred particles).
    let (t, e) = series(|t| 0.5 * (1.0 - (-t).exp()) * (1.0 + 0.1 * (rng.uniform() - 0.5)));
    let v = classify(&t, &e, SCALE);
    assert_eq!(v.regime, Regime::Steady, "{}", v.detail);
    assert!(v.log_change.abs() < 0.05, "{}", v.detail);
}

#[test]
fn uniform_acceleration_is_accelerating() {
    // v ∝ t: KE ∝ t², ln KE grows by 2 ln 1.5 = 0.81 over the last third.
    let (t, e) = series(|t| 0.01 * (1.0 + t * t));
    let v = classify(&t, &e, SCALE);
    assert_eq!(v.regime, Regime::Accelerating, "{}", v.detail);
    assert!((v.log_change - 0.8).abs() < 0.1, "{}", v.detail);
}

#[test]
fn slow_linear_growth_still_accelerates() {
    // KE growing linearly from 1 to 5 over the run: +36 % over the last third.
    let (t, e) = series(|t| 1.0 + 0.2 * t);
    assert_eq!(classify(&t, &e, SCALE).regime, Regime::Accelerating);
}

#[test]
fn decay_to_rest_is_arrested() {
    // Exponential decay with time constant 2: KE falls by e^(−3.3) over the last third.
    let (t, e) = series(|t| (-t / 2.0).exp());
    let v = classify(&t, &e, SCALE);
    assert_eq!(v.regime, Regime::Arrested, "{}", v.detail);
    // A bed exactly at rest (KE = 0) is arrested too, without a NaN.
    let (t, e) = series(|t| if t < 5.0 { 1.0 } else { 0.0 });
    let v = classify(&t, &e, SCALE);
    assert_eq!(v.regime, Regime::Arrested, "{}", v.detail);
    assert!(v.log_change.is_finite());
}

#[test]
fn tiny_vibrations_are_arrested() {
    // Level below 1e-5 m g l with noise that would look "steady" by slope alone.
    let mut rng = SplitMix64::new(9);
    let (t, e) = series(|_| 1e-7 * (1.0 + 0.1 * rng.uniform()));
    assert_eq!(classify(&t, &e, SCALE).regime, Regime::Arrested);
}

#[test]
fn short_or_slowly_decaying_series_is_undetermined() {
    let t = [0.0, 0.1, 0.2];
    let e = [1.0, 1.0, 1.0];
    assert_eq!(classify(&t, &e, SCALE).regime, Regime::Undetermined);
    assert_eq!(classify(&[], &[], SCALE).regime, Regime::Undetermined);
    // −30 % over the last third: neither steady nor arrested yet.
    let (t, e) = series(|t| (-0.054 * t).exp());
    assert_eq!(classify(&t, &e, SCALE).regime, Regime::Undetermined);
}

#[test]
fn mean_acceleration_is_the_slope_of_the_last_third() {
    use chute_sim::regime::mean_acceleration;
    let mut rng = SplitMix64::new(9);
    // A fast rise that ends at t = 10, then a creep of 0.004 per time unit (1% of g sin θ
    // at 27.5°) with ±0.01 noise: only the creep of t ≥ 13.3 enters. The least-squares
    // slope of 67 samples over 6.6 time units with noise of amplitude 0.01 has a standard
    // error of about 3.7e-4, so 1e-3 is nearly 3 of them.
    let (t, v) = series(|t| {
        let creep = 0.3 + 0.004 * t;
        let ramp = if t < 10.0 { creep * t / 10.0 } else { creep };
        ramp + 0.02 * (rng.uniform() - 0.5)
    });
    let a = mean_acceleration(&t, &v).expect("enough samples");
    assert!((a - 0.004).abs() < 1e-3, "a = {a}");
    // A plateau has none; too short a series says nothing.
    let (t, v) = series(|_| 0.5);
    assert!(mean_acceleration(&t, &v).unwrap().abs() < 1e-12);
    assert_eq!(mean_acceleration(&t[..10], &v[..10]), None);
}
