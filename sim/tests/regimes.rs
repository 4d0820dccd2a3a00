//! Flow regimes on small chutes of frictional spheres (model.md §7): a steep chute accelerates,
//! a shallow one arrests. The fast pair runs in CI; the `#[ignore]`d pair repeats it on the
//! reduced ζ = 1.01 scene (the default scene's depth) over a longer run
//! (`cargo test --release -p chute-sim --test regimes -- --ignored`: 28 s and 34 s
//! measured on two cores, 24 December).

mod common;

use chute_formats::{EndReason, Regime, TrajectoryReader};
use chute_sim::config::RunLength;

/// Runs `text` for `duration` and returns the regime stored in the file's RunEnd.
fn regime_of(text: &str, duration: f64) -> (Regime, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.mcap");
    let s = common::run_text(text, Some(RunLength::Duration(duration)), &out);
    assert_eq!(s.reason, EndReason::Completed, "{:?}", s.error);
    let end = TrajectoryReader::open(&out)
        .unwrap()
        .run_end()
        .unwrap()
        .unwrap();
    // The verdict printed and the one stored agree.
    assert_eq!(end.regime, s.regime);
    (end.regime, end.regime_detail)
}

/// 96 spheres of diameter l (about seven layers) over a settled base of spheres of the same
/// size, with energy samples every 0.02 time units.
fn spheres(theta: f64) -> String {
    common::small_scene(
        1.0,
        96,
        3.0,
        theta,
        1,
        "energy_interval = 0.02\nparticle_interval = 1.0",
    )
}

#[test]
fn steep_chute_of_spheres_accelerates() {
    // 40° is far above the angle of repose of frictional spheres (≈ 22–25° for μ = 0.5 on
    // a rough base): gravity beats the basal friction and KE grows ∝ t².
    let (regime, detail) = regime_of(&spheres(40.0), 4.0);
    assert_eq!(regime, Regime::Accelerating, "{detail}");
}

#[test]
fn shallow_chute_of_spheres_arrests() {
    // 12° is far below it: the layer lands, slides briefly and stops within a few units
    // (the last half of 8 units is the judged window: 5 blocks of 5 correlation times).
    let (regime, detail) = regime_of(&spheres(12.0), 8.0);
    assert_eq!(regime, Regime::Arrested, "{detail}");
}

fn reduced_spheres(theta: f64) -> String {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/reduced/zeta-1.01.toml");
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.contains("inclination_deg = 32.0"),
        "the scene's inclination moved"
    );
    text.replace(
        "inclination_deg = 32.0",
        &format!("inclination_deg = {theta}"),
    )
}

#[test]
#[ignore = "slow: about half a minute on 2 cores"]
fn reduced_table1_spheres_accelerate_when_steep() {
    // 20 time units: the judged window (the last 10, half the run) then holds the 5 blocks
    // of 5 correlation times (τ ≈ 0.3) that an acceleration's error needs.
    let (regime, detail) = regime_of(&reduced_spheres(40.0), 20.0);
    assert_eq!(regime, Regime::Accelerating, "{detail}");
}

#[test]
#[ignore = "slow: about half a minute on 2 cores"]
fn reduced_table1_spheres_arrest_when_shallow() {
    // Started with Bagnold's profile of 26° (the scene's), the layer at 12° decelerates
    // and is still creeping at t = 10 (KE 2e-4 m g l per particle, above the rest level
    // of 1e-5): 20 units let it stop.
    let (regime, detail) = regime_of(&reduced_spheres(12.0), 20.0);
    assert_eq!(regime, Regime::Arrested, "{detail}");
}
