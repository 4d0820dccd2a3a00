//! Parameter sweeps (`chute-sim sweep`): a sweep file names a base scene and axes
//! (inclination, ζ or scene files, seeds); every point of their Cartesian product is a run
//! of its own in the output folder, run side by side (`--jobs`), resumable, or one per
//! Slurm array task (`--emit slurm`, `--point`); `--collect` builds the table
//! (`sweep.csv`, `sweep.json`) and the plots from the finished runs. See `docs/sweep.md`.

pub mod chain;
pub mod dir;
pub mod exec;
pub mod file;
pub mod measure;
pub mod plot;
pub mod slurm;
pub mod table;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use clap::{Args, ValueEnum};

pub use dir::{PointState, SweepDir};
pub use exec::{run_chains, Outcome, Settings};
pub use file::{Continuation, Point, Sweep};
pub use table::{collect, write_table, Row};

use crate::config::ConfigError;
use crate::limits::{Footprint, Limits};

/// Why a sweep cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file or a point's scene is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A file or folder cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The lock file or the JSON table cannot be read or written.
    #[error("sweep JSON: {0}")]
    Json(serde_json::Error),
    /// A run file cannot be read.
    #[error(transparent)]
    Format(#[from] chute_formats::FormatError),
    /// A point's run cannot be resumed.
    #[error(transparent)]
    Resume(#[from] crate::resume::ResumeError),
    /// A point's scene cannot be set up.
    #[error(transparent)]
    Setup(#[from] crate::setup::SetupError),
    /// A point's engine cannot be made.
    #[error(transparent)]
    Engine(#[from] crate::engine::EngineError),
    /// A point's run failed (device or file error).
    #[error(transparent)]
    Run(#[from] crate::run::RunError),
    /// A rayon pool cannot be made.
    #[error("thread pool: {0}")]
    Pool(String),
    /// The output folder belongs to another sweep.
    #[error("{0}")]
    Mismatch(String),
    /// A command-line request that cannot be met.
    #[error("{0}")]
    Usage(String),
    /// A plot cannot be drawn.
    #[error("plot: {0}")]
    Plot(String),
}

/// What `--emit` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Emit {
    /// A Slurm job-array script, `DIR/sweep.sbatch`.
    Slurm,
}

/// The `chute-sim sweep` command line.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep file (TOML; see docs/sweep.md).
    pub sweep: PathBuf,
    /// Output folder (or give it as the second argument).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Output folder.
    #[arg(conflicts_with = "output")]
    pub dir: Option<PathBuf>,
    /// Points run side by side; the threads are divided between them.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Threads in all (default: the CPUs this process may use).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Run only the point with this index (0-based, the Slurm array index of a sweep
    /// without continuation).
    #[arg(long, conflicts_with_all = ["collect", "emit", "chain"])]
    pub point: Option<usize>,
    /// Run only the chain with this index (0-based): with `continuation`, the points that
    /// differ only in θ, one after the other (the Slurm array index of such a sweep).
    #[arg(long, conflicts_with_all = ["collect", "emit"])]
    pub chain: Option<usize>,
    /// Build the table and plots from the run files in the folder; run nothing.
    #[arg(long, conflicts_with = "emit")]
    pub collect: bool,
    /// Write a job script instead of running.
    #[arg(long, value_enum)]
    pub emit: Option<Emit>,
    /// Slurm partition of the array tasks.
    #[arg(long, requires = "emit")]
    pub partition: Option<String>,
    /// Slurm time limit per task, such as `4:00:00`.
    #[arg(long, requires = "emit")]
    pub time: Option<String>,
    /// CPUs per array task.
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// Ask Slurm for one GPU per task (`--gres=gpu:1`).
    #[arg(long, requires = "emit")]
    pub gpu: bool,
    /// No progress lines.
    #[arg(short, long)]
    pub quiet: bool,
    /// Refuse the sweep, before its first point starts, when a point's run would need more
    /// memory than this (such as 8G or 500M; default half of this machine's memory).
    #[arg(long, value_parser = crate::limits::parse_size)]
    pub max_memory: Option<u64>,
    /// Refuse it when a point's output file would be larger than this (uncompressed
    /// estimate; default 90 % of the free space of the output folder).
    #[arg(long, value_parser = crate::limits::parse_size)]
    pub max_output: Option<u64>,
}

/// How a sweep command ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finish {
    /// Everything asked for is done.
    Done,
    /// `--collect` found points missing or unfinished.
    Incomplete,
    /// Interrupted (Ctrl-C); the same command resumes.
    Interrupted,
}

impl Finish {
    /// Exit status: 0 done, 3 incomplete, 130 interrupted.
    pub fn exit_status(self) -> u8 {
        match self {
            Finish::Done => 0,
            Finish::Incomplete => 3,
            Finish::Interrupted => 130,
        }
    }
}

/// Runs `chute-sim sweep` as `args` asks; `stop` is set by Ctrl-C.
pub fn command(args: &SweepArgs, stop: Arc<AtomicBool>) -> Result<Finish, SweepError> {
    let sweep = Sweep::load(&args.sweep)?;
    let root = args
        .output
        .as_ref()
        .or(args.dir.as_ref())
        .ok_or_else(|| SweepError::Usage("give the output folder: -o DIR".into()))?;
    let dir = SweepDir::new(root);
    let say = |line: String| {
        if !args.quiet {
            eprintln!("{line}");
        }
    };
    if args.emit == Some(Emit::Slurm) {
        dir.prepare(&sweep)?;
        let script = emit_slurm(args, &sweep, root)?;
        let q = |p: &Path| slurm::shell_quoted(&p.display().to_string());
        say(format!(
            "{}: {} array tasks; submit with `sbatch {}`, then `chute-sim sweep {} -o {} --collect`",
            script.display(),
            slurm_tasks(&sweep),
            q(&script),
            q(&args.sweep),
            q(root)
        ));
        return Ok(Finish::Done);
    }
    if args.collect {
        if !root.join(dir::LOCK_FILE).is_file() {
            return Err(SweepError::Usage(format!(
                "{} holds no sweep (no {}): run `chute-sim sweep {} -o {}` first",
                root.display(),
                dir::LOCK_FILE,
                slurm::shell_quoted(&args.sweep.display().to_string()),
                slurm::shell_quoted(&root.display().to_string())
            )));
        }
        dir.check(&sweep)?;
        return tabulate(&sweep, &dir, &say);
    }
    // Checked before the sweep file's points are run or the folder is made.
    Settings::check_counts(args.jobs, args.threads, available_threads())?;
    let chains = chosen_chains(&sweep, args)?;
    let points: Vec<&Point> = chains.iter().flatten().copied().collect();
    // Checked before the folder is made: a refused sweep leaves nothing behind.
    let limits = Limits::for_output(&root.join("points"), args.max_memory, args.max_output);
    check_limits(&points, &limits)?;
    dir.prepare(&sweep)?;
    let settings = Settings {
        jobs: args.jobs,
        threads: args.threads.unwrap_or_else(available_threads),
        quiet: args.quiet,
        continuation: sweep.continuation != Continuation::None,
        stop,
    };
    let outcomes = run_chains(&chains, &dir, &settings)?;
    let interrupted = outcomes.contains(&Outcome::Interrupted);
    if args.point.is_none() && args.chain.is_none() {
        tabulate(&sweep, &dir, &say)?;
    }
    Ok(if interrupted {
        Finish::Interrupted
    } else {
        Finish::Done
    })
}

/// The chains the command line asks for: one with `--chain` or `--point` (a point of a
/// sweep without continuation), else all.
fn chosen_chains<'a>(
    sweep: &'a Sweep,
    args: &SweepArgs,
) -> Result<Vec<Vec<&'a Point>>, SweepError> {
    let of = |chain: &[usize]| chain.iter().map(|&k| &sweep.points[k]).collect::<Vec<_>>();
    let wanted = match (args.point, args.chain) {
        (Some(k), _) => {
            let point = sweep.point(k).ok_or_else(|| {
                SweepError::Usage(format!(
                    "no point {k}: the sweep has {} points, 0 to {}",
                    sweep.points.len(),
                    sweep.points.len().saturating_sub(1)
                ))
            })?;
            if sweep.continuation != Continuation::None {
                let chain = sweep.chain_of(k).unwrap_or(0);
                return Err(SweepError::Usage(format!(
                    "point {k} ({}) is in chain {chain} of a sweep with continuation, whose points run one after the other: run the chain with --chain {chain}",
                    point.name
                )));
            }
            vec![k]
        }
        (None, Some(c)) => sweep.chains.get(c).cloned().ok_or_else(|| {
            SweepError::Usage(format!(
                "no chain {c}: the sweep has {} chains, 0 to {}",
                sweep.chains.len(),
                sweep.chains.len().saturating_sub(1)
            ))
        })?,
        (None, None) => return Ok(sweep.chains.iter().map(|c| of(c)).collect()),
    };
    Ok(vec![of(&wanted)])
}

