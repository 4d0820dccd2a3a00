//! Throughput of the GPU engine: particle-steps per second and device bytes per particle
//! for frictionless spheres, frictional spheres and frictional ζ = 3 rods on the dense
//! chute-like packing of `chute_model::testing::dense_packing`.
//!
//! `cargo bench -p chute-gpu --bench engine` runs N = 2,000, 8,000, 32,000; set
//! `CHUTE_BENCH_N=2000,1000000` (or pass the list as an argument) for other sizes, and
//! `CHUTE_BENCH_SECONDS` for the minimum timed duration per case (default 2).

use std::time::Instant;

use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::testing::dense_packing;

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
            let scene = dense_packing(n, zeta, friction, 1)
                .validate()
                .expect("valid packing");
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
                    break;
                }
                steps = (steps as f64 * (1.2 * seconds / dt.max(1e-3)).clamp(2.0, 64.0)) as u64;
            }
        }
    }
    println!("device: {device}");
}
