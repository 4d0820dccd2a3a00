//! `chute-cg`: coarse-grain chute trajectory files into profiles, or summarise a file.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use chute_cg::export::{ExportFormat, ExportOptions};
use chute_cg::incremental::ProfileFolder;
use chute_cg::snapshot::SnapshotOptions;
use chute_cg::{
    export, history, output, snapshot, CgError, FixedConvention, GridSpec, KineticDefinition,
    MassModel, Params, Profiler, Profiles,
};
use chute_formats::TimeWindow;
use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Parser)]
#[command(
    name = "chute-cg",
    version,
    about = "Coarse-graining of chute trajectory files"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum MassArg {
    /// One mass element at the centre.
    Point,
    /// Gauss–Legendre elements along the core (see --segments).
    Segment,
}

#[derive(Subcommand)]
enum Command {
    /// Profiles in y of density, velocity, stresses and orientation, for every width.
    ///
    /// The outputs (profiles.csv, orientation.csv, metadata.json, plots) go into the folder
    /// -o as one set, which replaces the folder whole: written into a hidden staging folder
    /// beside it that takes its place in one step once complete.
    ///
    /// Adding widths: a folder that holds a profile of the same files (by SHA-256, wherever
    /// they lie) and the same options but other widths gains the widths it lacks. Only those
    /// are computed; the merged set is what one run of all the widths at once would write,
    /// the new widths after the folder's, in the order given. Widths the folder holds are
    /// not recomputed (said on stderr); if it holds every width asked for, it is left as it
    /// is. The plots of a merged set show every width (unless --no-plots). A folder of
    /// other files, another time window or any other option (--mass, --kinetic, --stride,
    /// --dy, ...) is refused, naming what differs: give another -o, or --replace to
    /// recompute everything there. A folder holding files that are not a profile's is
    /// refused either way (docs/cg.md, Outputs).
    // Negative numbers are values (`--w -0.01` gets the range error, `--y-min -0.1` works).
    #[command(allow_negative_numbers = true)]
    Profile(ProfileArgs),
    /// Particle frames as files for OVITO (extended XYZ) or ParaView (vtu + pvd), one file
    /// per frame, written frame by frame. OVITO: open frame_*.xyz and set the Particles
    /// shape to Spherocylinder; ParaView: open run.pvd and add a Glyph (docs/viewing.md).
    Export(ExportArgs),
    /// A picture of one frame: side view (x–y) and top view (x–z), rods as capsules of their
    /// true size coloured by v_x, base spheres grey, periodic images at the seams.
    Snapshot(SnapshotArgs),
    /// Time series of a run: history.csv (kinetic energy per particle, mean v_x, base
    /// traction), regime.json (verdict and regime statistics) and history.png/svg with the
    /// recorded steady window shaded.
    History {
        /// Trajectory file: any part of a run (the parts beside it, run.mcap,
        /// run.part1.mcap, …, are read too, and drawn as one series).
        file: PathBuf,
        /// Output folder.
        #[arg(short = 'o', long = "out", default_value = "history")]
        out: PathBuf,
    },
    /// Print the columns of profiles.csv as a Markdown table (name, unit, meaning).
    Columns,
    /// Header, frames, time range, channels, regime verdict and sizes of trajectory files.
    Summary {
        /// Trajectory files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

/// The options of `chute-cg profile`.
#[derive(Args)]
struct ProfileArgs {
    /// Trajectory files: parts of one run concatenate, separate runs average.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Kernel widths w (standard deviations), comma-separated.
    #[arg(long = "w", value_delimiter = ',', default_values_t = [0.005, 0.01, 0.02, 0.05])]
    widths: Vec<f64>,
    /// Output folder.
    #[arg(short = 'o', long = "out", default_value = "cg-out")]
    out: PathBuf,
    /// Earliest frame time used (default: the start of the steady window the run
    /// recorded, else the first frame).
    #[arg(long)]
    t_min: Option<f64>,
    /// Latest frame time used (default: the end of the recorded steady window, else the
    /// last frame).
    #[arg(long)]
    t_max: Option<f64>,
    /// Use every frame, not the steady window the run recorded.
    #[arg(long, conflicts_with_all = ["t_min", "t_max"])]
    all_frames: bool,
    /// Use every n-th particle frame of the window (of each run, counted across its parts).
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Lowest grid point (default: the wall, or 0).
    #[arg(long)]
    y_min: Option<f64>,
    /// Highest grid point (default: the box height).
    #[arg(long)]
    y_max: Option<f64>,
    /// Grid spacing for every width (default: half of each width, a grid per width).
    #[arg(long, conflicts_with = "ny")]
    dy: Option<f64>,
    /// Number of grid points instead of a spacing.
    #[arg(long)]
    ny: Option<usize>,
    /// Kernel cutoff in units of w.
    #[arg(long, default_value_t = 3.0)]
    cutoff: f64,
    /// Mass representation.
    #[arg(long, value_enum, default_value_t = MassArg::Point)]
    mass: MassArg,
    /// Mass elements n_q per particle in segment mode.
    #[arg(long, default_value_t = 8)]
    segments: usize,
    /// Kinetic-stress definition.
    #[arg(long, value_enum, default_value_t = KineticDefinition::Steady)]
    kinetic: KineticDefinition,
    /// Fixed-particle convention of the contact stress.
    #[arg(long, value_enum, default_value_t = FixedConvention::FlowingCentre)]
    fixed: FixedConvention,
    /// Skip the second pass (T^k_direct).
    #[arg(long)]
    no_direct: bool,
    /// Skip the plots.
    #[arg(long)]
    no_plots: bool,
    /// Bins of the orientation histogram over [−90°, 90°).
    #[arg(long, default_value_t = 36)]
    orientation_bins: usize,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
    /// Recompute every width into the output folder, replacing the profile it holds, of
    /// whatever files and options (without it, widths are added to a profile of the same
    /// files and options, and any other is refused).
    #[arg(long)]
    replace: bool,
}

/// The options of `chute-cg export`.
#[derive(Args)]
struct ExportArgs {
    /// Trajectory file (a killed run's file exports up to its last complete chunk).
    file: PathBuf,
    /// File format.
    #[arg(long, value_enum, default_value_t = ExportFormat::Xyz)]
    format: ExportFormat,
    /// Output folder.
    #[arg(short = 'o', long = "out", default_value = "export")]
    out: PathBuf,
    /// Earliest frame time exported.
    #[arg(long)]
    t_min: Option<f64>,
    /// Latest frame time exported.
    #[arg(long)]
    t_max: Option<f64>,
    /// Export every n-th frame of the window.
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Species to export (indices into the header's species table), comma-separated;
    /// default all.
    #[arg(long, value_delimiter = ',')]
    species: Option<Vec<u16>>,
    /// Leave out the fixed base spheres (exported by default as type `base`).
    #[arg(long)]
    no_base: bool,
}

/// The options of `chute-cg snapshot`.
#[derive(Args)]
struct SnapshotArgs {
    /// Trajectory file.
    file: PathBuf,
    /// Time of the frame (the nearest frame is drawn; default the last frame).
    #[arg(long = "t")]
    time: Option<f64>,
    /// Picture file, .png or .svg.
    #[arg(short = 'o', long = "out", default_value = "snapshot.png")]
    out: PathBuf,
    /// Width in pixels (the height follows from the box).
    #[arg(long, default_value_t = 1000)]
    width: u32,
    /// v_x at the ends of the colour scale, as MIN,MAX (default the frame's range).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "MIN,MAX",
        allow_hyphen_values = true
    )]
    v_range: Option<Vec<f64>>,
}

impl ProfileArgs {
    /// The coarse-graining parameters these options ask for.
    fn params(&self) -> Params {
        Params {
            widths: self.widths.clone(),
            cutoff_factor: self.cutoff,
            t_min: self.t_min,
            t_max: self.t_max,
            all_frames: self.all_frames,
            stride: self.stride,
            grid: GridSpec {
                y_min: self.y_min,
                y_max: self.y_max,
                spacing: self.dy,
                count: self.ny,
            },
            mass_model: match self.mass {
                MassArg::Point => MassModel::Point,
                MassArg::Segment => MassModel::Segment {
                    elements: self.segments,
                },
            },
            kinetic: self.kinetic,
            fixed: self.fixed,
            direct_pass: !self.no_direct,
            orientation_bins: self.orientation_bins,
        }
    }
}

impl ExportArgs {
    /// The export options these options ask for; a missing time bound is open.
    fn options(&self) -> ExportOptions {
        ExportOptions {
            format: self.format,
            window: TimeWindow::new(
                self.t_min.unwrap_or(f64::NEG_INFINITY),
                self.t_max.unwrap_or(f64::INFINITY),
            ),
            stride: self.stride,
            species: self.species.clone(),
            base: !self.no_base,
        }
    }
}

impl SnapshotArgs {
    /// The drawing options these options ask for; `--v-range` must be two numbers (clap
    /// splits it at the commas but cannot count them).
    fn options(&self) -> Result<SnapshotOptions, CgError> {
        let velocity_range = match self.v_range.as_deref() {
            None => None,
            Some(&[lo, hi]) => Some((lo, hi)),
            Some(other) => {
                return Err(CgError::parameter(
                    "--v-range",
                    format!("{other:?}"),
                    "give two numbers, MIN,MAX",
                ))
            }
        };
        Ok(SnapshotOptions {
            time: self.time,
            width: self.width,
            velocity_range,
        })
    }
}

/// Runs the command line; errors are reported by `main` with exit status 1.
fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("chute-cg: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one subcommand: results go to files (or stdout for `columns` and `summary`),
/// what was done to stderr.
fn run(command: Command) -> Result<(), CgError> {
    match command {
        Command::Profile(args) => profile(&args),
        Command::Export(args) => export_frames(&args),
        Command::Snapshot(args) => draw_snapshot(&args),
        Command::History { file, out } => write_history(&file, &out),
        Command::Columns => {
            print!("{}", output::column_table_markdown());
            Ok(())
        }
        Command::Summary { files } => summarize(&files),
    }
}

/// `chute-cg summary`: the summary of each file on stdout, a blank line between files.
fn summarize(files: &[PathBuf]) -> Result<(), CgError> {
    for (n, file) in files.iter().enumerate() {
        if n > 0 {
            println!();
        }
        let reader = chute_formats::TrajectoryReader::open(file)?;
        print!("{}", chute_regime::summary::summarize(file, &reader)?);
    }
    Ok(())
}

/// `chute-cg export`: writes the frames as files for a viewer and says what was written,
/// warning first when the file had to be recovered (a killed run).
fn export_frames(args: &ExportArgs) -> Result<(), CgError> {
    let done = export::export(&args.file, &args.out, &args.options())?;
    if let Some(warning) = &done.recovered {
        eprintln!("chute-cg: warning: {}: {warning}", args.file.display());
    }
    eprintln!(
        "chute-cg: {} frames (t = {} .. {}) of {} particles and {} base spheres; series index {}",
        done.frames,
        done.time_range.0,
        done.time_range.1,
        done.particles,
        done.base_spheres,
        done.index.display()
    );
    Ok(())
}

/// `chute-cg snapshot`: draws one frame and says which one, with the picture's size and
/// the colour scale used (the frame's range unless `--v-range` was given).
fn draw_snapshot(args: &SnapshotArgs) -> Result<(), CgError> {
    let drawn = snapshot::snapshot(&args.file, &args.out, &args.options()?)?;
    eprintln!(
        "chute-cg: drew step {} (t = {}) into {} ({} x {} px, v_x colour scale {} .. {})",
        drawn.step,
        drawn.time,
        args.out.display(),
        drawn.size.0,
        drawn.size.1,
        drawn.velocity_range.0,
        drawn.velocity_range.1
    );
    Ok(())
}

/// `chute-cg history`: writes the time series, the regime verdict and the plot, and names
/// the files written (a plot that could not be drawn is a warning, not an error).
fn write_history(file: &Path, out: &Path) -> Result<(), CgError> {
    let written = history::write_history(file, out)?;
    if let Some(note) = &written.skipped {
        eprintln!("chute-cg: warning: {note}");
    }
    let names: Vec<String> = written
        .files
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    eprintln!("chute-cg: wrote {}", names.join(", "));
    Ok(())
}

/// `chute-cg profile`: coarse-grains the files at every width, writes the profiles (and
/// plots) into the output folder, and says what was averaged and how long it took.
fn profile(args: &ProfileArgs) -> Result<(), CgError> {
    // A folder the outputs may not replace, or add widths to, is refused before the frames
    // are read.
    output::check_output_folder(&args.out)?;
    let started = std::time::Instant::now();
    let folder = match args.replace {
        true => None,
        false => ProfileFolder::read(&args.out)?,
    };
    let profiles = match folder {
        None => Profiler::new(args.params())
            .quiet(args.quiet)
            .run(&args.files)?,
        Some(folder) => match add_widths(args, &folder)? {
            Some(profiles) => profiles,
            None => return Ok(()),
        },
    };
    if !args.quiet {
        say_steady_windows(&profiles);
    }
    for note in &profiles.notes {
        eprintln!("chute-cg: warning: {note}");
    }
    // The command line goes into the metadata, which traces the outputs to how they were made.
    let command_line = std::env::args().collect::<Vec<_>>().join(" ");
    let written = output::write_all_with(&profiles, &args.out, Some(command_line), !args.no_plots)?;
    for line in &written.skipped {
        eprintln!("chute-cg: warning: {line}");
    }
    if !args.quiet {
        eprintln!(
            "chute-cg: {} particle frames, {} contact frames, {} widths in {:.2} s; wrote {} files to {}",
            profiles.frames,
            profiles.contact_frames,
            profiles.widths.len(),
            started.elapsed().as_secs_f64(),
            written.files.len(),
            args.out.display()
        );
    }
    Ok(())
}

/// The profiles of `folder` with the widths asked for added, saying on stderr which widths
/// it holds (not recomputed) and which are computed; `None` when it holds them all (the
/// inputs checked to be its own), so that there is nothing to write.
fn add_widths(args: &ProfileArgs, folder: &ProfileFolder) -> Result<Option<Profiles>, CgError> {
    let plan = folder.plan(&args.params(), &args.files)?;
    let out = args.out.display();
    let list = |widths: &[f64]| {
        let texts: Vec<String> = widths.iter().map(f64::to_string).collect();
        texts.join(", ")
    };
    if !plan.present.is_empty() {
        eprintln!(
            "chute-cg: {out} already holds w = {}: not recomputed",
            list(&plan.present)
        );
    }
    if plan.new.is_empty() {
        folder.check_input_hashes(&args.files)?;
        eprintln!("chute-cg: nothing to compute: {out} is left as it is");
        return Ok(None);
    }
    eprintln!(
        "chute-cg: computing w = {} and adding them to the {} widths of {out}",
        list(&plan.new),
        folder.widths().len()
    );
    folder
        .merged_profiles(&plan, args.quiet, &args.files)
        .map(Some)
}

/// Names, for each input that recorded a steady window, the window averaged over by
/// default, and how to choose another: the default is not obvious from the command line.
fn say_steady_windows(profiles: &Profiles) {
    for input in &profiles.inputs {
        if let Some((a, b)) = input.steady_window {
            eprintln!(
                "chute-cg: {}: averaging over the steady window t = {a}..{b} that the run recorded (--t-min/--t-max choose another, --all-frames uses every frame)",
                input.path
            );
        }
    }
}
