//! Hostile input to `chute-sim`: scenes beyond the limits are refused at once (measured
//! peak RSS of the refused process), the writer's error is the run's, `info` verifies the
//! data, scene errors name file, line and key, and the Vulkan loader prints nothing.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use chute_formats::testing::SmallDisk;
use chute_formats::{TimeWindow, TrajectoryReader};
use chute_sim::config::{RunConfig, DEFAULT_SCENE};
use chute_sim::limits::{Footprint, Limits};
use proptest::prelude::*;

const TINY: &str = include_str!("../../scenes/tiny-spheres.toml");

/// Peak RSS of a refused scene: the process never allocates the scene, so it stays near
/// the size of the binary's start-up (6 MB measured), far below what any built scene takes.
const REFUSED_RSS_KB: i64 = 40_000;

/// How a finished child went: exit status, stdout, stderr, peak RSS (kB) of its own,
/// wall time.
struct Outcome {
    success: bool,
    stdout: String,
    stderr: String,
    max_rss_kb: i64,
    wall: Duration,
}

/// The words of `line` split at white space: a command line's arguments.
fn words(line: &str) -> Vec<&str> {
    line.split_whitespace().collect()
}

/// Runs `chute-sim` with `args` in `dir` and measures the child's own peak RSS with
/// `wait4` (the kernel's high-water mark of that process alone).
// The child is reaped by `wait4`, not `Child::wait`, which clippy cannot see.
#[allow(clippy::zombie_processes)]
fn chute_sim(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Outcome {
    let started = Instant::now();
    let mut command = Command::new(env!("CARGO_BIN_EXE_chute-sim"));
    command
        .args(args)
        .current_dir(dir)
        .env("CHUTE_CACHE_DIR", dir.join("cache"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        command.env(k, v);
    }
    let parent_peak_kb = own_peak_rss_kb();
    let mut child = command.spawn().unwrap();
    // Read both pipes to the end (the child has exited when they close), then reap it.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut out, &mut s).unwrap();
        s
    });
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut err, &mut stderr).unwrap();
    let stdout = reader.join().unwrap();
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a child of this process, reaped once, into valid pointers.
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32, "wait4 failed");
    Outcome {
        success: libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        stdout,
        stderr,
        // The kernel's high-water mark of the child includes the memory of this test
        // process, whose address space the child shares until its exec (std spawns with
        // vfork semantics); only the excess over it is the child's own allocation, and
        // that is what a refusal must keep small (a built scene takes gigabytes).
        max_rss_kb: usage.ru_maxrss - parent_peak_kb.min(usage.ru_maxrss),
        wall: started.elapsed(),
    }
}

/// The peak RSS (kB) of this test process so far.
fn own_peak_rss_kb() -> i64 {
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to a writable rusage.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    usage.ru_maxrss
}

/// A new folder holding the tiny scene as `tiny.toml`.
fn tiny_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY).unwrap();
    dir
}

/// Writes the tiny scene with `from` replaced by `to` into `dir/name`.
fn scene_with(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    assert!(TINY.contains(from), "{from}");
    let path = dir.join(name);
    std::fs::write(&path, TINY.replace(from, to)).unwrap();
    path
}

fn assert_refused(o: &Outcome, wanted: &[&str]) {
    assert!(!o.success, "accepted: {}", o.stderr);
    assert!(!o.stderr.contains("panicked"), "{}", o.stderr);
    for w in wanted {
        assert!(o.stderr.contains(w), "no `{w}` in: {}", o.stderr);
    }
    assert_small_and_quick(o, Duration::from_secs(10));
}

/// A refusal's or a plan's cost: its peak RSS under `REFUSED_RSS_KB` and its time within
/// `within`.
fn assert_small_and_quick(o: &Outcome, within: Duration) {
    assert!(
        o.max_rss_kb < REFUSED_RSS_KB,
        "peak RSS {} kB",
        o.max_rss_kb
    );
    assert!(o.wall < within, "took {:?}", o.wall);
}

#[test]
fn scenes_beyond_the_limits_are_refused_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases = [
        (
            scene_with(d, "count.toml", "count = 96", "count = 1000000000000"),
            vec![
                "count.toml:13",
                "key `particles.count`",
                "1000000000000",
                "2147483632",
            ],
        ),
        (
            scene_with(d, "mass.toml", "count = 96", "total_mass = 1e30"),
            vec![
                "mass.toml:13",
                "key `particles.total_mass`",
                "N_p = 32·round(M_T/(32 m)) = 3.9114e29",
            ],
        ),
        (
            scene_with(d, "wide.toml", "[3.0, 32.0, 3.0]", "[1e9, 32, 1e9]"),
            vec![
                "wide.toml:21",
                "key `box.size_in_lengths`",
                "2147483632 spheres",
            ],
        ),
        (
            scene_with(d, "broad.toml", "[3.0, 32.0, 3.0]", "[1e4, 32, 1e4]"),
            vec![
                "broad.toml:21",
                "key `box.size_in_lengths`",
                "150390625 base spheres",
                "--max-memory",
            ],
        ),
        (
            scene_with(
                d,
                "often.toml",
                "particle_interval = 0.05",
                "particle_interval = 1e-12",
            ),
            vec![
                "often.toml:28",
                "key `output.particle_interval`",
                "shorter than the time step",
            ],
        ),
    ];
    for (scene, wanted) in &cases {
        let scene = scene.to_str().unwrap();
        for command in ["plan", "run"] {
            let o = chute_sim(d, &[command, scene, "--quiet"], &[]);
            assert_refused(&o, wanted);
        }
    }
    // Within the hard limits but beyond the configured ones.
    scene_with(d, "many.toml", "count = 96", "count = 200000");
    let o = chute_sim(d, &words("run many.toml --max-memory 100M"), &[]);
    let wanted = [
        "many.toml:13",
        "key `particles.count`",
        "200000 particles",
        "beyond --max-memory = 100.0 MB",
    ];
    assert_refused(&o, &wanted);
    std::fs::write(d.join("tiny.toml"), TINY).unwrap();
    let o = chute_sim(d, &words("plan tiny.toml --max-output 100k"), &[]);
    let wanted = [
        "key `output.particle_interval`",
        "beyond --max-output = 0.1 MB",
    ];
    assert_refused(&o, &wanted);
    // The same scene within the limits plans, and says what it was checked against.
    let o = chute_sim(d, &words("plan tiny.toml"), &[]);
    assert!(o.success, "{}", o.stderr);
    assert!(o.stdout.contains("limits: memory about"), "{}", o.stdout);
}

