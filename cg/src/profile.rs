//! The profile run: frame sources (trajectory files or frames in memory), the two passes over
//! the frames (rayon over frames, one accumulator per thread), and the time-averaged fields
//! of model.md §5–6.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use chute_formats::{ContactFrame, ParticleFrame, RunHeader, TimeWindow, TrajectoryReader};
use glam::DVec3;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::accumulate::{field::*, mass_elements, Accumulator};
use crate::error::CgError;
use crate::header::SceneInfo;
use crate::kernel::Kernel;
use crate::params::{Grid, KineticDefinition, Params};
use crate::tensor::{symmetric_eigen, SYMMETRIC_PAIRS};

/// A particle frame with the contact frame of the same step, if one was recorded.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FramePair {
    /// The particles.
    pub particles: ParticleFrame,
    /// The contacts at the same step.
    pub contacts: Option<ContactFrame>,
}

/// Fewest grid points of a profile before a warning: below this a profile is a few values.
const MIN_GRID_POINTS: usize = 5;

/// A stream of frame pairs.
type PairStream<'a> = Box<dyn Iterator<Item = Result<FramePair, CgError>> + Send + 'a>;

/// Somewhere frames come from.
trait FrameSource: Sync {
    /// Name for messages (the file path).
    fn name(&self) -> String;
    /// Frames in the window, every `stride`-th particle frame, each with its contacts when
    /// `with_contacts` (and when recorded).
    fn pairs(
        &self,
        window: TimeWindow,
        stride: usize,
        with_contacts: bool,
    ) -> Result<PairStream<'_>, CgError>;
    /// Time range of the particle frames, if any.
    fn time_range(&self) -> Option<(f64, f64)>;
    /// Whether contact frames were recorded at all.
    fn has_contacts(&self) -> bool;
    /// Upper bound of the particle frames a pass reads (for the progress bar).
    fn estimated_frames(&self, stride: usize) -> u64;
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
struct FileSource {
    path: PathBuf,
    reader: TrajectoryReader,
    /// Extra lower time bound: frames already given by the previous part of the same run.
    after_time: Option<f64>,
    /// The steady window its run recorded, when it is used.
    steady: Option<TimeWindow>,
}

impl FileSource {
    fn channel(&self, topic: &str) -> Option<chute_formats::ChannelInfo> {
        self.reader
            .channels()
            .into_iter()
            .find(|c| c.topic == topic && c.message_count > 0)
    }
}

impl FrameSource for FileSource {
    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn pairs(
        &self,
        mut window: TimeWindow,
        stride: usize,
        with_contacts: bool,
    ) -> Result<PairStream<'_>, CgError> {
        if let Some(after) = self.after_time {
            window.t_min = window.t_min.max(after);
        }
        if let Some(steady) = self.steady {
            window.t_min = window.t_min.max(steady.t_min);
            window.t_max = window.t_max.min(steady.t_max);
        }
        if window.t_min > window.t_max {
            return Ok(Box::new(std::iter::empty()));
        }
        let particles = self
            .reader
            .particle_frames(window, stride)?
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
            let contact_stride = if aligned { stride } else { 1 };
            Some(
                self.reader
                    .contact_frames(window, contact_stride)?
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
struct MemorySource<'a> {
    frames: &'a [FramePair],
}

impl FrameSource for MemorySource<'_> {
    fn name(&self) -> String {
        "frames in memory".to_string()
    }

