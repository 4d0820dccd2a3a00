//! Helpers shared by the studies: the spun-up reduced chute every study starts from, wall
//! clocks, the total mechanical energy, and brute-force contact detection.

use std::collections::BTreeSet;
use std::time::Instant;

use anyhow::{Context, Result};
use chute_formats::Partner;
use chute_model::engine::{ContactRecord, Engine};
use chute_model::geometry::{minimum_image, segment_contact, segment_sphere_contact};
use chute_model::scene::{axis_of, Scene};
use chute_model::state::State;
use chute_sim::config::{RunConfig, DEFAULT_SCENE};
use chute_sim::setup::{build_scene, default_cache_dir};

/// How long and how large the studies run.
#[derive(Debug, Clone, Copy)]
pub struct Mode {
    /// The quick mode (under 10 minutes on 2 cores) rather than the full one.
    pub quick: bool,
}

impl Mode {
    /// Flowing particles of the reduced chute: the built-in scene's count (the paper's
    /// depth; a thinner layer arrests at the scene's inclination).
    pub fn chute_particles(&self) -> usize {
        RunConfig::parse("<built-in default>", DEFAULT_SCENE, None).map_or(384, |c| c.count)
    }
    /// Simulated time of the spin-up from insertion to the flowing state the studies start from.
    pub fn spin_up_time(&self) -> f64 {
        // The default scene settles in its first ~10 time units and then creeps towards
        // steady flow; the full mode starts the studies in the quasi-steady part.
        if self.quick {
            3.0
        } else {
            20.0
        }
    }
    /// `quick` in the quick mode, else `full`.
    pub fn pick<T>(&self, quick: T, full: T) -> T {
        if self.quick {
            quick
        } else {
            full
        }
    }
}

/// Runs `f` and returns its value with the wall time in seconds.
pub fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let start = Instant::now();
    let value = f();
    (value, start.elapsed().as_secs_f64())
}

/// `text` with the value of every line `key = ...` replaced, for each `(key, value)`.
pub fn edit_scene(text: &str, edits: &[(&str, String)]) -> String {
    text.lines()
        .map(|line| {
            let key = line.split('=').next().unwrap_or("").trim();
            match edits.iter().find(|(k, _)| *k == key && line.contains('=')) {
                Some((k, v)) => format!("{k} = {v}\n"),
                None => format!("{line}\n"),
            }
        })
        .collect()
}