/// Refuses the sweep before its first point starts when a point's scene is beyond the limits
/// `chute-sim run` applies (its memory and its output volume, from the scene alone).
fn check_limits(points: &[&Point], limits: &Limits) -> Result<(), SweepError> {
    for p in points {
        Footprint::of(&p.config, true).check(&p.config, limits)?;
    }
    Ok(())
}

fn available_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn emit_slurm(args: &SweepArgs, sweep: &Sweep, root: &Path) -> Result<PathBuf, SweepError> {
    let absolute = |p: &Path| {
        std::fs::canonicalize(p).map_err(|source| SweepError::Io {
            path: p.to_path_buf(),
            source,
        })
    };
    let program = std::env::current_exe().map_err(|source| SweepError::Io {
        path: PathBuf::from("chute-sim"),
        source,
    })?;
    let options = slurm::SlurmOptions {
        partition: args.partition.clone(),
        time: args.time.clone(),
        cpus_per_task: args.cpus_per_task.max(1),
        gpu: args.gpu,
        program,
        by_chain: sweep.continuation != Continuation::None,
    };
    let sweep_file = absolute(&args.sweep)?;
    let root = absolute(root)?;
    slurm::write_script(&sweep_file, &root, slurm_tasks(sweep), &options)
}

/// Array tasks of the sweep's Slurm script: one per chain with continuation, else one per
/// point.
fn slurm_tasks(sweep: &Sweep) -> usize {
    match sweep.continuation {
        Continuation::None => sweep.points.len(),
        _ => sweep.chains.len(),
    }
}

/// Writes the table and the plots; says which points have no finished run.
fn tabulate(sweep: &Sweep, dir: &SweepDir, say: &dyn Fn(String)) -> Result<Finish, SweepError> {
    let rows = collect(sweep, dir)?;
    let mut written = write_table(&rows, &dir.root)?;
    written.extend(plot::write_plots(&rows, &dir.root).map_err(SweepError::Plot)?);
    for f in &written {
        say(format!("wrote {}", f.display()));
    }
    let absent: Vec<String> = rows
        .iter()
        .filter(|r| r.verdict == "missing" || r.verdict == "unfinished")
        .map(|r| format!("{} {} ({})", r.point, r.name, r.verdict))
        .collect();
    if absent.is_empty() {
        return Ok(Finish::Done);
    }
    eprintln!(
        "sweep: {} of {} points have no finished run: {}",
        absent.len(),
        rows.len(),
        absent.join(", ")
    );
    Ok(Finish::Incomplete)
}
