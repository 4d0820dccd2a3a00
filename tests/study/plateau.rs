//! The plateau flows every setting is measured on, and the jobs that make them.
//!
//! Two scenes (the default ζ = 1.5 rods at 32° and the near-sphere ζ = 1.01 scene at 27°)
//! are each spun up once per seed, at the reference setting, from Bagnold's start to their
//! plateau; every setting then branches from those same states for a measured stretch, so
//! that no setting pays (or is biased by) the transient, and the three branches of a
//! setting differ from the reference's only by the setting and by chaos. Each spin-up,
//! branch and cadence run is one job, run in a child process that writes its trajectory
//! and, once it is complete, its cost beside it in the work folder: a killed study
//! continues where it stopped.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use chute_formats::{EndReason, TrajectoryReader};
use chute_model::scene::Scene;
use chute_model::state::State;
use chute_sim::config::{RunConfig, RunLength};
use chute_sim::resume::{final_checkpoint, parts_of, prepare};
use chute_sim::run::{make_engine, run as run_sim, RunOptions, RunSummary};
use chute_sim::setup::{base_spheres, build_scene, default_cache_dir, scene_from};
use serde::{Deserialize, Serialize};
use toml::{Table, Value};

use crate::study::common::{cpu_seconds, load_average, Mode};

/// The seeds of every flow: three, so that their scatter (the chaos floor) has two degrees
/// of freedom and the plateau test over replicas may use it alone.
pub const SEEDS: [u64; 3] = [1, 2, 3];

/// k_n of the paper, in units of m g / l: what [`Setting::Stiffness`] scales.
pub const PAPER_STIFFNESS: f64 = 2e5;

/// A setting a user would trade for speed; every other setting is the reference's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setting {
    /// Δt = t_c/50, the paper's k_n, skin 0.1 l, the f64 CPU engine.
    Reference,
    /// Δt = t_c/k, with this k.
    TimeStep(f64),
    /// k_n as this fraction of the paper's, at Δt = t_c/50 of the softer law.
    Stiffness(f64),
    /// The neighbour-list skin, in units of the particle length l.
    Skin(f64),
    /// The f32 GPU engine (on whatever adapter wgpu offers).
    Float32,
}

/// Every setting that is branched from the plateau states of every flow, the reference
/// first.
pub const SETTINGS: [Setting; 9] = [
    Setting::Reference,
    Setting::TimeStep(25.0),
    Setting::TimeStep(100.0),
    Setting::Stiffness(0.01),
    Setting::Stiffness(0.1),
    Setting::Skin(0.05),
    Setting::Skin(0.2),
    Setting::Skin(0.4),
    Setting::Float32,
];

impl Setting {
    /// The folder name of the setting's branches.
    pub fn key(&self) -> String {
        match self {
            Setting::Reference => "reference".into(),
            Setting::TimeStep(k) => format!("dt-{k}"),
            Setting::Stiffness(f) => format!("kn-{f}"),
            Setting::Skin(s) => format!("skin-{s}"),
            Setting::Float32 => "f32".into(),
        }
    }

    /// The setting as the report names it.
    pub fn label(&self) -> String {
        match self {
            Setting::Reference => "reference (t_c/50, k_n, skin 0.1 l, f64)".into(),
            Setting::TimeStep(k) => format!("Δt = t_c/{k}"),
            Setting::Stiffness(f) => format!("k_n × {f}"),
            Setting::Skin(s) => format!("skin {s} l"),
            Setting::Float32 => "f32 (GPU engine)".into(),
        }
    }

    /// Applies the setting to a scene table.
    fn edit(&self, scene: &mut Table) -> Result<()> {
        let length = number(scene, "particles", "length")?;
        let (section, key, value) = match *self {
            Setting::Reference => ("run", "backend", Value::from("cpu")),
            Setting::TimeStep(k) => ("run", "dt_over_tc", Value::from(1.0 / k)),
            Setting::Stiffness(f) => ("contact", "k_n_factor", Value::from(PAPER_STIFFNESS * f)),
            Setting::Skin(s) => ("run", "skin", Value::from(s * length)),
            Setting::Float32 => ("run", "backend", Value::from("gpu")),
        };
        set(scene, section, key, value);
        Ok(())
    }

    /// The setting's cost per simulated time unit relative to the reference, before it is
    /// measured: the step count (Δt ∝ 1/k and ∝ t_c ∝ k_n^(−1/2)), the skin's longer lists
    /// (today's report: 0.4 l cost 1.3 times 0.1 l), and the GPU engine on llvmpipe with
    /// one thread (measured on the default scene: 12 times the CPU engine's).
    pub fn expected_cost(&self) -> f64 {
        match *self {
            Setting::Reference => 1.0,
            Setting::TimeStep(k) => k / 50.0,
            Setting::Stiffness(f) => f.sqrt(),
            Setting::Skin(s) => 1.0 + (s - 0.1).max(0.0),
            Setting::Float32 => 12.0,
        }
    }
}

