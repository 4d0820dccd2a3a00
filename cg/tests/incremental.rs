//! Adding widths to a profile folder: the merged set is the set of all widths at once, widths
//! held are not recomputed, and a folder of other files or options is refused, naming what
//! differs, unless `--replace` is given.

mod common;

use std::path::Path;

use chute_cg::incremental::ProfileFolder;
use chute_cg::output::{self, METADATA_JSON, ORIENTATION_CSV, PROFILES_CSV};
use chute_cg::Params;
use chute_formats::testing::assert_success;
use common::outputs::*;
use common::*;

/// The text of `name` in `dir`.
fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap()
}

/// The metadata of `dir` without what says when and by which command it was written.
fn metadata_but_when_and_how(dir: &Path) -> serde_json::Value {
    let mut metadata: serde_json::Value = serde_json::from_str(&read(dir, METADATA_JSON)).unwrap();
    let object = metadata.as_object_mut().unwrap();
    for key in ["command_line", "written_unix_seconds", "earlier_commands"] {
        assert!(object.remove(key).is_some(), "no {key}");
    }
    metadata
}

/// The standard error of a finished command, after checking its exit status.
fn stderr_of(output: &std::process::Output, success: bool) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(output.status.success(), success, "{stderr}");
    stderr
}

#[test]
fn widths_added_to_a_profile_folder_make_the_set_of_all_widths_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 31, 6, 31);
    let (added, at_once) = (dir.path().join("added"), dir.path().join("at-once"));
    assert_success(&profile_into(&added, "0.05,0.02", &path));
    let second = stderr_of(&profile_into(&added, "0.01,0.05", &path), true);
    assert!(
        second.contains("already holds w = 0.05: not recomputed")
            && second.contains("computing w = 0.01 and adding them to the 2 widths"),
        "{second}"
    );
    // The new width goes after the folder's.
    assert_success(&profile_into(&at_once, "0.05,0.02,0.01", &path));
    assert_eq!(widths_of_one_set(&added), [0.05, 0.02, 0.01]);
    // Every number as written, exactly: each width's sums are added in the same order
    // whatever the other widths (the sources ordered by the first width's grid), and the
    // widths read back are the values written (shortest round-trip notation).
    assert!(read(&added, PROFILES_CSV) == read(&at_once, PROFILES_CSV));
    assert_eq!(
        read(&added, ORIENTATION_CSV),
        read(&at_once, ORIENTATION_CSV)
    );
    // Notes, grids, counts, inputs, parameters and the files (plots) listed.
    assert_eq!(
        metadata_but_when_and_how(&added),
        metadata_but_when_and_how(&at_once)
    );
    assert_eq!(visible_files(&added), visible_files(&at_once));
    let metadata: serde_json::Value = serde_json::from_str(&read(&added, METADATA_JSON)).unwrap();
    let earlier = &metadata["earlier_commands"];
    assert_eq!(earlier.as_array().unwrap().len(), 1, "{earlier}");
    assert_eq!(earlier[0]["widths"], serde_json::json!([0.05, 0.02]));
    assert!(earlier[0]["command_line"]
        .as_str()
        .unwrap()
        .contains("0.05,0.02"));

    // Widths all held: nothing is computed or written.
    let table = read(&added, PROFILES_CSV);
    let modified = || {
        std::fs::metadata(added.join(METADATA_JSON))
            .unwrap()
            .modified()
            .unwrap()
    };
    let before = modified();
    let third = stderr_of(&profile_into(&added, "0.02,0.01", &path), true);
    assert!(
        third.contains("already holds w = 0.02, 0.01: not recomputed")
            && third.contains("nothing to compute"),
        "{third}"
    );
    assert_eq!(modified(), before);
    assert!(read(&added, PROFILES_CSV) == table);

    // A second addition keeps the history of the commands whose widths the set holds.
    assert_success(&profile_into(&added, "0.03", &path));
    let all_four = dir.path().join("all-four");
    assert_success(&profile_into(&all_four, "0.05,0.02,0.01,0.03", &path));
    assert_eq!(widths_of_one_set(&added), [0.05, 0.02, 0.01, 0.03]);
    assert!(read(&added, PROFILES_CSV) == read(&all_four, PROFILES_CSV));
    let metadata: serde_json::Value = serde_json::from_str(&read(&added, METADATA_JSON)).unwrap();
    let widths: Vec<&serde_json::Value> = metadata["earlier_commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| &c["widths"])
        .collect();
    assert_eq!(
        widths,
        [&serde_json::json!([0.05, 0.02]), &serde_json::json!([0.01])]
    );
}

