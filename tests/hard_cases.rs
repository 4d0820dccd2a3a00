//! Hard cases that must stay stable, beyond those of the engine and cg crates' own tests
//! (`sim/cpu/tests/hard_cases.rs` covers parallel, crossing and collinear cores, ζ = 1 and
//! 1 + 1e-6, deep overlaps and mixed lengths on the CPU engine; `cg/tests/physics.rs` a
//! frame with zero contacts, one particle and w below 1% of the spacing in memory;
//! `sim/gpu/tests/collisions.rs` degenerate geometry and periodic seams on the GPU):
//! the same limits on the f32 GPU engine, f32 positions far from the origin, a particle at
//! rest on base spheres for 10⁶ steps, and a one-particle chute run from scene file to
//! coarse-grained profile through a real trajectory file with contact frames of zero
//! contacts.

use chute_model::random::RandomGeometry;
use std::collections::BTreeSet;

use chute_cg::{Params, Profiler};
use chute_cpu::CpuEngine;
use chute_formats::{EndReason, Partner, TimeWindow, TrajectoryReader};
use chute_gpu::GpuEngine;
use chute_model::engine::Engine;
use chute_model::geometry::{minimum_image, segment_contact};
use chute_model::scene::{axis_of, BaseSphere, Scene, Shape};
use chute_model::state::State;
use chute_model::testing::{
    cap_contacts, chute_gravity, end_point_distance, free_scene, overlapping_pairs, paper_law,
    paper_shape, two_particles, Placement, SplitMix64, PAPER_LENGTH,
};
use chute_sim::config::{RunConfig, DEFAULT_SCENE};
use chute_sim::run::{make_engine, run, RunOptions};
use chute_sim::setup::{build_scene, default_cache_dir};
use glam::DVec3;

const L: f64 = PAPER_LENGTH;

fn gpu(scene: &Scene) -> GpuEngine {
    GpuEngine::new(scene).unwrap_or_else(|e| {
        panic!(
            "GPU engine unavailable ({e}): install mesa-vulkan-drivers (llvmpipe) and libvulkan1"
        )
    })
}

/// Final velocities and angular velocities after `steps` steps.
fn motion(engine: &mut dyn Engine, steps: u64) -> Vec<[DVec3; 2]> {
    engine.step(steps, false).expect("steps");
    let s = engine.state();
    s.velocities
        .iter()
        .zip(&s.angular_velocities)
        .map(|(v, w)| [*v, *w])
        .collect()
}

/// An oblique frictional collision of two particles of aspect ratio ζ (axes skew), speed
/// 0.1 each, offset 0.4 r sideways so that friction spins them, surfaces 0.005 r apart.
fn oblique(zeta: f64) -> Scene {
    let r = paper_shape(zeta).radius;
    let a = Placement::at(DVec3::splat(1.0), DVec3::new(0.3, 1.0, 0.2))
        .moving(DVec3::new(0.1, 0.0, 0.0));
    let b = Placement::at(DVec3::new(1.0 + 1.965 * r, 1.0 + 0.4 * r, 1.0), DVec3::Z)
        .moving(DVec3::new(-0.1, 0.0, 0.0));
    two_particles(zeta, zeta, 0.88, 0.5, a, b)
}

#[test]
fn gpu_sphere_limits_zeta_one_and_one_plus_1e_6_match_the_cpu() {
    // ζ = 1 exactly takes the sphere path, ζ = 1 + 1e-6 the rod path with a core of 2e-6 r
    // (in f32 its tips are ~1e-7 r apart: the degenerate-segment branch). Both must match
    // the f64 engine and each other. Δt = t_c/200: at t_c/50 the sphere and rod rotation
    // updates of the CPU engine differ by 2.2e-3 of the impact speed in this collision
    // (both converge as Δt², measured, reported); at t_c/200 they agree to 6e-6.
    // f32 positions near 1 carry 6e-8 rounding against a peak overlap of ~1e-3 r, so the
    // engines agree to ~1e-4 of the impact speed 0.2: bound 1e-3. ζ = 1 + 1e-6 against the
    // sphere: O(L_c/r) = 2e-6 plus the 6e-6 above: bound 3e-5.
    let divisor = 200.0;
    let steps = 1600; // contact lasts ~200 steps; then the pair is apart
    let speed = 0.2;
    let oblique = |zeta: f64| {
        let mut scene = oblique(zeta);
        scene.physics.dt = scene.physics.contact_time() / divisor;
        scene
    };
    let cpu_sphere = motion(&mut CpuEngine::new(&oblique(1.0)).expect("cpu"), steps);
    let r1 = paper_shape(1.0).radius;
    assert!(
        cpu_sphere[0][1].length() * r1 > 1e-3,
        "friction must spin the spheres"
    );
    for zeta in [1.0, 1.0 + 1e-6] {
        let scene = oblique(zeta);
        let on_gpu = motion(&mut gpu(&scene), steps);
        let on_cpu = motion(&mut CpuEngine::new(&scene).expect("cpu"), steps);
        let r = scene.physics.shapes[0].radius;
        let bound = 1e-3 * speed;
        for (g, c) in on_gpu.iter().zip(&on_cpu) {
            assert!(g[0].is_finite() && g[1].is_finite(), "ζ {zeta}: {g:?}");
            assert!(
                (g[0] - c[0]).length() < bound,
                "ζ {zeta}: v {} vs {}",
                g[0],
                c[0]
            );
            // ω r is a speed: the same bound.
            assert!(
                (g[1] - c[1]).length() * r < bound,
                "ζ {zeta}: ω {} vs {}",
                g[1],
                c[1]
            );
        }
        // And ζ = 1 + 1e-6 behaves as the sphere to O(L_c/r) = 2e-6.
        for (c, s) in on_cpu.iter().zip(&cpu_sphere) {
            assert!(
                (c[0] - s[0]).length() < 1e-5 * speed,
                "ζ {zeta}: {} vs {}",
                c[0],
                s[0]
            );
        }
    }
}

