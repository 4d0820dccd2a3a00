//! The output folder of a sweep: `points/NAME.mcap` (and its `.partK.mcap` resumes) beside
//! `points/NAME.toml`, the point's scene; `sweep-points.json`, which ties the folder to the
//! points of one sweep; the table and the plots.

use std::path::{Path, PathBuf};

use chute_formats::{EndReason, RunEnd, TrajectoryReader};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::file::{Point, Sweep};
use super::SweepError;
pub use crate::resume::parts_of;

/// Name of the file that ties a folder to the points of one sweep.
pub const LOCK_FILE: &str = "sweep-points.json";

/// What `sweep-points.json` holds.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct Lock {
    /// SHA-256 over every point's name and scene text.
    hash: String,
    /// The sweep file that made the folder.
    sweep_file: String,
    /// Point names in array order.
    points: Vec<String>,
}

/// The output folder of a sweep.
#[derive(Debug, Clone)]
pub struct SweepDir {
    /// The folder.
    pub root: PathBuf,
}

/// Where a point's run stands.
#[derive(Debug, Clone)]
pub enum PointState {
    /// No run file yet.
    Missing,
    /// The run ended: completed (stopped at its length or once steady) or blew up.
    Finished(Box<RunEnd>),
    /// Killed or interrupted: resume from the last checkpoint of this part file.
    Resumable(PathBuf),
    /// Killed before its first checkpoint: start again.
    Restart,
}

fn io_error(path: &Path, source: std::io::Error) -> SweepError {
    SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `text` to `path` through a temporary file, so that array tasks writing the same
/// file at once never leave a half-written one.
fn write_atomically(path: &Path, text: &str) -> Result<(), SweepError> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text).map_err(|e| io_error(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_error(path, e))
}

impl SweepDir {
    /// The folder at `root` (nothing is created).
    pub fn new(root: &Path) -> SweepDir {
        SweepDir {
            root: root.to_path_buf(),
        }
    }

    /// First part of a point's run.
    pub fn run_file(&self, point: &Point) -> PathBuf {
        self.root
            .join("points")
            .join(format!("{}.mcap", point.name))
    }

    /// First part of the fresh run that checks a continued point at an edge of its chain
    /// (docs/sweep.md, "Continuation").
    pub fn check_file(&self, point: &Point) -> PathBuf {
        self.root
            .join("points")
            .join(format!("{}.fresh.mcap", point.name))
    }

    /// A point's scene file.
    pub fn scene_file(&self, point: &Point) -> PathBuf {
        self.root
            .join("points")
            .join(format!("{}.toml", point.name))
    }

    /// A run file's path relative to the folder, as the table names it.
    pub fn relative(&self, path: &Path) -> String {
        path.strip_prefix(&self.root)
            .unwrap_or(path)
            .display()
            .to_string()
    }

    /// Creates the folder for `sweep`, or checks that it holds the same points; writes the
    /// lock file and every point's scene file.
    pub fn prepare(&self, sweep: &Sweep) -> Result<(), SweepError> {
        let points = self.root.join("points");
        std::fs::create_dir_all(&points).map_err(|e| io_error(&points, e))?;
        self.check(sweep)?;
        let lock = lock_of(sweep);
        let text = serde_json::to_string_pretty(&lock).map_err(SweepError::Json)?;
        write_atomically(&self.root.join(LOCK_FILE), &text)?;
        for p in &sweep.points {
            write_atomically(&self.scene_file(p), &p.text)?;
        }
        Ok(())
    }

    /// Refuses a folder whose lock file names other points than `sweep` makes.
    pub fn check(&self, sweep: &Sweep) -> Result<(), SweepError> {
        let path = self.root.join(LOCK_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(io_error(&path, e)),
        };
        let old: Lock = serde_json::from_str(&text).map_err(SweepError::Json)?;
        let new = lock_of(sweep);
        if old.hash == new.hash {
            return Ok(());
        }
        let difference = old
            .points
            .iter()
            .zip(&new.points)
            .position(|(a, b)| a != b)
            .map(|k| format!("point {k} was `{}`, now `{}`", old.points[k], new.points[k]))
            .unwrap_or_else(|| {
                if old.points.len() == new.points.len() {
                    "the same point names, but their scenes differ".into()
                } else {
                    format!(
                        "{} points before, {} now",
                        old.points.len(),
                        new.points.len()
                    )
                }
            });
        Err(SweepError::Mismatch(format!(
            "{} holds the points of another sweep (made from {}): {} no longer matches them \
             ({difference}); write to another folder, or remove this one to start again",
            self.root.display(),
            old.sweep_file,
            sweep.source.display()
        )))
    }

    /// The existing part files of a point's run, in order.
    pub fn parts(&self, point: &Point) -> Vec<PathBuf> {
        parts_of(&self.run_file(point))
    }

    /// Where `point`'s run stands, from its part files.
    pub fn state(&self, point: &Point) -> PointState {
        state_of(&self.run_file(point))
    }
}

/// Where the run whose first part is `first` stands, from its part files.
pub fn state_of(first: &Path) -> PointState {
    let parts = parts_of(first);
    let Some(last) = parts.last() else {
        return PointState::Missing;
    };
    let end = TrajectoryReader::open(last)
        .ok()
        .and_then(|r| r.run_end().ok().flatten());
    if let Some(end) = end {
        if matches!(end.reason, EndReason::Completed | EndReason::BlowUp { .. }) {
            return PointState::Finished(Box::new(end));
        }
    }
    // A part killed before its first checkpoint holds nothing to resume from; the part
    // before it does (a part starts at its predecessor's checkpoint).
    let resumable = parts.iter().rev().find(|p| {
        TrajectoryReader::open(p)
            .ok()
            .and_then(|r| r.last_checkpoint().ok().flatten())
            .is_some()
    });
    match resumable {
        Some(p) => PointState::Resumable(p.clone()),
        None => PointState::Restart,
    }
}

fn lock_of(sweep: &Sweep) -> Lock {
    let mut hash = Sha256::new();
    for p in &sweep.points {
        hash.update(p.name.as_bytes());
        hash.update([0]);
        hash.update(p.text.as_bytes());
        hash.update([0]);
    }
    Lock {
        hash: format!("{:x}", hash.finalize()),
        sweep_file: sweep.source.display().to_string(),
        points: sweep.points.iter().map(|p| p.name.clone()).collect(),
    }
}
