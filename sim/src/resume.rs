//! Resuming a run from the last checkpoint of its file into a new part file
//! (`run.mcap` → `run.part1.mcap` → `run.part2.mcap`, same run id, part + 1).
//!
//! The scene is rebuilt from the scene text stored in the header (the base is regenerated
//! from its seed, bit for bit, or read from the cache), the engine starts from the
//! checkpointed state with its tangential springs, and the run continues to the length the
//! run was started with unless a new one is given.

use std::path::{Path, PathBuf};

/// The names of a run's parts are the file format's (see `chute_formats::parts`).
pub use chute_formats::parts::{first_part_path, part_path, parts_of};
use chute_formats::{Checkpoint, FormatError, TrajectoryReader};
use chute_model::scene::Scene;
use chute_model::state::State;

use crate::config::{Backend, ConfigError, RunConfig, RunLength};
use crate::regime::Sample;
use crate::run::RunOptions;
use crate::setup::{base_spheres, scene_from, SetupError};

/// What a resume starts from.
pub struct ResumePoint {
    /// The validated configuration of the run.
    pub config: RunConfig,
    /// The scene with the checkpointed state as its initial state.
    pub scene: Scene,
    /// The checkpoint.
    pub checkpoint: Checkpoint,
    /// Run id of the run.
    pub run_id: u64,
    /// Part number of the new part.
    pub part: u32,
    /// Scene text to store (as in the earlier parts).
    pub scene_text: String,
    /// Path of the new part.
    pub output: PathBuf,
    /// Backend that wrote the checkpoint.
    pub backend: Backend,
    /// The energy samples of all earlier parts, for the regime monitor.
    pub earlier_energy: Vec<Sample>,
}

impl ResumePoint {
    /// Options for the new part: its file, the run id, the part number, the stored scene
    /// text and the energy of the earlier parts (the rest as for a fresh run).
    pub fn run_options(&self) -> RunOptions {
        let mut opts = RunOptions::new(&self.output, self.scene_text.clone());
        opts.run_id = self.run_id;
        opts.part = self.part;
        opts.earlier_energy = self.earlier_energy.clone();
        opts
    }
}

/// Why a run cannot be resumed.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// The file cannot be read.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// The stored scene no longer parses.
    #[error("scene stored in the file: {0}")]
    Config(#[from] ConfigError),
    /// The base or the scene cannot be rebuilt.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// There is nothing to resume from.
    #[error("{0}")]
    NoCheckpoint(String),
    /// The input is still being written, or the new part would replace a file.
    #[error("{0}")]
    Refused(String),
}

/// Reads `input`'s last checkpoint and rebuilds the run from it. `length` replaces the
/// run's total length (counted from step 0); `output` the new part's path.
pub fn prepare(
    input: &Path,
    output: Option<&Path>,
    length: Option<RunLength>,
    cache_dir: Option<&Path>,
) -> Result<ResumePoint, ResumeError> {
    if let Some(w) = chute_formats::lock::writer_of(input) {
        return Err(ResumeError::Refused(format!(
            "{}: is still being written by {w}: resume it once that run has stopped",
            input.display()
        )));
    }
    let reader = TrajectoryReader::open(input)?;
    if let Some(rec) = reader.recovery() {
        eprintln!("note: {}", rec.warning);
    }
    let header = reader.header().clone();
    let output = next_part_output(input, header.part, output);
    let checkpoint = reader.last_checkpoint()?.ok_or_else(|| {
        ResumeError::NoCheckpoint(format!(
            "{}: no checkpoint in the file (the run stopped before its first checkpoint); start it again",
            input.display()
        ))
    })?;
    let scene_text = match length {
        Some(l) => RunConfig::stored_text(&header.scene_text, Some(l)),
        None => header.scene_text.clone(),
    };
    let config = RunConfig::parse(&input.display().to_string(), &scene_text, None)?;
    refuse_nothing_to_run(input, &reader, &checkpoint, config.steps, length.is_some())?;
    let base = base_spheres(&config, cache_dir)?;
    let scene = scene_from(&config, base, State::from_checkpoint(&checkpoint))?;
    let backend = Backend::of_engine(&checkpoint.backend);
    let earlier_energy = energy_through(input, &reader)?
        .iter()
        .map(|e| Sample::of(e, scene.len()))
        .collect();
    let part = header.part + 1;
    Ok(ResumePoint {
        config,
        scene,
        checkpoint,
        run_id: header.run_id,
        part,
        scene_text,
        output,
        backend,
        earlier_energy,
    })
}

