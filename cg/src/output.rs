//! Outputs of a profile run: one tidy CSV (a row per y and w), the orientation histogram,
//! a JSON metadata file tracing every result to its inputs, and the plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::CgError;
use crate::file_commit::{write_file, write_with, StagedFolder};
use crate::profile::{ProfileRow, Profiles, WidthProfile};
use crate::tensor::{FULL_NAMES, SYMMETRIC_NAMES};

/// Name of the profile table in the output folder.
pub const PROFILES_CSV: &str = "profiles.csv";
/// Name of the orientation histogram table.
pub const ORIENTATION_CSV: &str = "orientation.csv";
/// Name of the metadata file.
pub const METADATA_JSON: &str = "metadata.json";

/// Dimension of a stress: mass per length per time squared.
const STRESS: &str = "M L^-1 T^-2";

/// One column of the profile table: name, unit (in the file's M, L, T) and meaning.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ColumnDoc {
    /// Column name (without the unit).
    pub name: String,
    /// Unit in terms of the trajectory's mass M, length L and time T.
    pub unit: String,
    /// What it is.
    pub description: String,
}

/// How a profile field is read from a row, and so how many columns it has; each with
/// where its values go in a row read back from the table ([`read_profiles_csv`]).
#[derive(Clone, Copy)]
enum Shape {
    /// One column of the width or the run, the same in all its rows (w, the counts).
    Label(fn(&Profiles, &WidthProfile) -> f64),
    /// One column of the grid point.
    Scalar(
        fn(&ProfileRow) -> Option<f64>,
        fn(&mut ProfileRow, Option<f64>),
    ),
    /// Columns `_x`, `_y`, `_z`.
    Vector(
        fn(&ProfileRow) -> Option<[f64; 3]>,
        fn(&mut ProfileRow) -> &mut Option<[f64; 3]>,
    ),
    /// Columns `_xx`, `_xy`, `_xz`, `_yy`, `_yz`, `_zz`.
    Symmetric(
        fn(&ProfileRow) -> Option<[f64; 6]>,
        fn(&mut ProfileRow) -> &mut Option<[f64; 6]>,
    ),
    /// Columns `_xx` … `_zz`, row-major.
    Full(
        fn(&ProfileRow) -> Option<[f64; 9]>,
        fn(&mut ProfileRow) -> &mut Option<[f64; 9]>,
    ),
}

