//! Scene files in TOML: parsing, validation with errors that name the key, the value and the
//! line, and the derived quantities (N_p, k_n, t_c, γ_n, Δt, output cadences in steps).
//!
//! The keys are documented in `docs/sim.md`; the built-in default scene is
//! [`DEFAULT_SCENE`].

use std::fmt;
use std::ops::Range;

use chute_model::contact::{damping, from_restitution, ContactLaw};
use chute_model::scene::{Physics, Shape};
use glam::DVec3;
use serde::Deserialize;
use toml::Spanned;

/// The scene used when `chute-sim` is given no file: a reduced chute of ζ = 1.5 rods (the
/// paper's particles, contact law and base, a third of its depth) in a 6l × 6l periodic
/// cell at 32°, run until steady, which takes a few minutes on two CPU cores.
pub const DEFAULT_SCENE: &str = include_str!("../../scenes/default.toml");

/// A scene file that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// File name (or `<built-in default>`).
    pub file: String,
    /// 1-based line of the offending key, when known.
    pub line: Option<usize>,
    /// Dotted key, such as `contact.e_n` (empty when the error is not about one key).
    pub key: String,
    /// What is wrong, including the value.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": key `{}`", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

/// Which engine runs the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The f64 CPU engine.
    Cpu,
    /// The wgpu engine (f32).
    Gpu,
    /// The GPU when an adapter exists, else the CPU.
    Auto,
}

/// Floating-point precision requested; each engine has one (CPU f64, GPU f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Whatever the backend uses.
    Auto,
    /// Single precision: the GPU engine.
    F32,
    /// Double precision: the CPU engine.
    F64,
}

/// How the rough base is made (model.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BaseKind {
    /// The paper's base (default): the lowest spheres of a slab settled under gravity onto
    /// the wall, so that their centres span about one diameter in height.
    Slab,
    /// A disordered monolayer of spheres resting on the wall (every centre at y = R), at a
    /// 2D coverage. Too smooth for a steady flow (model.md §2); kept for comparison.
    Settled,
    /// Sphere centres at random positions on the wall (overlaps allowed), by count.
    Random,
    /// No base spheres: the flat wall only.
    None,
}

/// What ends a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Until {
    /// The run length (`run.duration` or `run.steps`).
    Duration,
    /// Steady flow held for `run.average_duration` after the first steady window, or
    /// `run.max_duration`.
    Steady,
}

/// Block compression of the output file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CompressionKind {
    /// zstd (default: best ratio at streaming speed).
    Zstd,
    /// lz4 (fastest).
    Lz4,
    /// Uncompressed.
    None,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    title: Option<String>,
    seed: Option<Spanned<u64>>,
    inclination_deg: Spanned<f64>,
    gravity: Option<Spanned<f64>>,
    particles: ParticlesSection,
    contact: ContactSection,
    #[serde(rename = "box")]
    cell: BoxSection,
    base: Option<BaseSection>,
    insert: Option<InsertSection>,
    run: RunSection,
    output: Option<OutputSection>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParticlesSection {
    zeta: Option<Spanned<f64>>,
    length: Option<Spanned<f64>>,
    radius: Option<Spanned<f64>>,
    core_length: Option<Spanned<f64>>,
    density: Spanned<f64>,
    count: Option<Spanned<i64>>,
    total_mass: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactSection {
    k_n: Option<Spanned<f64>>,
    k_n_factor: Option<Spanned<f64>>,
    e_n: Spanned<f64>,
    kt_over_kn: Option<Spanned<f64>>,
    mu: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxSection {
    size: Option<Spanned<[f64; 3]>>,
    size_in_lengths: Option<Spanned<[f64; 3]>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct BaseSection {
    kind: Option<Spanned<BaseKind>>,
    radius: Option<Spanned<f64>>,
    coverage: Option<Spanned<f64>>,
    count: Option<Spanned<i64>>,
    cut_height: Option<Spanned<f64>>,
    seed: Option<Spanned<u64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct InsertSection {
    solid_fraction: Option<Spanned<f64>>,
    gap: Option<Spanned<f64>>,
    surface_velocity: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunSection {
    duration: Option<Spanned<f64>>,
    steps: Option<Spanned<i64>>,
    dt_over_tc: Option<Spanned<f64>>,
    skin: Option<Spanned<f64>>,
    backend: Option<Spanned<Backend>>,
    precision: Option<Spanned<Precision>>,
    until: Option<Spanned<Until>>,
    max_duration: Option<Spanned<f64>>,
    average_duration: Option<Spanned<f64>>,
    window: Option<Spanned<f64>>,
    steady_tolerance: Option<Spanned<f64>>,
    drift_tolerance: Option<Spanned<f64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputSection {
    particles: Option<bool>,
    particle_interval: Option<Spanned<f64>>,
    contacts: Option<bool>,
    contact_interval: Option<Spanned<f64>>,
    energy_interval: Option<Spanned<f64>>,
    checkpoint_interval: Option<Spanned<f64>>,
    compression: Option<CompressionKind>,
    chunk_size: Option<Spanned<i64>>,
}

/// The base as the scene asks for it.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseSpec {
    /// Kind of base.
    pub kind: BaseKind,
    /// Sphere radius R.
    pub radius: f64,
    /// Target 2D coverage (settled base): N_b π R² / (L_x L_z).
    pub coverage: f64,
    /// Number of spheres: given (random), from the coverage (settled), the paper's count per
    /// area (slab, N_b = round(385/256 · L_x L_z / (2R)²)), or 0 for a slab cut at
    /// `cut_height`, whose count is known only once it has settled.
    pub count: usize,
    /// Slab: height (absolute, above the wall y = 0) below which settled centres are kept;
    /// `None` keeps the `count` lowest centres instead.
    pub cut_height: Option<f64>,
    /// Seed of the base.
    pub seed: u64,
}

impl BaseSpec {
    /// One line for the derived values: kind, count or cut, radius.
    pub fn describe(&self) -> String {
        match self.cut_height {
            Some(h) => format!("{:?} cut at y < {h:.4} (R = {:.4})", self.kind, self.radius),
            None => format!(
                "{:?} of {} spheres (R = {:.4})",
                self.kind, self.count, self.radius
            ),
        }
    }
}

/// Where flowing particles are inserted.
#[derive(Debug, Clone, PartialEq)]
pub struct InsertSpec {
    /// Solid fraction of the inserted layer (sets its height).
    pub solid_fraction: f64,
    /// Clearance between the top of the base and the lowest particle surface.
    pub gap: f64,
    /// Down-slope velocity of the top of the inserted layer, with Bagnold's profile
    /// v_s (1 − (1 − s)^{3/2}) below it (s the height fraction in the layer); 0: at rest.
    pub surface_velocity: f64,
}

/// Output cadence, in steps (0: not recorded).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence {
    /// Steps between particle frames.
    pub particles: u64,
    /// Steps between contact frames (a multiple of `particles`).
    pub contacts: u64,
    /// Steps between kinetic-energy samples.
    pub energy: u64,
    /// Steps between checkpoints.
    pub checkpoint: u64,
}

/// A fully validated scene with every derived quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// File the scene came from.
    pub source: String,
    /// The scene text exactly as given.
    pub text: String,
    /// Optional title.
    pub title: String,
    /// Master seed (insertion; the base seed defaults to it).
    pub seed: u64,
    /// The physics of the run: the species of the flowing particles (one), the contact
    /// law with γ_n from e_n for a flowing pair, gravity |g| (sin θ, −cos θ, 0), the chute
    /// cell, Δt and the skin. The engines' scene holds it as it is (`setup::scene_from`).
    pub physics: Physics,
    /// Number of flowing particles N_p.
    pub count: usize,
    /// Inclination θ in degrees.
    pub inclination_deg: f64,
    /// Rough base.
    pub base: BaseSpec,
    /// Insertion of the flowing particles.
    pub insert: InsertSpec,
    /// Steps to run (with `until = "steady"`: at most).
    pub steps: u64,
    /// The regime monitor's window, tolerance and stop rule.
    pub monitor: crate::regime::Settings,
    /// Output cadence in steps.
    pub cadence: Cadence,
    /// Compression of the output.
    pub compression: CompressionKind,
    /// Target chunk size of the output in bytes.
    pub chunk_size: u64,
    /// Backend requested.
    pub backend: Backend,
    /// Precision requested.
    pub precision: Precision,
    /// Where the keys that set the sizes were given, for the limit checks' messages.
    pub origins: Origins,
}

/// A key of the scene file and the line it is on (`None`: defaulted).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KeyAt {
    /// Dotted key, such as `particles.count`.
    pub key: String,
    /// 1-based line, when the key is in the file.
    pub line: Option<usize>,
}

/// The keys that set the particle count, the box, the run length and the output cadence.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Origins {
    /// `particles.count` or `particles.total_mass`.
    pub count: KeyAt,
    /// `box.size` or `box.size_in_lengths`.
    pub box_size: KeyAt,
    /// `run.steps`, `run.duration` or `run.max_duration` (no line for a command-line override).
    pub run_length: KeyAt,
    /// `output.particle_interval`.
    pub particle_interval: KeyAt,
    /// `output.contact_interval`.
    pub contact_interval: KeyAt,
    /// `output.checkpoint_interval`.
    pub checkpoint_interval: KeyAt,
}

/// Most particles (and, separately, base spheres) a run may have: a trajectory file names
/// contact partners by a 32-bit code whose top bit marks base spheres and whose last 16
/// values mark the wall (see `chute_formats::BASE_FLAG`).
pub const MAX_BODIES: u64 = chute_formats::BASE_FLAG as u64 - 16;

/// Most steps a run may have: step counts and times stay exact in an f64 (2^53).
pub const MAX_STEPS: u64 = 1 << 53;

/// Override of the run length from the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunLength {
    /// A number of steps.
    Steps(u64),
    /// A simulated duration.
    Duration(f64),
}

