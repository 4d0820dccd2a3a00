//! The writer thread: the engine steps on the main thread while this thread encodes,
//! compresses and writes, so a slow disk never stalls the simulation, and flushes every few
//! seconds so that a killed run loses at most the last few seconds.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, RecvTimeoutError, SyncSender};
use std::sync::Mutex;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use chute_formats::{
    Checkpoint, Compression, ContactFrame, EnergySample, FormatError, ParticleFrame, RunEnd,
    RunHeader, TrajectoryWriter, WriterOptions,
};

/// One message for the file.
#[derive(Debug)]
pub enum Record {
    /// A particle frame.
    Particles(ParticleFrame),
    /// A contact frame.
    Contacts(ContactFrame),
    /// A kinetic-energy sample.
    Energy(EnergySample),
    /// A checkpoint.
    Checkpoint(Box<Checkpoint>),
    /// The last message of the part.
    End(Box<RunEnd>),
}

/// Frames queued between the engine and the disk. A frame of 10⁵ particles is about 5 MB,
/// so the queue holds at most some tens of MB while letting the engine run ahead of a
/// momentarily slow disk.
const QUEUE_DEPTH: usize = 8;

/// A file being written by a background thread.
pub struct StreamWriter {
    sender: Option<SyncSender<Record>>,
    /// Behind a lock so that [`StreamWriter::send`] (by shared reference) can join a thread
    /// that stopped and return its error.
    thread: Mutex<Option<JoinHandle<Result<(), FormatError>>>>,
    path: PathBuf,
}

impl StreamWriter {
    /// Creates `path`, writes `header`, and starts the thread, which flushes at least every
    /// `flush_every`.
    pub fn create(
        path: &Path,
        header: &RunHeader,
        compression: Compression,
        chunk_size: u64,
        flush_every: Duration,
    ) -> Result<StreamWriter, FormatError> {
        let mut writer = TrajectoryWriter::create(
            path,
            header,
            WriterOptions {
                compression,
                chunk_size,
            },
        )?;
        // The header reaches the disk at once: even a run killed in its first seconds
        // leaves a file that says what it was.
        writer.flush()?;
        let (sender, receiver) = sync_channel::<Record>(QUEUE_DEPTH);
        let thread = std::thread::Builder::new()
            .name("chute-writer".into())
            .spawn(move || {
                let mut last_flush = Instant::now();
                let mut dirty = false;
                loop {
                    match receiver.recv_timeout(flush_every) {
                        Ok(record) => {
                            match &record {
                                Record::Particles(f) => writer.write_particles(f)?,
                                Record::Contacts(c) => writer.write_contacts(c)?,
                                Record::Energy(e) => writer.write_energy(e)?,
                                Record::Checkpoint(c) => writer.write_checkpoint(c)?,
                                Record::End(e) => writer.write_run_end(e)?,
                            }
                            dirty = true;
                            // A checkpoint is flushed at once: it is what a resume needs.
                            if matches!(record, Record::Checkpoint(_))
                                || last_flush.elapsed() >= flush_every
                            {
                                writer.flush()?;
                                last_flush = Instant::now();
                                dirty = false;
                            }
                        }
                        Err(RecvTimeoutError::Timeout) => {
                            if dirty {
                                writer.flush()?;
                                dirty = false;
                            }
                            last_flush = Instant::now();
                        }
                        Err(RecvTimeoutError::Disconnected) => return writer.finish(),
                    }
                }
            })
            .map_err(|source| FormatError::Io {
                path: path.to_path_buf(),
                offset: 0,
                source,
            })?;
        Ok(StreamWriter {
            sender: Some(sender),
            thread: Mutex::new(Some(thread)),
            path: path.to_path_buf(),
        })
    }

    /// Queues a record. Fails only when the thread has stopped on an error, and then
    /// returns that error (a full disk, say), so that the run reports the cause.
    pub fn send(&self, record: Record) -> Result<(), FormatError> {
        match &self.sender {
            Some(s) if s.send(record).is_ok() => Ok(()),
            _ => match self.join() {
                Err(e) => Err(e),
                Ok(()) => Err(FormatError::InvalidInput {
                    path: self.path.clone(),
                    what: "the writer thread has already finished the file".into(),
                }),
            },
        }
    }

    /// Closes the queue and waits for the thread to write the summary and the index.
    pub fn finish(mut self) -> Result<(), FormatError> {
        self.sender = None;
        self.join()
    }

    /// Waits for the thread (once; later calls find it gone) and returns how it ended.
    fn join(&self) -> Result<(), FormatError> {
        let thread = self.thread.lock().map(|mut t| t.take()).unwrap_or(None);
        match thread {
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(FormatError::InvalidInput {
                    path: self.path.clone(),
                    what: "the writer thread panicked".into(),
                })
            }),
            None => Ok(()),
        }
    }
}

impl Drop for StreamWriter {
    fn drop(&mut self) {
        // A run that unwinds still leaves a finished file.
        self.sender = None;
        let _ = self.join();
    }
}
