//! The neighbour list misses no contact (brute force), and results do not depend on the
//! number of threads.

mod common;

use chute_model::random::RandomGeometry;
use std::collections::BTreeSet;

use chute_formats::Partner;
use chute_model::engine::Engine;
use chute_model::geometry::{minimum_image, segment_contact, segment_sphere_contact, wall_contact};
use chute_model::scene::{Scene, Shape};
use chute_model::state::State;
use chute_model::testing::{
    dense_packing, paper_law, paper_shape, random_base, SplitMix64, PAPER_LENGTH,
};
use common::*;
use glam::DVec3;

/// Every contact of `state`, by brute force over all pairs, base spheres and wall ends.
fn brute_force_contacts(scene: &Scene, state: &State) -> BTreeSet<(u32, u32)> {
    let mut set = BTreeSet::new();
    let n = scene.len();
    let axis = |i: usize| state.orientations[i] * DVec3::X;
    for i in 0..n {
        let (si, xi) = (scene.shape_of(i), state.positions[i]);
        for j in i + 1..n {
            let sj = scene.shape_of(j);
            let d0 = minimum_image(
                xi - state.positions[j],
                scene.physics.box_size,
                scene.physics.periodic,
            );
            let h = |s: &Shape| 0.5 * s.core_length;
            if segment_contact(d0, axis(i), h(si), si.radius, axis(j), h(sj), sj.radius).is_some() {
                set.insert((i as u32, j as u32));
            }
        }
        for (b, sphere) in scene.base.iter().enumerate() {
            let d0 = minimum_image(
                xi - sphere.centre,
                scene.physics.box_size,
                scene.physics.periodic,
            );
            if segment_sphere_contact(d0, axis(i), 0.5 * si.core_length, si.radius, sphere.radius)
                .is_some()
            {
                set.insert((i as u32, Partner::Base(b as u32).encode()));
            }
        }
        if let Some(wall_y) = scene.physics.wall_y {
            let h = 0.5 * si.core_length * axis(i);
            let ends: &[DVec3] = if si.is_sphere() {
                &[DVec3::ZERO]
            } else {
                &[-h, h]
            };
            for (e, &end) in ends.iter().enumerate() {
                if wall_contact(xi.y, end, si.radius, wall_y).is_some() {
                    set.insert((i as u32, Partner::Wall(e as u8).encode()));
                }
            }
        }
    }
    set
}

/// The engine's contacts are exactly those of the brute-force search, and more than `least`
/// of them (fewer would not test the lists).
fn assert_contacts_are_the_brute_force_ones(
    scene: &Scene,
    e: &mut chute_cpu::CpuEngine,
    least: usize,
) {
    let expected = brute_force_contacts(scene, &e.state());
    assert!(
        expected.len() > least,
        "too few contacts to be a test: {}",
        expected.len()
    );
    assert_eq!(engine_contacts(e), expected);
}

fn engine_contacts(e: &mut chute_cpu::CpuEngine) -> BTreeSet<(u32, u32)> {
    e.contacts().iter().map(|c| (c.i, c.j)).collect()
}

#[test]
fn random_overlapping_mixture_matches_brute_force() {
    // Spheres, ζ = 3 rods and long rods (l = 2/8, ζ = 6) at random positions and
    // orientations, overlapping freely, across the periodic seams and on a random base.
    let l = PAPER_LENGTH;
    let shapes = vec![
        paper_shape(1.0),
        paper_shape(3.0),
        Shape::from_aspect_ratio(2.0 * l, 6.0, 2500.0),
    ];
    let side = 8.0 * l;
    let mut rng = SplitMix64::new(4);
    let n = 500;
    let mut scene = dense_packing(n, 3.0, true, 4);
    scene.physics.shapes = shapes;
    scene.particle_shape = (0..n).map(|k| (k % 3) as u16).collect();
    scene.physics.box_size = DVec3::new(side, 4.0 * l, side);
    scene.base = random_base(side, side, 60, 0.5 * l, 5);
    scene.physics.contact = paper_law(paper_shape(1.0).mass(), 0.88, 0.5);
    scene.physics.overlap_stop = 100.0;
    for i in 0..n {
        scene.initial.positions[i] = DVec3::new(
            rng.range(0.0, side),
            rng.range(0.05 * l, 4.0 * l),
            rng.range(0.0, side),
        );
        scene.initial.orientations[i] = rng.orientation();
    }
    scene.physics.dt = 1e-6 * scene.physics.contact_time();
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    assert_contacts_are_the_brute_force_ones(&scene, &mut e, 1000);
}

/// ζ = 3 rods stacked side by side along x on a lattice 0.2% tighter than contact across
/// the axes, tilted at random by up to ±0.05 rad and agitated at ±0.1 sqrt(g l) above the
/// wall: a compressed pile with several persistent contacts per rod that expands, so the
/// list is rebuilt many times while contacts open and close.
fn compressed_pile() -> Scene {
    let (nx, ny, nz) = (4, 10, 10);
    let n = nx * ny * nz;
    let shape = paper_shape(3.0);
    let r = shape.radius;
    let (ax, across) = (1.02 * shape.length(), 2.0 * r * 0.998);
    let mut scene = dense_packing(n, 3.0, true, 1);
    scene.base.clear();
    scene.physics.box_size =
        DVec3::new(nx as f64 * ax, 4.0 * ny as f64 * across, nz as f64 * across);
    let mut rng = SplitMix64::new(12);
    for k in 0..n {
        let (a, b, c) = (k % nx, (k / nx) % ny, k / (nx * ny));
        scene.initial.positions[k] = DVec3::new(
            (a as f64 + 0.5) * ax,
            (b as f64 + 0.5) * across,
            (c as f64 + 0.5) * across,
        );
        let tilt = rng.vector(0.05);
        scene.initial.orientations[k] =
            glam::DQuat::from_rotation_arc(DVec3::X, (DVec3::X + tilt).normalize());
        scene.initial.velocities[k] = rng.vector(0.1 * PAPER_LENGTH.sqrt());
    }
    scene
}

#[test]
fn compressed_pile_matches_brute_force_after_rebuilds() {
    let scene = compressed_pile();
    let mut e = engine(&scene);
    // Measured: 433, 297, 185, 81 contacts at the four checks, 23 builds.
    for _ in 0..4 {
        e.step(300, true).expect("step");
        assert_contacts_are_the_brute_force_ones(&scene, &mut e, 50);
    }
    assert!(
        e.neighbour_builds() > 3,
        "no rebuild happened: {}",
        e.neighbour_builds()
    );
}

#[test]
fn results_do_not_depend_on_thread_count() {
    // 2000 frictional rods: large enough for the parallel path (1 thread runs serially).
    let scene = dense_packing(2000, 3.0, true, 2).validate().expect("valid");
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let mut e = chute_cpu::CpuEngine::new(&scene).expect("engine");
            e.step(300, true).expect("step");
            (e.state(), e.contacts())
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
}
