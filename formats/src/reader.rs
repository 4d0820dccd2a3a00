//! Trajectory reader: frames of one channel in a time window, read lazily chunk by chunk
//! with the MCAP chunk and message indexes; files without a summary (killed runs) are
//! scanned and every complete chunk recovered.

use std::collections::HashMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::codec::{self, MessageKind, MESSAGE_ENCODING};
use crate::error::FormatError;
use crate::messages::{
    Checkpoint, ContactFrame, EnergySample, ParticleFrame, RunEnd, RunHeader, FORMAT_MAJOR,
};
use crate::records::{self, op, Cursor, FOOTER_RECORD, MAGIC, MESSAGE_OVERHEAD, RECORD_PREFIX};

/// Largest uncompressed chunk accepted: one maximal message plus a chunk's worth of others.
const MAX_CHUNK_BYTES: u64 = codec::MAX_MESSAGE_BYTES as u64 + (1 << 30);
/// Decompression buffers start at most this large and grow with the data actually produced,
/// so a hostile size field costs nothing until the bytes exist.
const INITIAL_CHUNK_CAPACITY: u64 = 8 << 20;

/// An inclusive window of simulated time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeWindow {
    /// Earliest time selected.
    pub t_min: f64,
    /// Latest time selected.
    pub t_max: f64,
}

impl TimeWindow {
    /// Every time.
    pub const ALL: TimeWindow = TimeWindow {
        t_min: f64::NEG_INFINITY,
        t_max: f64::INFINITY,
    };

    /// The window [t_min, t_max], both ends included.
    pub fn new(t_min: f64, t_max: f64) -> Self {
        TimeWindow { t_min, t_max }
    }

    /// Log-time bounds in ns. Selection compares round(t · 10⁹), the log time the writer
    /// stored, so a frame written at exactly `t_min` or `t_max` is always included.
    fn log_time_bounds(&self, path: &Path) -> Result<(u64, u64), FormatError> {
        if self.t_min.is_nan() || self.t_max.is_nan() || self.t_min > self.t_max {
            return Err(FormatError::InvalidInput {
                path: path.to_path_buf(),
                what: format!(
                    "time window [{}, {}] is empty or not a number; t_min must be <= t_max",
                    self.t_min, self.t_max
                ),
            });
        }
        // `as` saturates: -inf and negative times give 0, +inf gives u64::MAX.
        Ok((
            (self.t_min * 1e9).round() as u64,
            (self.t_max * 1e9).round() as u64,
        ))
    }
}

/// What a scan of a file without summary recovered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoveryReport {
    /// Complete chunks recovered.
    pub complete_chunks: u64,
    /// Messages in them (all channels).
    pub messages: u64,
    /// Bytes after the last complete record (an unfinished chunk), which are lost.
    pub bytes_lost: u64,
    /// One line for the user saying what happened and what was lost.
    pub warning: String,
    /// The process still writing the file, when one holds its write lock: the file is
    /// unfinished, not cut short by a kill.
    pub writer: Option<crate::lock::Writer>,
}

/// Statistics of one channel of a file.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Channel topic (see [`crate::channels`]).
    pub topic: String,
    /// Number of messages.
    pub message_count: u64,
    /// Simulated time of the first message (0 when there is none).
    pub first_time: f64,
    /// Simulated time of the last message (0 when there is none).
    pub last_time: f64,
    /// Payload bytes of all its messages (uncompressed).
    pub bytes: u64,
}

/// Location of a chunk record in the file.
#[derive(Debug, Clone, Copy)]
struct ChunkLocation {
    /// Offset of the record's opcode.
    offset: u64,
    /// Length of the record body.
    body_len: u64,
}

/// One message: where it is and when.
#[derive(Debug, Clone, Copy)]
struct MessageRef {
    chunk: usize,
    /// Offset of the Message record within the uncompressed chunk.
    offset: u64,
    log_time: u64,
    payload_len: u64,
}

#[derive(Debug)]
struct ChannelIndex {
    id: u16,
    topic: String,
    /// Messages in file order (which is time order: the writer refuses time going back).
    messages: Vec<MessageRef>,
}

/// An open trajectory file. Reads are positional, so one reader serves many threads.
#[derive(Debug)]
pub struct TrajectoryReader {
    path: PathBuf,
    file: File,
    size: u64,
    header: RunHeader,
    recovery: Option<RecoveryReport>,
    chunks: Vec<ChunkLocation>,
    channels: Vec<ChannelIndex>,
}