/// The built-in scene (model.md §2 particles and contact law, the paper's flow depth in a
/// reduced periodic cell on a settled rough base) with particles of aspect ratio ζ, `count`
/// of them, on the CPU engine.
pub fn chute_config(zeta: f64, count: usize) -> Result<RunConfig> {
    let text = edit_scene(
        DEFAULT_SCENE,
        &[
            ("zeta", format!("{zeta:?}")),
            ("count", count.to_string()),
            ("backend", "\"cpu\"".into()),
        ],
    );
    RunConfig::parse("<built-in default, edited by accuracy-cost>", &text, None)
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// The reduced chute of `count` particles of aspect ratio ζ after `time` time units of flow
/// from insertion with the default settings (Δt = t_c/50, CPU engine): a dense flowing
/// state, returned as a scene whose initial state is that state with the clock at zero.
pub fn spun_up_chute(zeta: f64, count: usize, time: f64) -> Result<Scene> {
    let cfg = chute_config(zeta, count)?;
    let mut scene =
        build_scene(&cfg, default_cache_dir().as_deref()).context("set-up of the reduced chute")?;
    let mut engine = chute_cpu::CpuEngine::new(&scene)?;
    engine.step((time / scene.physics.dt).round() as u64, false)?;
    let mut state = engine.state();
    state.step = 0;
    state.time = 0.0;
    scene.initial = state;
    Ok(scene)
}

/// Total mechanical energy of the flowing particles: kinetic (translational and
/// rotational), gravitational (−m g·x) and elastic (k_n δ²/2 per contact, from the
/// recorded force |F| = k_n δ, valid for an undamped frictionless law). The engine's last
/// step must have recorded contacts.
pub fn mechanical_energy(engine: &mut dyn Engine, scene: &Scene) -> f64 {
    let (translational, rotational) = engine.kinetic_energy();
    let state = engine.state();
    let potential: f64 = (0..scene.len())
        .map(|i| -scene.shape_of(i).mass() * scene.physics.gravity.dot(state.positions[i]))
        .sum();
    let elastic: f64 = engine
        .contacts()
        .iter()
        .map(|c| c.force.length_squared() / (2.0 * scene.physics.contact.k_n))
        .sum();
    translational + rotational + potential + elastic
}

/// A contact as an unordered key: particle pairs as (min, max), base and wall contacts by
/// the flowing particle and the partner code.
pub fn contact_key(i: u32, j: u32) -> (u32, u32) {
    match Partner::decode(j) {
        Partner::Particle(j) => (i.min(j), i.max(j)),
        _ => (i, j),
    }
}

/// Every overlapping particle pair and particle–base pair of `state`, found by testing all
/// pairs (O(N²)): the reference the neighbour list must reproduce.
pub fn brute_force_contacts(scene: &Scene, state: &State) -> BTreeSet<(u32, u32)> {
    let mut found = BTreeSet::new();
    let n = scene.len();
    let half_core = |i: usize| 0.5 * scene.shape_of(i).core_length;
    for i in 0..n {
        let u_i = axis_of(state.orientations[i]);
        let r_i = scene.shape_of(i).radius;
        for j in (i + 1)..n {
            let d0 = minimum_image(
                state.positions[i] - state.positions[j],
                scene.physics.box_size,
                scene.physics.periodic,
            );
            let u_j = axis_of(state.orientations[j]);
            let r_j = scene.shape_of(j).radius;
            if segment_contact(d0, u_i, half_core(i), r_i, u_j, half_core(j), r_j).is_some() {
                found.insert((i as u32, j as u32));
            }
        }
        for (b, sphere) in scene.base.iter().enumerate() {
            let d0 = minimum_image(
                state.positions[i] - sphere.centre,
                scene.physics.box_size,
                scene.physics.periodic,
            );
            if segment_sphere_contact(d0, u_i, half_core(i), r_i, sphere.radius).is_some() {
                found.insert((i as u32, Partner::Base(b as u32).encode()));
            }
        }
    }
    found
}

/// The particle and base contacts of an engine's records, as keys (wall contacts left out:
/// the wall needs no neighbour list).
pub fn listed_contacts(records: &[ContactRecord]) -> BTreeSet<(u32, u32)> {
    records
        .iter()
        .filter(|c| !matches!(Partner::decode(c.j), Partner::Wall(_)))
        .map(|c| contact_key(c.i, c.j))
        .collect()
}

/// Mean x velocity of the flowing particles.
pub fn mean_velocity_x(state: &State) -> f64 {
    state.velocities.iter().map(|v| v.x).sum::<f64>() / state.velocities.len().max(1) as f64
}

/// Solid fraction of the layer `y_low ≤ y < y_high`: particle volume with the centre in the
/// layer over the layer volume.
pub fn layer_solid_fraction(scene: &Scene, state: &State, y_low: f64, y_high: f64) -> f64 {
    let volume: f64 = (0..scene.len())
        .filter(|&i| (y_low..y_high).contains(&state.positions[i].y))
        .map(|i| {
            let s = scene.shape_of(i);
            s.mass() / s.density
        })
        .sum();
    volume / (scene.physics.box_size.x * scene.physics.box_size.z * (y_high - y_low))
}

/// The bulk layer of a chute state: from two particle lengths above the base top to two
/// below the free surface (taken as the highest centre), at least one length thick.
pub fn bulk_layer(scene: &Scene, state: &State) -> (f64, f64) {
    let l = scene.physics.shapes[0].length();
    let base_top = scene
        .base
        .iter()
        .map(|b| b.centre.y + b.radius)
        .fold(0.0, f64::max);
    let surface = state
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::NEG_INFINITY, f64::max);
    let low = base_top + 2.0 * l;
    (low, (surface - 2.0 * l).max(low + l))
}

/// Standard error of the mean of `values`, treated as independent (n − 1 in the variance).
pub fn standard_error(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (var / n).sqrt()
}

/// Mean of the time series `series` and its standard error by block averaging: the series
/// cut into `blocks` consecutive blocks of equal length (a remainder at the end is left
/// out), whose means are close to independent when a block outlasts the correlation time.
pub fn block_mean(series: &[f64], blocks: usize) -> (f64, f64) {
    let len = series.len() / blocks;
    let means: Vec<f64> = series
        .chunks_exact(len.max(1))
        .take(blocks)
        .map(|b| b.iter().sum::<f64>() / b.len() as f64)
        .collect();
    let mean = means.iter().sum::<f64>() / means.len() as f64;
    (mean, standard_error(&means))
}
