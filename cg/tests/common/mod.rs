//! Shared helpers of the chute-cg tests: run headers, frames, a seeded random generator.
#![allow(dead_code)] // Each test binary uses a different subset of the helpers.

use std::path::Path;

pub mod outputs;

use chute_cg::FramePair;
use chute_formats::{
    BaseParticles, ContactFrame, ContactLaw, EndReason, Estimate, ParticleFrame, PlateauTest,
    Regime, RegimeStatistics, RunEnd, RunHeader, Species, TrajectoryWriter, Units, WriterOptions,
    FORMAT_MAJOR, FORMAT_MINOR,
};

/// Identity quaternion `[x, y, z, w]` (axis along x).
pub const AXIS_X: [f32; 4] = [0.0, 0.0, 0.0, 1.0];
/// Quaternion of a 90° turn about z: axis along y.
pub const AXIS_Y: [f32; 4] = [
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
    std::f32::consts::FRAC_1_SQRT_2,
];

/// A header of `n` identical particles of radius `radius`, core `core_length`, density
/// 2500, in a box `box_size`, periodic in x and z, gravity (0, −1, 0) unless given.
pub fn header(n: usize, radius: f64, core_length: f64, box_size: [f64; 3]) -> RunHeader {
    let density = 2500.0;
    let volume = std::f64::consts::PI * radius * radius * core_length
        + 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
    RunHeader {
        format_major: FORMAT_MAJOR,
        format_minor: FORMAT_MINOR,
        software_version: "chute-cg tests".into(),
        run_id: 1,
        part: 0,
        scene_text: "synthetic".into(),
        units: Units {
            length: "l".into(),
            time: "sqrt(l/g)".into(),
            mass: "m".into(),
        },
        box_size,
        periodic: [true, false, true],
        gravity: [0.0, -1.0, 0.0],
        inclination_deg: 0.0,
        dt: 1e-4,
        seed: 7,
        contact_law: ContactLaw {
            k_n: 1e5,
            k_t: 2e4,
            gamma_n: 10.0,
            gamma_t: 10.0,
            mu: 0.5,
            e_n: 0.88,
        },
        contact_time: 5e-3,
        species: vec![Species {
            radius,
            core_length,
            density,
            mass: density * volume,
            inertia_parallel: 1.0,
            inertia_perpendicular: 1.0,
        }],
        particle_species: vec![0; n],
        base: BaseParticles::default(),
        wall_y: Some(0.0),
        particle_interval: 100,
        contact_interval: 100,
    }
}

/// The project's generator: reproducible test data.
pub use chute_formats::rng::SplitMix64 as Rng;

/// A particle frame of the given positions and velocities, axes along x.
pub fn frame(step: u64, positions: Vec<[f32; 3]>, velocities: Vec<[f32; 3]>) -> ParticleFrame {
    let n = positions.len();
    ParticleFrame {
        step,
        time: step as f64 * 1e-2,
        positions,
        orientations: vec![AXIS_X; n],
        velocities,
        angular_velocities: vec![[0.0; 3]; n],
    }
}

/// A frame pair without contacts.
pub fn pair(particles: ParticleFrame) -> FramePair {
    FramePair {
        particles,
        contacts: None,
    }
}

/// A contact frame at `step` from (i, partner code, force on i, contact point).
pub fn contacts(step: u64, list: &[(u32, u32, [f32; 3], [f32; 3])]) -> ContactFrame {
    ContactFrame {
        step,
        time: step as f64 * 1e-2,
        i: list.iter().map(|c| c.0).collect(),
        j: list.iter().map(|c| c.1).collect(),
        force: list.iter().map(|c| c.2).collect(),
        point: list.iter().map(|c| c.3).collect(),
    }
}

/// Trapezoid integral of samples `f` on a uniform grid of spacing `h`.
pub fn trapezoid(f: &[f64], h: f64) -> f64 {
    if f.len() < 2 {
        return 0.0;
    }
    h * (f.iter().sum::<f64>() - 0.5 * (f[0] + f[f.len() - 1]))
}