#[test]
fn plan_of_a_large_scene_within_the_limits_builds_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // 20000 particles over an uncached 40l × 40l slab (some 6000 spheres to settle, a
    // minute or more of set-up): plan reports from the scene file alone.
    let scene = scene_with(
        dir.path(),
        "wide.toml",
        "[3.0, 32.0, 3.0]",
        "[40.0, 64.0, 40.0]",
    );
    let text = std::fs::read_to_string(&scene)
        .unwrap()
        .replace("count = 96", "count = 20000");
    std::fs::write(&scene, text).unwrap();
    let o = chute_sim(dir.path(), &["plan", scene.to_str().unwrap()], &[]);
    assert!(o.success, "{}", o.stderr);
    assert!(o.stderr.contains("scene not built"), "{}", o.stderr);
    assert!(
        o.stdout.contains("N_p = 20000") && o.stdout.contains("limits: memory about"),
        "{}",
        o.stdout
    );
    // Not "engine memory: 0.000 MB": no engine was built, so the estimate, with that of
    // the engine that settles the slab (3 KB per body on the CPU, limits.rs).
    let cfg = RunConfig::parse("wide", &std::fs::read_to_string(&scene).unwrap(), None).unwrap();
    let footprint = Footprint::of(&cfg, true);
    let wanted = format!(
        "engine memory: about {:.1} MB at its peak, estimated from the scene (the engine was not built); the base settles first in the CPU engine, about {:.1} MB for its slab of about {:.0} spheres",
        footprint.memory(chute_sim::config::Backend::Cpu) / 1e6,
        footprint.settling_bytes / 1e6,
        footprint.settling
    );
    assert!(footprint.settling > 5000.0 && footprint.settling_bytes > 1e7);
    assert!(o.stdout.contains(&wanted), "no `{wanted}` in: {}", o.stdout);
    assert_small_and_quick(&o, Duration::from_secs(5));
}

#[test]
fn the_footprint_grows_with_the_scene_and_never_overflows() {
    let cfg = RunConfig::parse("tiny", TINY, None).unwrap();
    let small = Footprint::of(&cfg, true);
    let bigger =
        RunConfig::parse("tiny", &TINY.replace("count = 96", "count = 9600"), None).unwrap();
    let big = Footprint::of(&bigger, true);
    // Memory and output scale with the particles (up to the base and fixed costs).
    // 100 times the particles: the per-body terms dominate both, past the fixed base.
    assert!(big.cpu_bytes > 20.0 * small.cpu_bytes, "{small:?} {big:?}");
    assert!(
        big.output_bytes > 50.0 * small.output_bytes,
        "{small:?} {big:?}"
    );
    let limits = Limits {
        max_memory: 1 << 40,
        max_output: 1 << 40,
    };
    assert!(small.check(&cfg, &limits).is_ok());
    let unlimited = Limits {
        max_memory: u64::MAX,
        max_output: u64::MAX,
    };
    // The largest scene the hard limits allow: figures are finite, not wrapped.
    let huge = RunConfig::parse(
        "huge",
        &TINY.replace("count = 96", "count = 2147483632"),
        None,
    )
    .unwrap();
    let f = Footprint::of(&huge, true);
    assert!(f.cpu_bytes.is_finite() && f.cpu_bytes > 1e12, "{f:?}");
    // Within unlimited limits; refused only because 2·10⁹ spheres do not fit its box.
    let e = f.check(&huge, &unlimited).unwrap_err();
    assert!(
        e.key == "box.size_in_lengths" && e.message.contains("2147483632 particles fill"),
        "{e}"
    );
}

#[test]
fn a_full_disk_is_reported_by_the_run_and_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    // Uncompressed output of about 2 MB on a disk of 256 KiB: ENOSPC within a second.
    let scene = dir.path().join("scene.toml");
    let text = TINY.replace("duration = 1.0", "duration = 10.0") + "compression = \"none\"\n";
    std::fs::write(&scene, text).unwrap();
    let Some(disk) = SmallDisk::mount(dir.path(), 256) else {
        return;
    };
    let out = disk.path().join("run.mcap");
    let o = chute_sim(
        dir.path(),
        &[
            "run",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--quiet",
            // The default would refuse the run for the small disk, before it starts.
            "--max-output",
            "1G",
        ],
        &[],
    );
    assert!(!o.success);
    assert!(
        o.stderr.contains("No space left on device") && o.stderr.contains("run.mcap"),
        "{}",
        o.stderr
    );
    assert!(
        !o.stderr.contains("writer thread has stopped"),
        "{}",
        o.stderr
    );
    // Readable up to the last complete chunk.
    let r = TrajectoryReader::open(&out).unwrap();
    assert!(r.recovery().is_some_and(|rec| rec.complete_chunks > 0));
    let frames: Vec<_> = r.particle_frames(TimeWindow::ALL, 1).unwrap().collect();
    assert!(!frames.is_empty());
    assert!(frames
        .iter()
        .all(|f| f.as_ref().is_ok_and(|f| f.positions.len() == 96)));
}

