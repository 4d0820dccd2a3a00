//! What a profile run produces: per width, a row of time-averaged fields at each grid
//! point, with the orientation histogram and the record of the inputs.

use serde::{Deserialize, Serialize};

use crate::params::{Grid, Params};

/// One input file as recorded in the metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// An earlier `chute-cg profile` into the same folder whose widths the folder kept when
/// widths were added to it (see [`crate::incremental`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EarlierCommand {
    /// Its command line, when run from the CLI.
    pub command_line: Option<String>,
    /// Seconds since the Unix epoch when it wrote its outputs.
    pub written_unix_seconds: u64,
    /// The widths it computed.
    pub widths: Vec<f64>,
}

/// Time-averaged fields of one width at one grid point. Velocity-like fields (V, ∂V, D, Q,
/// S, director) are `None` (missing) where ⟨ρ⟩ = 0, where the mass-weighted stresses
/// (σ^k, T^γ, T^k, T^k_direct) are 0; contact fields are `None` when no contact frame was
/// used.
/// Symmetric tensors are stored xx, xy, xz, yy, yz, zz; full tensors row-major. The
/// default row is at y = 0 with no mass and every other field missing.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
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
    /// T^k from fluctuations about V(y_i) at the particle centres (V of the time average,
    /// interpolated).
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
    /// The earlier commands whose widths these profiles took from a profile folder rather
    /// than computing them, oldest first (empty when every width was computed here).
    pub earlier_commands: Vec<EarlierCommand>,
}
