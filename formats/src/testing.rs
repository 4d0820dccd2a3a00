//! Fixtures shared by the tests of several crates (behind the `testing` feature): what
//! those tests need of the machine, not of the format.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A tmpfs of `kib` KiB mounted on a new folder under `dir`, unmounted on drop; `None`
/// (with the reason printed) where mounting is not permitted.
pub struct SmallDisk(PathBuf);

impl SmallDisk {
    /// Mounts the disk, or says why not and returns `None` (the full-disk cases need root).
    pub fn mount(dir: &Path, kib: u64) -> Option<SmallDisk> {
        let at = dir.join("small-disk");
        std::fs::create_dir_all(&at).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
            .arg(&at)
            .output();
        match out {
            Ok(o) if o.status.success() => Some(SmallDisk(at)),
            Ok(o) => {
                eprintln!(
                    "skipped: cannot mount a small tmpfs ({}); the full-disk case needs root",
                    String::from_utf8_lossy(&o.stderr).trim()
                );
                None
            }
            Err(e) => {
                eprintln!("skipped: no `mount` command ({e})");
                None
            }
        }
    }

    /// The mounted folder.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Asserts that a program's run succeeded, with its stderr as the message.
pub fn assert_success(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