/// Marker of a run-length override recorded in the stored scene text, so that `resume`
/// continues to the length the run was started with.
pub const OVERRIDE_MARKER: &str = "# chute-sim override:";

impl RunConfig {
    /// Parses and validates `text` (from `source`, used in error messages), applying a
    /// run-length override from the command line.
    pub fn parse(
        source: &str,
        text: &str,
        length: Option<RunLength>,
    ) -> Result<RunConfig, ConfigError> {
        let ctx = Ctx { source, text };
        let file: SceneFile = toml::from_str(text).map_err(|e| ctx.toml_error(&e))?;
        let length = match length {
            Some(l) => Some(l),
            None => recorded_override(text),
        };
        build(&ctx, file, length)
    }

    /// The scene text to store in the file: the text as given, plus the run-length override
    /// (as a comment the loader reads back) when one was applied.
    pub fn stored_text(text: &str, length: Option<RunLength>) -> String {
        let without: String = text
            .lines()
            .filter(|l| !l.starts_with(OVERRIDE_MARKER))
            .map(|l| format!("{l}\n"))
            .collect();
        match length {
            None => text.to_string(),
            Some(RunLength::Steps(n)) => format!("{without}{OVERRIDE_MARKER} steps = {n}\n"),
            Some(RunLength::Duration(t)) => {
                format!("{without}{OVERRIDE_MARKER} duration = {t:e}\n")
            }
        }
    }

    /// The species of the flowing particles (a scene file has one).
    pub fn shape(&self) -> &Shape {
        &self.physics.shapes[0]
    }

    /// Mass of one flowing particle.
    pub fn particle_mass(&self) -> f64 {
        self.shape().mass()
    }

    /// Lines describing the derived quantities, for printing.
    pub fn describe(&self) -> Vec<String> {
        let (s, p) = (self.shape(), &self.physics);
        let c = &p.contact;
        let contact_time = p.contact_time();
        vec![
            format!(
                "particles: N_p = {}, ζ = {:.3}, l = {:.5}, r = {:.5}, L_c = {:.5}, m = {:.4e}, total mass {:.4e}",
                self.count,
                s.aspect_ratio(),
                s.length(),
                s.radius,
                s.core_length,
                s.mass(),
                s.mass() * self.count as f64
            ),
            format!(
                "contact: k_n = {:.4e}, k_t = {:.4e}, e_n = {}, γ_n = γ_t = {:.4e}, μ = {}",
                c.k_n, c.k_t, c.e_n, c.gamma_n, c.mu
            ),
            format!(
                "time: t_c = {:.4e}, Δt = {:.4e} (t_c/{:.1}), {} steps = {:.4} time units",
                contact_time,
                p.dt,
                contact_time / p.dt,
                self.steps,
                self.steps as f64 * p.dt
            ),
            format!(
                "box: {:.4} × {:.4} × {:.4}, θ = {}°, base {}",
                p.box_size.x,
                p.box_size.y,
                p.box_size.z,
                self.inclination_deg,
                self.base.describe()
            ),
            format!(
                "output every {} steps (particles), {} (contacts), {} (energy), {} (checkpoint)",
                self.cadence.particles,
                self.cadence.contacts,
                self.cadence.energy,
                self.cadence.checkpoint
            ),
            self.describe_start(),
        ]
    }

    /// How the layer starts and how the run is judged, in one line.
    fn describe_start(&self) -> String {
        let m = &self.monitor;
        let v = self.insert.surface_velocity;
        let start = if v == 0.0 {
            "at rest".to_string()
        } else {
            format!("with Bagnold's profile, surface velocity {v}")
        };
        format!(
            "start: {start}; regime windows of {:.4}, |a| tolerance {} of g sin θ, drift tolerance {} per window",
            m.window, m.tolerance, m.drift_tolerance
        )
    }
}

