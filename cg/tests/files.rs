//! Trajectory files in, profiles and outputs out: parts, ensembles, damaged and wrong input,
//! the CLI, and the docs' column table.

mod common;

use std::path::Path;

use chute_cg::{output, FramePair, GridSpec, Params, Profiler, Profiles};
use chute_formats::testing::{assert_success, SmallDisk};
use chute_formats::{EnergySample, Regime, RunHeader, TrajectoryReader, WriterOptions};
use common::outputs::*;
use common::*;

fn params() -> Params {
    Params {
        widths: vec![0.02, 0.05],
        grid: GridSpec {
            y_min: Some(0.0),
            y_max: Some(1.0),
            spacing: Some(0.01),
            count: None,
        },
        ..Params::default()
    }
}

fn profiler() -> Profiler {
    Profiler::new(params()).quiet(true)
}

/// Every field of two profile sets agrees to rounding (summation order differs with threads).
fn assert_same_profiles(a: &Profiles, b: &Profiles) {
    assert_eq!(a.frames, b.frames);
    assert_eq!(a.contact_frames, b.contact_frames);
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1e-6);
    for (wa, wb) in a.widths.iter().zip(&b.widths) {
        for (ra, rb) in wa.rows.iter().zip(&wb.rows) {
            assert!(close(ra.density, rb.density), "y {}", ra.y);
            let fields = [
                (
                    ra.kinetic_stress.map(|s| s.to_vec()),
                    rb.kinetic_stress.map(|s| s.to_vec()),
                ),
                (
                    ra.contact_stress.map(|s| s.to_vec()),
                    rb.contact_stress.map(|s| s.to_vec()),
                ),
                (
                    ra.velocity.map(|s| s.to_vec()),
                    rb.velocity.map(|s| s.to_vec()),
                ),
                (
                    ra.direct_kinetic_stress.map(|s| s.to_vec()),
                    rb.direct_kinetic_stress.map(|s| s.to_vec()),
                ),
            ];
            for (x, y) in fields {
                assert_eq!(x.is_some(), y.is_some(), "y {}", ra.y);
                for (p, q) in x.unwrap_or_default().iter().zip(y.unwrap_or_default()) {
                    assert!(close(*p, q), "y {}: {p} vs {q}", ra.y);
                }
            }
        }
    }
}

#[test]
fn file_gives_the_same_profiles_as_its_frames_and_writes_traceable_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let frames = synthetic_frames(12, 1);
    write_run(&path, &run_header(7, 0), &frames, true);
    let from_file = profiler().run(&[&path]).unwrap();
    let from_memory = profiler().run_frames(&run_header(7, 0), &frames).unwrap();
    assert_same_profiles(&from_file, &from_memory);
    assert_eq!(from_file.frames, 12);
    assert_eq!(from_file.contact_frames, 12);

    let out = dir.path().join("out");
    let written = output::write_all(&from_file, &out).unwrap();
    // Plots need a system font (plotters' ttf backend); without one they are skipped with
    // a note and the tables are still written.
    let fonts_available = written.skipped.is_empty();
    if !fonts_available {
        assert!(
            written.skipped[0].starts_with("plots skipped: "),
            "{:?}",
            written.skipped
        );
    }
    let csv = std::fs::read_to_string(out.join(output::PROFILES_CSV)).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "w [L]");
    assert!(header.contains(&"sigma_k_xx [M L^-1 T^-2]"));
    assert!(header.contains(&"T_k_direct_zz [M L^-1 T^-2]"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(
        rows.len(),
        from_file.widths.iter().map(|w| w.grid.count).sum::<usize>()
    );
    for row in &rows {
        assert_eq!(row.split(',').count(), header.len());
        let lower = row.to_ascii_lowercase();
        assert!(!lower.contains("nan") && !lower.contains("inf"), "{row}");
    }
    // Rows at y = 0 are below the slab: velocity cells are empty, density is 0.
    let v_column = header.iter().position(|h| *h == "V_x [L T^-1]").unwrap();
    assert_eq!(rows[0].split(',').nth(v_column), Some(""));
    let metadata: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(output::METADATA_JSON)).unwrap())
            .unwrap();
    let expected_hash = {
        use sha2::Digest;
        let digest = sha2::Sha256::digest(std::fs::read(&path).unwrap());
        digest
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    };
    assert_eq!(metadata["inputs"][0]["sha256"], expected_hash.as_str());
    assert_eq!(metadata["params"]["widths"][1], 0.05);
    assert!(metadata["software"]
        .as_str()
        .unwrap()
        .starts_with("chute-cg "));
    let plots = if fonts_available {
        [
            "fig2_sigma_k_xx",
            "fig3_sigma_k_zz",
            "density",
            "velocity",
            "stress_ratio",
            "orientation",
        ]
        .as_slice()
    } else {
        [].as_slice()
    };
    for stem in plots {
        for ext in ["png", "svg"] {
            let file = out.join(format!("{stem}.{ext}"));
            assert!(
                std::fs::metadata(&file)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{}",
                file.display()
            );
        }
    }
}