/// Reads `len` bytes at `offset`, refusing ranges past the end of the file before
/// allocating anything.
fn read_at(
    file: &File,
    path: &Path,
    size: u64,
    offset: u64,
    len: u64,
) -> Result<Vec<u8>, FormatError> {
    let end = offset.checked_add(len).filter(|&e| e <= size);
    if end.is_none() {
        return Err(corrupt(
            path,
            offset,
            format!("a record of {len} bytes runs past the end of the file ({size} bytes)"),
        ));
    }
    let mut buf = vec![0u8; len as usize];
    read_exact_at(file, &mut buf, offset).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        offset,
        source,
    })?;
    Ok(buf)
}

#[cfg(unix)]
fn read_exact_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, offset)
}

#[cfg(windows)]
fn read_exact_at(file: &File, mut buf: &mut [u8], mut offset: u64) -> std::io::Result<()> {
    while !buf.is_empty() {
        match std::os::windows::fs::FileExt::seek_read(file, buf, offset)? {
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => {
                buf = &mut buf[n..];
                offset += n as u64;
            }
        }
    }
    Ok(())
}

fn corrupt(path: &Path, offset: u64, what: impl Into<String>) -> FormatError {
    FormatError::Corrupt {
        path: path.to_path_buf(),
        offset,
        what: what.into(),
    }
}

/// Decompresses a chunk record body (at file `offset`) and checks size and CRC.
fn decompress_chunk(path: &Path, offset: u64, body: &[u8]) -> Result<Vec<u8>, FormatError> {
    let chunk = records::parse_chunk(body)
        .map_err(|e| corrupt(path, offset, format!("chunk header: {e}")))?;
    if chunk.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(corrupt(
            path,
            offset,
            format!(
                "chunk claims {} uncompressed bytes, more than the limit {MAX_CHUNK_BYTES}",
                chunk.uncompressed_size
            ),
        ));
    }
    let expected = chunk.uncompressed_size;
    let data = match chunk.compression.as_str() {
        "" => chunk.records.to_vec(),
        "zstd" | "lz4" => {
            let mut out = Vec::with_capacity(expected.min(INITIAL_CHUNK_CAPACITY) as usize);
            let result = if chunk.compression == "zstd" {
                zstd::stream::read::Decoder::with_buffer(chunk.records)
                    .and_then(|d| d.take(expected + 1).read_to_end(&mut out))
            } else {
                lz4::Decoder::new(chunk.records)
                    .and_then(|d| d.take(expected + 1).read_to_end(&mut out))
            };
            result.map_err(|e| {
                corrupt(
                    path,
                    offset,
                    format!(
                        "{} decompression of the chunk failed: {e}",
                        chunk.compression
                    ),
                )
            })?;
            out
        }
        other => {
            return Err(corrupt(
                path,
                offset,
                format!("unknown chunk compression {other:?}"),
            ));
        }
    };
    if data.len() as u64 != expected {
        return Err(corrupt(
            path,
            offset,
            format!(
                "chunk holds {} uncompressed bytes, its header says {expected}",
                data.len()
            ),
        ));
    }
    // A CRC of 0 means "not computed" in MCAP.
    if chunk.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&data);
        if crc != chunk.uncompressed_crc {
            return Err(corrupt(
                path,
                offset,
                format!(
                    "chunk CRC mismatch (stored {:#010x}, computed {crc:#010x}): the chunk is damaged",
                    chunk.uncompressed_crc
                ),
            ));
        }
    }
    Ok(data)
}

/// The payload of the Message record at `offset` of an uncompressed chunk.
fn message_in_chunk(chunk: &[u8], offset: u64, channel_id: u16) -> Result<&[u8], String> {
    let start = usize::try_from(offset).ok().filter(|&o| o <= chunk.len());
    let Some(start) = start else {
        return Err(format!(
            "message offset {offset} is past the chunk end ({} bytes)",
            chunk.len()
        ));
    };
    let mut c = Cursor::new(&chunk[start..]);
    let (opcode, body) = c.record()?;
    if opcode != op::MESSAGE {
        return Err(format!(
            "record at chunk byte {offset} has opcode {opcode:#04x}, not a message"
        ));
    }
    let m = records::parse_message(body)?;
    if m.channel_id != channel_id {
        return Err(format!(
            "message at chunk byte {offset} is on channel {}, the index says {channel_id}",
            m.channel_id
        ));
    }
    Ok(m.data)
}