/// `N_p = 32 · round(M_T / (32 m))` (model.md §2: reproduces the paper's Table 1 counts);
/// `None` when that is not a whole number of at most [`MAX_BODIES`].
pub fn count_from_total_mass(total_mass: f64, particle_mass: f64) -> Option<usize> {
    let n = 32.0 * (total_mass / (32.0 * particle_mass)).round();
    whole(n, MAX_BODIES).map(|n| n as usize)
}

/// `x` as an integer when it is finite, ≥ 0 and at most `max` (after rounding): the
/// checked form of `x.round() as u64`, which saturates silently.
pub fn whole(x: f64, max: u64) -> Option<u64> {
    let r = x.round();
    (r.is_finite() && r >= 0.0 && r <= max as f64).then_some(r as u64)
}

fn recorded_override(text: &str) -> Option<RunLength> {
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with(OVERRIDE_MARKER))?;
    let rest = line[OVERRIDE_MARKER.len()..].trim();
    let (key, value) = rest.split_once('=')?;
    match key.trim() {
        "steps" => value.trim().parse().ok().map(RunLength::Steps),
        "duration" => value.trim().parse().ok().map(RunLength::Duration),
        _ => None,
    }
}

struct Ctx<'a> {
    source: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.text.len());
        self.text[..end].bytes().filter(|&b| b == b'\n').count() + 1
    }

    fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        ConfigError {
            file: self.source.to_string(),
            line: e.span().map(|s| self.line_of(s.start)),
            key: e.span().map_or(String::new(), |s| self.key_near(s.start)),
            message: e.message().trim().to_string(),
        }
    }

    /// The dotted key whose line holds byte `offset`: the `[section]` above it and the name
    /// left of the `=` (for a value spread over lines, the nearest line above with one).
    /// TOML's own errors carry only a span; this names the key they are about.
    fn key_near(&self, offset: usize) -> String {
        let end = offset.min(self.text.len());
        let line_end = self
            .text
            .get(end..)
            .and_then(|rest| rest.find('\n'))
            .map_or(self.text.len(), |k| end + k);
        let mut name = None;
        for line in self.text[..line_end].lines().rev() {
            let line = line.trim();
            if line.starts_with('#') {
                continue;
            }
            if let Some(header) = line.strip_prefix('[') {
                let section = header
                    .trim_start_matches('[')
                    .split(']')
                    .next()
                    .unwrap_or("");
                let section = section.trim();
                return match name {
                    Some(n) => format!("{section}.{n}"),
                    None => section.to_string(),
                };
            }
            if name.is_none() {
                if let Some((key, _)) = line.split_once('=') {
                    name = Some(key.trim().trim_matches('"').to_string());
                }
            }
        }
        name.unwrap_or_default()
    }

    fn key_at(&self, key: &str, span: Range<usize>) -> KeyAt {
        KeyAt {
            key: key.to_string(),
            line: (span.end > 0).then(|| self.line_of(span.start)),
        }
    }

    fn at(&self, span: Option<Range<usize>>, key: &str, message: String) -> ConfigError {
        ConfigError {
            file: self.source.to_string(),
            line: span.map(|s| self.line_of(s.start)),
            key: key.to_string(),
            message,
        }
    }

    /// A required-or-defaulted real in `[lo, hi]` (open ends when `open`).
    fn real(
        &self,
        v: &Option<Spanned<f64>>,
        key: &str,
        default: Option<f64>,
        ok: impl Fn(f64) -> bool,
        what: &str,
    ) -> Result<f64, ConfigError> {
        match v {
            Some(s) => {
                let x = *s.get_ref();
                if x.is_finite() && ok(x) {
                    Ok(x)
                } else {
                    Err(self.at(Some(s.span()), key, format!("value {x} {what}")))
                }
            }
            None => default.ok_or_else(|| self.at(None, key, "is required".to_string())),
        }
    }

    fn count(&self, v: &Spanned<i64>, key: &str, min: i64) -> Result<u64, ConfigError> {
        let x = *v.get_ref();
        if x >= min {
            Ok(x as u64)
        } else {
            Err(self.at(Some(v.span()), key, format!("value {x} must be ≥ {min}")))
        }
    }

    fn exactly_one<A, B>(
        &self,
        a: &Option<Spanned<A>>,
        b: &Option<Spanned<B>>,
        keys: (&str, &str),
    ) -> Result<(), ConfigError> {
        match (a, b) {
            (Some(_), Some(sb)) => Err(self.at(
                Some(sb.span()),
                keys.1,
                format!("give either `{}` or `{}`, not both", keys.0, keys.1),
            )),
            (None, None) => Err(self.at(
                None,
                keys.0,
                format!("one of `{}` or `{}` is required", keys.0, keys.1),
            )),
            _ => Ok(()),
        }
    }
}

const POSITIVE: &str = "must be positive";

/// The error for a box whose base would hold more spheres than a file can index.
fn too_many_base(ctx: &Ctx, box_key: &KeyAt, radius: f64) -> ConfigError {
    ConfigError {
        file: ctx.source.to_string(),
        line: box_key.line,
        key: box_key.key.clone(),
        message: format!(
            "the base of this box with base.radius = {radius} would hold more than the {MAX_BODIES} spheres a trajectory file can index"
        ),
    }
}

/// Densest solid fraction of a random packing (spheres; rods pack less densely): the
/// settled layer is never thinner than its particles' volume at this fraction.
pub const RANDOM_CLOSE_PACKING: f64 = 0.64;

/// What the settled layer of flowing particles needs in height, from the scene alone.
pub struct Room {
    /// Flowing particles.
    pub count: usize,
    /// Volume of one particle.
    pub volume: f64,
    /// Length of one particle (its reach in any orientation).
    pub reach: f64,
    /// Height of the base top (a lower bound before the base is made).
    pub base: f64,
}

impl Room {
    /// The least height, from the wall, that the settled layer needs in a cell of
    /// `lx · lz`: the base, the particles' volume at [`RANDOM_CLOSE_PACKING`] and one
    /// particle length above it. (The inserted layer starts dilute and may reach above the
    /// box: it falls into it.)
    pub fn needed(&self, lx: f64, lz: f64) -> f64 {
        let layer = self.count as f64 * self.volume / (lx * lz * RANDOM_CLOSE_PACKING);
        self.base + layer + self.reach
    }

    /// Why a layer that needs `needed` does not fit under a box top at `height`, or `None`.
    pub fn shortfall(&self, needed: f64, height: f64) -> Option<String> {
        (needed > height).then(|| {
            format!(
                "{} particles fill {:.4} of height even packed at the random close packing fraction {RANDOM_CLOSE_PACKING}, above a base top of at least {:.4}, and need a particle length ({:.4}) above that: {needed:.4} in all, but the box is {height:.4} high: give a taller box (at least {needed:.4}) or fewer particles",
                self.count,
                needed - self.base - self.reach,
                self.base,
                self.reach
            )
        })
    }
}

