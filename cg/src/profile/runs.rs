//! Run grouping: the trajectory files of a profile run sorted into runs (parts of one run
//! concatenate in time, separate runs of one scene average as an ensemble), each part a
//! frame source, and the inputs' hashes for the metadata.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use chute_formats::{RunHeader, TimeWindow, TrajectoryReader};
use sha2::{Digest, Sha256};

use super::results::InputRecord;
use super::sources::{FileSource, FrameSource};
use super::time_window;
use crate::error::CgError;
use crate::header::SceneInfo;
use crate::params::Params;

/// One file of a run, opened.
type Part = (PathBuf, TrajectoryReader);

/// The trajectory files of a profile run, checked to be consecutive parts of runs of one
/// scene, as frame sources in order: run by run (by id), part by part.
pub(super) struct Ensemble {
    /// Header of the reference run's first part.
    pub header: RunHeader,
    /// That file's name.
    pub first_name: String,
    /// The scene every run shares.
    pub scene: SceneInfo,
    /// Independent runs.
    pub runs: usize,
    /// Every part of every run.
    pub sources: Vec<FileSource>,
}

impl Ensemble {
    /// Opens `paths`, groups them by run and checks them; `notes` gets the recovered files,
    /// runs without a steady window and windows that fail the plateau test.
    pub fn open<P: AsRef<Path>>(
        paths: &[P],
        params: &Params,
        notes: &mut Vec<String>,
    ) -> Result<Ensemble, CgError> {
        let runs = group_by_run(paths)?;
        // The reference scene is that of the first run in `runs` (ordered by id), so its
        // name is that file's, not necessarily the first given.
        let (first_name, header) = runs
            .values()
            .next()
            .and_then(|v| v.first())
            .map(|(p, r)| (p.display().to_string(), r.header().clone()))
            .expect("at least one file");
        let scene = SceneInfo::from_header(&header, &first_name)?;
        let run_count = runs.len();
        let mut sources = Vec::new();
        for (run_id, mut parts) in runs {
            parts.sort_by_key(|(_, r)| r.header().part);
            check_parts(run_id, &parts, &scene, &first_name, notes)?;
            let steady = steady_window(params, &parts, notes)?;
            let averaged = steady.unwrap_or_else(|| time_window(params));
            if let Some(note) =
                crate::plateau::drift_note(&parts, (averaged.t_min, averaged.t_max))?
            {
                notes.push(note);
            }
            sources.extend(concatenate(parts, steady));
        }
        Ok(Ensemble {
            header,
            first_name,
            scene,
            runs: run_count,
            sources,
        })
    }

    /// The parts as frame sources.
    pub fn frame_sources(&self) -> Vec<&dyn FrameSource> {
        self.sources.iter().map(|s| s as &dyn FrameSource).collect()
    }

    /// SHA-256 and size of every part, in order.
    pub fn hash_inputs(&self) -> Result<Vec<(String, u64)>, CgError> {
        self.sources.iter().map(|s| sha256_file(&s.path)).collect()
    }

    /// The metadata's record of every part, with its `hashes`.
    pub fn input_records(&self, hashes: Vec<(String, u64)>) -> Vec<InputRecord> {
        self.sources
            .iter()
            .zip(hashes)
            .map(|(s, (sha256, bytes))| InputRecord {
                path: s.path.display().to_string(),
                sha256,
                bytes,
                run_id: s.reader.header().run_id,
                part: s.reader.header().part,
                written_by: s.reader.header().software_version.clone(),
                time_range: s.time_range(),
                steady_window: s.steady.map(|w| (w.t_min, w.t_max)),
                recovered: s.reader.recovery().is_some(),
            })
            .collect()
    }
}

/// The files opened and grouped by run id (runs in id order, parts as given).
fn group_by_run<P: AsRef<Path>>(paths: &[P]) -> Result<BTreeMap<u64, Vec<Part>>, CgError> {
    let mut opened = Vec::new();
    for path in paths {
        let path = path.as_ref();
        opened.push((path.to_path_buf(), TrajectoryReader::open(path)?));
    }
    let mut runs: BTreeMap<u64, Vec<Part>> = BTreeMap::new();
    for (path, reader) in opened {
        runs.entry(reader.header().run_id)
            .or_default()
            .push((path, reader));
    }
    Ok(runs)
}

