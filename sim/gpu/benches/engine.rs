//! Throughput of the GPU engine: particle-steps per second and device bytes per particle
//! for frictionless spheres, frictional spheres and frictional ζ = 3 rods in a dense
//! chute-like packing: the box, rough base, gravity and law of
//! `chute_model::testing::dense_packing`, with the particles moved onto a touching
//! lattice (see `compact`) so that every particle has its contacts from the first step.
//!
//! `cargo bench -p chute-gpu --bench engine` runs N = 2,000, 8,000, 32,000; set
//! `CHUTE_BENCH_N=2000,1000000` (or pass the list as an argument) for other sizes, and
//! `CHUTE_BENCH_SECONDS` for the minimum timed duration per case (default 2).
//! `CHUTE_BENCH_STAGES=STEPS` also prints the device time of each stage over one call of
//! STEPS steps (`GpuEngine::stage_times`; at most ~800): total seconds, share and ns per
//! particle-step, and the median of one run with the share of median × runs.

use chute_model::random::RandomGeometry;
use std::time::Instant;

use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::testing::{dense_packing, SplitMix64};
use glam::{DQuat, DVec3};

/// `dense_packing(n, ζ)` with the particles on a lattice whose spacing is just below
/// contact (spheres: ≤ 0.999 d in every direction, 6 contacts each; rods: axes along x,
/// ≤ 0.999 l along x and ≤ 0.999 (2r) across, 6 contacts each), the periodic axes tiled
/// exactly, and the box height fitted to the pile. Small random velocities.
fn compact(n: usize, zeta: f64, friction: bool) -> Scene {
    let mut s = dense_packing(n, zeta, friction, 1);
    let shape = s.physics.shapes[0].clone();
    let across = 0.999 * 2.0 * shape.radius;
    let along = if zeta > 1.0 {
        0.999 * shape.length()
    } else {
        across
    };
    let side = s.physics.box_size.x;
    let nx = (side / along).ceil() as usize;
    let nz = (side / across).ceil() as usize;
    let (sx, sz) = (side / nx as f64, side / nz as f64);
    let layers = n.div_ceil(nx * nz);
    let y0 = 2.0 * s.base[0].radius + shape.radius + 0.01 * shape.radius;
    let mut rng = SplitMix64::new(2);
    for k in 0..n {
        let (layer, cell) = (k / (nx * nz), k % (nx * nz));
        s.initial.positions[k] = DVec3::new(
            ((cell / nz) as f64 + 0.5) * sx,
            y0 + layer as f64 * across,
            ((cell % nz) as f64 + 0.5) * sz,
        );
        s.initial.orientations[k] = DQuat::IDENTITY;
        s.initial.velocities[k] = rng.vector(0.01);
    }
    s.physics.box_size.y = y0 + (layers as f64 + 2.0) * across;
    s.validate().expect("valid packing")
}

fn sizes() -> Vec<usize> {
    let arg = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let list = std::env::var("CHUTE_BENCH_N").ok().or(arg);
    match list {
        Some(l) => l
            .split(',')
            .map(|s| {
                s.trim()
                    .parse()
                    .unwrap_or_else(|_| panic!("CHUTE_BENCH_N: {s:?} is not a particle count"))
            })
            .collect(),
        None => vec![2_000, 8_000, 32_000],
    }
}

/// Steps of the per-stage timing call (`CHUTE_BENCH_STAGES`), if asked for.
fn stage_steps() -> Option<u64> {
    let steps = std::env::var("CHUTE_BENCH_STAGES").ok()?;
    Some(
        steps
            .parse()
            .expect("CHUTE_BENCH_STAGES: a number of steps"),
    )
}

/// Device time per stage over one call of `steps` steps of `n` particles.
fn print_stage_times(engine: &mut GpuEngine, n: usize, steps: u64) {
    let rebuilds = engine.rebuild_count();
    let times = engine.stage_times(steps).expect("timed call");
    let rebuilds = engine.rebuild_count() - rebuilds;
    let total: f64 = times.iter().map(|t| t.seconds).sum();
    let typical: f64 = times.iter().map(|t| t.median_seconds * t.runs as f64).sum();
    let per_particle_step = 1e9 / (n as f64 * steps as f64);
    println!(
        "    {:<20} {:>5} {:>9} {:>6} {:>9} {:>9} {:>6}",
        "stage", "runs", "total s", "%", "ns/p-st", "median s", "%"
    );
    for t in times {
        let median_total = t.median_seconds * t.runs as f64;
        println!(
            "    {:<20} {:>5} {:>9.4} {:>6.1} {:>9.2} {:>9.2e} {:>6.1}",
            t.stage,
            t.runs,
            t.seconds,
            100.0 * t.seconds / total,
            t.seconds * per_particle_step,
            t.median_seconds,
            100.0 * median_total / typical
        );
    }
    println!("    all stages {total:.4} s over {steps} steps, {rebuilds} of them rebuilding");
}

fn main() {
    let seconds: f64 = std::env::var("CHUTE_BENCH_SECONDS")
        .ok()
        .map(|s| s.parse().expect("CHUTE_BENCH_SECONDS: a number of seconds"))
        .unwrap_or(2.0);
    let cases = [
        ("frictionless spheres", 1.0, false),
        ("frictional spheres", 1.0, true),
        ("rods zeta=3, friction", 3.0, true),
    ];
    let mut device = String::new();
    println!(
        "{:<24} {:>9} {:>8} {:>10} {:>14} {:>9} {:>10} {:>8}",
        "case", "N", "steps", "seconds", "particle-st/s", "B/part", "contacts/N", "rebuilds"
    );
    for n in sizes() {
        for (name, zeta, friction) in cases {
            let scene = compact(n, zeta, friction);
            let mut engine = GpuEngine::new(&scene).unwrap_or_else(|e| {
                panic!("GPU engine: {e} (install mesa-vulkan-drivers for llvmpipe)")
            });
            device = engine.device_description().to_string();
            engine.step(20, false).expect("warm-up");
            engine.state();
            let mut steps = 20u64;
            loop {
                let rebuilds = engine.rebuild_count();
                let t = Instant::now();
                engine.step(steps, true).expect("no blow-up");
                // `step` ends with a blocking read of the control flags, so the GPU is done.
                let dt = t.elapsed().as_secs_f64();
                if dt >= seconds || steps >= 1 << 20 {
                    let contacts = engine.contacts().len() as f64 / n as f64;
                    let bytes = engine.plan().total_bytes() as f64 / n as f64;
                    println!(
                        "{:<24} {:>9} {:>8} {:>10.3} {:>14.3e} {:>9.0} {:>10.2} {:>8}",
                        name,
                        n,
                        steps,
                        dt,
                        n as f64 * steps as f64 / dt,
                        bytes,
                        contacts,
                        engine.rebuild_count() - rebuilds
                    );
                    if let Some(steps) = stage_steps() {
                        print_stage_times(&mut engine, n, steps);
                    }
                    break;
                }
                steps = (steps as f64 * (1.2 * seconds / dt.max(1e-3)).clamp(2.0, 64.0)) as u64;
            }
        }
    }
    println!("device: {device}");
}