#[test]
fn info_verifies_every_chunk_and_says_how_much_is_sound() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = d.join("scene.toml");
    let text = TINY.replace("duration = 1.0", "duration = 2.0") + "chunk_size = 4096\n";
    std::fs::write(&scene, text).unwrap();
    let out = d.join("run.mcap");
    let o = chute_sim(
        d,
        &["run", scene.to_str().unwrap(), "-o", "run.mcap", "--quiet"],
        &[],
    );
    assert!(o.success, "{}", o.stderr);
    let sound = chute_sim(d, &["info", "run.mcap"], &[]);
    assert!(
        sound.success && sound.stdout.contains("verified: all"),
        "{}",
        sound.stdout
    );
    // It opens with the one summary `chute-cg summary` prints too.
    let reader = chute_formats::TrajectoryReader::open(&out).unwrap();
    let shared = chute_regime::summary::summarize(Path::new("run.mcap"), &reader).unwrap();
    assert!(sound.stdout.starts_with(&shared), "{}", sound.stdout);
    let bytes = std::fs::read(&out).unwrap();
    // A flipped byte in the middle of the data, and a zeroed 4 KB block.
    let mid = bytes.len() / 2;
    let mut flipped = bytes.clone();
    flipped[mid] ^= 0x5A;
    let mut zeroed = bytes.clone();
    zeroed[mid..mid + 4096].fill(0);
    for (name, damaged) in [("flipped.mcap", flipped), ("zeroed.mcap", zeroed)] {
        std::fs::write(d.join(name), damaged).unwrap();
        let o = chute_sim(d, &["info", name], &[]);
        assert!(!o.stderr.contains("panicked"), "{}", o.stderr);
        // Damage in the index is refused at open; damage in the data is found by the check.
        let text = format!("{}{}", o.stdout, o.stderr);
        assert!(!o.success, "{name} reported healthy: {text}");
        assert!(
            text.contains(name) && (text.contains("damaged:") || text.contains("corrupt")),
            "{text}"
        );
        if text.contains("damaged:") {
            assert!(text.contains("chunks sound, the first"), "{text}");
            let fast = chute_sim(d, &["info", name, "--fast"], &[]);
            assert!(
                fast.success && fast.stdout.contains("not verified"),
                "{}",
                fast.stdout
            );
        }
    }
}

#[test]
fn scene_errors_name_file_line_and_key() {
    let error = |from: &str, to: &str| {
        RunConfig::parse("scene.toml", &TINY.replace(from, to), None)
            .unwrap_err()
            .to_string()
    };
    let cases = [
        (("count = 96", "count = \"many\""), "scene.toml:13: key `particles.count`: invalid type"),
        (("count = 96", "count = 96\ncount = 97"), "scene.toml:14: key `particles.count`: duplicate key"),
        (
            ("[3.0, 32.0, 3.0]", "[1.5, 32.0, 3.0]"),
            "scene.toml:21: key `box.size_in_lengths`: box 0.1875 × 0.3750 (x × z) is smaller than two base spheres",
        ),
        (
            ("[3.0, 32.0, 3.0]", "[2.1, 32.0, 3.0]\n[base]\nkind = \"none\""),
            "scene.toml:21: key `box.size_in_lengths`: box 0.2625 × 0.3750 (x × z) is below twice the interaction range",
        ),
        (("duration = 1.0", "duration = 1e300"), "scene.toml:24: key `run.duration`: value 1000"),
        (("[run]", "[run]\nsteps = \"x\""), "scene.toml:24: key `run.steps`: invalid type"),
    ];
    for ((from, to), wanted) in cases {
        let e = error(from, to);
        assert!(e.starts_with(wanted), "{e}\nwanted: {wanted}");
    }
    // A missing key is named by its section (the span TOML gives is the table's).
    let e = error("density = 2500.0\n", "");
    assert!(e.contains("key `particles") && e.contains("density"), "{e}");
    let e = error("duration = 1.0", "duration = 1e300");
    assert!(e.contains("beyond the 9007199254740992 steps"), "{e}");
}

#[test]
fn a_quiet_cpu_run_prints_nothing_and_the_adapter_probe_is_silent() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // `auto` probes the adapters (the step that made the Vulkan loader print).
    let auto = scene_with(d, "auto.toml", "backend = \"cpu\"", "backend = \"auto\"");
    let mut command = vec![
        "run",
        auto.to_str().unwrap(),
        "--duration",
        "0.05",
        "--quiet",
        // The second run replaces the first one's run.mcap.
        "--force",
    ];
    for backend in [None, Some("cpu")] {
        if let Some(b) = backend {
            command.extend(["--backend", b]);
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_chute-sim"));
        child
            .args(&command)
            .current_dir(d)
            .env_remove("XDG_RUNTIME_DIR")
            .env("CHUTE_CACHE_DIR", d.join("cache"));
        let o = child.output().unwrap();
        assert!(o.status.success());
        assert_eq!(String::from_utf8_lossy(&o.stderr), "", "{backend:?}");
    }
    // No adapter at all (a backend this machine lacks): chute says so, the loader does not.
    let o = chute_sim(
        d,
        &[
            "run",
            auto.to_str().unwrap(),
            "--backend",
            "gpu",
            "--duration",
            "0.05",
            "-o",
            "no-adapter.mcap",
        ],
        &[("WGPU_BACKEND", "dx12")],
    );
    assert!(!o.success);
    assert!(o.stderr.contains("no wgpu adapter found"), "{}", o.stderr);
    assert!(!o.stderr.contains("XDG_RUNTIME_DIR"), "{}", o.stderr);
}

