//! The regime monitor on synthetic energy series: a flow of mass M on a 25° chute whose mean
//! velocity follows a prescribed law under correlated noise, with the base traction that the
//! momentum balance implies plus the fast noise of contact forces.

use chute_formats::rng::SplitMix64;
use chute_formats::Regime;
use chute_regime::{judge, Drive, Monitor, Sample, Settings, Verdict};
use glam::DVec3;

const MASS: f64 = 400.0;
/// Energy samples every 0.05 time units.
const DT: f64 = 0.05;

fn drive() -> Drive {
    chute_regime::testing::chute_drive(MASS)
}

/// Settings with the default tolerances and the given window.
fn settings(window: f64, average_duration: Option<f64>) -> Settings {
    Settings {
        window,
        tolerance: 0.01,
        drift_tolerance: 0.02,
        average_duration,
    }
}

/// A flow whose mean velocity is `v(t)` plus AR(1) noise of amplitude `noise` and a
/// correlation time of 0.5 (10 samples); the kinetic energy per particle is v²/2 plus a
/// granular temperature of 0.05 v², and the traction is M (g sin θ − dv/dt) with white
/// noise of 20 % of the weight per sample (the sampled contact forces of a few hundred
/// particles).
fn flow(duration: f64, noise: f64, seed: u64, v: impl Fn(f64) -> f64) -> Vec<Sample> {
    let g = drive().gravity;
    let mut rng = SplitMix64::new(seed);
    let phi = (-DT / 0.5).exp();
    let mut e = 0.0;
    let n = (duration / DT).round() as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 * DT;
            e = phi * e + (1.0 - phi * phi).sqrt() * rng.normal();
            let vx = v(t) + noise * e;
            let accel = (v(t + 1e-4) - v(t - 1e-4)) / 2e-4;
            let weight = MASS * g.length();
            let traction = DVec3::new(
                MASS * (g.x - accel) + 0.2 * weight * rng.normal(),
                MASS * g.y + 0.2 * weight * rng.normal(),
                0.2 * weight * rng.normal(),
            );
            Sample {
                time: t,
                kinetic: 0.55 * vx * vx,
                velocity_x: vx,
                traction: Some(traction),
            }
        })
        .collect()
}

fn verdict(samples: &[Sample], window: (f64, f64)) -> Verdict {
    judge(
        samples,
        window,
        &drive(),
        &settings(window.1 - window.0, None),
    )
}

/// a / (g sin θ) = `fraction`: the velocity gained per time unit.
fn creep(fraction: f64) -> f64 {
    fraction * drive().gravity.x
}

#[test]
fn steady_flow_with_noise_is_steady() {
    let s = flow(60.0, 0.02, 1, |_| 2.0);
    let v = verdict(&s, (20.0, 60.0));
    assert_eq!(v.regime, Regime::Steady, "{}", v.detail);
    let st = v.statistics.expect("statistics");
    // ⟨v_x⟩ = 2 within 3 of its errors; F_x/|F_y| = tan 25° within 3 of its errors.
    assert!((st.mean_velocity_x.value - 2.0).abs() < 3.0 * st.mean_velocity_x.error);
    let tan = 25f64.to_radians().tan();
    assert!(
        (st.traction_ratio.value - tan).abs() < 3.0 * st.traction_ratio.error,
        "{:?}",
        st.traction_ratio
    );
    // The measured correlation time is that of the velocity noise, 0.5. From 800 samples
    // (80 correlation times) the estimate scatters by √(2(2M + 1)/n) ≈ 50 % (Sokal, window
    // M ≈ 5 τ), so only a factor of two is asserted.
    assert!(
        (0.25..1.0).contains(&st.correlation_time),
        "{}",
        st.correlation_time
    );
}

