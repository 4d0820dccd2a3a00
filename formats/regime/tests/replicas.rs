//! The plateau test over replicas on synthetic flows that wander: a mean velocity with the
//! fast noise of the monitor's synthetic tests plus a slow wander (2.5 % of ⟨v_x⟩, correlation
//! time 8 time units, as 5-unit means of the 500-rod default layer show), and the base traction that the
//! momentum balance of that velocity implies.

use chute_formats::rng::SplitMix64;
use chute_formats::Regime;
use chute_regime::replicas::judge_replicas;
use chute_regime::{Drive, Sample, Settings};
use glam::DVec3;

const MASS: f64 = 400.0;
const DT: f64 = 0.05;
/// The window and drift tolerance of the reduced scenes (80 √(l/g) with l = 1/8; 5 %).
const WINDOW: f64 = 28.284;

fn drive() -> Drive {
    chute_regime::testing::chute_drive(MASS)
}

fn settings() -> Settings {
    Settings {
        window: WINDOW,
        tolerance: 0.01,
        drift_tolerance: 0.05,
        average_duration: None,
    }
}

/// A flow of `duration` whose mean velocity is `v(t)` times (1 + a slow wander of 2.5 %,
/// correlation time 8) plus fast noise (0.02, correlation time 0.5).
fn wandering_flow(duration: f64, seed: u64, v: impl Fn(f64) -> f64) -> Vec<Sample> {
    let g = drive().gravity;
    let mut rng = SplitMix64::new(seed);
    let (fast, slow) = ((-DT / 0.5f64).exp(), (-DT / 8.0f64).exp());
    let (mut e, mut w) = (0.0, rng.normal());
    let n = (duration / DT).round() as usize;
    let weight = MASS * g.length();
    (0..=n)
        .map(|k| {
            let t = k as f64 * DT;
            e = fast * e + (1.0 - fast * fast).sqrt() * rng.normal();
            let w_next = slow * w + (1.0 - slow * slow).sqrt() * rng.normal();
            let mean = |t: f64, w: f64| v(t) * (1.0 + 0.025 * w);
            // The traction that makes the mean velocity follow its wander, as the momentum
            // balance does in a real run.
            let accel = (mean(t + DT, w_next) - mean(t, w)) / DT;
            let vx = mean(t, w) + 0.02 * e;
            w = w_next;
            Sample {
                time: t,
                kinetic: 0.55 * vx * vx,
                velocity_x: vx,
                traction: Some(DVec3::new(
                    MASS * (g.x - accel) + 0.2 * weight * rng.normal(),
                    MASS * g.y + 0.2 * weight * rng.normal(),
                    0.2 * weight * rng.normal(),
                )),
            }
        })
        .collect()
}

fn replicas(k: u64, seed: u64, v: impl Fn(f64) -> f64 + Copy) -> Vec<Vec<Sample>> {
    (0..k)
        .map(|r| wandering_flow(100.0, seed * 10 + r, v))
        .collect()
}

#[test]
fn three_replicas_of_a_wandering_stationary_flow_are_steady_at_the_stated_rate() {
    // 50 sets of 3 replicas of 100 time units. Each drift test at 2σ refuses about 5 % of
    // stationary sets, MSER-5 cuts the mean series of a stationary but wandering flow
    // past the first half now and then, and a replica's own errors run low under a wander
    // this slow, so its member test at 3.5σ refuses a few more (8 of these 50 without the
    // member test, 12 with it: undetermined or relaxing, never steady by mistake): at least
    // 70 % steady (38 measured), none accelerating or
    // arrested, and the pooled ⟨v_x⟩ within 3σ of the true 2.0 wherever it is measured
    // (its error is never below the scatter of the replicas).
    let (mut steady, mut wrong, mut covered, mut measured) = (0, 0, 0, 0);
    for seed in 0..50 {
        let r = judge_replicas(&replicas(3, 100 + seed, |_| 2.0), &drive(), &settings());
        match r.verdict.regime {
            Regime::Steady => steady += 1,
            Regime::Accelerating | Regime::Arrested => wrong += 1,
            _ => {}
        }
        if let Some(st) = r.verdict.statistics.as_ref() {
            let v = st.mean_velocity_x;
            measured += 1;
            covered += usize::from((v.value - 2.0).abs() <= 3.0 * v.error);
        }
    }
    assert!(
        steady >= 35 && wrong == 0,
        "{steady} steady, {wrong} wrong of 50"
    );
    // The scatter of three values has two degrees of freedom: a 3σ interval of Student's t
    // with 2 of them covers 90 %, and the replicas' own errors as a floor raise that.
    assert!(
        covered * 100 >= 90 * measured,
        "⟨v_x⟩ within 3σ in {covered} of {measured}"
    );
}

