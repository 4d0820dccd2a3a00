//! The error type of every fallible operation of this crate.

use std::path::PathBuf;

/// Why reading or writing a trajectory file failed. Errors about a file name the file and,
/// where one exists, the byte offset of the record at fault, so a corrupt file can be
/// inspected with a hex dump.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    /// Another process is writing the file (it holds the file's write lock).
    #[error("{path}: is being written by {writer} (one writer per file): wait for it to end or stop it, or write elsewhere", path = .path.display())]
    Locked {
        /// The file.
        path: PathBuf,
        /// Who holds its lock.
        writer: crate::lock::Writer,
    },
    /// The operating system refused a read or write.
    #[error("{path}: I/O error at byte offset {offset}: {source}", path = .path.display())]
    Io {
        /// File concerned (empty for an in-memory writer).
        path: PathBuf,
        /// Byte offset of the failed access (0 when unknown, as for `open`).
        offset: u64,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The bytes on disk are not a valid trajectory file: bad magic, CRC mismatch, record
    /// cut short or longer than the file, undecodable payload.
    #[error("{path}: corrupt data at byte offset {offset}: {what}", path = .path.display())]
    Corrupt {
        /// File concerned.
        path: PathBuf,
        /// Byte offset of the record at fault.
        offset: u64,
        /// What is wrong, in words.
        what: String,
    },
    /// The file was written by a newer, incompatible major version of the format.
    #[error(
        "{path}: trajectory format version {found_major}.{found_minor} is newer than the \
         supported major version {supported_major}; upgrade chute to read this file",
        path = .path.display()
    )]
    NewerMajorVersion {
        /// File concerned.
        path: PathBuf,
        /// Major version found in the header.
        found_major: u16,
        /// Minor version found in the header.
        found_minor: u16,
        /// Largest major version this reader understands ([`crate::FORMAT_MAJOR`]).
        supported_major: u16,
    },
    /// A readable MCAP file that is not a chute trajectory (no `/header` channel).
    #[error(
        "{path}: no chute header: not a chute trajectory (an MCAP file with channels {topics:?}, written by another tool?)",
        path = .path.display()
    )]
    NotChute {
        /// File concerned.
        path: PathBuf,
        /// Its channel topics.
        topics: Vec<String>,
    },
    /// A message given to the writer, or an argument given to the reader, is invalid.
    #[error("{path}: invalid input: {what}", path = .path.display())]
    InvalidInput {
        /// File being written or read (empty for an in-memory writer).
        path: PathBuf,
        /// What is wrong, naming the message, step and value.
        what: String,
    },
    /// A payload could not be encoded or decoded outside any file (see [`crate::codec`]).
    #[error("{message}: {what}")]
    Payload {
        /// Message type, for example "ParticleFrame".
        message: &'static str,
        /// What went wrong.
        what: String,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP writer error: {source}", path = .path.display())]
    Mcap {
        /// File being written.
        path: PathBuf,
        /// Underlying error.
        source: mcap::McapError,
    },
}