#[test]
fn widths_are_not_added_to_a_profile_of_other_files_or_options_unless_it_is_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 32, 6, 32);
    let other = dir.path().join("other.mcap");
    write_run(&other, &run_header(33, 0), &synthetic_frames(6, 33), true);
    let out = dir.path().join("out");
    assert_success(&profile_into(&out, "0.05", &path));
    let table = read(&out, PROFILES_CSV);
    let cases: [(&[&str], &Path, &[&str]); 5] = [
        (&["--w", "0.02"], &other, &["other.mcap (", "is not one of the files its profile was made from (", "run.mcap, "]),
        (&["--w", "0.02", "--kinetic", "per-frame"], &path, &["--kinetic steady there, per-frame here"]),
        (&["--w", "0.02", "--t-min", "0.5"], &path, &["--t-min unset there, 0.5 here"]),
        (
            &["--w", "0.02", "--stride", "2", "--mass", "segment", "--no-direct"],
            &path,
            &["--stride 1 there, 2 here; --mass point there, segment --segments 8 here; --no-direct not given there, given here"],
        ),
        (&["--w", "0.05", "--dy", "0.01"], &path, &["--dy unset there, 0.01 here"]),
    ];
    for (args, file, wanted) in cases {
        let stderr = stderr_of(&profile_with(&out, file, args), false);
        for text in wanted.iter().chain(&[
            "cannot add widths to this folder",
            "give another -o, or --replace",
        ]) {
            assert!(stderr.contains(text), "{args:?}: no `{text}` in {stderr}");
        }
        assert!(
            read(&out, PROFILES_CSV) == table,
            "{args:?} changed the folder"
        );
    }
    // The same file elsewhere is the same input.
    let moved = dir.path().join("moved.mcap");
    std::fs::copy(&path, &moved).unwrap();
    assert_success(&profile_into(&out, "0.02", &moved));
    assert_eq!(widths_of_one_set(&out), [0.05, 0.02]);
    // --replace recomputes everything, of whatever files and options.
    let replaced = stderr_of(
        &profile_with(&out, &other, &["--w", "0.01", "--stride", "2", "--replace"]),
        true,
    );
    assert!(!replaced.contains("not recomputed"), "{replaced}");
    assert_eq!(widths_of_one_set(&out), [0.01]);
    let metadata: serde_json::Value = serde_json::from_str(&read(&out, METADATA_JSON)).unwrap();
    assert_eq!(metadata["params"]["stride"], 2);
    assert_eq!(metadata["earlier_commands"], serde_json::json!([]));
}

#[test]
fn an_input_of_the_recorded_size_but_other_contents_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 34, 3, 34);
    let out = dir.path().join("out");
    assert_success(&profile_into(&out, "0.05", &path));
    let folder = ProfileFolder::read(&out)
        .unwrap()
        .expect("a profile folder");
    assert_eq!(folder.widths(), [0.05]);
    let params = Params {
        widths: vec![0.02],
        ..Params::default()
    };
    let plan = folder.plan(&params, &[&path]).unwrap();
    assert_eq!((plan.present, plan.new), (vec![], vec![0.02]));
    assert_eq!(plan.params.widths, [0.05, 0.02]);
    folder.check_input_hashes(&[&path]).unwrap();
    let same_size = dir.path().join("same-size.mcap");
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.reverse();
    std::fs::write(&same_size, bytes).unwrap();
    // The sizes agree, so only the hashes tell.
    folder.plan(&params, &[&same_size]).unwrap();
    let refused = folder
        .check_input_hashes(&[&same_size])
        .unwrap_err()
        .to_string();
    assert!(
        refused.contains("same-size.mcap (") && refused.contains("is not one of the files"),
        "{refused}"
    );
}

#[test]
fn the_profile_table_reads_back_to_the_rows_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = synthetic_run(dir.path(), 35, 4, 35);
    let profiles = chute_cg::Profiler::new(Params {
        widths: vec![0.02, 0.05],
        ..Params::default()
    })
    .quiet(true)
    .run(&[&path])
    .unwrap();
    let out = dir.path().join("out");
    output::write_all_with(&profiles, &out, None, false).unwrap();
    let read_back = output::read_profiles_csv(&out.join(PROFILES_CSV)).unwrap();
    assert_eq!(read_back.len(), 2);
    for ((w, rows), profile) in read_back.iter().zip(&profiles.widths) {
        assert_eq!(*w, profile.width);
        // Every field of every row, exactly (no value of these profiles is NaN).
        assert!(*rows == profile.rows, "w = {w}");
    }
}