/// A plateau flow: a scene and how long it is spun up, branched and judged.
#[derive(Debug, Clone)]
pub struct Flow {
    /// Folder name.
    pub name: &'static str,
    /// What the report calls it.
    pub label: &'static str,
    /// The scene file it comes from.
    pub source: &'static str,
    /// The scene, as the study edits it (no seed, run length or output yet).
    pub scene: Table,
    /// Simulated time of each seed's spin-up from Bagnold's start.
    pub spin_up: f64,
    /// Simulated time of each branch, at first.
    pub branch: f64,
    /// The longest the branches of a setting are lengthened to while its replicas are
    /// judged relaxing or undetermined.
    pub max_branch: f64,
    /// Checkpoint interval of the branches: the length they were first run with (70 time
    /// units), so that a branch lengthened since is, bit for bit, the longer branch run
    /// from its start (a run reloads its engine from each checkpoint it writes, which
    /// moves its last bits: both must write theirs at the same steps).
    pub branch_checkpoint: f64,
    /// Simulated time of each cadence run.
    pub cadence_run: f64,
    /// Expected wall seconds per time unit of the reference on one core, before measuring.
    pub expected_seconds_per_time: f64,
}

/// Particle (and contact) frame interval of every branch: the default scene's.
pub const FRAME_INTERVAL: f64 = 0.25;
/// Energy sample interval (the plateau test's series).
pub const ENERGY_INTERVAL: f64 = 0.02;
/// Frame intervals of the cadence runs.
pub const CADENCES: [f64; 5] = [0.05, 0.1, 0.25, 0.5, 1.0];

/// The two plateau flows. The window and drift tolerance are the default scene's (28.3
/// time units, 5 % per window: in these small cells ⟨v_x⟩ wanders by a few per cent over
/// tens of time units, docs/model.md §7 "Replicas") for both; the near-sphere scene at 27°
/// (steady at 26° and 28°, docs/sim.md) starts with Bagnold's profile of surface velocity
/// 0.65, 0.6 v_s = 1.1 √(g d) between the plateaus of 26° and 28°. The f32 GPU engine runs
/// the rods only: on llvmpipe it costs 12 times the CPU engine, and the near-spheres' three
/// branches would add some 2 hours of one core. The quick mode shrinks the cells to 4l and
/// 5l at the same depth and runs everything a few time units.
pub fn flows(mode: Mode) -> Result<Vec<Flow>> {
    let mut rods: Table = include_str!("../../scenes/default.toml").parse()?;
    let mut spheres: Table = include_str!("../../scenes/reduced/zeta-1.01.toml").parse()?;
    set(&mut spheres, "", "inclination_deg", Value::from(27.0));
    set(
        &mut spheres,
        "insert",
        "surface_velocity",
        Value::from(0.65),
    );
    let (window, drift) = (mode.pick(1.0, 28.284), 0.05);
    for (scene, cell) in [(&mut rods, 4.0), (&mut spheres, 5.0)] {
        set(scene, "run", "window", Value::from(window));
        set(scene, "run", "drift_tolerance", Value::from(drift));
        if mode.quick {
            shrink_cell(scene, cell)?;
        }
    }
    let spin_up = mode.pick(3.0, 20.0);
    let (branch, branch_checkpoint) = (mode.pick(3.0, 140.0), mode.pick(3.0, 70.0));
    let max_branch = mode.pick(6.0, 280.0);
    let cadence_run = mode.pick(0.5, 4.0);
    let flow = |name, label, source, scene, seconds| Flow {
        name,
        label,
        source,
        scene,
        spin_up,
        branch,
        max_branch,
        branch_checkpoint,
        cadence_run,
        expected_seconds_per_time: mode.pick(0.45, 1.0) * seconds,
    };
    Ok(vec![
        flow(
            "zeta-1.5",
            "ζ = 1.5 rods, 32° (the default scene)",
            "scenes/default.toml",
            rods,
            2.7,
        ),
        flow(
            "zeta-1.01",
            "near-spheres ζ = 1.01, 27°",
            "scenes/reduced/zeta-1.01.toml",
            spheres,
            2.7,
        ),
    ])
}

/// The scene in a square cell of `lengths` × `lengths` particle lengths at the same
/// mass per base area (the count scaled with the area): the quick mode's tiny scenes.
fn shrink_cell(scene: &mut Table, lengths: f64) -> Result<()> {
    let size = scene
        .get("box")
        .and_then(|b| b.get("size_in_lengths"))
        .and_then(Value::as_array)
        .ok_or_else(|| anyhow!("box.size_in_lengths missing"))?;
    let side = |k: usize| size.get(k).and_then(Value::as_float).unwrap_or(f64::NAN);
    let area = side(0) * side(2);
    let height = side(1);
    let count = scene
        .get("particles")
        .and_then(|p| p.get("count"))
        .and_then(Value::as_integer)
        .ok_or_else(|| anyhow!("particles.count missing"))?;
    let scaled = (count as f64 * lengths * lengths / area).round() as i64;
    set(scene, "particles", "count", Value::from(scaled));
    let cell = vec![
        Value::from(lengths),
        Value::from(height),
        Value::from(lengths),
    ];
    set(scene, "box", "size_in_lengths", Value::from(cell));
    Ok(())
}

/// Sets `key` of `section` ("" for the top level), creating the section.
fn set(scene: &mut Table, section: &str, key: &str, value: Value) {
    let table = if section.is_empty() {
        scene
    } else {
        scene
            .entry(section)
            .or_insert_with(|| Value::Table(Table::new()))
            .as_table_mut()
            .expect("a scene section is a table")
    };
    table.insert(key.into(), value);
}

/// The number `key` of `section`.
fn number(scene: &Table, section: &str, key: &str) -> Result<f64> {
    let v = scene
        .get(section)
        .and_then(|s| s.get(key))
        .ok_or_else(|| anyhow!("{section}.{key} missing"))?;
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .ok_or_else(|| anyhow!("{section}.{key} is not a number"))
}