#[test]
fn creep_below_the_tolerance_relaxes_and_above_it_accelerates() {
    // 0.5 % of g sin θ is within the 1 % tolerance of the balance, but over a window of 80
    // it changes ⟨v_x⟩ by 8 %: the flow balances and still drifts, so it is relaxing, not
    // steady. 3 % is beyond the balance's tolerance.
    let slow = flow(100.0, 0.02, 2, |t| 2.0 + creep(0.005) * t);
    let v = verdict(&slow, (20.0, 100.0));
    assert_eq!(v.regime, Regime::Relaxing, "{}", v.detail);
    let st = v.statistics.unwrap();
    let a = st.acceleration;
    assert!((a.value - 0.005).abs() < 3.0 * a.error, "{a:?}");
    let drift = st.plateau.unwrap().velocity_drift;
    let expected = creep(0.005) * 80.0 / (2.0 + creep(0.005) * 60.0);
    assert!(
        (drift.value - expected).abs() < 3.0 * drift.error,
        "{drift:?}"
    );

    let fast = flow(100.0, 0.02, 3, |t| 2.0 + creep(0.03) * t);
    let v = verdict(&fast, (20.0, 100.0));
    assert_eq!(v.regime, Regime::Accelerating, "{}", v.detail);
    let a = v.statistics.unwrap().acceleration;
    assert!((a.value - 0.03).abs() < 3.0 * a.error, "{a:?}");
}

#[test]
fn a_slow_exponential_approach_is_relaxing_with_its_plateau() {
    // The demo's case: ⟨v_x⟩ = 0.66 − 0.3 e^(−t/40) judged over t = 31..49 (window 18):
    // a/(g sin θ) ≈ 0.65 % (balanced), but ⟨v_x⟩ rises by about 9 % across the window.
    // The verdict is relaxing; the fit over the last three windows finds v∞ = 0.66 within
    // 3 of its errors, and says the run is steady only well after t = 49.
    for seed in 0..5 {
        let s = flow(49.0, 0.005, 40 + seed, |t| 0.66 - 0.3 * (-t / 40.0).exp());
        let v = verdict(&s, (31.0, 49.0));
        assert_eq!(v.regime, Regime::Relaxing, "{}", v.detail);
        let p = v.statistics.unwrap().plateau.unwrap();
        let fit = p.approach.expect("fit determined");
        assert!(
            (fit.plateau.value - 0.66).abs() < 3.0 * fit.plateau.error,
            "seed {seed}: {fit:?}"
        );
        // Half the 2 % tolerance over a window of 18: 0.3 e^(−s/40) (1 − e^(−18/40)) ≤
        // 0.0066 at s ≥ 112, so steady by about 130 (the fit's T, from three windows of
        // a slow approach, is uncertain by tens of per cent: a wide range).
        assert!((80.0..200.0).contains(&fit.steady_by), "{fit:?}");
    }
}

#[test]
fn a_step_inside_the_window_is_not_steady() {
    // ⟨v_x⟩ jumps from 1.6 to 2 at t = 40 (a layer that suddenly dilates), judged over
    // 20..60: the transient ends after the window starts.
    let s = flow(60.0, 0.02, 50, |t| if t < 40.0 { 1.6 } else { 2.0 });
    let v = verdict(&s, (20.0, 60.0));
    assert_ne!(v.regime, Regime::Steady, "{}", v.detail);
    let end = chute_regime::transient_end(&s, 60.0);
    assert!(end.is_none_or(|t| t > 39.0), "{end:?}");
}

