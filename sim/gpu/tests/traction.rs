//! The GPU base traction: the weight of a bed at rest, the CPU engine's on the same
//! packing, M g − dP/dt on average, the same bits on repeated runs.

mod common;

use chute_cpu::CpuEngine;
use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::scene::Scene;
use chute_model::testing::{dense_packing, rest, resting_bed, weight};
use common::gpu;
use glam::DVec3;

/// Relative difference |a − b| / |b|.
fn relative(a: DVec3, b: DVec3) -> f64 {
    (a - b).length() / b.length()
}

fn momentum(scene: &Scene, g: &mut GpuEngine) -> DVec3 {
    let s = g.state();
    (0..scene.len())
        .map(|i| scene.shape_of(i).mass() * s.velocities[i])
        .sum()
}

#[test]
fn resting_bed_pushes_its_weight() {
    // 300 spheres settled to rest on the f64 CPU engine (traction = M g to 1e-6), then
    // loaded into the GPU engine, which runs on one step a call so that every traction is
    // seen. f32 cannot hold the bed at rest to 1e-6: a contact's overlap (~1e-5 here) is
    // computed from f32 centres (ulp 6e-8 at y ~ 1), so each contact force is quantised to
    // ~0.5 %, and the bed rattles at that level; Σ m a, which the traction differs from M g
    // by, is measured at 1e-4 … 9e-4 of M g at single steps. Its average over 3000 steps
    // is 9e-6 (the momentum stays bounded), and the traction equals M g − ΔP/Δt, the
    // momentum balance, to 5e-8: the summation itself (per particle, then a tree of depth
    // log₂ N) adds only f32 round-off.
    let scene = resting_bed(300, 1.0, 12.0, 4);
    let w = weight(&scene);
    let mut c = CpuEngine::new(&scene).unwrap();
    let (steps, error) = rest(&mut c, &scene, 1e-6, 800_000);
    assert!(
        error < 1e-6,
        "CPU bed not at rest after {steps} steps: {error:e}"
    );
    let settled = c.state();
    c.set_state(&settled);
    let mut g = gpu(&scene);
    g.set_state(&settled);
    // Same packing: the CPU's traction within the force tolerance of the GPU–CPU
    // comparisons (1e-3; measured 2.6e-4, the overlap quantisation above).
    let at_load = relative(g.base_traction(), c.base_traction());
    let p0 = momentum(&scene, &mut g);
    let n = 3000;
    let mut sum = 0.5 * g.base_traction();
    let mut worst: f64 = 0.0;
    for k in 1..=n {
        g.step(1, false).unwrap();
        let t = g.base_traction();
        worst = worst.max(relative(t, w));
        sum += if k == n { 0.5 * t } else { t };
    }
    let mean = sum / n as f64;
    let balance = w - (momentum(&scene, &mut g) - p0) / (n as f64 * scene.physics.dt);
    println!(
        "GPU vs CPU at load {at_load:e}; single steps off M g by ≤ {worst:e}; mean of {n} steps \
         {:e}; mean vs M g − ΔP/Δt {:e}",
        relative(mean, w),
        relative(mean, balance)
    );
    assert!(at_load < 1e-3, "GPU traction off the CPU's by {at_load:e}");
    assert!(worst < 2e-3, "single-step traction off M g by {worst:e}");
    assert!(relative(mean, w) < 1e-4, "mean traction off M g");
    assert!(
        relative(mean, balance) < 1e-6,
        "traction off the momentum balance"
    );

    // The same bits on a repeat: each particle sums its contacts in list order and the
    // tree has a fixed shape.
    let again = |steps| {
        let mut g = gpu(&scene);
        g.set_state(&settled);
        g.step(steps, false).unwrap();
        g.base_traction().to_array()
    };
    assert_eq!(again(300), again(300));
}

#[test]
fn traction_matches_cpu_on_the_same_packing() {
    // Particles fallen from the loose lattice until the base carries a tenth of their
    // weight, spheres and rods: both engines evaluate the same state.
    for zeta in [1.0, 3.0] {
        let scene = dense_packing(300, zeta, true, 11);
        let mut c = CpuEngine::new(&scene).unwrap();
        for _ in 0..100 {
            if c.base_traction().length() > 0.1 * weight(&scene).length() {
                break;
            }
            c.step(1000, false).unwrap();
        }
        let state = c.state();
        c.set_state(&state);
        let mut g = gpu(&scene);
        g.set_state(&state);
        let (tc, tg) = (c.base_traction(), g.base_traction());
        println!(
            "ζ = {zeta}: CPU {tc}, GPU {tg}, relative {:e}",
            relative(tg, tc)
        );
        assert!(
            tc.length() > 0.1 * weight(&scene).length(),
            "too few base contacts"
        );
        // The force tolerance of the GPU–CPU comparisons.
        assert!(relative(tg, tc) < 1e-3, "ζ = {zeta}: GPU {tg} vs CPU {tc}");
    }
}
