//! Adding widths to a profile folder. A folder's `metadata.json` records what its profile
//! was made from: the software, the inputs' SHA-256 and sizes, and every parameter with
//! its defaults resolved. A profile of the same files and parameters asked into it with
//! other widths computes only the widths the folder lacks and merges them with those it
//! holds (read back from its `profiles.csv`) into the set a run of all the widths at once
//! would write, the new widths after the folder's. Whatever else differs is refused,
//! naming it, before a frame is read: widths of other inputs or options would not belong
//! together in one table.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::CgError;
use crate::output::{read_profiles_csv, METADATA_JSON, PROFILES_CSV};
use crate::params::{Grid, MassModel, Params};
use crate::profile::{EarlierCommand, InputRecord, Profiler, Profiles, WidthProfile};

/// What to do when a folder cannot take the widths asked for.
const HOW_TO_PROCEED: &str =
    "give another -o, or --replace to recompute everything into this folder";

/// A profile folder as its `metadata.json` records it.
pub struct ProfileFolder {
    dir: PathBuf,
    record: Record,
}

/// The part of a profile's `metadata.json` that says how it was made.
#[derive(Deserialize)]
struct Record {
    software: String,
    command_line: Option<String>,
    written_unix_seconds: u64,
    inputs: Vec<InputRecord>,
    params: Params,
    grids: Vec<(f64, Grid)>,
    kernel_second_moments: Vec<(f64, f64)>,
    frames: u64,
    contact_frames: u64,
    particles: usize,
    // Absent from folders written before widths could be added.
    #[serde(default)]
    earlier_commands: Vec<EarlierCommand>,
}

/// The widths asked for, against those a folder holds.
#[derive(Debug, Clone, PartialEq)]
pub struct WidthPlan {
    /// Asked for and held by the folder: not recomputed.
    pub present: Vec<f64>,
    /// Asked for and not in the folder: to compute.
    pub new: Vec<f64>,
    /// The parameters of the merged set: those asked, with the folder's widths followed by
    /// the new ones in the order asked.
    pub params: Params,
}

/// The software name and version a profile's metadata records.
fn this_software() -> String {
    format!("chute-cg {}", env!("CARGO_PKG_VERSION"))
}

