//! Scene files in TOML: parsing, validation with errors that name the key, the value and the
//! line, and the derived quantities (N_p, k_n, t_c, γ_n, Δt, output cadences in steps).
//!
//! One module per section of the file (`particles`, `contact`, `[box]` in `cell`, `base`,
//! `insert`, `run`, `output`); [`locate`] finds the line and key of an error, for scene
//! and sweep files alike. The keys are documented in `docs/sim.md`; the
//! built-in default scene is [`DEFAULT_SCENE`].

mod base;
mod cell;
mod contact;
mod insert;
pub mod locate;
mod output;
mod particles;
mod read;
mod run;

use std::fmt;

use chute_model::contact::ContactLaw;
use chute_model::scene::{Physics, Shape};
use glam::DVec3;
use serde::Deserialize;
use toml::Spanned;

pub use self::base::{slab_base_count, BaseKind, BaseSpec, PAPER_BASE_PER_DIAMETER_SQUARED};
pub use self::cell::{Room, RANDOM_CLOSE_PACKING};
pub use self::insert::InsertSpec;
pub use self::output::{Cadence, CompressionKind};
pub use self::particles::count_from_total_mass;
pub use self::run::{window_too_short, Backend, Precision, RunLength, Until, MIN_WINDOW_SAMPLES};
pub use crate::regime::DEFAULT_WINDOW;

use self::locate::Source;
use self::read::POSITIVE;

/// The scene used when `chute-sim` is given no file: a reduced chute of ζ = 1.5 rods (the
/// paper's particles, contact law and base, a third of its depth) in a 6l × 6l periodic
/// cell at 32°, run until steady, which takes a few minutes on two CPU cores.
pub const DEFAULT_SCENE: &str = include_str!("../../../scenes/default.toml");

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

impl ConfigError {
    /// An error about the key `at` of `file`, at its line when it has one.
    pub fn at_key(file: &str, at: &KeyAt, message: String) -> ConfigError {
        ConfigError {
            file: file.to_string(),
            line: at.line,
            key: at.key.clone(),
            message,
        }
    }

    /// An error about the file `file` as a whole (it cannot be read, say).
    pub fn of_file(file: &str, message: String) -> ConfigError {
        ConfigError {
            file: file.to_string(),
            line: None,
            key: String::new(),
            message,
        }
    }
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

/// The file as TOML sees it: one struct per section, each checked by its module.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    title: Option<String>,
    seed: Option<Spanned<u64>>,
    inclination_deg: Spanned<f64>,
    gravity: Option<Spanned<f64>>,
    particles: particles::ParticlesSection,
    contact: contact::ContactSection,
    #[serde(rename = "box")]
    cell: cell::BoxSection,
    base: Option<base::BaseSection>,
    insert: Option<insert::InsertSection>,
    run: run::RunSection,
    output: Option<output::OutputSection>,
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

/// Marker of a run-length override recorded in the stored scene text, so that `resume`
/// continues to the length the run was started with.
pub const OVERRIDE_MARKER: &str = "# chute-sim override:";

/// `x` as an integer when it is finite, ≥ 0 and at most `max` (after rounding): the
/// checked form of `x.round() as u64`, which saturates silently.
pub fn whole(x: f64, max: u64) -> Option<u64> {
    let r = x.round();
    (r.is_finite() && r >= 0.0 && r <= max as f64).then_some(r as u64)
}

impl RunConfig {
    /// Parses and validates `text` (from `source`, used in error messages), applying a
    /// run-length override from the command line.
    pub fn parse(
        source: &str,
        text: &str,
        length: Option<RunLength>,
    ) -> Result<RunConfig, ConfigError> {
        let src = Source { name: source, text };
        let file: SceneFile = toml::from_str(text).map_err(|e| src.toml_error(&e))?;
        build(&src, file, length.or_else(|| recorded_override(text)))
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

/// The run length recorded by [`RunConfig::stored_text`], if any.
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
    cell: DVec3,
    dt: f64,
    skin: f64,
) -> Physics {
    Physics {
        shapes: vec![shape],
        contact,
        gravity,
        box_size: cell,
        periodic: [true, false, true],
        wall_y: Some(0.0),
        dt,
        skin,
        overlap_warn: OVERLAP_WARN,
        overlap_stop: OVERLAP_STOP,
    }
}

/// θ from `inclination_deg` and |g| from `gravity`, as the gravity vector
/// |g| (sin θ, −cos θ, 0), with θ and |g|.
fn gravity(src: &Source, f: &SceneFile) -> Result<(DVec3, f64, f64), ConfigError> {
    let theta = src.required_real(
        &f.inclination_deg,
        "inclination_deg",
        |x| (0.0..90.0).contains(&x),
        "must be in [0, 90) degrees",
    )?;
    let g = src.real(&f.gravity, "gravity", Some(1.0), |x| x > 0.0, POSITIVE)?;
    let (sin, cos) = theta.to_radians().sin_cos();
    Ok((g * DVec3::new(sin, -cos, 0.0), theta, g))
}

/// Builds the validated scene from the parsed file, one section at a time.
fn build(src: &Source, f: SceneFile, length: Option<RunLength>) -> Result<RunConfig, ConfigError> {
    let seed = f.seed.as_ref().map_or(1, |s| *s.get_ref());
    let (gravity, theta, g) = gravity(src, &f)?;
    let shape = particles::particle_shape(src, &f.particles)?;
    let (l, m) = (shape.length(), shape.mass());
    let (count, count_key) = particles::particle_count(src, &f.particles, m)?;
    let contact = contact::contact_law(src, &f.contact, (m, g, l))?;
    let cell = cell::cell(src, &f.cell, l)?;
    let base = base::base_spec(src, &f.base.unwrap_or_default(), &cell, l, seed)?;
    let insert = insert::insert_spec(src, &f.insert.unwrap_or_default(), l)?;
    let r = &f.run;
    let dt = run::time_step(src, r, &shape, &contact)?;
    let skin = run::skin(src, r, l)?;
    cell::check_interaction_range(src, &cell, l, &base, skin)?;
    let monitor = run::monitor_settings(src, r, (l / g).sqrt())?;
    run::check_drive(src, r, theta, &monitor)?;
    let (steps, run_length_key) = run::run_length(src, r, length, dt, &monitor)?;
    let (backend, precision) = run::engine_choice(src, r)?;
    let o = f.output.unwrap_or_default();
    let output = output::output_cadence(src, &o, dt)?;
    let energy_interval = output.cadence.energy as f64 * dt;
    run::check_window_samples(src, r, o.energy_span(), monitor.window, energy_interval)?;
    Ok(RunConfig {
        source: src.name.to_string(),
        text: src.text.to_string(),
        title: f.title.unwrap_or_default(),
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