/// Run 1 of `frames` written whole and as two parts: part 0 up to frame `last`, part 1
/// resumed at frame `resumed` (≤ `last`, so it repeats the frames from there); the paths
/// whole, part 0, part 1.
fn run_in_parts(
    dir: &Path,
    frames: &[FramePair],
    last: usize,
    resumed: usize,
) -> [std::path::PathBuf; 3] {
    let paths = ["whole.mcap", "part0.mcap", "part1.mcap"].map(|name| dir.join(name));
    write_run(&paths[0], &run_header(1, 0), frames, true);
    write_run(&paths[1], &run_header(1, 0), &frames[..=last], true);
    write_run(&paths[2], &run_header(1, 1), &frames[resumed..], true);
    paths
}

#[test]
fn parts_of_one_run_concatenate_and_runs_average_as_an_ensemble() {
    let dir = tempfile::tempdir().unwrap();
    let frames = synthetic_frames(10, 2);
    // Part 1 resumes at frame 5 and repeats it: the repeat must be dropped.
    let [whole, part0, part1] = run_in_parts(dir.path(), &frames, 5, 5);
    let single = profiler().run(&[&whole]).unwrap();
    let parts = profiler().run(&[&part1, &part0]).unwrap();
    assert_same_profiles(&single, &parts);
    assert_eq!(parts.runs, 1);
    // A missing part is refused.
    let err = profiler().run(&[&part1]).unwrap_err().to_string();
    assert!(
        err.contains("part 0") && err.contains("part1.mcap"),
        "{err}"
    );

    // Two runs of the same scene: frames pool into one average.
    let other_frames = synthetic_frames(10, 3);
    let other = dir.path().join("other.mcap");
    write_run(&other, &run_header(2, 0), &other_frames, true);
    let ensemble = profiler().run(&[&whole, &other]).unwrap();
    assert_eq!(ensemble.runs, 2);
    assert_eq!(ensemble.frames, 20);
    let mut pooled = frames.clone();
    pooled.extend(other_frames);
    let reference = profiler().run_frames(&run_header(1, 0), &pooled).unwrap();
    assert_same_profiles(&ensemble, &reference);
}

#[test]
fn every_nth_frame_of_a_run_in_parts_is_every_nth_of_the_run_not_killed() {
    let dir = tempfile::tempdir().unwrap();
    let frames = synthetic_frames(10, 2);
    // Killed after frame 7 and resumed from its checkpoint at frame 5: part 1 repeats 5–7.
    let [whole, part0, part1] = run_in_parts(dir.path(), &frames, 7, 5);
    // A second run whose pattern starts again at its own first frame.
    let other = dir.path().join("other.mcap");
    write_run(&other, &run_header(2, 0), &synthetic_frames(10, 3), true);
    for stride in [2, 3, 4] {
        let profile = |paths: &[&std::path::PathBuf]| {
            Profiler::new(Params { stride, ..params() })
                .quiet(true)
                .run(paths)
                .unwrap()
        };
        let single = profile(&[&whole]);
        assert_eq!(single.frames, 10usize.div_ceil(stride) as u64);
        // Part 1 would restart the pattern at frame 8 (stride 3: 0, 3, 6, 8 for 0, 3, 6, 9).
        assert_same_profiles(&single, &profile(&[&part0, &part1]));
        assert_same_profiles(
            &profile(&[&whole, &other]),
            &profile(&[&part0, &part1, &other]),
        );
    }
}

#[test]
fn recovered_file_is_processed_with_a_warning_about_lost_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let frames = synthetic_frames(20, 4);
    let options = WriterOptions {
        chunk_size: 20_000,
        ..WriterOptions::default()
    };
    write_run_ending(&path, &run_header(3, 0), &frames, true, options, None);
    // Cut the file in the middle of a chunk, as a killed run leaves it.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let p = profiler().run(&[&path]).unwrap();
    assert!(p.frames > 0 && p.frames < 20, "{} frames", p.frames);
    let note = p
        .notes
        .iter()
        .find(|n| n.contains("recovered"))
        .expect("recovery note");
    // The kept frames are counted exactly; the lost ones are not guessed from bytes.
    assert!(
        note.contains(&format!("{} particle frames kept", p.frames))
            && note.contains("killed.mcap")
            && !note.contains("about"),
        "{note}"
    );
    assert!(p.inputs[0].recovered);
}

