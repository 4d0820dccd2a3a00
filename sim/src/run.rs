//! The run loop: steps the engine, streams frames, contacts, kinetic energy and checkpoints
//! to the writer thread, watches for blow-ups and interrupts, and classifies the regime.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use chute_formats::lock::WriteLock;
use chute_formats::{
    BaseParticles, Compression, EndReason, EnergySample, FormatError, Regime, RunEnd, RunHeader,
    Species, Units, FORMAT_MAJOR, FORMAT_MINOR,
};
use chute_model::engine::{Engine, EngineError};
use chute_model::scene::Scene;
use chute_model::state::State;
use serde::Serialize;

use crate::config::{Backend, Cadence, CompressionKind, RunConfig};
use crate::messages::{contact_frame, particle_frame};
use crate::regime::{regime_name, Drive, Monitor, Sample, Verdict};
use crate::stream::{Record, StreamWriter};

/// Settings of one run (or one part of a resumed run) that are not physics.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output file.
    pub output: PathBuf,
    /// Identifier shared by all parts of the run.
    pub run_id: u64,
    /// Part number (0 for a fresh run).
    pub part: u32,
    /// The scene text stored in the header.
    pub scene_text: String,
    /// Show a progress bar (on stderr).
    pub progress: bool,
    /// Print warnings (large overlaps) on stderr.
    pub warnings: bool,
    /// Seconds between flushes of the file.
    pub flush_every: Duration,
    /// Set from outside (Ctrl-C) to stop at the next output step with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Write particle and contact frames (false measures the cost of recording).
    pub record: bool,
    /// Energy samples of earlier parts, so that the regime monitor of a resumed run sees
    /// the whole run (and reaches the same decisions as an uninterrupted one).
    pub earlier_energy: Vec<Sample>,
    /// Replace an existing output file (false: refuse one that holds any bytes, checked
    /// under the file's write lock, so that of two runs started at once only one writes).
    pub replace: bool,
}

impl RunOptions {
    /// Options for a fresh run into `output`, flushing every 2 s.
    pub fn new(output: &Path, scene_text: String) -> RunOptions {
        RunOptions {
            output: output.to_path_buf(),
            run_id: fresh_run_id(),
            part: 0,
            scene_text,
            progress: false,
            warnings: true,
            flush_every: Duration::from_secs(2),
            stop: Arc::new(AtomicBool::new(false)),
            record: true,
            earlier_energy: Vec::new(),
            replace: true,
        }
    }
}

/// A run identifier from the clock and the process id (distinct for runs started apart).
pub fn fresh_run_id() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    nanos ^ ((std::process::id() as u64) << 40)
}

/// How a run went, printed and written as `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Output file.
    pub output: String,
    /// Run identifier and part.
    pub run_id: u64,
    /// Part number.
    pub part: u32,
    /// Backend that ran it.
    pub backend: Backend,
    /// Flowing particles.
    pub particles: usize,
    /// Step reached.
    pub step: u64,
    /// Simulated time reached.
    pub time: f64,
    /// Steps taken in this part.
    pub steps_run: u64,
    /// Wall-clock seconds of this part.
    pub wall_seconds: f64,
    /// Seconds spent inside `Engine::step`.
    pub engine_seconds: f64,
    /// Steps per second of wall-clock time.
    pub steps_per_second: f64,
    /// Why the run ended (written as its [`EndReason::name`]).
    #[serde(serialize_with = "end_reason_name")]
    pub reason: EndReason,
    /// Blow-up message, when there was one.
    pub error: Option<String>,
    /// Regime verdict (written as its [`regime_name`]).
    #[serde(serialize_with = "regime_by_name")]
    pub regime: Regime,
    /// Why.
    pub regime_detail: String,
    /// The statistics behind the verdict (window, steady start, averaging window, errors).
    pub regime_statistics: Option<chute_formats::RegimeStatistics>,
    /// Last kinetic energy per particle (translational + rotational).
    pub kinetic_energy_per_particle: f64,
    /// Largest δ / r seen.
    pub max_overlap: f64,
    /// Particle frames written.
    pub particle_frames: u64,
    /// Contact frames written.
    pub contact_frames: u64,
    /// Size of the file in bytes.
    pub file_bytes: u64,
    /// File megabytes (10⁶ bytes) per simulated time unit of this part.
    pub mb_per_time_unit: f64,
}

