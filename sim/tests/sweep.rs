//! Sweeps: one row per point with its θ, ζ and seed; the same table (and bit-identical
//! final states) for any `--jobs`, after a kill and a rerun, and from `--point` tasks plus
//! `--collect`; the Slurm script; the bulk measures from the frames of the averaging
//! window; and sweep files that are refused naming the file, the line and the key.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use chute_formats::{
    EndReason, Estimate, ParticleFrame, Regime, RegimeStatistics, RunEnd, TrajectoryReader,
    TrajectoryWriter, WriterOptions,
};
use chute_sim::config::{ConfigError, RunConfig};
use chute_sim::sweep::{Sweep, SweepDir};

/// A thin layer of 96 spheres (about seven layers) in a 3l × 3l cell, frames every 0.05,
/// checkpoints every 0.25; the sweep's `[run]` sets the length.
fn write_base(dir: &Path) {
    let output = "particle_interval = 0.05\ncontact_interval = 0.5\nenergy_interval = 0.02\ncheckpoint_interval = 0.25";
    let scene = common::small_scene(1.0, 96, 3.0, 25.0, 1, output);
    std::fs::write(dir.join("base.toml"), scene).unwrap();
}

/// θ ∈ {20, 30} × ζ ∈ {1.0, 1.2}, seed 1, `duration` time units each.
fn write_sweep(dir: &Path, duration: f64) -> PathBuf {
    write_base(dir);
    let path = dir.join("sweep.toml");
    let text = format!(
        "scene = \"base.toml\"\n\n[axes]\ninclination_deg = {{ from = 20.0, to = 30.0, step = 10.0 }}\nzeta = [1.0, 1.2]\nseeds = [1]\n\n[run]\nduration = {duration}\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn sweep_command(dir: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_chute-sim"));
    c.arg("sweep")
        .args(args)
        .current_dir(dir)
        .env("CHUTE_CACHE_DIR", dir.join("cache"));
    c
}