/// Checks that the parts of run `run_id` (sorted by part number) are 0, 1, 2, … each once,
/// all of the reference `scene`; notes the parts recovered from a killed run.
fn check_parts(
    run_id: u64,
    parts: &[Part],
    scene: &SceneInfo,
    first_name: &str,
    notes: &mut Vec<String>,
) -> Result<(), CgError> {
    for (n, (path, reader)) in parts.iter().enumerate() {
        let part = reader.header().part;
        if (part as usize) < n {
            return Err(CgError::input(
                path.display().to_string(),
                format!("run {run_id}: part {part} is given twice; give each part once"),
            ));
        }
        if part as usize != n {
            return Err(CgError::input(
                path.display().to_string(),
                format!(
                    "run {run_id}: part {part} given, but part {n} of the run is missing (parts must be consecutive from 0)"
                ),
            ));
        }
        let other = SceneInfo::from_header(reader.header(), &path.display().to_string())?;
        if !scene.same_system(&other) {
            return Err(CgError::input(
                path.display().to_string(),
                format!(
                    "its scene (box, particles or gravity) differs from {first_name}; only runs of the same scene can be averaged"
                ),
            ));
        }
        if let Some(report) = reader.recovery() {
            notes.push(recovery_note(path, reader, report));
        }
    }
    Ok(())
}

/// The parts of one run as frame sources that continue each other in time: a resumed part
/// may repeat the frame at its resume step, so each starts after the previous part's last
/// frame (half a frame interval past it).
fn concatenate(parts: Vec<Part>, steady: Option<TimeWindow>) -> Vec<FileSource> {
    let mut previous_end: Option<f64> = None;
    parts
        .into_iter()
        .map(|(path, reader)| {
            let source = FileSource {
                path,
                reader,
                after_time: previous_end,
                steady,
            };
            if let Some((_, last)) = source.time_range() {
                let header = source.reader.header();
                let half_frame = 0.5 * header.dt * header.particle_interval.max(1) as f64;
                previous_end = Some(last + half_frame);
            }
            source
        })
        .collect()
}

/// The steady window recorded by the last part of a run (its final verdict), when the
/// run is to be averaged over it: no `t_min`/`t_max` and no `all_frames`. A run without
/// one is averaged over all its frames, with a note saying so.
fn steady_window(
    params: &Params,
    parts: &[Part],
    notes: &mut Vec<String>,
) -> Result<Option<TimeWindow>, CgError> {
    if params.all_frames || params.t_min.is_some() || params.t_max.is_some() {
        return Ok(None);
    }
    let Some((path, last)) = parts.last() else {
        return Ok(None);
    };
    let end = last.run_end()?;
    let window = end
        .as_ref()
        .and_then(|e| e.statistics.as_ref())
        .and_then(|s| s.averaging_window);
    match window {
        Some([t_min, t_max]) => Ok(Some(TimeWindow { t_min, t_max })),
        None => {
            let verdict = end.map_or("no end record".to_string(), |e| {
                format!("verdict {:?}", e.regime)
            });
            notes.push(format!(
                "{}: no steady window recorded ({verdict}): averaging over all frames; give --t-min/--t-max to choose a window",
                path.display()
            ));
            Ok(None)
        }
    }
}

/// The warning for a file recovered from a killed run, or still being written (its lock
/// held). The frames in the lost tail are
/// not counted: the unfinished chunk's bytes say nothing reliable about how many frames
/// it held (its size on disk depends on when the kill came), so only the time of the last
/// frame kept is given.
fn recovery_note(
    path: &Path,
    reader: &TrajectoryReader,
    report: &chute_formats::RecoveryReport,
) -> String {
    let last_frame = reader
        .channels()
        .into_iter()
        .find(|c| c.topic == chute_formats::channels::PARTICLES && c.message_count > 0)
        .map_or("no particle frame kept".to_string(), |p| {
            format!(
                "{} particle frames kept up to t = {}; any after it are lost",
                p.message_count, p.last_time
            )
        });
    let what = match report.writer {
        Some(w) => format!("still being written by {w}: read up to its last complete chunk"),
        None => "recovered from a killed run".to_string(),
    };
    format!(
        "{}: {what} ({} complete chunks, {} messages kept, {} bytes lost): {}; {}",
        path.display(),
        report.complete_chunks,
        report.messages,
        report.bytes_lost,
        last_frame,
        report.warning
    )
}

/// SHA-256 (hex) and size of a file, read in 1 MiB blocks.
pub(crate) fn sha256_file(path: &Path) -> Result<(String, u64), CgError> {
    let mut file = std::fs::File::open(path)
        .map_err(|e| CgError::input(path.display().to_string(), format!("cannot open: {e}")))?;
    let mut hasher = Sha256::new();
    let mut buffer = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = file
            .read(&mut buffer)
            .map_err(|e| CgError::input(path.display().to_string(), format!("read error: {e}")))?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
        bytes += n as u64;
    }
    let digest = hasher.finalize();
    Ok((digest.iter().map(|b| format!("{b:02x}")).collect(), bytes))
}
