//! The Python reader (`chute_formats.trajectory` of formats/python, numpy + the official
//! `mcap` package, run as scripts/read_trajectory.py) reads what the Rust writer wrote: its
//! JSON digest is compared with values computed here.

mod common;

use std::path::Path;
use std::process::Command;

use chute_formats::*;
use common::*;
use serde_json::Value;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/read_trajectory.py");

/// Runs the script; a missing python3 or module fails the test with the fix.
fn digest(path: &Path) -> Value {
    let out = Command::new("python3")
        .args([SCRIPT, "--json"])
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); run `bash scripts/test`, which installs python3, numpy and mcap"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    if stderr.contains("ModuleNotFoundError") {
        panic!("python3 lacks a module the reader needs; run `bash scripts/test`, which installs numpy and mcap:\n{stderr}");
    }
    assert!(out.status.success(), "read_trajectory.py failed:\n{stderr}");
    serde_json::from_slice(&out.stdout).expect("the script prints one JSON object")
}

/// f64 sum of every component, in file order.
fn sum<const W: usize>(rows: impl IntoIterator<Item = [f32; W]>) -> f64 {
    rows.into_iter().flatten().map(f64::from).sum()
}

fn close(value: &Value, expected: f64) -> bool {
    // Both sides add the same f32 values in f64, in different orders (numpy sums pairwise):
    // the sums agree to rounding, far below any single value's size.
    let got = value.as_f64().unwrap();
    (got - expected).abs() <= 1e-9 * expected.abs().max(1.0)
}