/// The lowest the base top can be before the base is made: a cut slab reaches its cut
/// height, any other base at least one sphere diameter.
fn thinnest_base(base: &BaseSpec) -> f64 {
    match (base.kind, base.cut_height) {
        (BaseKind::None, _) => 0.0,
        (BaseKind::Slab, Some(cut)) => cut.max(2.0 * base.radius),
        _ => 2.0 * base.radius,
    }
}

impl RunConfig {
    /// Refuses a scene whose particles cannot settle below the top of the box (they would
    /// flow above it, outside the cell chute-cg and the plots see), at the box's key.
    pub fn check_room(&self) -> Result<(), ConfigError> {
        let shape = self.shape();
        let layer = Room {
            count: self.count,
            volume: shape.mass() / shape.density,
            reach: shape.length(),
            base: thinnest_base(&self.base),
        };
        let size = self.physics.box_size;
        let needed = layer.needed(size.x, size.z);
        let Some(message) = layer.shortfall(needed, size.y) else {
            return Ok(());
        };
        let (at, count) = (&self.origins.box_size, &self.origins.count);
        Err(ConfigError {
            file: self.source.clone(),
            line: at.line,
            key: at.key.clone(),
            message: format!("{message} (the count is set at `{}`)", count.key),
        })
    }
}

/// Builds the validated scene from the parsed file, one section at a time.
fn build(ctx: &Ctx, f: SceneFile, length: Option<RunLength>) -> Result<RunConfig, ConfigError> {
    let seed = f.seed.as_ref().map(|s| *s.get_ref()).unwrap_or(1);
    let theta = ctx.real(
        &Some(f.inclination_deg.clone()),
        "inclination_deg",
        None,
        |x| (0.0..90.0).contains(&x),
        "must be in [0, 90) degrees",
    )?;
    let g = ctx.real(&f.gravity, "gravity", Some(1.0), |x| x > 0.0, POSITIVE)?;
    let shape = particle_shape(ctx, &f.particles)?;
    let (l, m) = (shape.length(), shape.mass());
    let (count, count_key) = particle_count(ctx, &f.particles, m)?;
    let contact = contact_law(ctx, &f.contact, (m, g, l))?;
    let cell = cell(ctx, &f.cell, l)?;
    let base = base_spec(
        ctx,
        f.base.as_ref().unwrap_or(&BaseSection::default()),
        &cell,
        l,
        seed,
    )?;
    let insert = insert_spec(
        ctx,
        f.insert.as_ref().unwrap_or(&InsertSection::default()),
        l,
    )?;
    let r = &f.run;
    let dt_over_tc = ctx.real(
        &r.dt_over_tc,
        "run.dt_over_tc",
        Some(0.02),
        |x| x > 0.0 && x <= 0.2,
        "must be in (0, 0.2] (Δt/t_c; t_c/50 = 0.02 is the default)",
    )?;
    let dt = dt_over_tc * damping::contact_time(contact.k_n, contact.e_n, m / 2.0);
    if !(dt > 0.0 && dt.is_finite()) {
        // Extreme sizes or densities overflow the mass or the stiffness (ζ = 1e308 gave
        // Δt = NaN, reported later against an output interval).
        return Err(ctx.at(
            None,
            "particles",
            format!(
                "the time step Δt = {dt} derived from the particle (length {}, ζ {}, mass {m:e}) and contact.k_n = {:e} is not a positive finite time: the values overflow; give physical particles.zeta, particles.length and particles.density",
                l,
                shape.aspect_ratio(),
                contact.k_n
            ),
        ));
    }
    let skin = ctx.real(&r.skin, "run.skin", Some(0.1 * l), |x| x > 0.0, POSITIVE)?;
    check_interaction_range(ctx, &cell, l, &base, skin)?;
    let monitor = monitor_settings(ctx, r, (l / g).sqrt())?;
    if theta == 0.0 && monitor.average_duration.is_some() {
        // Nothing drives a flow on a horizontal base: a settling layer looked steady.
        return Err(ctx.at(
            r.until.as_ref().map(|u| u.span()),
            "run.until",
            "\"steady\" needs a flow, and at inclination_deg = 0 nothing drives one: the layer only settles to rest; give run.duration, or incline the chute".into(),
        ));
    }
    let (steps, run_length_key) = run_length(ctx, r, length, dt, &monitor)?;
    let (backend, precision) = engine_choice(ctx, r)?;
    let output = output_cadence(ctx, f.output.as_ref(), dt)?;
    check_window_samples(
        ctx,
        r,
        f.output.as_ref(),
        monitor.window,
        output.cadence.energy as f64 * dt,
    )?;
    let gravity = g * DVec3::new(theta.to_radians().sin(), -theta.to_radians().cos(), 0.0);
    Ok(RunConfig {
        source: ctx.source.to_string(),
        text: ctx.text.to_string(),
        title: f.title.clone().unwrap_or_default(),
        seed,
        physics: chute_physics(shape, contact, gravity, cell.size, dt, skin),
        count,
        inclination_deg: theta,
        base,
        insert,
        steps,
        monitor,
        cadence: output.cadence,
        compression: output.compression,
        chunk_size: output.chunk_size,
        backend,
        precision,
        origins: Origins {
            count: count_key,
            box_size: cell.at,
            run_length: run_length_key,
            particle_interval: output.particle_interval,
            contact_interval: output.contact_interval,
            checkpoint_interval: output.checkpoint_interval,
        },
    })
}

/// The run loop warns above this overlap δ/r: the contacts are then stiffer than Δt
/// resolves well.
const OVERLAP_WARN: f64 = 0.1;
/// The engines stop above this overlap δ/r, nearly a radius: no contact of a resolved step
/// gets there, so the run is blowing up.
const OVERLAP_STOP: f64 = 0.9;

/// The physics of a chute: the cell is periodic downslope (x) and across the slope (z) and
/// bounded below by the flat wall y = 0 on which the base rests (model.md §2).
fn chute_physics(
    shape: Shape,
    contact: ContactLaw,
    gravity: DVec3,
    box_size: DVec3,
    dt: f64,
    skin: f64,
) -> Physics {
    Physics {
        shapes: vec![shape],
        contact,
        gravity,
        box_size,
        periodic: [true, false, true],
        wall_y: Some(0.0),
        dt,
        skin,
        overlap_warn: OVERLAP_WARN,
        overlap_stop: OVERLAP_STOP,
    }
}