/// Reads the first message of the header channel, refusing a newer major version before
/// decoding the rest of it.
fn read_header(
    file: &File,
    path: &Path,
    size: u64,
    index: &Index,
) -> Result<RunHeader, FormatError> {
    let first = index
        .channels
        .iter()
        .find(|c| c.topic == codec::HEADER.topic)
        .and_then(|c| c.messages.first().map(|m| (c.id, *m)));
    let Some((channel_id, m)) = first else {
        // A valid MCAP file of another tool has no header channel at all.
        if index
            .channels
            .iter()
            .all(|c| c.topic != codec::HEADER.topic)
        {
            return Err(FormatError::NotChute {
                path: path.to_path_buf(),
                topics: index.channels.iter().map(|c| c.topic.clone()).collect(),
            });
        }
        return Err(corrupt(path, 0, "the file has no run header message"));
    };
    let loc = index.chunks[m.chunk];
    let chunk = load_chunk(file, path, size, loc)?;
    let at = loc.offset;
    let payload = message_in_chunk(&chunk, m.offset, channel_id)
        .map_err(|e| corrupt(path, at, format!("run header: {e}")))?;
    let Some((major, minor)) = codec::header_version(payload) else {
        return Err(corrupt(
            path,
            at,
            "run header is shorter than its version fields",
        ));
    };
    if major > FORMAT_MAJOR {
        return Err(FormatError::NewerMajorVersion {
            path: path.to_path_buf(),
            found_major: major,
            found_minor: minor,
            supported_major: FORMAT_MAJOR,
        });
    }
    codec::decode_header(payload).map_err(|e| corrupt(path, at, format!("run header: {e}")))
}

/// Reads, decompresses and checks one chunk.
fn load_chunk(
    file: &File,
    path: &Path,
    size: u64,
    loc: ChunkLocation,
) -> Result<Vec<u8>, FormatError> {
    let prefix = read_at(file, path, size, loc.offset, RECORD_PREFIX)?;
    let body_len = u64::from_le_bytes(prefix[1..9].try_into().expect("8 bytes"));
    if prefix[0] != op::CHUNK || body_len != loc.body_len {
        return Err(corrupt(
            path,
            loc.offset,
            format!(
                "expected a chunk record of {} bytes (from the chunk index), found opcode {:#04x} with length {body_len}",
                loc.body_len, prefix[0]
            ),
        ));
    }
    let body = read_at(file, path, size, loc.offset + RECORD_PREFIX, body_len)?;
    decompress_chunk(path, loc.offset, &body)
}

/// Indexes built while opening: chunks, channels, and what recovery found.
struct Index {
    chunks: Vec<ChunkLocation>,
    channels: Vec<ChannelIndex>,
    recovery: Option<RecoveryReport>,
}

impl TrajectoryReader {
    /// Opens a trajectory file and reads its header. A file without summary (the writer was
    /// killed) is scanned; see [`TrajectoryReader::recovery`].
    pub fn open(path: &Path) -> Result<Self, FormatError> {
        // Checked before opening: opening a FIFO waits for a writer.
        let meta = std::fs::metadata(path).map_err(|source| FormatError::Io {
            path: path.to_path_buf(),
            offset: 0,
            source,
        })?;
        if !meta.is_file() {
            // A FIFO or a device has no size and no random access: every valid file read
            // through one looked like "not an MCAP file".
            return Err(FormatError::InvalidInput {
                path: path.to_path_buf(),
                what: "not a regular file (a pipe, device or folder): a trajectory is read at random offsets from its index; copy it to a file first".into(),
            });
        }
        let file = File::open(path).map_err(|source| FormatError::Io {
            path: path.to_path_buf(),
            offset: 0,
            source,
        })?;
        let size = file
            .metadata()
            .map_err(|source| FormatError::Io {
                path: path.to_path_buf(),
                offset: 0,
                source,
            })?
            .len();
        if size < MAGIC.len() as u64 || read_at(&file, path, size, 0, MAGIC.len() as u64)? != MAGIC
        {
            return Err(corrupt(
                path,
                0,
                "not an MCAP file (the magic bytes are missing)",
            ));
        }
        let index = match Self::footer(&file, path, size)? {
            Some(footer) if footer.summary_start != 0 => {
                Self::index_from_summary(&file, path, size, &footer)?
            }
            _ => Self::scan(&file, path, size)?,
        };
        let header = read_header(&file, path, size, &index)?;
        Ok(TrajectoryReader {
            path: path.to_path_buf(),
            file,
            size,
            header,
            recovery: index.recovery,
            chunks: index.chunks,
            channels: index.channels,
        })
    }