#[test]
fn file_without_contacts_skips_contact_fields() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nocontacts.mcap");
    write_run(&path, &run_header(4, 0), &synthetic_frames(4, 5), false);
    let p = profiler().run(&[&path]).unwrap();
    assert!(
        p.notes.iter().any(|n| n.contains("/contacts missing")),
        "{:?}",
        p.notes
    );
    assert!(p
        .widths
        .iter()
        .all(|w| w.rows.iter().all(|r| r.contact_stress.is_none())));
    assert!(p.widths[0]
        .rows
        .iter()
        .any(|r| r.kinetic_stress.is_some_and(|s| s[0] > 0.0)));
}

#[test]
fn bad_input_errors_name_the_file_and_the_time_range() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 5, 4, 6);
    let err = Profiler::new(Params {
        t_min: Some(10.0),
        t_max: Some(20.0),
        ..params()
    })
    .quiet(true)
    .run(&[&path])
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("run.mcap") && err.contains("from t = 0 to 1.5"),
        "{err}"
    );

    let missing = dir.path().join("missing.mcap");
    let err = profiler().run(&[&missing]).unwrap_err().to_string();
    assert!(err.contains("missing.mcap"), "{err}");

    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "not a trajectory").unwrap();
    let err = profiler().run(&[&text]).unwrap_err().to_string();
    assert!(
        err.contains("notes.txt") && err.contains("not an MCAP file"),
        "{err}"
    );

    let err = Profiler::new(Params {
        widths: vec![-1.0],
        ..params()
    })
    .run(&[&path])
    .unwrap_err()
    .to_string();
    assert!(err.contains("w = -1"), "{err}");
}

#[test]
fn the_recorded_steady_window_is_used_unless_overridden() {
    // Frames at t = 0, 0.5, …, 3.5; the run recorded the steady window 1.0..2.5 (4 frames).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let frames = synthetic_frames(8, 3);
    let stats = Some(steady_over([1.0, 2.5]));
    write_run_ending(
        &path,
        &run_header(9, 0),
        &frames,
        true,
        WriterOptions::default(),
        stats,
    );
    let steady = profiler().run(&[&path]).unwrap();
    assert_eq!(steady.frames, 4);
    assert_eq!(steady.inputs[0].steady_window, Some((1.0, 2.5)));
    // The same as giving that window by hand.
    let by_hand = Profiler::new(Params {
        t_min: Some(1.0),
        t_max: Some(2.5),
        ..params()
    })
    .quiet(true)
    .run(&[&path])
    .unwrap();
    assert_same_profiles(&steady, &by_hand);
    assert_eq!(by_hand.inputs[0].steady_window, None);
    let all = Profiler::new(Params {
        all_frames: true,
        ..params()
    })
    .quiet(true)
    .run(&[&path])
    .unwrap();
    assert_eq!(all.frames, 8);
    // A run with no steady window is averaged over every frame, with a note.
    let plain = dir.path().join("plain.mcap");
    write_run(&plain, &run_header(10, 0), &frames, true);
    let p = profiler().run(&[&plain]).unwrap();
    assert_eq!(p.frames, 8);
    assert!(
        p.notes.iter().any(|n| n.contains("no steady window")),
        "{:?}",
        p.notes
    );
}

#[test]
fn mass_outside_the_grid_is_reported() {
    // The synthetic slab spans y = 0.2..0.8; a grid up to 0.5 leaves about half outside.
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 11, 2, 4);
    let mut p = params();
    p.grid.y_max = Some(0.5);
    let out = Profiler::new(p).quiet(true).run(&[&path]).unwrap();
    let note = out.notes.iter().find(|n| n.contains("outside the grid"));
    assert!(note.is_some(), "{:?}", out.notes);
    // Inside the default grid (to the box top) nothing is reported.
    let inside = profiler().run(&[&path]).unwrap();
    assert!(!inside.notes.iter().any(|n| n.contains("outside the grid")));
}