#[test]
fn gpu_deep_overlaps_give_finite_forces_and_are_reported() {
    // Overlaps of 10% and 50% of r, pairs at rest: the first force evaluation reports the
    // overlap (the run loop warns above `overlap_warn` = 0.1), the pair separates with
    // finite velocities, and no more kinetic energy than the stored k_n δ²/2 (the dashpot
    // only removes energy): v_rel ≤ δ sqrt(k_n / m_r).
    for zeta in [1.0, 3.0] {
        let s = paper_shape(zeta);
        for depth in [0.1, 0.5] {
            let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
            let b = Placement::at(
                DVec3::new(1.0 + (2.0 - depth) * s.radius, 1.0, 1.0),
                DVec3::Z,
            );
            let scene = two_particles(zeta, zeta, 0.88, 0.5, a, b);
            let mut e = gpu(&scene);
            e.step(1, true).expect("step");
            let overlap = e.take_max_overlap();
            // The overlap is reported from the evaluation at the end of the step, after the
            // pair has moved apart by (k_n/m_r) δ Δt²/2 ≈ (π²/2)(Δt/t_c)² δ = 2e-3 δ; f32
            // adds 1e-5 relative.
            assert!(
                (overlap / depth - 1.0).abs() < 3e-3,
                "ζ {zeta}: {overlap} vs {depth}"
            );
            assert!(depth < 0.2 || overlap > scene.physics.overlap_warn);
            let contacts = e.contacts();
            assert_eq!(contacts.len(), 1, "ζ {zeta} depth {depth}");
            let expected = scene.physics.contact.k_n * overlap * s.radius;
            let f = contacts[0].force.length();
            // F = k_n δ − γ_n m_r v_n: after one step v_n ≈ (k_n δ/m_r) Δt, so the dashpot
            // changes F by γ_n Δt = −2 ln(e_n)/50 = 5e-3 relative.
            assert!(
                (f / expected - 1.0).abs() < 1e-2,
                "ζ {zeta}: F {f} vs {expected}"
            );
            e.step(500, false).expect("separation");
            let st = e.state();
            let v_rel = (st.velocities[1] - st.velocities[0]).length();
            let m_r = s.mass() / 2.0;
            let bound = depth * s.radius * (scene.physics.contact.k_n / m_r).sqrt();
            assert!(
                v_rel.is_finite() && v_rel > 0.1 * bound && v_rel <= bound * (1.0 + 1e-3),
                "ζ {zeta} {depth}: v_rel {v_rel}, bound {bound}"
            );
        }
    }
}

/// Restitution of a head-on sphere collision centred at `centre` in a closed box of side
/// `side`, on the engine `make` builds.
fn restitution_at(
    centre: DVec3,
    side: f64,
    engine: &mut dyn FnMut(&Scene) -> Box<dyn Engine>,
) -> f64 {
    let v = DVec3::new(0.1, 0.0, 0.0);
    let offset = DVec3::new(0.51 * L, 0.0, 0.0);
    let mut scene = two_particles(
        1.0,
        1.0,
        0.88,
        0.0,
        Placement::at(centre - offset, DVec3::X).moving(v),
        Placement::at(centre + offset, DVec3::X).moving(-v),
    );
    scene.physics.box_size = DVec3::splat(side);
    let mut e = engine(&scene);
    // The surfaces close 0.02 l = 2.5e-3 at 0.2 in 356 steps, the contact lasts 50: after
    // 1000 steps the pair is apart (at 400, as this helper stopped before, it was not).
    e.step(1000, false).expect("collision");
    let st = e.state();
    (st.velocities[1] - st.velocities[0]).x / 0.2
}