    /// The footer, if the file ends with one (a finished file).
    fn footer(file: &File, path: &Path, size: u64) -> Result<Option<records::Footer>, FormatError> {
        let tail = FOOTER_RECORD + MAGIC.len() as u64;
        if size < MAGIC.len() as u64 + tail {
            return Ok(None);
        }
        let bytes = read_at(file, path, size, size - tail, tail)?;
        if &bytes[FOOTER_RECORD as usize..] != MAGIC {
            return Ok(None);
        }
        let footer_offset = size - tail;
        let mut c = Cursor::new(&bytes[..FOOTER_RECORD as usize]);
        let (opcode, body) = c.record().map_err(|e| corrupt(path, footer_offset, e))?;
        if opcode != op::FOOTER {
            return Err(corrupt(
                path,
                footer_offset,
                "the file ends with the MCAP magic but no footer record",
            ));
        }
        records::parse_footer(body)
            .map(Some)
            .map_err(|e| corrupt(path, footer_offset, format!("footer: {e}")))
    }

    fn index_from_summary(
        file: &File,
        path: &Path,
        size: u64,
        footer: &records::Footer,
    ) -> Result<Index, FormatError> {
        let footer_offset = size - FOOTER_RECORD - MAGIC.len() as u64;
        let start = footer.summary_start;
        if start < MAGIC.len() as u64 || start > footer_offset {
            return Err(corrupt(
                path,
                footer_offset,
                format!("footer points to a summary at byte {start}, outside the file"),
            ));
        }
        let summary = read_at(file, path, size, start, footer_offset - start)?;
        if footer.summary_crc != 0 {
            // The CRC covers the summary and the footer up to its summary_offset_start field.
            let footer_head = read_at(file, path, size, footer_offset, FOOTER_RECORD - 4)?;
            let mut h = crc32fast::Hasher::new();
            h.update(&summary);
            h.update(&footer_head);
            if h.finalize() != footer.summary_crc {
                return Err(corrupt(
                    path,
                    start,
                    "summary section CRC mismatch: the file index is damaged",
                ));
            }
        }
        let mut channels: Vec<ChannelIndex> = Vec::new();
        let mut chunk_indexes = Vec::new();
        let mut c = Cursor::new(&summary);
        while c.remaining() > 0 {
            let at = start + (summary.len() - c.remaining()) as u64;
            let (opcode, body) = c
                .record()
                .map_err(|e| corrupt(path, at, format!("summary record: {e}")))?;
            match opcode {
                op::CHANNEL => {
                    let ch = records::parse_channel(body)
                        .map_err(|e| corrupt(path, at, format!("channel record: {e}")))?;
                    add_channel(&mut channels, ch, path, at)?;
                }
                op::CHUNK_INDEX => {
                    let ci = records::parse_chunk_index(body)
                        .map_err(|e| corrupt(path, at, format!("chunk index record: {e}")))?;
                    chunk_indexes.push((at, ci));
                }
                _ => {}
            }
        }
        let mut chunks = Vec::with_capacity(chunk_indexes.len());
        for (at, ci) in chunk_indexes {
            let chunk = chunks.len();
            let chunk_end = ci.chunk_start_offset.checked_add(ci.chunk_length);
            let index_end = chunk_end.and_then(|e| e.checked_add(ci.message_index_length));
            if ci.chunk_length < RECORD_PREFIX || index_end.is_none_or(|e| e > start) {
                return Err(corrupt(
                    path,
                    at,
                    format!(
                        "chunk index points to bytes {}..{} (+{} of message index), outside the data section",
                        ci.chunk_start_offset,
                        ci.chunk_start_offset.saturating_add(ci.chunk_length),
                        ci.message_index_length
                    ),
                ));
            }
            chunks.push(ChunkLocation {
                offset: ci.chunk_start_offset,
                body_len: ci.chunk_length - RECORD_PREFIX,
            });
            let index_offset = ci.chunk_start_offset + ci.chunk_length;
            let block = read_at(file, path, size, index_offset, ci.message_index_length)?;
            let mut found: Vec<(u16, u64, u64)> = Vec::new();
            let mut c = Cursor::new(&block);
            while c.remaining() > 0 {
                let rec_at = index_offset + (block.len() - c.remaining()) as u64;
                let (opcode, body) = c
                    .record()
                    .map_err(|e| corrupt(path, rec_at, format!("message index: {e}")))?;
                if opcode != op::MESSAGE_INDEX {
                    continue;
                }
                let (channel_id, entries) = records::parse_message_index(body)
                    .map_err(|e| corrupt(path, rec_at, format!("message index: {e}")))?;
                found.extend(entries.into_iter().map(|(t, o)| (channel_id, t, o)));
            }
            push_messages(
                &mut channels,
                chunk,
                found,
                ci.uncompressed_size,
                path,
                index_offset,
            )?;
        }
        Ok(Index {
            chunks,
            channels,
            recovery: None,
        })
    }