#[test]
fn cli_profile_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 6, 6, 7);
    let out = dir.path().join("out");
    let status = std::process::Command::new(cli())
        .args([
            "profile",
            "--w",
            "0.02,0.05",
            "--dy",
            "0.01",
            "--t-min",
            "0.5",
            "--stride",
            "2",
            "-o",
        ])
        .arg(&out)
        .arg(&path)
        .output()
        .unwrap();
    assert_success(&status);
    let metadata: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metadata.json")).unwrap()).unwrap();
    // Frames at t = 0.5 .. 2.5, every second one: 0.5, 1.5, 2.5.
    assert_eq!(metadata["frames"], 3);
    // Contacts are recorded at every particle frame: the same three steps pair up.
    assert_eq!(metadata["contact_frames"], 3);
    // Without any font (an empty fontconfig setup) the plots are skipped with a warning
    // and the tables are still written.
    let fonts_conf = dir.path().join("fonts.conf");
    std::fs::write(
        &fonts_conf,
        format!(
            "<?xml version=\"1.0\"?><fontconfig><cachedir>{}</cachedir></fontconfig>",
            dir.path().join("font-cache").display()
        ),
    )
    .unwrap();
    let bare = dir.path().join("bare");
    let no_fonts = std::process::Command::new(cli())
        .env("FONTCONFIG_FILE", &fonts_conf)
        .args(["profile", "--quiet", "--w", "0.05", "-o"])
        .arg(&bare)
        .arg(&path)
        .output()
        .unwrap();
    assert!(no_fonts.status.success());
    assert!(String::from_utf8_lossy(&no_fonts.stderr).contains("plots skipped"));
    assert!(bare.join("profiles.csv").exists() && !bare.join("density.png").exists());
    let summary = std::process::Command::new(cli())
        .arg("summary")
        .arg(&path)
        .output()
        .unwrap();
    assert!(summary.status.success());
    let text = String::from_utf8_lossy(&summary.stdout);
    assert!(
        text.contains("6 particle frames") && text.contains("regime        steady"),
        "{text}"
    );
    assert!(text.contains("/contacts"), "{text}");
    // The one summary `chute-sim info` prints too.
    let reader = TrajectoryReader::open(&path).unwrap();
    let shared = chute_regime::summary::summarize(&path, &reader).unwrap();
    assert_eq!(text, shared);
    let failed = std::process::Command::new(cli())
        .arg("summary")
        .arg(dir.path().join("absent.mcap"))
        .output()
        .unwrap();
    assert!(!failed.status.success());
    assert!(String::from_utf8_lossy(&failed.stderr).contains("absent.mcap"));
}

#[test]
fn docs_column_table_matches_the_csv_columns() {
    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/cg.md");
    let text = std::fs::read_to_string(&docs).expect("docs/cg.md");
    assert!(
        text.contains(&output::column_table_markdown()),
        "docs/cg.md must contain the column table printed by output::column_table_markdown()"
    );
}

#[test]
fn contact_frames_pair_with_particle_frames_by_step() {
    // Contacts every second particle frame: σ^c averages over those, the rest over all.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sparse.mcap");
    let mut frames = synthetic_frames(8, 9);
    for (n, f) in frames.iter_mut().enumerate() {
        if n % 2 == 1 {
            f.contacts = None;
        }
    }
    let mut header = run_header(8, 0);
    header.contact_interval = 2 * header.particle_interval;
    write_run(&path, &header, &frames, true);
    let p = profiler().run(&[&path]).unwrap();
    assert_eq!((p.frames, p.contact_frames), (8, 4));
    let reference = profiler().run_frames(&header, &frames).unwrap();
    assert_same_profiles(&p, &reference);
    // Stride 3 uses frames 0, 3, 6: contacts exist at 0 and 6 only.
    let strided = Profiler::new(Params {
        stride: 3,
        ..params()
    })
    .quiet(true)
    .run(&[&path])
    .unwrap();
    assert_eq!((strided.frames, strided.contact_frames), (3, 2));
}

/// Profiles `path` with the test parameters and returns the error text.
fn profile_error(path: &Path) -> String {
    profiler().run(&[path]).unwrap_err().to_string()
}

#[test]
fn non_finite_particle_data_is_an_error_naming_file_step_and_particle() {
    let dir = tempfile::tempdir().unwrap();
    type Spoil = fn(&mut FramePair);
    let cases: [(&str, Spoil); 3] = [
        ("position", |f| f.particles.positions[3][1] = f32::NAN),
        ("velocity", |f| f.particles.velocities[5][0] = f32::INFINITY),
        ("orientation", |f| f.particles.orientations[7][2] = f32::NAN),
    ];
    for (field, spoil) in cases {
        let path = dir.path().join(format!("bad-{field}.mcap"));
        let mut frames = synthetic_frames(4, 8);
        spoil(&mut frames[2]);
        write_run(&path, &run_header(7, 0), &frames, true);
        let err = profile_error(&path);
        let particle = match field {
            "position" => 3,
            "velocity" => 5,
            _ => 7,
        };
        assert!(
            err.contains(&format!("bad-{field}.mcap"))
                && err.contains("step 200")
                && err.contains(&format!("particle {particle} has a non-finite {field}")),
            "{err}"
        );
    }
}

