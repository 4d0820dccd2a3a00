//! Safety: a SIGKILL mid-run leaves a file whose recovered frames are all intact (and which
//! resumes), Ctrl-C stops with a checkpoint, and a blow-up ends the file properly naming
//! the step, the particle and a remedy.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use chute_formats::{EndReason, TimeWindow, TrajectoryReader};

const N: usize = 200;

/// Writes a long scene of `N` rods with frequent output and starts `chute-sim run` on it.
fn spawn_run(dir: &Path) -> (Child, std::path::PathBuf) {
    let output = "particle_interval = 0.01\ncontact_interval = 0.02\nenergy_interval = 0.005\ncheckpoint_interval = 0.05";
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        common::small_scene(1.5, N, 4.0, 26.0, 10_000_000, output),
    )
    .unwrap();
    let out = dir.join("run.mcap");
    let child = Command::new(env!("CARGO_BIN_EXE_chute-sim"))
        .arg("run")
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .arg("--quiet")
        .env("CHUTE_CACHE_DIR", dir.join("cache"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (child, out)
}

/// Waits until the run has flushed at least one checkpoint (the writer flushes it at once),
/// then a little longer so that frames after it reach the disk too.
fn wait_for_checkpoint(out: &Path) {
    let started = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(500));
        let ready = TrajectoryReader::open(out)
            .ok()
            .and_then(|r| r.last_checkpoint().ok().flatten())
            .is_some();
        if ready {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no checkpoint after 120 s"
        );
    }
    // Longer than the 2 s flush interval: some frames after the checkpoint are on disk.
    std::thread::sleep(Duration::from_millis(2500));
}

#[test]
fn sigkill_leaves_intact_frames_that_resume() {
    let dir = tempfile::tempdir().unwrap();
    let (mut child, out) = spawn_run(dir.path());
    wait_for_checkpoint(&out);
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();

    let r = TrajectoryReader::open(&out).unwrap();
    let recovery = r
        .recovery()
        .expect("a killed run has no summary: recovery expected");
    assert!(recovery.complete_chunks > 0, "{}", recovery.warning);
    assert!(r.run_end().unwrap().is_none());
    let mut last_step = None;
    let mut count = 0;
    for f in r.particle_frames(TimeWindow::ALL, 1).unwrap() {
        let f = f.expect("every recovered frame decodes");
        assert_eq!(f.positions.len(), N);
        assert_eq!(f.orientations.len(), N);
        assert!(f.positions.iter().flatten().all(|x| x.is_finite()));
        assert!(last_step.is_none_or(|s| f.step > s), "frames out of order");
        last_step = Some(f.step);
        count += 1;
    }
    assert!(count >= 2, "only {count} frames recovered");
    for c in r.contact_frames(TimeWindow::ALL, 1).unwrap() {
        let c = c.expect("every recovered contact frame decodes");
        assert_eq!(c.i.len(), c.force.len());
    }

    // The killed file resumes from its last checkpoint.
    let status = Command::new(env!("CARGO_BIN_EXE_chute-sim"))
        .arg("resume")
        .arg(&out)
        .arg("--quiet")
        .arg("--steps")
        .arg((r.last_checkpoint().unwrap().unwrap().step + 300).to_string())
        .env("CHUTE_CACHE_DIR", dir.path().join("cache"))
        .status()
        .unwrap();
    assert!(status.success());
    let part = TrajectoryReader::open(&dir.path().join("run.part1.mcap")).unwrap();
    assert!(part.recovery().is_none());
    assert_eq!(part.header().part, 1);
    assert_eq!(
        part.run_end().unwrap().unwrap().reason,
        EndReason::Completed
    );
}

#[test]
fn interrupt_stops_with_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (child, out) = spawn_run(dir.path());
    wait_for_checkpoint(&out);
    let killed = Command::new("kill")
        .arg("-INT")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(killed.success());
    let output = child.wait_with_output().unwrap();
    // Exit status 130 reports the interrupt (128 + SIGINT).
    assert_eq!(output.status.code(), Some(130));
    let r = TrajectoryReader::open(&out).unwrap();
    assert!(
        r.recovery().is_none(),
        "an interrupted run finishes its file"
    );
    let end = r.run_end().unwrap().unwrap();
    assert_eq!(end.reason, EndReason::Interrupted);
    assert_eq!(r.last_checkpoint().unwrap().unwrap().step, end.step);
}

#[test]
fn blow_up_names_step_particle_and_remedy() {
    let dir = tempfile::tempdir().unwrap();
    // Spheres on springs so soft that one particle weight overlaps a contact by r
    // (k_n = 2 m g / l, δ = m g / k_n = l/2 = r): the guard at δ/r = 0.9 must fire.
    let text = common::small_scene(1.0, 64, 3.0, 20.0, 200_000, "")
        .replace("k_n_factor = 2e5", "k_n_factor = 2.0");
    let out = dir.path().join("blow.mcap");
    let s = common::run_text(&text, None, &out);
    assert!(
        matches!(s.reason, EndReason::BlowUp { .. }),
        "{:?}",
        s.reason
    );
    let message = s.error.unwrap();
    assert!(
        message.contains("step") && message.contains("particle"),
        "{message}"
    );
    assert!(
        message.contains("Δt") || message.contains("dt"),
        "{message}"
    );
    let r = TrajectoryReader::open(&out).unwrap();
    assert!(
        r.recovery().is_none(),
        "the file is finished after a blow-up"
    );
    match r.run_end().unwrap().unwrap().reason {
        EndReason::BlowUp { step, .. } => assert!(step > 0 && step < 200_000),
        other => panic!("expected a blow-up, got {other:?}"),
    }
}