    /// Scans a file without summary record by record, indexing every complete chunk.
    fn scan(file: &File, path: &Path, size: u64) -> Result<Index, FormatError> {
        let mut channels: Vec<ChannelIndex> = Vec::new();
        let mut chunks = Vec::new();
        let mut messages = 0u64;
        let mut offset = MAGIC.len() as u64;
        // Offset where the intact data ends; everything after it is lost.
        let mut intact_end = offset;
        while size - offset >= RECORD_PREFIX {
            let prefix = read_at(file, path, size, offset, RECORD_PREFIX)?;
            let opcode = prefix[0];
            let body_len = u64::from_le_bytes(prefix[1..9].try_into().expect("8 bytes"));
            if body_len > size - offset - RECORD_PREFIX {
                // An unfinished record: a chunk still carries its placeholder length.
                break;
            }
            let body_offset = offset + RECORD_PREFIX;
            match opcode {
                op::CHUNK => {
                    let body = read_at(file, path, size, body_offset, body_len)?;
                    let data = decompress_chunk(path, offset, &body)?;
                    let chunk = chunks.len();
                    chunks.push(ChunkLocation { offset, body_len });
                    let mut found = Vec::new();
                    let mut c = Cursor::new(&data);
                    while c.remaining() > 0 {
                        let rec = (data.len() - c.remaining()) as u64;
                        let (rop, rbody) = c.record().map_err(|e| {
                            corrupt(
                                path,
                                offset,
                                format!("record at byte {rec} of the chunk: {e}"),
                            )
                        })?;
                        match rop {
                            op::CHANNEL => {
                                let ch = records::parse_channel(rbody).map_err(|e| {
                                    corrupt(
                                        path,
                                        offset,
                                        format!("channel record at byte {rec} of the chunk: {e}"),
                                    )
                                })?;
                                add_channel(&mut channels, ch, path, offset)?;
                            }
                            op::MESSAGE => {
                                let m = records::parse_message(rbody).map_err(|e| {
                                    corrupt(
                                        path,
                                        offset,
                                        format!("message at byte {rec} of the chunk: {e}"),
                                    )
                                })?;
                                found.push((m.channel_id, m.log_time, rec));
                            }
                            _ => {}
                        }
                    }
                    messages += found.len() as u64;
                    push_messages(&mut channels, chunk, found, data.len() as u64, path, offset)?;
                }
                op::DATA_END => {
                    intact_end = size;
                    break;
                }
                _ => {}
            }
            offset = body_offset + body_len;
            intact_end = offset;
        }
        if chunks.is_empty() {
            return Err(corrupt(
                path,
                MAGIC.len() as u64,
                "no complete chunk: the writer stopped before its first flush, nothing is recoverable",
            ));
        }
        let bytes_lost = size - intact_end;
        let last_time = channels
            .iter()
            .filter_map(|c| c.messages.last())
            .map(|m| m.log_time)
            .max()
            .unwrap_or(0) as f64
            / 1e9;
        let lost = if bytes_lost == 0 {
            "no data was lost, only the index".to_string()
        } else {
            format!("lost the last {bytes_lost} bytes (from byte offset {intact_end}, an unfinished chunk)")
        };
        let writer = crate::lock::writer_of(path);
        let why = match writer {
            Some(w) => format!("it is still being written by {w}"),
            None => "the writing process did not finish".to_string(),
        };
        let warning = format!(
            "{}: no summary ({why}); recovered {} complete chunks with \
             {messages} messages up to t = {last_time}; {lost}",
            path.display(),
            chunks.len()
        );
        Ok(Index {
            recovery: Some(RecoveryReport {
                complete_chunks: chunks.len() as u64,
                messages,
                bytes_lost,
                warning,
                writer,
            }),
            chunks,
            channels,
        })
    }