    fn pairs(
        &self,
        window: TimeWindow,
        stride: usize,
        with_contacts: bool,
    ) -> Result<PairStream<'_>, CgError> {
        Ok(Box::new(
            self.frames
                .iter()
                .filter(move |f| {
                    f.particles.time >= window.t_min && f.particles.time <= window.t_max
                })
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

/// One input file as recorded in the metadata.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputRecord {
    /// Path as given.
    pub path: String,
    /// SHA-256 of the file's bytes, lower-case hex.
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
    /// Run identifier from the header.
    pub run_id: u64,
    /// Part number within the run.
    pub part: u32,
    /// Software that wrote the file.
    pub written_by: String,
    /// Time range of its particle frames.
    pub time_range: Option<(f64, f64)>,
    /// The steady window recorded by its run and used for it (`None`: the window of the
    /// parameters, or all frames).
    pub steady_window: Option<(f64, f64)>,
    /// Whether the file was recovered from a killed run.
    pub recovered: bool,
}

/// Time-averaged fields of one width at one grid point. Velocity-like fields (V, ∂V, D, Q,
/// S, director) are `None` (missing) where ⟨ρ⟩ = 0, where the mass-weighted stresses
/// (σ^k, T^γ, T^k, T^k_direct) are 0; contact fields are `None` when no contact frame was
/// used.
/// Symmetric tensors are stored xx, xy, xz, yy, yz, zz; full tensors row-major.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProfileRow {
    /// Height y of the grid point.
    pub y: f64,
    /// Mass density ρ.
    pub density: f64,
    /// Solid (volume) fraction Σ V_p φ (ρ/ρ_p for one material).
    pub solid_fraction: f64,
    /// Velocity V = ⟨P⟩/⟨ρ⟩.
    pub velocity: Option<[f64; 3]>,
    /// ∂_y V.
    pub velocity_gradient: Option<[f64; 3]>,
    /// Contact stress σ^c (nine components, row-major).
    pub contact_stress: Option<[f64; 9]>,
    /// Interaction force density of the fixed bodies (base spheres and wall).
    pub base_force_density: Option<[f64; 3]>,
    /// Kinetic stress σ^k (symmetric).
    pub kinetic_stress: Option<[f64; 6]>,
    /// Total stress σ = σ^c + σ^k (nine components).
    pub total_stress: Option<[f64; 9]>,
    /// D = (D_x, D_y, D_z): D_y from Eq. 3, D_x = D_z = w² for the x–z-averaged kernel.
    pub spread: Option<[f64; 3]>,
    /// Artoni–Richard correction T^γ = ρ D_y ∂_yV ⊗ ∂_yV (symmetric).
    pub gradient_stress: Option<[f64; 6]>,
    /// Scale-free kinetic stress T^k = σ^k − T^γ (symmetric).
    pub scale_free_kinetic_stress: Option<[f64; 6]>,
    /// T^k from fluctuations about V(y_i) at the particle centres (second pass).
    pub direct_kinetic_stress: Option<[f64; 6]>,
    /// Order tensor Q = ⟨(3u⊗u − I)/2⟩, mass-weighted (symmetric).
    pub order_tensor: Option<[f64; 6]>,
    /// Nematic order S, the largest eigenvalue of Q.
    pub nematic_order: Option<f64>,
    /// Angle of the director's x–y projection to the flow direction, in degrees (−90, 90].
    pub director_angle_deg: Option<f64>,
}

/// The profiles of one width.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WidthProfile {
    /// Kernel width w.
    pub width: f64,
    /// The y grid of this width.
    pub grid: Grid,
    /// Second moment of the truncated kernel (D_y of point particles in a uniform region).
    pub kernel_second_moment: f64,
    /// One row per grid point.
    pub rows: Vec<ProfileRow>,
}

/// Histogram of the angle between the rod axis (projected on the x–y plane) and the flow
/// direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OrientationHistogram {
    /// Lower bin edges in degrees, from −90.
    pub bin_start_deg: Vec<f64>,
    /// Bin width in degrees.
    pub bin_width_deg: f64,
    /// Probability density per degree (sums to 1 times the bin width).
    pub density_per_deg: Vec<f64>,
    /// Particle samples counted.
    pub samples: u64,
}

/// Everything a profile run produces.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profiles {
    /// The parameters used (defaults resolved).
    pub params: Params,
    /// Box x–z area A.
    pub area: f64,
    /// Inclination θ in degrees.
    pub inclination_deg: f64,
    /// Gravity vector.
    pub gravity: [f64; 3],
    /// Units of length, time and mass (from the first header).
    pub units: [String; 3],
    /// Particle frames used.
    pub frames: u64,
    /// Contact frames used.
    pub contact_frames: u64,
    /// Particles per frame (N_p).
    pub particles: usize,
    /// Independent runs averaged as an ensemble.
    pub runs: usize,
    /// Input files.
    pub inputs: Vec<InputRecord>,
    /// Profiles, one per width, in the order given.
    pub widths: Vec<WidthProfile>,
    /// Orientation-angle distribution.
    pub orientation: OrientationHistogram,
    /// Warnings and what was skipped, one line each.
    pub notes: Vec<String>,
}

/// Per-thread sums of pass one.
struct PassOneSums {
    sums: Vec<Vec<f64>>,
    scratch: Vec<Vec<f64>>,
    histogram: Vec<f64>,
    frames: u64,
    contact_frames: u64,
    /// Particle centres (summed over frames) outside the span of the grids.
    outside: u64,
    /// Particle centres summed over frames.
    centres: u64,
}