#[test]
fn gpu_collisions_far_from_the_origin_keep_their_restitution() {
    // f32 positions: at x ≈ 2 (the far corner of the paper's 16 l box) the spacing of
    // representable positions is 2.4e-7, at x ≈ 0.1 it is 7e-9; one step moves a particle
    // by 3.5e-6 and the peak overlap is ~1e-4. The restitution must not depend on where in
    // the box the pair collides: within 1% (the GPU tests' restitution bound) of the CPU.
    let side = 16.0 * L;
    let mut on_cpu = |s: &Scene| -> Box<dyn Engine> { Box::new(CpuEngine::new(s).expect("cpu")) };
    let reference = restitution_at(DVec3::splat(0.5 * side), side, &mut on_cpu);
    let mut on_gpu = |s: &Scene| -> Box<dyn Engine> { Box::new(gpu(s)) };
    for centre in [
        DVec3::splat(0.1),
        DVec3::splat(side - 0.1),
        DVec3::new(side - 0.07, 0.1, side - 0.07),
    ] {
        let e = restitution_at(centre, side, &mut on_gpu);
        assert!(
            (e - reference).abs() < 0.01 * reference,
            "at {centre}: e {e} vs CPU {reference}"
        );
    }
}

#[test]
fn sphere_rests_on_base_spheres_for_a_million_steps() {
    // One sphere in the hollow of three touching base spheres on a chute tilted by 10°
    // (the hollow's walls are 35° steep, μ = 0.5): it settles, then must stay put for 10⁶
    // steps (35 time units, 2×10⁴ t_c) without creep, drift or growth of energy. After the
    // damped settling (e-folding time ~0.01) any motion left is round-off: 1e-9 l and
    // 1e-9 sqrt(g l) are far above f64 round-off and far below any real creep.
    let shape = paper_shape(1.0);
    let radius = 0.5 * L;
    let centre = DVec3::new(0.5, 0.0, 0.5);
    let base: Vec<BaseSphere> = (0..3)
        .map(|k| {
            let angle = std::f64::consts::TAU * k as f64 / 3.0;
            let horizontal = 2.0 * radius / 3f64.sqrt();
            BaseSphere {
                centre: centre
                    + DVec3::new(horizontal * angle.cos(), radius, horizontal * angle.sin()),
                radius,
            }
        })
        .collect();
    let horizontal = 2.0 * radius / 3f64.sqrt();
    let height = radius + ((radius + shape.radius).powi(2) - horizontal * horizontal).sqrt();
    let start = Placement::at(
        centre + DVec3::new(0.0, height + 1e-3 * shape.radius, 0.0),
        DVec3::X,
    );
    let mut scene = free_scene(
        vec![shape.clone()],
        &[(0, start)],
        paper_law(shape.mass(), 0.88, 0.5),
        1.0,
    );
    scene.base = base;
    scene.physics.wall_y = Some(0.0);
    scene.physics.gravity = chute_gravity(10.0);
    let mut e = CpuEngine::new(&scene).expect("engine");
    e.step(200_000, false).expect("settling");
    let settled = e.state();
    e.step(800_000, true).expect("resting");
    let end = e.state();
    assert_eq!(end.step, 1_000_000);
    let moved = (end.positions[0] - settled.positions[0]).length();
    assert!(moved < 1e-9 * L, "crept by {moved}");
    assert!(
        end.velocities[0].length() < 1e-9 * L.sqrt(),
        "v = {}",
        end.velocities[0]
    );
    assert!(end.angular_velocities[0].length() * shape.radius < 1e-9 * L.sqrt());
    // Resting on all three: each carries about a third of m g cos θ / cos 35° (k_n δ), an
    // overlap near 1e-5 r, far below the warning level.
    let contacts = e.contacts();
    assert_eq!(contacts.len(), 3, "{contacts:?}");
    assert!(e.take_max_overlap() < 1e-3);
    let total: DVec3 = contacts.iter().map(|c| c.force).sum();
    // The base forces balance gravity exactly at rest (to round-off of the sum).
    let weight = shape.mass() * scene.physics.gravity;
    assert!(
        (total + weight).length() < 1e-9 * weight.length(),
        "{total} vs {weight}"
    );
}

