//! `chute-cg export`: the particle frames of a trajectory as files that OVITO and ParaView
//! open, one file per frame plus a series index, written frame by frame (memory does not
//! grow with the number of frames).
//!
//! - **xyz**: extended XYZ as OVITO reads it. The box goes in `Lattice` and `pbc`; every
//!   particle has its type (`species0`, `species1`, ... and `base` for the base spheres),
//!   position, velocity, angular velocity, `Orientation` and `Aspherical_Shape`/`Radius`.
//!   OVITO draws a spherocylinder along its *local z axis*, of radius `Aspherical Shape.X`
//!   and cylinder length `Aspherical Shape.Z`; chute's rod axis is the body x axis
//!   (q·(1, 0, 0)), so the orientation written is q ⊗ r with r the quarter turn about y that
//!   takes z to x ([`ovito_orientation`]). The quaternion order is OVITO's (x, y, z, w),
//!   the same as the file's.
//! - **vtu**: VTK XML unstructured grids, raw binary appended data, little endian, one
//!   vertex cell per particle, with point data for ParaView's glyphs, and a `.pvd`
//!   collection holding the times.
//!
//! Every format also writes `index.csv` (frame, step, time, file).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use chute_formats::{ParticleFrame, RunHeader, TimeWindow, TrajectoryReader};
use glam::{DQuat, DVec3};

use crate::accumulate::rod_axis;
use crate::error::CgError;
use crate::file_commit::{commit, discard, partial_path, write_with};

/// File format of an export (also `chute-cg export --format`: the doc lines are its help).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// Extended XYZ for OVITO (frame_NNNNNN.xyz, index.csv).
    Xyz,
    /// VTK XML unstructured grids for ParaView (frame_NNNNNN.vtu, run.pvd, index.csv).
    Vtu,
}

impl ExportFormat {
    fn extension(self) -> &'static str {
        match self {
            ExportFormat::Xyz => "xyz",
            ExportFormat::Vtu => "vtu",
        }
    }
}

/// What to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// File format.
    pub format: ExportFormat,
    /// Frames with time in this window.
    pub window: TimeWindow,
    /// Every `stride`-th frame of the window.
    pub stride: usize,
    /// Species to keep (indices into the header's species table); `None` keeps all.
    pub species: Option<Vec<u16>>,
    /// Also write the fixed base spheres, as their own particle type.
    pub base: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            format: ExportFormat::Xyz,
            window: TimeWindow::ALL,
            stride: 1,
            species: None,
            base: true,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Frames written.
    pub frames: u64,
    /// Flowing particles per frame.
    pub particles: usize,
    /// Base spheres per frame.
    pub base_spheres: usize,
    /// Time of the first and last frame written.
    pub time_range: (f64, f64),
    /// The series index: `run.pvd` for vtu, `index.csv` for xyz.
    pub index: PathBuf,
    /// The recovery warning when the file was cut short (killed run).
    pub recovered: Option<String>,
}

/// Name of the frame list written beside every export.
pub const INDEX_CSV: &str = "index.csv";
/// Name of the ParaView collection of a vtu export.
pub const PVD: &str = "run.pvd";

/// The orientation OVITO needs to draw a chute rod: q ⊗ r, r the quarter turn about y
/// (z → x), so that OVITO's local z axis lands on the rod axis q·(1, 0, 0). Returned in
/// OVITO's order (x, y, z, w).
pub fn ovito_orientation(q: [f32; 4]) -> [f64; 4] {
    let q = DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
    let z_to_x = DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2);
    (q * z_to_x).to_array()
}

/// One particle as written: flowing (index into the frame) or a base sphere.
#[derive(Debug, Clone, Copy)]
enum Item {
    Flowing(usize),
    Base(usize),
}

/// The particles an export writes, in order, with their static properties.
struct Selection {
    items: Vec<Item>,
    flowing: usize,
    /// Per item: type index (species, or the species count for the base), radius, core length.
    kind: Vec<(usize, f64, f64)>,
}