/// One run of the study.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Job {
    /// Flow `flow` from Bagnold's start to its plateau, seed `seed`, at the reference.
    SpinUp {
        /// Index into [`flows`].
        flow: usize,
        /// Seed.
        seed: u64,
    },
    /// The branch of `setting` from seed `seed`'s plateau state.
    Branch {
        /// Index into [`flows`].
        flow: usize,
        /// The setting.
        setting: Setting,
        /// Seed.
        seed: u64,
    },
    /// A short run from seed 1's plateau state at the reference, recording frames every
    /// `interval`: the file size and run time of an output cadence.
    Cadence {
        /// Index into [`flows`].
        flow: usize,
        /// Particle and contact frame interval.
        interval: f64,
    },
}

/// What a job cost, written beside its trajectory when it completed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobCost {
    /// Part files of the run this covers (`NAME.mcap`, `NAME.part1.mcap`, …): more than one
    /// when a completed run was lengthened later by continuing it from its last checkpoint.
    #[serde(default = "one_part")]
    pub parts: u32,
    /// Simulated time of the run.
    pub time: f64,
    /// Wall seconds of the run.
    pub wall_seconds: f64,
    /// CPU seconds of the job's process over the run (all its threads: engine, writer, and
    /// llvmpipe's for the GPU engine).
    pub cpu_seconds: f64,
    /// Simulated time, part of `time`, that processes killed before they recorded their
    /// cost ran (continued from their checkpoints since): their seconds are not in
    /// `wall_seconds` and `cpu_seconds`.
    #[serde(default)]
    pub unrecorded_time: f64,
    /// Bytes of the trajectory file.
    pub file_bytes: u64,
    /// 1-minute load average at the start and at the end of the run.
    pub load: [f64; 2],
}

fn one_part() -> u32 {
    1
}

impl JobCost {
    /// Wall seconds per simulated time unit.
    pub fn wall_per_time(&self) -> f64 {
        self.wall_seconds / self.recorded_time()
    }

    /// CPU seconds per simulated time unit.
    pub fn cpu_per_time(&self) -> f64 {
        self.cpu_seconds / self.recorded_time()
    }

    /// Simulated time whose seconds are recorded.
    fn recorded_time(&self) -> f64 {
        self.time - self.unrecorded_time
    }

    /// The cost of this run continued by `next`, the run of its new part: times, seconds
    /// and bytes add up, the load is this one's at the start and `next`'s at the end.
    fn followed_by(&self, next: &JobCost) -> JobCost {
        JobCost {
            parts: self.parts + next.parts,
            time: self.time + next.time,
            unrecorded_time: self.unrecorded_time + next.unrecorded_time,
            wall_seconds: self.wall_seconds + next.wall_seconds,
            cpu_seconds: self.cpu_seconds + next.cpu_seconds,
            file_bytes: self.file_bytes + next.file_bytes,
            load: [self.load[0], next.load[1]],
        }
    }
}

impl Job {
    /// Every job of the study: the spin-ups, then the branches, then the cadence runs.
    pub fn all(flows: &[Flow]) -> Vec<Job> {
        let mut jobs = Vec::new();
        for flow in 0..flows.len() {
            jobs.extend(SEEDS.map(|seed| Job::SpinUp { flow, seed }));
        }
        for flow in 0..flows.len() {
            for setting in SETTINGS {
                jobs.extend(Job::branches(flow, setting));
            }
            jobs.extend(CADENCES.map(|interval| Job::Cadence { flow, interval }));
        }
        jobs
    }

    /// The branches of `setting` of flow `flow`, one per seed of [`SEEDS`].
    pub fn branches(flow: usize, setting: Setting) -> [Job; SEEDS.len()] {
        SEEDS.map(|seed| Job::Branch {
            flow,
            setting,
            seed,
        })
    }

    /// The job's name: its trajectory's path in the work folder, without the extension.
    pub fn id(&self, flows: &[Flow]) -> String {
        match *self {
            Job::SpinUp { flow, seed } => format!("{}/spin-up/seed-{seed}", flows[flow].name),
            Job::Branch {
                flow,
                setting,
                seed,
            } => format!("{}/{}/seed-{seed}", flows[flow].name, setting.key()),
            Job::Cadence { flow, interval } => {
                format!("{}/cadence/every-{interval}", flows[flow].name)
            }
        }
    }

    /// The job named `id` (see [`Job::id`]).
    pub fn from_id(id: &str, flows: &[Flow]) -> Result<Job> {
        Job::all(flows)
            .into_iter()
            .find(|j| j.id(flows) == id)
            .ok_or_else(|| anyhow!("no job of the study is named {id}"))
    }

    /// The index of its flow.
    pub fn flow(&self) -> usize {
        match *self {
            Job::SpinUp { flow, .. } | Job::Branch { flow, .. } | Job::Cadence { flow, .. } => flow,
        }
    }

    /// Whether the job needs the spin-ups' states.
    pub fn is_spin_up(&self) -> bool {
        matches!(self, Job::SpinUp { .. })
    }

    /// Its trajectory file in the work folder `work`.
    pub fn trajectory(&self, work: &Path, flows: &[Flow]) -> PathBuf {
        work.join(format!("{}.mcap", self.id(flows)))
    }

    /// Its cost file, written when it completed.
    pub fn cost_file(&self, work: &Path, flows: &[Flow]) -> PathBuf {
        work.join(format!("{}.json", self.id(flows)))
    }

