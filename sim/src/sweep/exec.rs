//! Running the points of a sweep: their chains side by side in `jobs` threads, each with
//! its own rayon pool, skipping finished points and resuming killed ones from their last
//! checkpoint.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use std::path::Path;

use chute_formats::EndReason;

use super::chain::{continued_scene, run_chain, Start};
use super::dir::{state_of, PointState, SweepDir};
use super::file::Point;
use super::SweepError;
use crate::resume;
use crate::run::{make_engine, run, RunOptions, RunSummary};
use crate::setup::{build_scene, default_cache_dir};

/// How to run the points.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Points run at the same time.
    pub jobs: usize,
    /// Threads in all, divided between the jobs.
    pub threads: usize,
    /// No progress lines and no run warnings.
    pub quiet: bool,
    /// Each point of a chain starts from the final state of the one before it, where that
    /// one flowed (the sweep's `continuation`).
    pub continuation: bool,
    /// Set from outside (Ctrl-C) to stop every running point with a checkpoint.
    pub stop: Arc<AtomicBool>,
}

/// Most threads per CPU this process may use that `--threads` (and `--jobs`) may ask
/// for: more only make the points wait for each other (`--threads 5000` on two cores
/// waited 40 s before a 0.1 s point started).
pub const MAX_THREADS_PER_CPU: usize = 4;

impl Settings {
    /// Refuses `--jobs` and `--threads` (when given) of zero or above
    /// [`MAX_THREADS_PER_CPU`] per CPU of the `cpus` this process may use, before any
    /// thread or pool is made.
    pub fn check_counts(
        jobs: usize,
        threads: Option<usize>,
        cpus: usize,
    ) -> Result<(), SweepError> {
        let most = MAX_THREADS_PER_CPU * cpus.max(1);
        let named = [("--jobs", Some(jobs)), ("--threads", threads)];
        for (option, value) in named {
            match value {
                Some(0) => return Err(SweepError::Usage(format!("{option} 0: give at least 1"))),
                Some(n) if n > most => {
                    return Err(SweepError::Usage(format!(
                        "{option} {n}: more than {MAX_THREADS_PER_CPU} per CPU this process may use ({cpus} CPUs, at most {most}); more only make the points wait for each other"
                    )))
                }
                _ => {}
            }
        }
        Ok(())
    }
}

/// How a point's run went in this invocation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Already finished before: not run.
    Skipped,
    /// Ran to its end (completed or blew up).
    Finished,
    /// Stopped by an interrupt; a later sweep resumes it.
    Interrupted,
}

/// Counts behind the progress lines.
struct Progress {
    total: usize,
    done: usize,
    running: usize,
    /// Wall seconds of the points run to their end here (for the ETA).
    times: Vec<f64>,
    started: Instant,
}

impl Progress {
    fn line(&self, jobs: usize) -> String {
        let left = self.total.saturating_sub(self.done + self.running);
        let eta = if self.times.is_empty() {
            "ETA unknown".to_string()
        } else {
            // Each running point is taken as half done.
            let mean = self.times.iter().sum::<f64>() / self.times.len() as f64;
            let work = (left as f64 + 0.5 * self.running as f64) * mean / jobs as f64;
            format!("ETA {}", clock(work))
        };
        format!(
            "{} done, {} running, {} left, {} elapsed, {eta}",
            self.done,
            self.running,
            left,
            clock(self.started.elapsed().as_secs_f64())
        )
    }
}

/// Seconds as `1h02m03s`, `2m03s` or `3s`.
fn clock(seconds: f64) -> String {
    let s = seconds.round().max(0.0) as u64;
    match (s / 3600, s / 60 % 60, s % 60) {
        (0, 0, sec) => format!("{sec}s"),
        (0, m, sec) => format!("{m}m{sec:02}s"),
        (h, m, sec) => format!("{h}h{m:02}m{sec:02}s"),
    }
}

/// Runs `chains` (of the sweep in `dir`; each a list of points run one after the other),
/// `settings.jobs` chains at a time; returns each chain's outcome in the order given. The
/// first error stops new chains from starting and is returned once the running ones have
/// ended.
pub fn run_chains(
    chains: &[Vec<&Point>],
    dir: &SweepDir,
    settings: &Settings,
) -> Result<Vec<Outcome>, SweepError> {
    let jobs = settings.jobs.clamp(1, chains.len().max(1));
    let threads = (settings.threads / jobs).max(1);
    let total = chains.iter().map(Vec::len).sum();
    let progress = Mutex::new(Progress {
        total,
        done: 0,
        running: 0,
        times: Vec::new(),
        started: Instant::now(),
    });
    let say = |line: String| {
        if !settings.quiet {
            eprintln!("sweep: {line}");
        }
    };
    say(format!(
        "{total} points, {jobs} at a time with {threads} threads each"
    ));
    let report = |point: &Point, event: Event| {
        let mut p = lock(&progress);
        let what = match event {
            Event::Added => {
                p.total += 1;
                return;
            }
            Event::Starting(what) => {
                p.running += 1;
                what.to_string()
            }
            Event::Ended(outcome, seconds) => {
                match outcome {
                    Some(Outcome::Skipped) => p.done += 1,
                    Some(Outcome::Finished) => {
                        p.running -= 1;
                        p.done += 1;
                        p.times.push(seconds);
                    }
                    Some(Outcome::Interrupted) | None => p.running -= 1,
                }
                match outcome {
                    Some(Outcome::Skipped) => "already finished".to_string(),
                    Some(Outcome::Finished) => "finished".to_string(),
                    Some(Outcome::Interrupted) => "interrupted (resumes on the next run)".into(),
                    None => "failed".to_string(),
                }
            }
        };
        say(format!("{} {what} | {}", point.name, p.line(jobs)));
    };
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let outcomes = Mutex::new(vec![Outcome::Skipped; chains.len()]);
    let errors = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                if failed.load(Ordering::SeqCst) || settings.stop.load(Ordering::SeqCst) {
                    break;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(chain) = chains.get(k) else { break };
                match in_pool(threads, || run_chain(chain, dir, settings, &report)) {
                    Ok(o) => lock(&outcomes)[k] = o,
                    Err(e) => {
                        say(format!("failed: {e}"));
                        failed.store(true, Ordering::SeqCst);
                        lock(&errors).push(e);
                    }
                }
            });
        }
    });
    match errors.into_inner().unwrap_or_default().into_iter().next() {
        Some(e) => Err(e),
        None => Ok(outcomes.into_inner().unwrap_or_default()),
    }
}