impl Selection {
    fn new(header: &RunHeader, options: &ExportOptions, source: &str) -> Result<Self, CgError> {
        if let Some(wanted) = &options.species {
            if let Some(bad) = wanted.iter().find(|&&s| s as usize >= header.species.len()) {
                return Err(CgError::parameter(
                    "--species",
                    bad,
                    format!(
                        "{source} has {} species (0 to {})",
                        header.species.len(),
                        header.species.len().saturating_sub(1)
                    ),
                ));
            }
        }
        if options.base && header.base.centres.len() != header.base.radii.len() {
            return Err(CgError::input(
                source,
                format!(
                    "the header lists {} base centres but {} base radii",
                    header.base.centres.len(),
                    header.base.radii.len()
                ),
            ));
        }
        let mut items = Vec::new();
        let mut kind = Vec::new();
        for (index, &s) in header.particle_species.iter().enumerate() {
            let species = crate::header::species_of(header, index, source)?;
            if options.species.as_ref().is_none_or(|w| w.contains(&s)) {
                items.push(Item::Flowing(index));
                kind.push((s as usize, species.radius, species.core_length));
            }
        }
        let flowing = items.len();
        if options.base {
            for (b, &r) in header.base.radii.iter().enumerate() {
                items.push(Item::Base(b));
                kind.push((header.species.len(), r as f64, 0.0));
            }
        }
        Ok(Selection {
            items,
            flowing,
            kind,
        })
    }
}

/// The per-particle values of one frame that both formats write.
struct Row {
    position: [f32; 3],
    velocity: [f32; 3],
    angular_velocity: [f32; 3],
    orientation: [f32; 4],
    id: usize,
}

fn row(item: Item, frame: &ParticleFrame, header: &RunHeader) -> Row {
    match item {
        Item::Flowing(i) => Row {
            position: frame.positions[i],
            velocity: frame.velocities[i],
            angular_velocity: frame.angular_velocities[i],
            orientation: frame.orientations[i],
            id: i,
        },
        Item::Base(b) => Row {
            position: header.base.centres[b],
            velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            id: header.particle_species.len() + b,
        },
    }
}

/// Refuses a frame whose arrays do not match the header (before indexing into them).
fn check_frame(frame: &ParticleFrame, header: &RunHeader, source: &str) -> Result<(), CgError> {
    let n = header.particle_species.len();
    let lengths = [
        frame.positions.len(),
        frame.orientations.len(),
        frame.velocities.len(),
        frame.angular_velocities.len(),
    ];
    if lengths.iter().any(|&l| l != n) {
        return Err(CgError::input(
            source,
            format!(
                "particle frame at step {} has arrays of lengths {lengths:?} (positions, orientations, velocities, angular velocities); the header has {n} particles",
                frame.step
            ),
        ));
    }
    Ok(())
}

fn type_name(kind: usize, species_count: usize) -> String {
    if kind == species_count {
        "base".to_string()
    } else {
        format!("species{kind}")
    }
}

/// One frame as extended XYZ text.
fn xyz_frame(frame: &ParticleFrame, header: &RunHeader, selection: &Selection) -> String {
    use std::fmt::Write as _;
    let [lx, ly, lz] = header.box_size;
    let pbc = header.periodic.map(|p| if p { "T" } else { "F" });
    let mut out = String::with_capacity(160 * (selection.items.len() + 2));
    let _ = writeln!(out, "{}", selection.items.len());
    let _ = writeln!(
        out,
        "Lattice=\"{lx} 0 0 0 {ly} 0 0 0 {lz}\" Origin=\"0 0 0\" pbc=\"{} {} {}\" \
         Properties=species:S:1:pos:R:3:velo:R:3:omega:R:3:Orientation:R:4:Aspherical_Shape:R:3:Radius:R:1:id:I:1 \
         Time={} Step={}",
        pbc[0], pbc[1], pbc[2], frame.time, frame.step
    );
    for (&item, &(kind, radius, core)) in selection.items.iter().zip(&selection.kind) {
        let r = row(item, frame, header);
        let q = ovito_orientation(r.orientation).map(|c| c as f32);
        let (p, v, w) = (r.position, r.velocity, r.angular_velocity);
        let (radius, core) = (radius as f32, core as f32);
        let _ = writeln!(
            out,
            "{} {} {} {} {} {} {} {} {} {} {} {} {} {} {radius} {radius} {core} {radius} {}",
            type_name(kind, header.species.len()),
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
            w[0],
            w[1],
            w[2],
            q[0],
            q[1],
            q[2],
            q[3],
            r.id
        );
    }
    out
}

