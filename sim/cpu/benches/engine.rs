//! Throughput of the CPU engine in dense chute-like packings: particle-steps per second
//! for frictionless spheres, frictional spheres and frictional ζ = 3 rods at N ≈ 2,000,
//! 8,000 and 32,000, with the neighbour pairs per particle and the bytes per particle.
//!
//! `cargo bench -p chute-cpu --bench engine [-- N... [case]]` prints a table. The
//! packings are the shared lattices pressed into contact (every nearest neighbour touches,
//! about 3 contacts per sphere and 2 per rod, as in a dense bed); the timed steps follow a
//! warm-up. "per CPU-s" divides by the CPU time of the process instead of the wall time.

use std::time::Instant;

use chute_cpu::CpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::testing::{aligned_packing, dense_packing};

/// Steps before timing: the pressed lattice relaxes a little, springs form.
const WARM_UP_STEPS: u64 = 500;
/// Particle-steps timed per case (about a second at the target rate).
const TIMED_PARTICLE_STEPS: u64 = 20_000_000;

/// CPU seconds (user + system) this process has used, from /proc (Linux; 0 elsewhere):
/// on a shared machine throughput per CPU second is steadier than per wall second.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which ends with ')'): utime and stime are 12 and 13.
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let ticks: f64 = fields.get(11..13).map_or(0.0, |f| {
        f.iter().filter_map(|x| x.parse::<f64>().ok()).sum()
    });
    ticks / 100.0
}

/// The lattice packing pressed together so that neighbours across `axes` overlap by
/// 1e-5 of their contact distance: every such neighbour pair is a contact, as in a dense
/// flow, instead of a lattice waiting to land. The lattice spacing across those axes was
/// 1.02 × the contact distance.
fn squeezed(mut scene: Scene, axes: &[usize]) -> Scene {
    let f = (1.0 - 1e-5) / 1.02;
    let y0 = scene
        .initial
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min);
    for &k in axes {
        let origin = if k == 1 { y0 } else { 0.0 };
        for p in &mut scene.initial.positions {
            p[k] = origin + (p[k] - origin) * f;
        }
        if k != 1 {
            scene.box_size[k] *= f;
            for b in &mut scene.base {
                b.centre[k] *= f;
            }
        }
    }
    scene
}

fn case(name: &str, scene: Scene) {
    let n = scene.len();
    let scene = scene.validate().expect("valid scene");
    let mut engine = CpuEngine::new(&scene).expect("engine");
    engine.step(WARM_UP_STEPS, false).expect("warm-up");
    let builds = engine.neighbour_builds();
    let steps = (TIMED_PARTICLE_STEPS / n as u64).max(20);
    let (start, cpu_start) = (Instant::now(), cpu_seconds());
    engine.step(steps, true).expect("timed steps");
    let seconds = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - cpu_start;
    let (pairs, _) = engine.neighbour_pairs();
    println!(
        "{name:<22} {n:>7} {:>12.3e} {:>12.3e} {:>8.2} {:>8.2} {:>7} {:>8.0}",
        n as f64 * steps as f64 / seconds,
        n as f64 * steps as f64 / cpu,
        pairs as f64 / n as f64,
        engine.contacts().len() as f64 / n as f64,
        engine.neighbour_builds() - builds,
        engine.plan().total_bytes() as f64 / n as f64,
    );
}

fn main() {
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![2000, 8000, 32000]
    } else {
        sizes
    };
    // A non-numeric argument selects the cases whose name contains it.
    let filter = std::env::args()
        .skip(1)
        .find(|a| a.parse::<usize>().is_err() && !a.starts_with('-'));
    let wanted = |name: &str| filter.as_deref().is_none_or(|f| name.contains(f));
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "{:<22} {:>7} {:>12} {:>12} {:>8} {:>8} {:>7} {:>8}",
        "case", "N", "p-steps/s", "per CPU-s", "pairs/N", "cont/N", "builds", "bytes/N"
    );
    for &n in &sizes {
        let spheres = [0, 1, 2];
        let rods = [1, 2];
        if wanted("spheres frictionless") {
            case(
                "spheres frictionless",
                squeezed(dense_packing(n, 1.0, false, 1), &spheres),
            );
        }
        if wanted("spheres friction") {
            case(
                "spheres friction",
                squeezed(dense_packing(n, 1.0, true, 1), &spheres),
            );
        }
        if wanted("rods ζ=3 friction") {
            case(
                "rods ζ=3 friction",
                squeezed(aligned_packing(n, 3.0, true, 1), &rods),
            );
        }
    }
}
