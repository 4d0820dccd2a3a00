//! `chute-cg`: coarse-grain chute trajectory files into profiles, or summarise a file.

use std::path::PathBuf;
use std::process::ExitCode;

use chute_cg::export::{ExportFormat, ExportOptions};
use chute_cg::snapshot::SnapshotOptions;
use chute_cg::{
    export, history, output, snapshot, summary, FixedConvention, GridSpec, KineticDefinition,
    MassModel, Params, Profiler,
};
use chute_formats::TimeWindow;
use clap::{Parser, Subcommand, ValueEnum};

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

#[derive(Clone, Copy, ValueEnum)]
enum KineticArg {
    /// Fluctuations about the time-averaged CG velocity.
    Steady,
    /// Fluctuations about each frame's CG velocity.
    PerFrame,
}

#[derive(Clone, Copy, ValueEnum)]
enum FixedArg {
    /// Integrate base contacts to the flowing centre only; base forces go to the IFD.
    FlowingCentre,
    /// Integrate on to the fixed particle's centre.
    FixedCentre,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    /// Extended XYZ for OVITO (frame_NNNNNN.xyz, index.csv).
    Xyz,
    /// VTK XML unstructured grids for ParaView (frame_NNNNNN.vtu, run.pvd, index.csv).
    Vtu,
}

#[derive(Subcommand)]
enum Command {
    /// Profiles in y of density, velocity, stresses and orientation, for every width.
    // Negative numbers are values (`--w -0.01` gets the range error, `--y-min -0.1` works).
    #[command(allow_negative_numbers = true)]
    Profile {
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
        /// Use every n-th particle frame.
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
        #[arg(long, value_enum, default_value_t = KineticArg::Steady)]
        kinetic: KineticArg,
        /// Fixed-particle convention of the contact stress.
        #[arg(long, value_enum, default_value_t = FixedArg::FlowingCentre)]
        fixed: FixedArg,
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
    },
    /// Particle frames as files for OVITO (extended XYZ) or ParaView (vtu + pvd), one file
    /// per frame, written frame by frame. OVITO: open frame_*.xyz and set the Particles
    /// shape to Spherocylinder; ParaView: open run.pvd and add a Glyph (docs/viewing.md).
    Export {
        /// Trajectory file (a killed run's file exports up to its last complete chunk).
        file: PathBuf,
        /// File format.
        #[arg(long, value_enum, default_value_t = FormatArg::Xyz)]
        format: FormatArg,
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
    },
    /// A picture of one frame: side view (x–y) and top view (x–z), rods as capsules of their
    /// true size coloured by v_x, base spheres grey, periodic images at the seams.
    Snapshot {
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
    },
    /// Time series of a run: history.csv (kinetic energy per particle, mean v_x, base
    /// traction), regime.json (verdict and regime statistics) and history.png/svg with the
    /// recorded steady window shaded.
    History {
        /// Trajectory file.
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

fn run(command: Command) -> Result<(), chute_cg::CgError> {
    match command {
        Command::Columns => {
            print!("{}", output::column_table_markdown());
            Ok(())
        }
        Command::Summary { files } => {
            for (n, file) in files.iter().enumerate() {
                if n > 0 {
                    println!();
                }
                print!("{}", summary::summarize(file)?);
            }
            Ok(())
        }
        Command::Export {
            file,
            format,
            out,
            t_min,
            t_max,
            stride,
            species,
            no_base,
        } => {
            let options = ExportOptions {
                format: match format {
                    FormatArg::Xyz => ExportFormat::Xyz,
                    FormatArg::Vtu => ExportFormat::Vtu,
                },
                window: TimeWindow::new(
                    t_min.unwrap_or(f64::NEG_INFINITY),
                    t_max.unwrap_or(f64::INFINITY),
                ),
                stride,
                species,
                base: !no_base,
            };
            let done = export::export(&file, &out, &options)?;
            if let Some(warning) = &done.recovered {
                eprintln!("chute-cg: warning: {}: {warning}", file.display());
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
        Command::Snapshot {
            file,
            time,
            out,
            width,
            v_range,
        } => {
            let velocity_range = match v_range.as_deref() {
                None => None,
                Some(&[lo, hi]) => Some((lo, hi)),
                Some(other) => {
                    return Err(chute_cg::CgError::parameter(
                        "--v-range",
                        format!("{other:?}"),
                        "give two numbers, MIN,MAX",
                    ))
                }
            };
            let options = SnapshotOptions {
                time,
                width,
                velocity_range,
            };
            let drawn = snapshot::snapshot(&file, &out, &options)?;
            eprintln!(
                "chute-cg: drew step {} (t = {}) into {} ({} x {} px, v_x colour scale {} .. {})",
                drawn.step,
                drawn.time,
                out.display(),
                drawn.size.0,
                drawn.size.1,
                drawn.velocity_range.0,
                drawn.velocity_range.1
            );
            Ok(())
        }
        Command::History { file, out } => {
            let written = history::write_history(&file, &out)?;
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
        Command::Profile {
            files,
            widths,
            out,
            t_min,
            t_max,
            all_frames,
            stride,
            y_min,
            y_max,
            dy,
            ny,
            cutoff,
            mass,
            segments,
            kinetic,
            fixed,
            no_direct,
            no_plots,
            orientation_bins,
            quiet,
        } => {
            let params = Params {
                widths,
                cutoff_factor: cutoff,
                t_min,
                t_max,
                all_frames,
                stride,
                grid: GridSpec {
                    y_min,
                    y_max,
                    spacing: dy,
                    count: ny,
                },
                mass_model: match mass {
                    MassArg::Point => MassModel::Point,
                    MassArg::Segment => MassModel::Segment { elements: segments },
                },
                kinetic: match kinetic {
                    KineticArg::Steady => KineticDefinition::Steady,
                    KineticArg::PerFrame => KineticDefinition::PerFrame,
                },
                fixed: match fixed {
                    FixedArg::FlowingCentre => FixedConvention::FlowingCentre,
                    FixedArg::FixedCentre => FixedConvention::FixedCentre,
                },
                direct_pass: !no_direct,
                orientation_bins,
            };
            let started = std::time::Instant::now();
            let profiles = Profiler::new(params).quiet(quiet).run(&files)?;
            for input in &profiles.inputs {
                if let (Some((a, b)), false) = (input.steady_window, quiet) {
                    eprintln!(
                        "chute-cg: {}: averaging over the steady window t = {a}..{b} that the run recorded (--t-min/--t-max choose another, --all-frames uses every frame)",
                        input.path
                    );
                }
            }
            for note in &profiles.notes {
                eprintln!("chute-cg: warning: {note}");
            }
            let command_line = std::env::args().collect::<Vec<_>>().join(" ");
            let written = output::write_all_with(&profiles, &out, Some(command_line), !no_plots)?;
            for line in &written.skipped {
                eprintln!("chute-cg: warning: {line}");
            }
            if !quiet {
                eprintln!(
                    "chute-cg: {} particle frames, {} contact frames, {} widths in {:.2} s; wrote {} files to {}",
                    profiles.frames,
                    profiles.contact_frames,
                    profiles.widths.len(),
                    started.elapsed().as_secs_f64(),
                    written.files.len(),
                    out.display()
                );
            }
            Ok(())
        }
    }
}
