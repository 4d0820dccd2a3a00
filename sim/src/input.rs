//! Reading the text files a user names (scene and sweep files): only regular files, and
//! only up to [`MAX_TEXT_BYTES`], checked before anything is read, so that `/dev/zero`, a
//! FIFO or a huge file given by mistake is refused at once instead of filling the memory.

use std::io::Read;
use std::path::Path;

/// Largest scene or sweep file read: the scenes of this project are a few kilobytes; a
/// sweep file listing ten thousand angles is about 100 KB.
pub const MAX_TEXT_BYTES: u64 = 1 << 20;

/// Why a text file was not read (the caller names the file).
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Not a regular file (a folder, a device such as `/dev/zero`, a FIFO, a socket).
    #[error("is {kind}, not a regular file; give a {what} (TOML)")]
    NotAFile {
        /// What it is instead, in words.
        kind: &'static str,
        /// What was expected ("scene file", "sweep file").
        what: &'static str,
    },
    /// Larger than [`MAX_TEXT_BYTES`].
    #[error("{size} bytes, more than the {limit} bytes a {what} may have; is it the right file?")]
    TooLarge {
        /// Its size (or the bytes read when it grew while being read).
        size: u64,
        /// The limit.
        limit: u64,
        /// What was expected.
        what: &'static str,
    },
    /// The file cannot be opened or read, or is not UTF-8.
    #[error("cannot read the {what}: {error}")]
    Io {
        /// What was expected.
        what: &'static str,
        /// The OS error (in the message, hence not a `source`, which would print it twice).
        error: std::io::Error,
    },
}

/// The text of the `what` ("scene file", "sweep file") at `path`, refused unless it is a
/// regular file of at most [`MAX_TEXT_BYTES`].
pub fn read_text(path: &Path, what: &'static str) -> Result<String, InputError> {
    let io = |error| InputError::Io { what, error };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(InputError::NotAFile {
            kind: kind_of(&meta.file_type()),
            what,
        });
    }
    let too_large = |size| InputError::TooLarge {
        size,
        limit: MAX_TEXT_BYTES,
        what,
    };
    if meta.len() > MAX_TEXT_BYTES {
        return Err(too_large(meta.len()));
    }
    // The file may grow between the check and the read: read one byte past the limit.
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_TEXT_BYTES + 1).read_to_end(&mut bytes))
        .map_err(io)?;
    if bytes.len() as u64 > MAX_TEXT_BYTES {
        return Err(too_large(bytes.len() as u64));
    }
    String::from_utf8(bytes)
        .map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))
}

/// A file type in words.
fn kind_of(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a folder"
    } else {
        "something else"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_large_files_are_refused() {
        let e = read_text(Path::new("/dev/zero"), "scene file").unwrap_err();
        assert!(e.to_string().contains("is a character device"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let e = read_text(dir.path(), "scene file").unwrap_err();
        assert!(e.to_string().contains("is a folder"), "{e}");
        let big = dir.path().join("big.toml");
        std::fs::write(&big, vec![b'#'; MAX_TEXT_BYTES as usize + 1]).unwrap();
        let e = read_text(&big, "sweep file").unwrap_err();
        assert!(
            e.to_string()
                .contains("1048577 bytes, more than the 1048576"),
            "{e}"
        );
        let ok = dir.path().join("ok.toml");
        std::fs::write(&ok, "a = 1\n").unwrap();
        assert_eq!(read_text(&ok, "scene file").unwrap(), "a = 1\n");
    }
}
