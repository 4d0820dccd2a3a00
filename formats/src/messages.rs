//! Message types of a chute trajectory file.
//!
//! Every message is encoded with bincode 2 (serde), fixed-width little-endian integers, in the
//! field order written here. Compatibility rule: a minor format version may only *append*
//! fields at the end of a message; readers ignore trailing bytes they do not know, so files of
//! a newer minor version stay readable by older readers. A major version change is refused.
//!
//! Vectors of 3-vectors (`Vec<[f32; 3]>`) are stored as a u64 element count followed by the
//! flat components, so numpy reads them with one `frombuffer`.

use serde::{Deserialize, Serialize};

/// Major version of the file format. Readers refuse files with a larger major version.
pub const FORMAT_MAJOR: u16 = 1;
/// Minor version of the file format (appended fields only).
pub const FORMAT_MINOR: u16 = 2;

/// Contact partner index encoding: values below [`BASE_FLAG`] are flowing particles.
pub const BASE_FLAG: u32 = 0x8000_0000;
/// Partner code of the flat wall at y = 0 touched by core end 0 of particle i
/// (spheres use end 0; rods lying flat have two wall contacts, ends 0 and 1).
pub const WALL_END0: u32 = 0xFFFF_FFF0;
/// Partner code of the flat wall touched by core end 1 of particle i.
pub const WALL_END1: u32 = 0xFFFF_FFF1;

/// What particle i touches in a contact, decoded from the u32 partner code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Partner {
    /// Another flowing particle, by index.
    Particle(u32),
    /// A fixed base sphere, by index into [`BaseParticles`].
    Base(u32),
    /// The flat wall y = 0, touched by core end 0 or 1 of particle i.
    Wall(u8),
}

impl Partner {
    /// Decodes a partner code (see [`BASE_FLAG`], [`WALL_END0`]).
    pub fn decode(code: u32) -> Partner {
        match code {
            WALL_END0 => Partner::Wall(0),
            WALL_END1 => Partner::Wall(1),
            c if c & BASE_FLAG != 0 => Partner::Base(c & !BASE_FLAG),
            c => Partner::Particle(c),
        }
    }

    /// Encodes this partner as a u32 code.
    #[inline]
    pub fn encode(self) -> u32 {
        match self {
            Partner::Particle(i) => i,
            Partner::Base(b) => b | BASE_FLAG,
            Partner::Wall(0) => WALL_END0,
            Partner::Wall(_) => WALL_END1,
        }
    }

    /// True for a fixed partner (base sphere or wall), which has infinite mass.
    pub fn is_fixed(self) -> bool {
        !matches!(self, Partner::Particle(_))
    }
}

/// Units of every dimensional quantity in the file, as text (for example "l" or "m").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Units {
    /// Unit of length.
    pub length: String,
    /// Unit of time.
    pub time: String,
    /// Unit of mass.
    pub mass: String,
}

/// One particle species: a spherocylinder of radius `radius` around a core segment of
/// length `core_length` (0 for a sphere).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Species {
    /// Sphero-radius r.
    pub radius: f64,
    /// Core segment length L_c (tip-to-tip length is L_c + 2r).
    pub core_length: f64,
    /// Material density ρ_p.
    pub density: f64,
    /// Particle mass m = ρ_p (π r² L_c + 4/3 π r³).
    pub mass: f64,
    /// Moment of inertia about the axis, I_∥.
    pub inertia_parallel: f64,
    /// Moment of inertia about an axis through the centre normal to the core, I_⊥.
    pub inertia_perpendicular: f64,
}

/// The parameters of the contact law (model.md §3): the one definition, which the scene
/// file builds, the engines read (`chute_model::contact`, whose sub-models each read their
/// own fields, and the GPU's uniform constants) and the header stores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactLaw {
    /// Normal spring stiffness k_n.
    pub k_n: f64,
    /// Tangential spring stiffness k_t.
    pub k_t: f64,
    /// Normal damping rate γ_n (force = γ_n m_r v_n).
    pub gamma_n: f64,
    /// Tangential damping rate γ_t.
    pub gamma_t: f64,
    /// Coulomb friction coefficient μ.
    pub mu: f64,
    /// Normal restitution coefficient e_n from which γ_n follows.
    pub e_n: f64,
}

/// The fixed base particles (spheres) above the flat wall at y = 0.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BaseParticles {
    /// Centres.
    pub centres: Vec<[f32; 3]>,
    /// Radii.
    pub radii: Vec<f32>,
}