impl PassOneSums {
    fn new(acc: &Accumulator, per_frame: bool) -> Self {
        let zero = || acc.zero_sums();
        PassOneSums {
            sums: zero(),
            scratch: if per_frame { zero() } else { Vec::new() },
            histogram: vec![0.0; acc.orientation_bins],
            frames: 0,
            contact_frames: 0,
            outside: 0,
            centres: 0,
        }
    }

    fn merge(mut self, other: PassOneSums) -> PassOneSums {
        add_into(&mut self.sums, &other.sums);
        for (a, b) in self.histogram.iter_mut().zip(&other.histogram) {
            *a += b;
        }
        self.frames += other.frames;
        self.contact_frames += other.contact_frames;
        self.outside += other.outside;
        self.centres += other.centres;
        self
    }
}

/// Lowest and highest grid point over all widths.
fn grid_span(grids: &[Grid]) -> (f64, f64) {
    grids
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), g| {
            let top = g.y_min + g.spacing * g.count.saturating_sub(1) as f64;
            (lo.min(g.y_min), hi.max(top))
        })
}

/// Number of particle centres of `frame` outside `span` in y.
fn outside(frame: &ParticleFrame, span: (f64, f64)) -> usize {
    frame
        .positions
        .iter()
        .filter(|p| !(f64::from(p[1]) >= span.0 && f64::from(p[1]) <= span.1))
        .count()
}

fn add_into(target: &mut [Vec<f64>], other: &[Vec<f64>]) {
    for (a, b) in target.iter_mut().zip(other) {
        for (x, y) in a.iter_mut().zip(b) {
            *x += y;
        }
    }
}

/// Computes coarse-grained profiles from trajectory files or frames.
#[derive(Debug, Clone)]
pub struct Profiler {
    params: Params,
    show_progress: bool,
}

impl Profiler {
    /// A profiler with these parameters; a progress bar is shown on a terminal.
    pub fn new(params: Params) -> Profiler {
        Profiler {
            params,
            show_progress: true,
        }
    }

    /// Hides the progress bar (it is also hidden when stderr is not a terminal).
    pub fn quiet(mut self, quiet: bool) -> Profiler {
        self.show_progress = !quiet;
        self
    }