/// A value token of a scene line replaced by `junk`, or the line dropped or doubled.
fn mutate(text: &str, line: usize, how: u8, junk: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let k = line % lines.len();
    let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    match how % 4 {
        0 => {
            if let Some((key, _)) = lines[k].split_once('=') {
                out[k] = format!("{key}= {junk}");
            }
        }
        1 => {
            out.remove(k);
        }
        2 => out.insert(k, lines[k].to_string()),
        _ => out[k] = junk.to_string(),
    }
    out.join("\n")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// Mutated scenes never panic the parser or the limit check: each is a configuration
    /// with a finite footprint, or an error naming the file.
    #[test]
    fn mutated_scenes_parse_or_fail_cleanly(
        line in 0usize..200,
        how in 0u8..4,
        junk in prop_oneof![
            Just("-1".to_string()),
            Just("0".to_string()),
            Just("1e308".to_string()),
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just("9223372036854775807".to_string()),
            Just("\"text\"".to_string()),
            Just("[1e9, 1e9, 1e9]".to_string()),
            Just("[".to_string()),
            (-1e12f64..1e12).prop_map(|x| format!("{x:e}")),
            "[ -~]{0,12}",
        ],
    ) {
        for base in [DEFAULT_SCENE, TINY] {
            let text = mutate(base, line, how, &junk);
            match RunConfig::parse("fuzz.toml", &text, None) {
                Ok(cfg) => {
                    let f = Footprint::of(&cfg, true);
                    prop_assert!(f.cpu_bytes.is_finite() && f.output_bytes.is_finite());
                    let _ = f.check(&cfg, &Limits { max_memory: 1 << 30, max_output: 1 << 30 });
                }
                Err(e) => prop_assert!(e.to_string().starts_with("fuzz.toml"), "{}", e),
            }
        }
    }
}

#[test]
fn resume_checks_the_stored_scene_against_the_limits() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("tiny.toml");
    std::fs::write(&scene, TINY).unwrap();
    let ran = chute_sim(
        dir.path(),
        &words("run tiny.toml --duration 0.3 -o tiny.mcap --quiet"),
        &[],
    );
    assert!(ran.success, "{}", ran.stderr);
    // The scene in the file's header is checked before the base or the state is built.
    let refused = chute_sim(
        dir.path(),
        &words("resume tiny.mcap --max-memory 1k --quiet"),
        &[],
    );
    assert!(!refused.success);
    assert!(
        refused.stderr.contains("tiny.mcap:")
            && refused.stderr.contains("key `particles.count`")
            && refused.stderr.contains("beyond --max-memory"),
        "{}",
        refused.stderr
    );
    assert!(!dir.path().join("tiny.part1.mcap").exists());
}

#[test]
fn inputs_that_are_not_small_regular_files_are_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("zero.toml"),
        "scene = \"/dev/zero\"\n[axes]\nseeds = [1]\n",
    )
    .unwrap();
    // One byte over the stated limit of 1 MiB: a comment, valid TOML if it were read.
    std::fs::write(d.join("big.toml"), vec![b'#'; (1 << 20) + 1]).unwrap();
    let device = "/dev/zero: is a character device, not a regular file";
    let cases: [(&[&str], &[&str]); 6] = [
        (&["run", "/dev/zero", "--quiet"], &[device, "scene file"]),
        (&["plan", "/dev/zero"], &[device]),
        (
            &["sweep", "/dev/zero", "-o", "out"],
            &[device, "sweep file"],
        ),
        (
            &["sweep", "zero.toml", "-o", "out", "--emit", "slurm"],
            &["zero.toml:1", "key `scene`", device],
        ),
        (&["plan", "."], &[".: is a folder"]),
        (
            &["run", "big.toml", "--quiet"],
            &["big.toml: 1048577 bytes, more than the 1048576 bytes a scene file may have"],
        ),
    ];
    for (args, wanted) in cases {
        assert_refused(&chute_sim(d, args, &[]), wanted);
    }
    assert!(!d.join("run.mcap").exists());
}

#[test]
fn sweeps_with_too_many_points_or_threads_are_refused_before_allocation() {
    let dir = tiny_dir();
    let d = dir.path();
    let sweep = |name: &str, axes: &str| {
        let text = format!("scene = \"tiny.toml\"\n[axes]\n{axes}\n[run]\nduration = 0.02\n");
        std::fs::write(d.join(name), text).unwrap();
    };
    sweep(
        "fine.toml",
        "inclination_deg = { from = 0.0, to = 89.0, step = 1e-9 }",
    );
    sweep(
        "finer.toml",
        "inclination_deg = { from = 0.0, to = 89.0, step = 1e-5 }",
    );
    let seeds: Vec<String> = (0..101).map(|k| k.to_string()).collect();
    sweep(
        "product.toml",
        &format!(
            "inclination_deg = {{ from = 20.0, to = 29.9, step = 0.1 }}\nseeds = [{}]",
            seeds.join(", ")
        ),
    );
    sweep("one.toml", "seeds = [1]");
    let cases: [(&[&str], &[&str]); 6] = [
        (
            &["sweep", "fine.toml", "-o", "out"],
            &[
                "fine.toml:3",
                "axes.inclination_deg",
                "8.9000e10 angles",
                "10000 points",
            ],
        ),
        (
            &["sweep", "finer.toml", "-o", "out", "--emit", "slurm"],
            &["8.9000e6 angles"],
        ),
        (
            &["sweep", "product.toml", "-o", "out"],
            &[
                "key `axes`",
                "100 angles × 1 scenes × 1 ζ × 101 seeds make 10100 points",
            ],
        ),
        (
            &["sweep", "one.toml", "-o", "out", "--threads", "5000"],
            &["--threads 5000: more than 4 per CPU"],
        ),
        (
            &[
                "sweep",
                "one.toml",
                "-o",
                "out",
                "--threads",
                "2",
                "--jobs",
                "10000",
            ],
            &["--jobs 10000: more than 4 per CPU"],
        ),
        (
            &["sweep", "one.toml", "-o", "out", "--threads", "0"],
            &["--threads 0: give at least 1"],
        ),
    ];
    for (args, wanted) in cases {
        assert_refused(&chute_sim(d, args, &[]), wanted);
    }
    assert!(!d.join("out").exists(), "a refused sweep made its folder");
}