/// One appended data array of a vtu file: VTK type, components, name, bytes.
struct VtkArray {
    vtk_type: &'static str,
    components: usize,
    name: &'static str,
    bytes: Vec<u8>,
}

fn array<T: le::Bytes>(
    name: &'static str,
    vtk_type: &'static str,
    components: usize,
    values: impl Iterator<Item = T>,
) -> VtkArray {
    let mut bytes = Vec::new();
    for v in values {
        v.push_le(&mut bytes);
    }
    VtkArray {
        vtk_type,
        components,
        name,
        bytes,
    }
}

/// Little-endian bytes of the scalar types the vtu files hold.
mod le {
    /// A value written little endian.
    pub trait Bytes {
        /// Appends the value's little-endian bytes.
        fn push_le(self, out: &mut Vec<u8>);
    }
    impl Bytes for f32 {
        fn push_le(self, out: &mut Vec<u8>) {
            out.extend_from_slice(&self.to_le_bytes());
        }
    }
    impl Bytes for i32 {
        fn push_le(self, out: &mut Vec<u8>) {
            out.extend_from_slice(&self.to_le_bytes());
        }
    }
    impl Bytes for i64 {
        fn push_le(self, out: &mut Vec<u8>) {
            out.extend_from_slice(&self.to_le_bytes());
        }
    }
    impl Bytes for u8 {
        fn push_le(self, out: &mut Vec<u8>) {
            out.push(self);
        }
    }
}

/// The point coordinates and point data of one frame.
fn vtu_arrays(
    frame: &ParticleFrame,
    header: &RunHeader,
    selection: &Selection,
) -> (VtkArray, Vec<VtkArray>) {
    let rows: Vec<Row> = selection
        .items
        .iter()
        .map(|&item| row(item, frame, header))
        .collect();
    let kinds = &selection.kind;
    let base_type = header.species.len();
    let points = array("Points", "Float32", 3, rows.iter().flat_map(|r| r.position));
    let director = |r: &Row, kind: usize| {
        if kind == base_type {
            DVec3::X
        } else {
            rod_axis(r.orientation)
        }
    };
    let data = vec![
        array(
            "velocity",
            "Float32",
            3,
            rows.iter().flat_map(|r| r.velocity),
        ),
        array(
            "angular_velocity",
            "Float32",
            3,
            rows.iter().flat_map(|r| r.angular_velocity),
        ),
        array(
            "director",
            "Float32",
            3,
            rows.iter()
                .zip(kinds)
                .flat_map(|(r, k)| director(r, k.0).to_array().map(|c| c as f32)),
        ),
        array(
            "orientation",
            "Float32",
            4,
            rows.iter().flat_map(|r| r.orientation),
        ),
        array("radius", "Float32", 1, kinds.iter().map(|k| k.1 as f32)),
        array(
            "core_length",
            "Float32",
            1,
            kinds.iter().map(|k| k.2 as f32),
        ),
        array(
            "length",
            "Float32",
            1,
            kinds.iter().map(|k| (k.2 + 2.0 * k.1) as f32),
        ),
        array(
            "species",
            "Int32",
            1,
            kinds
                .iter()
                .map(|k| if k.0 == base_type { -1 } else { k.0 as i32 }),
        ),
        array("id", "Int64", 1, rows.iter().map(|r| r.id as i64)),
    ];
    (points, data)
}

