//! End-to-end: `chute-sim` settles a bed into a trajectory file, `chute-cg` reads the file
//! and the coarse-grained stress balances the weight of the material above (model.md §5: a
//! static bed satisfies σ_yy(y) = g cos θ ∫_y^∞ ρ dy').

use chute_cg::{Params, Profiler};
use chute_formats::{EndReason, Regime};
use chute_sim::config::RunConfig;
use chute_sim::judge;
use chute_sim::run::{make_engine, run, RunOptions, RunSummary};
use chute_sim::setup::{build_scene, default_cache_dir};

/// A level box (θ = 0) of spheres that falls onto the rough base and comes to rest.
const STATIC_BED: &str = include_str!("scenes/static-bed.toml");

/// Runs scene `text` (named `name` in errors) into `file` as `chute-sim run` does.
fn run_scene(name: &str, text: &str, file: &std::path::Path) -> (RunConfig, RunSummary) {
    let cfg = RunConfig::parse(name, text, None).unwrap();
    let scene = build_scene(&cfg, default_cache_dir().as_deref()).unwrap();
    let mut engine = make_engine(cfg.backend, &scene).unwrap();
    let opts = RunOptions::new(file, text.to_string());
    let summary = run(&cfg, &scene, engine.as_mut(), &opts).unwrap();
    (cfg, summary)
}

#[test]
fn settled_bed_stress_balances_the_weight_above() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bed.mcap");
    let (cfg, summary) = run_scene("static-bed.toml", STATIC_BED, &file);
    assert_eq!(summary.reason, EndReason::Completed, "{summary:?}");
    // At rest: kinetic energy per particle far below the potential energy of one diameter.
    let m = cfg.particle_mass();
    assert!(
        summary.kinetic_energy_per_particle < 1e-3 * m * 1.0 * 0.125,
        "bed not at rest: KE/particle {}",
        summary.kinetic_energy_per_particle
    );

    let w = 0.02;
    let params = Params {
        widths: vec![w],
        t_min: Some(5.0),
        ..Params::default()
    };
    let profiles = Profiler::new(params).quiet(true).run(&[&file]).unwrap();
    assert!(profiles.frames >= 15, "frames used: {}", profiles.frames);
    let rows = &profiles.widths[0].rows;
    let dy = profiles.widths[0].grid.spacing;
    let g = 1.0;
    // Weight per area above y, from the CG density itself: g ∫_y^∞ ρ dy' (trapezoid).
    let mut above = vec![0.0; rows.len()];
    for k in (0..rows.len() - 1).rev() {
        above[k] = above[k + 1] + 0.5 * (rows[k].density + rows[k + 1].density) * dy;
    }
    let peak = rows.iter().map(|r| r.density).fold(0.0, f64::max);
    // The bulk: well above the base (y > 2 d) and with at least 3 particle layers above.
    let d = 0.125;
    let top_weight = above[0];
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (k, row) in rows.iter().enumerate() {
        if row.y < 2.0 * d || above[k] < 0.25 * top_weight || row.density < 0.5 * peak {
            continue;
        }
        let sigma = row.total_stress.expect("stress where there is mass");
        let sigma_yy = sigma[4];
        let expected = g * above[k];
        // 5%: the tolerance; the CG with w = d/6 resolves layers, so compare the
        // balance at each grid point of the bulk.
        assert!(
            (sigma_yy - expected).abs() < 0.05 * expected,
            "y = {:.4}: σ_yy = {sigma_yy:.4}, g∫ρ = {expected:.4}",
            row.y
        );
        worst = worst.max((sigma_yy - expected).abs() / expected);
        checked += 1;
    }
    eprintln!("bulk points checked: {checked}, worst relative error of the balance: {worst:.4}");
    assert!(checked >= 10, "too few bulk points checked: {checked}");
}

