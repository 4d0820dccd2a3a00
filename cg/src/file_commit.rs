//! Outputs written whole or not at all: each is drawn or written into a partial file beside
//! its final name and renamed over it once complete, so that a full disk, a failed drawing
//! or a kill never leaves a cut-off file under the final name. Shared by the tables, the
//! metadata, the plots, the history, the snapshots and the exported frames. A folder of
//! outputs that belong together (a profile run's) is written as a [`StagedFolder`].

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::CgError;

/// Writes `text` to `path` whole or not at all: into a partial file beside it, renamed
/// over `path` once written and synced.
pub(crate) fn write_file(path: &Path, text: &str) -> Result<(), CgError> {
    write_with(path, |out| out.write_all(text.as_bytes()))
}

/// Writes `path` whole or not at all through `write` (buffered, so that a large table is
/// streamed rather than held): into a partial file beside it, renamed over `path` once
/// written and synced.
pub(crate) fn write_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), CgError> {
    let partial = partial_path(path);
    let written = std::fs::File::create(&partial).and_then(|f| {
        let mut out = std::io::BufWriter::new(f);
        write(&mut out)?;
        out.into_inner().map_err(|e| e.into_error())?.sync_all()
    });
    match written {
        Ok(()) => commit(&partial, path).map_err(|e| CgError::output(path, e)),
        Err(e) => {
            discard(&partial);
            Err(CgError::output(path, e))
        }
    }
}

/// Where an output is written before it is complete: a hidden file in the same folder (so
/// that the rename stays on one file system) with the same extension (the plot backends
/// pick their encoding from it).
pub(crate) fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".partial-{name}"))
}

/// Moves a complete partial file to its final name.
pub(crate) fn commit(partial: &Path, path: &Path) -> std::io::Result<()> {
    std::fs::rename(partial, path).inspect_err(|_| discard(partial))
}

/// Removes a partial file; it may not exist, so a failure to remove it is irrelevant.
pub(crate) fn discard(partial: &Path) {
    let _ = std::fs::remove_file(partial);
}

/// Renames a figure's drawn PNG and SVG (partial files, see [`partial_path`]) to their
/// names, or removes whatever a failed drawing left behind: a half-drawn file would pass
/// for a plot.
pub(crate) fn commit_figure(
    drawn: Result<(), String>,
    png: PathBuf,
    svg: PathBuf,
) -> Result<Vec<PathBuf>, String> {
    let (png_partial, svg_partial) = (partial_path(&png), partial_path(&svg));
    let committed = drawn.and_then(|()| {
        commit(&png_partial, &png)
            .and_then(|()| commit(&svg_partial, &svg))
            .map_err(|e| format!("{}: {e}", svg.display()))
    });
    match committed {
        Ok(()) => Ok(vec![png, svg]),
        Err(message) => {
            discard(&png_partial);
            discard(&svg_partial);
            Err(message)
        }
    }
}

/// A folder of outputs that belong together, written as a set: into a hidden staging folder
/// beside the target (same file system), which then takes the target's place in one atomic
/// exchange (`renameat2(RENAME_EXCHANGE)`). A kill or an error at any moment leaves the
/// earlier set whole or the new one whole under the target's name, never a mix, and no
/// file of the earlier set survives that the new one did not write. Dropped uncommitted,
/// the staging folder is removed.
pub(crate) struct StagedFolder {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
}

impl StagedFolder {
    /// A new, empty staging folder for `target`; stale staging folders of `target` left by
    /// killed processes are removed first.
    pub(crate) fn new(target: &Path) -> Result<StagedFolder, CgError> {
        let (parent, name) = parent_and_name(target)?;
        std::fs::create_dir_all(&parent).map_err(|e| CgError::output(&parent, e))?;
        remove_stale_staging(&parent, &name);
        let staging = parent.join(format!("{}{}", staging_prefix(&name), std::process::id()));
        // A folder of this process's own id is a leftover of an earlier call that failed.
        let _ = std::fs::remove_dir_all(&staging);
        std::fs::create_dir(&staging).map_err(|e| CgError::output(&staging, e))?;
        Ok(StagedFolder {
            target: target.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Where the outputs are written until [`StagedFolder::commit`].
    pub(crate) fn path(&self) -> &Path {
        &self.staging
    }

    /// Puts the staged set in place of the target (atomically where the file system can
    /// exchange two folders) and removes the earlier set.
    pub(crate) fn commit(mut self) -> Result<(), CgError> {
        let fail = |e: std::io::Error| CgError::output(&self.target, e);
        if std::fs::symlink_metadata(&self.target).is_err() {
            std::fs::rename(&self.staging, &self.target).map_err(fail)?;
        } else {
            exchange(&self.staging, &self.target).map_err(fail)?;
            // The staging name now holds the earlier set.
            let _ = std::fs::remove_dir_all(&self.staging);
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedFolder {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// The parent folder (`.` for a bare name) and the file name of `target`.
fn parent_and_name(target: &Path) -> Result<(PathBuf, String), CgError> {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| CgError::output(target, "give a folder name (not `.`, `..` or `/`)"))?;
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((parent, name))
}

/// The name of a staging folder of `name`, before the process id.
fn staging_prefix(name: &str) -> String {
    format!(".{name}.partial-")
}

/// Removes the staging folders of `name` in `parent` whose process no longer runs (a
/// killed profile's): they are hidden, but may be large.
fn remove_stale_staging(parent: &Path, name: &str) {
    let prefix = staging_prefix(name);
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for entry in entries.filter_map(Result::ok) {
        let file_name = entry.file_name().to_string_lossy().into_owned();
        let pid = file_name
            .strip_prefix(&prefix)
            .and_then(|p| p.parse::<i32>().ok());
        if pid.is_some_and(|pid| !process_runs(pid)) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// Whether process `pid` exists (signal 0 checks without sending one).
fn process_runs(pid: i32) -> bool {
    // SAFETY: kill with signal 0 sends nothing; it only reports whether the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Swaps the folders `a` and `b` in one step; where the file system cannot (no
/// `RENAME_EXCHANGE`), in two renames, between which neither name holds a set and both
/// sets are whole.
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c =
        |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(std::io::Error::other);
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: two valid NUL-terminated paths, relative to the current folder.
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    if !matches!(
        e.raw_os_error(),
        Some(libc::EINVAL | libc::ENOSYS | libc::ENOTSUP)
    ) {
        return Err(e);
    }
    let mut aside = a.as_os_str().to_owned();
    aside.push("-earlier");
    let aside = PathBuf::from(aside);
    std::fs::rename(b, &aside)?;
    std::fs::rename(a, b)?;
    std::fs::rename(&aside, a)
}