/// Writes an end reason as its one-word name, the `reason` of `--json`.
fn end_reason_name<S: serde::Serializer>(reason: &EndReason, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(reason.name())
}

/// Writes a regime as its lower-case name, the `regime` of `--json`.
fn regime_by_name<S: serde::Serializer>(regime: &Regime, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(regime_name(*regime))
}

/// True when the preferred wgpu adapter is a hardware GPU. A software rasterizer
/// (Mesa's llvmpipe) also opens, but the GPU engine on it ran the default scene at 226
/// steps/s against 1272 for the CPU engine on the same two cores, so `auto` skips it.
pub fn hardware_gpu_available() -> bool {
    chute_gpu::preferred_adapter()
        .is_some_and(|a| a.get_info().device_type != wgpu::DeviceType::Cpu)
}

/// The engine for `backend`: `auto` takes the GPU engine on a hardware GPU, else the CPU
/// engine.
pub fn make_engine(backend: Backend, scene: &Scene) -> Result<Box<dyn Engine>, EngineError> {
    let use_gpu = match backend {
        Backend::Cpu => false,
        Backend::Gpu => true,
        Backend::Auto => hardware_gpu_available(),
    };
    if use_gpu {
        Ok(Box::new(chute_gpu::GpuEngine::new(scene)?))
    } else {
        Ok(Box::new(chute_cpu::CpuEngine::new(scene)?))
    }
}

/// The file header of a run.
pub fn header_for(cfg: &RunConfig, scene: &Scene, opts: &RunOptions) -> RunHeader {
    let physics = &scene.physics;
    RunHeader {
        format_major: FORMAT_MAJOR,
        format_minor: FORMAT_MINOR,
        software_version: format!("chute-sim {}", env!("CARGO_PKG_VERSION")),
        run_id: opts.run_id,
        part: opts.part,
        scene_text: opts.scene_text.clone(),
        units: Units {
            length: "simulation length (particle length l as set in the scene)".into(),
            time: "simulation time (g as set in the scene)".into(),
            mass: "simulation mass (density as set in the scene)".into(),
        },
        box_size: physics.box_size.to_array(),
        periodic: physics.periodic,
        gravity: physics.gravity.to_array(),
        inclination_deg: cfg.inclination_deg,
        dt: physics.dt,
        seed: cfg.seed,
        contact_law: physics.contact.clone(),
        contact_time: physics.contact_time(),
        species: physics
            .shapes
            .iter()
            .map(|s| Species {
                radius: s.radius,
                core_length: s.core_length,
                density: s.density,
                mass: s.mass(),
                inertia_parallel: s.inertia_parallel(),
                inertia_perpendicular: s.inertia_perpendicular(),
            })
            .collect(),
        particle_species: scene.particle_shape.clone(),
        base: BaseParticles {
            centres: scene
                .base
                .iter()
                .map(|b| b.centre.as_vec3().to_array())
                .collect(),
            radii: scene.base.iter().map(|b| b.radius as f32).collect(),
        },
        wall_y: physics.wall_y,
        particle_interval: if opts.record {
            cfg.cadence.particles
        } else {
            0
        },
        contact_interval: if opts.record { cfg.cadence.contacts } else { 0 },
    }
}

/// The writer's compression for a scene setting.
pub fn compression_of(kind: CompressionKind) -> Compression {
    match kind {
        CompressionKind::Zstd => Compression::Zstd,
        CompressionKind::Lz4 => Compression::Lz4,
        CompressionKind::None => Compression::None,
    }
}

/// Why a run stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The engine failed other than by a blow-up (device, capacity).
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The file could not be written.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// The output file exists and is not to be replaced.
    #[error("{}: exists (written by another run meanwhile); nothing was replaced", .0.display())]
    Exists(PathBuf),
}