/// The particle shape: (ζ, l) or (r, L_c), and the density.
fn particle_shape(ctx: &Ctx, p: &ParticlesSection) -> Result<Shape, ConfigError> {
    // Far outside this range the masses, forces and energies overflow (1e300 gave
    // "non-finite force … reduce the time step" mid-run) or underflow; any unit system of
    // real grains lies well inside it.
    let density = ctx.real(
        &Some(p.density.clone()),
        "particles.density",
        None,
        |x| (1e-12..=1e12).contains(&x),
        "must be in [1e-12, 1e12] (mass per volume in the scene's units; beyond it the forces and energies overflow the engines' floating point)",
    )?;
    let shape = match (&p.zeta, &p.radius) {
        (Some(_), Some(r)) => {
            return Err(ctx.at(
                Some(r.span()),
                "particles.radius",
                "give either `zeta` and `length` or `radius` and `core_length`, not both".into(),
            ))
        }
        (Some(_), None) => {
            if let Some(c) = &p.core_length {
                return Err(ctx.at(
                    Some(c.span()),
                    "particles.core_length",
                    "`core_length` goes with `radius`, not with `zeta`".into(),
                ));
            }
            let zeta = ctx.real(
                &p.zeta,
                "particles.zeta",
                None,
                |x| x >= 1.0,
                "must be ≥ 1 (ζ = l/(2r); 1 is a sphere)",
            )?;
            let length = ctx.real(&p.length, "particles.length", None, |x| x > 0.0, POSITIVE)?;
            Shape::from_aspect_ratio(length, zeta, density)
        }
        (None, Some(_)) => {
            if let Some(l) = &p.length {
                return Err(ctx.at(
                    Some(l.span()),
                    "particles.length",
                    "`length` goes with `zeta`, not with `radius`".into(),
                ));
            }
            let radius = ctx.real(&p.radius, "particles.radius", None, |x| x > 0.0, POSITIVE)?;
            let core = ctx.real(
                &p.core_length,
                "particles.core_length",
                Some(0.0),
                |x| x >= 0.0,
                "must be ≥ 0",
            )?;
            Shape {
                radius,
                core_length: core,
                density,
            }
        }
        (None, None) => {
            return Err(ctx.at(
                None,
                "particles.zeta",
                "give `zeta` and `length`, or `radius` and `core_length`".into(),
            ))
        }
    };
    Ok(shape)
}

/// N_p from `particles.count` or `particles.total_mass` (particle mass `m`), and the key
/// that gave it.
fn particle_count(ctx: &Ctx, p: &ParticlesSection, m: f64) -> Result<(usize, KeyAt), ConfigError> {
    ctx.exactly_one(
        &p.count,
        &p.total_mass,
        ("particles.count", "particles.total_mass"),
    )?;
    let count = if let Some(c) = &p.count {
        let n = ctx.count(c, "particles.count", 1)?;
        if n > MAX_BODIES {
            return Err(ctx.at(
                Some(c.span()),
                "particles.count",
                format!(
                    "value {n} is beyond the {MAX_BODIES} particles a trajectory file can index"
                ),
            ));
        }
        n as usize
    } else {
        let tm = ctx.real(
            &p.total_mass,
            "particles.total_mass",
            None,
            |x| x > 0.0,
            POSITIVE,
        )?;
        let span = p.total_mass.as_ref().map(|s| s.span());
        let n = count_from_total_mass(tm, m).ok_or_else(|| {
            ctx.at(
                span.clone(),
                "particles.total_mass",
                format!(
                    "value {tm} gives N_p = 32·round(M_T/(32 m)) = {:.4e} with m = {m:.4e}, beyond the {MAX_BODIES} particles a trajectory file can index",
                    tm / m
                ),
            )
        })?;
        if n == 0 {
            return Err(ctx.at(
                span,
                "particles.total_mass",
                format!("value {tm} gives N_p = 32·round(M_T/(32 m)) = 0 with m = {m:.4e}"),
            ));
        }
        n
    };
    let count_key = match &p.count {
        Some(c) => ctx.key_at("particles.count", c.span()),
        None => ctx.key_at(
            "particles.total_mass",
            p.total_mass.as_ref().map_or(0..0, |t| t.span()),
        ),
    };
    Ok((count, count_key))
}

/// The contact law, with γ_n from e_n for a flowing pair of mass `m` each; `k_n_factor` is
/// in units of m g / l.
fn contact_law(
    ctx: &Ctx,
    c: &ContactSection,
    (m, g, l): (f64, f64, f64),
) -> Result<ContactLaw, ConfigError> {
    ctx.exactly_one(&c.k_n, &c.k_n_factor, ("contact.k_n", "contact.k_n_factor"))?;
    let k_n = if c.k_n.is_some() {
        ctx.real(&c.k_n, "contact.k_n", None, |x| x > 0.0, POSITIVE)?
    } else {
        // k_n = K m g / l (model.md §3): the overlap under one particle weight is l/K.
        ctx.real(
            &c.k_n_factor,
            "contact.k_n_factor",
            None,
            |x| x > 0.0,
            POSITIVE,
        )? * m
            * g
            / l
    };
    let e_n = ctx.real(
        &Some(c.e_n.clone()),
        "contact.e_n",
        None,
        |x| x > 0.0 && x <= 1.0,
        "must be in (0, 1]",
    )?;
    let kt = ctx.real(
        &c.kt_over_kn,
        "contact.kt_over_kn",
        Some(2.0 / 7.0),
        |x| x >= 0.0,
        "must be ≥ 0",
    )?;
    let mu = ctx.real(
        &Some(c.mu.clone()),
        "contact.mu",
        None,
        |x| x >= 0.0,
        "must be ≥ 0",
    )?;
    Ok(from_restitution(k_n, e_n, m / 2.0, kt, mu))
}

/// The periodic cell as given: its size, the key that gave it and where, for the errors
/// that later checks make about it.
struct Cell {
    size: DVec3,
    key: &'static str,
    span: Range<usize>,
    at: KeyAt,
}

/// The cell from `box.size` or `box.size_in_lengths` (in particle lengths `l`).
fn cell(ctx: &Ctx, b: &BoxSection, l: f64) -> Result<Cell, ConfigError> {
    ctx.exactly_one(
        &b.size,
        &b.size_in_lengths,
        ("box.size", "box.size_in_lengths"),
    )?;
    let (size, key, scale) = match (&b.size, &b.size_in_lengths) {
        (Some(s), _) => (s, "box.size", 1.0),
        (None, Some(s)) => (s, "box.size_in_lengths", l),
        (None, None) => return Err(ctx.at(None, "box.size", "is required".into())),
    };
    let dims = *size.get_ref();
    if dims.iter().any(|&x| !(x.is_finite() && x > 0.0)) {
        return Err(ctx.at(
            Some(size.span()),
            key,
            format!("value {dims:?} must have three positive lengths"),
        ));
    }
    Ok(Cell {
        size: DVec3::from_array(dims) * scale,
        key,
        span: size.span(),
        at: ctx.key_at(key, size.span()),
    })
}

