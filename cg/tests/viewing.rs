//! Looking at a run: the xyz export read back by OVITO's Python module (and rendered
//! headless), the vtu/pvd export read back by VTK's, the export's selections, a killed
//! file's export, the snapshot's pixels and the history table and plot.
//!
//! The Python checks need python3 with numpy, mcap, ovito and vtk; `bash scripts/test`
//! installs them (scripts/install-deps --python).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use chute_cg::export::{export, ExportFormat, ExportOptions};
use chute_cg::history::{write_history, WINDOW_SHADE};
use chute_cg::plot::PixelMap;
use chute_cg::snapshot::{snapshot, velocity_colour, SnapshotOptions, BASE_GREY};
use chute_formats::{
    EndReason, EnergySample, ParticleFrame, Regime, RegimeStatistics, RunEnd, RunHeader, Species,
    TimeWindow, TrajectoryReader, TrajectoryWriter, WriterOptions,
};
use common::*;
use serde_json::Value;

const PYTHON_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python");

/// Runs a check script; a missing python3 or module fails the test with the fix.
fn python(script: &str, args: &[&Path]) -> Value {
    let out = Command::new("python3")
        .arg(Path::new(PYTHON_DIR).join(script))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); run `bash scripts/test`, which installs python3, numpy, mcap, ovito and vtk"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    if stderr.contains("ModuleNotFoundError") {
        panic!("python3 lacks a module {script} needs; run `bash scripts/test` (scripts/install-deps --python installs numpy, mcap, ovito and vtk):\n{stderr}");
    }
    assert!(out.status.success(), "{script} failed:\n{stderr}");
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{script} printed no JSON ({e}):\n{stderr}"))
}

fn species(radius: f64, core_length: f64) -> Species {
    let volume = std::f64::consts::PI * radius * radius * core_length
        + 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
    Species {
        radius,
        core_length,
        density: 2500.0,
        mass: 2500.0 * volume,
        inertia_parallel: 1.0,
        inertia_perpendicular: 1.0,
    }
}

/// 30 rods (species 0) and 10 spheres (species 1) over 6 base spheres in a unit box.
fn mixed_header() -> RunHeader {
    let mut h = header(40, 0.05, 0.1, [1.0, 1.2, 0.8]);
    h.species = vec![species(0.05, 0.1), species(0.04, 0.0)];
    h.particle_species = (0..40).map(|i| u16::from(i >= 30)).collect();
    h.base.centres = (0..6).map(|b| [0.15 * b as f32 + 0.1, 0.04, 0.3]).collect();
    h.base.radii = vec![0.04; 6];
    h
}

/// A frame of random positions inside the box, random unit quaternions and velocities.
fn random_frame(h: &RunHeader, k: u64, rng: &mut Rng) -> ParticleFrame {
    let n = h.particle_species.len();
    let mut draw = |scale: f64| (scale * rng.uniform()) as f32;
    let positions = (0..n)
        .map(|_| [draw(1.0), 0.1 + draw(0.9), draw(0.8)])
        .collect();
    let orientations = (0..n)
        .map(|_| {
            let q = [
                draw(2.0) - 1.0,
                draw(2.0) - 1.0,
                draw(2.0) - 1.0,
                draw(2.0) - 1.0,
            ];
            let norm = q.iter().map(|c| c * c).sum::<f32>().sqrt();
            q.map(|c| c / norm)
        })
        .collect();
    let velocities = (0..n).map(|_| [draw(2.0), draw(0.2), -draw(0.1)]).collect();
    let angular_velocities = (0..n).map(|_| [draw(5.0), -draw(3.0), draw(1.0)]).collect();
    ParticleFrame {
        step: 100 * k,
        time: 0.25 * k as f64 + 1.0 / 3.0,
        positions,
        orientations,
        velocities,
        angular_velocities,
    }
}

fn energy_sample(k: u64) -> EnergySample {
    let t = 0.05 * k as f64;
    EnergySample {
        step: 10 * k,
        time: t,
        translational: 40.0 * (1.0 + 0.5 * (t / 1.3).sin()),
        rotational: 40.0 * 0.1 * (1.0 + (t / 0.7).cos()),
        mean_velocity_x: 0.3 + 0.05 * t,
        base_traction: Some([2.0 + t, -3.0, 0.01 * t]),
    }
}