/// Starts `chute-sim` with `args` in `dir`, its own base cache, stderr piped.
fn spawn_chute_sim(dir: &Path, args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_chute-sim"))
        .args(args)
        .current_dir(dir)
        .env("CHUTE_CACHE_DIR", dir.join("cache"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Runs `chute-sim` with `args` in `dir`, killed after `limit`: its exit status (`None`
/// when killed) and stderr, for commands that used to hang.
fn chute_sim_within(dir: &Path, args: &[&str], limit: Duration) -> (Option<i32>, String) {
    let mut child = spawn_chute_sim(dir, args);
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > limit {
            child.kill().unwrap();
            child.wait().unwrap();
            return (None, String::new());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (child.wait().unwrap().code(), stderr)
}

#[test]
fn windows_shorter_than_ten_energy_samples_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let half = "duration = 0.5";
    scene_with(
        d,
        "short.toml",
        "duration = 1.0",
        &format!("{half}\nwindow = 1e-12"),
    );
    scene_with(d, "ok.toml", "duration = 1.0", half);
    // The energy interval of the tiny scene is 0.02 (rounded to whole steps: 0.020002).
    let limit = Duration::from_secs(10);
    let (code, err) = chute_sim_within(d, &["run", "short.toml", "--quiet"], limit);
    assert_eq!(code, Some(1), "{err}");
    for w in [
        "short.toml:25",
        "key `run.window`",
        "value 1e-12",
        "10 energy samples",
        "0.200021",
    ] {
        assert!(err.contains(w), "no `{w}` in: {err}");
    }
    let (code, err) = chute_sim_within(d, &["run", "ok.toml", "-o", "ok.mcap", "--quiet"], limit);
    assert_eq!(code, Some(0), "{err}");
    let (code, err) = chute_sim_within(d, &["judge", "ok.mcap", "--window", "1e-9"], limit);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("--window 1e-9 spans fewer than 10"), "{err}");
    // Ten samples are enough.
    let (code, err) = chute_sim_within(d, &["judge", "ok.mcap", "--window", "0.2001"], limit);
    assert_eq!(code, Some(0), "{err}");
}

#[test]
fn an_overpacked_box_is_refused_by_plan_and_run_with_the_room_it_needs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // 2000 spheres of l = 0.125 in a 3l × 3l × 3l box: V = 2000 · π/6 · l³ = 2.045, over
    // 0.375² at a packing of 0.64 that is 22.73 high; with the base (at least one diameter,
    // 0.125) and a particle length on top, 22.98, against a box top of 0.375.
    let packed = scene_with(d, "packed.toml", "count = 96", "count = 2000");
    let text = std::fs::read_to_string(&packed)
        .unwrap()
        .replace("[3.0, 32.0, 3.0]", "[3.0, 3.0, 3.0]");
    std::fs::write(&packed, text).unwrap();
    let wanted = [
        "packed.toml:21",
        "key `box.size_in_lengths`",
        "2000 particles fill 22.7256 of height",
        "22.9756 in all, but the box is 0.3750 high",
        "`particles.count`",
    ];
    assert_refused(&chute_sim(d, &["plan", "packed.toml"], &[]), &wanted);
    assert_refused(
        &chute_sim(d, &["run", "packed.toml", "--quiet"], &[]),
        &wanted,
    );
    assert!(!d.join("run.mcap").exists());
    // The shipped tiny scene (96 spheres under a box 4.0 high) is accepted.
    std::fs::write(d.join("tiny.toml"), TINY).unwrap();
    let plan = chute_sim(d, &["plan", "tiny.toml"], &[]);
    assert!(plan.success, "{}", plan.stderr);
}

/// Starts `chute-sim` with `args` in `dir` (stderr piped), sends it SIGTERM once `ready`
/// holds (polled every 10 ms) and returns its exit code (`None`: killed by the signal)
/// and stderr.
fn terminated_when(dir: &Path, args: &[&str], ready: impl Fn() -> bool) -> (Option<i32>, String) {
    let mut child = spawn_chute_sim(dir, args);
    let started = Instant::now();
    while !ready() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "ended before the signal"
        );
        assert!(started.elapsed() < Duration::from_secs(60), "never ready");
        std::thread::sleep(Duration::from_millis(10));
    }
    // SAFETY: kill with the id of our own child, which has not been reaped yet.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let stopped = Instant::now();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    let status = child.wait().unwrap();
    // The next check of the settling or output step of the run is milliseconds away.
    assert!(
        stopped.elapsed() < Duration::from_secs(10),
        "{:?}",
        stopped.elapsed()
    );
    (status.code(), stderr)
}

#[test]
fn sigterm_while_the_base_settles_stops_with_status_130_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A 24l × 24l slab (about 2300 spheres) settles for seconds on the CPU engine.
    scene_with(d, "wide.toml", "[3.0, 32.0, 3.0]", "[24.0, 32.0, 24.0]");
    let started = Instant::now();
    let (code, err) = terminated_when(d, &["run", "wide.toml"], || {
        started.elapsed() > Duration::from_millis(300)
    });
    assert_eq!(code, Some(130), "{err}");
    // The phase is said before it starts, and how it was stopped after.
    assert!(err.contains("settling the base: a slab of about"), "{err}");
    assert!(err.contains("interrupted while the base of"), "{err}");
    assert!(!d.join("run.mcap").exists());
    assert!(std::fs::read_dir(d.join("cache")).map_or(true, |mut c| c.next().is_none()));
}