    /// Profiles of trajectory files: parts of one run (same `run_id`) concatenate in time,
    /// separate runs of the same scene average as an ensemble.
    pub fn run<P: AsRef<Path>>(&self, paths: &[P]) -> Result<Profiles, CgError> {
        self.params.validate()?;
        if paths.is_empty() {
            return Err(CgError::input(
                "(no input)",
                "give at least one trajectory file",
            ));
        }
        let mut opened = Vec::new();
        for path in paths {
            let path = path.as_ref();
            let reader = TrajectoryReader::open(path)?;
            opened.push((path.to_path_buf(), reader));
        }
        let mut notes = Vec::new();
        // Group parts by run and order them.
        let mut runs: BTreeMap<u64, Vec<(PathBuf, TrajectoryReader)>> = BTreeMap::new();
        for (path, reader) in opened {
            runs.entry(reader.header().run_id)
                .or_default()
                .push((path, reader));
        }
        // The reference scene is that of the first run in `runs` (ordered by id), so its
        // name is that file's, not necessarily the first given.
        let (first_name, first_header) = runs
            .values()
            .next()
            .and_then(|v| v.first())
            .map(|(p, r)| (p.display().to_string(), r.header().clone()))
            .expect("at least one file");
        let scene = SceneInfo::from_header(&first_header, &first_name)?;
        let run_count = runs.len();
        let mut sources: Vec<FileSource> = Vec::new();
        for (run_id, mut parts) in runs {
            parts.sort_by_key(|(_, r)| r.header().part);
            for (n, (path, reader)) in parts.iter().enumerate() {
                let part = reader.header().part;
                if (part as usize) < n {
                    return Err(CgError::input(
                        path.display().to_string(),
                        format!("run {run_id}: part {part} is given twice; give each part once"),
                    ));
                }
                if part as usize != n {
                    return Err(CgError::input(
                        path.display().to_string(),
                        format!(
                            "run {run_id}: part {part} given, but part {n} of the run is missing (parts must be consecutive from 0)"
                        ),
                    ));
                }
                let other = SceneInfo::from_header(reader.header(), &path.display().to_string())?;
                if !scene.same_system(&other) {
                    return Err(CgError::input(
                        path.display().to_string(),
                        format!(
                            "its scene (box, particles or gravity) differs from {first_name}; only runs of the same scene can be averaged"
                        ),
                    ));
                }
                if let Some(report) = reader.recovery() {
                    notes.push(recovery_note(path, reader, report));
                }
            }
            let steady = self.steady_window(&parts, &mut notes)?;
            let averaged = steady.unwrap_or_else(|| self.window());
            if let Some(note) =
                crate::plateau::drift_note(&parts, (averaged.t_min, averaged.t_max))?
            {
                notes.push(note);
            }
            let mut previous_end: Option<f64> = None;
            for (path, reader) in parts {
                let source = FileSource {
                    path,
                    reader,
                    after_time: previous_end,
                    steady,
                };
                // A resumed part may repeat the frame at its resume step: skip frames up to
                // the previous part's last frame (half a frame interval past it).
                if let Some((_, last)) = source.time_range() {
                    let header = source.reader.header();
                    let half_frame = 0.5 * header.dt * header.particle_interval.max(1) as f64;
                    previous_end = Some(last + half_frame);
                }
                sources.push(source);
            }
        }
        // Hash the inputs on another thread while pass one reads them (the OS caches the
        // bytes for whichever comes second).
        let (hashes, profiles) = std::thread::scope(|scope| {
            let hashing = scope.spawn(|| {
                sources
                    .iter()
                    .map(|s| sha256_file(&s.path))
                    .collect::<Result<Vec<_>, CgError>>()
            });
            let dyn_sources: Vec<&dyn FrameSource> =
                sources.iter().map(|s| s as &dyn FrameSource).collect();
            let profiles = self.process(&first_header, &scene, &dyn_sources, &mut notes);
            (hashing.join(), profiles)
        });
        let mut profiles = profiles?;
        let hashes = hashes
            .map_err(|_| CgError::input(first_name.clone(), "the hashing thread panicked"))??;
        profiles.runs = run_count;
        profiles.inputs = sources
            .iter()
            .zip(hashes)
            .map(|(s, (sha256, bytes))| InputRecord {
                path: s.path.display().to_string(),
                sha256,
                bytes,
                run_id: s.reader.header().run_id,
                part: s.reader.header().part,
                written_by: s.reader.header().software_version.clone(),
                time_range: s.time_range(),
                steady_window: s.steady.map(|w| (w.t_min, w.t_max)),
                recovered: s.reader.recovery().is_some(),
            })
            .collect();
        Ok(profiles)
    }

    /// Profiles of frames held in memory, described by `header` (one run).
    pub fn run_frames(
        &self,
        header: &RunHeader,
        frames: &[FramePair],
    ) -> Result<Profiles, CgError> {
        self.params.validate()?;
        let scene = SceneInfo::from_header(header, "frames in memory")?;
        let source = MemorySource { frames };
        let mut notes = Vec::new();
        let mut profiles = self.process(header, &scene, &[&source], &mut notes)?;
        profiles.runs = 1;
        Ok(profiles)
    }

    /// The steady window recorded by the last part of a run (its final verdict), when the
    /// run is to be averaged over it: no `t_min`/`t_max` and no `all_frames`. A run without
    /// one is averaged over all its frames, with a note saying so.
    fn steady_window(
        &self,
        parts: &[(PathBuf, TrajectoryReader)],
        notes: &mut Vec<String>,
    ) -> Result<Option<TimeWindow>, CgError> {
        let p = &self.params;
        if p.all_frames || p.t_min.is_some() || p.t_max.is_some() {
            return Ok(None);
        }
        let Some((path, last)) = parts.last() else {
            return Ok(None);
        };
        let end = last.run_end()?;
        let window = end
            .as_ref()
            .and_then(|e| e.statistics.as_ref())
            .and_then(|s| s.averaging_window);
        match window {
            Some([t_min, t_max]) => Ok(Some(TimeWindow { t_min, t_max })),
            None => {
                let verdict = end.map_or("no end record".to_string(), |e| {
                    format!("verdict {:?}", e.regime)
                });
                notes.push(format!(
                    "{}: no steady window recorded ({verdict}): averaging over all frames; give --t-min/--t-max to choose a window",
                    path.display()
                ));
                Ok(None)
            }
        }
    }

    fn window(&self) -> TimeWindow {
        TimeWindow {
            t_min: self.params.t_min.unwrap_or(f64::NEG_INFINITY),
            t_max: self.params.t_max.unwrap_or(f64::INFINITY),
        }
    }