/// The rough base: its kind, sphere radius and count (from the cut height, the coverage or
/// the count the kind takes), and its seed (default: the scene's).
fn base_spec(
    ctx: &Ctx,
    bs: &BaseSection,
    cell: &Cell,
    l: f64,
    seed: u64,
) -> Result<BaseSpec, ConfigError> {
    let box_size = cell.size;
    let kind = bs
        .kind
        .as_ref()
        .map(|k| *k.get_ref())
        .unwrap_or(BaseKind::Slab);
    let radius = ctx.real(
        &bs.radius,
        "base.radius",
        Some(l / 2.0),
        |x| x > 0.0,
        POSITIVE,
    )?;
    // A cut inside the bottom layer keeps no sphere; one above the lowest three diameters
    // would reach the loose top of the settled slab.
    let cut_height = match &bs.cut_height {
        Some(_) => Some(ctx.real(
            &bs.cut_height,
            "base.cut_height",
            None,
            |h| h > radius && h <= 6.0 * radius,
            &format!("must be in (R, 6R] = ({radius}, {}]", 6.0 * radius),
        )?),
        None => None,
    };
    if kind != BaseKind::None && (box_size.x < 4.0 * radius || box_size.z < 4.0 * radius) {
        return Err(ctx.at(
            Some(cell.span.clone()),
            cell.key,
            format!(
                "box {:.4} × {:.4} (x × z) is smaller than two base spheres of radius base.radius = {radius} (needs ≥ 4R = {} on both)",
                box_size.x,
                box_size.z,
                4.0 * radius
            ),
        ));
    }
    if kind != BaseKind::Slab {
        if let Some(h) = &bs.cut_height {
            return Err(ctx.at(
                Some(h.span()),
                "base.cut_height",
                "only a slab base (kind = \"slab\") takes `cut_height`".into(),
            ));
        }
    }
    let (coverage, base_count) = base_coverage(ctx, bs, kind, radius, cut_height, cell)?;
    Ok(BaseSpec {
        kind,
        radius,
        coverage,
        count: base_count,
        cut_height,
        seed: bs.seed.as_ref().map(|s| *s.get_ref()).unwrap_or(seed),
    })
}

/// The base's coverage (area fraction of the spheres' disks) and sphere count: a slab's from
/// the paper's count per area (or 0, counted once cut, with `cut_height`), a settled base's
/// from `coverage`, a random base's from `count`; the keys another kind takes are errors.
fn base_coverage(
    ctx: &Ctx,
    bs: &BaseSection,
    kind: BaseKind,
    radius: f64,
    cut_height: Option<f64>,
    cell: &Cell,
) -> Result<(f64, usize), ConfigError> {
    let area = cell.size.x * cell.size.z;
    Ok(match kind {
        BaseKind::Slab => {
            if let Some(cv) = &bs.coverage {
                return Err(ctx.at(
                    Some(cv.span()),
                    "base.coverage",
                    "a slab base takes `cut_height` (or nothing), not `coverage`".into(),
                ));
            }
            if let Some(cn) = &bs.count {
                return Err(ctx.at(
                    Some(cn.span()),
                    "base.count",
                    "a slab base takes `cut_height` (or nothing), not `count`".into(),
                ));
            }
            let n = match cut_height {
                Some(_) => 0,
                None => crate::setup::slab_base_count(radius, cell.size)
                    .ok_or_else(|| too_many_base(ctx, &cell.at, radius))?,
            };
            (n as f64 * std::f64::consts::PI * radius * radius / area, n)
        }
        BaseKind::Settled => {
            if let Some(cn) = &bs.count {
                return Err(ctx.at(
                    Some(cn.span()),
                    "base.count",
                    "a settled base takes `coverage`, not `count`".into(),
                ));
            }
            // Random close packing of monodisperse disks is ≈ 0.84: above it a disordered
            // monolayer cannot be made.
            let cov = ctx.real(
                &bs.coverage,
                "base.coverage",
                Some(0.8),
                |x| x > 0.0 && x <= 0.84,
                "must be in (0, 0.84] (disordered disk packing)",
            )?;
            let n = whole(
                cov * area / (std::f64::consts::PI * radius * radius),
                MAX_BODIES,
            )
            .ok_or_else(|| too_many_base(ctx, &cell.at, radius))? as usize;
            (cov, n)
        }
        BaseKind::Random => {
            if let Some(cv) = &bs.coverage {
                return Err(ctx.at(
                    Some(cv.span()),
                    "base.coverage",
                    "a random base takes `count`, not `coverage`".into(),
                ));
            }
            let n = match &bs.count {
                Some(cn) => {
                    let n = ctx.count(cn, "base.count", 1)?;
                    if n > MAX_BODIES {
                        return Err(ctx.at(
                            Some(cn.span()),
                            "base.count",
                            format!("value {n} is beyond the {MAX_BODIES} base spheres a trajectory file can index"),
                        ));
                    }
                    n as usize
                }
                None => {
                    return Err(ctx.at(
                        bs.kind.as_ref().map(|k| k.span()),
                        "base.count",
                        "a random base needs `count`".into(),
                    ))
                }
            };
            (n as f64 * std::f64::consts::PI * radius * radius / area, n)
        }
        BaseKind::None => (0.0, 0),
    })
}

/// Insertion of the flowing particles: the solid fraction, the gap above the base and the
/// starting velocity profile.
fn insert_spec(ctx: &Ctx, ins: &InsertSection, l: f64) -> Result<InsertSpec, ConfigError> {
    Ok(InsertSpec {
        // Random sequential addition of rods jams near 0.3–0.38; 0.25 fills quickly.
        solid_fraction: ctx.real(
            &ins.solid_fraction,
            "insert.solid_fraction",
            Some(0.25),
            |x| x > 0.0 && x <= 0.3,
            "must be in (0, 0.3] (random insertion jams above)",
        )?,
        gap: ctx.real(
            &ins.gap,
            "insert.gap",
            Some(l / 2.0),
            |x| x >= 0.0,
            "must be ≥ 0",
        )?,
        surface_velocity: ctx.real(
            &ins.surface_velocity,
            "insert.surface_velocity",
            Some(0.0),
            |x| x.is_finite() && x.abs() <= 1e3,
            "must be a finite velocity of at most 1000 in the scene's units",
        )?,
    })
}

/// The engines' minimum image needs periodic lengths of at least twice the interaction
/// range (the largest pair reach plus the skin); checked here so that the error names the
/// file.
fn check_interaction_range(
    ctx: &Ctx,
    cell: &Cell,
    l: f64,
    base: &BaseSpec,
    skin: f64,
) -> Result<(), ConfigError> {
    let base_radius = if base.kind == BaseKind::None {
        0.0
    } else {
        base.radius
    };
    let range = l.max(l / 2.0 + base_radius) + skin;
    if cell.size.x < 2.0 * range || cell.size.z < 2.0 * range {
        return Err(ctx.at(
            Some(cell.span.clone()),
            cell.key,
            format!(
                "box {:.4} × {:.4} (x × z) is below twice the interaction range {range:.4} (particle length {l}, base radius {base_radius}, run.skin {skin}): the minimum image would miss contacts",
                cell.size.x, cell.size.z
            ),
        ));
    }
    Ok(())
}

