//! `accuracy-cost`: what accuracy costs in time, measured on plateau flows. Every setting a
//! user would trade for speed (time step, contact stiffness, neighbour skin, f32, output
//! cadence, coarse-graining) branches from the same three plateau states of two scenes, is
//! judged by the plateau test over replicas and compared with the reference in units of the
//! chaos floor; `docs/accuracy-cost.md` gets the tables and the log–log plots (PNG and SVG)
//! under `docs/accuracy-cost/`. The runs are jobs in a work folder: a killed study continues
//! where it stopped.

#[path = "../study/mod.rs"]
mod study;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use study::common::{load_average, Mode};
use study::measure::SettingResult;
use study::plateau::{Flow, Job, Setting};
use study::report::Report;
use study::sections::{self, Clock, Studies};
use study::{effects, measure, pool, precision, skin, timestep};

/// Measured accuracy against cost of chute's settings on plateau flows.
#[derive(Parser)]
struct Args {
    /// Tiny scenes and runs of a few time units (a few minutes on 2 CPU cores): checks the
    /// pipeline, not the physics.
    #[arg(long)]
    quick: bool,
    /// The report to write; plots go into `<stem>/` beside it (default
    /// `docs/accuracy-cost.md`, with --quick `out/accuracy-cost/quick-report/accuracy-cost.md`;
    /// with --only it must be given, so that the full report is not overwritten).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Work folder of the runs (default `out/accuracy-cost/full` or `.../quick`); completed
    /// runs found there are kept.
    #[arg(long)]
    work: Option<PathBuf>,
    /// Runs side by side (one core each).
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Runs only the branches whose name (`FLOW/SETTING/seed-N`, e.g. `zeta-1.01/f32`)
    /// starts with one of these (repeatable; every spin-up still runs). The report then
    /// shows the rest as not run: for measuring a few settings again, not for the record.
    #[arg(long, value_name = "PREFIX")]
    only: Vec<String>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Runs one job of the study into the work folder (what the study's children do).
    #[command(hide = true)]
    Job {
        /// The job's name (`FLOW/SETTING/seed-N`).
        id: String,
    },
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mode = Mode { quick: args.quick };
    let flows = study::plateau::flows(mode)?;
    let work = args
        .work
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/accuracy-cost").join(mode.pick("quick", "full")));
    if let Some(Command::Job { id }) = &args.command {
        let cost = Job::from_id(id, &flows)?.run(&work, &flows)?;
        eprintln!("{id}: {:.1} wall s per time unit", cost.wall_per_time());
        return Ok(());
    }
    let output = report_path(args.output.as_deref(), mode, &args.only)?;
    let clock = Clock {
        started: Instant::now(),
        load_at_start: load_average(),
    };
    let studies = run(mode, &work, flows, args.jobs, &args.only)?;
    let plots = output.with_extension("");
    let stem = plots.file_name().map(|n| n.to_string_lossy().into_owned());
    let mut r = Report::new(&stem.unwrap_or_default());
    std::fs::create_dir_all(&plots).with_context(|| format!("create {}", plots.display()))?;
    sections::write(&mut r, &plots, mode, &clock, &studies)?;
    std::fs::write(&output, &r.text).with_context(|| format!("write {}", output.display()))?;
    remove_stale_plots(&plots, &r.text)?;
    eprintln!(
        "wrote {} in {:.0} s",
        output.display(),
        clock.started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Where the report goes: `output`, else the full mode's `docs/accuracy-cost.md` or the
/// quick mode's beside its work folder. A run of some branches (`only`) must name its own:
/// it would overwrite the full report with rows not run.
fn report_path(output: Option<&Path>, mode: Mode, only: &[String]) -> Result<PathBuf> {
    match output {
        Some(path) => Ok(path.to_path_buf()),
        None if !only.is_empty() => bail!(
            "--only runs some branches again: give --output for its report (for example \
             out/accuracy-cost-only.md); the default, docs/accuracy-cost.md, is the full report"
        ),
        None => Ok(PathBuf::from(mode.pick(
            "out/accuracy-cost/quick-report/accuracy-cost.md",
            "docs/accuracy-cost.md",
        ))),
    }
}

/// Removes the figures (PNG and SVG) of `plots` that the report `text` no longer shows: an
/// earlier report's, of a group that has nothing to show this time.
fn remove_stale_plots(plots: &Path, text: &str) -> Result<()> {
    for entry in std::fs::read_dir(plots).with_context(|| format!("read {}", plots.display()))? {
        let path = entry?.path();
        let figure = matches!(
            path.extension().and_then(|e| e.to_str()),
            Some("png" | "svg")
        );
        let shown = path
            .file_stem()
            .and_then(|s| s.to_str())
            .is_some_and(|stem| text.contains(&format!("/{stem}.png)")));
        if figure && !shown {
            std::fs::remove_file(&path).with_context(|| format!("remove {}", path.display()))?;
        }
    }
    Ok(())
}

/// Runs (or finds completed in `work`) every job (the spin-ups and those of the branches
/// named by `only`, when it names any), then measures everything from them.
fn run(
    mode: Mode,
    work: &Path,
    flows: Vec<Flow>,
    parallel: usize,
    only: &[String],
) -> Result<Studies> {
    let jobs = selected(Job::all(&flows), &flows, only);
    announce(work, &flows, &jobs, parallel, "estimate");
    let (spin_ups, branches): (Vec<Job>, Vec<Job>) = jobs.iter().partition(|j| j.is_spin_up());
    eprintln!("spinning up {} seeds to their plateaus", spin_ups.len());
    let failed = pool::run_jobs(mode, work, &flows, &spin_ups, parallel)?;
    if !failed.is_empty() {
        bail!(
            "spin-ups failed (see their logs in {}): {failed:?}",
            work.display()
        );
    }
    announce(
        work,
        &flows,
        &branches,
        parallel,
        "from the measured spin-ups",
    );
    eprintln!("branching every setting from the plateau states");
    let mut failed = pool::run_jobs(mode, work, &flows, &branches, parallel)?;
    eprintln!("judging the replicas and coarse-graining");
    let mut results = measure_all(work, &flows);
    // Settings whose replicas are still relaxing or undetermined are run longer, a
    // checkpoint interval at a time, up to the flow's longest branches.
    while lengthen_undecided(work, &flows, &results)? {
        announce(work, &flows, &branches, parallel, "lengthening");
        failed = pool::run_jobs(mode, work, &flows, &branches, parallel)?;
        results = measure_all(work, &flows);
    }
    let cg = (0..flows.len())
        .map(|flow| sections::cg_groups(work, &flows, flow, &results[flow][0]))
        .collect::<Result<Vec<_>>>()?;
    eprintln!("closed-form time-step cases");
    let closed = timestep::run(mode)?;
    let reference = |flow| {
        Job::Branch {
            flow,
            setting: Setting::Reference,
            seed: study::plateau::SEEDS[0],
        }
        .start(work, &flows)
    };
    let (rods, spheres) = (reference(0)?, reference(1)?);
    eprintln!("skin check and the cost of each effect");
    let skin = skin::run(mode, &rods)?;
    let adapter = precision::adapter();
    let effects = effects::run(mode, &spheres, &rods, adapter.is_some())?;
    Ok(Studies {
        flows,
        results,
        cg,
        closed,
        skin,
        effects,
        adapter,
        failed,
        work: work.to_path_buf(),
    })
}

/// The jobs of `jobs` that run: all when `only` is empty, else the spin-ups and the jobs
/// whose name starts with one of `only`.
fn selected(jobs: Vec<Job>, flows: &[Flow], only: &[String]) -> Vec<Job> {
    jobs.into_iter()
        .filter(|j| {
            let id = j.id(flows);
            only.is_empty() || j.is_spin_up() || only.iter().any(|p| id.starts_with(p.as_str()))
        })
        .collect()
}

/// Judges and measures every setting of every flow, each flow's chaos floor set.
fn measure_all(work: &Path, flows: &[Flow]) -> Vec<Vec<SettingResult>> {
    (0..flows.len())
        .map(|flow| {
            let mut results: Vec<SettingResult> = study::plateau::SETTINGS
                .into_iter()
                .map(|s| measure::measure(work, flows, flow, s))
                .collect();
            let floor = measure::chaos_floor(&results);
            for r in &mut results {
                r.floor = floor;
            }
            results
        })
        .collect()
}

/// Lengthens the branches of every setting whose replicas are relaxing or undetermined
/// (see [`study::plateau::lengthen`]), saying which; whether any was.
fn lengthen_undecided(work: &Path, flows: &[Flow], results: &[Vec<SettingResult>]) -> Result<bool> {
    let mut any = false;
    for (flow, settings) in results.iter().enumerate() {
        for r in settings.iter().filter(|r| r.undecided()) {
            if study::plateau::lengthen(work, flows, flow, r.setting)? {
                let length = study::plateau::branch_length(work, flows, flow, r.setting);
                eprintln!(
                    "  {}/{}: {} after {} time units: lengthened to {length}",
                    flows[flow].name,
                    r.setting.key(),
                    r.verdict(),
                    length - flows[flow].branch_checkpoint
                );
                any = true;
            }
        }
    }
    Ok(any)
}

/// Prints how long the jobs of `jobs` not yet completed will take, `parallel` at a time.
fn announce(work: &Path, flows: &[Flow], jobs: &[Job], parallel: usize, basis: &str) {
    let left = jobs
        .iter()
        .filter(|j| j.cost(work, flows).is_none())
        .count();
    let seconds = pool::remaining_seconds(work, flows, jobs, parallel);
    let per_time = pool::seconds_per_time(work, flows);
    eprintln!(
        "{left} of {} runs left in {}: about {:.0} min on {parallel} cores ({basis}: the references cost {} wall s per time unit on one core)",
        jobs.len(),
        work.display(),
        seconds / 60.0,
        per_time
            .iter()
            .zip(flows)
            .map(|(s, f)| format!("{s:.2} ({})", f.name))
            .collect::<Vec<_>>()
            .join(", ")
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_the_report_no_longer_shows_are_removed_and_others_kept() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["shown.png", "shown.svg", "old.png", "old.svg", "notes.txt"] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        let text = "![shown](accuracy-cost/shown.png)\n";
        remove_stale_plots(dir.path(), text).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["notes.txt", "shown.png", "shown.svg"]);
    }

    #[test]
    fn the_quick_mode_and_a_run_of_some_branches_never_write_over_the_full_report() {
        let full = PathBuf::from("docs/accuracy-cost.md");
        let (quick, full_mode) = (Mode { quick: true }, Mode { quick: false });
        assert_eq!(report_path(None, full_mode, &[]).unwrap(), full);
        assert!(report_path(None, quick, &[])
            .unwrap()
            .starts_with("out/accuracy-cost"));
        let only = ["zeta-1.01/f32".to_string()];
        let err = report_path(None, full_mode, &only).unwrap_err().to_string();
        assert!(err.contains("--only") && err.contains("--output"), "{err}");
        let elsewhere = Path::new("out/some.md");
        assert_eq!(
            report_path(Some(elsewhere), full_mode, &only).unwrap(),
            elsewhere
        );
    }

    #[test]
    fn a_report_links_its_images_in_the_folder_named_after_it() {
        let mut r = Report::new("near-spheres-f32");
        r.image("precision", "precision-zeta-1.01.png");
        assert_eq!(
            r.text,
            "![precision](near-spheres-f32/precision-zeta-1.01.png)\n\n"
        );
    }

    #[test]
    fn only_keeps_the_spin_ups_and_the_branches_it_names() {
        let flows = study::plateau::flows(Mode { quick: true }).unwrap();
        let all = Job::all(&flows);
        assert_eq!(selected(all.clone(), &flows, &[]).len(), all.len());
        let only = [format!("{}/f32", flows[1].name)];
        let kept = selected(all, &flows, &only);
        let ids: Vec<String> = kept.iter().map(|j| j.id(&flows)).collect();
        let spin_ups = kept.iter().filter(|j| j.is_spin_up()).count();
        assert_eq!(
            spin_ups,
            flows.len() * study::plateau::SEEDS.len(),
            "{ids:?}"
        );
        let branches: Vec<&String> = ids.iter().filter(|id| !id.contains("/spin-up/")).collect();
        assert_eq!(branches.len(), study::plateau::SEEDS.len(), "{ids:?}");
        assert!(
            branches.iter().all(|id| id.starts_with(&only[0])),
            "{ids:?}"
        );
    }
}
