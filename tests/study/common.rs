//! Helpers shared by the studies: the mode, wall and CPU clocks and the machine's load, the
//! total mechanical energy, and brute-force contact detection.

use std::collections::BTreeSet;
use std::time::Instant;

use chute_formats::Partner;
use chute_model::engine::{ContactRecord, Engine};
use chute_model::geometry::{minimum_image, segment_contact, segment_sphere_contact};
use chute_model::scene::{axis_of, Scene};
use chute_model::state::State;

/// How long and how large the studies run.
#[derive(Debug, Clone, Copy)]
pub struct Mode {
    /// The quick mode (under 10 minutes on 2 cores) rather than the full one.
    pub quick: bool,
}

impl Mode {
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

/// CPU seconds (user + system, all threads) this process has used, from /proc/self/stat
/// (clock ticks of 1/100 s, the Linux default); NaN where that cannot be read.
pub fn cpu_seconds() -> f64 {
    let ticks = || -> Option<f64> {
        let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        let after_name = stat.rsplit_once(')')?.1;
        let fields: Vec<&str> = after_name.split_whitespace().collect();
        Some(fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?)
    };
    ticks().map_or(f64::NAN, |t| t / 100.0)
}

/// The 1-minute load average, as a measure of how busy the shared machine was (NaN where
/// it cannot be read).
pub fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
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