/// Steps to run and the key that set them: a command-line override, `run.max_duration`
/// (until steady), `run.steps` or `run.duration`.
fn run_length(
    ctx: &Ctx,
    r: &RunSection,
    length: Option<RunLength>,
    dt: f64,
    monitor: &crate::regime::Settings,
) -> Result<(u64, KeyAt), ConfigError> {
    let steps_of = |t: f64, key: &KeyAt| -> Result<u64, ConfigError> {
        whole((t / dt).max(1.0), MAX_STEPS).ok_or_else(|| ConfigError {
            file: ctx.source.to_string(),
            line: key.line,
            key: key.key.clone(),
            message: format!(
                "value {t} is {:.3e} steps of Δt = {dt:.4e}, beyond the {MAX_STEPS} steps a run can count",
                t / dt
            ),
        })
    };
    let override_key = |what: &str| KeyAt {
        key: format!("--{what} (command line)"),
        line: None,
    };
    let steps_and_key = match length {
        Some(RunLength::Steps(n)) if n > MAX_STEPS => {
            let message = format!("value {n} is beyond the {MAX_STEPS} steps a run can count");
            return Err(ctx.at(None, &override_key("steps").key, message));
        }
        Some(RunLength::Steps(n)) => (n, override_key("steps")),
        Some(RunLength::Duration(t)) => {
            let key = override_key("duration");
            if !(t.is_finite() && t > 0.0) {
                return Err(ctx.at(None, &key.key, format!("value {t} {POSITIVE}")));
            }
            (steps_of(t, &key)?, key)
        }
        None if monitor.average_duration.is_some() => {
            let t = ctx.real(
                &r.max_duration,
                "run.max_duration",
                None,
                |x| x > 0.0,
                POSITIVE,
            )?;
            let key = ctx.key_at(
                "run.max_duration",
                r.max_duration.as_ref().map_or(0..0, |v| v.span()),
            );
            (steps_of(t, &key)?, key)
        }
        None => {
            ctx.exactly_one(&r.duration, &r.steps, ("run.duration", "run.steps"))?;
            if let Some(s) = &r.steps {
                (
                    ctx.count(s, "run.steps", 1)?,
                    ctx.key_at("run.steps", s.span()),
                )
            } else {
                let t = ctx.real(&r.duration, "run.duration", None, |x| x > 0.0, POSITIVE)?;
                let key = ctx.key_at(
                    "run.duration",
                    r.duration.as_ref().map_or(0..0, |v| v.span()),
                );
                (steps_of(t, &key)?, key)
            }
        }
    };
    Ok(steps_and_key)
}

/// `run.backend` and `run.precision`, checked against each other.
fn engine_choice(ctx: &Ctx, r: &RunSection) -> Result<(Backend, Precision), ConfigError> {
    let backend = r
        .backend
        .as_ref()
        .map(|b| *b.get_ref())
        .unwrap_or(Backend::Auto);
    let precision = r
        .precision
        .as_ref()
        .map(|p| *p.get_ref())
        .unwrap_or(Precision::Auto);
    let clash = matches!(
        (backend, precision),
        (Backend::Cpu, Precision::F32) | (Backend::Gpu, Precision::F64)
    );
    if clash {
        return Err(ctx.at(
            r.precision.as_ref().map(|p| p.span()),
            "run.precision",
            format!(
                "value {precision:?} is not available on backend {backend:?} (cpu is f64, gpu is f32)"
            ),
        ));
    }

    // A precision picks the engine that has it when the backend is left to `auto`.
    let engine = match (backend, precision) {
        (Backend::Auto, Precision::F64) => Backend::Cpu,
        (Backend::Auto, Precision::F32) => Backend::Gpu,
        (b, _) => b,
    };
    Ok((engine, precision))
}

/// What the output section sets, in steps, with the keys of the intervals.
struct Output {
    cadence: Cadence,
    compression: CompressionKind,
    chunk_size: u64,
    particle_interval: KeyAt,
    contact_interval: KeyAt,
    checkpoint_interval: KeyAt,
}

/// The output cadence: interval times rounded to whole steps of `dt`.
fn output_cadence(ctx: &Ctx, o: Option<&OutputSection>, dt: f64) -> Result<Output, ConfigError> {
    let none = None;
    // An interval below half a step would round to zero steps: rather than writing every
    // step (a volume the user did not ask for), the interval is refused.
    let interval_steps = |v: &Option<Spanned<f64>>,
                          key: &str,
                          t: f64|
     -> Result<u64, ConfigError> {
        let span = v.as_ref().map(|s| s.span());
        match whole(t / dt, MAX_STEPS) {
            Some(0) => Err(ctx.at(
                span,
                key,
                format!("value {t} rounds to 0 steps of Δt = {dt:.4e} (it is shorter than the time step): give at least Δt"),
            )),
            Some(k) => Ok(k),
            None => Err(ctx.at(
                span,
                key,
                format!(
                    "value {t} is beyond the {MAX_STEPS} steps of Δt = {dt:.4e} a run can count"
                ),
            )),
        }
    };
    let to_steps =
        |v: &Option<Spanned<f64>>, key: &str, default: f64| -> Result<u64, ConfigError> {
            let t = ctx.real(v, key, Some(default), |x| x > 0.0, POSITIVE)?;
            interval_steps(v, key, t)
        };
    let key_of = |v: Option<&Option<Spanned<f64>>>, key: &str| {
        ctx.key_at(key, v.and_then(|v| v.as_ref()).map_or(0..0, |s| s.span()))
    };
    let particles_on = o.and_then(|o| o.particles).unwrap_or(true);
    let contacts_on = o.and_then(|o| o.contacts).unwrap_or(true);
    let particle_key = "output.particle_interval";
    let particle_time = ctx.real(
        o.map(|o| &o.particle_interval).unwrap_or(&none),
        particle_key,
        Some(0.5),
        |x| x > 0.0,
        POSITIVE,
    )?;
    let particle_steps = interval_steps(
        o.map(|o| &o.particle_interval).unwrap_or(&none),
        particle_key,
        particle_time,
    )?;
    let contact_key = "output.contact_interval";
    let contact_steps = {
        let v = o.map(|o| &o.contact_interval).unwrap_or(&none);
        let t = ctx.real(v, contact_key, Some(particle_time), |x| x > 0.0, POSITIVE)?;
        let ratio = t / particle_time;
        // Contact frames must fall on particle frames (the stress needs both at one step).
        if contacts_on && (ratio.round() < 1.0 || (ratio - ratio.round()).abs() > 1e-6 * ratio) {
            return Err(ctx.at(
                v.as_ref().map(|s| s.span()),
                contact_key,
                format!(
                    "value {t} must be a whole multiple of output.particle_interval ({particle_time})"
                ),
            ));
        }
        whole(ratio, MAX_STEPS)
            .and_then(|k| k.checked_mul(particle_steps))
            .ok_or_else(|| {
                ctx.at(
                    v.as_ref().map(|s| s.span()),
                    contact_key,
                    format!("value {t} is beyond the {MAX_STEPS} steps a run can count"),
                )
            })?
    };
    if contacts_on && !particles_on {
        return Err(ctx.at(
            None,
            "output.contacts",
            "contact frames need particle frames (set output.particles = true)".into(),
        ));
    }
    let energy = to_steps(
        o.map(|o| &o.energy_interval).unwrap_or(&none),
        "output.energy_interval",
        0.05,
    )?;
    let checkpoint = to_steps(
        o.map(|o| &o.checkpoint_interval).unwrap_or(&none),
        "output.checkpoint_interval",
        10.0,
    )?;
    let chunk_size = match o.and_then(|o| o.chunk_size.as_ref()) {
        Some(c) => ctx.count(c, "output.chunk_size", 1024)?,
        None => 4 << 20,
    };
    Ok(Output {
        cadence: Cadence {
            particles: if particles_on { particle_steps } else { 0 },
            contacts: if contacts_on { contact_steps } else { 0 },
            energy,
            checkpoint,
        },
        compression: o
            .and_then(|o| o.compression)
            .unwrap_or(CompressionKind::Zstd),
        chunk_size,
        particle_interval: key_of(o.map(|o| &o.particle_interval), particle_key),
        contact_interval: key_of(o.map(|o| &o.contact_interval), contact_key),
        checkpoint_interval: key_of(
            o.map(|o| &o.checkpoint_interval),
            "output.checkpoint_interval",
        ),
    })
}

