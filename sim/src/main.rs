//! The `chute-sim` command line: `run`, `resume`, `plan`, `default-scene`, `info`, `judge`,
//! `sweep`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use chute_formats::{EndReason, TrajectoryReader};
use chute_model::plan::Plan;
use chute_model::scene::Scene;
use chute_sim::config::{Backend, RunConfig, RunLength, DEFAULT_SCENE};
use chute_sim::limits::{parse_size, Footprint, Limits};
use chute_sim::run::{make_engine, run, RunOptions, RunSummary};
use chute_sim::{info, interrupt, judge, plan_report, resume, setup, sweep};
use clap::{Args, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "chute-sim",
    version,
    about = "Spherocylinder DEM of chute flows"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (the built-in default when no file is given) into an MCAP file.
    Run(RunArgs),
    /// Continue a run from the last checkpoint of its file into a new part file.
    Resume(ResumeArgs),
    /// Print effects, memory, Δt, step count and expected output size without running.
    Plan(PlanArgs),
    /// Print the built-in default scene (a starting point for your own).
    DefaultScene,
    /// Summarise a run file: header, channels, end of run; `--energy` lists the
    /// kinetic-energy series.
    Info(InfoArgs),
    /// Judge a run file again: replay its energy samples through the regime monitor with
    /// its own settings or other ones (as `run.until = "steady"` would), and say where the
    /// flow became steady, where such a run would have stopped, and the verdict.
    Judge(JudgeArgs),
    /// Run a parameter sweep (inclination, ζ or scenes, seeds) into a folder, resumably;
    /// or write its Slurm array script (`--emit slurm`), run one point (`--point K`) or
    /// build its table and plots (`--collect`). See docs/sweep.md.
    Sweep(sweep::SweepArgs),
}

/// The options of `chute-sim run`.
#[derive(Args)]
struct RunArgs {
    /// Scene file (TOML).
    scene: Option<PathBuf>,
    /// Output file.
    #[arg(short, long, default_value = "run.mcap")]
    output: PathBuf,
    /// Backend, overriding `run.backend`.
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// Do not write particle and contact frames (energy and checkpoints only): for
    /// measuring the cost of recording.
    #[arg(long)]
    no_record: bool,
    /// Replace the output file when it exists (refused by default).
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    common: Common,
}

/// The options of `chute-sim resume`.
#[derive(Args)]
struct ResumeArgs {
    /// File of the run (any part; the last checkpoint of this file is used).
    input: PathBuf,
    /// Output file (default: the next `.partN.mcap` beside the input).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Backend, overriding the one that wrote the checkpoint (no longer bit-exact).
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    /// Do not write particle and contact frames (see `run --no-record`).
    #[arg(long)]
    no_record: bool,
    #[command(flatten)]
    common: Common,
}

/// The options of `chute-sim plan`.
#[derive(Args)]
struct PlanArgs {
    /// Scene file (TOML).
    scene: Option<PathBuf>,
    /// Backend, overriding `run.backend`.
    #[arg(long, value_enum)]
    backend: Option<Backend>,
    #[command(flatten)]
    common: Common,
}

/// The options of `chute-sim info`.
#[derive(Args)]
struct InfoArgs {
    /// Run file.
    input: PathBuf,
    /// Print every kinetic-energy sample (time, KE per particle, mean v_x).
    #[arg(long)]
    energy: bool,
    /// Print one line per particle frame (lowest and highest centre, mean v_x) and
    /// per contact frame (number of contacts).
    #[arg(long)]
    frames: bool,
    /// Read the index only; by default every chunk is read and its CRC checked, and
    /// the report says how much of the file is sound (exit status 1 when damaged).
    #[arg(long)]
    fast: bool,
}