/// Writes one frame as a vtu file with raw appended data (a u64 byte count before each
/// array) to `out`.
fn write_vtu(
    out: &mut dyn Write,
    frame: &ParticleFrame,
    header: &RunHeader,
    selection: &Selection,
) -> std::io::Result<()> {
    let (points, point_data) = vtu_arrays(frame, header, selection);
    let n = selection.items.len();
    let cells = [
        array("connectivity", "Int64", 1, 0..n as i64),
        array("offsets", "Int64", 1, 1..=n as i64),
        // VTK_VERTEX: one point per cell, so ParaView shows the particles as points.
        array("types", "UInt8", 1, std::iter::repeat_n(1u8, n)),
    ];
    let mut offset = 0usize;
    let mut element = |a: &VtkArray| {
        let tag = format!(
            "<DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"appended\" offset=\"{offset}\"/>",
            a.vtk_type, a.name, a.components
        );
        offset += 8 + a.bytes.len();
        tag
    };
    let mut xml = String::new();
    xml.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n");
    xml.push_str(&format!(
        "<UnstructuredGrid>\n<FieldData><DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{}</DataArray></FieldData>\n<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n<PointData Scalars=\"species\" Vectors=\"velocity\">\n",
        frame.time
    ));
    for a in &point_data {
        xml.push_str(&element(a));
        xml.push('\n');
    }
    xml.push_str("</PointData>\n<Points>\n");
    xml.push_str(&element(&points));
    xml.push_str("\n</Points>\n<Cells>\n");
    for a in &cells {
        xml.push_str(&element(a));
        xml.push('\n');
    }
    xml.push_str("</Cells>\n</Piece>\n</UnstructuredGrid>\n<AppendedData encoding=\"raw\">\n_");
    out.write_all(xml.as_bytes())?;
    for a in point_data.iter().chain([&points]).chain(&cells) {
        out.write_all(&(a.bytes.len() as u64).to_le_bytes())?;
        out.write_all(&a.bytes)?;
    }
    out.write_all(b"\n</AppendedData>\n</VTKFile>\n")
}

/// The series files written as the frames go: `index.csv`, and `run.pvd` for vtu. They are
/// written under partial names (see [`partial_path`]) and get their names only when the
/// last frame is written: a killed export leaves whole frame files and no index, so that
/// it cannot pass for a complete one.
struct SeriesIndex {
    csv: BufWriter<File>,
    csv_path: PathBuf,
    pvd: Option<(BufWriter<File>, PathBuf)>,
}

impl SeriesIndex {
    fn create(dir: &Path, format: ExportFormat) -> Result<Self, CgError> {
        let open = |path: &Path| {
            File::create(partial_path(path))
                .map(BufWriter::new)
                .map_err(|e| CgError::output(path, e))
        };
        let csv_path = dir.join(INDEX_CSV);
        let mut csv = open(&csv_path)?;
        writeln!(csv, "frame,step,time,file").map_err(|e| CgError::output(&csv_path, e))?;
        let pvd = match format {
            ExportFormat::Xyz => None,
            ExportFormat::Vtu => {
                let path = dir.join(PVD);
                let mut w = open(&path)?;
                w.write_all(b"<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n")
                    .map_err(|e| CgError::output(&path, e))?;
                Some((w, path))
            }
        };
        Ok(SeriesIndex { csv, csv_path, pvd })
    }

    fn add(&mut self, frame: u64, step: u64, time: f64, file: &str) -> Result<(), CgError> {
        writeln!(self.csv, "{frame},{step},{time},{file}")
            .map_err(|e| CgError::output(&self.csv_path, e))?;
        if let Some((w, path)) = &mut self.pvd {
            writeln!(
                w,
                "<DataSet timestep=\"{time}\" group=\"\" part=\"0\" file=\"{file}\"/>"
            )
            .map_err(|e| CgError::output(&*path, e))?;
        }
        Ok(())
    }

    /// Completes the files and gives them their names; returns the index a viewer opens.
    fn finish(mut self) -> Result<PathBuf, CgError> {
        close(&mut self.csv, &self.csv_path)?;
        let opened = match &mut self.pvd {
            None => self.csv_path.clone(),
            Some((w, path)) => {
                w.write_all(b"</Collection>\n</VTKFile>\n")
                    .map_err(|e| CgError::output(&*path, e))?;
                close(w, path)?;
                path.clone()
            }
        };
        for path in self.paths() {
            commit(&partial_path(&path), &path).map_err(|e| CgError::output(&path, e))?;
        }
        Ok(opened)
    }

    /// The final names of the series files.
    fn paths(&self) -> Vec<PathBuf> {
        std::iter::once(self.csv_path.clone())
            .chain(self.pvd.as_ref().map(|(_, p)| p.clone()))
            .collect()
    }
}

