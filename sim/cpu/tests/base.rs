//! Particles dropped on a rough base never pass below the wall; a settled bed stays at rest.

mod common;

use chute_model::engine::Engine;
use chute_model::random::RandomGeometry;
use chute_model::scene::Scene;
use chute_model::testing::{
    dense_packing, paper_law, paper_shape, random_base, Placement, SplitMix64, PAPER_LENGTH,
};
use common::*;
use glam::DVec3;

const L: f64 = PAPER_LENGTH;

/// A periodic 8 l × 8 l chute floor: a random base of `per_area` spheres (radius l/2) per
/// l², the wall y = 0 under it, vertical gravity.
fn floor_scene(particles: &[(u16, Placement)], zetas: &[f64], per_area: f64, seed: u64) -> Scene {
    let side = 8.0 * L;
    let shapes: Vec<_> = zetas.iter().map(|&z| paper_shape(z)).collect();
    let mass = shapes
        .iter()
        .map(|s| s.mass())
        .fold(f64::INFINITY, f64::min);
    let mut scene =
        chute_model::testing::free_scene(shapes, particles, paper_law(mass, 0.88, 0.5), side);
    scene.physics.box_size = DVec3::new(side, 4.0 * side, side);
    scene.physics.periodic = [true, false, true];
    scene.base = random_base(side, side, (per_area * 64.0) as usize, 0.5 * L, seed);
    scene.physics.wall_y = Some(0.0);
    scene.physics.gravity = DVec3::new(0.0, -1.0, 0.0);
    scene
}

/// The point of the floor farthest (horizontally, minimum image) from every base centre.
fn largest_gap(scene: &Scene) -> (DVec3, f64) {
    let side = scene.physics.box_size.x;
    let mut best = (DVec3::ZERO, 0.0);
    let n = 200;
    for a in 0..n {
        for b in 0..n {
            let p = DVec3::new(side * a as f64 / n as f64, 0.0, side * b as f64 / n as f64);
            let clearance = scene
                .base
                .iter()
                .map(|s| {
                    let d = chute_model::geometry::minimum_image(
                        p - s.centre,
                        scene.physics.box_size,
                        scene.physics.periodic,
                    );
                    (d.x * d.x + d.z * d.z).sqrt() - s.radius
                })
                .fold(f64::INFINITY, f64::min);
            if clearance > best.1 {
                best = (p, clearance);
            }
        }
    }
    best
}

/// Steps one at a time; returns the lowest core-end height (relative to r) seen.
fn lowest_end_over(scene: &Scene, steps: u64) -> f64 {
    let mut e = engine(scene);
    let mut lowest = f64::INFINITY;
    for _ in 0..steps {
        e.step(1, false).expect("step");
        let s = e.state();
        for i in 0..scene.len() {
            let sh = scene.shape_of(i);
            let u = s.orientations[i] * DVec3::X;
            let y_end = s.positions[i].y - 0.5 * sh.core_length * u.y.abs();
            assert!(
                s.positions[i].y > 0.0,
                "particle {i} centre below the wall: {}",
                s.positions[i]
            );
            lowest = lowest.min(y_end / sh.radius);
        }
    }
    lowest
}

#[test]
fn thin_rod_aimed_at_largest_gap_stops_on_wall() {
    // 1 sphere per l² of diameter l: gaps wider than a ζ = 3 rod (r = l/6).
    let probe = floor_scene(&[], &[3.0], 1.0, 5);
    let (gap, clearance) = largest_gap(&probe);
    let r = paper_shape(3.0).radius;
    assert!(
        clearance > 1.5 * r,
        "base has no gap wide enough to test: {clearance}"
    );
    let rod = Placement::at(DVec3::new(gap.x, 2.5 * L, gap.z), DVec3::Y)
        .moving(DVec3::new(0.0, -2.0, 0.0));
    let scene = floor_scene(&[(0, rod)], &[3.0], 1.0, 5);
    // Falls onto the wall through the gap at about 2.2 sqrt(g l)·... well over its free
    // fall speed; the lowest core end stays above the wall (overlap with it below r/2).
    let lowest = lowest_end_over(&scene, 20_000);
    assert!(lowest > 0.5, "core end reached {lowest} r above the wall");
    assert!(
        lowest < 1.0,
        "the rod never reached the wall (lowest {lowest} r): the test aims badly"
    );
}

#[test]
fn rods_and_spheres_dropped_on_random_base_stay_above_wall() {
    let mut rng = SplitMix64::new(9);
    let mut particles = Vec::new();
    for k in 0..24 {
        let p = DVec3::new(
            rng.range(0.0, 8.0 * L),
            1.5 * L + 1.1 * L * k as f64 / 4.0,
            rng.range(0.0, 8.0 * L),
        );
        let mut pl = Placement::at(p, DVec3::X).moving(DVec3::new(0.0, -1.0, 0.0));
        pl.orientation = rng.orientation();
        particles.push(((k % 3) as u16, pl));
    }
    // Sparse base (0.8 per l²): many particles reach the wall through gaps.
    let scene = floor_scene(&particles, &[1.0, 3.0, 2.0], 0.8, 6);
    let lowest = lowest_end_over(&scene, 20_000);
    assert!(lowest > 0.5, "a core end reached {lowest} r above the wall");
}

/// Largest kinetic energy seen at every 250th of `steps` steps.
fn max_kinetic_over(e: &mut chute_cpu::CpuEngine, steps: u64) -> f64 {
    let mut k_max: f64 = 0.0;
    for _ in 0..steps / 250 {
        e.step(250, false).expect("step");
        k_max = k_max.max(kinetic(e));
    }
    k_max
}

#[test]
fn settled_bed_stays_at_rest() {
    // 32 rods (ζ = 2, two lattice layers) on the rough base under vertical gravity.
    let mut scene = dense_packing(32, 2.0, true, 21);
    scene.physics.gravity = DVec3::new(0.0, -1.0, 0.0);
    let n = scene.len() as f64;
    let m = scene.physics.shapes[0].mass();
    // Rest bound: kinetic energy per particle below 1e-12 m g l, the energy of lifting it
    // by 1e-12 l; a slipping or creeping contact moves at ~1e-3 sqrt(g l) or more (1e-6
    // m g l), a jittering one would keep pumping energy in.
    let bound = 1e-12 * n * m * L;
    // Settle with strong damping (e_n = 0.2) to save steps, then continue from the
    // settled state, springs included, with the paper's e_n = 0.88.
    let mut settling = scene.clone();
    let mass = scene.physics.shapes[0].mass();
    settling.physics.contact = paper_law(mass, 0.2, 0.5);
    let mut e = engine(&settling);
    let mut settled = false;
    for _ in 0..40 {
        if max_kinetic_over(&mut e, 5000) < bound {
            settled = true;
            break;
        }
    }
    assert!(settled, "bed did not settle: K = {}", kinetic(&mut e));
    let settled_state = e.state();
    let mut e = engine(&scene);
    e.set_state(&settled_state);
    let centre =
        |e: &mut chute_cpu::CpuEngine| -> DVec3 { e.state().positions.iter().sum::<DVec3>() / n };
    let c0 = centre(&mut e);
    let k_max = max_kinetic_over(&mut e, 100_000);
    let c1 = centre(&mut e);
    // At rest for 10⁵ steps: K stays under the bound and the centre of mass moves by less
    // than 1e-6 l (no creep of the bed).
    assert!(k_max < bound, "K rose to {k_max:e} (bound {bound:e})");
    assert!((c1 - c0).length() < 1e-6 * L, "centre moved by {}", c1 - c0);
}