impl ProfileFolder {
    /// The profile held in `dir`, if any: `None` for a folder that does not exist or has no
    /// `metadata.json`. A metadata file that does not say how the profile was made is an
    /// error (widths could not be added to it).
    pub fn read(dir: &Path) -> Result<Option<ProfileFolder>, CgError> {
        let path = dir.join(METADATA_JSON);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(None);
        };
        let record: Record = serde_json::from_str(&text).map_err(|e| {
            CgError::output(
                &path,
                format!("does not record how the profile in the folder was made ({e}); {HOW_TO_PROCEED}"),
            )
        })?;
        Ok(Some(ProfileFolder {
            dir: dir.to_path_buf(),
            record,
        }))
    }

    /// The widths the folder holds, in its order.
    pub fn widths(&self) -> &[f64] {
        &self.record.params.widths
    }

    /// The widths of `params` split into those the folder holds and those to compute, once
    /// everything else is known to be what the folder was made with: the software, every
    /// parameter but the widths, and the number and sizes of the inputs `paths` (their
    /// hashes are checked by [`ProfileFolder::check_input_hashes`] or
    /// [`ProfileFolder::merged_profiles`]). What differs is an error naming it.
    pub fn plan<P: AsRef<Path>>(&self, params: &Params, paths: &[P]) -> Result<WidthPlan, CgError> {
        params.validate()?;
        self.check_software()?;
        self.check_options(params)?;
        self.check_input_sizes(paths)?;
        let held = self.widths();
        let (present, new): (Vec<f64>, Vec<f64>) =
            params.widths.iter().partition(|w| held.contains(w));
        let mut merged = params.clone();
        merged.widths = held.iter().chain(&new).copied().collect();
        Ok(WidthPlan {
            present,
            new,
            params: merged,
        })
    }

    /// Refuses inputs `paths` whose contents (SHA-256 and size) are not those the folder
    /// was made from; where they lie does not matter.
    pub fn check_input_hashes<P: AsRef<Path>>(&self, paths: &[P]) -> Result<(), CgError> {
        let mut given = Vec::with_capacity(paths.len());
        for path in paths {
            let (sha256, bytes) = crate::profile::sha256_file(path.as_ref())?;
            given.push((path.as_ref().display().to_string(), sha256, bytes));
        }
        self.check_contents(&given)
    }

    /// The profiles of the merged set of `plan` (made by [`ProfileFolder::plan`] with the
    /// same `paths`): the new widths computed from `paths`, those the folder holds read
    /// back from its table, with the folder's earlier commands and its own as
    /// [`Profiles::earlier_commands`]. Refused, before anything is written, when the
    /// inputs' hashes or the frames averaged are not those the folder recorded.
    pub fn merged_profiles<P: AsRef<Path>>(
        &self,
        plan: &WidthPlan,
        quiet: bool,
        paths: &[P],
    ) -> Result<Profiles, CgError> {
        let held = self.read_widths()?;
        let mut profiles = Profiler::new(plan.params.clone())
            .quiet(quiet)
            .run_adding(paths, held)?;
        let given: Vec<(String, String, u64)> = profiles
            .inputs
            .iter()
            .map(|i| (i.path.clone(), i.sha256.clone(), i.bytes))
            .collect();
        self.check_contents(&given)?;
        self.check_counts(&profiles)?;
        profiles.earlier_commands = self.earlier_commands();
        Ok(profiles)
    }

    /// Refuses a folder written by another version of chute-cg, whose values may differ
    /// from this one's.
    fn check_software(&self) -> Result<(), CgError> {
        let (there, here) = (&self.record.software, this_software());
        if *there == here {
            return Ok(());
        }
        Err(self.refusal(format!(
            "its profile was written by {there}, this is {here}, whose values may differ"
        )))
    }

    /// Refuses parameters that differ from the folder's in anything but the widths.
    fn check_options(&self, params: &Params) -> Result<(), CgError> {
        let differing = differing_options(&self.record.params, params);
        if differing.is_empty() {
            return Ok(());
        }
        Err(self.refusal(format!(
            "its profile was made with other options: {}",
            differing.join("; ")
        )))
    }

    /// Refuses inputs whose number or sizes differ from the folder's (cheap, before the
    /// files are read).
    fn check_input_sizes<P: AsRef<Path>>(&self, paths: &[P]) -> Result<(), CgError> {
        let mut recorded: Vec<u64> = self.record.inputs.iter().map(|i| i.bytes).collect();
        for path in paths {
            let path = path.as_ref();
            let bytes = std::fs::metadata(path)
                .map_err(|e| CgError::input(path.display().to_string(), e.to_string()))?
                .len();
            if !take(&mut recorded, &bytes) {
                return Err(self.foreign_input(&path.display().to_string(), bytes));
            }
        }
        self.all_inputs_given(recorded.is_empty(), paths.len())
    }

    /// Refuses inputs `(path, sha256, bytes)` that are not, as a whole, the folder's.
    fn check_contents(&self, given: &[(String, String, u64)]) -> Result<(), CgError> {
        let mut recorded: Vec<(&str, u64)> = self
            .record
            .inputs
            .iter()
            .map(|i| (i.sha256.as_str(), i.bytes))
            .collect();
        for (path, sha256, bytes) in given {
            if !take(&mut recorded, &(sha256.as_str(), *bytes)) {
                return Err(self.foreign_input(path, *bytes));
            }
        }
        self.all_inputs_given(recorded.is_empty(), given.len())
    }

    /// Refuses a set of inputs that matched the folder's one by one but left some of the
    /// folder's unmatched (`none_left` false): fewer files than the profile was made from.
    fn all_inputs_given(&self, none_left: bool, given: usize) -> Result<(), CgError> {
        if none_left {
            return Ok(());
        }
        Err(self.refusal(format!(
            "its profile was made from {} files ({}), these are {given}",
            self.record.inputs.len(),
            self.recorded_inputs(),
        )))
    }

    /// Refuses a merged run whose frames, contact frames or particles are not the folder's:
    /// its widths would not average the same frames.
    fn check_counts(&self, profiles: &Profiles) -> Result<(), CgError> {
        let counts = [
            ("particle frames", self.record.frames, profiles.frames),
            (
                "contact frames",
                self.record.contact_frames,
                profiles.contact_frames,
            ),
            (
                "particles",
                self.record.particles as u64,
                profiles.particles as u64,
            ),
        ];
        match counts.iter().find(|(_, there, here)| there != here) {
            None => Ok(()),
            Some((what, there, here)) => Err(self.refusal(format!(
                "its profile averaged {there} {what}, these files and options give {here}"
            ))),
        }
    }

    /// The error of an input that is not one of the folder's.
    fn foreign_input(&self, path: &str, bytes: u64) -> CgError {
        self.refusal(format!(
            "{path} ({bytes} bytes) is not one of the files its profile was made from ({})",
            self.recorded_inputs()
        ))
    }

    /// The folder's inputs, for messages: path, size and the start of the SHA-256.
    fn recorded_inputs(&self) -> String {
        let inputs: Vec<String> = self
            .record
            .inputs
            .iter()
            .map(|i| {
                let sha = i.sha256.get(..12).unwrap_or(&i.sha256);
                format!("{}, {} bytes, SHA-256 {sha}…", i.path, i.bytes)
            })
            .collect();
        inputs.join("; ")
    }

    /// The error of a folder that cannot take the widths: why, and how to proceed.
    fn refusal(&self, why: String) -> CgError {
        CgError::output(
            &self.dir,
            format!("cannot add widths to this folder: {why}; {HOW_TO_PROCEED}"),
        )
    }

    /// The profiles of the widths the folder holds, read back from its table and checked
    /// against its metadata (the widths in order, a row per grid point).
    fn read_widths(&self) -> Result<Vec<WidthProfile>, CgError> {
        let path = self.dir.join(PROFILES_CSV);
        let tables = read_profiles_csv(&path)?;
        let record = &self.record;
        let table_widths: Vec<f64> = tables.iter().map(|(w, _)| *w).collect();
        if table_widths != record.params.widths {
            return Err(CgError::input(
                path.display().to_string(),
                format!(
                    "holds the widths {table_widths:?}, its {METADATA_JSON} lists {:?}; {HOW_TO_PROCEED}",
                    record.params.widths
                ),
            ));
        }
        tables
            .into_iter()
            .zip(record.grids.iter().zip(&record.kernel_second_moments))
            .map(|((width, rows), (&(_, grid), &(_, moment)))| {
                if rows.len() != grid.count {
                    return Err(CgError::input(
                        path.display().to_string(),
                        format!(
                            "w = {width} has {} rows, its grid in {METADATA_JSON} {} points; {HOW_TO_PROCEED}",
                            rows.len(),
                            grid.count
                        ),
                    ));
                }
                Ok(WidthProfile {
                    width,
                    grid,
                    kernel_second_moment: moment,
                    rows,
                })
            })
            .collect()
    }

    /// The commands whose widths the merged set keeps: the folder's earlier ones, then the
    /// one that wrote it, with the widths it computed.
    fn earlier_commands(&self) -> Vec<EarlierCommand> {
        let record = &self.record;
        let mut commands = record.earlier_commands.clone();
        let computed = record
            .params
            .widths
            .iter()
            .filter(|w| !commands.iter().any(|c| c.widths.contains(w)))
            .copied()
            .collect();
        commands.push(EarlierCommand {
            command_line: record.command_line.clone(),
            written_unix_seconds: record.written_unix_seconds,
            widths: computed,
        });
        commands
    }
}

