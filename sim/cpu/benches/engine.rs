//! Throughput of the CPU engine in dense chute-like packings: particle-steps per second
//! for frictionless spheres, frictional spheres and frictional ζ = 3 rods at N ≈ 2,000,
//! 8,000 and 32,000, with the neighbour pairs per particle and the bytes per particle.
//!
//! `cargo bench -p chute-cpu --bench engine [-- N... [case]]` prints a table. The
//! packings are the shared lattices pressed into contact (every nearest neighbour touches,
//! about 3 contacts per sphere and 2 per rod, as in a dense bed); the timed steps follow a
//! warm-up. "per CPU-s" divides by the CPU time of the process instead of the wall time.
//!
//! `cargo bench -p chute-cpu --bench engine -- chute [N]` runs instead the flowing sphere
//! chute that `scripts/bench-lammps` also gives to LAMMPS (default N = 8,000): the loose
//! lattice of [`dense_packing`] on its rough base, tilted by `CHUTE_TILT_DEG`, timed over
//! a dense phase (right after it lands) and, after a spin-up, a flowing phase; then a fast
//! phase: the flowing bed given a downslope shear profile rising to [`FAST_TOP_SPEED`] at
//! its top, so that the top layer passes skin/2 every ~30 steps and the neighbour list is
//! rebuilt that often.
//!
//! With `CHUTE_FLOW_STATE=FILE` the chute case starts from the flowing state in FILE (a
//! checkpoint message, as `chute-sim` writes them) when
//! it exists (skipping settle, dense phase and spin-up: what a profiler needs, e.g.
//! `valgrind --tool=cachegrind` on a few hundred flow steps) and writes that state there
//! after the spin-up when it does not; with `CHUTE_BENCH_PARTICLE_STEPS` the lattice cases
//! time that many particle-steps instead of 2×10⁷.

use std::time::Instant;

use chute_cpu::CpuEngine;
use chute_formats::{decode_checkpoint, encode_checkpoint};
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::state::State;
use chute_model::testing::{aligned_packing, chute_gravity, dense_packing};

/// Steps before timing: the pressed lattice relaxes a little, springs form.
const WARM_UP_STEPS: u64 = 500;
/// Particle-steps timed per case (about a second at the target rate), unless
/// `CHUTE_BENCH_PARTICLE_STEPS` says otherwise.
fn timed_particle_steps() -> u64 {
    env_or("CHUTE_BENCH_PARTICLE_STEPS", 20_000_000)
}

/// The value of the environment variable `name`, or `default` when it is unset or not a
/// number.
fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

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
            scene.physics.box_size[k] *= f;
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
    let steps = (timed_particle_steps() / n as u64).max(20);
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

/// Tilt of the LAMMPS comparison chute, degrees: above the bed's angle of repose
/// (μ = 0.5 spheres on a rough base), so the 16-layer bed flows.
const CHUTE_TILT_DEG: f64 = 25.0;

/// Downslope speed, in sqrt(g d), of the top of the bed at the start of the fast phase (zero
/// at its bottom, linear in between): skin/2 = 0.05 d at Δt = 9.94×10⁻⁵ sqrt(d/g) is passed
/// every 0.05 / (17 × 9.94×10⁻⁵) ≈ 30 steps.
const FAST_TOP_SPEED: f64 = 17.0;

/// Step counts of the LAMMPS comparison: (settle, dense phase timed, spin-up, flow phase
/// timed, fast phase timed), the same as `scripts/bench-lammps` runs; the environment
/// variables override them.
fn chute_phases() -> [u64; 5] {
    [
        env_or("CHUTE_SETTLE_STEPS", 2_000),
        env_or("CHUTE_DENSE_STEPS", 10_000),
        env_or("CHUTE_SPINUP_STEPS", 50_000),
        env_or("CHUTE_FLOW_STEPS", 10_000),
        env_or("CHUTE_FAST_STEPS", 5_000),
    ]
}