#[test]
fn sigterm_while_stepping_checkpoints_ends_the_file_and_resume_continues() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    scene_with(d, "long.toml", "duration = 1.0", "duration = 1000.0");
    let file = d.join("run.mcap");
    // The run writes its header once set up; a few output steps later it is stepping.
    let (code, err) = terminated_when(d, &["run", "long.toml", "--quiet"], || {
        std::fs::metadata(&file).is_ok_and(|m| m.len() > 20_000)
    });
    assert_eq!(code, Some(130), "{err}");
    let r = TrajectoryReader::open(&file).unwrap();
    let end = r.run_end().unwrap().expect("an end record");
    assert_eq!(end.reason, chute_formats::EndReason::Interrupted);
    let checkpoint = r.last_checkpoint().unwrap().expect("a checkpoint");
    assert_eq!(
        checkpoint.step, end.step,
        "the checkpoint is the state it stopped at"
    );
    let resumed = chute_sim(
        d,
        &[
            "resume",
            "run.mcap",
            "--duration",
            &format!("{}", end.time + 0.1),
            "--quiet",
        ],
        &[],
    );
    assert!(resumed.success, "{}", resumed.stderr);
}

#[test]
fn one_writer_per_file_and_neither_run_nor_resume_replaces_a_file_unasked() {
    let dir = tiny_dir();
    let d = dir.path();
    let quick = ["--duration", "0.3", "--quiet"];
    let ok = |o: Outcome| assert!(o.success, "{}", o.stderr);
    let refused = |o: Outcome, wanted: &str| {
        assert!(!o.success, "accepted");
        assert!(o.stderr.contains(wanted), "no `{wanted}` in: {}", o.stderr);
    };
    let run = |more: &[&str]| {
        chute_sim(
            d,
            &[&["run", "tiny.toml", "-o", "a.mcap"], &quick[..], more].concat(),
            &[],
        )
    };
    ok(run(&[]));
    refused(run(&[]), "a.mcap: exists; give --force to replace it");
    ok(run(&["--force"]));
    ok(chute_sim(
        d,
        &words("resume a.mcap --duration 0.4 --quiet"),
        &[],
    ));
    let part1 = std::fs::read(d.join("a.part1.mcap")).unwrap();
    refused(
        chute_sim(
            d,
            &words("resume a.mcap --duration 0.5 -o tiny.toml --quiet"),
            &[],
        ),
        "tiny.toml: exists; resume never replaces a file",
    );
    assert_eq!(std::fs::read(d.join("a.part1.mcap")).unwrap(), part1);
    assert!(!d.join("a.part2.mcap").exists());

    // A run still writing b.mcap holds its lock: a second writer and a resume are refused
    // with its pid, and a reader says the file is still being written.
    scene_with(d, "long.toml", "duration = 1.0", "duration = 1000.0");
    let file = d.join("b.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_chute-sim"))
        .args(["run", "long.toml", "-o", "b.mcap", "--quiet"])
        .current_dir(d)
        .env("CHUTE_CACHE_DIR", d.join("cache"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !std::fs::metadata(&file).is_ok_and(|m| m.len() > 20_000) {
        assert!(started.elapsed() < Duration::from_secs(60), "never wrote");
        std::thread::sleep(Duration::from_millis(10));
    }
    let by = format!("being written by process {}", child.id());
    let second = chute_sim(d, &words("run long.toml -o b.mcap --force --quiet"), &[]);
    refused(second, &format!("b.mcap: is {by}"));
    refused(
        chute_sim(d, &["resume", "b.mcap", "--quiet"], &[]),
        &format!("b.mcap: is still {by}"),
    );
    let recovery = TrajectoryReader::open(&file)
        .unwrap()
        .recovery()
        .cloned()
        .unwrap();
    assert_eq!(recovery.writer.and_then(|w| w.pid), Some(child.id()));
    assert!(
        recovery.warning.contains(&format!("still {by}")),
        "{}",
        recovery.warning
    );
    // SAFETY: our child, not reaped yet.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    assert_eq!(child.wait().unwrap().code(), Some(130));
    let r = TrajectoryReader::open(&file).unwrap();
    assert!(r.recovery().is_none() && r.run_end().unwrap().is_some());
}

#[test]
fn messages_say_what_is_wrong_in_the_users_terms() {
    let dir = tiny_dir();
    let d = dir.path();
    let said = |args: &[&str]| {
        let o = chute_sim(d, args, &[]);
        (o.success, o.stderr + &o.stdout)
    };
    let (ok, _) = said(&words("run tiny.toml --duration 0.3 -o a.mcap --quiet"));
    assert!(ok);
    // Resuming a finished run, or to a length before its checkpoint, runs nothing new.
    let (ok, e) = said(&["resume", "a.mcap", "--quiet"]);
    assert!(
        !ok && e.contains("a.mcap: the run completed at step"),
        "{e}"
    );
    let (ok, e) = said(&words("resume a.mcap --duration 0.1 --quiet"));
    assert!(
        !ok && e.contains("ends at or before the checkpoint it would resume from"),
        "{e}"
    );
    assert!(!d.join("a.part1.mcap").exists());
    // `info` in words, not Rust's debug text.
    let (ok, e) = said(&["info", "a.mcap", "--fast"]);
    assert!(
        ok && e.contains("ended         completed at step") && e.contains("\nregime        "),
        "{e}"
    );
    assert!(
        !e.contains("Completed") && !e.contains("Undetermined"),
        "{e}"
    );
    // The OS message once.
    let (ok, e) = said(&["info", "missing.mcap"]);
    assert!(
        !ok && e.matches("No such file or directory").count() == 1,
        "{e}"
    );
    // A trajectory through a FIFO is not "not an MCAP file".
    let fifo = d.join("pipe.mcap");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let (ok, e) = said(&["info", "pipe.mcap"]);
    assert!(
        !ok && e.contains("pipe.mcap: invalid input: not a regular file"),
        "{e}"
    );
    // Overflowing particles name the particle keys, not an output interval.
    scene_with(d, "huge.toml", "zeta = 1.0", "zeta = 1e308");
    let (ok, e) = said(&["plan", "huge.toml"]);
    assert!(
        !ok && e.contains("key `particles`: the time step Δt = NaN"),
        "{e}"
    );
    assert!(!e.contains("output."), "{e}");
    // A name without room for its parts is refused before the run, not at its resume.
    let long = format!("{}.mcap", "n".repeat(245));
    let (ok, e) = said(&["run", "tiny.toml", "-o", &long, "--quiet"]);
    assert!(
        !ok && e.contains("leaves no room for the names of its resumed parts"),
        "{e}"
    );
    // A cache folder that cannot be made is said, and the run goes on.
    let (ok, e) = said(&words(
        "run tiny.toml --duration 0.05 -o c.mcap --cache-dir tiny.toml/cache",
    ));
    assert!(
        ok && e.contains("warning: base not cached in tiny.toml/cache"),
        "{e}"
    );
    // A HOME that does not exist is not created for the cache.
    let nowhere = d.join("nowhere");
    let o = Command::new(env!("CARGO_BIN_EXE_chute-sim"))
        .args([
            "run",
            "tiny.toml",
            "--duration",
            "0.05",
            "-o",
            "h.mcap",
            "--quiet",
        ])
        .current_dir(d)
        .env_remove("CHUTE_CACHE_DIR")
        .env_remove("XDG_CACHE_HOME")
        .env("HOME", &nowhere)
        .env("TMPDIR", &nowhere)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!nowhere.exists());
}