#[test]
fn drifting_windows_are_refused_and_stationary_ones_accepted_at_the_stated_rate() {
    // 100 seeds each. Stationary flows (⟨v_x⟩ = 2, noise 0.02): steady in at least 80 % of
    // the windows (each drift test refuses 5 % of stationary windows at 2σ, and the block
    // errors run ~11 % low; measured: see the assertion message), never accelerating or
    // arrested. Flows drifting 5 % per window with the balance held (a ≈ 0.24 % of
    // g sin θ): refused in at least 95 %.
    let (mut steady, mut wrong) = (0, 0);
    let mut refused = 0;
    for seed in 0..100 {
        let s = flow(60.0, 0.02, 1_000 + seed, |_| 2.0);
        match verdict(&s, (20.0, 60.0)).regime {
            Regime::Steady => steady += 1,
            Regime::Accelerating | Regime::Arrested => wrong += 1,
            _ => {}
        }
        let d = flow(60.0, 0.02, 2_000 + seed, |t| 2.0 * (1.0 + 0.05 * t / 40.0));
        if verdict(&d, (20.0, 60.0)).regime != Regime::Steady {
            refused += 1;
        }
    }
    assert!(
        steady >= 80 && wrong == 0,
        "{steady} steady, {wrong} wrong of 100"
    );
    assert!(refused >= 95, "{refused} of 100 drifting windows refused");
}

#[test]
fn uniform_acceleration_accelerates() {
    // The free slide of a frictionless layer: dv/dt = g sin θ.
    let s = flow(30.0, 0.02, 4, |t| 0.1 + creep(1.0) * t);
    let v = verdict(&s, (5.0, 30.0));
    assert_eq!(v.regime, Regime::Accelerating, "{}", v.detail);
    let a = v.statistics.unwrap().acceleration;
    assert!((a.value - 1.0).abs() < 0.05, "{a:?}");
}

#[test]
fn decay_to_rest_is_arrested() {
    // A layer braking at 10 % of g sin θ until it stops at t = 30, then at rest.
    let stop = 30.0;
    let decel = |t: f64| (creep(0.1) * (stop - t)).max(0.0);
    let s = flow(60.0, 0.0, 5, decel);
    assert_eq!(verdict(&s, (35.0, 60.0)).regime, Regime::Arrested);
    // Still moving (v = 0.21 at t = 25) but stopping within a window: arrested too, with
    // the reason.
    let moving = flow(60.0, 0.005, 6, decel);
    let v = verdict(&moving, (5.0, 25.0));
    assert_eq!(v.regime, Regime::Arrested, "{}", v.detail);
    assert!(v.detail.contains("decelerating"), "{}", v.detail);

    // A run with until = "steady" stops at the first check that finds the bed at rest:
    // windows of 10 end every 2.5; the one ending at 32.5 has its last block at rest.
    let settings = settings(10.0, Some(10.0));
    let mut m = Monitor::new(drive(), settings);
    s.iter().for_each(|x| m.push(*x));
    let stop = m.stop_time().expect("stops at rest");
    assert!((30.0..=35.0).contains(&stop), "stop at {stop}");
    assert_eq!(m.finish(stop).regime, Regime::Arrested);
}

#[test]
fn a_large_burst_does_not_read_as_acceleration_or_drift() {
    // A steady flow whose velocity jumps by 50 % for about one time unit in the middle of
    // the window (an avalanche through the layer), symmetric in time: no acceleration and
    // no drift. At 25 noise σ the burst is an event the rest of the series does not
    // share, and MSER cuts it off as a transient: the window is then not called steady
    // either, which is what the standard tools say of such a series too.
    let burst = |t: f64| 2.0 * (1.0 + 0.5 * (-((t - 60.0) / 0.7).powi(2)).exp());
    let s = flow(100.0, 0.02, 7, burst);
    let v = verdict(&s, (20.0, 100.0));
    assert!(
        matches!(v.regime, Regime::Relaxing | Regime::Steady),
        "{}",
        v.detail
    );
    let st = v.statistics.unwrap();
    assert!(st.acceleration.value.abs() < 2.0 * st.acceleration.error + 0.01);
    let d = st.plateau.unwrap().velocity_drift;
    assert!(d.value.abs() < 2.0 * d.error, "{d:?}");
}