#[test]
fn a_contact_with_a_base_sphere_past_the_header_is_an_error_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("base999.mcap");
    let mut header = run_header(8, 0);
    header.base.centres = (0..9).map(|k| [0.1 * k as f32, 0.0, 0.5]).collect();
    header.base.radii = vec![0.01; 9];
    let mut frames = synthetic_frames(3, 9);
    let c = frames[1].contacts.as_mut().unwrap();
    c.j[0] = 999 | chute_formats::BASE_FLAG;
    write_run(&path, &header, &frames, true);
    let err = profile_error(&path);
    assert!(
        err.contains("base999.mcap")
            && err.contains("names base sphere 999, but the header lists 9"),
        "{err}"
    );
}

#[test]
fn of_a_bad_contact_and_a_later_bad_particle_the_earlier_frame_is_named() {
    // A frame's particles are checked before it is summed and its contacts while its
    // particles are; the error reported is the one a frame-by-frame reading meets first,
    // and a later frame's error never hides an earlier one.
    let dir = tempfile::tempdir().unwrap();
    for (contact_frame, particle_frame) in [(1, 2), (2, 1)] {
        let path = dir
            .path()
            .join(format!("both-{contact_frame}-{particle_frame}.mcap"));
        let mut frames = synthetic_frames(4, 8);
        frames[contact_frame].contacts.as_mut().unwrap().i[0] = 999;
        frames[particle_frame].particles.positions[3][1] = f32::NAN;
        write_run(&path, &run_header(7, 0), &frames, true);
        let err = profile_error(&path);
        let step = 100 * (contact_frame.min(particle_frame) as u64);
        assert!(err.contains(&format!("step {step}")), "{err}");
        if contact_frame < particle_frame {
            assert!(err.contains("names particle 999"), "{err}");
        } else {
            assert!(
                err.contains("particle 3 has a non-finite position"),
                "{err}"
            );
        }
    }
}

/// Writes an MCAP file of (topic, log time in ns, payload) with the mcap crate alone: what
/// another tool writes, or a file chute's writer would refuse (time going backwards).
fn write_raw_mcap(path: &Path, encoding: &str, messages: &[(&str, u64, Vec<u8>)]) {
    use std::collections::BTreeMap;
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::Writer::new(file).unwrap();
    let mut ids: BTreeMap<&str, u16> = BTreeMap::new();
    for (sequence, (topic, time, data)) in messages.iter().enumerate() {
        let id = match ids.get(topic) {
            Some(&id) => id,
            None => {
                let schema = w.add_schema(topic, encoding, b"").unwrap();
                let id = w
                    .add_channel(schema, topic, encoding, &BTreeMap::new())
                    .unwrap();
                ids.insert(topic, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: sequence as u32,
            log_time: *time,
            publish_time: *time,
        };
        w.write_to_known_channel(&header, data).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn time_going_backwards_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("backwards.mcap");
    let frames = synthetic_frames(3, 10);
    let encoding = chute_formats::codec::MESSAGE_ENCODING;
    let particles = |k: usize| chute_formats::encode_particles(&frames[k].particles).unwrap();
    let ns = |k: usize| (frames[k].particles.time * 1e9).round() as u64;
    write_raw_mcap(
        &path,
        encoding,
        &[
            (
                "/header",
                0,
                chute_formats::encode_header(&run_header(9, 0)).unwrap(),
            ),
            ("/particles", ns(0), particles(0)),
            ("/particles", ns(2), particles(2)),
            ("/particles", ns(1), particles(1)),
        ],
    );
    let err = profile_error(&path);
    assert!(
        err.contains("backwards.mcap")
            && err.contains("particle frame at step 100 (t = 0.5) follows the frame at step 200")
            && err.contains("time goes backwards"),
        "{err}"
    );
}

#[test]
fn a_foreign_mcap_file_is_named_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("camera.mcap");
    write_raw_mcap(
        &path,
        "json",
        &[("/camera/info", 5, b"{\"fps\": 30}".to_vec())],
    );
    let err = profile_error(&path);
    assert!(
        err.contains("camera.mcap")
            && err.contains("no chute header: not a chute trajectory")
            && err.contains("/camera/info")
            && !err.contains("corrupt"),
        "{err}"
    );
}

#[test]
fn a_scene_mismatch_names_each_file_once() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    let other = dir.path().join("other.mcap");
    // The other run has the lower id: the reference scene is its, not the first given.
    write_run(&good, &run_header(20, 0), &synthetic_frames(3, 11), true);
    let mut wider = run_header(10, 0);
    wider.box_size = [2.0, 1.0, 1.0];
    write_run(&other, &wider, &synthetic_frames(3, 12), true);
    let err = profiler().run(&[&good, &other]).unwrap_err().to_string();
    assert_eq!(err.matches("good.mcap").count(), 1, "{err}");
    assert_eq!(err.matches("other.mcap").count(), 1, "{err}");
    assert!(err.contains("differs from"), "{err}");
}

#[test]
fn cli_takes_negative_widths_as_values_and_warns_of_coarse_grids() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 11, 3, 13);
    let run = |width: &str| {
        std::process::Command::new(cli())
            .args(["profile", "--quiet", "--no-plots", "--w", width, "-o"])
            .arg(dir.path().join(format!("out{width}")))
            .arg(&path)
            .output()
            .unwrap()
    };
    let negative = run("-0.01");
    let stderr = String::from_utf8_lossy(&negative.stderr);
    assert!(!negative.status.success());
    assert!(
        stderr.contains("parameter w = -0.01") && !stderr.contains("unexpected argument"),
        "{stderr}"
    );
    // The box is 1 high: a width of 1.5 spans it, and its grid (spacing w/2) has two points
    // (one point is refused: `repeated_widths_and_a_width_too_large_for_the_layer_…`).
    let wide = run("1.5");
    let stderr = String::from_utf8_lossy(&wide.stderr);
    assert!(wide.status.success(), "{stderr}");
    assert!(
        stderr.contains("width w = 1.5 exceeds the box height 1")
            && stderr.contains("has 2 points (fewer than 5)"),
        "{stderr}"
    );
}