/// The last checkpoint of the run whose first part is `first`: that of its latest part
/// that holds one. Checkpoints fall on whole multiples of the checkpoint interval only (so
/// that a run extended with `resume` is the longer run bit for bit), so this is the run's
/// state up to one interval before its end.
pub fn final_checkpoint(first: &Path) -> Result<Checkpoint, ResumeError> {
    for part in parts_of(first).iter().rev() {
        if let Some(c) = TrajectoryReader::open(part)?.last_checkpoint()? {
            return Ok(c);
        }
    }
    Err(ResumeError::NoCheckpoint(format!(
        "{}: no checkpoint in the run's files to continue from",
        first.display()
    )))
}

/// Refuses a resume that would run nothing new: a length (`steps`, total) that ends at or
/// before the checkpoint, or a run whose file says it completed, unless the new length
/// goes beyond its end (resuming it would only rerun the steps after its last checkpoint).
fn refuse_nothing_to_run(
    input: &Path,
    reader: &TrajectoryReader,
    checkpoint: &Checkpoint,
    steps: u64,
    new_length: bool,
) -> Result<(), ResumeError> {
    let name = input.display();
    if steps <= checkpoint.step {
        return Err(ResumeError::Refused(format!(
            "{name}: the run length ({steps} steps) ends at or before the checkpoint it would resume from (step {}, t = {:.4}): give a longer --duration or --steps (totals, counted from t = 0)",
            checkpoint.step, checkpoint.time
        )));
    }
    let completed = reader.run_end().ok().flatten().filter(|e| {
        matches!(e.reason, chute_formats::EndReason::Completed) && (!new_length || steps <= e.step)
    });
    if let Some(end) = completed {
        return Err(ResumeError::Refused(format!(
            "{name}: the run completed at step {} (t = {:.4}); give --duration or --steps beyond it to extend it",
            end.step, end.time
        )));
    }
    Ok(())
}

/// Where the part after `input` (part `part` of its run) goes: `output`, else the next
/// `.partN.mcap` beside the first part.
pub fn next_part_output(input: &Path, part: u32, output: Option<&Path>) -> PathBuf {
    output
        .map(Path::to_path_buf)
        .unwrap_or_else(|| part_path(&first_part_path(input), part + 1))
}

/// Refuses a new part at `output` when a file is there: `chute-sim resume` never replaces
/// one. (The next part after [`latest_part`] is free by construction; this guards `-o`. A
/// sweep resumes a point from the part before one killed ahead of its first checkpoint,
/// replacing that one: it does not call this.)
pub fn refuse_existing_output(output: &Path) -> Result<(), ResumeError> {
    if output.exists() {
        return Err(ResumeError::Refused(format!(
            "{}: exists; resume never replaces a file: give another -o",
            output.display()
        )));
    }
    Ok(())
}

/// The latest part of the run that `input` (part k of it) belongs to: the last of the parts
/// k + 1, k + 2, … beside it that continue the run (same run id, the part number its name
/// says), else `input` itself. `resume` continues from it into the next free part, so that
/// resuming a part that was resumed before extends the run instead of replacing its later
/// parts. A file under a part's name that belongs to another run is refused.
pub fn latest_part(input: &Path) -> Result<PathBuf, ResumeError> {
    let header = TrajectoryReader::open(input)?.header().clone();
    let first = first_part_path(input);
    let mut latest = input.to_path_buf();
    for part in header.part + 1.. {
        let next = part_path(&first, part);
        if !next.exists() {
            break;
        }
        let found = TrajectoryReader::open(&next)?.header().clone();
        if found.run_id != header.run_id || found.part != part {
            return Err(ResumeError::Refused(format!(
                "{}: holds part {} of run {:016x}, not part {part} of run {:016x} that {} is part {} of: resume never replaces a file; move it away, or give -o",
                next.display(),
                found.part,
                found.run_id,
                header.run_id,
                input.display(),
                header.part
            )));
        }
        latest = next;
    }
    Ok(latest)
}

/// The energy samples of a run from its first part through the part `input` is (open in
/// `reader`), in time order and each time once: a resumed part starts at its checkpoint,
/// so consecutive parts share samples. Missing earlier parts are skipped.
pub fn energy_through(
    input: &Path,
    reader: &TrajectoryReader,
) -> Result<Vec<chute_formats::EnergySample>, ResumeError> {
    let first = first_part_path(input);
    let mut energy = Vec::new();
    for k in 0..=reader.header().part {
        let p = part_path(&first, k);
        if p == input {
            energy.extend(reader.energy()?);
        } else if p.exists() {
            energy.extend(TrajectoryReader::open(&p)?.energy()?);
        }
    }
    energy.sort_by(|a, b| a.time.total_cmp(&b.time));
    energy.dedup_by(|a, b| a.time == b.time);
    Ok(energy)
}
