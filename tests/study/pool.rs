//! Runs the study's jobs a few at a time, each in a child process of this program: the
//! branches are independent, a child's CPU seconds are its own, and a job that was killed
//! leaves no cost file, so the next start runs it again and skips the completed ones.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use crate::study::common::Mode;
use crate::study::plateau::{Flow, Job};

/// The wall seconds per time unit of each flow's reference on one core: measured by its
/// completed spin-ups, else the flow's expectation.
pub fn seconds_per_time(work: &Path, flows: &[Flow]) -> Vec<f64> {
    (0..flows.len())
        .map(|flow| {
            let measured: Vec<f64> = crate::study::plateau::SEEDS
                .iter()
                .filter_map(|&seed| Job::SpinUp { flow, seed }.cost(work, flows))
                .map(|c| c.wall_per_time())
                .collect();
            if measured.is_empty() {
                flows[flow].expected_seconds_per_time
            } else {
                measured.iter().sum::<f64>() / measured.len() as f64
            }
        })
        .collect()
}

/// Expected wall seconds of the jobs of `jobs` not yet completed, run `parallel` at a time.
pub fn remaining_seconds(work: &Path, flows: &[Flow], jobs: &[Job], parallel: usize) -> f64 {
    let per_time = seconds_per_time(work, flows);
    jobs.iter()
        .filter(|j| j.cost(work, flows).is_none())
        .map(|j| j.expected_seconds(work, flows, per_time[j.flow()]))
        .sum::<f64>()
        .max(0.0)
        / parallel.max(1) as f64
}

/// Runs every job of `jobs` that has not completed, `parallel` at a time, longest first, each as
/// `<this program> [--quick] --work WORK job ID` with its output in `ID.log`; returns the
/// names of the jobs that failed (the others' results are in the work folder).
pub fn run_jobs(
    mode: Mode,
    work: &Path,
    flows: &[Flow],
    jobs: &[Job],
    parallel: usize,
) -> Result<Vec<String>> {
    // Longest first (popped from the end), so that the last jobs running side by side are
    // short ones and no core idles long at the end.
    let per_time = seconds_per_time(work, flows);
    let expected = |j: &Job| j.expected_seconds(work, flows, per_time[j.flow()]);
    let mut waiting: Vec<&Job> = jobs
        .iter()
        .filter(|j| j.cost(work, flows).is_none())
        .collect();
    waiting.sort_by(|a, b| expected(a).total_cmp(&expected(b)));
    let (total, mut running, mut failed) = (waiting.len(), Vec::new(), Vec::new());
    let mut last_report = Instant::now();
    while !waiting.is_empty() || !running.is_empty() {
        while running.len() < parallel.max(1) {
            let Some(job) = waiting.pop() else { break };
            running.push(Running {
                id: job.id(flows),
                child: spawn(mode, work, &job.id(flows))?,
                started: Instant::now(),
                expected: expected(job),
            });
        }
        std::thread::sleep(Duration::from_millis(200));
        if last_report.elapsed() >= PROGRESS_INTERVAL {
            last_report = Instant::now();
            let done = total - waiting.len() - running.len();
            eprintln!("  [{done}/{total} done] running: {}", progress(&running));
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].child.try_wait()? {
                None => k += 1,
                Some(status) => {
                    let Running { id, .. } = running.swap_remove(k);
                    let done = total - waiting.len() - running.len();
                    eprintln!("  [{done}/{total}] {id}: {status}");
                    if !status.success() {
                        failed.push(id);
                    }
                }
            }
        }
    }
    Ok(failed)
}

/// How often a study says where its running jobs stand: some run for over an hour.
const PROGRESS_INTERVAL: Duration = Duration::from_secs(300);

/// A job running in a child process.
struct Running {
    id: String,
    child: Child,
    started: Instant,
    /// Wall seconds it was expected to take when it started.
    expected: f64,
}

/// The running jobs, each with the minutes it has run and was expected to take.
fn progress(running: &[Running]) -> String {
    running
        .iter()
        .map(|r| {
            format!(
                "{} ({:.0} of about {:.0} min)",
                r.id,
                r.started.elapsed().as_secs_f64() / 60.0,
                r.expected / 60.0
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Starts the job `id` in a child process. One thread each for its engine (rayon) and for
/// llvmpipe's rasteriser, unless the caller chose otherwise, so that `parallel` jobs share
/// as many cores and each job's cost is that of one core.
fn spawn(mode: Mode, work: &Path, id: &str) -> Result<Child> {
    let log = work.join(format!("{id}.log"));
    std::fs::create_dir_all(log.parent().expect("a job's folder"))?;
    let out = std::fs::File::create(&log).with_context(|| format!("{}", log.display()))?;
    let mut command = Command::new(this_program()?);
    if mode.quick {
        command.arg("--quick");
    }
    command.arg("--work").arg(work).arg("job").arg(id);
    for (key, value) in [("RAYON_NUM_THREADS", "1"), ("LP_NUM_THREADS", "1")] {
        if std::env::var_os(key).is_none() {
            command.env(key, value);
        }
    }
    Ok(command
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out)
        .spawn()?)
}

/// The program this process runs, to start its children with. On Linux `/proc/self/exe`,
/// which a child started through it resolves to the same file even when a rebuild has
/// replaced it since (its name then reads `… (deleted)`, and a study started before a
/// `cargo build` would fail at its next job); elsewhere the program's path.
fn this_program() -> Result<std::path::PathBuf> {
    let proc_self = Path::new("/proc/self/exe");
    if proc_self.exists() {
        return Ok(proc_self.to_path_buf());
    }
    Ok(std::env::current_exe()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Set in the environment of the copy that [`a_child_starts_even_after_a_rebuild_replaced_the_program`]
    /// runs: the copy's probe then removes its own file before starting a child.
    const PROBE: &str = "CHUTE_POOL_PROBE";

    /// A study's program replaced while the study runs (a `cargo build` meanwhile) still
    /// starts its next child: a copy of this test program removes its own file and then
    /// starts itself through [`this_program`].
    #[test]
    fn a_child_starts_even_after_a_rebuild_replaced_the_program() {
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join("study-program");
        std::fs::copy(std::env::current_exe().unwrap(), &copy).unwrap();
        let out = Command::new(&copy)
            .args([
                "--exact",
                "study::pool::tests::probe",
                "--ignored",
                "--nocapture",
            ])
            .env(PROBE, "1")
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success() && text.contains("child started"),
            "{text}"
        );
        assert!(!copy.exists(), "the probe did not remove its program");
    }

    /// The probe of the test above (it does nothing unless run by it).
    #[test]
    #[ignore = "run by a_child_starts_even_after_a_rebuild_replaced_the_program"]
    fn probe() {
        if std::env::var_os(PROBE).is_none() {
            return;
        }
        std::fs::remove_file(std::env::current_exe().unwrap()).unwrap();
        let status = Command::new(this_program().unwrap())
            .arg("--list")
            .stdout(Stdio::null())
            .status()
            .unwrap();
        assert!(status.success());
        println!("child started");
    }
}