#[test]
fn a_full_disk_leaves_no_cut_off_output() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 12, 6, 14);
    // Room for the orientation table and the start of profiles.csv, not for all of it.
    let Some(disk) = SmallDisk::mount(dir.path(), 64) else {
        return;
    };
    let out = disk.path().join("cg");
    let run = std::process::Command::new(cli())
        .args(["profile", "--quiet", "--w", "0.005,0.01,0.02", "-o"])
        .arg(&out)
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{stderr}");
    assert!(
        stderr.contains("profiles.csv") && stderr.contains("No space left on device"),
        "{stderr}"
    );
    // The set was staged beside the folder and removed: neither is left.
    let left: Vec<String> = std::fs::read_dir(disk.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(left.is_empty(), "a failed run left {left:?}");
}

/// Energy samples every 0.02 of a flow of `n` particles of mass `m` whose mean velocity is
/// `v(t)`, with a little correlated noise, on the header's incline; the base traction is
/// what the momentum balance gives, with white noise of 20 % of the weight (sampled
/// contact forces).
fn energy_series(h: &RunHeader, duration: f64, v: impl Fn(f64) -> f64) -> Vec<EnergySample> {
    let n = h.particle_species.len() as f64;
    let m = h.species[0].mass;
    let mut rng = chute_formats::rng::SplitMix64::new(17);
    let mut e = 0.0;
    (0..=(duration / 0.02).round() as u64)
        .map(|k| {
            let t = 0.02 * k as f64;
            e = 0.96 * e + 0.28 * rng.normal();
            let vx = v(t) * (1.0 + 0.01 * e);
            let accel = (v(t + 1e-4) - v(t - 1e-4)) / 2e-4;
            let g = h.gravity;
            let weight = n * m * (g[0].powi(2) + g[1].powi(2)).sqrt();
            let noise = 0.2 * weight * rng.normal();
            EnergySample {
                step: k,
                time: t,
                translational: 0.5 * m * n * vx * vx,
                rotational: 0.0,
                mean_velocity_x: vx,
                base_traction: Some([n * m * (g[0] - accel) + noise, n * m * g[1], 0.0]),
            }
        })
        .collect()
}

#[test]
fn files_without_an_end_record_are_judged_by_the_runs_monitor() {
    // chute-cg judges a killed run with chute-regime's monitor (default window 40 √(l/g)):
    // a flow sliding freely at g sin θ is accelerating; a flow that stopped changing long
    // ago is steady; one still approaching its plateau slowly, with its stresses balanced
    // (a ≈ 0.3 % of g sin θ), is relaxing, not steady.
    let mut h = header(50, 0.05, 0.1, [1.0, 4.0, 1.0]);
    let theta = 25f64.to_radians();
    h.gravity = [theta.sin(), -theta.cos(), 0.0];
    let window = 40.0 * (0.2f64).sqrt();
    let free = energy_series(&h, 4.0 * window, |t| 0.1 + theta.sin() * t);
    let steady = energy_series(&h, 4.0 * window, |_| 1.0);
    let slow = energy_series(&h, 4.0 * window, |t| 1.2 - 0.4 * (-t / 60.0).exp());
    let judged = |s: &[EnergySample]| chute_regime::summary::estimated_verdict(&h, s).regime;
    assert_eq!(judged(&free), Regime::Accelerating);
    assert_eq!(judged(&steady), Regime::Steady);
    assert_eq!(judged(&slow), Regime::Relaxing);
}