fn sweep(dir: &Path, args: &[&str]) -> Output {
    let out = sweep_command(dir, args).output().unwrap();
    assert!(
        out.status.success(),
        "chute-sim sweep {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `chute-sim sweep` with `args` in `dir` fails, saying `saying` on stderr.
fn sweep_refused(dir: &Path, args: &[&str], saying: &str) {
    let out = sweep_command(dir, args).output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && said.contains(saying), "{said}");
}

/// The table without its wall-time column (the one value that differs between runs).
fn table(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
    let header = lines.next().unwrap();
    let wall = header.iter().position(|c| c == "wall_s").unwrap();
    std::iter::once(header)
        .chain(lines)
        .map(|mut row| {
            row.remove(wall);
            row
        })
        .collect()
}

fn column(rows: &[Vec<String>], name: &str) -> Vec<String> {
    let k = rows[0].iter().position(|c| c == name).unwrap();
    rows[1..].iter().map(|r| r[k].clone()).collect()
}

/// The final checkpoint of every point: that of the latest part holding one (a point
/// killed after its last checkpoint but before its end record gets a last part with its
/// end record and no new checkpoint).
fn final_states(dir: &Path) -> Vec<chute_formats::Checkpoint> {
    let sweep = Sweep::load(&dir.join("sweep.toml")).unwrap();
    let sd = SweepDir::new(&dir.join("out"));
    sweep
        .points
        .iter()
        .map(|p| {
            let first = sd.parts(p).into_iter().next().expect("a run file");
            chute_sim::resume::final_checkpoint(&first).unwrap()
        })
        .collect()
}

#[test]
fn table_has_a_row_per_point_and_jobs_do_not_change_it() {
    let one = tempfile::tempdir().unwrap();
    let two = tempfile::tempdir().unwrap();
    for (dir, jobs) in [(one.path(), "1"), (two.path(), "2")] {
        write_sweep(dir, 0.6);
        sweep(dir, &["sweep.toml", "-o", "out", "--jobs", jobs, "--quiet"]);
    }
    let rows = table(&one.path().join("out"));
    assert_eq!(rows.len(), 5, "{rows:?}");
    assert_eq!(column(&rows, "theta_deg"), ["20", "20", "30", "30"]);
    assert_eq!(column(&rows, "zeta"), ["1", "1.2", "1", "1.2"]);
    assert_eq!(column(&rows, "seed"), ["1"; 4]);
    assert_eq!(
        column(&rows, "name")[1],
        "theta-20.0_zeta-1.2_seed-1",
        "{rows:?}"
    );
    for v in column(&rows, "verdict") {
        assert!([
            "steady",
            "relaxing",
            "accelerating",
            "arrested",
            "undetermined"
        ]
        .contains(&v.as_str()));
    }
    // Every end time is the sweep's run length (to one step).
    for t in column(&rows, "end_time") {
        assert!((t.parse::<f64>().unwrap() - 0.6).abs() < 1e-3, "{t}");
    }
    assert_eq!(rows, table(&two.path().join("out")));
    assert_eq!(final_states(one.path()), final_states(two.path()));
    for stem in ["regime_map", "velocity", "solid_fraction"] {
        for ext in ["png", "svg"] {
            let plot = one.path().join("out").join(format!("{stem}.{ext}"));
            assert!(std::fs::metadata(&plot).unwrap().len() > 1000, "{plot:?}");
        }
    }
    // A rerun finds every point finished and runs nothing.
    let again = sweep(one.path(), &["sweep.toml", "-o", "out"]);
    let said = String::from_utf8_lossy(&again.stderr);
    assert_eq!(said.matches("already finished").count(), 4, "{said}");
}

/// Waits until `file` holds a checkpoint, then half a second more.
fn wait_for_checkpoint(file: &Path) {
    let started = Instant::now();
    while TrajectoryReader::open(file)
        .ok()
        .and_then(|r| r.last_checkpoint().ok().flatten())
        .is_none()
    {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no checkpoint"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(500));
}

#[test]
fn killed_sweep_reruns_to_the_same_table() {
    let whole = tempfile::tempdir().unwrap();
    let killed = tempfile::tempdir().unwrap();
    for dir in [whole.path(), killed.path()] {
        write_sweep(dir, 4.0);
    }
    sweep(whole.path(), &["sweep.toml", "-o", "out", "--quiet"]);

    let mut child = sweep_command(killed.path(), &["sweep.toml", "-o", "out", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = killed
        .path()
        .join("out/points/theta-20.0_zeta-1.0_seed-1.mcap");
    wait_for_checkpoint(&first);
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let end = TrajectoryReader::open(&first).unwrap().run_end().unwrap();
    assert!(end.is_none(), "the point finished before the kill: {end:?}");

    let rerun = sweep(killed.path(), &["sweep.toml", "-o", "out"]);
    let said = String::from_utf8_lossy(&rerun.stderr);
    assert!(
        said.contains("resuming from points/theta-20.0_zeta-1.0_seed-1.mcap"),
        "{said}"
    );
    assert!(killed
        .path()
        .join("out/points/theta-20.0_zeta-1.0_seed-1.part1.mcap")
        .exists());
    assert_eq!(
        table(&whole.path().join("out")),
        table(&killed.path().join("out"))
    );
    // Bit for bit: the killed point resumed from a regular checkpoint.
    assert_eq!(final_states(whole.path()), final_states(killed.path()));
}

#[test]
fn point_tasks_and_collect_equal_the_local_sweep() {
    let local = tempfile::tempdir().unwrap();
    let tasks = tempfile::tempdir().unwrap();
    write_sweep(local.path(), 0.6);
    write_sweep(tasks.path(), 0.6);
    sweep(local.path(), &["sweep.toml", "-o", "out", "--quiet"]);

    sweep(
        tasks.path(),
        &[
            "sweep.toml",
            "--emit",
            "slurm",
            "out",
            "--partition",
            "short",
            "--time",
            "1:00:00",
        ],
    );
    let script = std::fs::read_to_string(tasks.path().join("out/sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-3\n"), "{script}");
    assert!(script.contains("#SBATCH --partition=short\n"), "{script}");
    assert!(script.contains("#SBATCH --time=1:00:00\n"), "{script}");
    assert!(!script.contains("--gres"), "{script}");
    let out = std::fs::canonicalize(tasks.path().join("out")).unwrap();
    let sweep_file = std::fs::canonicalize(tasks.path().join("sweep.toml")).unwrap();
    let line = format!(
        "sweep '{}' -o '{}' --point \"$SLURM_ARRAY_TASK_ID\"",
        sweep_file.display(),
        out.display()
    );
    assert!(script.contains(&line), "{script}");

    // Before any task ran, --collect names every point missing (exit status 3).
    let early = sweep_command(tasks.path(), &["sweep.toml", "-o", "out", "--collect"])
        .output()
        .unwrap();
    assert_eq!(early.status.code(), Some(3));
    let said = String::from_utf8_lossy(&early.stderr);
    assert!(
        said.contains("4 of 4 points have no finished run"),
        "{said}"
    );

    for k in ["3", "0", "2", "1"] {
        sweep(
            tasks.path(),
            &["sweep.toml", "-o", "out", "--point", k, "--quiet"],
        );
    }
    sweep(
        tasks.path(),
        &["sweep.toml", "-o", "out", "--collect", "--quiet"],
    );
    assert_eq!(
        table(&local.path().join("out")),
        table(&tasks.path().join("out"))
    );

    let missing = sweep_command(tasks.path(), &["sweep.toml", "-o", "out", "--point", "4"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no point 4"));
}

#[test]
fn changed_sweep_is_refused_in_the_same_folder() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sweep(dir.path(), 0.6);
    sweep(dir.path(), &["sweep.toml", "--emit", "slurm", "out"]);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("seeds = [1]", "seeds = [1, 2]")).unwrap();
    let out = sweep_command(dir.path(), &["sweep.toml", "-o", "out"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("holds the points of another sweep"), "{said}");
    let difference = "point 1 was `theta-20.0_zeta-1.2_seed-1`, now `theta-20.0_zeta-1.0_seed-2`";
    assert!(said.contains(difference), "{said}");
}

fn sweep_error(dir: &Path, text: &str) -> ConfigError {
    write_base(dir);
    let path = dir.join("bad.toml");
    std::fs::write(&path, text).unwrap();
    Sweep::load(&path).expect_err("the sweep should be refused")
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect(needle) + 1
}

#[test]
fn bad_sweep_files_name_the_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let good = "scene = \"base.toml\"\n\n[axes]\ninclination_deg = [20.0, 25.0]\nzeta = [1.0, 1.5]\nseeds = [1]\n";
    let cases = [
        (
            "seeds = [1]",
            "seeds = [1]\nangles = [3]",
            "angles",
            "axes.angles",
        ),
        (
            "zeta = [1.0, 1.5]",
            "zeta = \"1.5\"",
            "\"1.5\"",
            "axes.zeta",
        ),
        ("seeds = [1]", "seeds = []", "seeds = []", "axes.seeds"),
        (
            "zeta = [1.0, 1.5]",
            "zeta = [1.0,\n  0.8]",
            "0.8",
            "axes.zeta",
        ),
        ("\"base.toml\"", "\"absent.toml\"", "absent.toml", "scene"),
        (
            "[20.0, 25.0]",
            "[20.0, 95.0]",
            "95.0",
            "axes.inclination_deg",
        ),
        (
            "[20.0, 25.0]",
            "{ from = 20, to = 25 }",
            "from",
            "axes.inclination_deg",
        ),
    ];
    for (from, to, needle, key) in cases {
        let text = good.replace(from, to);
        let e = sweep_error(dir.path(), &text);
        let shown = e.to_string();
        let line = line_of(&text, needle);
        assert_eq!(e.key, key, "{shown}");
        assert_eq!(e.line, Some(line), "{shown}");
        let at = format!(
            "{}:{line}: key `{key}`",
            dir.path().join("bad.toml").display()
        );
        assert!(shown.starts_with(&at), "{shown} does not start with {at}");
    }
    // The scene's own range check, reported at the sweep's value.
    let e = sweep_error(dir.path(), &good.replace("[1.0, 1.5]", "[1.0,\n 0.8]"));
    assert!(e.message.contains("≥ 1"), "{e}");
}

#[test]
fn scene_and_sweep_files_locate_their_errors_alike() {
    // One locator names the file, the line and the key of a TOML error in either kind of
    // file: an unknown key, and a value of the wrong type inside a list spread over lines
    // (the key is on an earlier line than the value).
    let dir = tempfile::tempdir().unwrap();
    write_base(dir.path());
    let scene = std::fs::read_to_string(dir.path().join("base.toml")).unwrap();
    let sweep = "scene = \"base.toml\"\n\n[axes]\nzeta = [1.0, 1.5]\nseeds = [1]\n";
    let size = "size_in_lengths = [3, 32.0, 3]";
    assert!(scene.contains(size), "{scene}");
    let scene_cases = [
        (
            "mu = 0.5",
            "mu = 0.5\nfriction = 1.0",
            "friction",
            "contact.friction",
        ),
        (
            size,
            "size_in_lengths = [3,\n  \"x\",\n  3]",
            "\"x\"",
            "box.size_in_lengths",
        ),
    ];
    let sweep_cases = [
        (
            "seeds = [1]",
            "seeds = [1]\nangles = [3]",
            "angles",
            "axes.angles",
        ),
        (
            "zeta = [1.0, 1.5]",
            "zeta = [1.0,\n  \"x\"]",
            "\"x\"",
            "axes.zeta",
        ),
    ];
    let located = |e: &ConfigError, file: &Path, text: &str, needle: &str, key: &str| {
        let line = line_of(text, needle);
        assert_eq!(
            (e.file.as_str(), e.line, e.key.as_str()),
            (file.to_str().unwrap(), Some(line), key),
            "{e}"
        );
        let at = format!("{}:{line}: key `{key}`: ", file.display());
        assert!(
            e.to_string().starts_with(&at),
            "{e} does not start with {at}"
        );
    };
    let scene_file = dir.path().join("scene.toml");
    for (from, to, needle, key) in scene_cases {
        let text = scene.replace(from, to);
        let e = RunConfig::parse(scene_file.to_str().unwrap(), &text, None).unwrap_err();
        located(&e, &scene_file, &text, needle, key);
    }
    for (from, to, needle, key) in sweep_cases {
        let text = sweep.replace(from, to);
        let e = sweep_error(dir.path(), &text);
        located(&e, &dir.path().join("bad.toml"), &text, needle, key);
    }
}

/// A run file with `frames` frames of a simple cubic lattice of 12 layers of spheres
/// (diameter d = l = 0.125, 3 × 3 per layer in the 3l × 3l cell), all moving at
/// v_x = 0.2 ± 0.02 (alternating from frame to frame), ending with statistics whose
/// averaging window holds them.
fn write_lattice_run(path: &Path, header: &chute_formats::RunHeader, frames: usize) {
    let d = 0.125f32;
    let mut w = TrajectoryWriter::create(path, header, WriterOptions::default()).unwrap();
    for k in 0..frames {
        let mut f = ParticleFrame {
            step: 1000 * k as u64,
            time: 1.0 + 0.05 * k as f64,
            ..Default::default()
        };
        for layer in 0..12 {
            for i in 0..3 {
                for j in 0..3 {
                    let c = |n: i32| (n as f32 + 0.5) * d;
                    f.positions.push([c(i), c(layer) + 0.2, c(j)]);
                    f.orientations.push([0.0, 0.0, 0.0, 1.0]);
                    let v = if k % 2 == 0 { 0.22 } else { 0.18 };
                    f.velocities.push([v, 0.0, 0.0]);
                    f.angular_velocities.push([0.0; 3]);
                }
            }
        }
        w.write_particles(&f).unwrap();
    }
    let none = Estimate {
        value: f64::NAN,
        error: f64::NAN,
    };
    let end_time = 1.0 + 0.05 * (frames - 1) as f64;
    w.write_run_end(&RunEnd {
        step: 1000 * frames as u64,
        time: end_time,
        reason: EndReason::Completed,
        regime: Regime::Steady,
        regime_detail: "synthetic".into(),
        wall_seconds: 1.0,
        statistics: Some(RegimeStatistics {
            window: [0.5, end_time],
            steady_start: Some(0.5),
            averaging_window: Some([1.0, end_time]),
            acceleration: none,
            velocity_slope: none,
            traction_ratio: none,
            kinetic_energy_trend: none,
            mean_velocity_x: Estimate {
                value: 0.2,
                error: 0.01,
            },
            kinetic_energy: none,
            correlation_time: 0.1,
            blocks: 5,
            plateau: None,
        }),
    })
    .unwrap();
    w.finish().unwrap();
}

#[test]
fn bulk_measures_come_from_the_frames_of_the_averaging_window() {
    let dir = tempfile::tempdir().unwrap();
    write_base(dir.path());
    std::fs::write(
        dir.path().join("sweep.toml"),
        "scene = \"base.toml\"\n[axes]\ninclination_deg = [30.0]\n[run]\nduration = 0.1\n",
    )
    .unwrap();
    sweep(dir.path(), &["sweep.toml", "-o", "out", "--quiet"]);
    // Replace the run by a lattice whose φ, h and q are known.
    let file = dir.path().join("out/points/theta-30.0.mcap");
    let mut header = TrajectoryReader::open(&file).unwrap().header().clone();
    header.particle_species = vec![0; 108];
    write_lattice_run(&file, &header, 30);
    sweep(
        dir.path(),
        &["sweep.toml", "-o", "out", "--collect", "--quiet"],
    );

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/sweep.json")).unwrap())
            .unwrap();
    let row = &json[0];
    let value = |k: &str| row[k]["value"].as_f64().unwrap();
    let (d, g_cos) = (0.125, 30f64.to_radians().cos());
    let phi = std::f64::consts::PI / 6.0;
    assert_eq!(row["verdict"], "steady");
    assert_eq!(row["frames"], 30);
    assert!((value("solid_fraction") - phi).abs() < 1e-5, "{row}");
    // h = volume per area over φ = 12 layers of d; q = volume per area × v_x.
    assert!((value("flow_height") - 12.0 * d).abs() < 1e-5, "{row}");
    assert!(
        (value("flow_rate") - 12.0 * d * phi * 0.2).abs() < 1e-6,
        "{row}"
    );
    let fr = 0.2 / (g_cos * 12.0 * d).sqrt();
    assert!((value("froude") - fr).abs() < 1e-5, "{row}");
    // The lattice does not move: φ has no scatter, so its error is 0 or, where the block
    // analysis cannot tell (a constant series), absent — never a made-up number.
    assert!(
        row["solid_fraction"]["error"]
            .as_f64()
            .is_none_or(|e| e < 1e-12),
        "{row}"
    );
    // q alternates by ±10 %: its error is finite and below that scatter.
    let q_err = row["flow_rate"]["error"].as_f64().unwrap();
    assert!(q_err > 0.0 && q_err < 0.1 * value("flow_rate"), "{row}");
    assert!((value("scaled_velocity") - 0.2 / d.sqrt()).abs() < 1e-12);
}

#[test]
fn shipped_sweeps_expand() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/sweeps");
    let tiny = Sweep::load(&dir.join("tiny.toml")).unwrap();
    let names: Vec<&str> = tiny.points.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "theta-20.0_seed-1",
            "theta-25.0_seed-1",
            "theta-30.0_seed-1"
        ]
    );
    let map = Sweep::load(&dir.join("default-theta-zeta.toml")).unwrap();
    assert_eq!(map.points.len(), 7 * 2 * 2);
    let last = map.points.last().unwrap();
    assert_eq!(last.name, "theta-34.0_zeta-2.0_seed-2");
    assert_eq!(
        (
            last.config.inclination_deg,
            last.config.shape().aspect_ratio(),
            last.config.seed
        ),
        (34.0, 2.0, 2)
    );
    assert!((last.config.steps as f64 * last.config.physics.dt - 80.0).abs() < 1e-3);
    // The neighbouring angles of the default, fresh and continued: the same points, one
    // chain each in the continued sweep.
    let fresh = Sweep::load(&dir.join("default-angles.toml")).unwrap();
    let continued = Sweep::load(&dir.join("default-angles-continued.toml")).unwrap();
    let texts = |s: &Sweep| s.points.iter().map(|p| p.text.clone()).collect::<Vec<_>>();
    assert_eq!(texts(&fresh), texts(&continued));
    assert_eq!(fresh.chains.len(), 5);
    assert_eq!(continued.chains, vec![vec![0, 1, 2, 3, 4]]);
}

#[test]
fn a_sweep_beyond_the_limits_is_refused_before_its_first_point() {
    let dir = tempfile::tempdir().unwrap();
    write_sweep(dir.path(), 0.6);
    // Beyond the default memory bound: 2·10⁹ particles need terabytes.
    let base = dir.path().join("base.toml");
    let text = std::fs::read_to_string(&base).unwrap();
    assert!(text.contains("count = 96"), "{text}");
    std::fs::write(&base, text.replace("count = 96", "count = 2000000000")).unwrap();
    let refused = |args: &[&str]| {
        let out = sweep_command(dir.path(), args).output().unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let said = refused(&["sweep.toml", "-o", "out"]);
    assert!(
        said.contains("base.toml:") && said.contains("key `particles.count`"),
        "{said}"
    );
    assert!(said.contains("beyond --max-memory"), "{said}");
    // Within memory again, but beyond a given output bound: refused the same way.
    std::fs::write(&base, text).unwrap();
    let said = refused(&["sweep.toml", "-o", "out", "--max-output", "1k"]);
    assert!(said.contains("beyond --max-output = "), "{said}");
    // Nothing ran, nothing was written: the folder was never made.
    assert!(!dir.path().join("out").exists());
}

/// A continuation sweep of the thin layer: θ ∈ {20, 25, 30} ascending, 0.3 time units each
/// (too short for any verdict but undetermined, so that a chain continues only from the
/// runs a test marks as steady).
fn write_continuation_sweep(dir: &Path) {
    write_base(dir);
    std::fs::write(
        dir.join("sweep.toml"),
        "scene = \"base.toml\"\ncontinuation = \"ascending\"\n\n[axes]\ninclination_deg = [30.0, 20.0, 25.0]\n\n[run]\nduration = 0.3\n",
    )
    .unwrap();
}

/// Rewrites the run at `file` as one that ended steady, its final state moving at
/// v_x = 0.3; `continued_from` marks it as continued from that run. Returns the state.
fn mark_steady(file: &Path, continued_from: Option<&str>) -> chute_formats::Checkpoint {
    let reader = TrajectoryReader::open(file).unwrap();
    let mut header = reader.header().clone();
    let mut state = reader.last_checkpoint().unwrap().unwrap();
    let mut end = reader.run_end().unwrap().unwrap();
    drop(reader);
    if let Some(source) = continued_from {
        header.scene_text = format!(
            "{} {source}.mcap (its state at t = 0.3000)\n{}",
            chute_sim::sweep::chain::CONTINUED_MARKER,
            header.scene_text
        );
    }
    for v in &mut state.velocities {
        *v = [0.3, 0.0, 0.0];
    }
    end.regime = Regime::Steady;
    let mut w = TrajectoryWriter::create(file, &header, WriterOptions::default()).unwrap();
    w.write_checkpoint(&state).unwrap();
    w.write_run_end(&end).unwrap();
    w.finish().unwrap();
    state
}

fn row_of<'a>(json: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    json.as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == name)
        .unwrap_or_else(|| panic!("no row {name}: {json}"))
}

fn sweep_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("out/sweep.json")).unwrap()).unwrap()
}