/// Every overlapping particle pair of `state`, by testing all pairs.
fn brute_force_pairs(scene: &Scene, state: &State) -> BTreeSet<(u32, u32)> {
    overlapping_pairs(scene, state)
        .into_iter()
        // Contacts shallower than 1e-4 r may be seen either way in f32.
        .filter(|(i, j, g)| {
            g.overlap > 1e-4 * scene.shape_of(*i).radius.min(scene.shape_of(*j).radius)
        })
        .map(|(i, j, _)| (i as u32, j as u32))
        .collect()
}

/// A periodic gas of long rods (l = 1/2, ζ = 8), spheres and short rods (l = 1/8) with
/// random orientations and velocities, no gravity.
fn mixed_lengths(seed: u64) -> Scene {
    let long = Shape::from_aspect_ratio(4.0 * L, 8.0, 2500.0);
    let shapes = vec![long, paper_shape(1.0), paper_shape(3.0)];
    let mut rng = SplitMix64::new(seed);
    let side = 1.5;
    // A lattice of spacing 0.25 (8 l/4 ≥ the short particles' length) holds the short
    // particles; the long rods lie in the gaps between lattice planes along x.
    let mut particles = Vec::new();
    for k in 0..3 {
        let p = DVec3::new(0.75, 0.125 + 0.5 * k as f64, 0.125 + 0.5 * k as f64);
        particles.push((0u16, Placement::at(p, DVec3::X).moving(rng.vector(1.0))));
    }
    for a in 0..6 {
        for b in 0..6 {
            for c in 0..6 {
                let p =
                    DVec3::new(a as f64, b as f64, c as f64) * 0.25 + DVec3::new(0.125, 0.0, 0.0);
                let species = 1 + (a + b + c) % 2;
                let mut placement = Placement::at(p, DVec3::X).moving(rng.vector(1.5));
                placement.orientation = rng.orientation();
                particles.push((species as u16, placement));
            }
        }
    }
    let mut scene = free_scene(
        shapes,
        &particles,
        paper_law(paper_shape(3.0).mass(), 0.88, 0.5),
        side,
    );
    scene.physics.periodic = [true, true, true];
    scene
}

#[test]
fn mixed_lengths_lose_no_contact_on_either_engine() {
    // Long rods four times the length of the short particles share one cell list (cells
    // sized by the longest): over 2000 steps of a colliding gas every overlapping pair found
    // by brute force must be in the engine's records, on both engines (contacts shallower
    // than 1e-4 r excepted, which f32 may see either way).
    let scene = mixed_lengths(5);
    let brute0 = brute_force_pairs(&scene, &scene.initial);
    assert!(
        brute0.is_empty(),
        "the lattice start must be free of overlaps: {brute0:?}"
    );
    let mut engines: Vec<Box<dyn Engine>> = vec![
        Box::new(CpuEngine::new(&scene).expect("cpu")),
        Box::new(gpu(&scene)),
    ];
    for e in engines.iter_mut() {
        let mut checked = 0;
        let mut long_contacts = 0;
        for _ in 0..200 {
            e.step(10, true).expect("steps");
            let state = e.state();
            let listed: BTreeSet<(u32, u32)> = e
                .contacts()
                .iter()
                .filter_map(|c| match Partner::decode(c.j) {
                    Partner::Particle(j) => Some((c.i.min(j), c.i.max(j))),
                    _ => None,
                })
                .collect();
            let reference = brute_force_pairs(&scene, &state);
            let missed: Vec<_> = reference.difference(&listed).collect();
            assert!(
                missed.is_empty(),
                "{}: missed {missed:?} at step {}",
                e.backend(),
                state.step
            );
            checked += reference.len();
            long_contacts += reference.iter().filter(|p| p.0 < 3).count();
        }
        // The gas must actually collide, with the long rods too, for the check to mean anything.
        assert!(
            checked > 50 && long_contacts > 10,
            "{}: {checked} contacts, {long_contacts} with long rods",
            e.backend()
        );
    }
}