/// The options of `chute-sim judge`.
#[derive(Args)]
struct JudgeArgs {
    /// Run file (any part; earlier parts beside it are read too). Several files: replicas
    /// of one scene with different seeds, judged together by the plateau test over
    /// replicas (each after its transient, over their common stretch; errors from their
    /// scatter, which counts the slow wander one run's blocks miss).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Tolerance on |a| / (g sin θ) for steady flow (`run.steady_tolerance`).
    #[arg(long)]
    tolerance: Option<f64>,
    /// Largest relative drift of ⟨v_x⟩ and of the kinetic energy per window for steady
    /// flow (`run.drift_tolerance`, default 0.02).
    #[arg(long)]
    drift_tolerance: Option<f64>,
    /// Length of a judged window, in the scene's time unit (`run.window`).
    #[arg(long)]
    window: Option<f64>,
    /// Flow to record after the first steady window before stopping
    /// (`run.average_duration`; default the run's, at least the window).
    #[arg(long)]
    average: Option<f64>,
    /// Print every check: the window, its verdict and its a / (g sin θ) (one file only).
    #[arg(long)]
    checks: bool,
    /// Print the verdict of several replicas as JSON.
    #[arg(long)]
    json: bool,
}

/// The options `run`, `resume` and `plan` share.
#[derive(Args)]
struct Common {
    /// Run length in steps (total, from step 0), overriding the scene.
    #[arg(long, conflicts_with = "duration")]
    steps: Option<u64>,
    /// Run length in simulated time (total), overriding the scene.
    #[arg(long)]
    duration: Option<f64>,
    /// No progress bar and no derived-value listing.
    #[arg(short, long)]
    quiet: bool,
    /// Print a machine-readable summary (JSON) on stdout.
    #[arg(long)]
    json: bool,
    /// Folder for the cached base (default `$CHUTE_CACHE_DIR`, `~/.cache/chute`).
    #[arg(long)]
    cache_dir: Option<PathBuf>,
    /// Refuse a scene whose run would need more memory than this (such as 8G or 500M;
    /// default half of this machine's memory). Checked from the scene before anything is
    /// built.
    #[arg(long, value_parser = parse_size)]
    max_memory: Option<u64>,
    /// Refuse a scene whose output file would be larger than this (uncompressed estimate;
    /// default 90 % of the free space of the output folder).
    #[arg(long, value_parser = parse_size)]
    max_output: Option<u64>,
}

impl Common {
    /// The run length given on the command line, if any.
    fn length(&self) -> Option<RunLength> {
        match (self.steps, self.duration) {
            (Some(n), _) => Some(RunLength::Steps(n)),
            (None, Some(t)) => Some(RunLength::Duration(t)),
            _ => None,
        }
    }
    /// The folder of cached bases: `--cache-dir`, else the default one (none without a home).
    fn cache(&self) -> Option<PathBuf> {
        self.cache_dir.clone().or_else(setup::default_cache_dir)
    }
    /// The limits for a run writing `output`.
    fn limits(&self, output: &Path) -> Limits {
        Limits::for_output(output, self.max_memory, self.max_output)
    }
    /// Prints a line on stderr unless `--quiet`.
    fn say(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }
    /// Sets what these options decide in the options of a run: the progress bar and the
    /// warnings (unless quiet), whether frames are recorded, and the stop flag of the
    /// signals.
    fn apply(&self, opts: &mut RunOptions, record: bool) {
        opts.progress = !self.quiet;
        opts.warnings = !self.quiet;
        opts.record = record;
        opts.stop = interrupt::flag();
    }
}

/// The configuration of a scene file (or the built-in default) with the command line's
/// run length, and the scene text to store in the output's header.
fn load(scene: Option<&Path>, length: Option<RunLength>) -> anyhow::Result<(RunConfig, String)> {
    let (source, text) = match scene {
        Some(p) => (
            p.display().to_string(),
            chute_sim::input::read_text(p, "scene file")
                .with_context(|| p.display().to_string())?,
        ),
        None => ("<built-in default>".to_string(), DEFAULT_SCENE.to_string()),
    };
    let cfg = RunConfig::parse(&source, &text, length)?;
    Ok((cfg, RunConfig::stored_text(&text, length)))
}

