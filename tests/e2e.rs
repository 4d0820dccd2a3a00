//! End-to-end: `chute-sim` settles a bed into a trajectory file, `chute-cg` reads the file
//! and the coarse-grained stress balances the weight of the material above (SPEC §5: a
//! static bed satisfies σ_yy(y) = g cos θ ∫_y^∞ ρ dy').

use chute_cg::{Params, Profiler};
use chute_sim::config::RunConfig;
use chute_sim::run::{make_engine, run, RunOptions};
use chute_sim::setup::build_scene;

/// A level box (θ = 0) of spheres that falls onto the rough base and comes to rest.
const STATIC_BED: &str = r#"
title = "e2e: static bed of spheres"
seed = 7
inclination_deg = 0.0
gravity = 1.0

[particles]
zeta = 1.0
length = 0.125
density = 2500.0
count = 240

[contact]
k_n_factor = 2e5
e_n = 0.5
kt_over_kn = 0.2857142857142857
mu = 0.5

[box]
size_in_lengths = [4.0, 24.0, 4.0]

[base]
kind = "settled"
coverage = 0.8

[run]
duration = 7.0
backend = "cpu"

[output]
particle_interval = 0.1
contact_interval = 0.1
energy_interval = 0.05
checkpoint_interval = 10.0
"#;

#[test]
fn settled_bed_stress_balances_the_weight_above() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bed.mcap");
    let cfg = RunConfig::parse("static-bed.toml", STATIC_BED, None).unwrap();
    let scene = build_scene(&cfg).unwrap();
    let mut engine = make_engine(cfg.backend, &scene).unwrap();
    let opts = RunOptions::new(&file, STATIC_BED.to_string());
    let summary = run(&cfg, &scene, engine.as_mut(), &opts).unwrap();
    assert_eq!(summary.reason, "completed", "{summary:?}");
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
        // 5%: the issue's tolerance; the CG with w = d/6 resolves layers, so compare the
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
