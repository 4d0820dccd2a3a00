//! Frame sources: where a profile run's frames come from (trajectory files or frames in
//! memory), each particle frame paired with the contact frame of its step.

use std::path::PathBuf;

use chute_formats::{ContactFrame, ParticleFrame, TimeWindow, TrajectoryReader};

use crate::error::CgError;

/// A particle frame with the contact frame of the same step, if one was recorded.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FramePair {
    /// The particles.
    pub particles: ParticleFrame,
    /// The contacts at the same step.
    pub contacts: Option<ContactFrame>,
}

/// A stream of frame pairs.
pub(super) type PairStream<'a> = Box<dyn Iterator<Item = Result<FramePair, CgError>> + Send + 'a>;

/// Somewhere frames come from.
pub(super) trait FrameSource: Sync {
    /// Name for messages (the file path).
    fn name(&self) -> String;
    /// Frames in the window, every `stride`-th particle frame from the `skip`-th
    /// (`selection = (skip, stride)`), each with its contacts when `with_contacts` (and when
    /// recorded).
    fn pairs(
        &self,
        window: TimeWindow,
        selection: (usize, usize),
        with_contacts: bool,
    ) -> Result<PairStream<'_>, CgError>;
    /// The particle frames it has in the window, before any stride.
    fn frames_in(&self, window: TimeWindow) -> Result<usize, CgError>;
    /// Whether it continues the run of the source before it (a later part of one run).
    fn continues_run(&self) -> bool;
    /// Time range of the particle frames, if any.
    fn time_range(&self) -> Option<(f64, f64)>;
    /// Whether contact frames were recorded at all.
    fn has_contacts(&self) -> bool;
    /// Upper bound of the particle frames a pass reads (for the progress bar).
    fn estimated_frames(&self, stride: usize) -> u64;
}

/// For each source, the frames to skip before its first selected one, so that every
/// `stride`-th frame of a run is selected across its parts as in one file: a part continues
/// the pattern of the parts before it (a killed run resumed profiles as the run not killed).
pub(super) fn stride_phases(
    sources: &[&dyn FrameSource],
    window: TimeWindow,
    stride: usize,
) -> Result<Vec<usize>, CgError> {
    let mut given = 0;
    sources
        .iter()
        .map(|source| {
            if !source.continues_run() {
                given = 0;
            }
            let skip = (stride - given % stride) % stride;
            given += source.frames_in(window)?;
            Ok(skip)
        })
        .collect()
}

/// Merges a particle-frame stream with a contact-frame stream by step (both in step order).
struct Paired<P, C: Iterator> {
    particles: P,
    contacts: Option<std::iter::Peekable<C>>,
    /// The file, for the error of a frame out of order.
    name: String,
    /// Step and time of the last particle frame.
    last: Option<(u64, f64)>,
}