/// Reports how a run ended (JSON on stdout with `--json`) and gives its exit status: 0
/// completed, 130 interrupted, 2 any other end.
fn report(summary: &RunSummary, common: &Common) -> anyhow::Result<ExitCode> {
    if common.json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    }
    if let Some(e) = &summary.error {
        eprintln!("error: {e}");
    }
    common.say(&format!(
        "{}: {} at step {} (t = {:.4}), {:.1} steps/s, {:.1} s wall, {} particle frames, {} contact frames, {:.2} MB ({:.3} MB per time unit)",
        summary.output,
        summary.reason.name(),
        summary.step,
        summary.time,
        summary.steps_per_second,
        summary.wall_seconds,
        summary.particle_frames,
        summary.contact_frames,
        summary.file_bytes as f64 / 1e6,
        summary.mb_per_time_unit
    ));
    common.say(&format!("regime: {}", summary.regime_detail));
    Ok(match summary.reason {
        EndReason::Completed => ExitCode::SUCCESS,
        EndReason::Interrupted => ExitCode::from(interrupt::EXIT_INTERRUPTED),
        EndReason::BlowUp { .. } => ExitCode::from(2),
    })
}

/// Runs the subcommand of the command line; its exit code is the process's.
fn main_result() -> anyhow::Result<ExitCode> {
    match Cli::parse().command {
        Command::Run(args) => run_scene(&args),
        Command::Resume(args) => resume_run(&args),
        Command::Plan(args) => plan_run(&args),
        Command::DefaultScene => {
            print!("{DEFAULT_SCENE}");
            Ok(ExitCode::SUCCESS)
        }
        Command::Info(args) => info(&args),
        Command::Judge(args) => rejudge(&args),
        Command::Sweep(args) => {
            let finish = sweep::command(&args, interrupt::flag())?;
            Ok(ExitCode::from(finish.exit_status()))
        }
    }
}

/// `chute-sim run`: checks the scene against the limits before anything is built, then
/// sets it up and runs it into the output file.
fn run_scene(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let common = &args.common;
    let (mut cfg, stored) = load(args.scene.as_deref(), common.length())?;
    if let Some(b) = args.backend {
        cfg.backend = b;
    }
    Footprint::of(&cfg, !args.no_record).check(&cfg, &common.limits(&args.output))?;
    refuse_long_name(&args.output)?;
    // Before the scene is built; checked again under the file's lock when it is created.
    if !args.force && args.output.exists() {
        anyhow::bail!(
            "{}: exists; give --force to replace it, or another -o (`chute-sim resume {}` continues the run it holds)",
            args.output.display(),
            args.output.display()
        );
    }
    let scene = build(&cfg, common, true)?;
    let mut engine = make_engine(cfg.backend, &scene)?;
    common.say(&format!(
        "backend {}, writing {}",
        engine.backend(),
        args.output.display()
    ));
    let mut opts = RunOptions::new(&args.output, stored);
    common.apply(&mut opts, !args.no_record);
    opts.replace = args.force;
    let summary = run(&cfg, &scene, engine.as_mut(), &opts)?;
    report(&summary, common)
}

/// Longest file name most file systems take (NAME_MAX).
const NAME_MAX: usize = 255;

/// Refuses an output whose name leaves no room for the names of its resumed parts
/// (`NAME.part4294967295.mcap`): the run would go, but could never be resumed.
fn refuse_long_name(output: &Path) -> anyhow::Result<()> {
    let longest_part = resume::part_path(output, u32::MAX);
    let length = longest_part.file_name().map_or(0, |n| n.len());
    if length > NAME_MAX {
        anyhow::bail!(
            "{}: its name ({} bytes) leaves no room for the names of its resumed parts (NAME.partK.mcap, up to {length} bytes, more than the {NAME_MAX} a file name may have): give a shorter -o",
            output.display(),
            output.file_name().map_or(0, |n| n.len())
        );
    }
    Ok(())
}

/// `chute-sim resume`: continues the run from the last checkpoint of its file into the
/// next part, with the scene stored in the file.
fn resume_run(args: &ResumeArgs) -> anyhow::Result<ExitCode> {
    let common = &args.common;
    let output = args.output.as_deref();
    let cache = common.cache();
    let input = resume::latest_part(&args.input)?;
    if input != args.input {
        common.say(&format!(
            "{} was resumed before: continuing from its latest part, {}",
            args.input.display(),
            input.display()
        ));
    }
    check_resume_limits(&input, output, common, !args.no_record)?;
    let point = resume::prepare(&input, output, common.length(), cache.as_deref())?;
    for l in point.config.describe() {
        common.say(&l);
    }
    let mut engine = make_engine(args.backend.unwrap_or(point.backend), &point.scene)?;
    common.say(&format!(
        "resuming run {:016x} at step {} (t = {:.4}) on {} into {} (part {})",
        point.run_id,
        point.checkpoint.step,
        point.checkpoint.time,
        engine.backend(),
        point.output.display(),
        point.part
    ));
    let mut opts = point.run_options();
    common.apply(&mut opts, !args.no_record);
    opts.replace = false;
    let summary = run(&point.config, &point.scene, engine.as_mut(), &opts)?;
    report(&summary, common)
}

