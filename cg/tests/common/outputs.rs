//! Helpers of the tests of profile folders: the CLI, and what a folder holds.

use std::path::{Path, PathBuf};

use chute_cg::output;

/// The `chute-cg` binary of this build.
pub fn cli() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_chute-cg"))
}

/// The non-hidden files of `dir`, sorted (hidden ones are partial files and staging folders).
pub fn visible_files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    names.sort();
    names
}

/// The widths of the profile set in `dir`, after checking that it is one set: the files
/// are exactly those its metadata lists, and its table holds exactly the metadata's widths.
pub fn widths_of_one_set(dir: &Path) -> Vec<f64> {
    let metadata: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(output::METADATA_JSON)).unwrap())
            .unwrap();
    let mut listed: Vec<String> = metadata["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap().to_string())
        .collect();
    listed.sort();
    assert_eq!(visible_files(dir), listed, "files beside the set's own");
    let widths: Vec<f64> = metadata["params"]["widths"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_f64().unwrap())
        .collect();
    let csv = std::fs::read_to_string(dir.join(output::PROFILES_CSV)).unwrap();
    let mut in_table: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    in_table.dedup();
    assert_eq!(
        in_table, widths,
        "profiles.csv and metadata.json of different runs"
    );
    widths
}

/// `chute-cg profile --quiet --w WIDTHS -o out file`, waited for.
pub fn profile_into(out: &Path, widths: &str, file: &Path) -> std::process::Output {
    profile_with(out, file, &["--w", widths])
}

/// `chute-cg profile --quiet ARGS -o out file`, waited for.
pub fn profile_with(out: &Path, file: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(cli())
        .args(["profile", "--quiet"])
        .args(args)
        .arg("-o")
        .arg(out)
        .arg(file)
        .output()
        .unwrap()
}
