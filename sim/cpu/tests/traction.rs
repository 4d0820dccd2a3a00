//! The base traction (`Engine::base_traction`): in a bed at rest it is the weight of the
//! bed; in a flow its average over a run is M g minus the rate of change of the momentum.

mod common;

use chute_model::engine::Engine;
use chute_model::testing::{dense_packing, rest, resting_bed, weight};
use common::*;

/// Inclination of the resting beds, degrees: below the friction angle (tan θ = 0.21 < μ).
const TILT_DEG: f64 = 12.0;

/// A `resting_bed(n, ζ)` at rest within `max_steps` (see `testing::rest`) pushes on the
/// base with its weight to 1e-6, in magnitude and direction (F_x/|F_y| = tan θ): f64
/// round-off is ~1e-13 of this, so 1e-6 measures only how far the bed still moves.
fn assert_rests_on_base(n: usize, zeta: f64, max_steps: u64) {
    let scene = resting_bed(n, zeta, TILT_DEG, 4);
    let mut e = engine(&scene);
    let (steps, error) = rest(&mut e, &scene, 1e-6, max_steps);
    let t = e.base_traction();
    let ratio = t.x / t.y.abs() - TILT_DEG.to_radians().tan();
    println!(
        "ζ = {zeta}, {steps} steps: |T − M g| / |M g| = {error:e}, F_x/|F_y| − tan θ = {ratio:e}, \
         T = {t}, M g = {}",
        weight(&scene)
    );
    assert!(
        error < 1e-6,
        "traction off the weight by {error:e} after {steps} steps"
    );
    assert!(ratio.abs() < 2e-6, "F_x/|F_y| off tan θ by {ratio:e}");
}

#[test]
fn resting_sphere_bed_pushes_its_weight() {
    // 300 spheres, 12 layers: rearranged and at rest by themselves after 2.3×10⁵ steps
    // (measured), before `rest` would quench them.
    assert_rests_on_base(300, 1.0, 800_000);
}

#[test]
fn resting_rod_bed_pushes_its_weight() {
    // At rest by itself after 1.3×10⁵ steps (measured). A contact law that differed at
    // round-off (the normal as d·(1/|d|)) left one rod of this bed seesawing without loss
    // instead (see `testing::rest`); quenched from 5×10⁵ steps on, that bed was at rest
    // after 5.1×10⁵.
    assert_rests_on_base(100, 2.0, 1_000_000);
}

#[test]
fn flowing_traction_averages_to_weight_minus_acceleration() {
    // Agitated spheres on the 24° chute, colliding with the base and each other: one step a
    // call, so every force evaluation's traction is seen. Velocity Verlet gives
    // P_N − P_0 = Δt Σ_n w_n (M g − T_n), w = ½ at both ends, 1 between: the trapezoidal
    // mean of T is M g − ΔP/(N Δt), i.e. M (g − a).
    let mut scene = dense_packing(300, 1.0, true, 6);
    for v in &mut scene.initial.velocities {
        *v *= 18.0;
    }
    let mut e = engine(&scene);
    let steps = 2000;
    let p0 = momentum(&scene, &mut e);
    let mut sum = 0.5 * e.base_traction();
    for k in 1..=steps {
        e.step(1, false).unwrap();
        let t = e.base_traction();
        sum += if k == steps { 0.5 * t } else { t };
    }
    let p1 = momentum(&scene, &mut e);
    let mean = sum / steps as f64;
    let expected = weight(&scene) - (p1 - p0) / (steps as f64 * scene.physics.dt);
    let error = (mean - expected).length() / weight(&scene).length();
    println!("mean traction {mean}, M (g − a) {expected}, relative {error:e}");
    // The accelerating flow is far from the weight: the test sees the flow.
    assert!((expected - weight(&scene)).length() > 1e-2 * weight(&scene).length());
    // Round-off only: the pair forces cancel in the sum of all forces to ~ε each.
    assert!(error < 1e-9, "traction average off M (g − a) by {error:e}");
}