#[test]
fn negative_and_empty_time_windows_are_refused_by_profile_and_export() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    // Frames at t = 0, 0.5, 1.0: a negative bound used to be rounded to the frame at t = 0.
    write_run(&path, &run_header(12, 0), &synthetic_frames(3, 14), true);
    let cases: [(&[&str], &str); 5] = [
        (
            &["profile", "--t-min=-5", "--t-max=-1"],
            "parameter t-min = -5: times start at 0",
        ),
        (
            &["profile", "--t-max=-1"],
            "parameter t-max = -1: times start at 0",
        ),
        (
            &["profile", "--t-min=1", "--t-max=0.5"],
            "the time window is empty",
        ),
        (
            &["export", "--t-min=-5", "--t-max=-1"],
            "parameter t-min = -5: times start at 0",
        ),
        (&["export", "--t-min=NaN"], "parameter t-min = NaN"),
    ];
    for (k, (args, wanted)) in cases.into_iter().enumerate() {
        let out = dir.path().join(format!("out{k}"));
        let o = std::process::Command::new(cli())
            .args(args)
            .arg("-o")
            .arg(&out)
            .arg(&path)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} accepted: {stderr}");
        assert!(stderr.contains(wanted), "no `{wanted}` in: {stderr}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

#[test]
fn a_file_still_being_written_is_not_called_recovered_from_a_killed_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("running.mcap");
    let options = WriterOptions {
        chunk_size: 20_000,
        ..WriterOptions::default()
    };
    write_run_ending(
        &path,
        &run_header(3, 0),
        &synthetic_frames(20, 4),
        true,
        options,
        None,
    );
    // The first 60 % of the file, as a writer leaves it between two flushes, with its
    // write lock held as chute-sim holds it for the whole run.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let lock = chute_formats::lock::WriteLock::acquire(&path).unwrap();
    let p = profiler().run(&[&path]).unwrap();
    let pid = std::process::id();
    let note = p
        .notes
        .iter()
        .find(|n| n.contains("running.mcap"))
        .expect("a note on the unfinished file");
    assert!(
        note.contains(&format!(
            "running.mcap: still being written by process {pid}"
        )) && !note.contains("killed run"),
        "{note}"
    );
    drop(lock);
    // Other tests of this binary spawn processes: a child forked while the lock's file was
    // open shares it until its exec closes it (close-on-exec), so the lock can outlive the
    // drop by that moment. Wait for it to go (a CI run once saw it held there).
    let released = std::time::Instant::now();
    while chute_formats::lock::writer_of(&path).is_some() {
        assert!(
            released.elapsed() < std::time::Duration::from_secs(10),
            "the write lock is still held 10 s after its drop"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let p = profiler().run(&[&path]).unwrap();
    assert!(
        p.notes
            .iter()
            .any(|n| n.contains("recovered from a killed run")),
        "{:?}",
        p.notes
    );
}

#[test]
fn a_profile_without_contacts_into_the_folder_of_one_with_contacts_leaves_no_stale_stress_ratio_plot(
) {
    let dir = tempfile::tempdir().unwrap();
    let (with, without) = (
        dir.path().join("with.mcap"),
        dir.path().join("without.mcap"),
    );
    let frames = synthetic_frames(4, 21);
    write_run(&with, &run_header(21, 0), &frames, true);
    write_run(&without, &run_header(22, 0), &frames, false);
    let out = dir.path().join("out");
    let first = profile_into(&out, "0.05", &with);
    assert_success(&first);
    // Plots need a system font; without one there is no stale plot to leave.
    if !out.join("stress_ratio.png").exists() {
        eprintln!("skipped: no font, so no plots");
        return;
    }
    assert_eq!(widths_of_one_set(&out), [0.05]);
    // Another file: its profile replaces the folder's only when asked to.
    let second = profile_with(&out, &without, &["--w", "0.02,0.05", "--replace"]);
    assert_success(&second);
    assert_eq!(widths_of_one_set(&out), [0.02, 0.05]);
    for stale in ["stress_ratio.png", "stress_ratio.svg"] {
        assert!(
            !out.join(stale).exists(),
            "{stale} of the earlier profile survived"
        );
    }
    // No staging folder is left beside it.
    assert_eq!(
        visible_files(dir.path()),
        ["out", "with.mcap", "without.mcap"]
    );
    assert!(std::fs::read_dir(dir.path()).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .starts_with('.')));
    // A folder holding files the set does not list would lose them: refused at once.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let refused = profile_into(&out, "0.05", &with);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(
        stderr.contains("holds notes.txt, which is not an output of a chute-cg profile"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
}

#[test]
fn a_profile_killed_mid_write_leaves_the_old_set_or_the_merged_one_whole_never_a_mix() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 23, 6, 23);
    let out = dir.path().join("out");
    let old = [0.05];
    // The widths asked for are added to the folder's: the new set is the merged one.
    let new = [0.05, 0.01, 0.02, 0.03, 0.04];
    assert!(profile_into(&out, "0.05", &path).status.success());
    let (mut old_seen, mut new_seen) = (0, 0);
    // Killed as soon as the folder's table changes or anything appears beside it, and at
    // delays after that, through the writing of the tables, the plots and the metadata.
    for delay_ms in [0u64, 0, 2, 5, 10, 20, 40, 80, 160, 320] {
        let watched = || {
            (
                std::fs::metadata(out.join(output::PROFILES_CSV))
                    .and_then(|m| m.modified())
                    .ok(),
                std::fs::read_dir(dir.path()).unwrap().count(),
            )
        };
        let before = watched();
        let mut child = std::process::Command::new(cli())
            .args(["profile", "--quiet", "--w", "0.01,0.02,0.03,0.04", "-o"])
            .arg(&out)
            .arg(&path)
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        while watched() == before && child.try_wait().unwrap().is_none() {
            assert!(started.elapsed() < std::time::Duration::from_secs(60));
        }
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let _ = child.kill();
        child.wait().unwrap();
        let widths = widths_of_one_set(&out);
        if widths == old {
            old_seen += 1;
        } else {
            assert_eq!(widths, new, "neither the old set nor the new one");
            new_seen += 1;
            // Back to the old set for the next kill.
            assert_success(&profile_with(&out, &path, &["--w", "0.05", "--replace"]));
        }
    }
    eprintln!("killed runs left the old set {old_seen} times, the new one {new_seen} times");
}