/// A field of the profile table: its name (a tensor's column prefix), unit, meaning and
/// shape.
struct Field(&'static str, &'static str, &'static str, Shape);

/// The fields of [`PROFILES_CSV`] in column order: the one list the CSV header, its rows,
/// the rows read back, the metadata and the column table of `docs/cg.md` are made from.
#[rustfmt::skip]
const FIELDS: &[Field] = &[
    Field("w", "L", "kernel width (standard deviation of the Gaussian)", Shape::Label(|_, w| w.width)),
    Field("y", "L", "height above the base (grid point)", Shape::Scalar(|r| Some(r.y), |r, v| r.y = or_nan(v))),
    Field("rho", "M L^-3", "mass density ρ", Shape::Scalar(|r| Some(r.density), |r, v| r.density = or_nan(v))),
    Field("solid_fraction", "1", "solid fraction Σ V_p φ (ρ/ρ_p for one material)", Shape::Scalar(|r| Some(r.solid_fraction), |r, v| r.solid_fraction = or_nan(v))),
    Field("V", "L T^-1", "velocity ⟨P⟩/⟨ρ⟩", Shape::Vector(|r| r.velocity, |r| &mut r.velocity)),
    Field("dVdy", "T^-1", "velocity gradient ∂_y V", Shape::Vector(|r| r.velocity_gradient, |r| &mut r.velocity_gradient)),
    Field("sigma_c", STRESS, "contact stress σ^c", Shape::Full(|r| r.contact_stress, |r| &mut r.contact_stress)),
    Field("ifd", "M L^-2 T^-2", "interaction force density of the base (force on the flowing particles)", Shape::Vector(|r| r.base_force_density, |r| &mut r.base_force_density)),
    Field("sigma_k", STRESS, "kinetic stress σ^k (Eq. 1)", Shape::Symmetric(|r| r.kinetic_stress, |r| &mut r.kinetic_stress)),
    Field("sigma", STRESS, "total stress σ^c + σ^k", Shape::Full(|r| r.total_stress, |r| &mut r.total_stress)),
    Field("D", "L^2", "spread D: D_y from Eq. 3, D_x = D_z = w² by convention", Shape::Vector(|r| r.spread, |r| &mut r.spread)),
    Field("T_gamma", STRESS, "Artoni–Richard correction T^γ = ρ D_y ∂_yV ⊗ ∂_yV (Eq. 2)", Shape::Symmetric(|r| r.gradient_stress, |r| &mut r.gradient_stress)),
    Field("T_k", STRESS, "scale-free kinetic stress T^k = σ^k − T^γ (Eq. 4)", Shape::Symmetric(|r| r.scale_free_kinetic_stress, |r| &mut r.scale_free_kinetic_stress)),
    Field("T_k_direct", STRESS, "T^k from fluctuations about V(y_i) at the particle centres (V of the time average, interpolated)", Shape::Symmetric(|r| r.direct_kinetic_stress, |r| &mut r.direct_kinetic_stress)),
    Field("Q", "1", "orientation order tensor ⟨(3u⊗u − I)/2⟩ (mass-weighted)", Shape::Symmetric(|r| r.order_tensor, |r| &mut r.order_tensor)),
    Field("S", "1", "nematic order, the largest eigenvalue of Q", Shape::Scalar(|r| r.nematic_order, |r, v| r.nematic_order = v)),
    Field("director_angle", "deg", "angle of the director's x–y projection to the flow direction x, in (−90, 90]", Shape::Scalar(|r| r.director_angle_deg, |r, v| r.director_angle_deg = v)),
    Field("frames", "1", "particle frames averaged", Shape::Label(|p, _| p.frames as f64)),
    Field("contact_frames", "1", "contact frames averaged (σ^c, ifd)", Shape::Label(|p, _| p.contact_frames as f64)),
    Field("particles", "1", "flowing particles per frame", Shape::Label(|p, _| p.particles as f64)),
];

/// A value that is always written (y, ρ, the solid fraction) read back: NaN if missing.
fn or_nan(value: Option<f64>) -> f64 {
    value.unwrap_or(f64::NAN)
}

/// Reads one column's value from a row.
type Getter = Box<dyn Fn(&Profiles, &WidthProfile, &ProfileRow) -> Option<f64>>;

/// One column of the profile table with its reader.
struct Column {
    doc: ColumnDoc,
    get: Getter,
}

impl Field {
    /// The column of component `component` (`None` for a scalar) read by `get`.
    fn column(&self, component: Option<&str>, get: Getter) -> Column {
        let Field(name, unit, what, _) = *self;
        let (name, description) = match component {
            Some(c) => (format!("{name}_{c}"), format!("{what}, {c} component")),
            None => (name.to_string(), what.to_string()),
        };
        Column {
            doc: ColumnDoc {
                name,
                unit: unit.to_string(),
                description,
            },
            get,
        }
    }

    /// The field's columns, one per component.
    fn columns(&self) -> Vec<Column> {
        match self.3 {
            Shape::Label(get) => vec![self.column(None, Box::new(move |p, w, _| Some(get(p, w))))],
            Shape::Scalar(get, _) => vec![self.column(None, Box::new(move |_, _, r| get(r)))],
            Shape::Vector(get, _) => {
                self.components(&["x", "y", "z"], move |r, n| get(r).map(|v| v[n]))
            }
            Shape::Symmetric(get, _) => {
                self.components(&SYMMETRIC_NAMES, move |r, n| get(r).map(|t| t[n]))
            }
            Shape::Full(get, _) => self.components(&FULL_NAMES, move |r, n| get(r).map(|t| t[n])),
        }
    }

    /// Columns of the components `names` of a tensor field, component n read by `get(row, n)`.
    fn components(
        &self,
        names: &[&str],
        get: impl Fn(&ProfileRow, usize) -> Option<f64> + Copy + 'static,
    ) -> Vec<Column> {
        names
            .iter()
            .enumerate()
            .map(|(n, c)| self.column(Some(c), Box::new(move |_, _, r| get(r, n))))
            .collect()
    }

    /// Puts the field's values from `cells` (its columns' cells, in order) into `row`; a
    /// label is not the row's and is left out.
    fn read_into(&self, cells: &[Option<f64>], row: &mut ProfileRow) {
        match self.3 {
            Shape::Label(_) => {}
            Shape::Scalar(_, set) => set(row, cells[0]),
            Shape::Vector(_, place) => *place(row) = read_components(cells),
            Shape::Symmetric(_, place) => *place(row) = read_components(cells),
            Shape::Full(_, place) => *place(row) = read_components(cells),
        }
    }

    /// The number of columns of the field.
    fn width(&self) -> usize {
        match self.3 {
            Shape::Label(_) | Shape::Scalar(..) => 1,
            Shape::Vector(..) => 3,
            Shape::Symmetric(..) => SYMMETRIC_NAMES.len(),
            Shape::Full(..) => FULL_NAMES.len(),
        }
    }
}

/// A tensor read back from its components' cells: missing if every cell is empty; a cell
/// that alone is empty was a non-finite value, written empty, so it reads as NaN and is
/// written empty again.
fn read_components<const N: usize>(cells: &[Option<f64>]) -> Option<[f64; N]> {
    if cells.iter().all(Option::is_none) {
        return None;
    }
    Some(std::array::from_fn(|n| or_nan(cells[n])))
}

/// Every column of the profile table, in order.
fn columns() -> Vec<Column> {
    FIELDS.iter().flat_map(Field::columns).collect()
}

/// Documentation of every column of [`PROFILES_CSV`], in order.
pub fn column_docs() -> Vec<ColumnDoc> {
    columns().into_iter().map(|c| c.doc).collect()
}

/// A value for the CSV: shortest round-trip scientific notation; missing is empty.
fn cell(value: Option<f64>, out: &mut String) {
    if let Some(v) = value.filter(|v| v.is_finite()) {
        let _ = write!(out, "{v:e}");
    }
}

/// Writes the profile table as CSV to `out`: header `name [unit]`, a row per (w, y), each
/// row written as it is formatted (the table is never held whole: 1,000 widths made an
/// 836 MB string).
pub fn write_profiles_csv(
    profiles: &Profiles,
    out: &mut dyn std::io::Write,
) -> std::io::Result<()> {
    let columns = columns();
    writeln!(out, "{}", header_line(&columns))?;
    let mut line = String::new();
    for width in &profiles.widths {
        for row in &width.rows {
            line.clear();
            for (n, c) in columns.iter().enumerate() {
                if n > 0 {
                    line.push(',');
                }
                cell((c.get)(profiles, width, row), &mut line);
            }
            line.push('\n');
            out.write_all(line.as_bytes())?;
        }
    }
    Ok(())
}

/// The header of the profile table, `name [unit]` of each of `columns`.
fn header_line(columns: &[Column]) -> String {
    let names: Vec<String> = columns
        .iter()
        .map(|c| format!("{} [{}]", c.doc.name, c.doc.unit))
        .collect();
    names.join(",")
}

/// The rows of each width of a [`PROFILES_CSV`] written by [`write_profiles_csv`], read
/// back (its numbers are shortest round-trip, so each is the value written), one list per
/// width in the table's order, as `(w, rows)`. Writing them again gives the same table.
/// A table with other columns than this version writes (another version's), or a cell
/// that is not a number, is an error naming the file, and the line.
pub fn read_profiles_csv(path: &Path) -> Result<Vec<(f64, Vec<ProfileRow>)>, CgError> {
    use std::io::BufRead;
    let unreadable = |e: std::io::Error| CgError::input(path.display().to_string(), e.to_string());
    let file = std::fs::File::open(path).map_err(unreadable)?;
    let mut lines = std::io::BufReader::new(file).lines();
    let columns = columns();
    let header = lines.next().transpose().map_err(unreadable)?;
    if header.as_deref() != Some(header_line(&columns).as_str()) {
        return Err(CgError::input(
            path.display().to_string(),
            "its columns are not those this chute-cg writes (another version's table)",
        ));
    }
    let mut widths: Vec<(f64, Vec<ProfileRow>)> = Vec::new();
    for (n, line) in lines.enumerate() {
        let line = line.map_err(unreadable)?;
        let cells = read_cells(&line, columns.len()).map_err(|e| {
            CgError::input(path.display().to_string(), format!("line {}: {e}", n + 2))
        })?;
        // The first column is w (FIELDS[0]): it groups the rows.
        let w = cells[0].unwrap_or(f64::NAN);
        let row = read_row(&cells);
        match widths.last_mut() {
            Some((last, rows)) if *last == w => rows.push(row),
            _ => widths.push((w, vec![row])),
        }
    }
    Ok(widths)
}

/// The cells of a table line, `count` of them: empty is missing, anything else a number.
fn read_cells(line: &str, count: usize) -> Result<Vec<Option<f64>>, String> {
    let cells: Vec<&str> = line.split(',').collect();
    if cells.len() != count {
        return Err(format!("{} cells, the header has {count}", cells.len()));
    }
    cells
        .iter()
        .enumerate()
        .map(|(k, text)| match *text {
            "" => Ok(None),
            text => text
                .parse()
                .map(Some)
                .map_err(|_| format!("column {}: `{text}` is not a number", k + 1)),
        })
        .collect()
}

/// The row of a table line's `cells`, field by field in the order of [`FIELDS`].
fn read_row(cells: &[Option<f64>]) -> ProfileRow {
    let mut row = ProfileRow::default();
    let mut at = 0;
    for field in FIELDS {
        field.read_into(&cells[at..at + field.width()], &mut row);
        at += field.width();
    }
    row
}

/// The orientation histogram as CSV text.
pub fn orientation_csv(profiles: &Profiles) -> String {
    let h = &profiles.orientation;
    let mut out = String::from("angle_low [deg],angle_high [deg],probability_density [deg^-1]\n");
    for (start, density) in h.bin_start_deg.iter().zip(&h.density_per_deg) {
        out.push_str(&format!("{start:e},{:e},", start + h.bin_width_deg));
        cell(Some(*density), &mut out);
        out.push('\n');
    }
    out
}

/// Everything needed to trace the outputs to their trajectories.
#[derive(Debug, Clone, Serialize)]
pub struct Metadata<'a> {
    /// Program and version that wrote the outputs.
    pub software: String,
    /// Command line, when run from the CLI.
    pub command_line: Option<String>,
    /// Seconds since the Unix epoch when the outputs were written.
    pub written_unix_seconds: u64,
    /// Input files with their SHA-256 hashes.
    pub inputs: &'a [crate::profile::InputRecord],
    /// Parameters, defaults resolved.
    pub params: &'a crate::params::Params,
    /// The y grid of each width: (w, grid).
    pub grids: Vec<(f64, crate::params::Grid)>,
    /// M, L, T: the trajectory's units of mass, length and time.
    pub units: UnitsDoc<'a>,
    /// Box x–z area A.
    pub area: f64,
    /// Chute inclination θ in degrees.
    pub inclination_deg: f64,
    /// Gravity vector.
    pub gravity: [f64; 3],
    /// Particle frames averaged.
    pub frames: u64,
    /// Contact frames averaged.
    pub contact_frames: u64,
    /// Particles per frame.
    pub particles: usize,
    /// Independent runs averaged as an ensemble.
    pub runs: usize,
    /// Kernel second moment of each width (D_y of point particles in a uniform region).
    pub kernel_second_moments: Vec<(f64, f64)>,
    /// Warnings and what was skipped.
    pub notes: &'a [String],
    /// The earlier commands into this folder whose widths it kept when widths were added
    /// (oldest first; empty when every width was computed by this command).
    pub earlier_commands: &'a [crate::profile::EarlierCommand],
    /// Files written.
    pub outputs: Vec<String>,
    /// Columns of the profile table.
    pub columns: Vec<ColumnDoc>,
}