    fn progress_bar(&self, total: u64) -> ProgressBar {
        if self.show_progress && std::io::stderr().is_terminal() {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            if let Ok(style) = ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
            ) {
                bar.set_style(style);
            }
            bar
        } else {
            ProgressBar::hidden()
        }
    }

    /// Both passes over the frames of all sources, then the averaged fields.
    fn process(
        &self,
        header: &RunHeader,
        scene: &SceneInfo,
        sources: &[&dyn FrameSource],
        notes: &mut Vec<String>,
    ) -> Result<Profiles, CgError> {
        let params = &self.params;
        let acc = Accumulator {
            scene: scene.clone(),
            kernels: params
                .widths
                .iter()
                .map(|&w| Kernel::new(w, params.cutoff_factor, scene.area))
                .collect(),
            grids: resolve_grids(params, scene, notes)?,
            elements: mass_elements(params.mass_model),
            fixed: params.fixed,
            orientation_bins: params.orientation_bins,
        };
        let window = self.window();
        let per_frame = params.kinetic == KineticDefinition::PerFrame;
        let passes = if params.direct_pass { 2 } else { 1 };
        let estimate: u64 = sources
            .iter()
            .map(|s| s.estimated_frames(params.stride))
            .sum();
        let bar = self.progress_bar(estimate * passes);

        bar.set_message("pass 1");
        let total = pass_one(&acc, sources, window, params.stride, per_frame, &bar)?;
        if total.frames == 0 {
            return Err(empty_window(sources, window));
        }
        note_missing(&total, sources, grid_span(&acc.grids), notes);
        let mut widths = finalize(&acc, &total, per_frame);
        if params.direct_pass {
            bar.set_message("pass 2");
            let direct = pass_two(&acc, sources, window, params.stride, &widths, &bar)?;
            set_direct_kinetic_stress(&mut widths, direct);
        }
        bar.finish_and_clear();

        Ok(Profiles {
            params: params.clone(),
            area: scene.area,
            inclination_deg: scene.inclination_deg,
            gravity: scene.gravity.to_array(),
            units: [
                header.units.length.clone(),
                header.units.time.clone(),
                header.units.mass.clone(),
            ],
            frames: total.frames,
            contact_frames: total.contact_frames,
            particles: scene.particle_count(),
            runs: 1,
            inputs: Vec::new(),
            widths,
            orientation: orientation_histogram(&total.histogram, params.orientation_bins),
            notes: notes.clone(),
        })
    }
}

/// The grid of each width, with notes on grids that cannot resolve their kernel.
fn resolve_grids(
    params: &Params,
    scene: &SceneInfo,
    notes: &mut Vec<String>,
) -> Result<Vec<Grid>, CgError> {
    let floor = scene.wall_y.unwrap_or(0.0);
    let mut grids = Vec::with_capacity(params.widths.len());
    for &w in &params.widths {
        let grid = Grid::resolve(&params.grid, floor, scene.box_size.y, w)?;
        let height = scene.box_size.y - floor;
        if w > height {
            notes.push(format!(
                "width w = {w} exceeds the box height {height}: its kernel spans the whole flow and the profile is nearly flat"
            ));
        }
        if grid.count < MIN_GRID_POINTS {
            notes.push(format!(
                "the grid of width w = {w} has {} points (fewer than {MIN_GRID_POINTS}): not a profile; give a smaller --dy or a larger --ny",
                grid.count
            ));
        }
        if grid.spacing > w {
            notes.push(format!(
                "grid spacing {} exceeds the width w = {w}: its kernel is under-resolved and its profile does not conserve mass",
                grid.spacing
            ));
        }
        grids.push(grid);
    }
    Ok(grids)
}