/// Each option but the widths whose value in `here` differs from that in `there`, as
/// `--option THERE there, HERE here`. Every field of [`Params`] is named, so that a new
/// one cannot be left out of the comparison.
fn differing_options(there: &Params, here: &Params) -> Vec<String> {
    let Params {
        widths: _,
        cutoff_factor,
        t_min,
        t_max,
        all_frames,
        stride,
        grid,
        mass_model,
        kinetic,
        fixed,
        direct_pass,
        orientation_bins,
    } = here;
    let options = [
        (
            "--cutoff",
            value(&there.cutoff_factor),
            value(cutoff_factor),
        ),
        ("--t-min", value(&there.t_min), value(t_min)),
        ("--t-max", value(&there.t_max), value(t_max)),
        ("--all-frames", flag(there.all_frames), flag(*all_frames)),
        ("--stride", value(&there.stride), value(stride)),
        ("--y-min", value(&there.grid.y_min), value(&grid.y_min)),
        ("--y-max", value(&there.grid.y_max), value(&grid.y_max)),
        ("--dy", value(&there.grid.spacing), value(&grid.spacing)),
        ("--ny", value(&there.grid.count), value(&grid.count)),
        ("--mass", mass(there.mass_model), mass(*mass_model)),
        ("--kinetic", value(&there.kinetic), value(kinetic)),
        ("--fixed", value(&there.fixed), value(fixed)),
        ("--no-direct", flag(!there.direct_pass), flag(!direct_pass)),
        (
            "--orientation-bins",
            value(&there.orientation_bins),
            value(orientation_bins),
        ),
    ];
    options
        .into_iter()
        .filter(|(_, a, b)| a != b)
        .map(|(option, a, b)| format!("{option} {a} there, {b} here"))
        .collect()
}

/// An option's value as on the command line: a choice with hyphens, an unset option
/// `unset`, a number shortest round-trip (so that two values differ in their text
/// exactly when they differ).
fn value<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s.replace('_', "-"),
        Ok(serde_json::Value::Null) => "unset".to_string(),
        Ok(other) => other.to_string(),
        Err(e) => e.to_string(),
    }
}

/// A switch as `given` or `not given`.
fn flag(given: bool) -> String {
    if given { "given" } else { "not given" }.to_string()
}

/// The mass model as its options.
fn mass(model: MassModel) -> String {
    match model {
        MassModel::Point => "point".to_string(),
        MassModel::Segment { elements } => format!("segment --segments {elements}"),
    }
}

/// Removes one entry equal to `key` from `recorded` (inputs are matched as a multiset: two
/// copies of one file are two inputs); false when there is none.
fn take<K: PartialEq>(recorded: &mut Vec<K>, key: &K) -> bool {
    match recorded.iter().position(|r| r == key) {
        Some(k) => {
            recorded.swap_remove(k);
            true
        }
        None => false,
    }
}