/// The unit symbols M, L, T of the column headers, as named in the trajectory.
#[derive(Debug, Clone, Serialize)]
pub struct UnitsDoc<'a> {
    /// Mass unit.
    #[serde(rename = "M")]
    pub mass: &'a str,
    /// Length unit.
    #[serde(rename = "L")]
    pub length: &'a str,
    /// Time unit.
    #[serde(rename = "T")]
    pub time: &'a str,
}

/// What [`write_all`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// Paths written.
    pub files: Vec<PathBuf>,
    /// Outputs that could not be made (plots without a usable font), one line each; they
    /// are also recorded in the metadata.
    pub skipped: Vec<String>,
}

/// Writes the CSV tables, the plots and the metadata into `dir` as a set (see
/// [`write_all_with`]). A plot that cannot be drawn (no usable font) is reported in
/// [`Written::skipped`] and the metadata instead of failing the run.
pub fn write_all(profiles: &Profiles, dir: &Path) -> Result<Written, CgError> {
    write_all_with(profiles, dir, None, true)
}

/// [`write_all`] with the command line to record and a switch for the plots. The outputs
/// are a set that replaces `dir` as a whole: written into a staging folder beside it that
/// takes its place once complete, so that no file of an earlier profile there survives
/// (a stress-ratio plot of a run with contacts beside the tables of one without) and a
/// kill leaves the earlier set or the new one, never a mix. `dir` must be new, empty or
/// hold a profile's outputs only ([`check_output_folder`]).
pub fn write_all_with(
    profiles: &Profiles,
    dir: &Path,
    command_line: Option<String>,
    plots: bool,
) -> Result<Written, CgError> {
    check_output_folder(dir)?;
    let staged = StagedFolder::new(dir)?;
    let mut written = Vec::new();
    let csv = staged.path().join(PROFILES_CSV);
    write_with(&csv, |out| write_profiles_csv(profiles, out))?;
    written.push(csv);
    let orientation = staged.path().join(ORIENTATION_CSV);
    write_file(&orientation, &orientation_csv(profiles))?;
    written.push(orientation);
    let mut skipped = Vec::new();
    if plots {
        match crate::plot::write_plots(profiles, staged.path()) {
            Ok(files) => written.extend(files),
            Err(message) => skipped.push(format!("plots skipped: {message}")),
        }
    }
    let mut notes = profiles.notes.clone();
    notes.extend(skipped.iter().cloned());
    let metadata_path = staged.path().join(METADATA_JSON);
    written.push(metadata_path.clone());
    let names: Vec<String> = written
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let json = serde_json::to_string_pretty(&metadata(profiles, command_line, &notes, &names))
        .map_err(|e| CgError::output(dir.join(METADATA_JSON), e))?;
    write_file(&metadata_path, &json)?;
    staged.commit()?;
    Ok(Written {
        files: names.iter().map(|n| dir.join(n)).collect(),
        skipped,
    })
}