#[test]
fn a_chain_continues_only_from_flowing_angles_and_checks_its_edges_fresh() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_continuation_sweep(d);
    let sweep_file = Sweep::load(&d.join("sweep.toml")).unwrap();
    assert_eq!(sweep_file.chains, vec![vec![1, 2, 0]], "ascending θ");
    // No run flows after 0.3 time units: every point starts fresh, none is checked.
    sweep(d, &["sweep.toml", "-o", "out", "--quiet"]);
    let json = sweep_json(d);
    for name in ["theta-20.0", "theta-25.0", "theta-30.0"] {
        let row = row_of(&json, name);
        assert_eq!(row["start"], "fresh", "{row}");
        assert!(
            row["verdict"] != "steady" && row["verdict"] != "relaxing",
            "{row}"
        );
        assert!(row["continued_verdict"].is_null(), "{row}");
    }
    let points = d.join("out/points");
    assert!(!points.join("theta-25.0.fresh.mcap").exists());

    // θ = 20° marked steady: 25° continues from its final state, its verdict differs (an
    // edge), so 25° is run fresh too and the table takes the fresh run.
    let source = mark_steady(&points.join("theta-20.0.mcap"), None);
    for name in ["theta-25.0", "theta-30.0"] {
        std::fs::remove_file(points.join(format!("{name}.mcap"))).unwrap();
    }
    sweep(d, &["sweep.toml", "-o", "out", "--quiet"]);
    let continued = TrajectoryReader::open(&points.join("theta-25.0.mcap")).unwrap();
    assert!(
        continued
            .header()
            .scene_text
            .starts_with("# chute-sim sweep: continued from theta-20.0.mcap"),
        "{}",
        continued.header().scene_text
    );
    let first = continued
        .particle_frames(chute_formats::TimeWindow::new(0.0, 0.0), 1)
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    assert_eq!(first.step, 0);
    for (p, q) in first.positions.iter().zip(&source.positions) {
        assert_eq!(
            *p,
            q.map(|x| x as f32),
            "the continued run starts at the source's state"
        );
    }
    assert!(first.velocities.iter().all(|v| *v == [0.3, 0.0, 0.0]));
    let check = TrajectoryReader::open(&points.join("theta-25.0.fresh.mcap")).unwrap();
    assert!(!check.header().scene_text.contains("continued from"));
    let json = sweep_json(d);
    let row = row_of(&json, "theta-25.0");
    assert_eq!(row["file"], "points/theta-25.0.fresh.mcap", "{row}");
    assert_eq!(row["start"], "fresh", "{row}");
    assert!(row["continued_verdict"].is_string(), "{row}");
    // 30° follows a point whose chosen (fresh) run did not flow: it starts fresh.
    assert_eq!(row_of(&json, "theta-30.0")["start"], "fresh");
    assert!(!points.join("theta-30.0.fresh.mcap").exists());

    // 20° steady fresh, 25° steady continued: 30° continues from 25° and changes the
    // verdict, so the checks go back along the chain: 30° and 25° fresh, 20° (a fresh run
    // itself) not.
    mark_steady(&points.join("theta-25.0.mcap"), Some("theta-20.0"));
    for f in ["theta-25.0.fresh.mcap", "theta-30.0.mcap"] {
        std::fs::remove_file(points.join(f)).unwrap();
    }
    sweep(d, &["sweep.toml", "-o", "out", "--quiet"]);
    let json = sweep_json(d);
    assert!(row_of(&json, "theta-30.0")["continued_verdict"].is_string());
    assert!(points.join("theta-30.0.fresh.mcap").exists());
    assert!(points.join("theta-25.0.fresh.mcap").exists());
    assert!(!points.join("theta-20.0.fresh.mcap").exists());
    assert_eq!(row_of(&json, "theta-25.0")["continued_verdict"], "steady");
    assert_eq!(
        row_of(&json, "theta-30.0")["file"],
        "points/theta-30.0.fresh.mcap"
    );

    // A point of a chain cannot run alone; its chain can.
    sweep_refused(d, &["sweep.toml", "-o", "out", "--point", "2"], "--chain 0");
    let chain = sweep(d, &["sweep.toml", "-o", "out", "--chain", "0"]);
    let said = String::from_utf8_lossy(&chain.stderr);
    assert_eq!(said.matches("already finished").count(), 3, "{said}");
}