/// Writes frames and energy samples; `end` adds the end record (none: a killed run's file
/// up to its last flush).
fn write_file(
    path: &Path,
    h: &RunHeader,
    frames: &[ParticleFrame],
    energy: &[EnergySample],
    end: Option<RegimeStatistics>,
    options: WriterOptions,
) {
    let mut w = TrajectoryWriter::create(path, h, options).expect("create");
    for e in energy {
        w.write_energy(e).expect("energy");
    }
    for f in frames {
        w.write_particles(f).expect("particles");
    }
    let last = frames.last().expect("frames");
    w.write_run_end(&RunEnd {
        step: last.step,
        time: last.time,
        reason: EndReason::Completed,
        regime: Regime::Steady,
        regime_detail: "synthetic steady run".into(),
        wall_seconds: 1.0,
        statistics: end,
    })
    .expect("end");
    w.finish().expect("finish");
}

/// A file of 5 random frames of [`mixed_header`].
fn mixed_file(dir: &Path) -> (PathBuf, RunHeader, Vec<ParticleFrame>) {
    let h = mixed_header();
    let mut rng = Rng::new(11);
    let frames: Vec<_> = (0..5).map(|k| random_frame(&h, k, &mut rng)).collect();
    let path = dir.join("mixed.mcap");
    write_file(&path, &h, &frames, &[], None, WriterOptions::default());
    (path, h, frames)
}

fn exported(dir: &Path, path: &Path, options: &ExportOptions) -> PathBuf {
    let out = dir.join("export");
    let summary = export(path, &out, options).expect("export");
    assert!(summary.recovered.is_none());
    out
}

#[test]
fn ovito_reads_the_exported_xyz_and_renders_a_frame_headless() {
    let dir = tempfile::tempdir().unwrap();
    let (path, h, _) = mixed_file(dir.path());
    let out = exported(dir.path(), &path, &ExportOptions::default());
    let render = dir.path().join("ovito.png");
    let d = python("ovito_check.py", &[&out, &path, &render]);

    assert_eq!(d["frames"], 5);
    assert_eq!(d["file_frames"], 5);
    assert_eq!(
        d["type_counts"],
        serde_json::json!({"species0": 30, "species1": 10, "base": 6})
    );
    let cell = &d["cell"];
    for a in 0..3 {
        assert_eq!(cell[a][a], h.box_size[a], "cell {cell}");
        assert_eq!(cell[a][3], 0.0, "cell origin {cell}");
    }
    assert_eq!(d["pbc"], serde_json::json!([true, false, true]));
    let worst = &d["worst"];
    // Positions, velocities and the base are f32 in the file, written in shortest
    // round-trip decimals: OVITO's values round back to the same f32 exactly; so do the
    // frame times (f64).
    for exact in [
        "position",
        "velocity",
        "angular_velocity",
        "base_position",
        "time",
    ] {
        assert_eq!(worst[exact], 0.0, "{exact}: {worst}");
    }
    // The OVITO quaternion is q ⊗ r computed in f64 and rounded to f32 (half an ulp,
    // 3e-8 below 1, plus the product's rounding); the axis OVITO draws, its local z turned
    // by that f32 quaternion, carries a few such roundings.
    assert!(worst["orientation"].as_f64().unwrap() <= 2e-7, "{worst}");
    assert!(worst["axis"].as_f64().unwrap() <= 1e-6, "{worst}");
    // Radius and core length are the header's f64 rounded to f32: 0.05 moves by 4e-10.
    assert!(worst["radius"].as_f64().unwrap() <= 1e-8, "{worst}");
    assert!(worst["core_length"].as_f64().unwrap() <= 1e-8, "{worst}");
    // The picture: 46 particles fill a few percent of it at least, in many shades.
    let r = &d["render"];
    assert!(r["covered_fraction"].as_f64().unwrap() > 0.01, "{r}");
    assert!(r["colours"].as_u64().unwrap() > 20, "{r}");
    assert!(render.exists());
}

