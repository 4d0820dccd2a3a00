//! Outputs written whole or not at all: each is drawn or written into a partial file beside
//! its final name and renamed over it once complete, so that a full disk, a failed drawing
//! or a kill never leaves a cut-off file under the final name. Shared by the tables, the
//! metadata, the plots, the history and the snapshots.

use std::path::{Path, PathBuf};

use crate::error::CgError;

/// Writes `text` to `path` whole or not at all: into a partial file beside it, renamed
/// over `path` once written and synced.
pub(crate) fn write_file(path: &Path, text: &str) -> Result<(), CgError> {
    let partial = partial_path(path);
    let written = std::fs::File::create(&partial).and_then(|mut f| {
        std::io::Write::write_all(&mut f, text.as_bytes())?;
        f.sync_all()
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