impl<P, C> Iterator for Paired<P, C>
where
    P: Iterator<Item = Result<ParticleFrame, CgError>>,
    C: Iterator<Item = Result<ContactFrame, CgError>>,
{
    type Item = Result<FramePair, CgError>;

    fn next(&mut self) -> Option<Self::Item> {
        let particles = match self.particles.next()? {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        // Pairing by step and the steady window assume frames in time order.
        if let Some((step, time)) = self.last {
            if !(particles.step > step && particles.time >= time) {
                return Some(Err(CgError::input(
                    &self.name,
                    format!(
                        "particle frame at step {} (t = {}) follows the frame at step {step} (t = {time}): time goes backwards; the file is damaged",
                        particles.step, particles.time
                    ),
                )));
            }
        }
        self.last = Some((particles.step, particles.time));
        let mut contacts = None;
        if let Some(stream) = self.contacts.as_mut() {
            // Contact frames at steps without a used particle frame are passed over.
            loop {
                match stream.peek() {
                    Some(Ok(c)) if c.step < particles.step => {
                        stream.next();
                    }
                    Some(Ok(c)) if c.step == particles.step => {
                        contacts = stream.next().and_then(Result::ok);
                        break;
                    }
                    Some(Err(_)) => match stream.next() {
                        Some(Err(e)) => return Some(Err(e)),
                        _ => unreachable!("peeked an error"),
                    },
                    _ => break,
                }
            }
        }
        Some(Ok(FramePair {
            particles,
            contacts,
        }))
    }
}

/// One trajectory file opened for reading.
pub(super) struct FileSource {
    /// The file.
    pub path: PathBuf,
    /// Its reader.
    pub reader: TrajectoryReader,
    /// Extra lower time bound: frames already given by the previous part of the same run.
    pub after_time: Option<f64>,
    /// The steady window its run recorded, when it is used.
    pub steady: Option<TimeWindow>,
}

impl FileSource {
    fn channel(&self, topic: &str) -> Option<chute_formats::ChannelInfo> {
        self.reader
            .channels()
            .into_iter()
            .find(|c| c.topic == topic && c.message_count > 0)
    }
}

impl FileSource {
    /// `window` narrowed to what this file gives: after the previous part's frames, within
    /// its run's steady window; `None` when nothing is left.
    fn own_window(&self, mut window: TimeWindow) -> Option<TimeWindow> {
        if let Some(after) = self.after_time {
            window.t_min = window.t_min.max(after);
        }
        if let Some(steady) = self.steady {
            window.t_min = window.t_min.max(steady.t_min);
            window.t_max = window.t_max.min(steady.t_max);
        }
        (window.t_min <= window.t_max).then_some(window)
    }
}

impl FrameSource for FileSource {
    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn pairs(
        &self,
        window: TimeWindow,
        (skip, stride): (usize, usize),
        with_contacts: bool,
    ) -> Result<PairStream<'_>, CgError> {
        let Some(window) = self.own_window(window) else {
            return Ok(Box::new(std::iter::empty()));
        };
        let particles = self
            .reader
            .particle_frames_from(window, skip, stride)?
            .map(|r| r.map_err(CgError::from));
        let contacts = if with_contacts && self.has_contacts() {
            // Contact frames at every particle frame's step: the same stride selects the
            // same steps, so skipped contact frames are never decoded. Otherwise read them
            // all and pair by step.
            let header = self.reader.header();
            let aligned = header.contact_interval == header.particle_interval
                && self
                    .channel(chute_formats::channels::PARTICLES)
                    .zip(self.channel(chute_formats::channels::CONTACTS))
                    .is_some_and(|(p, c)| p.first_time == c.first_time);
            let (skip, stride) = if aligned { (skip, stride) } else { (0, 1) };
            Some(
                self.reader
                    .contact_frames_from(window, skip, stride)?
                    .map(|r| r.map_err(CgError::from))
                    .peekable(),
            )
        } else {
            None
        };
        Ok(Box::new(Paired {
            particles,
            contacts,
            name: self.name(),
            last: None,
        }))
    }

    fn frames_in(&self, window: TimeWindow) -> Result<usize, CgError> {
        match self.own_window(window) {
            Some(window) => Ok(self.reader.particle_frame_count(window)?),
            None => Ok(0),
        }
    }

    fn continues_run(&self) -> bool {
        self.after_time.is_some()
    }

    fn time_range(&self) -> Option<(f64, f64)> {
        self.channel(chute_formats::channels::PARTICLES)
            .map(|c| (c.first_time, c.last_time))
    }

    fn has_contacts(&self) -> bool {
        self.channel(chute_formats::channels::CONTACTS).is_some()
    }

    fn estimated_frames(&self, stride: usize) -> u64 {
        self.channel(chute_formats::channels::PARTICLES)
            .map_or(0, |c| c.message_count.div_ceil(stride as u64))
    }
}

/// Frames held in memory (tests, or callers that generate frames).
pub(super) struct MemorySource<'a> {
    /// The frames, in time order.
    pub frames: &'a [FramePair],
}

impl MemorySource<'_> {
    /// Its frames with time in `window`.
    fn in_window(&self, window: TimeWindow) -> impl Iterator<Item = &FramePair> {
        self.frames
            .iter()
            .filter(move |f| f.particles.time >= window.t_min && f.particles.time <= window.t_max)
    }
}

impl FrameSource for MemorySource<'_> {
    fn name(&self) -> String {
        "frames in memory".to_string()
    }

    fn pairs(
        &self,
        window: TimeWindow,
        (skip, stride): (usize, usize),
        with_contacts: bool,
    ) -> Result<PairStream<'_>, CgError> {
        Ok(Box::new(
            self.in_window(window)
                .skip(skip)
                .step_by(stride)
                .map(move |f| {
                    Ok(FramePair {
                        particles: f.particles.clone(),
                        contacts: if with_contacts {
                            f.contacts.clone()
                        } else {
                            None
                        },
                    })
                }),
        ))
    }

    fn frames_in(&self, window: TimeWindow) -> Result<usize, CgError> {
        Ok(self.in_window(window).count())
    }

    fn continues_run(&self) -> bool {
        false
    }

    fn time_range(&self) -> Option<(f64, f64)> {
        Some((
            self.frames.first()?.particles.time,
            self.frames.last()?.particles.time,
        ))
    }

    fn has_contacts(&self) -> bool {
        self.frames.iter().any(|f| f.contacts.is_some())
    }

    fn estimated_frames(&self, stride: usize) -> u64 {
        (self.frames.len() as u64).div_ceil(stride as u64)
    }
}
