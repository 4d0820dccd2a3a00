//! End-to-end tests live in `e2e.rs` and beside it; this library holds what several of them
//! share: where the repository and the release binaries are.

use std::path::{Path, PathBuf};

/// The release binary `name` beside the running test's own folder (`target/release/deps/..`);
/// panics with what to do when it has not been built.
pub fn program(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let path = exe.parent().unwrap().parent().unwrap().join(name);
    assert!(
        path.exists(),
        "{} missing: `cargo build --release` first",
        path.display()
    );
    path
}

/// The repository's root folder.
pub fn repository() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
}