/// Run header: the first message of every file, on channel [`crate::channels::HEADER`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    /// Major format version ([`FORMAT_MAJOR`] of the writer).
    pub format_major: u16,
    /// Minor format version.
    pub format_minor: u16,
    /// Version of the program that wrote the file (for example "chute-sim 0.1.0").
    pub software_version: String,
    /// Identifier shared by every part of one run (parts of a resumed run concatenate in time).
    pub run_id: u64,
    /// Part number within the run: 0 for the first file, 1 for the first resume, ...
    pub part: u32,
    /// The scene text exactly as given (TOML), or a description for generated scenes.
    pub scene_text: String,
    /// Units of the quantities in the file.
    pub units: Units,
    /// Box size L_x, L_y, L_z. The base is at y = 0; the box is open at the top.
    pub box_size: [f64; 3],
    /// Periodicity of x, y, z (minimum image on periodic axes).
    pub periodic: [bool; 3],
    /// Gravity vector g (sin θ, −cos θ, 0).
    pub gravity: [f64; 3],
    /// Chute inclination θ in degrees.
    pub inclination_deg: f64,
    /// Time step Δt.
    pub dt: f64,
    /// Random seed of the run.
    pub seed: u64,
    /// Contact law.
    pub contact_law: ContactLaw,
    /// Binary contact duration t_c of the lightest flowing pair (m_r = m/2). Stored right
    /// after the law's parameters, as in every file of format 1 (it was the law's last
    /// field: the bytes are the same).
    pub contact_time: f64,
    /// Particle species table.
    pub species: Vec<Species>,
    /// Species index of every flowing particle (length N_p).
    pub particle_species: Vec<u16>,
    /// Fixed base spheres.
    pub base: BaseParticles,
    /// Height of the flat wall under the base (0 in chute scenes); `None` when absent.
    pub wall_y: Option<f64>,
    /// Steps between particle frames (0: not recorded).
    pub particle_interval: u64,
    /// Steps between contact frames (0: not recorded). A multiple of `particle_interval`.
    pub contact_interval: u64,
}

/// One snapshot of the flowing particles, on channel [`crate::channels::PARTICLES`].
/// Orientation: the rod axis u is the body-frame x axis rotated by the unit quaternion q,
/// stored as `[x, y, z, w]` (glam's order).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ParticleFrame {
    /// Time step index.
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// Centres of mass.
    pub positions: Vec<[f32; 3]>,
    /// Unit quaternions `[x, y, z, w]`; the axis is q · (1, 0, 0).
    pub orientations: Vec<[f32; 4]>,
    /// Centre-of-mass velocities.
    pub velocities: Vec<[f32; 3]>,
    /// Angular velocities in the world frame.
    pub angular_velocities: Vec<[f32; 3]>,
}

/// All contacts at one step, on channel [`crate::channels::CONTACTS`]. Each contact appears
/// once: particle `i[k]` touches partner `j[k]` (a code, see [`Partner`]); the force on j is
/// minus the force on i.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ContactFrame {
    /// Time step index (a step that also has a particle frame).
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// Index of the flowing particle i.
    pub i: Vec<u32>,
    /// Partner code of j.
    pub j: Vec<u32>,
    /// Force on i from j, F_ij.
    pub force: Vec<[f32; 3]>,
    /// Contact point c (inside the box, wrapped on periodic axes).
    pub point: Vec<[f32; 3]>,
}

/// Kinetic energy at one step, on channel [`crate::channels::ENERGY`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EnergySample {
    /// Time step index.
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// Translational kinetic energy Σ m v²/2 of the flowing particles.
    pub translational: f64,
    /// Rotational kinetic energy Σ ω·Iω/2.
    pub rotational: f64,
    /// Mean down-slope velocity of the flowing particles.
    pub mean_velocity_x: f64,
    /// Total force that the flowing particles exert on the fixed base spheres and the wall
    /// at this step (minus the force those exert on the flow), from the force pass of the
    /// step. In steady flow its time average is M g: (M g sin θ, −M g cos θ, 0). Appended in
    /// format 1.1; `None` in files of format 1.0.
    pub base_traction: Option<[f64; 3]>,
}

/// Flow regime of a run (model.md §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Regime {
    /// Kinetic energy decays to rest.
    Arrested,
    /// Kinetic energy reaches a plateau.
    Steady,
    /// Kinetic energy keeps growing.
    Accelerating,
    /// Too short a series to say.
    Undetermined,
    /// The stress balance holds but the flow has not reached its plateau: the transient is
    /// not over before the window, or ⟨v_x⟩ or the kinetic energy still drift across it
    /// (format 1.2; a 1.1 reader cannot decode the end record of a run that ended so).
    Relaxing,
}

/// Why a run (or a part of it) ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EndReason {
    /// Reached the requested duration.
    Completed,
    /// Stopped by a signal (Ctrl-C); the last checkpoint allows a resume.
    Interrupted,
    /// Stopped by the blow-up guard.
    BlowUp {
        /// Step at which the guard fired.
        step: u64,
        /// Particle that triggered it.
        particle: u32,
        /// What went wrong and what to do about it.
        message: String,
    },
}

impl EndReason {
    /// The end in one word, as `chute-sim run --json` writes it: `completed`,
    /// `interrupted` or `blow-up`.
    pub fn name(&self) -> &'static str {
        match self {
            EndReason::Completed => "completed",
            EndReason::Interrupted => "interrupted",
            EndReason::BlowUp { .. } => "blow-up",
        }
    }
}