#[test]
fn one_particle_chute_run_from_scene_file_to_profile() {
    // One rod dropped into the built-in chute: the run loop, the file (contact frames with
    // zero contacts) and the profiler must all handle a
    // single particle; the profile's mass is the rod's mass.
    let edits = [
        ("count", "1"),
        ("max_duration", "1.0"),
        ("backend", "\"cpu\""),
        ("particle_interval", "0.05"),
        ("contact_interval", "0.05"),
    ];
    let text: String = DEFAULT_SCENE
        .lines()
        .map(|line| {
            let key = line.split('=').next().unwrap_or("").trim();
            match edits.iter().find(|(k, _)| *k == key) {
                Some((k, v)) => format!("{k} = {v}\n"),
                None => format!("{line}\n"),
            }
        })
        .collect();
    let cfg = RunConfig::parse("one-particle.toml", &text, None).expect("scene");
    assert_eq!(cfg.count, 1);
    let scene = build_scene(&cfg, default_cache_dir().as_deref()).expect("set-up");
    let mut engine = make_engine(cfg.backend, &scene).expect("engine");
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("one.mcap");
    let summary = run(
        &cfg,
        &scene,
        engine.as_mut(),
        &RunOptions::new(&file, text.clone()),
    )
    .expect("run");
    assert_eq!(summary.reason, EndReason::Completed, "{summary:?}");
    assert_eq!(summary.particles, 1);
    let reader = TrajectoryReader::open(&file).expect("open");
    let counts: Vec<usize> = reader
        .contact_frames(TimeWindow::ALL, 1)
        .expect("contacts")
        .map(|f| f.expect("frame").i.len())
        .collect();
    assert!(counts.len() >= 15, "{counts:?}");
    assert_eq!(counts[0], 0, "the rod starts in the air: {counts:?}");
    // It lands and hops down the rough base at the default angle (contacts last t_c, so most frames
    // hold none): by the end its centre is within two lengths of the base top.
    let base_top = scene
        .base
        .iter()
        .map(|b| b.centre.y + b.radius)
        .fold(0.0, f64::max);
    let end = engine.state().positions[0];
    assert!(
        end.y > base_top && end.y < base_top + 2.0 * L,
        "rod at {end}, base top {base_top}"
    );
    let profiles = Profiler::new(Params {
        widths: vec![0.02],
        ..Params::default()
    })
    .quiet(true)
    .run(&[&file])
    .expect("profile");
    assert_eq!(profiles.particles, 1);
    let rows = &profiles.widths[0].rows;
    let mass: f64 =
        rows.iter().map(|r| r.density).sum::<f64>() * (rows[1].y - rows[0].y) * profiles.area;
    // Grid spacing w/2 sums the Gaussian to well below 1e-3 (its support lies in the grid).
    assert!(
        (mass / cfg.particle_mass() - 1.0).abs() < 1e-3,
        "mass {mass} vs {}",
        cfg.particle_mass()
    );
    for r in rows {
        assert!(
            r.density.is_finite() && r.velocity.is_none_or(|v| v.iter().all(|x| x.is_finite()))
        );
    }
}

/// Restitution of a head-on collision of two ζ = 3 rods side by side (axes along z)
/// centred at `centre` in a closed box of side `side`, on the engine `make` builds.
fn rod_restitution_at(
    centre: DVec3,
    side: f64,
    engine: &mut dyn FnMut(&Scene) -> Box<dyn Engine>,
) -> f64 {
    let r = paper_shape(3.0).radius;
    let v = DVec3::new(0.1, 0.0, 0.0);
    let offset = DVec3::new(1.01 * r, 0.0, 0.0);
    let mut scene = two_particles(
        3.0,
        3.0,
        0.88,
        0.0,
        Placement::at(centre - offset, DVec3::Z).moving(v),
        Placement::at(centre + offset, DVec3::Z).moving(-v),
    );
    scene.physics.box_size = DVec3::splat(side);
    let mut e = engine(&scene);
    // The surfaces close 0.02 r in 15 steps; after 400 the pair is apart.
    e.step(400, false).expect("collision");
    let st = e.state();
    (st.velocities[1] - st.velocities[0]).x / 0.2
}

#[test]
fn gpu_collisions_at_1e4_lengths_from_the_origin_keep_the_cpu_restitution() {
    // Spheres and ζ = 3 rods colliding at x = 1, 16, 128 and 1250 = 10⁴ l (closed boxes
    // reaching there) against the f64 CPU engine at the origin: f32 coordinates there are
    // spaced 1.2e-7, 1.9e-6, 1.5e-5 and 1.2e-4, and a collision at 0.2 peaks at an
    // overlap of 1.1e-4 (spheres), so offsets taken from the stored f32 centres alone lose
    // the collision: measured before the fix, restitution off by 6e-5, 1.2e-4 (rods
    // 3.5e-4), 7.6e-3 (1.7e-2) and 5.6e-2 (rods 0.155: e > 1, energy gained). The engine
    // now takes x_i − x_j of the stored centres (exact for nearby f32 values) and adds the
    // difference of their drift residuals, so the offset is as good as at the origin:
    // measured 5.9e-6 (spheres) and 2.3e-7 (rods) at every x. Bound 1e-4: the f32
    // rounding of the force and velocity updates (6e-8 per operation over ~10² contact
    // steps) with an order of margin, and below the uncorrected error from x = 16 on. No
    // origin shift or refusal is needed: the residuals are the shift, particle by particle.
    let mut on_cpu = |s: &Scene| -> Box<dyn Engine> { Box::new(CpuEngine::new(s).expect("cpu")) };
    let mut on_gpu = |s: &Scene| -> Box<dyn Engine> { Box::new(gpu(s)) };
    let far = 1e4 * L;
    let reference = (
        restitution_at(DVec3::splat(0.5), 1.0, &mut on_cpu),
        rod_restitution_at(DVec3::splat(0.5), 1.0, &mut on_cpu),
    );
    for x in [1.0, 16.0, 128.0, far] {
        let centre = DVec3::new(x, 0.5, 0.5);
        let side = x + 1.0;
        let spheres = restitution_at(centre, side, &mut on_gpu);
        let rods = rod_restitution_at(centre, side, &mut on_gpu);
        for (name, e, reference) in [
            ("spheres", spheres, reference.0),
            ("rods", rods, reference.1),
        ] {
            println!("x = {x}: {name} e {e:.7} vs CPU at the origin {reference:.7}");
            assert!(
                (e / reference - 1.0).abs() < 1e-4,
                "x = {x}: {name} e {e} vs CPU {reference}"
            );
        }
    }
}