    /// Its trajectory's part files, in order: the first alone unless it was lengthened.
    pub fn parts(&self, work: &Path, flows: &[Flow]) -> Vec<PathBuf> {
        parts_of(&self.trajectory(work, flows))
    }

    /// Its cost, when it has completed to its full length (a run ends on a whole step, up
    /// to half a step from its length; 0.1 % is far more than that and far less than any
    /// lengthening).
    pub fn cost(&self, work: &Path, flows: &[Flow]) -> Option<JobCost> {
        self.recorded_cost(work, flows)
            .filter(|c| c.time >= self.length(work, flows) * (1.0 - 1e-3))
    }

    /// The cost file's record of the run completed so far, of whatever length: shorter
    /// than the job's when the study's runs were lengthened since.
    fn recorded_cost(&self, work: &Path, flows: &[Flow]) -> Option<JobCost> {
        let text = std::fs::read_to_string(self.cost_file(work, flows)).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Simulated time still to run: all of it, or what a lengthened run lacks.
    pub fn time_left(&self, work: &Path, flows: &[Flow]) -> f64 {
        let done = self.recorded_cost(work, flows).map_or(0.0, |c| c.time);
        (self.length(work, flows) - done).max(0.0)
    }

    /// Simulated time the job runs to: a branch's is its setting's length on record in the
    /// work folder ([`branch_length`]), a spin-up's or cadence run's its flow's.
    pub fn length(&self, work: &Path, flows: &[Flow]) -> f64 {
        match *self {
            Job::Branch { flow, setting, .. } => branch_length(work, flows, flow, setting),
            _ => self.time(flows),
        }
    }

    /// Simulated time of the run as the flow gives it (a branch's shortest length).
    pub fn time(&self, flows: &[Flow]) -> f64 {
        let f = &flows[self.flow()];
        match self {
            Job::SpinUp { .. } => f.spin_up,
            Job::Branch { .. } => f.branch,
            Job::Cadence { .. } => f.cadence_run,
        }
    }

    /// Expected wall seconds on one core of what is left to run (see [`Job::time_left`]),
    /// with the reference's cost per time unit `per_time` of its flow.
    pub fn expected_seconds(&self, work: &Path, flows: &[Flow], per_time: f64) -> f64 {
        let rate = self
            .measured_seconds_per_time(work, flows)
            .unwrap_or_else(|| {
                per_time
                    * match self {
                        Job::Branch { setting, .. } => setting.expected_cost(),
                        _ => 1.0,
                    }
            });
        self.time_left(work, flows) * rate
    }

    /// The mean wall seconds per time unit that the recorded runs of a branch's setting cost
    /// (its own shorter run and its other seeds'), `None` for other jobs and before any
    /// such run completed: what the setting's factor only guesses (the f32 engine's
    /// especially, which depends on the adapter).
    fn measured_seconds_per_time(&self, work: &Path, flows: &[Flow]) -> Option<f64> {
        let Job::Branch { flow, setting, .. } = *self else {
            return None;
        };
        let rates: Vec<f64> = Job::branches(flow, setting)
            .iter()
            .filter_map(|j| j.recorded_cost(work, flows))
            .filter(|c| c.recorded_time() > 0.0)
            .map(|c| c.wall_per_time())
            .collect();
        (!rates.is_empty()).then(|| rates.iter().sum::<f64>() / rates.len() as f64)
    }

    /// The scene text of the job's run: its flow with the job's seed, setting, length and
    /// output (a checkpoint at the end, the state the branches start from, and a branch's
    /// every [`Flow::branch_checkpoint`]).
    pub fn scene_text(&self, flows: &[Flow]) -> Result<String> {
        let f = &flows[self.flow()];
        let mut scene = f.scene.clone();
        let (seed, setting, frames) = match *self {
            Job::SpinUp { seed, .. } => (seed, Setting::Reference, FRAME_INTERVAL),
            Job::Branch { seed, setting, .. } => (seed, setting, FRAME_INTERVAL),
            Job::Cadence { interval, .. } => (SEEDS[0], Setting::Reference, interval),
        };
        setting.edit(&mut scene)?;
        let time = self.time(flows);
        let checkpoint = match self {
            Job::Branch { .. } => f.branch_checkpoint,
            _ => time,
        };
        set(&mut scene, "", "seed", Value::from(seed as i64));
        let run = scene
            .get_mut("run")
            .and_then(Value::as_table_mut)
            .ok_or_else(|| anyhow!("{}: no [run]", f.source))?;
        run.remove("max_duration");
        run.insert("until".into(), Value::from("duration"));
        run.insert("duration".into(), Value::from(time));
        for (key, value) in [
            ("particle_interval", frames),
            ("contact_interval", frames),
            ("energy_interval", ENERGY_INTERVAL),
            ("checkpoint_interval", checkpoint),
        ] {
            set(&mut scene, "output", key, Value::from(value));
        }
        Ok(toml::to_string(&scene)?)
    }

    /// The job's configuration.
    pub fn config(&self, flows: &[Flow]) -> Result<RunConfig> {
        self.config_lasting(flows, None)
    }

    /// The job's configuration, run for `duration` time units (if given) rather than the
    /// scene's length: recorded in its text, so that a continuation reads it back.
    fn config_lasting(&self, flows: &[Flow], duration: Option<f64>) -> Result<RunConfig> {
        let length = duration.map(|t| self.run_length(flows, t)).transpose()?;
        let text = RunConfig::stored_text(&self.scene_text(flows)?, length);
        RunConfig::parse(&self.id(flows), &text, None).map_err(|e| anyhow!("{e}"))
    }

    /// `duration` as whole checkpoint intervals of steps. Rounded to steps on its own, a
    /// duration of two intervals can end a step short of the second checkpoint (when an
    /// interval is k + 0.5 … k + 0.75 steps): the run would then end without the checkpoint
    /// that lengthening it later continues from.
    fn run_length(&self, flows: &[Flow], duration: f64) -> Result<RunLength> {
        let interval = match self {
            Job::Branch { .. } => flows[self.flow()].branch_checkpoint,
            _ => self.time(flows),
        };
        let checkpoint_steps = self.config(flows)?.cadence.checkpoint;
        let intervals = (duration / interval).round().max(1.0) as u64;
        Ok(RunLength::Steps(intervals * checkpoint_steps))
    }

    /// The scene the job's engine starts from: a spin-up's inserted layer, or the plateau
    /// state its spin-up ended in (clock at zero) with this job's physics.
    pub fn start(&self, work: &Path, flows: &[Flow]) -> Result<Scene> {
        let cfg = self.config(flows)?;
        let cache = default_cache_dir();
        let seed = match *self {
            Job::SpinUp { .. } => return Ok(build_scene(&cfg, cache.as_deref())?),
            Job::Branch { seed, .. } => seed,
            Job::Cadence { .. } => SEEDS[0],
        };
        let spin_up = Job::SpinUp {
            flow: self.flow(),
            seed,
        }
        .trajectory(work, flows);
        let checkpoint = final_checkpoint(&spin_up)
            .with_context(|| format!("the plateau state of {}", spin_up.display()))?;
        let mut state = State::from_checkpoint(&checkpoint);
        state.step = 0;
        state.time = 0.0;
        let base = base_spheres(&cfg, cache.as_deref())?;
        Ok(scene_from(&cfg, base, state)?)
    }

    /// Runs the job (in this process) and writes its cost file once it has completed. It
    /// continues from the run's last checkpoint where there is one to continue from: a run
    /// that completed shorter (the study's runs were lengthened since), or one whose process
    /// was killed (the study stopped, a session ended); a continuation is the run
    /// uninterrupted, bit for bit. Parts after the last checkpoint are removed first; with
    /// no checkpoint to continue from the run starts afresh.
    pub fn run(&self, work: &Path, flows: &[Flow]) -> Result<JobCost> {
        let resumable = self.resumable_part(work, flows)?;
        // The record of a completed shorter run holds while all its parts are kept.
        let earlier = self.recorded_cost(work, flows).filter(|c| {
            resumable
                .as_ref()
                .is_some_and(|(_, k)| c.parts as usize <= k + 1)
        });
        let done = earlier.as_ref().map_or(0.0, |c| c.time);
        let (load, cpu) = (load_average(), cpu_seconds());
        let (summary, path, from) = match &resumable {
            Some((part, _)) => self.continue_from(part, work, flows)?,
            None => self.run_from_start(work, flows)?,
        };
        if summary.reason != EndReason::Completed {
            bail!(
                "{}: ended {:?}: {:?}",
                path.display(),
                summary.reason,
                summary.error
            );
        }
        let kept = earlier.as_ref().map_or(0, |c| c.parts) as usize;
        let new_parts = &self.parts(work, flows)[kept..];
        let this = JobCost {
            parts: new_parts.len() as u32,
            time: summary.time - done,
            unrecorded_time: from - done,
            wall_seconds: summary.wall_seconds,
            cpu_seconds: cpu_seconds() - cpu,
            file_bytes: new_parts
                .iter()
                .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
                .sum(),
            load: [load, load_average()],
        };
        let cost = earlier.map_or(this.clone(), |e| e.followed_by(&this));
        let file = self.cost_file(work, flows);
        let partial = file.with_extension("json.partial");
        std::fs::write(&partial, serde_json::to_string_pretty(&cost)?)?;
        std::fs::rename(&partial, &file)?;
        Ok(cost)
    }

    /// The latest of the job's parts holding a checkpoint that the job's length lies
    /// beyond, and its index, the parts after it removed (what a killed process left after its last
    /// checkpoint; an unreadable part counts as holding none); `None`, every part but the
    /// first removed, where there is none (a run killed before its first checkpoint, or one
    /// that completed but was killed before it recorded its cost, whose seconds are lost).
    fn resumable_part(&self, work: &Path, flows: &[Flow]) -> Result<Option<(PathBuf, usize)>> {
        let steps = self
            .config_lasting(flows, Some(self.length(work, flows)))?
            .steps;
        let mut parts = self.parts(work, flows);
        while let Some(part) = parts.pop() {
            let checkpoint = TrajectoryReader::open(&part)
                .ok()
                .and_then(|r| r.last_checkpoint().ok().flatten())
                .map(|c| c.step);
            if checkpoint.is_some_and(|step| step < steps) {
                return Ok(Some((part, parts.len())));
            }
            if checkpoint.is_some() || !parts.is_empty() {
                std::fs::remove_file(&part)
                    .with_context(|| format!("remove {}", part.display()))?;
            }
        }
        Ok(None)
    }

    /// The job's run from its start into its first part file.
    fn run_from_start(&self, work: &Path, flows: &[Flow]) -> Result<(RunSummary, PathBuf, f64)> {
        let cfg = self.config_lasting(flows, Some(self.length(work, flows)))?;
        let scene = self.start(work, flows)?;
        let path = self.trajectory(work, flows);
        std::fs::create_dir_all(path.parent().expect("a job's folder"))?;
        let mut engine = make_engine(cfg.backend, &scene)?;
        let mut opts = RunOptions::new(&path, cfg.text.clone());
        opts.warnings = false;
        Ok((run_sim(&cfg, &scene, engine.as_mut(), &opts)?, path, 0.0))
    }

    /// The job's run continued from the last checkpoint of `part` to the job's length,
    /// into the next part; with the simulated time it continued from.
    fn continue_from(
        &self,
        part: &Path,
        work: &Path,
        flows: &[Flow],
    ) -> Result<(RunSummary, PathBuf, f64)> {
        let length = Some(self.run_length(flows, self.length(work, flows))?);
        let point = prepare(part, None, length, default_cache_dir().as_deref())?;
        let mut engine = make_engine(point.backend, &point.scene)?;
        let mut opts = point.run_options();
        opts.warnings = false;
        opts.replace = false;
        let summary = run_sim(&point.config, &point.scene, engine.as_mut(), &opts)?;
        Ok((summary, point.output, point.checkpoint.time))
    }
}

/// The file that records the branch length of `setting` of flow `flow`, once it was
/// lengthened.
fn length_file(work: &Path, flows: &[Flow], flow: usize, setting: Setting) -> PathBuf {
    work.join(flows[flow].name)
        .join(setting.key())
        .join("length.txt")
}

/// The length of the branches of `setting` of flow `flow`: the flow's, or the longer one
/// on record since they were lengthened ([`lengthen`]).
pub fn branch_length(work: &Path, flows: &[Flow], flow: usize, setting: Setting) -> f64 {
    std::fs::read_to_string(length_file(work, flows, flow, setting))
        .ok()
        .and_then(|t| t.trim().parse::<f64>().ok())
        .map_or(flows[flow].branch, |t| t.max(flows[flow].branch))
}

/// Lengthens the branches of `setting` of flow `flow` by one checkpoint interval, when
/// they are shorter than the flow's longest ([`Flow::max_branch`]): the study's next start
/// continues them from their checkpoints. Whether it did.
pub fn lengthen(work: &Path, flows: &[Flow], flow: usize, setting: Setting) -> Result<bool> {
    let f = &flows[flow];
    let now = branch_length(work, flows, flow, setting);
    if now + f.branch_checkpoint > f.max_branch * (1.0 + 1e-9) {
        return Ok(false);
    }
    let file = length_file(work, flows, flow, setting);
    std::fs::create_dir_all(file.parent().expect("a setting's folder"))?;
    let partial = file.with_extension("txt.partial");
    std::fs::write(&partial, format!("{}\n", now + f.branch_checkpoint))?;
    std::fs::rename(&partial, &file)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each setting changes exactly its own quantity of the reference's configuration, by
    /// the factor it names: the branches differ from the reference by nothing else.
    #[test]
    fn each_setting_changes_only_its_own_quantity() {
        let flows = flows(Mode { quick: false }).unwrap();
        let cfg = |setting| {
            Job::Branch {
                flow: 0,
                setting,
                seed: 2,
            }
            .config(&flows)
            .unwrap()
        };
        let reference = cfg(Setting::Reference);
        let physics = &reference.physics;
        let l = physics.shapes[0].length();
        assert_eq!(reference.seed, 2);
        assert!(
            (physics.contact.k_n / (PAPER_STIFFNESS * physics.shapes[0].mass() * 1.0 / l) - 1.0)
                .abs()
                < 1e-12
        );
        assert!((physics.dt / physics.contact_time() - 0.02).abs() < 1e-12);
        assert!((physics.skin / l - 0.1).abs() < 1e-12);
        let dt = cfg(Setting::TimeStep(100.0));
        assert!((dt.physics.dt / reference.physics.dt - 0.5).abs() < 1e-12);
        assert_eq!(dt.physics.contact.k_n, physics.contact.k_n);
        let soft = cfg(Setting::Stiffness(0.01));
        assert!((soft.physics.contact.k_n / physics.contact.k_n - 0.01).abs() < 1e-12);
        // Δt = t_c/50 of the softer law: t_c ∝ k_n^(−1/2), ten times longer.
        assert!((soft.physics.dt / physics.dt - 10.0).abs() < 1e-9);
        let skin = cfg(Setting::Skin(0.4));
        assert!((skin.physics.skin / l - 0.4).abs() < 1e-12);
        assert_eq!(skin.physics.dt, physics.dt);
        assert_eq!(cfg(Setting::Float32).backend.to_string(), "gpu");
        assert_eq!(reference.backend.to_string(), "cpu");
        // Every branch runs the flow's length with frames at the default scene's interval.
        let steps = (flows[0].branch / physics.dt).round() as u64;
        assert_eq!(reference.steps, steps);
        assert_eq!(
            reference.cadence.particles,
            (FRAME_INTERVAL / physics.dt).round() as u64
        );
    }

    /// Every length a branch is lengthened to ends on a checkpoint, which the next
    /// lengthening continues from: also where the checkpoint interval is k + 0.6 steps, so
    /// that two intervals rounded to steps on their own would end a step short of the
    /// second checkpoint (as the rods' k_n × 0.01 branches of 140 time units did, and then
    /// could not be lengthened).
    #[test]
    fn a_branch_of_any_length_ends_on_a_checkpoint() {
        let mut flows = flows(Mode { quick: false }).unwrap();
        let branch = Job::Branch {
            flow: 0,
            setting: Setting::Reference,
            seed: 1,
        };
        let dt = branch.config(&flows).unwrap().physics.dt;
        flows[0].branch_checkpoint = 1000.6 * dt;
        let interval = flows[0].branch_checkpoint;
        assert_ne!(
            2 * (interval / dt).round() as u64,
            (2.0 * interval / dt).round() as u64
        );
        for k in 1..=4u64 {
            let cfg = branch
                .config_lasting(&flows, Some(k as f64 * interval))
                .unwrap();
            assert_eq!(cfg.cadence.checkpoint, 1001);
            assert_eq!(cfg.steps, k * 1001, "{k} intervals");
        }
    }

    /// The quick mode's tiny cells keep the full scenes' mass per base area.
    #[test]
    fn quick_cells_keep_the_mass_per_base_area() {
        let full = flows(Mode { quick: false }).unwrap();
        let quick = flows(Mode { quick: true }).unwrap();
        for (f, q) in full.iter().zip(&quick) {
            let job = |flows| Job::SpinUp { flow: 0, seed: 1 }.config(flows).unwrap();
            let per_area =
                |c: RunConfig| c.count as f64 / (c.physics.box_size.x * c.physics.box_size.z);
            let (a, b) = (
                per_area(job(std::slice::from_ref(f))),
                per_area(job(std::slice::from_ref(q))),
            );
            assert!((a / b - 1.0).abs() < 0.01, "{}: {a} against {b}", f.name);
        }
    }

    /// The quick rods flow with runs of 0.2 time units, a checkpoint every 0.2, and two
    /// work folders holding the same spin-up of seed 1; and its seed-1 reference branch.
    fn two_folders_of_one_spin_up() -> (Vec<Flow>, tempfile::TempDir, Job) {
        let mut flows = flows(Mode { quick: true }).unwrap();
        flows.truncate(1);
        flows[0].spin_up = 0.2;
        flows[0].branch = 0.2;
        flows[0].branch_checkpoint = 0.2;
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        let spin_up = Job::SpinUp { flow: 0, seed: 1 };
        spin_up.run(&a, &flows).unwrap();
        let file = spin_up.trajectory(&b, &flows);
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        std::fs::copy(spin_up.trajectory(&a, &flows), file).unwrap();
        let branch = Job::Branch {
            flow: 0,
            setting: Setting::Reference,
            seed: 1,
        };
        (flows, dir, branch)
    }

    /// The branch's last particle frame and the energy series the plateau test reads (the
    /// samples on the energy cadence and the run's last; a part's own last sample at its
    /// end is neither), as Debug text, which prints each f64 exactly: equal text, equal bits.
    fn last_frame_and_energy(branch: &Job, work: &Path, flows: &[Flow]) -> (String, String) {
        let last = branch.parts(work, flows).pop().unwrap();
        let reader = chute_formats::TrajectoryReader::open(&last).unwrap();
        let frames = reader
            .particle_frames(chute_formats::TimeWindow::ALL, 1)
            .unwrap();
        let cadence = branch.config(flows).unwrap().cadence.energy;
        let mut e = chute_sim::resume::energy_through(&last, &reader).unwrap();
        let end = e.last().unwrap().step;
        e.retain(|s| s.step % cadence == 0 || s.step == end);
        (
            format!("{:?}", frames.last().unwrap().unwrap()),
            format!("{e:?}"),
        )
    }

    /// A branch that completed and is lengthened later (a study rerun with longer
    /// branches) is continued from its last checkpoint into a part file, and the two parts
    /// are the longer branch run from the start, bit for bit: the same final state and the
    /// same energy series. The part a killed continuation left behind is removed first.
    #[test]
    fn a_branch_lengthened_later_is_the_longer_branch_bit_for_bit() {
        let (mut flows, dir, branch) = two_folders_of_one_spin_up();
        let (lengthened, fresh) = (dir.path().join("a"), dir.path().join("b"));
        branch.run(&lengthened, &flows).unwrap();
        flows[0].branch = 0.4;
        assert!(
            branch.cost(&lengthened, &flows).is_none(),
            "a shorter run is not done"
        );
        let stale = branch
            .trajectory(&lengthened, &flows)
            .with_extension("part1.mcap");
        std::fs::write(&stale, b"what a killed continuation left").unwrap();
        let cost = branch.run(&lengthened, &flows).unwrap();
        assert_eq!(cost.parts, 2);
        assert!(
            (cost.time - 0.4).abs() < 1e-4,
            "{}: not 0.4 to a step",
            cost.time
        );
        // The continuation starts where the record ends (up to the rounding of a clock
        // summed step by step against one read from a checkpoint).
        assert!(
            cost.unrecorded_time.abs() < 1e-9,
            "{}",
            cost.unrecorded_time
        );
        assert!(branch.cost(&lengthened, &flows).is_some());
        branch.run(&fresh, &flows).unwrap();
        assert_eq!(
            last_frame_and_energy(&branch, &lengthened, &flows),
            last_frame_and_energy(&branch, &fresh, &flows),
            "the lengthened branch differs from the fresh one"
        );
    }

    /// A run whose process was killed after a checkpoint, before it recorded its cost (its
    /// part's checkpoint at 0.4 beyond the record's 0.2), continues from that checkpoint,
    /// not from the record's end: the three parts are the branch run from the start, bit for
    /// bit, and the time the killed process ran is recorded as unrecorded, so that the cost
    /// per time unit counts only the seconds measured.
    #[test]
    fn a_branch_killed_after_a_checkpoint_continues_from_it_bit_for_bit() {
        let (mut flows, dir, branch) = two_folders_of_one_spin_up();
        let (killed, fresh) = (dir.path().join("a"), dir.path().join("b"));
        branch.run(&killed, &flows).unwrap();
        let record = std::fs::read(branch.cost_file(&killed, &flows)).unwrap();
        flows[0].branch = 0.4;
        branch.run(&killed, &flows).unwrap();
        // The second part's process "killed" before its cost was written.
        std::fs::write(branch.cost_file(&killed, &flows), record).unwrap();
        flows[0].branch = 0.6;
        let cost = branch.run(&killed, &flows).unwrap();
        assert_eq!(cost.parts, 3);
        assert!((cost.time - 0.6).abs() < 1e-4, "{}", cost.time);
        assert!(
            (cost.unrecorded_time - 0.2).abs() < 1e-4,
            "{}",
            cost.unrecorded_time
        );
        branch.run(&fresh, &flows).unwrap();
        assert_eq!(
            last_frame_and_energy(&branch, &killed, &flows),
            last_frame_and_energy(&branch, &fresh, &flows),
            "the continued branch differs from the fresh one"
        );
    }

    /// A branch is expected to cost what its setting's completed seeds cost per time unit,
    /// not the setting's guessed factor, once one has completed; a spin-up, the flow's rate.
    #[test]
    fn a_branch_is_expected_to_cost_what_its_completed_seeds_did() {
        let flows = flows(Mode { quick: true }).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let branch = |seed: usize| Job::branches(0, Setting::Float32)[seed - 1];
        let length = branch(2).length(dir.path(), &flows);
        let guessed = branch(2).expected_seconds(dir.path(), &flows, 1.0);
        assert!((guessed - length * Setting::Float32.expected_cost()).abs() < 1e-9);
        let done = JobCost {
            parts: 1,
            time: length,
            wall_seconds: 30.0 * length,
            cpu_seconds: 25.0 * length,
            unrecorded_time: 0.0,
            file_bytes: 1,
            load: [0.0; 2],
        };
        let file = branch(1).cost_file(dir.path(), &flows);
        std::fs::create_dir_all(file.parent().unwrap()).unwrap();
        std::fs::write(&file, serde_json::to_string(&done).unwrap()).unwrap();
        let measured = branch(2).expected_seconds(dir.path(), &flows, 1.0);
        assert!(
            (measured - 30.0 * length).abs() < 1e-9,
            "{measured} for {length}"
        );
        assert_eq!(branch(1).expected_seconds(dir.path(), &flows, 1.0), 0.0);
        let spin_up = Job::SpinUp { flow: 0, seed: 2 };
        let rate = spin_up.expected_seconds(dir.path(), &flows, 2.0) / spin_up.time(&flows);
        assert!((rate - 2.0).abs() < 1e-9);
    }

    /// A setting's branches are lengthened a checkpoint interval at a time up to the
    /// flow's longest, and then no more; a completed branch is then due again for what it
    /// lacks, and the other settings' branches are left as they are.
    #[test]
    fn lengthened_branches_are_due_again_up_to_the_longest() {
        let flows = flows(Mode { quick: false }).unwrap();
        let work = tempfile::tempdir().unwrap();
        let job = |setting| Job::Branch {
            flow: 0,
            setting,
            seed: 1,
        };
        let (f32_branch, reference) = (job(Setting::Float32), job(Setting::Reference));
        for j in [f32_branch, reference] {
            let cost = JobCost {
                parts: 1,
                time: 140.0,
                unrecorded_time: 0.0,
                wall_seconds: 1.0,
                cpu_seconds: 1.0,
                file_bytes: 1,
                load: [0.0, 0.0],
            };
            let file = j.cost_file(work.path(), &flows);
            std::fs::create_dir_all(file.parent().unwrap()).unwrap();
            std::fs::write(file, serde_json::to_string(&cost).unwrap()).unwrap();
        }
        assert!(f32_branch.cost(work.path(), &flows).is_some());
        for length in [210.0, 280.0] {
            assert!(lengthen(work.path(), &flows, 0, Setting::Float32).unwrap());
            assert_eq!(
                branch_length(work.path(), &flows, 0, Setting::Float32),
                length
            );
        }
        assert!(
            !lengthen(work.path(), &flows, 0, Setting::Float32).unwrap(),
            "past 280"
        );
        assert_eq!(f32_branch.length(work.path(), &flows), 280.0);
        assert!(f32_branch.cost(work.path(), &flows).is_none());
        assert_eq!(f32_branch.time_left(work.path(), &flows), 140.0);
        assert_eq!(reference.length(work.path(), &flows), 140.0);
        assert!(reference.cost(work.path(), &flows).is_some());
    }

    #[test]
    fn job_names_are_unique_and_read_back() {
        let flows = flows(Mode { quick: true }).unwrap();
        let jobs = Job::all(&flows);
        let mut ids: Vec<String> = jobs.iter().map(|j| j.id(&flows)).collect();
        for (job, id) in jobs.iter().zip(&ids) {
            assert_eq!(Job::from_id(id, &flows).unwrap(), *job);
        }
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), jobs.len());
    }
}