pub use crate::regime::DEFAULT_WINDOW;

/// Fewest energy samples a regime window may span. The monitor judges a window every
/// tenth of its length, at each sample that passes a check time; a window of a few samples
/// has no blocks to estimate an error from, and a window far shorter than the sampling
/// interval makes each sample pass billions of check times (`judge --window 1e-9` ran past
/// a minute).
pub const MIN_WINDOW_SAMPLES: f64 = 10.0;

/// Why a regime window of `window` is too short for energy samples every
/// `energy_interval` (the caller names the window), or `None` when it is long enough.
pub fn window_too_short(window: f64, energy_interval: f64) -> Option<String> {
    let least = MIN_WINDOW_SAMPLES * energy_interval;
    (window < least * (1.0 - 1e-9)).then(|| {
        format!(
            "spans fewer than {MIN_WINDOW_SAMPLES} energy samples (output.energy_interval = {energy_interval:.6}): give at least {least:.6}"
        )
    })
}

/// Refuses a regime window shorter than [`MIN_WINDOW_SAMPLES`] energy intervals, at
/// `run.window` when the scene gives it, else at `output.energy_interval`.
fn check_window_samples(
    ctx: &Ctx,
    r: &RunSection,
    o: Option<&OutputSection>,
    window: f64,
    energy_interval: f64,
) -> Result<(), ConfigError> {
    let Some(message) = window_too_short(window, energy_interval) else {
        return Ok(());
    };
    let energy_span = o.and_then(|o| o.energy_interval.as_ref()).map(|v| v.span());
    let (span, key) = match &r.window {
        Some(w) => (Some(w.span()), "run.window"),
        None => (energy_span, "output.energy_interval"),
    };
    let message = match key {
        "run.window" => format!("value {window:?} {message}"),
        _ => format!("the default run.window = {window} {message} in run.window, or a shorter output.energy_interval"),
    };
    Err(ctx.at(span, key, message))
}

/// The regime monitor's settings: `run.until`, `run.window`, `run.steady_tolerance`,
/// `run.drift_tolerance`, `run.average_duration` (`run.max_duration` is the run length of `until = "steady"`).
/// `time_unit` is √(l/g).
fn monitor_settings(
    ctx: &Ctx,
    r: &RunSection,
    time_unit: f64,
) -> Result<crate::regime::Settings, ConfigError> {
    let until = r.until.as_ref().map_or(Until::Duration, |u| *u.get_ref());
    let window = ctx.real(
        &r.window,
        "run.window",
        Some(DEFAULT_WINDOW * time_unit),
        |x| x > 0.0,
        POSITIVE,
    )?;
    let tolerance = ctx.real(
        &r.steady_tolerance,
        "run.steady_tolerance",
        Some(crate::regime::STEADY_TOLERANCE),
        |x| x > 0.0 && x < 1.0,
        "must be in (0, 1) (a fraction of g sin θ)",
    )?;
    let drift_tolerance = ctx.real(
        &r.drift_tolerance,
        "run.drift_tolerance",
        Some(crate::regime::DRIFT_TOLERANCE),
        |x| x > 0.0 && x < 1.0,
        "must be in (0, 1) (a relative change per window)",
    )?;
    let steady_only = [
        (
            r.max_duration.as_ref().map(|v| v.span()),
            "run.max_duration",
        ),
        (
            r.average_duration.as_ref().map(|v| v.span()),
            "run.average_duration",
        ),
    ];
    let average_duration = match until {
        Until::Duration => {
            if let Some((span, key)) = steady_only.into_iter().find(|(s, _)| s.is_some()) {
                return Err(ctx.at(span, key, "is only used with run.until = \"steady\"".into()));
            }
            None
        }
        Until::Steady => {
            let length_keys = [
                (r.duration.as_ref().map(|v| v.span()), "run.duration"),
                (r.steps.as_ref().map(|v| v.span()), "run.steps"),
            ];
            if let Some((span, key)) = length_keys.into_iter().find(|(s, _)| s.is_some()) {
                return Err(ctx.at(
                    span,
                    key,
                    "does not apply with run.until = \"steady\": give run.max_duration".into(),
                ));
            }
            let avg = ctx.real(
                &r.average_duration,
                "run.average_duration",
                Some(window),
                |x| x >= window,
                "must be at least run.window (the averaged flow is judged over it)",
            )?;
            Some(avg)
        }
    };
    Ok(crate::regime::Settings {
        window,
        tolerance,
        drift_tolerance,
        average_duration,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_parses() {
        let c = RunConfig::parse("default", DEFAULT_SCENE, None).unwrap();
        assert!((c.shape().aspect_ratio() - 1.5).abs() < 1e-12);
        assert!(c.count > 0 && c.steps > 0);
        // Δt = t_c / 50 by default.
        assert!((c.physics.dt * 50.0 / c.physics.contact_time() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn override_round_trips_through_stored_text() {
        let text = RunConfig::stored_text(DEFAULT_SCENE, Some(RunLength::Steps(123)));
        let c = RunConfig::parse("x", &text, None).unwrap();
        assert_eq!(c.steps, 123);
        let again = RunConfig::stored_text(&text, Some(RunLength::Steps(7)));
        assert_eq!(RunConfig::parse("x", &again, None).unwrap().steps, 7);
    }
}