/// Statistics of a run found steady, averaging over `window` (steady from half a time unit
/// before it).
pub fn steady_over(window: [f64; 2]) -> RegimeStatistics {
    let e = Estimate {
        value: 0.0,
        error: 0.001,
    };
    RegimeStatistics {
        window,
        steady_start: Some(window[0] - 0.5),
        averaging_window: Some(window),
        acceleration: e,
        velocity_slope: e,
        traction_ratio: e,
        kinetic_energy_trend: e,
        mean_velocity_x: e,
        kinetic_energy: e,
        correlation_time: 0.1,
        blocks: 5,
        plateau: Some(PlateauTest {
            drift_tolerance: 0.02,
            transient_end: Some(window[0] - 1.0),
            velocity_drift: e,
            kinetic_energy_drift: e,
            approach: None,
        }),
    }
}

/// Velocities of a shear flow `v_x = 2 y` with a thermal spread of 0.1 in x and y.
pub fn sheared_velocities(rng: &mut Rng, positions: &[[f32; 3]]) -> Vec<[f32; 3]> {
    positions
        .iter()
        .map(|p| {
            [
                (2.0 * p[1] as f64 + 0.1 * rng.normal()) as f32,
                (0.1 * rng.normal()) as f32,
                0.0,
            ]
        })
        .collect()
}

/// Particles of the synthetic runs.
pub const N: usize = 300;

/// A small sheared slab with one contact per frame between particles 0 and 1.
pub fn synthetic_frames(count: u64, seed: u64) -> Vec<FramePair> {
    let mut rng = Rng::new(seed);
    (0..count)
        .map(|f| {
            let positions: Vec<[f32; 3]> = (0..N)
                .map(|_| {
                    [
                        rng.uniform() as f32,
                        (0.2 + 0.6 * rng.uniform()) as f32,
                        rng.uniform() as f32,
                    ]
                })
                .collect();
            let velocities = sheared_velocities(&mut rng, &positions);
            let mut particles = frame(100 * f, positions, velocities);
            particles.time = f as f64 * 0.5;
            let mid = [
                0.5 * (particles.positions[0][0] + particles.positions[1][0]),
                0.5 * (particles.positions[0][1] + particles.positions[1][1]),
                0.5 * (particles.positions[0][2] + particles.positions[1][2]),
            ];
            let mut c = contacts(100 * f, &[(0, 1, [0.5, 1.0, 0.0], mid)]);
            c.time = particles.time;
            FramePair {
                particles,
                contacts: Some(c),
            }
        })
        .collect()
}

/// The header of the synthetic runs: `N` particles in a unit box, frames every 100 steps.
pub fn run_header(run_id: u64, part: u32) -> RunHeader {
    let mut h = header(N, 0.01, 0.0, [1.0, 1.0, 1.0]);
    h.run_id = run_id;
    h.part = part;
    h.dt = 5e-3;
    h.particle_interval = 100;
    h
}

/// `run.mcap` in `dir`: the synthetic run `run_id` of `count` frames from `seed`, with
/// its contacts.
pub fn synthetic_run(dir: &Path, run_id: u64, count: u64, seed: u64) -> std::path::PathBuf {
    let path = dir.join("run.mcap");
    write_run(
        &path,
        &run_header(run_id, 0),
        &synthetic_frames(count, seed),
        true,
    );
    path
}

/// Writes `frames` (with their contacts when `with_contacts`) as a completed run, with the
/// default writer options.
pub fn write_run(path: &Path, header: &RunHeader, frames: &[FramePair], with_contacts: bool) {
    write_run_ending(
        path,
        header,
        frames,
        with_contacts,
        WriterOptions::default(),
        None,
    );
}

/// A file whose end record carries `statistics` (a recorded steady window, say).
pub fn write_run_ending(
    path: &Path,
    header: &RunHeader,
    frames: &[FramePair],
    with_contacts: bool,
    options: WriterOptions,
    statistics: Option<RegimeStatistics>,
) {
    let mut w = TrajectoryWriter::create(path, header, options).expect("create");
    for f in frames {
        w.write_particles(&f.particles).expect("particles");
        if with_contacts {
            if let Some(c) = &f.contacts {
                w.write_contacts(c).expect("contacts");
            }
        }
    }
    let last = frames.last().expect("frames");
    w.write_run_end(&RunEnd {
        step: last.particles.step,
        time: last.particles.time,
        reason: EndReason::Completed,
        regime: Regime::Steady,
        regime_detail: "synthetic".into(),
        wall_seconds: 0.0,
        statistics,
    })
    .expect("end");
    w.finish().expect("finish");
}
