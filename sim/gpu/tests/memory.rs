//! Long runs in bounded memory: the host process must not grow with the step count (wgpu's
//! indirect-dispatch validation once grew it by ~0.33 MB per step on llvmpipe, until the
//! 50k-step resume test exhausted the machine's memory and stalled).

mod common;

use chute_model::engine::Engine;
use chute_model::testing::dense_packing;

/// Resident set size of this process in MB (Linux).
#[cfg(target_os = "linux")]
fn resident_mb() -> f64 {
    let statm = std::fs::read_to_string("/proc/self/statm").expect("/proc/self/statm");
    let pages: f64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .expect("resident pages in /proc/self/statm");
    pages * 4096.0 / 1e6
}

#[test]
#[cfg(target_os = "linux")]
fn memory_stays_bounded_over_many_steps() {
    let scene = dense_packing(64, 1.5, true, 1).validate().unwrap();
    let mut engine = common::gpu(&scene);
    // Warm-up: pipelines, staging buffers and allocator pools reach their working size.
    engine.step(500, false).unwrap();
    let before = resident_mb();
    // 2000 steps in calls of 500 with checkpoint reloads between them, as `chute-sim run`
    // does: the leak grew the process by ~660 MB over this; a bounded engine stays within
    // allocator noise (a few MB), so 50 MB separates the two with margin either way.
    for _ in 0..4 {
        engine.step(500, false).unwrap();
        let state = engine.state();
        engine.set_state(&state);
    }
    assert_eq!(engine.state().step, 2500);
    let growth = resident_mb() - before;
    assert!(
        growth < 50.0,
        "the process grew by {growth:.0} MB over 2000 steps"
    );
}