#[test]
fn unresolved_or_short_windows_are_undetermined() {
    // Noise of 1 in v over 40 time units cannot resolve 1 % of g sin θ (2σ ≈ 3 %).
    let s = flow(40.0, 1.0, 8, |_| 2.0);
    let v = verdict(&s, (0.0, 40.0));
    assert_eq!(v.regime, Regime::Undetermined, "{}", v.detail);
    assert!(v.detail.contains("not resolved"), "{}", v.detail);
    // Five samples say nothing.
    assert_eq!(verdict(&s[..5], (0.0, 1.0)).regime, Regime::Undetermined);
    // Traction that contradicts the velocity (mass leaking out of the flow, say).
    let mut wrong = flow(60.0, 0.02, 9, |_| 2.0);
    for x in &mut wrong {
        x.traction = x.traction.map(|f| f * 0.5);
    }
    let v = verdict(&wrong, (20.0, 60.0));
    assert_eq!(v.regime, Regime::Undetermined, "{}", v.detail);
    assert!(v.detail.contains("disagree"), "{}", v.detail);
}

#[test]
fn monitor_stops_after_the_averaging_window_and_records_it() {
    // A flow that settles exponentially (time constant 3) to a plateau: steady once the
    // approach is below the tolerance; the run stops average_duration after the first
    // steady window and the verdict judges the averaging window.
    let settle = |t: f64| 2.0 - 1.5 * (-t / 3.0).exp();
    let s = flow(200.0, 0.02, 10, settle);
    let settings = settings(20.0, Some(30.0));
    let mut m = Monitor::new(drive(), settings);
    let mut stop = None;
    for x in &s {
        m.push(*x);
        if let Some(t) = m.stop_time() {
            stop = Some(t);
            if x.time >= t {
                break;
            }
        }
    }
    let stop = stop.expect("found steady");
    // The slope of the approach at t: 1.5/3 e^{−t/3}, below 1 % of g sin θ (0.0042) for
    // t > 14.2, so the first window that can be steady ends near 20–35.
    assert!((45.0..70.0).contains(&stop), "stop at {stop}");
    let v = m.finish(stop);
    assert_eq!(v.regime, Regime::Steady, "{}", v.detail);
    let st = v.statistics.unwrap();
    let [from, to] = st.averaging_window.expect("averaging window");
    assert!(
        (to - stop).abs() < 1e-9 && (to - from - 30.0).abs() < 1e-9,
        "{from}..{to}"
    );
    assert!((st.steady_start.unwrap() - (from - 20.0)).abs() < 1e-9);

    // Replaying the same samples (a resumed run) reaches the same stop time.
    let mut again = Monitor::new(drive(), settings);
    s.iter()
        .take_while(|x| x.time <= stop)
        .for_each(|x| again.push(*x));
    assert_eq!(again.stop_time(), Some(stop));
}

#[test]
fn fixed_length_runs_average_from_the_start_of_the_steady_stretch() {
    let s = flow(120.0, 0.02, 11, |t| 2.0 - 1.5 * (-t / 3.0).exp());
    let settings = settings(20.0, None);
    let mut m = Monitor::new(drive(), settings);
    s.iter().for_each(|x| m.push(*x));
    assert_eq!(m.stop_time(), None);
    let v = m.finish(120.0);
    assert_eq!(v.regime, Regime::Steady, "{}", v.detail);
    let st = v.statistics.unwrap();
    let [from, to] = st.averaging_window.unwrap();
    assert_eq!(to, 120.0);
    // From the first window of the last stretch of steady ones: the approach is below the
    // tolerance after t ≈ 10; a chance undetermined window (1 in 40) may start it later.
    assert!((5.0..=100.0).contains(&from), "averaging from {from}");
}

#[test]
fn non_finite_samples_are_never_steady_and_do_not_panic() {
    // A NaN or an infinite velocity (a corrupted sample, a run that blew up between guard
    // checks) makes every statistic of the window non-finite: the verdict is undetermined,
    // not steady, and the transient search and the monitor go on without a panic.
    for bad in [f64::NAN, f64::INFINITY] {
        let mut s = flow(60.0, 0.02, 60, |_| 2.0);
        s[700].velocity_x = bad;
        s[710].kinetic = bad;
        let v = verdict(&s, (20.0, 60.0));
        assert_ne!(v.regime, Regime::Steady, "{}", v.detail);
        let mut m = Monitor::new(drive(), settings(20.0, Some(20.0)));
        s.iter().for_each(|x| m.push(*x));
        assert_ne!(m.finish(60.0).regime, Regime::Steady);
    }
}