impl Drop for SeriesIndex {
    /// An export that stopped early leaves no partial series file (committed ones are
    /// gone from their partial names already).
    fn drop(&mut self) {
        for path in self.paths() {
            discard(&partial_path(&path));
        }
    }
}

/// Flushes and syncs a series file written to the partial name of `path`.
fn close(w: &mut BufWriter<File>, path: &Path) -> Result<(), CgError> {
    w.flush()
        .and_then(|()| w.get_ref().sync_all())
        .map_err(|e| CgError::output(path, e))
}

/// Refuses a folder that already holds frame files: a viewer opening `frame_*` would mix
/// the frames left over from a longer export with the new ones.
fn refuse_earlier_export(dir: &Path) -> Result<(), CgError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    let earlier = entries.filter_map(Result::ok).find(|e| {
        let name = e.file_name().to_string_lossy().into_owned();
        name.starts_with("frame_") && (name.ends_with(".xyz") || name.ends_with(".vtu"))
    });
    match earlier {
        Some(e) => Err(CgError::output(
            dir,
            format!(
                "the folder already holds an export ({}); remove it or choose another -o",
                e.file_name().to_string_lossy()
            ),
        )),
        None => Ok(()),
    }
}

/// Exports the frames of `path` selected by `options` into `dir` (created if needed), one
/// file per frame (`frame_000000.xyz` or `.vtu`, numbered from 0 in the selection) and the
/// series index; a folder holding an earlier export is refused. A file cut short by a killed
/// run is exported up to its last complete chunk.
pub fn export(path: &Path, dir: &Path, options: &ExportOptions) -> Result<ExportSummary, CgError> {
    crate::params::check_times(options.window.t_min, options.window.t_max)?;
    let source = path.display().to_string();
    let reader = TrajectoryReader::open(path)?;
    let header = reader.header();
    let selection = Selection::new(header, options, &source)?;
    let mut frames = reader
        .particle_frames(options.window, options.stride)?
        .peekable();
    if frames.peek().is_none() {
        let range = reader
            .channels()
            .into_iter()
            .find(|c| c.topic == chute_formats::channels::PARTICLES)
            .filter(|c| c.message_count > 0)
            .map_or("it has no particle frames".to_string(), |c| {
                format!(
                    "its {} particle frames span t = {} .. {}",
                    c.message_count, c.first_time, c.last_time
                )
            });
        return Err(CgError::input(
            &source,
            format!(
                "no particle frame in t = {} .. {}; {range}",
                options.window.t_min, options.window.t_max
            ),
        ));
    }
    refuse_earlier_export(dir)?;
    std::fs::create_dir_all(dir).map_err(|e| CgError::output(dir, e))?;
    let mut index = SeriesIndex::create(dir, options.format)?;
    let (mut count, mut first, mut last) = (0u64, f64::NAN, f64::NAN);
    for frame in frames {
        let frame = frame?;
        check_frame(&frame, header, &source)?;
        let name = format!("frame_{count:06}.{}", options.format.extension());
        // Each frame file whole or absent: written under a partial name and renamed.
        write_with(&dir.join(&name), |out| match options.format {
            ExportFormat::Xyz => out.write_all(xyz_frame(&frame, header, &selection).as_bytes()),
            ExportFormat::Vtu => write_vtu(out, &frame, header, &selection),
        })?;
        index.add(count, frame.step, frame.time, &name)?;
        if count == 0 {
            first = frame.time;
        }
        last = frame.time;
        count += 1;
    }
    Ok(ExportSummary {
        frames: count,
        particles: selection.flowing,
        base_spheres: selection.items.len() - selection.flowing,
        time_range: (first, last),
        index: index.finish()?,
        recovered: reader.recovery().map(|r| r.warning.clone()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ovito_local_z_lands_on_the_rod_axis() {
        let turns = [
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.382_683_4, 0.923_879_5],
            [0.5, -0.5, 0.5, 0.5],
        ];
        for q in turns {
            let o = ovito_orientation(q);
            let local_z = DQuat::from_array(o) * DVec3::Z;
            let axis = rod_axis(q);
            assert!(
                (local_z - axis).length() < 1e-6,
                "{q:?}: {local_z} vs {axis}"
            );
        }
    }
}
