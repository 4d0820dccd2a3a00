//! Resume: a run continued from its checkpoint into a part file reproduces the
//! uninterrupted run bit for bit on the same engine, tangential springs included, on the
//! CPU engine and on the GPU engine (llvmpipe in CI).

mod common;

use chute_formats::{EndReason, TimeWindow, TrajectoryReader};
use chute_sim::config::{Backend, RunConfig, RunLength};
use chute_sim::resume;
use chute_sim::run::{make_engine, run, RunOptions};

#[test]
fn resumed_run_is_bit_identical() {
    check_bit_identical_resume(Backend::Cpu);
}

#[test]
fn resumed_gpu_run_is_bit_identical() {
    check_bit_identical_resume(Backend::Gpu);
}

fn check_bit_identical_resume(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    // 64 rods inserted right above the base: by step 40000 many rest on it and on each other.
    let probe = common::small_scene(1.5, 64, 3.0, 26.0, 1, "");
    let dt = RunConfig::parse("p", &probe, None).unwrap().physics.dt;
    let output = format!(
        "particle_interval = {}\ncontact_interval = {}\nenergy_interval = {}\ncheckpoint_interval = {}",
        2000.0 * dt,
        4000.0 * dt,
        500.0 * dt,
        10_000.0 * dt
    );
    let backend_name = if backend == Backend::Gpu {
        "gpu"
    } else {
        "cpu"
    };
    let text = common::small_scene(1.5, 64, 3.0, 26.0, 40_000, &output).replace(
        "backend = \"cpu\"",
        &format!("backend = \"{backend_name}\""),
    ) + "\n[insert]\ngap = 0.0\n";

    let whole = dir.path().join("whole.mcap");
    common::run_text(&text, Some(RunLength::Steps(50_000)), &whole);

    // The same run stopped at step 40000, then resumed to 50000.
    let first = dir.path().join("run.mcap");
    let s = common::run_text(&text, None, &first);
    assert_eq!(s.step, 40_000);
    let point = resume::prepare(&first, None, Some(RunLength::Steps(50_000)), None).unwrap();
    assert_eq!(point.output, dir.path().join("run.part1.mcap"));
    assert_eq!(point.checkpoint.step, 40_000);
    assert!(
        !point.checkpoint.tangential_springs.is_empty(),
        "no open contacts at the checkpoint: the test would not exercise the springs"
    );
    assert_eq!(point.backend, backend);
    let mut engine = make_engine(backend, &point.scene).unwrap();
    let mut opts = RunOptions::new(&point.output, point.scene_text.clone());
    opts.run_id = point.run_id;
    opts.part = point.part;
    opts.warnings = false;
    let summary = run(&point.config, &point.scene, engine.as_mut(), &opts).unwrap();
    assert_eq!(
        (summary.step, summary.reason),
        (50_000, EndReason::Completed)
    );

    let a = TrajectoryReader::open(&whole).unwrap();
    let b = TrajectoryReader::open(&point.output).unwrap();
    assert_eq!(b.header().part, 1);
    assert_eq!(
        b.header().run_id,
        TrajectoryReader::open(&first).unwrap().header().run_id
    );
    let (ca, cb) = (
        a.last_checkpoint().unwrap().unwrap(),
        b.last_checkpoint().unwrap().unwrap(),
    );
    assert_eq!(ca.step, 50_000);
    // Bit for bit: f64 equality of every position, orientation, velocity and spring.
    assert_eq!(ca, cb);
    // The part's frames are the whole run's frames after the checkpoint.
    let frames = |r: &TrajectoryReader, t0: f64| -> Vec<_> {
        r.particle_frames(
            TimeWindow {
                t_min: t0,
                t_max: f64::INFINITY,
            },
            1,
        )
        .unwrap()
        .map(|f| f.unwrap())
        .collect()
    };
    let t0 = point.checkpoint.time + 0.5 * dt;
    let (fa, fb) = (frames(&a, t0), frames(&b, 0.0));
    assert_eq!(fb.len(), 5);
    assert_eq!(fa, fb);
}

/// Resumes `input` to the total `duration` into its next part, as `chute-sim resume` does.
fn resume_to(input: &std::path::Path, duration: f64) -> std::path::PathBuf {
    let point = resume::prepare(input, None, Some(RunLength::Duration(duration)), None).unwrap();
    let mut engine = make_engine(point.backend, &point.scene).unwrap();
    let mut opts = point.run_options();
    opts.warnings = false;
    let summary = run(&point.config, &point.scene, engine.as_mut(), &opts).unwrap();
    assert_eq!(summary.reason, EndReason::Completed);
    point.output
}

#[test]
fn a_run_resumed_twice_stores_the_end_record_of_the_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    // The tiny scene (checkpoints every 0.25) to t = 4: the judged window [2, 4] holds the
    // checkpoints the parts start from (t = 2.0 of a run stopped at 2.1, and t = 3.0).
    let text =
        include_str!("../../scenes/tiny-spheres.toml").replace("duration = 1.0", "duration = 4.0");
    let whole = dir.path().join("whole.mcap");
    common::run_text(&text, None, &whole);
    let first = dir.path().join("run.mcap");
    common::run_text(&text, Some(RunLength::Duration(2.1)), &first);
    let second = resume_to(&first, 3.0);
    let last = resume_to(&second, 4.0);
    assert_eq!(last, dir.path().join("run.part2.mcap"));
    let end = |p: &std::path::Path| {
        TrajectoryReader::open(p)
            .unwrap()
            .run_end()
            .unwrap()
            .unwrap()
    };
    let (a, b) = (end(&whole), end(&last));
    assert_eq!(a.step, b.step);
    assert!(
        a.statistics.is_some(),
        "no statistics: the test would compare nothing"
    );
    // Bit for bit: the same samples in the same order give the same floating-point sums.
    assert_eq!(a.statistics, b.statistics);
    assert_eq!((a.regime, &a.regime_detail), (b.regime, &b.regime_detail));
}