#[test]
fn judge_says_when_earlier_parts_of_the_run_are_missing() {
    let dir = tiny_dir();
    let d = dir.path();
    let run = chute_sim(
        d,
        &words("run tiny.toml --duration 0.3 -o b.mcap --quiet"),
        &[],
    );
    assert!(run.success, "{}", run.stderr);
    let resumed = chute_sim(d, &words("resume b.mcap --duration 0.5 --quiet"), &[]);
    assert!(resumed.success, "{}", resumed.stderr);
    let whole = chute_sim(d, &["judge", "b.part1.mcap"], &[]);
    assert!(
        whole.success && !whole.stderr.contains("warning"),
        "{}",
        whole.stderr
    );
    std::fs::rename(d.join("b.mcap"), d.join("elsewhere.mcap")).unwrap();
    let alone = chute_sim(d, &["judge", "b.part1.mcap"], &[]);
    assert!(alone.success, "{}", alone.stderr);
    assert!(
        alone
            .stderr
            .contains("warning: b.mcap (an earlier part of its run) is not beside b.part1.mcap"),
        "{}",
        alone.stderr
    );
}

#[test]
fn resume_of_a_resumed_part_continues_from_the_latest_part_into_the_next_free_one() {
    let dir = tiny_dir();
    let d = dir.path();
    let ok = |args: &[&str]| {
        let o = chute_sim(d, args, &[]);
        assert!(o.success, "{args:?}: {}", o.stderr);
        o.stderr
    };
    ok(&words("run tiny.toml --duration 0.3 -o cc.mcap --quiet"));
    ok(&["resume", "cc.mcap", "--duration", "0.6"]);
    let part1 = std::fs::read(d.join("cc.part1.mcap")).unwrap();
    // `resume cc.mcap` again: cc.part1.mcap extends the run, so the run goes on from it
    // into cc.part2.mcap (it used to be refused, and before that to replace cc.part1.mcap).
    let said = ok(&["resume", "cc.mcap", "--duration", "0.9"]);
    assert!(
        said.contains("cc.mcap was resumed before: continuing from its latest part, cc.part1.mcap"),
        "{said}"
    );
    assert_eq!(std::fs::read(d.join("cc.part1.mcap")).unwrap(), part1);
    let latest = TrajectoryReader::open(&d.join("cc.part2.mcap")).unwrap();
    let earlier = TrajectoryReader::open(&d.join("cc.part1.mcap")).unwrap();
    assert_eq!(latest.header().part, 2);
    assert_eq!(latest.header().run_id, earlier.header().run_id);
    // It starts from the last checkpoint of part 1, and runs to the new length.
    let from = earlier.last_checkpoint().unwrap().unwrap();
    assert!(
        said.contains(&format!("at step {} (t = {:.4})", from.step, from.time))
            && said.contains("into cc.part2.mcap (part 2)"),
        "{said}"
    );
    let end = latest.run_end().unwrap().unwrap();
    assert!((end.time - 0.9).abs() < 1e-3, "{}", end.time);
    // A file under the next part's name that belongs to another run is not taken for one.
    ok(&words("run tiny.toml --duration 0.3 -o other.mcap --quiet"));
    std::fs::copy(d.join("other.mcap"), d.join("cc.part3.mcap")).unwrap();
    let foreign = std::fs::read(d.join("cc.part3.mcap")).unwrap();
    let o = chute_sim(d, &words("resume cc.mcap --duration 1.2 --quiet"), &[]);
    assert!(!o.success);
    assert!(
        o.stderr.contains("cc.part3.mcap: holds part 0 of run")
            && o.stderr.contains("resume never replaces a file"),
        "{}",
        o.stderr
    );
    assert_eq!(std::fs::read(d.join("cc.part3.mcap")).unwrap(), foreign);
    assert!(!d.join("cc.part4.mcap").exists());
}