/// Pass one over every source's frame pairs: everything but T^k_direct.
fn pass_one(
    acc: &Accumulator,
    sources: &[&dyn FrameSource],
    window: TimeWindow,
    stride: usize,
    per_frame: bool,
    bar: &ProgressBar,
) -> Result<PassOneSums, CgError> {
    let span = grid_span(&acc.grids);
    let mut total = PassOneSums::new(acc, per_frame);
    for source in sources {
        let name = source.name();
        let stream = source.pairs(window, stride, true)?;
        let part = stream
            .par_bridge()
            .try_fold(
                || PassOneSums::new(acc, per_frame),
                |mut sums, pair| -> Result<PassOneSums, CgError> {
                    let pair = pair?;
                    acc.check_frame(&pair.particles, &name)?;
                    sums.outside += outside(&pair.particles, span) as u64;
                    sums.centres += pair.particles.positions.len() as u64;
                    let target = if per_frame {
                        for s in sums.scratch.iter_mut() {
                            s.fill(0.0);
                        }
                        &mut sums.scratch
                    } else {
                        &mut sums.sums
                    };
                    acc.add_particles(&pair.particles, target, &mut sums.histogram);
                    if let Some(contacts) = &pair.contacts {
                        acc.add_contacts(&pair.particles, contacts, target, &name)?;
                        sums.contact_frames += 1;
                    }
                    if per_frame {
                        acc.add_frame_kinetic_stress(&sums.scratch, &mut sums.sums);
                        add_into(&mut sums.sums, &sums.scratch);
                    }
                    sums.frames += 1;
                    bar.inc(1);
                    Ok(sums)
                },
            )
            .try_reduce(|| PassOneSums::new(acc, false), |a, b| Ok(a.merge(b)))?;
        total = total.merge(part);
    }
    Ok(total)
}

/// The error of a time window that holds no particle frame, naming every file's range.
fn empty_window(sources: &[&dyn FrameSource], window: TimeWindow) -> CgError {
    let ranges: Vec<String> = sources
        .iter()
        .map(|s| match s.time_range() {
            Some((a, b)) => format!("{} has particle frames from t = {a} to {b}", s.name()),
            None => format!("{} has no particle frames", s.name()),
        })
        .collect();
    let names: Vec<String> = sources.iter().map(|s| s.name()).collect();
    CgError::input(
        names.join(", "),
        format!(
            "no particle frames in the time window [{}, {}]; {}",
            window.t_min,
            window.t_max,
            ranges.join("; ")
        ),
    )
}

/// Notes on what pass one could not count: centres outside the grid, missing contacts.
fn note_missing(
    total: &PassOneSums,
    sources: &[&dyn FrameSource],
    span: (f64, f64),
    notes: &mut Vec<String>,
) {
    if total.outside > 0 {
        notes.push(format!(
            "{} of {} particle centres over the frames used ({:.3} %) lie outside the grid y = {:.4}..{:.4} (above the box top or below the wall): their mass is missing from the profiles",
            total.outside,
            total.centres,
            100.0 * total.outside as f64 / total.centres.max(1) as f64,
            span.0,
            span.1
        ));
    }
    if total.contact_frames == 0 {
        let recorded = sources.iter().any(|s| s.has_contacts());
        notes.push(if recorded {
            "no contact frame at the steps of the particle frames used: skipped σ^c, IFD and total σ".to_string()
        } else {
            "no contacts recorded (channel /contacts missing): skipped σ^c, IFD and total σ".to_string()
        });
    }
}

/// Pass two: the sums of the fluctuations about the pass-one CG velocity at each particle
/// centre, per width, and the frames summed.
fn pass_two(
    acc: &Accumulator,
    sources: &[&dyn FrameSource],
    window: TimeWindow,
    stride: usize,
    widths: &[WidthProfile],
    bar: &ProgressBar,
) -> Result<(Vec<Vec<f64>>, u64), CgError> {
    let velocity: Vec<Vec<Option<DVec3>>> = widths
        .iter()
        .map(|w| {
            w.rows
                .iter()
                .map(|r| r.velocity.map(DVec3::from_array))
                .collect()
        })
        .collect();
    let zero = || {
        let sums: Vec<Vec<f64>> = acc.grids.iter().map(|g| vec![0.0; g.count * 6]).collect();
        (sums, 0u64)
    };
    let mut direct = zero();
    for source in sources {
        let name = source.name();
        let stream = source.pairs(window, stride, false)?;
        let part = stream
            .par_bridge()
            .try_fold(zero, |(mut sums, frames), pair| -> Result<_, CgError> {
                let pair = pair?;
                acc.check_frame(&pair.particles, &name)?;
                acc.add_direct_kinetic_stress(&pair.particles, &velocity, &mut sums);
                bar.inc(1);
                Ok((sums, frames + 1))
            })
            .try_reduce(zero, |(mut a, n), (b, m)| {
                add_into(&mut a, &b);
                Ok((a, n + m))
            })?;
        add_into(&mut direct.0, &part.0);
        direct.1 += part.1;
    }
    Ok(direct)
}