/// A head-on collision along x of two equal particles of aspect ratio ζ (rods side by side,
/// axes along z) at relative speed `v_rel`, surfaces 0.01 r apart.
fn head_on_pair(zeta: f64, e_n: f64, v_rel: f64) -> Scene {
    let s = paper_shape(zeta);
    let gap = 0.005 * s.radius;
    let v = DVec3::new(0.5 * v_rel, 0.0, 0.0);
    let a = Placement::at(DVec3::new(1.0 - s.radius - gap, 1.0, 1.0), DVec3::Z).moving(v);
    let b = Placement::at(DVec3::new(1.0 + s.radius + gap, 1.0, 1.0), DVec3::Z).moving(-v);
    two_particles(zeta, zeta, e_n, 0.0, a, b)
}

#[test]
fn gpu_head_on_impacts_at_100_times_the_flow_speed_report_or_stop_like_the_cpu() {
    // Impact speed 100 sqrt(g l) (sim/cpu/tests/hard_cases.rs has the closed form): spheres
    // peak at δ/r = 0.297, reported as on the CPU to f32 rounding of an overlap of 0.02
    // (1e-6 relative; bound 1e-3, the GPU tests' force tolerance), with the CPU's
    // restitution to 1e-3 as in `gpu_sphere_limits_...`. ζ = 4 and 10 rods pass
    // overlap_stop = 0.9: one call of 100 steps must stop with a blow-up at the CPU
    // engine's step (14 and 5: δ grows by ~0.07 r a step there, far above f32 rounding, so
    // the same step) naming the particle and the remedy.
    let v_rel = 100.0 * L.sqrt();
    let scene = head_on_pair(1.0, 0.88, v_rel);
    let (mut g, mut c) = (gpu(&scene), CpuEngine::new(&scene).expect("cpu"));
    let (vg, vc) = (motion(&mut g, 200), motion(&mut c, 200));
    let (og, oc) = (g.take_max_overlap(), c.take_max_overlap());
    assert!((og / oc - 1.0).abs() < 1e-3, "δ/r {og} vs CPU {oc}");
    assert!(og > scene.physics.overlap_warn && og < scene.physics.overlap_stop);
    let e = |v: &[[DVec3; 2]]| (v[1][0] - v[0][0]).x / v_rel;
    assert!(vg.iter().all(|m| m[0].is_finite() && m[1].is_finite()));
    assert!(
        (e(&vg) - e(&vc)).abs() < 1e-3,
        "e {} vs CPU {}",
        e(&vg),
        e(&vc)
    );
    for zeta in [4.0, 10.0] {
        let scene = head_on_pair(zeta, 0.88, v_rel);
        let step_of = |engine: &mut dyn Engine| match engine.step(100, false) {
            Err(chute_model::engine::EngineError::BlowUp {
                step,
                particle,
                message,
            }) => {
                assert!(particle <= 1, "{message}");
                assert!(
                    message.contains("overlap_stop") && message.contains("time step"),
                    "{message}"
                );
                println!("ζ {zeta} on {}: step {step}: {message}", engine.backend());
                step
            }
            other => panic!("ζ {zeta}: expected a blow-up, got {other:?}"),
        };
        let on_gpu = step_of(&mut gpu(&scene));
        let on_cpu = step_of(&mut CpuEngine::new(&scene).expect("cpu"));
        assert_eq!(on_gpu, on_cpu, "ζ {zeta}");
    }
}

