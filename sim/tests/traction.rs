//! The base traction reaches the file: every energy sample of a run carries it.

mod common;

use chute_formats::{EndReason, TrajectoryReader};

#[test]
fn energy_samples_carry_the_base_traction() {
    // 64 spheres on the 26° chute for 40,000 steps, energy every 0.1 time units: they land on the
    // base and bounce along it.
    let text = common::small_scene(1.0, 64, 3.0, 26.0, 40_000, "energy_interval = 0.1");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.mcap");
    let s = common::run_text(&text, None, &out);
    assert_eq!(s.reason, EndReason::Completed, "{:?}", s.error);
    let samples = TrajectoryReader::open(&out).unwrap().energy().unwrap();
    assert!(samples.len() >= 10, "{} energy samples", samples.len());
    let tractions: Vec<[f64; 3]> = samples
        .iter()
        .map(|e| {
            e.base_traction
                .expect("every 1.1 energy sample has a traction")
        })
        .collect();
    assert!(tractions.iter().flatten().all(|x| x.is_finite()));
    // The base pushes up on the flow (F_y of the flow on the base is downwards) at the end.
    // The flow bounces on the base: some samples catch it pushing down on it.
    assert!(
        tractions.iter().any(|t| t[1] < 0.0),
        "no sample saw the flow on the base: {tractions:?}"
    );
}