    fn channel(&self, topic: &str) -> Option<&ChannelIndex> {
        self.channels.iter().find(|c| c.topic == topic)
    }

    /// Path the reader was opened with.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The run header.
    pub fn header(&self) -> &RunHeader {
        &self.header
    }

    /// Some when the file had no summary (killed run): what was recovered and what was lost.
    pub fn recovery(&self) -> Option<&RecoveryReport> {
        self.recovery.as_ref()
    }

    /// Message statistics of every channel in the file.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        self.channels
            .iter()
            .map(|c| ChannelInfo {
                topic: c.topic.clone(),
                message_count: c.messages.len() as u64,
                first_time: c.messages.first().map_or(0.0, |m| m.log_time as f64 / 1e9),
                last_time: c.messages.last().map_or(0.0, |m| m.log_time as f64 / 1e9),
                bytes: c.messages.iter().map(|m| m.payload_len).sum(),
            })
            .collect()
    }

    /// The messages of `kind` in the window, every `stride`-th one from the `skip`-th (0: the
    /// first).
    fn select<T>(
        &self,
        kind: &'static MessageKind,
        decode: fn(&[u8]) -> Result<T, FormatError>,
        window: TimeWindow,
        (skip, stride): (usize, usize),
    ) -> Result<Messages<'_, T>, FormatError> {
        if stride == 0 {
            return Err(FormatError::InvalidInput {
                path: self.path.clone(),
                what: format!("stride = 0 for {}; use 1 to read every frame", kind.topic),
            });
        }
        let (channel_id, selected) = match self.channel(kind.topic) {
            Some(c) => (
                c.id,
                self.in_window(c, window)?
                    .skip(skip)
                    .step_by(stride)
                    .copied()
                    .collect(),
            ),
            None => (0, Vec::new()),
        };
        Ok(Messages {
            reader: self,
            kind,
            channel_id,
            selected: selected.into_iter(),
            cached: None,
            failed: false,
            decode,
        })
    }

    /// The index entries of channel `c` with time in `window`.
    fn in_window<'a>(
        &self,
        c: &'a ChannelIndex,
        window: TimeWindow,
    ) -> Result<impl Iterator<Item = &'a MessageRef> + 'a, FormatError> {
        let (lo, hi) = window.log_time_bounds(&self.path)?;
        Ok(c.messages
            .iter()
            .filter(move |m| (lo..=hi).contains(&m.log_time)))
    }

    /// The number of particle frames with time in `window`, from the index (nothing is
    /// decoded).
    pub fn particle_frame_count(&self, window: TimeWindow) -> Result<usize, FormatError> {
        match self.channel(codec::PARTICLES.topic) {
            Some(c) => Ok(self.in_window(c, window)?.count()),
            None => Ok(0),
        }
    }

    /// Particle frames with time in `window`, every `stride`-th from the first in the window.
    /// Only chunks holding a selected frame are read; other channels are never decoded.
    pub fn particle_frames(
        &self,
        window: TimeWindow,
        stride: usize,
    ) -> Result<impl Iterator<Item = Result<ParticleFrame, FormatError>> + Send + '_, FormatError>
    {
        self.particle_frames_from(window, 0, stride)
    }

    /// Particle frames with time in `window`, every `stride`-th from the `skip`-th in the
    /// window: the part of a run that continues another continues its stride pattern.
    pub fn particle_frames_from(
        &self,
        window: TimeWindow,
        skip: usize,
        stride: usize,
    ) -> Result<impl Iterator<Item = Result<ParticleFrame, FormatError>> + Send + '_, FormatError>
    {
        self.select(
            &codec::PARTICLES,
            codec::decode_particles,
            window,
            (skip, stride),
        )
    }

    /// Contact frames with time in `window`, every `stride`-th from the first in the window.
    pub fn contact_frames(
        &self,
        window: TimeWindow,
        stride: usize,
    ) -> Result<impl Iterator<Item = Result<ContactFrame, FormatError>> + Send + '_, FormatError>
    {
        self.contact_frames_from(window, 0, stride)
    }

    /// Contact frames with time in `window`, every `stride`-th from the `skip`-th.
    pub fn contact_frames_from(
        &self,
        window: TimeWindow,
        skip: usize,
        stride: usize,
    ) -> Result<impl Iterator<Item = Result<ContactFrame, FormatError>> + Send + '_, FormatError>
    {
        self.select(
            &codec::CONTACTS,
            codec::decode_contacts,
            window,
            (skip, stride),
        )
    }

    /// Every kinetic-energy sample, in time order.
    pub fn energy(&self) -> Result<Vec<EnergySample>, FormatError> {
        self.select(
            &codec::ENERGY,
            codec::decode_energy,
            TimeWindow::ALL,
            (0, 1),
        )?
        .collect()
    }

    /// The last message of `kind`, if any.
    fn last<T>(
        &self,
        kind: &'static MessageKind,
        decode: fn(&[u8]) -> Result<T, FormatError>,
    ) -> Result<Option<T>, FormatError> {
        let mut all = self.select(kind, decode, TimeWindow::ALL, (0, 1))?;
        match all.selected.next_back() {
            Some(last) => {
                all.selected = vec![last].into_iter();
                all.next().transpose()
            }
            None => Ok(None),
        }
    }

    /// The last checkpoint of the file, if any.
    pub fn last_checkpoint(&self) -> Result<Option<Checkpoint>, FormatError> {
        self.last(&codec::CHECKPOINT, codec::decode_checkpoint)
    }

    /// The end-of-run record; `None` for a run that did not end cleanly.
    pub fn run_end(&self) -> Result<Option<RunEnd>, FormatError> {
        self.last(&codec::RUN_END, codec::decode_run_end)
    }

    /// Size of the file in bytes.
    pub fn file_size(&self) -> u64 {
        self.size
    }

    /// Reads every chunk, checking its length, decompression and CRC, and every message
    /// record the index points to: what [`TrajectoryReader::open`] (which reads the index
    /// only) cannot see, such as flipped bytes or a zeroed block inside the data.
    pub fn verify(&self) -> Verification {
        // The indexed messages of each chunk, and the latest time in it.
        let mut by_chunk: Vec<Vec<(&ChannelIndex, u64)>> = vec![Vec::new(); self.chunks.len()];
        let mut latest: Vec<Option<u64>> = vec![None; self.chunks.len()];
        for c in &self.channels {
            for m in &c.messages {
                by_chunk[m.chunk].push((c, m.offset));
                latest[m.chunk] = latest[m.chunk].max(Some(m.log_time));
            }
        }
        let mut sound_bytes = MAGIC.len() as u64;
        let mut sound_until: Option<u64> = None;
        for (k, &loc) in self.chunks.iter().enumerate() {
            let checked = load_chunk(&self.file, &self.path, self.size, loc).and_then(|chunk| {
                by_chunk[k].iter().try_for_each(|&(c, offset)| {
                    message_in_chunk(&chunk, offset, c.id)
                        .map(|_| ())
                        .map_err(|e| corrupt(&self.path, loc.offset, format!("{}: {e}", c.topic)))
                })
            });
            if let Err(e) = checked {
                return Verification {
                    chunks: self.chunks.len() as u64,
                    sound_chunks: k as u64,
                    sound_bytes: loc.offset,
                    sound_until: sound_until.map(|t| t as f64 / 1e9),
                    error: Some(e.to_string()),
                };
            }
            sound_bytes = loc.offset + RECORD_PREFIX + loc.body_len;
            sound_until = sound_until.max(latest[k]);
        }
        Verification {
            chunks: self.chunks.len() as u64,
            sound_chunks: self.chunks.len() as u64,
            sound_bytes,
            sound_until: sound_until.map(|t| t as f64 / 1e9),
            error: None,
        }
    }
}

