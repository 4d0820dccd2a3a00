//! `GpuEngine::stage_times`: the timestamps leave the trajectory untouched and account for
//! every stage of every step.

mod common;

use chute_model::engine::Engine;
use chute_model::testing::dense_packing;
use common::gpu;

/// A timed call gives bitwise the state of an untimed one, and each stage ran as often as
/// the pipeline dispatches it: every step's kick-drift and rebuild check, the inner force
/// evaluations of all steps but the last, and the end-of-call stages once.
#[test]
fn timed_call_matches_untimed_and_counts_every_stage() {
    let mut scene = dense_packing(200, 3.0, true, 4);
    // Agitated (as in engine.rs) so that the call has contacts, springs and rebuilds.
    for v in &mut scene.initial.velocities {
        *v *= 60.0;
    }
    let scene = scene.validate().unwrap();
    let steps = 150;
    let mut plain = gpu(&scene);
    plain.step(steps, false).unwrap();
    let mut timed = gpu(&scene);
    let times = timed.stage_times(steps).unwrap();
    assert!(
        timed.rebuild_count() > 1,
        "the call should rebuild the lists"
    );
    assert_eq!(
        plain.state(),
        timed.state(),
        "timestamps changed the trajectory"
    );
    let runs = |stage: &str| {
        times
            .iter()
            .find(|t| t.stage == stage)
            .unwrap_or_else(|| panic!("no time for stage {stage}: {times:?}"))
            .runs
    };
    let every_step = steps as usize;
    for stage in ["kick_drift", "decide", "cell list", "neighbour list"] {
        assert_eq!(runs(stage), every_step, "{stage}");
    }
    assert_eq!(runs("forces"), every_step - 1);
    for stage in ["forces (last step)", "traction", "kick"] {
        assert_eq!(runs(stage), 1, "{stage}");
    }
    assert!(times
        .iter()
        .all(|t| t.seconds > 0.0 && t.median_seconds > 0.0));
}