/// The next step after `step` at which something is due, or `end`.
fn next_event(step: u64, end: u64, intervals: &[u64]) -> u64 {
    intervals
        .iter()
        .filter(|&&k| k > 0)
        .map(|&k| (step / k + 1) * k)
        .fold(end, u64::min)
}

fn due(step: u64, interval: u64) -> bool {
    interval > 0 && step.is_multiple_of(interval)
}

/// The samples of earlier parts that an uninterrupted run's monitor would have seen by
/// `start_step`: those on the energy cadence up to and including the start step (the
/// resumed part does not write the sample at its checkpoint again, its predecessor did),
/// without the extra sample an earlier part wrote at its own last step.
fn earlier_samples(earlier: &[Sample], cfg: &RunConfig, start_step: u64) -> Vec<Sample> {
    let dt = cfg.physics.dt;
    earlier
        .iter()
        .filter(|s| {
            let step = (s.time / dt).round() as u64;
            step <= start_step && due(step, cfg.cadence.energy)
        })
        .copied()
        .collect()
}

/// The first particle whose centre is below the wall, if any.
fn below_wall(state: &State, wall_y: Option<f64>) -> Option<(usize, f64)> {
    let wall = wall_y?;
    state
        .positions
        .iter()
        .enumerate()
        .find(|(_, p)| p.y.is_nan() || p.y < wall)
        .map(|(i, p)| (i, p.y))
}

/// What a run writes and when: the output file's writer, the cadence (without frames when
/// the run does not record), and the frames written so far.
struct Recorder {
    /// Held for the run: a second writer of the same file is refused with our pid.
    _lock: WriteLock,
    writer: StreamWriter,
    cadence: Cadence,
    start_step: u64,
    particles: f64,
    frames: (u64, u64),
}

impl Recorder {
    /// Creates the output file (and its folder) with the run's header, once its write
    /// lock is ours.
    fn open(
        cfg: &RunConfig,
        scene: &Scene,
        header: &RunHeader,
        opts: &RunOptions,
        start_step: u64,
    ) -> Result<Recorder, RunError> {
        if let Some(dir) = opts.output.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| FormatError::Io {
                path: dir.to_path_buf(),
                offset: 0,
                source,
            })?;
        }
        let lock = WriteLock::acquire(&opts.output)?;
        refuse_existing(&opts.output, opts.replace)?;
        let writer = StreamWriter::create(
            &opts.output,
            header,
            compression_of(cfg.compression),
            cfg.chunk_size,
            opts.flush_every,
        )?;
        let frames_every = |k: u64| if opts.record { k } else { 0 };
        let cadence = Cadence {
            particles: frames_every(cfg.cadence.particles),
            contacts: frames_every(cfg.cadence.contacts),
            ..cfg.cadence
        };
        Ok(Recorder {
            _lock: lock,
            writer,
            cadence,
            start_step,
            particles: scene.len().max(1) as f64,
            frames: (0, 0),
        })
    }

    /// Writes what is due at the state's step (frames, contacts, an energy sample, which
    /// the monitor also sees, and a checkpoint); returns the kinetic energy per particle of
    /// the sample, NaN without one. `fresh`: the first call of a part.
    fn record(
        &mut self,
        state: &State,
        engine: &mut dyn Engine,
        fresh: bool,
        end: u64,
        monitor: &mut Monitor,
    ) -> Result<f64, RunError> {
        let (s, cadence) = (state.step, self.cadence);
        // A resumed part starts where its predecessor wrote a checkpoint: no duplicates.
        if fresh && s == self.start_step && self.start_step > 0 {
            return Ok(f64::NAN);
        }
        if due(s, cadence.particles) {
            self.writer.send(Record::Particles(particle_frame(state)))?;
            self.frames.0 += 1;
            if due(s, cadence.contacts) && s > 0 {
                let contacts = engine.contacts();
                self.writer
                    .send(Record::Contacts(contact_frame(state, &contacts)))?;
                self.frames.1 += 1;
            }
        }
        let mut ke = f64::NAN;
        if due(s, cadence.energy) || s == end {
            let sample = self.energy_sample(state, engine);
            // The monitor sees the sample as a resumed run reads it back from the file.
            let seen = Sample::of(&sample, state.positions.len());
            ke = seen.kinetic;
            monitor.push(seen);
            self.writer.send(Record::Energy(sample))?;
        }
        if due(s, cadence.checkpoint) && s > self.start_step {
            self.checkpoint(state, engine)?;
            // The run continues from its own checkpoint, exactly as a resume does: an
            // engine's internal state (the forces of the last evaluation, taken with the
            // half-step velocities; rod angular momenta) is not part of `State`, so without
            // this reload a resumed run would differ from the uninterrupted one in the last
            // bits and then, the flow being chaotic, everywhere. Costs one force evaluation
            // per checkpoint and perturbs the damping force of one half step by O(γ Δt).
            engine.set_state(state);
        }
        Ok(ke)
    }

    fn energy_sample(&self, state: &State, engine: &mut dyn Engine) -> EnergySample {
        let (translational, rotational) = engine.kinetic_energy();
        EnergySample {
            step: state.step,
            time: state.time,
            translational,
            rotational,
            mean_velocity_x: state.velocities.iter().map(|v| v.x).sum::<f64>() / self.particles,
            base_traction: Some(engine.base_traction().to_array()),
        }
    }

    fn checkpoint(&self, state: &State, engine: &dyn Engine) -> Result<(), RunError> {
        let checkpoint = state.to_checkpoint(engine.backend());
        Ok(self.writer.send(Record::Checkpoint(Box::new(checkpoint)))?)
    }

    /// Ends the file with its RunEnd.
    fn close(self, end: RunEnd) -> Result<(), RunError> {
        self.writer.send(Record::End(Box::new(end)))?;
        Ok(self.writer.finish()?)
    }
}