/// The time a monitor with `until = "steady"` (averaging 20 after the first steady window)
/// stops the run of samples `s`, if it does.
fn stop_of(s: &[Sample], window: f64) -> Option<f64> {
    let mut m = Monitor::new(drive(), settings(window, Some(window)));
    for x in s {
        m.push(*x);
        if let Some(t) = m.stop_time() {
            return Some(t);
        }
    }
    None
}

#[test]
fn a_flow_that_keeps_accelerating_stops_after_two_accelerating_windows() {
    // a = 5 % of g sin θ throughout: every window from the first is accelerating, so the
    // run stops at the end of the second (t = 40 with windows of 20, checked every 5).
    let s = flow(150.0, 0.02, 21, |t| 1.0 + creep(0.05) * t);
    let stop = stop_of(&s, 20.0).expect("stops");
    assert!((stop - 40.0).abs() < 1e-6, "stop at {stop}");
    let mut m = Monitor::new(drive(), settings(20.0, Some(20.0)));
    s.iter()
        .take_while(|x| x.time <= stop)
        .for_each(|x| m.push(*x));
    assert_eq!(m.finish(stop).regime, Regime::Accelerating);
}

#[test]
fn a_relaxation_to_a_plateau_is_not_stopped_as_a_runaway() {
    // v → 2 with a time constant of 20 (one window): a/(g sin θ) = 1.5/20 e^{−t/20}/0.42,
    // 18 % at the start, below the 1 % tolerance after t ≈ 57, so the first windows
    // accelerate, each by e^{−1} less than the one before. The monitor must wait for the
    // plateau: steady, never stopped while still accelerating. (Its stops come at
    // t = 175–190; 250 units leave room for a window whose drift error just misses dtol.)
    for seed in 30..36 {
        let s = flow(250.0, 0.02, seed, |t| 2.0 - 1.5 * (-t / 20.0).exp());
        let stop = stop_of(&s, 20.0).expect("finds the plateau");
        let mut m = Monitor::new(drive(), settings(20.0, Some(20.0)));
        s.iter()
            .take_while(|x| x.time <= stop)
            .for_each(|x| m.push(*x));
        let v = m.finish(stop);
        assert_eq!(
            v.regime,
            Regime::Steady,
            "seed {seed}: stop at {stop}: {}",
            v.detail
        );
    }
}

#[test]
fn a_balanced_layer_at_zero_inclination_is_arrested_not_steady() {
    // A horizontal layer, balanced to any tolerance: a constant small ⟨v_x⟩ and granular
    // temperature, the base carrying the weight. It used to be called steady, though
    // nothing drives a flow at θ = 0 (the layer of such a run is settling).
    let flat = Drive {
        gravity: DVec3::new(0.0, -1.0, 0.0),
        ..drive()
    };
    let mut rng = SplitMix64::new(7);
    let samples: Vec<Sample> = (0..=1200)
        .map(|k| {
            let t = k as f64 * DT;
            let weight = MASS;
            Sample {
                time: t,
                kinetic: 0.01 * (1.0 + 0.02 * rng.normal()),
                velocity_x: 0.05 + 1e-3 * rng.normal(),
                traction: Some(DVec3::new(
                    0.2 * weight * rng.normal(),
                    -weight + 0.2 * weight * rng.normal(),
                    0.2 * weight * rng.normal(),
                )),
            }
        })
        .collect();
    let v = judge(&samples, (20.0, 60.0), &flat, &settings(40.0, None));
    assert_eq!(v.regime, Regime::Arrested, "{}", v.detail);
    assert!(
        v.detail.contains("no downslope drive at θ = 0"),
        "{}",
        v.detail
    );
}