/// T^k_direct of every row from the pass-two sums (0 where no mass is).
fn set_direct_kinetic_stress(widths: &mut [WidthProfile], (sums, frames): (Vec<Vec<f64>>, u64)) {
    for (profile, sums) in widths.iter_mut().zip(&sums) {
        for (k, row) in profile.rows.iter_mut().enumerate() {
            if row.density <= 0.0 {
                row.direct_kinetic_stress = Some([0.0; 6]);
                continue;
            }
            let mut t = [0.0; 6];
            for (n, value) in t.iter_mut().enumerate() {
                *value = sums[k * 6 + n] / frames as f64;
            }
            row.direct_kinetic_stress = Some(t);
        }
    }
}

/// The orientation counts as a probability density per degree over [−90°, 90°).
fn orientation_histogram(counts: &[f64], bins: usize) -> OrientationHistogram {
    let samples: f64 = counts.iter().sum();
    let bin_width = 180.0 / bins as f64;
    OrientationHistogram {
        bin_start_deg: (0..bins).map(|b| -90.0 + b as f64 * bin_width).collect(),
        bin_width_deg: bin_width,
        density_per_deg: counts.iter().map(|&c| c / (samples * bin_width)).collect(),
        samples: samples as u64,
    }
}

/// A finite value, or missing.
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// All components finite, or missing.
fn finite_array<const N: usize>(a: [f64; N]) -> Option<[f64; N]> {
    a.iter().all(|x| x.is_finite()).then_some(a)
}

/// Time averages and derived fields of pass one.
fn finalize(acc: &Accumulator, total: &PassOneSums, per_frame: bool) -> Vec<WidthProfile> {
    let frames = total.frames as f64;
    let contact_frames = total.contact_frames as f64;
    acc.kernels
        .iter()
        .zip(&acc.grids)
        .zip(&total.sums)
        .map(|((kernel, grid), sums)| {
            // Running sum of the branch-interior steps (see CONTACT_STRESS_STEP).
            let mut interior_stress = [0.0; 9];
            let rows = (0..grid.count)
                .map(|k| {
                    let slot = &sums[k * FIELDS..(k + 1) * FIELDS];
                    let mean = |f: usize| slot[f] / frames;
                    let rho = mean(DENSITY);
                    for (step, interior) in interior_stress.iter_mut().enumerate() {
                        *interior += slot[CONTACT_STRESS_STEP + step];
                    }
                    let contact_stress = (total.contact_frames > 0).then(|| {
                        let mut s = [0.0; 9];
                        for (n, v) in s.iter_mut().enumerate() {
                            *v = (slot[CONTACT_STRESS + n] + interior_stress[n]) / contact_frames;
                        }
                        s
                    });
                    let base_force_density = (total.contact_frames > 0)
                        .then(|| [0, 1, 2].map(|a| slot[BASE_FORCE + a] / contact_frames));
                    let mut row = ProfileRow {
                        y: grid.y(k),
                        density: rho,
                        solid_fraction: mean(VOLUME_FRACTION),
                        velocity: None,
                        velocity_gradient: None,
                        contact_stress,
                        base_force_density,
                        kinetic_stress: None,
                        total_stress: None,
                        spread: None,
                        gradient_stress: None,
                        scale_free_kinetic_stress: None,
                        direct_kinetic_stress: None,
                        order_tensor: None,
                        nematic_order: None,
                        director_angle_deg: None,
                    };
                    if rho > 0.0 {
                        derive_velocity_fields(&mut row, slot, frames, kernel, per_frame);
                    } else {
                        // No mass: the mass-weighted stresses vanish with it (M = 0 there),
                        // while V, ∂V, D and Q stay undefined (missing).
                        row.kinetic_stress = Some([0.0; 6]);
                        row.gradient_stress = Some([0.0; 6]);
                        row.scale_free_kinetic_stress = Some([0.0; 6]);
                        row.total_stress = row.contact_stress;
                    }
                    row
                })
                .collect();
            WidthProfile {
                width: kernel.width,
                grid: *grid,
                kernel_second_moment: kernel.second_moment(),
                rows,
            }
        })
        .collect()
}