/// Refuses to write over `output` when it holds bytes and `replace` is false (the file
/// was there before its write lock was taken: another run wrote it).
fn refuse_existing(output: &Path, replace: bool) -> Result<(), RunError> {
    let len = std::fs::metadata(output).map_or(0, |m| m.len());
    if replace || len == 0 {
        return Ok(());
    }
    Err(RunError::Exists(output.to_path_buf()))
}

/// The blow-up of a particle whose centre is below the wall.
fn leaked(step: u64, particle: usize, y: f64, wall_y: Option<f64>) -> EngineError {
    EngineError::BlowUp {
        step,
        particle: particle as u32,
        message: format!(
            "centre at y = {y:.4} is below the wall y = {}: the particle leaked through the base or the step blew up; use a rougher base (base.kind = \"slab\") or a smaller Δt (run.dt_over_tc)",
            wall_y.unwrap_or(0.0)
        ),
    }
}

/// The step's largest overlap, with a warning (once a run) when it is above the scene's
/// limit.
fn watch_overlap(
    engine: &mut dyn Engine,
    scene: &Scene,
    step: u64,
    warned: &mut bool,
    opts: &RunOptions,
    bar: &indicatif::ProgressBar,
) -> f64 {
    let overlap = engine.take_max_overlap();
    if overlap > scene.physics.overlap_warn && !*warned && opts.warnings {
        *warned = true;
        bar.suspend(|| {
            eprintln!(
                "warning: overlap δ/r = {overlap:.3} above {} by step {step}; the contacts are stiffer than Δt resolves: lower run.dt_over_tc",
                scene.physics.overlap_warn
            )
        });
    }
    overlap
}

/// Where the steps of a run stand.
struct Progress {
    started: Instant,
    start_step: u64,
    step: u64,
    end: u64,
    engine_seconds: f64,
    max_overlap: f64,
    warned: bool,
    ke_last: f64,
    frames: (u64, u64),
}