#[test]
fn vtk_reads_the_exported_vtu_and_the_pvd_times() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _, frames) = mixed_file(dir.path());
    let options = ExportOptions {
        format: ExportFormat::Vtu,
        ..ExportOptions::default()
    };
    let out = exported(dir.path(), &path, &options);
    let d = python("vtk_check.py", &[&out, &path]);

    let times: Vec<f64> = frames.iter().map(|f| f.time).collect();
    assert_eq!(d["pvd_times"], serde_json::json!(times));
    assert_eq!(d["file_times"], serde_json::json!(times));
    assert_eq!(d["points"], serde_json::json!(vec![46; 5]));
    assert_eq!(
        d["species_counts"],
        serde_json::json!({"-1": 6, "0": 30, "1": 10})
    );
    assert_eq!(d["cell_types"], serde_json::json!([1]), "VTK_VERTEX cells");
    let worst = &d["worst"];
    // Binary f32 arrays: bit for bit.
    for exact in [
        "position",
        "velocity",
        "angular_velocity",
        "orientation",
        "base_position",
        "field_time",
    ] {
        assert_eq!(worst[exact], 0.0, "{exact}: {worst}");
    }
    // The director q·(1, 0, 0), computed in f64 and stored in f32.
    assert!(worst["director"].as_f64().unwrap() <= 1e-6, "{worst}");
    assert!(worst["radius"].as_f64().unwrap() <= 1e-8, "{worst}");
    assert!(worst["core_length"].as_f64().unwrap() <= 1e-8, "{worst}");
}

/// (step, file) of every row of an export's index.csv.
fn index_rows(dir: &Path) -> Vec<(u64, String)> {
    let text = std::fs::read_to_string(dir.join("index.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,step,time,file"));
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            (cells[1].parse().unwrap(), cells[3].to_string())
        })
        .collect()
}

#[test]
fn export_keeps_the_window_stride_and_species_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _, frames) = mixed_file(dir.path());
    let options = ExportOptions {
        window: TimeWindow::new(frames[1].time, frames[4].time),
        stride: 2,
        species: Some(vec![1]),
        base: false,
        ..ExportOptions::default()
    };
    let out = exported(dir.path(), &path, &options);
    let rows = index_rows(&out);
    let steps: Vec<u64> = rows.iter().map(|r| r.0).collect();
    assert_eq!(steps, [frames[1].step, frames[3].step]);
    for (k, (_, file)) in rows.iter().enumerate() {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "10", "{file}");
        assert_eq!(lines.len(), 12, "{file}");
        let frame = &frames[1 + 2 * k];
        for (line, i) in lines[2..].iter().zip(30..) {
            let cells: Vec<&str> = line.split(' ').collect();
            assert_eq!(cells[0], "species1");
            assert_eq!(cells.last().unwrap(), &i.to_string(), "identifier");
            let x: f32 = cells[1].parse().unwrap();
            assert_eq!(x, frame.positions[i][0]);
        }
    }
    let again = export(&path, &out, &ExportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(again.contains("already holds an export"), "{again}");
    let bad = ExportOptions {
        species: Some(vec![2]),
        ..ExportOptions::default()
    };
    let message = export(&path, &dir.path().join("bad"), &bad)
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("--species") && message.contains("2 species"),
        "{message}"
    );
    let empty = ExportOptions {
        window: TimeWindow::new(100.0, 200.0),
        ..ExportOptions::default()
    };
    let message = export(&path, &dir.path().join("empty"), &empty)
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("no particle frame in t = 100 .. 200")
            && message.contains("its 5 particle frames span"),
        "{message}"
    );
    assert!(
        !dir.path().join("empty").exists(),
        "nothing written for an empty window"
    );
}