/// The flowing sphere chute of the LAMMPS comparison: one line per timed phase with the
/// particle-steps per second, the mean downslope velocity at its end (in sqrt(g d), to
/// compare the state with LAMMPS's) and the neighbour builds in it.
fn chute_case(n: usize) {
    let mut scene = dense_packing(n, 1.0, true, 1);
    scene.physics.gravity = chute_gravity(CHUTE_TILT_DEG);
    let scene = scene.validate().expect("valid scene");
    let d = 2.0 * scene.physics.shapes[0].radius;
    let mut engine = CpuEngine::new(&scene).expect("engine");
    let [settle, dense, spin_up, flow, fast] = chute_phases();
    println!(
        "chute: N = {n}, {} base spheres, tilt {CHUTE_TILT_DEG}°, dt = {:.4e} sqrt(d/g) = t_c/50, skin {} d",
        scene.base.len(),
        scene.physics.dt / d.sqrt(),
        scene.physics.skin / d
    );
    println!(
        "{:<8} {:>8} {:>12} {:>12} {:>10} {:>7} {:>8}",
        "phase", "steps", "p-steps/s", "per CPU-s", "<v_x>", "builds", "pairs/N"
    );
    let timed = |engine: &mut CpuEngine, name: &str, steps: u64| {
        let builds = engine.neighbour_builds();
        let (start, cpu_start) = (Instant::now(), cpu_seconds());
        engine.step(steps, false).expect("chute steps");
        let seconds = start.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu_start;
        let state = engine.state();
        let vx = state.velocities.iter().map(|v| v.x).sum::<f64>() / n as f64 / d.sqrt();
        let (pairs, base_pairs) = engine.neighbour_pairs();
        println!(
            "{name:<8} {steps:>8} {:>12.3e} {:>12.3e} {vx:>10.3} {:>7} {:>8.2}",
            n as f64 * steps as f64 / seconds,
            n as f64 * steps as f64 / cpu,
            engine.neighbour_builds() - builds,
            (pairs + base_pairs) as f64 / n as f64,
        );
    };
    let saved = std::env::var("CHUTE_FLOW_STATE").ok();
    match saved.as_deref().map(std::fs::read) {
        Some(Ok(bytes)) => {
            let checkpoint = decode_checkpoint(&bytes).expect("a checkpoint message");
            engine.set_state(&State::from_checkpoint(&checkpoint));
        }
        _ => {
            timed(&mut engine, "settle", settle);
            timed(&mut engine, "dense", dense);
            timed(&mut engine, "spin-up", spin_up);
            if let Some(path) = &saved {
                let checkpoint = engine.state().to_checkpoint(engine.backend());
                let bytes = encode_checkpoint(&checkpoint).expect("encode the state");
                std::fs::write(path, bytes).expect("write the state");
            }
        }
    }
    timed(&mut engine, "flow", flow);
    let fast_start = sheared(engine.state(), FAST_TOP_SPEED * d.sqrt());
    engine.set_state(&fast_start);
    timed(&mut engine, "fast", fast);
}

/// `state` with v_x replaced by a profile rising linearly from 0 at the lowest centre to
/// `top_speed` at the highest (what `scripts/bench-lammps` sets in LAMMPS).
fn sheared(mut state: State, top_speed: f64) -> State {
    let (low, high) = state
        .positions
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), x| {
            (lo.min(x.y), hi.max(x.y))
        });
    for (v, x) in state.velocities.iter_mut().zip(&state.positions) {
        v.x = top_speed * (x.y - low) / (high - low);
    }
    state
}

fn main() {
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    // A non-numeric argument selects the cases whose name contains it.
    let filter = std::env::args()
        .skip(1)
        .find(|a| a.parse::<usize>().is_err() && !a.starts_with('-'));
    if filter.as_deref() == Some("chute") {
        chute_case(sizes.first().copied().unwrap_or(8000));
        return;
    }
    let sizes = if sizes.is_empty() {
        vec![2000, 8000, 32000]
    } else {
        sizes
    };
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