/// The fields defined only where ⟨ρ⟩ > 0: V, ∂V, σ^k, σ, D, T^γ, T^k, Q.
fn derive_velocity_fields(
    row: &mut ProfileRow,
    slot: &[f64],
    frames: f64,
    kernel: &Kernel,
    per_frame: bool,
) {
    let mean = |f: usize| slot[f] / frames;
    let rho = mean(DENSITY);
    let velocity = [0, 1, 2].map(|a| mean(MOMENTUM + a) / rho);
    let density_gradient = mean(DENSITY_GRADIENT);
    let gradient =
        [0, 1, 2].map(|a| (mean(MOMENTUM_GRADIENT + a) - velocity[a] * density_gradient) / rho);
    let mut kinetic = [0.0; 6];
    let mut order = [0.0; 6];
    for (n, &(a, b)) in SYMMETRIC_PAIRS.iter().enumerate() {
        kinetic[n] = if per_frame {
            mean(FRAME_KINETIC_STRESS + n)
        } else {
            mean(MOMENTUM_FLUX + n) - rho * velocity[a] * velocity[b]
        };
        order[n] = mean(ORDER_DENSITY + n) / rho;
    }
    let spread_y = mean(SECOND_MOMENT) / rho;
    let w2 = kernel.width * kernel.width;
    let mut gradient_stress = [0.0; 6];
    let mut scale_free = [0.0; 6];
    for (n, &(a, b)) in SYMMETRIC_PAIRS.iter().enumerate() {
        gradient_stress[n] = rho * spread_y * gradient[a] * gradient[b];
        scale_free[n] = kinetic[n] - gradient_stress[n];
    }
    row.velocity = finite_array(velocity);
    row.velocity_gradient = finite_array(gradient);
    row.kinetic_stress = finite_array(kinetic);
    row.spread = finite_array([w2, spread_y, w2]);
    row.gradient_stress = finite_array(gradient_stress);
    row.scale_free_kinetic_stress = finite_array(scale_free);
    if let (Some(contact), Some(kin)) = (row.contact_stress, row.kinetic_stress) {
        let mut total = contact;
        for a in 0..3 {
            for b in 0..3 {
                total[3 * a + b] += kin[crate::tensor::symmetric_index(a, b)];
            }
        }
        row.total_stress = finite_array(total);
    }
    if let Some(q) = finite_array(order) {
        let eig = symmetric_eigen(&q);
        let (largest, director) = eig[0];
        row.order_tensor = Some(q);
        row.nematic_order = finite(largest);
        // The director is a line (±d): fold its x–y angle into (−90°, 90°].
        let mut angle = director[1].atan2(director[0]).to_degrees();
        if angle <= -90.0 {
            angle += 180.0;
        } else if angle > 90.0 {
            angle -= 180.0;
        }
        row.director_angle_deg = finite(angle);
    }
}

/// The warning for a file recovered from a killed run, or still being written (its lock
/// held). The frames in the lost tail are
/// not counted: the unfinished chunk's bytes say nothing reliable about how many frames
/// it held (its size on disk depends on when the kill came), so only the time of the last
/// frame kept is given.
fn recovery_note(
    path: &Path,
    reader: &TrajectoryReader,
    report: &chute_formats::RecoveryReport,
) -> String {
    let last_frame = reader
        .channels()
        .into_iter()
        .find(|c| c.topic == chute_formats::channels::PARTICLES && c.message_count > 0)
        .map_or("no particle frame kept".to_string(), |p| {
            format!(
                "{} particle frames kept up to t = {}; any after it are lost",
                p.message_count, p.last_time
            )
        });
    let what = match report.writer {
        Some(w) => format!("still being written by {w}: read up to its last complete chunk"),
        None => "recovered from a killed run".to_string(),
    };
    format!(
        "{}: {what} ({} complete chunks, {} messages kept, {} bytes lost): {}; {}",
        path.display(),
        report.complete_chunks,
        report.messages,
        report.bytes_lost,
        last_frame,
        report.warning
    )
}

/// SHA-256 (hex) and size of a file, read in 1 MiB blocks.
fn sha256_file(path: &Path) -> Result<(String, u64), CgError> {
    use std::io::Read;
    let mut file = std::fs::File::open(path)
        .map_err(|e| CgError::input(path.display().to_string(), format!("cannot open: {e}")))?;
    let mut hasher = Sha256::new();
    let mut buffer = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = file
            .read(&mut buffer)
            .map_err(|e| CgError::input(path.display().to_string(), format!("read error: {e}")))?;
        if n == 0 {
            break;
        }
        hasher.update(&buffer[..n]);
        bytes += n as u64;
    }
    let digest = hasher.finalize();
    Ok((digest.iter().map(|b| format!("{b:02x}")).collect(), bytes))
}