/// The metadata of `profiles` whose outputs are the files `outputs`.
fn metadata<'a>(
    profiles: &'a Profiles,
    command_line: Option<String>,
    notes: &'a [String],
    outputs: &[String],
) -> Metadata<'a> {
    Metadata {
        software: format!("chute-cg {}", env!("CARGO_PKG_VERSION")),
        command_line,
        written_unix_seconds: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        inputs: &profiles.inputs,
        params: &profiles.params,
        grids: profiles.widths.iter().map(|w| (w.width, w.grid)).collect(),
        units: UnitsDoc {
            mass: &profiles.units[2],
            length: &profiles.units[0],
            time: &profiles.units[1],
        },
        area: profiles.area,
        inclination_deg: profiles.inclination_deg,
        gravity: profiles.gravity,
        frames: profiles.frames,
        contact_frames: profiles.contact_frames,
        particles: profiles.particles,
        runs: profiles.runs,
        kernel_second_moments: profiles
            .widths
            .iter()
            .map(|w| (w.width, w.kernel_second_moment))
            .collect(),
        notes,
        earlier_commands: &profiles.earlier_commands,
        outputs: outputs.to_vec(),
        columns: column_docs(),
    }
}

/// Refuses an output folder that a profile may not replace as a whole: one holding files
/// that are not the outputs its `metadata.json` lists (a folder of other files, or of a
/// profile plus files put beside it), which would be lost with the earlier set. New and
/// empty folders, and folders of one profile's outputs, are accepted. Checked before the
/// frames are read, so that a refusal comes at once.
pub fn check_output_folder(dir: &Path) -> Result<(), CgError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return match std::fs::symlink_metadata(dir) {
            Ok(_) => Err(CgError::output(
                dir,
                "exists and is not a readable folder: give a folder for the outputs",
            )),
            Err(_) => Ok(()),
        };
    };
    let listed = listed_outputs(dir);
    let foreign = entries.filter_map(Result::ok).find(|e| {
        let name = e.file_name().to_string_lossy().into_owned();
        !name.starts_with(".partial-") && !listed.contains(&name)
    });
    match foreign {
        None => Ok(()),
        Some(e) => Err(CgError::output(
            dir,
            format!(
                "holds {}, which is not an output of a chute-cg profile listed in its {METADATA_JSON}; a profile replaces its output folder as a whole: remove it or give another -o",
                e.file_name().to_string_lossy()
            ),
        )),
    }
}

/// The files the `metadata.json` of a profile in `dir` lists as its outputs (none when
/// there is no such metadata).
fn listed_outputs(dir: &Path) -> Vec<String> {
    #[derive(serde::Deserialize)]
    struct Listed {
        software: String,
        outputs: Vec<String>,
    }
    std::fs::read_to_string(dir.join(METADATA_JSON))
        .ok()
        .and_then(|text| serde_json::from_str::<Listed>(&text).ok())
        .filter(|m| m.software.starts_with("chute-cg "))
        .map_or_else(Vec::new, |m| m.outputs)
}

/// The column table of `docs/cg.md` (Markdown), generated from the same list the CSV uses.
pub fn column_table_markdown() -> String {
    let mut out = String::from("| column | unit | meaning |\n|---|---|---|\n");
    for doc in column_docs() {
        out.push_str(&format!(
            "| `{}` | {} | {} |\n",
            doc.name, doc.unit, doc.description
        ));
    }
    out
}