#[test]
fn an_overflowing_density_and_until_steady_at_zero_inclination_are_refused_at_their_keys() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // density = 1e300 used to run into "non-finite force … reduce the time step".
    scene_with(d, "dense.toml", "density = 2500.0", "density = 1e300");
    let o = chute_sim(d, &["plan", "dense.toml"], &[]);
    assert_refused(
        &o,
        &[
            "dense.toml",
            "particles.density",
            "must be in [1e-12, 1e12]",
        ],
    );
    // θ = 0 with until = "steady" used to stop on a settling layer called steady.
    let flat = TINY
        .replace("inclination_deg = 25.0", "inclination_deg = 0.0")
        .replace("duration = 1.0", "until = \"steady\"\nmax_duration = 5.0");
    std::fs::write(d.join("flat.toml"), flat).unwrap();
    let o = chute_sim(d, &["plan", "flat.toml"], &[]);
    assert_refused(
        &o,
        &[
            "flat.toml",
            "run.until",
            "at inclination_deg = 0 nothing drives one",
        ],
    );
}

#[test]
fn a_settling_base_reports_its_progress_every_few_seconds() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // An uncached 40l × 40l slab, some 6000 spheres: a minute or more of settling, which
    // used to pass without a word after its announcement.
    scene_with(d, "wide.toml", "[3.0, 32.0, 3.0]", "[40.0, 32.0, 40.0]");
    let mut child = spawn_chute_sim(d, &["run", "wide.toml"]);
    let stderr = child.stderr.take().unwrap();
    let (lines, seen) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(std::io::BufReader::new(stderr)) {
            let Ok(line) = line else { break };
            if lines.send(line).is_err() {
                break;
            }
        }
    });
    let started = Instant::now();
    let mut reports = Vec::new();
    while reports.len() < 2 {
        let line = seen
            .recv_timeout(Duration::from_secs(20))
            .expect("no progress line within 20 s");
        if line.starts_with("settling the base: t = ") {
            reports.push((started.elapsed(), line));
        }
    }
    // SAFETY: kill with the id of our own child, which has not been reaped yet.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    assert_eq!(child.wait().unwrap().code(), Some(130));
    // A line every 2 s of wall time, each with the settling time and the energy.
    let gap = reports[1].0 - reports[0].0;
    assert!(gap >= Duration::from_millis(1900), "{gap:?}");
    for (_, line) in &reports {
        assert!(
            line.contains(" of at most 200 √(2R/g), largest kinetic energy ")
                && line.contains(" m g 2R ("),
            "{line}"
        );
    }
}

#[test]
fn replicas_judged_together_must_be_runs_of_one_scene_with_different_seeds() {
    let dir = tiny_dir();
    let d = dir.path();
    scene_with(d, "seed2.toml", "seed = 1", "seed = 2");
    let steeper = TINY
        .replace("seed = 1", "seed = 3")
        .replace("inclination_deg = 25.0", "inclination_deg = 30.0");
    std::fs::write(d.join("steeper.toml"), steeper).unwrap();
    for (scene, out) in [
        ("tiny.toml", "a.mcap"),
        ("seed2.toml", "b.mcap"),
        ("steeper.toml", "c.mcap"),
        ("tiny.toml", "a2.mcap"),
    ] {
        let run = chute_sim(
            d,
            &["run", scene, "--duration", "0.5", "-o", out, "--quiet"],
            &[],
        );
        assert!(run.success, "{}", run.stderr);
    }
    // Two replicas of half a time unit: judged together, and still in their transient (the
    // JSON names why).
    let ok = chute_sim(d, &words("judge a.mcap b.mcap --json"), &[]);
    assert!(ok.success, "{}", ok.stderr);
    let v: serde_json::Value = serde_json::from_str(&ok.stdout).unwrap();
    assert_eq!(v["regime"], "Relaxing", "{v}");
    assert_eq!(v["members"][1]["seed"], 2, "{v}");
    assert!(
        v["detail"]
            .as_str()
            .unwrap()
            .contains("transient has not ended"),
        "{v}"
    );
    // A replica interrupted and resumed is judged as its whole run, whichever part names it.
    let run = chute_sim(
        d,
        &[
            "run",
            "seed2.toml",
            "--duration",
            "0.3",
            "-o",
            "parts.mcap",
            "--quiet",
        ],
        &[],
    );
    assert!(run.success, "{}", run.stderr);
    let resumed = chute_sim(d, &words("resume parts.mcap --duration 0.5 --quiet"), &[]);
    assert!(resumed.success, "{}", resumed.stderr);
    assert!(d.join("parts.part1.mcap").exists());
    let by_first = chute_sim(d, &words("judge a.mcap parts.mcap --json"), &[]);
    assert!(by_first.success, "{}", by_first.stderr);
    let v2: serde_json::Value = serde_json::from_str(&by_first.stdout).unwrap();
    assert_eq!(
        (&v2["statistics"], &v2["stretch"], &v2["detail"]),
        (&v["statistics"], &v["stretch"], &v["detail"]),
        "judged by its first part, the resumed run is not the whole run"
    );
    assert_refused(
        &chute_sim(d, &words("judge a.mcap a2.mcap"), &[]),
        &["a2.mcap", "has seed 1, as a.mcap has"],
    );
    assert_refused(
        &chute_sim(d, &words("judge a.mcap c.mcap"), &[]),
        &["c.mcap: is not a replica of a.mcap: its gravity differs"],
    );
    assert_refused(
        &chute_sim(d, &words("judge a.mcap b.mcap --checks"), &[]),
        &["--checks"],
    );
    assert_refused(
        &chute_sim(d, &words("judge a.mcap --json"), &[]),
        &["two or more run files"],
    );
}