/// What [`TrajectoryReader::verify`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    /// Chunks in the file.
    pub chunks: u64,
    /// Chunks read and checked before the first damaged one (all of them when sound).
    pub sound_chunks: u64,
    /// Bytes from the start of the file to the end of the last sound chunk.
    pub sound_bytes: u64,
    /// Latest message time in the sound chunks.
    pub sound_until: Option<f64>,
    /// The first damage found (naming file and offset); `None` when every chunk is sound.
    pub error: Option<String>,
}

/// Registers a channel record, refusing payload encodings this reader cannot decode.
fn add_channel(
    channels: &mut Vec<ChannelIndex>,
    ch: records::ChannelRecord,
    path: &Path,
    at: u64,
) -> Result<(), FormatError> {
    if channels.iter().any(|c| c.id == ch.id) {
        return Ok(());
    }
    if codec::ALL_KINDS.iter().any(|k| k.topic == ch.topic)
        && ch.message_encoding != MESSAGE_ENCODING
    {
        return Err(corrupt(
            path,
            at,
            format!(
                "channel {} has message encoding {:?}, expected {MESSAGE_ENCODING:?}",
                ch.topic, ch.message_encoding
            ),
        ));
    }
    channels.push(ChannelIndex {
        id: ch.id,
        topic: ch.topic,
        messages: Vec::new(),
    });
    Ok(())
}

