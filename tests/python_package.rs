//! The Python tests under pytest, run here so that `cargo test --release --workspace`, and so
//! CI, runs them with the Rust ones; `bash scripts/test` installs python3, pytest, pandas,
//! numpy and mcap first (scripts/install-deps --python).
//! - The package chute-formats (formats/python/tests), on files written by the release
//!   binaries of this build: its trajectory reader against chute-sim's own account of the
//!   run, its chute-cg loaders against the CSVs and the trajectory, and `pip install`.
//! - The study's scheduler (tests/python): which replica sets it lengthens, to what length,
//!   and that a resumed study asks for the same.

use std::process::Command;

use chute_e2e::{program, repository};

/// Runs pytest on `folder` (relative to the repository) and fails with its output unless
/// tests ran and all passed.
fn pytest(folder: &str) {
    let out = Command::new("python3")
        .args(["-m", "pytest", folder, "-q"])
        .env("CHUTE_SIM", program("chute-sim"))
        .env("CHUTE_CG", program("chute-cg"))
        .current_dir(repository())
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); run `bash scripts/test`, which installs python3 and pytest"));
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    if stderr.contains("No module named pytest") {
        panic!("python3 lacks pytest; run `bash scripts/test` (scripts/install-deps --python installs it)");
    }
    // pytest exits 0 only when tests ran and all passed (5: none collected).
    assert!(
        out.status.success(),
        "pytest {folder} exited {}:\n{stdout}\n{stderr}",
        out.status
    );
    eprintln!("{stdout}");
}

#[test]
fn python_package_tests_pass() {
    pytest("formats/python/tests");
}

#[test]
fn study_scheduler_tests_pass() {
    pytest("tests/python");
}