#[test]
fn collect_from_a_folder_without_a_sweep_says_so() {
    let dir = tempfile::tempdir().unwrap();
    write_sweep(dir.path(), 0.1);
    let args = ["sweep.toml", "-o", "nowhere", "--collect"];
    sweep_refused(dir.path(), &args, "nowhere holds no sweep");
    assert!(!dir.path().join("nowhere").exists());
}

#[test]
fn continuation_needs_angles_to_continue_along() {
    let dir = tempfile::tempdir().unwrap();
    write_base(dir.path());
    let no_angles = "scene = \"base.toml\"\ncontinuation = \"ascending\"\n[axes]\nseeds = [1, 2]\n";
    let e = sweep_error(dir.path(), no_angles);
    assert_eq!((e.key.as_str(), e.line), ("continuation", Some(2)), "{e}");
    let sideways =
        "scene = \"base.toml\"\ncontinuation = \"sideways\"\n[axes]\ninclination_deg = [20.0, 25.0]\n";
    let e = sweep_error(dir.path(), sideways);
    assert_eq!((e.key.as_str(), e.line), ("continuation", Some(2)), "{e}");
    assert!(e.message.contains("ascending"), "{e}");
}

#[test]
fn a_run_given_twice_and_scenes_sharing_a_stem_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let both =
        "scene = \"base.toml\"\n\n[axes]\nseeds = [1]\n\n[run]\nsteps = 100\nduration = 0.5\n";
    let e = sweep_error(dir.path(), both);
    assert_eq!((e.key.as_str(), e.line), ("run.steps", Some(6)), "{e}");
    assert!(
        e.message.contains("either `run.steps` or `run.duration`"),
        "{e}"
    );
    for sub in ["a", "b"] {
        std::fs::create_dir_all(dir.path().join(sub)).unwrap();
        std::fs::copy(
            dir.path().join("base.toml"),
            dir.path().join(sub).join("x.toml"),
        )
        .unwrap();
    }
    let stems = "[axes]\nscenes = [\"a/x.toml\", \"b/x.toml\"]\n";
    let e = sweep_error(dir.path(), stems);
    assert_eq!(e.key, "axes.scenes", "{e}");
    assert!(
        e.message
            .contains("`a/x.toml` and `b/x.toml` have the same file stem"),
        "{e}"
    );
}

