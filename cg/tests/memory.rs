//! Memory bounded whatever the number of widths (docs/cg.md, "Memory"): the peak RSS of
//! chute-cg against the estimate it plans with, and the budget it refuses beyond. Alone in
//! its test binary, so that the peak of the measured child is not confused with the
//! allocations of other tests running in this process (a child's high-water mark starts
//! from its parent's, which is subtracted).

mod common;

use std::path::PathBuf;

use chute_cg::output;
use common::*;

fn cli() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_chute-cg"))
}

/// What a measured chute-cg run did: exit success, stderr, and its own peak RSS in bytes.
struct Measured {
    success: bool,
    stderr: String,
    peak_bytes: u64,
}

/// Runs chute-cg with `args` on two threads, its address space capped at `address_space`
/// bytes when given, and measures its peak RSS with `wait4` (the kernel's high-water mark
/// of that process alone, less the share of this test process it starts from).
// The child is reaped by `wait4`, not `Child::wait`, which clippy cannot see.
#[allow(clippy::zombie_processes)]
fn chute_cg_measured(args: &[&str], address_space: Option<u64>) -> Measured {
    use std::os::unix::process::CommandExt;
    let mut command = std::process::Command::new(cli());
    command
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    if let Some(limit) = address_space {
        let cap = libc::rlimit {
            rlim_cur: limit,
            rlim_max: limit,
        };
        // SAFETY: setrlimit is async-signal-safe, called in the child before its exec.
        unsafe {
            command.pre_exec(move || {
                if libc::setrlimit(libc::RLIMIT_AS, &cap) == 0 {
                    Ok(())
                } else {
                    Err(std::io::Error::last_os_error())
                }
            });
        }
    }
    let mut own: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to a writable rusage.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut own) };
    let mut child = command.spawn().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    let (mut status, mut usage) = (0, unsafe { std::mem::zeroed::<libc::rusage>() });
    // SAFETY: a child of this process, reaped once, into valid pointers.
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32, "wait4 failed");
    Measured {
        success: libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
        stderr,
        peak_bytes: (usage.ru_maxrss - own.ru_maxrss.min(usage.ru_maxrss)) as u64 * 1024,
    }
}

/// `count` distinct widths from `first` in steps of 1e-6, as `--w` takes them.
fn width_list(first: f64, count: usize) -> String {
    (0..count)
        .map(|k| format!("{:.6}", first + k as f64 * 1e-6))
        .collect::<Vec<_>>()
        .join(",")
}

/// Grid points of those widths over the synthetic box (1 high, spacing w/2).
fn grid_points(first: f64, count: usize) -> u64 {
    (0..count)
        .map(|k| {
            let w: f64 = format!("{:.6}", first + k as f64 * 1e-6).parse().unwrap();
            (1.0 / (0.5 * w)).floor() as u64 + 1
        })
        .sum()
}

/// Start-up and buffers of chute-cg besides its sums and rows (12 MB measured at 10 widths).
const CG_START_BYTES: u64 = 30_000_000;

#[test]
fn peak_memory_of_many_widths_stays_within_the_estimate_without_the_table_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 26, 4, 26);
    // 200 widths of about 1,000 grid points each: a table of about 100 MB, which used to
    // be held whole as text on top of the sums and rows.
    let points = grid_points(0.002, 200);
    let out = dir.path().join("out");
    let widths = width_list(0.002, 200);
    let run = chute_cg_measured(
        &[
            "profile",
            "--quiet",
            "--no-plots",
            "--w",
            &widths,
            "-o",
            out.to_str().unwrap(),
            path.to_str().unwrap(),
        ],
        None,
    );
    assert!(run.success, "{}", run.stderr);
    // 200 widths: T^k_direct's first-pass sums (1.4 kB a point) would outweigh the rest.
    assert!(
        run.stderr.contains("T^k_direct summed in a second pass"),
        "{}",
        run.stderr
    );
    let table = std::fs::metadata(out.join(output::PROFILES_CSV))
        .unwrap()
        .len();
    let estimate = chute_cg::profile::memory_estimate(200, points, grid_points(0.002, 1), false);
    eprintln!(
        "{points} grid points: peak {} MB, estimate {} MB, table {} MB",
        run.peak_bytes / 1_000_000,
        estimate / 1_000_000,
        table / 1_000_000
    );
    // The estimate is the docs' formula: within 10 % of it plus the start-up.
    assert!(
        run.peak_bytes < estimate + estimate / 10 + CG_START_BYTES,
        "peak {} B against the estimate {estimate} B",
        run.peak_bytes
    );
}

#[test]
fn a_width_set_beyond_the_memory_budget_is_refused_before_allocating_and_one_within_it_runs_within_it(
) {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 27, 3, 27);
    // An address space of 1 GB: the budget is half of it.
    let cap = 1_000_000_000;
    let budget_mb = cap / 2 / 1_000_000;
    let profile = |widths: &str, out: &str| {
        chute_cg_measured(
            &[
                "profile",
                "--quiet",
                "--no-plots",
                "--no-direct",
                "--w",
                widths,
                "-o",
                out,
                path.to_str().unwrap(),
            ],
            Some(cap),
        )
    };
    // 2,000 widths of about 1,000 points: about 1.5 GB.
    let points = grid_points(0.002, 2000);
    let refused = profile(
        &width_list(0.002, 2000),
        dir.path().join("a").to_str().unwrap(),
    );
    assert!(!refused.success);
    let wanted = format!(
        "parameter w = 2000 widths: their grids have {points} points in all, whose sums and profiles need about {} MB",
        chute_cg::profile::memory_estimate(2000, points, grid_points(0.002, 1), false).div_ceil(1_000_000)
    );
    assert!(
        refused.stderr.contains(&wanted),
        "no `{wanted}` in: {}",
        refused.stderr
    );
    assert!(
        refused
            .stderr
            .contains(&format!("beyond the memory budget of {budget_mb} MB")),
        "{}",
        refused.stderr
    );
    assert!(
        refused.peak_bytes < CG_START_BYTES,
        "refused after {} B",
        refused.peak_bytes
    );
    // 600 widths (about 600,000 points) fit the budget, whatever the threads: the sums of
    // each width exist once.
    let points = grid_points(0.002, 600);
    assert!(
        chute_cg::profile::memory_estimate(600, points, grid_points(0.002, 1), false) < cap / 2
    );
    let within = profile(
        &width_list(0.002, 600),
        dir.path().join("b").to_str().unwrap(),
    );
    assert!(within.success, "{}", within.stderr);
    assert!(within.peak_bytes < cap / 2, "peak {} B", within.peak_bytes);
}