impl Progress {
    /// A run from `start_step` to `end`, started at `started`, with nothing done yet.
    fn new(started: Instant, start_step: u64, end: u64) -> Progress {
        Progress {
            started,
            start_step,
            step: start_step,
            end,
            engine_seconds: 0.0,
            max_overlap: 0.0,
            warned: false,
            ke_last: f64::NAN,
            frames: (0, 0),
        }
    }
}

/// Runs `engine` (already holding the start state) up to step `cfg.steps`, streaming into
/// `opts.output`. A blow-up ends the run with a valid file and a summary whose `reason`
/// is [`EndReason::BlowUp`]; only engine device errors and file errors are returned as
/// errors.
pub fn run(
    cfg: &RunConfig,
    scene: &Scene,
    engine: &mut dyn Engine,
    opts: &RunOptions,
) -> Result<RunSummary, RunError> {
    let started = Instant::now();
    let header = header_for(cfg, scene, opts);
    let mut state = engine.state();
    let start_step = state.step;
    let mut out = Recorder::open(cfg, scene, &header, opts, start_step)?;
    let mut monitor = Monitor::new(Drive::of_run(&header), cfg.monitor);
    for s in earlier_samples(&opts.earlier_energy, cfg, start_step) {
        monitor.push(s);
    }
    let mut p = Progress::new(started, start_step, cfg.steps.max(start_step));
    let bar = progress_bar(opts.progress, p.end - start_step);
    let cadence = out.cadence;
    out.record(&state, engine, true, p.end, &mut monitor)?;
    p.end = stop_step(
        &monitor,
        scene.physics.dt,
        cadence.energy,
        start_step,
        p.end,
    );
    bar.set_length(p.end - start_step);
    let mut outcome: Result<EndReason, EngineError> = Ok(EndReason::Completed);
    while p.step < p.end {
        let target = next_event(
            p.step,
            p.end,
            &[
                cadence.particles,
                cadence.contacts,
                cadence.energy,
                cadence.checkpoint,
            ],
        );
        let t0 = Instant::now();
        let result = engine.step(target - p.step, due(target, cadence.contacts));
        p.engine_seconds += t0.elapsed().as_secs_f64();
        if let Err(e) = result {
            outcome = Err(e);
            break;
        }
        p.step = target;
        let overlap = watch_overlap(engine, scene, p.step, &mut p.warned, opts, &bar);
        p.max_overlap = p.max_overlap.max(overlap);
        let needs_state = due(p.step, cadence.particles)
            || due(p.step, cadence.energy)
            || due(p.step, cadence.checkpoint)
            || p.step == p.end;
        if needs_state {
            state = engine.state();
            if let Some((i, y)) = below_wall(&state, scene.physics.wall_y) {
                outcome = Err(leaked(p.step, i, y, scene.physics.wall_y));
                break;
            }
            let ke = out.record(&state, engine, false, p.end, &mut monitor)?;
            if ke.is_finite() {
                p.ke_last = ke;
            }
            p.end = stop_step(&monitor, scene.physics.dt, cadence.energy, p.step, p.end);
            bar.set_length(p.end - start_step);
        }
        bar.set_position(p.step - start_step);
        bar.set_message(format!(
            "t = {:.3}, {:.0} steps/s, KE/N = {:.3e}",
            p.step as f64 * scene.physics.dt,
            (p.step - start_step) as f64 / started.elapsed().as_secs_f64().max(1e-9),
            p.ke_last
        ));
        if opts.stop.load(Ordering::SeqCst) && p.step < p.end {
            // Interrupted: keep the state so that `resume` continues from here.
            out.checkpoint(&engine.state(), engine)?;
            outcome = Ok(EndReason::Interrupted);
            break;
        }
    }
    bar.finish_and_clear();

    let verdict: Verdict = monitor.finish(p.step as f64 * scene.physics.dt);
    p.frames = out.frames;
    let ended = end_reason(outcome, p.step);
    // The file ends properly in every case; an engine error is the caller's to report.
    let recorded = ended
        .as_ref()
        .map_or(EndReason::Interrupted, |(r, _)| r.clone());
    out.close(run_end(
        p.step,
        scene.physics.dt,
        recorded,
        &verdict,
        started,
    ))?;
    let (reason, error) = ended.map_err(RunError::Engine)?;
    Ok(summary(scene, engine, opts, &p, reason, error, verdict))
}

