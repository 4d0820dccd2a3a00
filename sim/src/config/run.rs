//! `[run]`: the time step, the skin, the run length (or `until = "steady"` and its
//! monitor), and the engine.

use std::fmt;
use std::ops::Range;

use chute_model::contact::{damping, ContactLaw};
use chute_model::scene::Shape;
use serde::{Deserialize, Serialize};
use toml::Spanned;

use super::locate::Source;
use super::read::POSITIVE;
use super::{whole, ConfigError, KeyAt, MAX_STEPS};
use crate::regime::{Settings, DEFAULT_WINDOW, DRIFT_TOLERANCE, STEADY_TOLERANCE};

/// Which engine runs the scene (`run.backend`, `--backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The f64 CPU engine.
    Cpu,
    /// The wgpu engine (f32).
    Gpu,
    /// The GPU when an adapter exists, else the CPU.
    Auto,
}

impl Backend {
    /// The backend of an engine by the name it gives itself (`Engine::backend`, the name a
    /// checkpoint stores): `gpu`, else `cpu`.
    pub fn of_engine(name: &str) -> Backend {
        if name == "gpu" {
            Backend::Gpu
        } else {
            Backend::Cpu
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
            Backend::Auto => "auto",
        })
    }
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

/// Override of the run length from the command line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunLength {
    /// A number of steps.
    Steps(u64),
    /// A simulated duration.
    Duration(f64),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RunSection {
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

/// Δt = `run.dt_over_tc` · t_c of a flowing pair (mass `shape.mass()` each) under
/// `contact`; refused when the particle's numbers overflow it.
pub(super) fn time_step(
    src: &Source,
    r: &RunSection,
    shape: &Shape,
    contact: &ContactLaw,
) -> Result<f64, ConfigError> {
    let dt_over_tc = src.real(
        &r.dt_over_tc,
        "run.dt_over_tc",
        Some(0.02),
        |x| x > 0.0 && x <= 0.2,
        "must be in (0, 0.2] (Δt/t_c; t_c/50 = 0.02 is the default)",
    )?;
    let m = shape.mass();
    let dt = dt_over_tc * damping::contact_time(contact.k_n, contact.e_n, m / 2.0);
    if dt > 0.0 && dt.is_finite() {
        return Ok(dt);
    }
    // Extreme sizes or densities overflow the mass or the stiffness (ζ = 1e308 gave
    // Δt = NaN, reported later against an output interval).
    Err(src.at(
        None,
        "particles",
        format!(
            "the time step Δt = {dt} derived from the particle (length {}, ζ {}, mass {m:e}) and contact.k_n = {:e} is not a positive finite time: the values overflow; give physical particles.zeta, particles.length and particles.density",
            shape.length(),
            shape.aspect_ratio(),
            contact.k_n
        ),
    ))
}

/// `run.skin` of the neighbour lists, by default a tenth of the particle length `l`.
pub(super) fn skin(src: &Source, r: &RunSection, l: f64) -> Result<f64, ConfigError> {
    src.real(&r.skin, "run.skin", Some(0.1 * l), |x| x > 0.0, POSITIVE)
}

/// Steps to run and the key that set them: a command-line override, `run.max_duration`
/// (until steady), `run.steps` or `run.duration`.
pub(super) fn run_length(
    src: &Source,
    r: &RunSection,
    length: Option<RunLength>,
    dt: f64,
    monitor: &Settings,
) -> Result<(u64, KeyAt), ConfigError> {
    let steps_of = |t: f64, key: KeyAt| -> Result<(u64, KeyAt), ConfigError> {
        match whole((t / dt).max(1.0), MAX_STEPS) {
            Some(n) => Ok((n, key)),
            None => {
                let message = format!(
                    "value {t} is {:.3e} steps of Δt = {dt:.4e}, beyond the {MAX_STEPS} steps a run can count",
                    t / dt
                );
                Err(ConfigError::at_key(src.name, &key, message))
            }
        }
    };
    let timed = |v: &Option<Spanned<f64>>, key: &str| {
        let t = src.real(v, key, None, |x| x > 0.0, POSITIVE)?;
        steps_of(t, src.key_at(key, v.as_ref().map_or(0..0, |v| v.span())))
    };
    match length {
        Some(length) => overridden_length(src, length, &steps_of),
        None if monitor.average_duration.is_some() => timed(&r.max_duration, "run.max_duration"),
        None => {
            src.exactly_one(&r.duration, &r.steps, ("run.duration", "run.steps"))?;
            match &r.steps {
                Some(s) => Ok((
                    src.count(s, "run.steps", 1)?,
                    src.key_at("run.steps", s.span()),
                )),
                None => timed(&r.duration, "run.duration"),
            }
        }
    }
}

/// The run length given on the command line (`--steps`, `--duration`), as steps.
fn overridden_length(
    src: &Source,
    length: RunLength,
    steps_of: &dyn Fn(f64, KeyAt) -> Result<(u64, KeyAt), ConfigError>,
) -> Result<(u64, KeyAt), ConfigError> {
    let key = |what: &str| KeyAt {
        key: format!("--{what} (command line)"),
        line: None,
    };
    match length {
        RunLength::Steps(n) if n > MAX_STEPS => {
            let message = format!("value {n} is beyond the {MAX_STEPS} steps a run can count");
            Err(src.at(None, &key("steps").key, message))
        }
        RunLength::Steps(n) => Ok((n, key("steps"))),
        RunLength::Duration(t) if !(t.is_finite() && t > 0.0) => {
            Err(src.at(None, &key("duration").key, format!("value {t} {POSITIVE}")))
        }
        RunLength::Duration(t) => steps_of(t, key("duration")),
    }
}

/// `run.backend` and `run.precision`, checked against each other.
pub(super) fn engine_choice(
    src: &Source,
    r: &RunSection,
) -> Result<(Backend, Precision), ConfigError> {
    let backend = r.backend.as_ref().map_or(Backend::Auto, |b| *b.get_ref());
    let precision = r
        .precision
        .as_ref()
        .map_or(Precision::Auto, |p| *p.get_ref());
    let clash = matches!(
        (backend, precision),
        (Backend::Cpu, Precision::F32) | (Backend::Gpu, Precision::F64)
    );
    if clash {
        return Err(src.at(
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
/// `run.window` when the scene gives it, else at `output.energy_interval` (given at
/// `energy_span`, when given).
pub(super) fn check_window_samples(
    src: &Source,
    r: &RunSection,
    energy_span: Option<Range<usize>>,
    window: f64,
    energy_interval: f64,
) -> Result<(), ConfigError> {
    let Some(message) = window_too_short(window, energy_interval) else {
        return Ok(());
    };
    Err(match &r.window {
        Some(w) => src.at(
            Some(w.span()),
            "run.window",
            format!("value {window:?} {message}"),
        ),
        None => src.at(
            energy_span,
            "output.energy_interval",
            format!("the default run.window = {window} {message} in run.window, or a shorter output.energy_interval"),
        ),
    })
}

/// The regime monitor's settings: `run.until`, `run.window`, `run.steady_tolerance`,
/// `run.drift_tolerance`, `run.average_duration` (`run.max_duration` is the run length of
/// `until = "steady"`). `time_unit` is √(l/g).
pub(super) fn monitor_settings(
    src: &Source,
    r: &RunSection,
    time_unit: f64,
) -> Result<Settings, ConfigError> {
    let window = src.real(
        &r.window,
        "run.window",
        Some(DEFAULT_WINDOW * time_unit),
        |x| x > 0.0,
        POSITIVE,
    )?;
    let tolerance = src.real(
        &r.steady_tolerance,
        "run.steady_tolerance",
        Some(STEADY_TOLERANCE),
        |x| x > 0.0 && x < 1.0,
        "must be in (0, 1) (a fraction of g sin θ)",
    )?;
    let drift_tolerance = src.real(
        &r.drift_tolerance,
        "run.drift_tolerance",
        Some(DRIFT_TOLERANCE),
        |x| x > 0.0 && x < 1.0,
        "must be in (0, 1) (a relative change per window)",
    )?;
    Ok(Settings {
        window,
        tolerance,
        drift_tolerance,
        average_duration: average_duration(src, r, window)?,
    })
}

/// `run.average_duration` with `until = "steady"` (at least the window; the run-length
/// keys of a fixed run are refused), `None` otherwise (the keys of a steady run refused).
fn average_duration(src: &Source, r: &RunSection, window: f64) -> Result<Option<f64>, ConfigError> {
    let first_given = |keys: [(Option<Range<usize>>, &'static str); 2]| {
        keys.into_iter().find(|(s, _)| s.is_some())
    };
    let span = |v: &Option<Spanned<f64>>| v.as_ref().map(|v| v.span());
    match r.until.as_ref().map_or(Until::Duration, |u| *u.get_ref()) {
        Until::Duration => {
            let steady_only = [
                (span(&r.max_duration), "run.max_duration"),
                (span(&r.average_duration), "run.average_duration"),
            ];
            if let Some((span, key)) = first_given(steady_only) {
                return Err(src.at(span, key, "is only used with run.until = \"steady\"".into()));
            }
            Ok(None)
        }
        Until::Steady => {
            let length_keys = [
                (span(&r.duration), "run.duration"),
                (r.steps.as_ref().map(|v| v.span()), "run.steps"),
            ];
            if let Some((span, key)) = first_given(length_keys) {
                return Err(src.at(
                    span,
                    key,
                    "does not apply with run.until = \"steady\": give run.max_duration".into(),
                ));
            }
            let average = src.real(
                &r.average_duration,
                "run.average_duration",
                Some(window),
                |x| x >= window,
                "must be at least run.window (the averaged flow is judged over it)",
            )?;
            Ok(Some(average))
        }
    }
}

/// Refuses `until = "steady"` on a horizontal base: nothing drives a flow at θ = 0, and a
/// settling layer looked steady.
pub(super) fn check_drive(
    src: &Source,
    r: &RunSection,
    theta: f64,
    monitor: &Settings,
) -> Result<(), ConfigError> {
    if theta != 0.0 || monitor.average_duration.is_none() {
        return Ok(());
    }
    Err(src.at(
        r.until.as_ref().map(|u| u.span()),
        "run.until",
        "\"steady\" needs a flow, and at inclination_deg = 0 nothing drives one: the layer only settles to rest; give run.duration, or incline the chute".into(),
    ))
}