#[test]
fn python_reader_matches_the_rust_writer() {
    let dir = tempfile::tempdir().unwrap();
    let (n, frames) = (40, 12);
    let opts = WriterOptions {
        compression: Compression::Zstd,
        chunk_size: 32 << 10,
    };
    let path = write_run(dir.path(), "run.mcap", n, frames, opts);
    let d = digest(&path);
    let h = header(n);

    let dh = &d["header"];
    assert_eq!(dh["format_major"], u64::from(FORMAT_MAJOR));
    assert_eq!(dh["format_minor"], u64::from(FORMAT_MINOR));
    assert_eq!(dh["software_version"], h.software_version.as_str());
    assert_eq!(dh["run_id"], h.run_id);
    assert_eq!(dh["part"], h.part);
    assert_eq!(dh["scene_text"], h.scene_text.as_str());
    assert_eq!(dh["units"]["time"], h.units.time.as_str());
    assert_eq!(dh["box_size"], serde_json::json!(h.box_size));
    assert_eq!(dh["periodic"], serde_json::json!(h.periodic));
    assert_eq!(dh["gravity"], serde_json::json!(h.gravity));
    assert_eq!(dh["dt"], h.dt);
    assert_eq!(dh["seed"], h.seed);
    assert_eq!(dh["mu"], h.contact_law.mu);
    assert_eq!(
        dh["species"][0]["inertia_perpendicular"],
        h.species[0].inertia_perpendicular
    );
    assert_eq!(dh["particle_count"], n);
    let species_sum: u64 = h.particle_species.iter().map(|&s| u64::from(s)).sum();
    assert_eq!(dh["particle_species_sum"], species_sum);
    assert_eq!(dh["base_count"], h.base.radii.len());
    assert!(close(
        &dh["base_radii_sum"],
        h.base.radii.iter().map(|&r| f64::from(r)).sum()
    ));
    assert_eq!(dh["wall_y"], 0.0);
    assert_eq!(dh["particle_interval"], h.particle_interval);
    assert_eq!(dh["contact_interval"], h.contact_interval);

    let written: Vec<_> = (0..frames).map(|k| particle_frame(n, k)).collect();
    assert_eq!(d["frames"], frames);
    assert_eq!(
        d["steps"],
        serde_json::json!(written.iter().map(|f| f.step).collect::<Vec<_>>())
    );
    assert_eq!(
        d["times"],
        serde_json::json!(written.iter().map(|f| f.time).collect::<Vec<_>>())
    );
    assert_eq!(d["positions_shape"], serde_json::json!([frames, n, 3]));
    assert!(close(
        &d["positions_sum"],
        sum(written.iter().flat_map(|f| f.positions.clone()))
    ));
    assert!(close(
        &d["orientations_sum"],
        sum(written.iter().flat_map(|f| f.orientations.clone()))
    ));
    assert!(close(
        &d["velocities_sum"],
        sum(written.iter().flat_map(|f| f.velocities.clone()))
    ));
    assert!(close(
        &d["angular_velocities_sum"],
        sum(written.iter().flat_map(|f| f.angular_velocities.clone()))
    ));
    assert_eq!(
        d["first_position"],
        serde_json::json!(written[0].positions[0].map(f64::from))
    );
    let last = written
        .last()
        .unwrap()
        .orientations
        .last()
        .unwrap()
        .map(f64::from);
    assert_eq!(d["last_orientation"], serde_json::json!(last));

    let contacts: Vec<_> = (0..frames)
        .step_by(2)
        .map(|k| contact_frame(3 * n, k))
        .collect();
    assert_eq!(d["contact_frames"], contacts.len());
    assert_eq!(
        d["contact_steps"],
        serde_json::json!(contacts.iter().map(|c| c.step).collect::<Vec<_>>())
    );
    assert_eq!(
        d["contact_counts"],
        serde_json::json!(contacts.iter().map(|c| c.i.len()).collect::<Vec<_>>())
    );
    let i_sum: u64 = contacts
        .iter()
        .flat_map(|c| c.i.iter())
        .map(|&i| u64::from(i))
        .sum();
    assert_eq!(d["contact_i_sum"], i_sum);
    assert_eq!(
        d["contact_j_first"],
        serde_json::json!(contacts.iter().map(|c| c.j[0]).collect::<Vec<_>>())
    );
    assert_eq!(
        contacts[0].j[0], WALL_END1,
        "the partner codes include a wall code"
    );
    assert!(close(
        &d["contact_force_sum"],
        sum(contacts.iter().flat_map(|c| c.force.clone()))
    ));
    assert!(close(
        &d["contact_point_sum"],
        sum(contacts.iter().flat_map(|c| c.point.clone()))
    ));

    assert_eq!(d["energy_count"], frames);
    assert!(close(
        &d["energy_translational_sum"],
        (0..frames).map(|k| energy(k).translational).sum()
    ));
    assert_eq!(d["energy_traction_count"], frames);
    let traction: Vec<[f64; 3]> = (0..frames)
        .map(|k| energy(k).base_traction.unwrap())
        .collect();
    for (axis, value) in d["energy_traction_sum"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        assert!(close(value, traction.iter().map(|t| t[axis]).sum()));
    }
    let end = run_end(100 * frames);
    let st = end.statistics.as_ref().unwrap();
    let ds = &d["run_end"]["statistics"];
    assert_eq!(ds["window"], serde_json::json!(st.window));
    assert_eq!(ds["steady_start"], serde_json::Value::Null);
    assert_eq!(
        ds["averaging_window"],
        serde_json::json!(st.averaging_window)
    );
    assert_eq!(ds["traction_ratio"]["value"], st.traction_ratio.value);
    assert_eq!(ds["kinetic_energy"]["error"], st.kinetic_energy.error);
    assert_eq!(ds["correlation_time"], st.correlation_time);
    assert_eq!(ds["blocks"], st.blocks);
    assert_eq!(d["run_end"]["step"], end.step);
    assert_eq!(d["run_end"]["reason"], "BlowUp");
    assert_eq!(d["run_end"]["blowup"]["particle"], 7);
    assert_eq!(d["run_end"]["regime"], "Accelerating");
    assert_eq!(d["run_end"]["wall_seconds"], end.wall_seconds);
}

#[test]
fn python_reader_prints_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_run(dir.path(), "run.mcap", 3, 4, WriterOptions::default());
    digest(&path); // fails with the set-up hint when python or a module is missing
    let out = Command::new("python3")
        .arg(SCRIPT)
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("4 particle frames") && text.contains("3 particles"),
        "{text}"
    );
    assert!(text.contains("run end: BlowUp"), "{text}");
}

#[test]
fn python_reader_reads_a_killed_run_up_to_its_unfinished_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let (full, bytes, chunks) = chunked_run(dir.path(), Compression::Zstd);
    let (start, len) = chunks[chunks.len() / 2];
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..(start + len / 2) as usize]).unwrap();

    let d = digest(&cut);
    assert_eq!(d["cut_short"], true);
    assert_eq!(d["run_end"], Value::Null);
    // Both readers recover the same frames: those of the chunks before the cut.
    let r = TrajectoryReader::open(&cut).unwrap();
    let steps: Vec<u64> = r
        .particle_frames(TimeWindow::ALL, 1)
        .unwrap()
        .map(|f| f.unwrap().step)
        .collect();
    assert!(!steps.is_empty() && steps.len() < 40);
    assert_eq!(d["steps"], serde_json::json!(steps));
    assert_eq!(digest(&full)["cut_short"], false);
}