/// How the run ended, with a blow-up's message for the summary (the engine stops inside a
/// batch of steps: the file ends with the last sound state, that of the output step
/// `last_step` before); any other engine error is handed back.
fn end_reason(
    outcome: Result<EndReason, EngineError>,
    last_step: u64,
) -> Result<(EndReason, Option<String>), EngineError> {
    match outcome {
        Ok(r) => Ok((r, None)),
        Err(EngineError::BlowUp {
            step,
            particle,
            message,
        }) => {
            let text = format!(
                "blow-up at step {step}, particle {particle}: {message} (the file ends with the state of step {last_step}, the last output step before it)"
            );
            let reason = EndReason::BlowUp {
                step,
                particle,
                message,
            };
            Ok((reason, Some(text)))
        }
        Err(other) => Err(other),
    }
}

/// What a finished run reports.
fn summary(
    scene: &Scene,
    engine: &dyn Engine,
    opts: &RunOptions,
    p: &Progress,
    reason: EndReason,
    error: Option<String>,
    verdict: Verdict,
) -> RunSummary {
    let wall = p.started.elapsed().as_secs_f64();
    let file_bytes = std::fs::metadata(&opts.output)
        .map(|m| m.len())
        .unwrap_or(0);
    let (step, steps_run) = (p.step, p.step - p.start_step);
    let simulated = steps_run as f64 * scene.physics.dt;
    RunSummary {
        output: opts.output.display().to_string(),
        run_id: opts.run_id,
        part: opts.part,
        backend: Backend::of_engine(engine.backend()),
        particles: scene.len(),
        step,
        time: step as f64 * scene.physics.dt,
        steps_run,
        wall_seconds: wall,
        engine_seconds: p.engine_seconds,
        steps_per_second: steps_run as f64 / wall.max(1e-9),
        reason,
        error,
        regime: verdict.regime,
        regime_detail: verdict.detail,
        regime_statistics: verdict.statistics,
        kinetic_energy_per_particle: p.ke_last,
        max_overlap: p.max_overlap,
        particle_frames: p.frames.0,
        contact_frames: p.frames.1,
        file_bytes,
        mb_per_time_unit: if simulated > 0.0 {
            file_bytes as f64 / 1e6 / simulated
        } else {
            0.0
        },
    }
}

fn run_end(step: u64, dt: f64, reason: EndReason, v: &Verdict, started: Instant) -> RunEnd {
    RunEnd {
        step,
        time: step as f64 * dt,
        reason,
        regime: v.regime,
        regime_detail: v.detail.clone(),
        wall_seconds: started.elapsed().as_secs_f64(),
        statistics: v.statistics.clone(),
    }
}

/// The step to end at: `end`, or earlier once the monitor knows when a run with
/// `until = "steady"` stops (rounded up to an energy sample, never before `now`).
fn stop_step(monitor: &Monitor, dt: f64, energy_interval: u64, now: u64, end: u64) -> u64 {
    let Some(t) = monitor.stop_time() else {
        return end;
    };
    let k = energy_interval.max(1);
    let step = ((t / dt - 1e-6).ceil() as u64).div_ceil(k) * k;
    step.max(now).min(end)
}

fn progress_bar(show: bool, len: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{bar:30} {percent:>3}% {msg} ETA {eta} ({elapsed})",
    ) {
        bar.set_style(style);
    }
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_fall_on_multiples() {
        assert_eq!(next_event(0, 100, &[10, 0, 3]), 3);
        assert_eq!(next_event(9, 100, &[10, 0, 3]), 10);
        assert_eq!(next_event(99, 100, &[10, 30]), 100);
        assert_eq!(next_event(5, 7, &[]), 7);
    }
}