/// What a chain reports about one of its runs, for the progress lines.
pub enum Event<'a> {
    /// One run more than the points: a fresh check at an edge of a chain.
    Added,
    /// A run starts (or resumes): what it does.
    Starting(&'a str),
    /// A run ended (`None`: failed) after so many wall seconds.
    Ended(Option<Outcome>, f64),
}

/// Locks a mutex, taking the data even if a panicking job poisoned it (counters only).
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `work` in a rayon pool of `threads` threads. The CPU engine decides at
/// construction whether to use the pool, so the engine is made inside it too; its results
/// do not depend on the thread count.
fn in_pool<T: Send>(
    threads: usize,
    work: impl FnOnce() -> Result<T, SweepError> + Send,
) -> Result<T, SweepError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| SweepError::Pool(e.to_string()))?;
    pool.install(work)
}

/// Runs, resumes or skips the run whose first part is `first`, of `point`'s scene started as
/// `start` says, according to its files.
pub fn run_to_end(
    first: &Path,
    point: &Point,
    start: Start,
    dir: &SweepDir,
    settings: &Settings,
    report: &(dyn Fn(&Point, Event) + Sync),
) -> Result<Outcome, SweepError> {
    let started = Instant::now();
    let ran = match state_of(first) {
        PointState::Finished(_) => {
            report(point, Event::Ended(Some(Outcome::Skipped), 0.0));
            return Ok(Outcome::Skipped);
        }
        PointState::Missing | PointState::Restart => {
            report(point, Event::Starting(&start.describe(first, dir)));
            run_new(first, point, start, dir, settings)
        }
        PointState::Resumable(part) => {
            report(
                point,
                Event::Starting(&format!("resuming from {}", dir.relative(&part))),
            );
            run_resumed(&part, settings)
        }
    };
    let result = match ran {
        Err(e) if settings.stop.load(Ordering::SeqCst) && stopped_in_setup(&e) => {
            Ok(Outcome::Interrupted)
        }
        other => other.map(|s| outcome_of(&s)),
    };
    report(
        point,
        Event::Ended(
            result.as_ref().ok().copied(),
            started.elapsed().as_secs_f64(),
        ),
    );
    result
}

fn outcome_of(summary: &RunSummary) -> Outcome {
    if summary.reason == EndReason::Interrupted {
        Outcome::Interrupted
    } else {
        Outcome::Finished
    }
}

/// Whether `e` is a set-up (the base settling) stopped by a signal: the point has no file
/// yet, or its last part is kept, and the next sweep starts or resumes it.
fn stopped_in_setup(e: &SweepError) -> bool {
    let interrupted =
        |s: &crate::setup::SetupError| matches!(s, crate::setup::SetupError::Interrupted { .. });
    match e {
        SweepError::Setup(s) => interrupted(s),
        SweepError::Resume(resume::ResumeError::Setup(s)) => interrupted(s),
        _ => false,
    }
}

fn run_new(
    first: &Path,
    point: &Point,
    start: Start,
    dir: &SweepDir,
    s: &Settings,
) -> Result<RunSummary, SweepError> {
    let cfg = &point.config;
    let (scene, text) = match start {
        Start::Fresh => (
            build_scene(cfg, default_cache_dir().as_deref())?,
            point.text.clone(),
        ),
        Start::After(source) => continued_scene(point, source, dir)?,
    };
    let mut engine = make_engine(cfg.backend, &scene)?;
    let mut opts = RunOptions::new(first, text);
    opts.warnings = !s.quiet;
    opts.stop = s.stop.clone();
    Ok(run(cfg, &scene, engine.as_mut(), &opts)?)
}

fn run_resumed(part: &Path, s: &Settings) -> Result<RunSummary, SweepError> {
    let cache = default_cache_dir();
    let point = resume::prepare(part, None, None, cache.as_deref())?;
    let mut engine = make_engine(point.backend, &point.scene)?;
    let mut opts = point.run_options();
    opts.warnings = !s.quiet;
    opts.stop = s.stop.clone();
    Ok(run(&point.config, &point.scene, engine.as_mut(), &opts)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_reads_well() {
        assert_eq!(clock(3.2), "3s");
        assert_eq!(clock(123.0), "2m03s");
        assert_eq!(clock(3723.0), "1h02m03s");
    }
}