#[test]
fn a_second_task_of_the_same_point_is_refused_with_the_holders_pid_and_corrupts_nothing() {
    // A re-queued Slurm task runs `--point 0` while the first is still at it.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_sweep(d, 300.0);
    let mut first = sweep_command(d, &["sweep.toml", "-o", "out", "--point", "0", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let file = d.join("out/points/theta-20.0_zeta-1.0_seed-1.mcap");
    wait_for_checkpoint(&file);
    let second = sweep_command(d, &["sweep.toml", "-o", "out", "--point", "0", "--quiet"])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "the second task ran: {said}");
    assert!(
        said.contains(&format!(
            "points/theta-20.0_zeta-1.0_seed-1.mcap: is still being written by process {}",
            first.id()
        )),
        "{said}"
    );
    assert!(!d
        .join("out/points/theta-20.0_zeta-1.0_seed-1.part1.mcap")
        .exists());
    // The first task goes on undisturbed and stops as Slurm stops it: its file is whole.
    assert!(
        first.try_wait().unwrap().is_none(),
        "the first task stopped"
    );
    // SAFETY: kill with the id of our own child, which has not been reaped yet.
    assert_eq!(unsafe { libc::kill(first.id() as i32, libc::SIGTERM) }, 0);
    assert_eq!(first.wait().unwrap().code(), Some(130));
    let reader = TrajectoryReader::open(&file).unwrap();
    assert!(reader.recovery().is_none());
    let verified = reader.verify();
    assert!(
        verified.error.is_none() && verified.sound_chunks == verified.chunks,
        "{verified:?}"
    );
    assert_eq!(
        reader.run_end().unwrap().map(|e| e.reason),
        Some(EndReason::Interrupted)
    );
}