/// Adds the messages of one chunk, given as (channel, log time, offset in chunk), to their
/// channels. Payload sizes follow from the offsets of consecutive records, since all schema
/// and channel records precede the first message.
fn push_messages(
    channels: &mut [ChannelIndex],
    chunk: usize,
    mut found: Vec<(u16, u64, u64)>,
    uncompressed_size: u64,
    path: &Path,
    at: u64,
) -> Result<(), FormatError> {
    found.sort_by_key(|&(_, _, offset)| offset);
    let by_id: HashMap<u16, usize> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| (c.id, i))
        .collect();
    for (k, &(channel_id, log_time, offset)) in found.iter().enumerate() {
        let next = found.get(k + 1).map_or(uncompressed_size, |n| n.2);
        let Some(&ci) = by_id.get(&channel_id) else {
            return Err(corrupt(
                path,
                at,
                format!("message on unknown channel id {channel_id}"),
            ));
        };
        channels[ci].messages.push(MessageRef {
            chunk,
            offset,
            log_time,
            payload_len: next.saturating_sub(offset).saturating_sub(MESSAGE_OVERHEAD),
        });
    }
    Ok(())
}

/// Lazily decoded messages of one channel; keeps the last decompressed chunk, since
/// consecutive frames usually share it.
struct Messages<'a, T> {
    reader: &'a TrajectoryReader,
    kind: &'static MessageKind,
    channel_id: u16,
    selected: std::vec::IntoIter<MessageRef>,
    cached: Option<(usize, Vec<u8>)>,
    /// After an error the iterator ends: later frames of a damaged file are not trusted.
    failed: bool,
    decode: fn(&[u8]) -> Result<T, FormatError>,
}

impl<T> Messages<'_, T> {
    fn decode(&mut self, m: MessageRef) -> Result<T, FormatError> {
        let r = self.reader;
        if self.cached.as_ref().is_none_or(|(c, _)| *c != m.chunk) {
            self.cached = None;
            self.cached = Some((
                m.chunk,
                load_chunk(&r.file, &r.path, r.size, r.chunks[m.chunk])?,
            ));
        }
        let (_, chunk) = self.cached.as_ref().expect("cached above");
        let at = self.reader.chunks[m.chunk].offset;
        let path = &self.reader.path;
        let payload = message_in_chunk(chunk, m.offset, self.channel_id)
            .map_err(|e| corrupt(path, at, format!("{}: {e}", self.kind.type_name)))?;
        (self.decode)(payload).map_err(|e| {
            corrupt(
                path,
                at,
                format!(
                    "message at byte {} of the chunk (t = {} s): {e}",
                    m.offset,
                    m.log_time as f64 / 1e9
                ),
            )
        })
    }
}

impl<T> Iterator for Messages<'_, T> {
    type Item = Result<T, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let m = self.selected.next()?;
        let out = self.decode(m);
        self.failed = out.is_err();
        Some(out)
    }
}
