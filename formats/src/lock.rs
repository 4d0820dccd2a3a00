//! One writer per trajectory file: the writer holds an advisory lock (`flock`, exclusive)
//! on its file for as long as it writes, so that a second writer is refused with the
//! holder's process id instead of interleaving its bytes with the first one's, and a
//! reader can tell a file still being written from one cut short by a killed run.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};

use crate::FormatError;

/// The process that holds a file's write lock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Writer {
    /// Its process id, when the system says (`/proc/locks`).
    pub pid: Option<u32>,
}

impl fmt::Display for Writer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.pid {
            Some(pid) => write!(f, "process {pid}"),
            None => write!(f, "another process"),
        }
    }
}

/// The write lock of one file, held until dropped.
#[derive(Debug)]
pub struct WriteLock {
    _file: File,
    path: PathBuf,
}

impl WriteLock {
    /// Takes the write lock of `path`, creating the file (empty) when it does not exist
    /// and leaving its bytes alone otherwise; refused with [`FormatError::Locked`] when
    /// another writer holds it.
    pub fn acquire(path: &Path) -> Result<WriteLock, FormatError> {
        let io = |source| FormatError::Io {
            path: path.to_path_buf(),
            offset: 0,
            source,
        };
        if std::fs::metadata(path).is_ok_and(|m| !m.is_file()) {
            // A FIFO would block the open until a reader comes; a device is no trajectory.
            return Err(FormatError::InvalidInput {
                path: path.to_path_buf(),
                what: "not a regular file (a pipe, device or folder): a trajectory is written at random offsets; give a file".into(),
            });
        }
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(path)
            .map_err(io)?;
        match try_lock(&file, true) {
            Ok(true) => Ok(WriteLock {
                _file: file,
                path: path.to_path_buf(),
            }),
            Ok(false) => Err(FormatError::Locked {
                path: path.to_path_buf(),
                writer: holder(&file),
            }),
            Err(e) => Err(io(e)),
        }
    }

    /// The locked file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The writer of `path` when a process holds its write lock (a run still writing it),
/// `None` when none does or the file cannot be opened.
pub fn writer_of(path: &Path) -> Option<Writer> {
    // Only regular files: opening a FIFO waits for a writer.
    if !std::fs::metadata(path).ok()?.is_file() {
        return None;
    }
    let file = File::open(path).ok()?;
    match try_lock(&file, false) {
        // The shared lock taken to test is released when `file` closes.
        Ok(false) => Some(holder(&file)),
        _ => None,
    }
}

/// Tries `flock` without waiting (exclusive or shared); `Ok(false)` when another open file
/// holds a conflicting lock.
#[cfg(unix)]
fn try_lock(file: &File, exclusive: bool) -> std::io::Result<bool> {
    use std::os::unix::io::AsRawFd;
    let kind = if exclusive {
        libc::LOCK_EX
    } else {
        libc::LOCK_SH
    };
    // SAFETY: flock on a file descriptor this `File` owns.
    if unsafe { libc::flock(file.as_raw_fd(), kind | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

#[cfg(not(unix))]
fn try_lock(_file: &File, _exclusive: bool) -> std::io::Result<bool> {
    Ok(true)
}

/// The holder of the `flock` on `file`: the process id `/proc/locks` gives for the
/// file's inode (Linux), else unknown.
fn holder(file: &File) -> Writer {
    Writer {
        pid: lock_pid(file),
    }
}

#[cfg(unix)]
fn lock_pid(file: &File) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let inode = file.metadata().ok()?.ino();
    let locks = std::fs::read_to_string("/proc/locks").ok()?;
    // "1: FLOCK  ADVISORY  WRITE 4321 fd:01:131 0 EOF"; waiting locks have "->" after the
    // number.
    locks.lines().find_map(|line| {
        let fields: Vec<&str> = line.split_whitespace().collect();
        match fields.as_slice() {
            [_, "FLOCK", _, _, pid, id, ..]
                if id.rsplit(':').next() == Some(&inode.to_string()) =>
            {
                pid.parse().ok()
            }
            _ => None,
        }
    })
}

#[cfg(not(unix))]
fn lock_pid(_file: &File) -> Option<u32> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_with_the_holders_pid() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        std::fs::write(&path, b"kept").unwrap();
        assert_eq!(writer_of(&path), None);
        let lock = WriteLock::acquire(&path).unwrap();
        // The bytes are left alone; the lock is the file's, also within one process.
        assert_eq!(std::fs::read(&path).unwrap(), b"kept");
        let ours = Some(std::process::id());
        assert_eq!(writer_of(&path), Some(Writer { pid: ours }));
        let e = WriteLock::acquire(&path).unwrap_err().to_string();
        assert!(
            e.contains(&format!(
                "is being written by process {}",
                std::process::id()
            )),
            "{e}"
        );
        drop(lock);
        assert_eq!(writer_of(&path), None);
        WriteLock::acquire(&path).unwrap();
    }
}