#[test]
fn an_export_killed_mid_way_leaves_no_cut_off_file_under_a_final_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_run(
        &path,
        &run_header(24, 0),
        &synthetic_frames(1500, 24),
        false,
    );
    let out = dir.path().join("export");
    let mut child = std::process::Command::new(cli())
        .args(["export", "--format", "vtu", "-o"])
        .arg(&out)
        .arg(&path)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while !out.join("frame_000020.vtu").exists() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the export ended before the kill"
        );
        assert!(started.elapsed() < std::time::Duration::from_secs(60));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let names = visible_files(&out);
    assert!(names.len() < 1500, "the export was finished");
    let frames: Vec<&String> = names.iter().filter(|n| n.starts_with("frame_")).collect();
    assert!(frames.len() >= 21, "{names:?}");
    // Every frame has the same particles, so every whole frame file has the size of the
    // first to within the digits of its time.
    let size = std::fs::metadata(out.join(frames[0])).unwrap().len();
    for name in &frames {
        let bytes = std::fs::read(out.join(name)).unwrap();
        assert!(
            (bytes.len() as u64).abs_diff(size) < 32 && bytes.ends_with(b"</VTKFile>\n"),
            "{name} is cut off ({} of {size} bytes)",
            bytes.len()
        );
    }
    // The series index gets its names only once every frame is written: an unfinished
    // export cannot pass for a whole one.
    assert_eq!(
        names.len(),
        frames.len(),
        "series files of an unfinished export: {names:?}"
    );
    // Its frames are not mixed with those of the next export.
    let again = std::process::Command::new(cli())
        .args(["export", "--format", "vtu", "-o"])
        .arg(&out)
        .arg(&path)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("the folder already holds an export"));
}

#[test]
fn repeated_widths_and_a_width_too_large_for_the_layer_are_refused_naming_w() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 25, 3, 25);
    let cases = [
        ("0.01,0.02,0.01", "parameter w = 0.01: is given twice"),
        // The box is 1 high: w = 10 has a grid of spacing 5 there, a single point (it used
        // to pass, with every centre "outside the grid y = 0..0").
        (
            "10",
            "parameter w = 10: is too large for the layer: its grid (spacing w/2 = 5) has one point in the grid range y = 0..1 (1 high)",
        ),
    ];
    for (widths, wanted) in cases {
        let out = dir.path().join("out");
        let o = profile_into(&out, widths, &path);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "--w {widths} accepted: {stderr}");
        assert!(stderr.contains(wanted), "no `{wanted}` in: {stderr}");
        assert!(!out.exists());
    }
}