#[test]
fn replicas_that_drift_together_are_refused() {
    // All three replicas gain 8 % per window (the relaxation a balance-only verdict let
    // through): refused in at least 45 of 50 sets, and never called accelerating (the
    // balance holds to 1 % of g sin θ).
    let mut refused = 0;
    for seed in 0..50 {
        let drifting = |t: f64| 2.0 * (1.0 + 0.08 * t / WINDOW);
        let r = judge_replicas(&replicas(3, 500 + seed, drifting), &drive(), &settings());
        refused += usize::from(r.verdict.regime != Regime::Steady);
    }
    assert!(refused >= 45, "{refused} of 50 drifting sets refused");
}

#[test]
fn a_replica_that_declines_while_the_others_hold_is_not_steady() {
    // Two stationary replicas and one losing 11 % of ⟨v_x⟩ over its 100 time units, as
    // seed 3 of the reduced ζ = 1.3 layer at 32° did: their mean barely drifts and the
    // scatter of the three drifts is wide, so the pooled drift alone passes. The decline
    // counts as its own wander unless its noise is measured about the fitted line; on the
    // residuals it is a drift of about 10σ. Here, under the synthetic wander (stronger and
    // slower than that layer's), the decline is about 3σ of a replica's wander over the
    // run: refused in 36 of 50 sets, against 26 without the member test; at least 32.
    let mut refused = 0;
    for seed in 0..50 {
        let mut runs = replicas(2, 1_300 + seed, |_| 2.0);
        runs.push(wandering_flow(100.0, 1_700 + seed, |t| {
            2.0 * (1.0 - 0.11 * t / 100.0)
        }));
        let r = judge_replicas(&runs, &drive(), &settings());
        refused += usize::from(r.verdict.regime != Regime::Steady);
    }
    assert!(
        refused >= 32,
        "{refused} of 50 sets with a declining replica refused"
    );
}

#[test]
fn a_replica_still_in_its_transient_makes_the_set_relaxing_and_too_short_a_stretch_undetermined() {
    let mut runs = replicas(2, 900, |_| 2.0);
    // The third climbs from 1.0 to its plateau with a relaxation time of 30: its transient
    // has not ended in the first half of 100 time units, nor has the mean's.
    runs.push(wandering_flow(100.0, 903, |t| 2.0 - (-t / 30.0).exp()));
    let r = judge_replicas(&runs, &drive(), &settings());
    assert_eq!(r.verdict.regime, Regime::Relaxing, "{}", r.verdict.detail);
    assert!(
        r.verdict.detail.contains("replicas' mean"),
        "{}",
        r.verdict.detail
    );

    let short: Vec<Vec<Sample>> = (0..3)
        .map(|k| wandering_flow(50.0, 950 + k, |_| 2.0))
        .collect();
    let r = judge_replicas(&short, &drive(), &settings());
    assert_eq!(
        r.verdict.regime,
        Regime::Undetermined,
        "{}",
        r.verdict.detail
    );
    assert!(
        r.verdict.detail.contains("shorter than 2 windows"),
        "{}",
        r.verdict.detail
    );
    assert_eq!(
        judge_replicas(&short[..1], &drive(), &settings())
            .verdict
            .regime,
        Regime::Undetermined
    );
}