#[test]
fn gpu_strongly_damped_impacts_at_e_n_0_05_rebound_like_the_cpu() {
    // e_n = 0.05 at the default Δt = t_c/50 (the CPU test bounds the Δt error): spheres,
    // ζ = 3 and ζ = 10 rods; the GPU's rebound must be the CPU's to 1e-3 of the impact
    // speed (as for e_n = 0.88), positive (no sticking), finite.
    for zeta in [1.0, 3.0, 10.0] {
        let scene = head_on_pair(zeta, 0.05, 0.2);
        let steps = 400; // contact ~70 steps (t_c grows by 1.38 at e_n = 0.05)
        let vg = motion(&mut gpu(&scene), steps);
        let vc = motion(&mut CpuEngine::new(&scene).expect("cpu"), steps);
        let e = |v: &[[DVec3; 2]]| (v[1][0] - v[0][0]).x / 0.2;
        println!("ζ {zeta}: e GPU {:.5}, CPU {:.5}", e(&vg), e(&vc));
        assert!(vg.iter().all(|m| m[0].is_finite() && m[1].is_finite()));
        assert!(e(&vg) > 0.0 && (e(&vg) - e(&vc)).abs() < 1e-3, "ζ {zeta}");
    }
}

#[test]
fn gpu_caps_of_zeta_10_and_20_rods_match_closed_form_cap_contacts() {
    // The cap–cap and cap–side contacts of the CPU test on the f32 engine: the force
    // −k_n δ n̂ at δ = 0.02 r. The centres are stored exactly (value + residual), so only
    // the f32 arithmetic of the geometry counts: 1e-7 of |d| = 2r, 1e-5 of δ; bound 1e-3
    // (the GPU tests' force tolerance); the point to 1e-6 l.
    for zeta in [10.0, 20.0] {
        for mut case in cap_contacts(zeta, 0.02) {
            let name = case.name;
            case.scene.physics.dt = 1e-6 * case.scene.physics.contact_time();
            let mut e = gpu(&case.scene);
            e.step(1, true).expect("step");
            let c = e.contacts();
            assert_eq!(c.len(), 1, "ζ {zeta} {name}");
            let f = if c[0].i == 0 { c[0].force } else { -c[0].force };
            assert!(
                (f - case.force).length() < 1e-3 * case.force.length(),
                "ζ {zeta} {name}: F {f} vs {}",
                case.force
            );
            assert!(
                (c[0].point - case.point).length() < 1e-6 * L,
                "ζ {zeta} {name}: point {} vs {}",
                c[0].point,
                case.point
            );
        }
    }
}

/// The largest overlap δ / min(r_i, r_j) of any particle pair or particle–base-sphere pair
/// of `state` (f64 reference geometry, all pairs).
fn largest_overlap(scene: &Scene, state: &State) -> f64 {
    let mut worst = 0.0f64;
    let image = |d: DVec3| minimum_image(d, scene.physics.box_size, scene.physics.periodic);
    for i in 0..scene.len() {
        let a = scene.shape_of(i);
        let u_i = axis_of(state.orientations[i]);
        let mut partners: Vec<(DVec3, DVec3, f64, f64)> = ((i + 1)..scene.len())
            .map(|j| {
                let b = scene.shape_of(j);
                (
                    state.positions[j],
                    axis_of(state.orientations[j]),
                    0.5 * b.core_length,
                    b.radius,
                )
            })
            .collect();
        partners.extend(
            scene
                .base
                .iter()
                .map(|b| (b.centre, DVec3::X, 0.0, b.radius)),
        );
        for (x_j, u_j, h_j, r_j) in partners {
            let d0 = image(state.positions[i] - x_j);
            if let Some(g) = segment_contact(d0, u_i, 0.5 * a.core_length, a.radius, u_j, h_j, r_j)
            {
                worst = worst.max(g.overlap / a.radius.min(r_j));
            }
        }
    }
    worst
}

#[test]
fn gpu_zeta_20_rods_in_a_chute_stay_finite_and_never_pass_through() {
    // The CPU test's thin rods on the f32 engine: 48 ζ = 20 rods dropped on the rough base
    // of a 30° chute, 3×10⁴ steps (the lower layers land): finite, the guard never reached,
    // and every 500 steps no pair overlaps beyond the largest overlap the engine reported
    // (f32 centres and geometry: 1e-3 of the overlap ~1e-2 r, bound 1e-3 r).
    let mut scene = chute_model::testing::dense_packing(48, 20.0, true, 3);
    scene.physics.gravity = chute_gravity(30.0);
    let mut e = gpu(&scene);
    let (mut reported, mut found) = (0.0f64, 0.0f64);
    for _ in 0..60 {
        e.step(500, false).expect("steps");
        let s = e.state();
        assert!(
            s.positions
                .iter()
                .chain(&s.velocities)
                .chain(&s.angular_velocities)
                .all(|v| v.is_finite()),
            "non-finite state at step {}",
            s.step
        );
        reported = reported.max(e.take_max_overlap());
        found = found.max(largest_overlap(&scene, &s));
        assert!(
            found <= reported + 1e-3,
            "δ/r {found} beyond the reported {reported}"
        );
    }
    println!("GPU ζ 20 chute: reported δ/r {reported:.3e}, sampled {found:.3e}");
    assert!(
        found > 0.0 && reported < scene.physics.overlap_stop,
        "{reported}"
    );
}