/// `chute-sim plan`: the plan report of a scene, as text or JSON, without running it.
fn plan_run(args: &PlanArgs) -> anyhow::Result<ExitCode> {
    let common = &args.common;
    let (mut cfg, _) = load(args.scene.as_deref(), common.length())?;
    if let Some(b) = args.backend {
        cfg.backend = b;
    }
    // `plan` has no output file: the free space is that of `run`'s default.
    let limits = common.limits(Path::new("run.mcap"));
    let footprint = Footprint::of(&cfg, true);
    footprint.check(&cfg, &limits)?;
    let scene = plan_scene(&cfg, &footprint, common)?;
    let (plan, backend) = plan_engine(&cfg, scene.as_ref());
    let r = plan_report::report(&cfg, scene.as_ref(), plan.as_ref(), backend, limits);
    if common.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        for l in r.lines() {
            println!("{l}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The scene for `plan`, built only when that is quick (a small or cached base), so that
/// `plan` stays within a second; otherwise a note says the figures come from the file.
fn plan_scene(
    cfg: &RunConfig,
    footprint: &Footprint,
    common: &Common,
) -> anyhow::Result<Option<Scene>> {
    let cached =
        setup::cached_base_path(cfg, common.cache().as_deref()).is_some_and(|p| p.is_file());
    if footprint.quick_setup(cached) {
        return Ok(Some(build(cfg, common, false)?));
    }
    common.say(&format!(
        "note: scene not built ({} particles, {} spheres of the base to settle, {}): plan stays within a second; figures from the scene file",
        footprint.particles,
        footprint.settling,
        if cached { "base cached" } else { "base not cached" }
    ));
    Ok(None)
}

/// The engine's plan and backend for `plan`. Without a scene, or when the engine cannot be
/// built (no GPU), there is no plan and the backend is the one asked for.
fn plan_engine(cfg: &RunConfig, scene: Option<&Scene>) -> (Option<Plan>, Backend) {
    match scene.map(|s| make_engine(cfg.backend, s)) {
        Some(Ok(e)) => (Some(e.plan().clone()), Backend::of_engine(e.backend())),
        Some(Err(e)) => {
            eprintln!("note: engine not built ({e}); effects from the scene only");
            (None, cfg.backend)
        }
        None => (None, cfg.backend),
    }
}

/// `chute-sim judge`: replays the file's energy samples through the regime monitor, with
/// the settings the options override, and prints what it found.
fn rejudge(args: &JudgeArgs) -> anyhow::Result<ExitCode> {
    let overrides = judge::Overrides {
        tolerance: args.tolerance,
        drift_tolerance: args.drift_tolerance,
        window: args.window,
        average_duration: args.average,
    };
    match args.inputs.as_slice() {
        [input] if !args.json => judge::replay(input, &overrides)?.print(input, args.checks),
        [_] => anyhow::bail!("--json: judges replicas: give two or more run files"),
        inputs => {
            if args.checks {
                anyhow::bail!("--checks: lists the checks of one run file, not of replicas");
            }
            let r = judge::replay_replicas(inputs, &overrides)?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                r.print();
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `chute-sim info`: prints the summary of a run file; exit status 1 when the check of
/// its chunks finds it damaged.
fn info(args: &InfoArgs) -> anyhow::Result<ExitCode> {
    match info::print_info(&args.input, args.energy, args.frames, !args.fast) {
        // `chute-sim info ... | head` closes the pipe early: not an error.
        Err(e)
            if e.downcast_ref::<std::io::Error>().map(|e| e.kind())
                == Some(std::io::ErrorKind::BrokenPipe) =>
        {
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => Err(e),
        Ok(true) => Ok(ExitCode::SUCCESS),
        Ok(false) => Ok(ExitCode::FAILURE),
    }
}

/// Refuses to resume a run into an existing file, or one whose stored scene is beyond the
/// limits, as `run` refuses it: from the file's header alone, before the base or the state
/// is built (a file from elsewhere may hold any scene).
fn check_resume_limits(
    input: &Path,
    output: Option<&Path>,
    common: &Common,
    record: bool,
) -> anyhow::Result<()> {
    let reader = TrajectoryReader::open(input)?;
    let part = reader.header().part;
    resume::refuse_existing_output(&resume::next_part_output(input, part, output))?;
    let name = input.display().to_string();
    let cfg = RunConfig::parse(&name, &reader.header().scene_text, common.length())?;
    // The next part is written beside the input unless an output is given.
    let limits = common.limits(output.unwrap_or(input));
    Footprint::of(&cfg, record).check(&cfg, &limits)?;
    Ok(())
}

/// Says, unless quiet, that a slab base is about to settle (not cached), and has the
/// settling report its progress: the one phase before the progress bar that can take
/// minutes.
fn announce_settling(cfg: &RunConfig, common: &Common) {
    let cached =
        setup::cached_base_path(cfg, common.cache().as_deref()).is_some_and(|p| p.is_file());
    if cfg.base.kind != chute_sim::config::BaseKind::Slab || cached {
        return;
    }
    common.say(&format!(
        "settling the base: a slab of about {:.0} spheres of radius {} (once; cached afterwards); Ctrl-C or SIGTERM stops it",
        setup::settling_count(&cfg.base, cfg.physics.box_size),
        cfg.base.radius
    ));
    setup::report_settling_progress(!common.quiet);
}

/// Sets up the scene; `announce` prints the derived values first (`plan` prints its own).
fn build(cfg: &RunConfig, common: &Common, announce: bool) -> anyhow::Result<Scene> {
    if announce {
        for l in cfg.describe() {
            common.say(&l);
        }
    }
    announce_settling(cfg, common);
    setup::build_scene(cfg, common.cache().as_deref()).map_err(|e| {
        // Set-up errors come from several keys at once (base.*, box.*): the file is named.
        let what = match e {
            setup::SetupError::Base(_) => "keys `base.*` and `box.*`",
            setup::SetupError::Scene(_) => "the scene",
            setup::SetupError::Room(_) => "keys `box.*` and `particles.*`",
            setup::SetupError::Interrupted { .. } => "set-up",
        };
        anyhow::Error::new(e).context(format!("{}: {what}", cfg.source))
    })
}

/// Gives the process a private `XDG_RUNTIME_DIR` when it has none. Probing the wgpu
/// adapters (for `backend = "auto"` or `"gpu"`) loads the Vulkan drivers, whose Wayland
/// support prints `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` on
/// stderr when the variable is missing (as under `ssh`, cron or Slurm); that line is not
/// chute's and not a failure. An empty folder of our own satisfies the check and holds
/// no display, so the probe goes on to the devices as before. Called first in `main`,
/// before any thread exists, as `set_var` requires.
fn private_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| Path::new(&d).is_dir()) {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        // SAFETY: getuid has no preconditions and cannot fail.
        let uid = unsafe { libc::getuid() };
        // Only inside a temporary folder that exists: a TMPDIR pointing nowhere is not made.
        let tmp = std::env::temp_dir();
        if !tmp.is_dir() {
            return;
        }
        let dir = tmp.join(format!("chute-runtime-{uid}"));
        let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
        // Only a folder that is ours and private (the loader asks for mode 0700).
        let ours = std::fs::symlink_metadata(&dir)
            .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0);
        if ours {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}

/// An error with its causes, each cause left out when the text before already holds it
/// (errors that print their source: "No such file or directory (os error 2)" once).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text = format!("{text}: {c}");
        }
    }
    text
}

/// Runs the command line; an error is printed with its causes and gives exit status 1,
/// or 130 when a signal asked the program to stop (an interrupted set-up ends as an error).
fn main() -> ExitCode {
    private_runtime_dir();
    interrupt::install();
    match main_result() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            if interrupt::requested() {
                ExitCode::from(interrupt::EXIT_INTERRUPTED)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