/// Last message of a part, on channel [`crate::channels::RUN_END`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEnd {
    /// Last completed step.
    pub step: u64,
    /// Simulated time at that step.
    pub time: f64,
    /// Why the part ended.
    pub reason: EndReason,
    /// Regime verdict of the kinetic-energy series.
    pub regime: Regime,
    /// One line explaining the verdict (slopes, plateau level).
    pub regime_detail: String,
    /// Wall-clock seconds spent.
    pub wall_seconds: f64,
    /// The statistics behind the verdict. Appended in format 1.1; `None` in files of
    /// format 1.0 and for runs too short to judge.
    pub statistics: Option<RegimeStatistics>,
}

/// A mean with its standard error (block averaging; NaN when it cannot be estimated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Its standard error (one σ).
    pub error: f64,
}

/// What the regime monitor measured over the window it judged (format 1.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegimeStatistics {
    /// Start and end time of the window the verdict judged.
    pub window: [f64; 2],
    /// Start of the first window found steady; `None` when none was.
    pub steady_start: Option<f64>,
    /// The window to time-average (steady flow after its steady window); `None` when the run
    /// was not found steady.
    pub averaging_window: Option<[f64; 2]>,
    /// Mean acceleration of the flowing mass from the base traction,
    /// a = g sin θ − F_x / M, as a fraction of g sin θ.
    pub acceleration: Estimate,
    /// Slope of the mean x velocity against time, as a fraction of g sin θ (the second,
    /// independent estimate of a).
    pub velocity_slope: Estimate,
    /// Traction ratio F_x / |F_y| on the base (tan θ in steady flow).
    pub traction_ratio: Estimate,
    /// Relative change of the kinetic energy across the window (slope × window / mean).
    pub kinetic_energy_trend: Estimate,
    /// Mean x velocity of the flowing particles.
    pub mean_velocity_x: Estimate,
    /// Kinetic energy per flowing particle (translational + rotational).
    pub kinetic_energy: Estimate,
    /// Integrated autocorrelation time of the series (the longest of a, v_x and KE), in
    /// time units; blocks are longer than this.
    pub correlation_time: f64,
    /// Number of blocks the errors were estimated from.
    pub blocks: u32,
    /// The plateau test (format 1.2; `None` in files of format 1.1).
    pub plateau: Option<PlateauTest>,
}

/// The plateau test of a judged window (format 1.2): where the transient ends, how much
/// the window still drifts, and the exponential approach it drifts along.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlateauTest {
    /// Largest relative drift per window length of ⟨v_x⟩ and of the kinetic energy for a
    /// steady verdict (`run.drift_tolerance`).
    pub drift_tolerance: f64,
    /// End of the initial transient: the latest truncation point (the later of MSER-5 and
    /// the maximum effective sample size) of ⟨v_x⟩, the kinetic energy and the traction
    /// ratio over the run up to the window's end; `None` when one of them has not ended in
    /// the first half of the run.
    pub transient_end: Option<f64>,
    /// Relative drift of ⟨v_x⟩ per window length (slope × window / mean).
    pub velocity_drift: Estimate,
    /// Relative drift of the kinetic energy per window length.
    pub kinetic_energy_drift: Estimate,
    /// The fitted approach v∞ − A e^(−t/T) of ⟨v_x⟩, where the fit is determined (windows
    /// judged relaxing).
    pub approach: Option<PlateauApproach>,
}

/// ⟨v_x⟩(t) ≈ v∞ − A e^(−(t − t₀)/T), fitted over the run's last stretch (format 1.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlateauApproach {
    /// The plateau v∞ with its standard error.
    pub plateau: Estimate,
    /// The amplitude A at t₀.
    pub amplitude: f64,
    /// The relaxation time T.
    pub relaxation_time: f64,
    /// The origin t₀ of the fit.
    pub origin: f64,
    /// The earliest end of a window (of the run's length) over which the fitted curve
    /// changes by at most half the drift tolerance: when the run would be steady.
    pub steady_by: f64,
}

/// Tangential spring of one contact, kept while the pair overlaps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TangentialSpring {
    /// Flowing particle i.
    pub i: u32,
    /// Partner code of j.
    pub j: u32,
    /// Spring elongation ξ of the (i, j) contact.
    pub xi: [f64; 3],
}

/// Full state for an exact resume, on channel [`crate::channels::CHECKPOINT`]. Stored in f64,
/// which holds an f32 engine state exactly.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Step of the state.
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// Backend that produced the state ("cpu" or "gpu"); a bit-exact resume uses the same.
    pub backend: String,
    /// Centres of mass.
    pub positions: Vec<[f64; 3]>,
    /// Unit quaternions `[x, y, z, w]`.
    pub orientations: Vec<[f64; 4]>,
    /// Velocities.
    pub velocities: Vec<[f64; 3]>,
    /// Angular velocities (world frame).
    pub angular_velocities: Vec<[f64; 3]>,
    /// Tangential springs of the contacts open at this step.
    pub tangential_springs: Vec<TangentialSpring>,
    /// Backend-specific extra state (opaque bytes; empty when none), such as the
    /// reference positions of the neighbour list.
    pub engine_state: Vec<u8>,
}