/// Rod j (ζ = 3) on rod i on the wall, gravity −y, e_n = 1, μ = 0, j's axis tilted by
/// `tilt` in the vertical plane and sliding along x across 80% of i's core in `steps`
/// steps (the CPU test's set-up).
fn sliding_rods(tilt: f64, steps: u64) -> Scene {
    let shape = paper_shape(3.0);
    let (r, h, m) = (shape.radius, 0.5 * shape.core_length, shape.mass());
    let law = paper_law(m, 1.0, 0.0);
    let k_n = law.k_n;
    let y_i = r - m / k_n;
    let y_j = y_i + 2.0 * r - m / k_n;
    let i = Placement::at(DVec3::new(1.0, y_i, 1.0), DVec3::X);
    let j = Placement::at(
        DVec3::new(1.0 - 0.8 * h, y_j, 1.0),
        DVec3::new(tilt.cos(), tilt.sin(), 0.0),
    );
    let mut scene = free_scene(vec![shape], &[(0, i), (0, j)], law, 2.0);
    let speed = 1.6 * h / (steps as f64 * scene.physics.dt);
    scene.initial.velocities[1] = DVec3::new(speed, 0.0, 0.0);
    scene.physics.gravity = DVec3::new(0.0, -1.0, 0.0);
    scene.physics.wall_y = Some(0.0);
    scene
}

#[test]
fn gpu_nearly_parallel_rods_sliding_for_1e5_steps_keep_the_force_within_k_n_h_sin_theta_of_exact() {
    // The CPU test's sliding pair at 1e-6 rad on the f32 engine, sampled every 100 steps:
    // the pair force is k_n δ with δ within h sin θ of the exact overlap (any point of the
    // overlap is within that of the closest one; the f32 engine counts cores as parallel
    // below sin² = 1e-6 and takes the middle of the overlap), plus the f32 rounding of the
    // core distance 2r: 6e-8 × 0.04 = 2.5e-9, bound 1e-8 (1.6% of the resting overlap
    // m g/k_n = 6.3e-7). Finite throughout, in contact at 90% of the samples at least
    // (the CPU: 95% of the steps; measured 94%). Before the engine took the clearly closer
    // end of the overlap below its parallel threshold (`closest_parameters`), j tipped
    // about the middle of the overlap, sank 8e-4 r into i until the tilt reached 1e-3 rad,
    // and was thrown off at 0.018 by the jump to the end: in contact at 7% of the samples.
    let steps = 100_000;
    let scene = sliding_rods(1e-6, steps);
    let shape = scene.physics.shapes[0].clone();
    let (r, h) = (shape.radius, 0.5 * shape.core_length);
    let k_n = scene.physics.contact.k_n;
    let mut e = gpu(&scene);
    let (mut touching, mut worst) = (0, 0.0f64);
    for _ in 0..steps / 100 {
        e.step(100, true).expect("steps");
        let s = e.state();
        assert!(s
            .positions
            .iter()
            .chain(&s.velocities)
            .all(|v| v.is_finite()));
        let pair: Vec<_> = e
            .contacts()
            .into_iter()
            .filter(|c| matches!(Partner::decode(c.j), Partner::Particle(_)))
            .collect();
        if pair.is_empty() {
            continue;
        }
        touching += 1;
        let (u_i, u_j) = (axis_of(s.orientations[0]), axis_of(s.orientations[1]));
        let sin = u_i.cross(u_j).length();
        let exact = 2.0 * r - end_point_distance(s.positions[0] - s.positions[1], u_i, u_j, h);
        let delta = pair[0].force.length() / k_n;
        let allowed = h * sin + 1e-8;
        assert!(
            (delta - exact).abs() <= allowed,
            "step {}: δ {delta:e} vs exact {exact:e}, allowed {allowed:e}",
            s.step
        );
        worst = worst.max((delta - exact).abs() / allowed);
    }
    println!("GPU near-parallel: {touching} of 1000 samples in contact, |δ − exact| ≤ {worst:.3} of the bound");
    assert!(touching > 900, "{touching}");
}