/// A thin layer of spheres (about 4.5 diameters of 320 spheres in an 8 d × 8 d cell) at 27°,
/// run until steady: windows of 16 time units (45 √(d/g)), a 2 % tolerance on a and 10 % per
/// window on the drifts, so that it settles within a CI run. Measured: its stresses
/// balance from t ≈ 2, but ⟨v_x⟩ falls from 0.24 to 0.19 by t ≈ 36 (windows relaxing) and
/// then wanders by about ±10 % per window (errors of 7–10 % with the wander counted, so a
/// tighter drift tolerance is not resolved in 100 time units); steady over 52–84, stopped
/// at t = 84, 90 s on one core.
const THIN_STEADY: &str = include_str!("scenes/thin-steady.toml");

#[test]
fn thin_layer_runs_until_steady_and_cg_averages_its_window() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("thin.mcap");
    let (cfg, summary) = run_scene("thin-steady.toml", THIN_STEADY, &file);
    assert_eq!(summary.regime, Regime::Steady, "{}", summary.regime_detail);
    // It stopped before max_duration, average_duration after its first steady window.
    assert!(summary.time < 99.0, "ran to t = {}", summary.time);
    let st = summary.regime_statistics.expect("statistics");
    let [from, to] = st.averaging_window.expect("averaging window");
    assert!(
        (to - summary.time).abs() < 1e-6 && to - from >= 16.0 - 1e-6,
        "{from}..{to}"
    );
    assert!(st.steady_start.unwrap() <= from - 16.0 + 1e-9);
    // The stored end record says the same.
    let end = chute_formats::TrajectoryReader::open(&file)
        .unwrap()
        .run_end()
        .unwrap()
        .unwrap();
    assert_eq!(end.statistics.as_ref(), Some(&st));
    // `chute-sim judge` replays the samples to the same stop and the same statistics.
    let replay = judge::replay(&file, &judge::Overrides::default()).unwrap();
    assert_eq!(replay.stop, Some(summary.time));
    assert_eq!(replay.verdict.statistics.as_ref(), Some(&st));
    // The plateau test refused windows that balanced but still drifted, and accepted a
    // later one: before the first steady check there is a check whose |a| + 2σ is within
    // the tolerance and whose verdict is relaxing.
    let first_steady = replay
        .checks
        .iter()
        .position(|c| c.verdict.regime == chute_formats::Regime::Steady)
        .expect("a steady check");
    let balanced_but_drifting = replay.checks[..first_steady].iter().find(|c| {
        let Some(s) = c.verdict.statistics.as_ref() else {
            return false;
        };
        s.acceleration.value.abs() + 2.0 * s.acceleration.error <= cfg.monitor.tolerance
            && c.verdict.regime == chute_formats::Regime::Relaxing
    });
    assert!(
        balanced_but_drifting.is_some(),
        "no balanced window was refused before t = {:?}",
        replay.checks[first_steady].window
    );
    // The judged window passes the plateau test: the transient ended before it, and both
    // drifts lie within 2σ of zero and within the tolerance.
    let p = st.plateau.expect("plateau test");
    assert!(p.transient_end.is_some_and(|t| t <= st.window[0]), "{p:?}");
    for d in [p.velocity_drift, p.kinetic_energy_drift] {
        assert!(
            d.value.abs() <= 2.0 * d.error && d.value.abs() <= p.drift_tolerance,
            "{p:?}"
        );
    }
    // A tolerance of half the error of a resolved above cannot be met: steady needs
    // |a| + 2σ' ≤ σ/2, so σ' ≤ σ/4, and no window of this file is 16 times longer than
    // the judged one (errors fall as the square root of the length): no stop.
    let strict = judge::Overrides {
        tolerance: Some(st.acceleration.error / 2.0),
        ..Default::default()
    };
    let replay = judge::replay(&file, &strict).unwrap();
    assert_eq!(replay.stop, None, "{}", replay.verdict.detail);
    assert_ne!(replay.verdict.regime, chute_formats::Regime::Steady);

    // Momentum balance at the base: F_x/|F_y| = tan θ (1 − a/(g sin θ)) in a window whose
    // |a| is within the 2 % tolerance, so within 2 % plus 3 standard errors.
    let tan = cfg.inclination_deg.to_radians().tan();
    let ratio = st.traction_ratio;
    assert!(
        (ratio.value / tan - 1.0).abs() <= 0.02 + 3.0 * ratio.error / tan,
        "F_x/|F_y| = {} ± {} against tan θ = {tan}",
        ratio.value,
        ratio.error
    );

    // chute-cg averages over the recorded window by default.
    let params = Params {
        widths: vec![0.06],
        direct_pass: false,
        ..Params::default()
    };
    let profiles = Profiler::new(params).quiet(true).run(&[&file]).unwrap();
    assert_eq!(profiles.inputs[0].steady_window, Some((from, to)));
    let frame_interval = cfg.cadence.particles as f64 * cfg.physics.dt;
    let expected_frames = ((to - from) / frame_interval).floor() as u64 + 1;
    assert!(
        profiles.frames.abs_diff(expected_frames) <= 1,
        "{} frames used, {expected_frames} in the window",
        profiles.frames
    );
    // And its bulk stress ratio is tan θ (1 − a/(g sin θ)) ≈ tan θ. The stress is averaged
    // over the frames of the window (one each 0.25 time units) of an agitated 4.5 d layer,
    // whose stress
    // at an instant is far from its mean: σ_yy over 2-unit blocks (8 frames) is 0.75–1.27 ×
    // g cos θ times the mass above (measured in one run), though the layer neither rises
    // nor sinks.
    // So the ratio is compared with its own sampling error: the mean over the bulk points
    // of |σ_xy/σ_yy| in 4 blocks of the window (each 6 correlation times long), whose mean
    // must lie within 2 % (the tolerance on a) plus 3 standard errors of tan θ. Measured
    // (8-unit windows, before the plateau test) 0.523 ± 0.021 against tan θ = 0.510; a
    // contact law that differed at round-off gave
    // 0.45 ± 0.03, and over its window as one bulk points 4–15 % below tan θ: one set of
    // frames is not a measurement.
    let rows = &profiles.widths[0].rows;
    let peak = rows.iter().map(|r| r.density).fold(0.0, f64::max);
    let dense: Vec<_> = rows.iter().filter(|r| r.density > 0.5 * peak).collect();
    let (lo, hi) = (dense[0].y, dense[dense.len() - 1].y);
    let bulk = |y: f64| y >= lo + 0.25 * (hi - lo) && y <= lo + 0.75 * (hi - lo);
    assert!(
        dense.iter().filter(|r| bulk(r.y)).count() >= 3,
        "too few bulk points"
    );
    let blocks = 4;
    let ratios: Vec<f64> = (0..blocks)
        .map(|b| {
            let edge = |k: usize| from + (to - from) * k as f64 / blocks as f64;
            let params = Params {
                widths: vec![0.06],
                direct_pass: false,
                t_min: Some(edge(b)),
                t_max: Some(edge(b + 1)),
                ..Params::default()
            };
            let p = Profiler::new(params).quiet(true).run(&[&file]).unwrap();
            let q: Vec<f64> = p.widths[0]
                .rows
                .iter()
                .filter(|r| bulk(r.y))
                .map(|r| {
                    let s = r.total_stress.expect("stress");
                    (s[1] / s[4]).abs()
                })
                .collect();
            q.iter().sum::<f64>() / q.len() as f64
        })
        .collect();
    let mean = ratios.iter().sum::<f64>() / blocks as f64;
    let spread = ratios.iter().map(|q| (q - mean).powi(2)).sum::<f64>() / (blocks - 1) as f64;
    let error = (spread / blocks as f64).sqrt();
    eprintln!("bulk |σ_xy/σ_yy| by block {ratios:?}: {mean} ± {error}, tan θ = {tan}");
    assert!(
        (mean - tan).abs() <= 0.02 * tan + 3.0 * error,
        "bulk |σ_xy/σ_yy| = {mean} ± {error} against tan θ = {tan}"
    );
}