#[test]
fn export_of_a_killed_file_stops_at_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let h = mixed_header();
    let mut rng = Rng::new(5);
    let frames: Vec<_> = (0..30).map(|k| random_frame(&h, k, &mut rng)).collect();
    let path = dir.path().join("killed.mcap");
    let options = WriterOptions {
        chunk_size: 8 << 10,
        ..WriterOptions::default()
    };
    write_file(&path, &h, &frames, &[], None, options);
    // Cut the file in the middle, as a killed run leaves it.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let recovered: Vec<u64> = TrajectoryReader::open(&path)
        .unwrap()
        .particle_frames(TimeWindow::ALL, 1)
        .unwrap()
        .map(|f| f.unwrap().step)
        .collect();
    assert!(!recovered.is_empty() && recovered.len() < 30);

    let out = dir.path().join("export");
    let options = ExportOptions {
        format: ExportFormat::Vtu,
        ..ExportOptions::default()
    };
    let summary = export(&path, &out, &options).expect("a killed file exports");
    assert!(summary.recovered.is_some());
    assert_eq!(summary.frames, recovered.len() as u64);
    let steps: Vec<u64> = index_rows(&out).iter().map(|r| r.0).collect();
    assert_eq!(steps, recovered);
    let pvd = std::fs::read_to_string(out.join("run.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), recovered.len());
    assert!(pvd.trim_end().ends_with("</VTKFile>"));
}

/// Quaternion `[x, y, z, w]` of a quarter turn about y taking the rod axis x to z.
const AXIS_Z: [f32; 4] = [
    0.0,
    -std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
];

#[test]
fn snapshot_draws_rods_at_their_pixels_and_wraps_the_seams() {
    let dir = tempfile::tempdir().unwrap();
    // Rods of radius 0.05 and core 0.2 (tips 0.1 + 0.05 from the centre) in a unit box.
    let mut h = header(3, 0.05, 0.2, [1.0, 1.0, 1.0]);
    h.base.centres = vec![[0.3, 0.05, 0.6]];
    h.base.radii = vec![0.05];
    let frame = ParticleFrame {
        step: 7,
        time: 0.5,
        // A: mid-box along x, the fastest. B: across the x seam, at rest. C: along z
        // across the z seam, at half speed.
        positions: vec![[0.5, 0.5, 0.5], [0.03, 0.3, 0.2], [0.7, 0.2, 0.97]],
        orientations: vec![AXIS_X, AXIS_X, AXIS_Z],
        velocities: vec![[2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        angular_velocities: vec![[0.0; 3]; 3],
    };
    let path = dir.path().join("known.mcap");
    write_file(&path, &h, &[frame], &[], None, WriterOptions::default());
    let png = dir.path().join("snap.png");
    let s = snapshot(&path, &png, &SnapshotOptions::default()).expect("snapshot");
    assert_eq!(s.velocity_range, (0.0, 2.0));
    let image = image::open(&png).expect("a PNG").to_rgb8();
    assert_eq!(image.dimensions(), s.size);
    let colour = |map: &PixelMap, x: f64, y: f64| {
        let (px, py) = map.pixel(x, y);
        image.get_pixel(px as u32, py as u32).0
    };
    let (fast, rest, half) = (
        velocity_colour(2.0, s.velocity_range),
        velocity_colour(0.0, s.velocity_range),
        velocity_colour(1.0, s.velocity_range),
    );
    let white = [255, 255, 255];
    // True shapes: one scale in x and y (to a pixel over the panel).
    for map in [&s.side, &s.top] {
        let (sx, sy) = map.scale();
        assert!((sx - sy).abs() / sx < 0.01, "{map:?}");
    }
    let side = |x, y| colour(&s.side, x, y);
    let top = |x, z: f64| colour(&s.top, x, -z);
    // A: the capsule ends 0.1 + 0.05 from the centre; sampled 0.015 (11 pixels) each side
    // of its tip and of its flank.
    assert_eq!(side(0.5, 0.5), [fast.0, fast.1, fast.2]);
    assert_eq!(side(0.635, 0.5), [fast.0, fast.1, fast.2]);
    assert_eq!(side(0.665, 0.5), white);
    assert_eq!(side(0.5, 0.535), [fast.0, fast.1, fast.2]);
    assert_eq!(side(0.5, 0.565), white);
    assert_eq!(top(0.5, 0.5), [fast.0, fast.1, fast.2]);
    // B reaches x = 0.03 − 0.15 = −0.12: its image covers x = 0.88 .. 1 at the right edge.
    assert_eq!(side(0.93, 0.3), [rest.0, rest.1, rest.2]);
    assert_eq!(side(0.895, 0.3), [rest.0, rest.1, rest.2]);
    assert_eq!(side(0.865, 0.3), white);
    assert_eq!(top(0.93, 0.2), [rest.0, rest.1, rest.2]);
    // C lies along z: a disc in the side view, a capsule reaching z = 1.12 in the top
    // view, whose image covers z = 0 .. 0.12 at the top edge.
    assert_eq!(side(0.7, 0.2), [half.0, half.1, half.2]);
    assert_eq!(side(0.7, 0.265), white);
    assert_eq!(top(0.7, 0.06), [half.0, half.1, half.2]);
    assert_eq!(top(0.7, 0.135), white);
    // The base sphere, grey, below the rods.
    let grey = [BASE_GREY.0, BASE_GREY.1, BASE_GREY.2];
    assert_eq!(side(0.3, 0.05), grey);
    assert_eq!(top(0.3, 0.6), grey);
    assert_eq!(top(0.2, 0.85), white);

    let svg = dir.path().join("snap.svg");
    snapshot(&path, &svg, &SnapshotOptions::default()).expect("svg");
    let text = std::fs::read_to_string(&svg).unwrap();
    // 4 bodies in each view, with B's and C's images: 10 capsules, then the colour bar.
    assert!(text.matches("<polygon").count() >= 10, "svg");
    let message = snapshot(
        &path,
        &dir.path().join("snap.jpg"),
        &SnapshotOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(message.contains(".png or .svg"), "{message}");
    let far = SnapshotOptions {
        time: Some(50.0),
        ..SnapshotOptions::default()
    };
    let message = snapshot(&path, &png, &far).unwrap_err().to_string();
    assert!(message.contains("span t = 0.5 .. 0.5"), "{message}");
}

#[test]
fn history_equals_the_energy_channel_and_shades_the_recorded_window() {
    let dir = tempfile::tempdir().unwrap();
    let h = mixed_header();
    let mut rng = Rng::new(3);
    let frames: Vec<_> = (0..2).map(|k| random_frame(&h, k, &mut rng)).collect();
    let energy: Vec<_> = (0..=200).map(energy_sample).collect();
    let path = dir.path().join("steady.mcap");
    let window = [4.0, 8.0];
    write_file(
        &path,
        &h,
        &frames,
        &energy,
        Some(steady_over(window)),
        WriterOptions::default(),
    );
    let out = dir.path().join("history");
    let written = write_history(&path, &out).expect("history");
    assert_eq!(
        written.skipped, None,
        "plots need a font: scripts/install-deps"
    );
    assert_eq!(written.shaded, Some(window));

    let csv = std::fs::read_to_string(out.join("history.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "t [T]");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), energy.len());
    let n = 40.0;
    for (row, e) in rows.iter().zip(&energy) {
        let value = |k: usize| row[k].parse::<f64>().unwrap();
        // Shortest round-trip decimals: the file's f64 values exactly.
        assert_eq!(value(0), e.time);
        assert_eq!(row[1], e.step.to_string());
        assert_eq!(value(2), e.translational / n);
        assert_eq!(value(3), e.rotational / n);
        assert_eq!(value(4), (e.translational + e.rotational) / n);
        assert_eq!(value(5), e.mean_velocity_x);
        let f = e.base_traction.unwrap();
        assert_eq!([value(6), value(7), value(8)], f);
        let inside = (window[0]..=window[1]).contains(&e.time);
        assert_eq!(row[9], if inside { "1" } else { "0" }, "t = {}", e.time);
    }
    let regime: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("regime.json")).unwrap()).unwrap();
    assert_eq!(regime["steady_window"], serde_json::json!(window));
    assert_eq!(regime["verdict"]["regime"], "Steady");
    assert_eq!(regime["verdict"]["estimated"], false);

    // The shade spans exactly the window: sampled 0.1 (about 9 pixels) inside and outside
    // each end, in a strip at the bottom of each panel that no curve reaches (the ranges
    // are padded by 5%).
    let image = image::open(out.join("history.png")).unwrap().to_rgb8();
    let shade = [WINDOW_SHADE.0, WINDOW_SHADE.1, WINDOW_SHADE.2];
    for map in [
        written.energy_panel.unwrap(),
        written.velocity_panel.unwrap(),
    ] {
        let y = map.y_range.0 + 0.02 * (map.y_range.1 - map.y_range.0);
        let at = |t: f64| {
            let (px, py) = map.pixel(t, y);
            image.get_pixel(px as u32, py as u32).0
        };
        for t in [window[0] + 0.1, 6.0, window[1] - 0.1] {
            assert_eq!(at(t), shade, "t = {t} inside the window");
        }
        for t in [window[0] - 0.1, 2.0, window[1] + 0.1] {
            assert_ne!(at(t), shade, "t = {t} outside the window");
        }
    }
}

#[test]
fn history_of_a_resumed_run_joins_its_parts_and_takes_the_last_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = mixed_header();
    let mut rng = Rng::new(5);
    let frames: Vec<_> = (0..2).map(|k| random_frame(&h, k, &mut rng)).collect();
    let energy: Vec<_> = (0..=200).map(energy_sample).collect();
    let first = dir.path().join("run.mcap");
    // Part 0 to t = 6 with a window of its own; part 1 resumed from a checkpoint at t = 5,
    // so it repeats the samples from there, with the run's final window.
    write_file(
        &first,
        &h,
        &frames,
        &energy[..=120],
        Some(steady_over([1.0, 3.0])),
        WriterOptions::default(),
    );
    h.part = 1;
    let second = dir.path().join("run.part1.mcap");
    let window = [6.0, 9.0];
    write_file(
        &second,
        &h,
        &frames,
        &energy[100..],
        Some(steady_over(window)),
        WriterOptions::default(),
    );
    // A file under part 2's name that belongs to another run is not read.
    let mut other = h.clone();
    other.run_id ^= 1;
    other.part = 2;
    let stranger: Vec<_> = (300..310).map(energy_sample).collect();
    write_file(
        &dir.path().join("run.part2.mcap"),
        &other,
        &frames,
        &stranger,
        None,
        WriterOptions::default(),
    );
    for given in [&first, &second] {
        let out = dir.path().join("history");
        let written = write_history(given, &out).expect("history");
        assert_eq!(written.shaded, Some(window), "from {}", given.display());
        let csv = std::fs::read_to_string(out.join("history.csv")).unwrap();
        let times: Vec<f64> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect();
        // Every sample of the run once, in order, and none of the other run's.
        let expected: Vec<f64> = energy.iter().map(|e| e.time).collect();
        assert_eq!(times, expected, "from {}", given.display());
        let regime: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("regime.json")).unwrap())
                .unwrap();
        let parts: Vec<String> = [&first, &second]
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        assert_eq!(regime["parts"], serde_json::json!(parts));
        assert_eq!(regime["steady_window"], serde_json::json!(window));
    }
}

#[test]
fn cli_exports_draws_and_writes_the_history_or_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let h = mixed_header();
    let mut rng = Rng::new(9);
    let frames: Vec<_> = (0..3).map(|k| random_frame(&h, k, &mut rng)).collect();
    let energy: Vec<_> = (0..50).map(energy_sample).collect();
    let path = dir.path().join("run.mcap");
    write_file(&path, &h, &frames, &energy, None, WriterOptions::default());
    let cg = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_chute-cg"))
            .args(args)
            .current_dir(dir.path())
            .output()
            .expect("chute-cg runs")
    };
    let ok = |args: &[&str]| {
        let out = cg(args);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{args:?}: {stderr}");
        stderr
    };
    ok(&[
        "export", "run.mcap", "--format", "vtu", "-o", "vtu", "--stride", "2",
    ]);
    assert_eq!(index_rows(&dir.path().join("vtu")).len(), 2);
    ok(&[
        "export",
        "run.mcap",
        "-o",
        "xyz",
        "--species",
        "0",
        "--no-base",
    ]);
    let first = std::fs::read_to_string(dir.path().join("xyz/frame_000000.xyz")).unwrap();
    assert_eq!(first.lines().next(), Some("30"));
    // Frames at t = 1/3, 7/12 and 5/6 (steps 0, 100, 200): 0.6 is nearest the second.
    let drew = ok(&[
        "snapshot",
        "run.mcap",
        "--t",
        "0.6",
        "--v-range",
        "-0.5,2",
        "-o",
        "s.svg",
    ]);
    assert!(drew.contains("drew step 100 "), "{drew}");
    assert!(dir.path().join("s.svg").exists());
    ok(&["history", "run.mcap", "-o", "history"]);
    let regime = std::fs::read_to_string(dir.path().join("history/regime.json")).unwrap();
    assert!(regime.contains("\"steady_window\": null"), "{regime}");

    let refused = cg(&["snapshot", "run.mcap", "--v-range", "2,1", "-o", "bad.png"]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains("--v-range") && stderr.contains("MIN < MAX"),
        "{stderr}"
    );
    let missing = cg(&["export", "absent.mcap"]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("absent.mcap"));
}
