//! Binary collisions on the GPU engine against closed-form results: restitution of
//! head-on sphere and rod collisions, momentum conservation of a rod pair, contacts across
//! periodic seams, degenerate segment geometry against the f64 CPU engine, the partner
//! codes of the contact records.

mod common;

use chute_cpu::CpuEngine;
use chute_formats::Partner;
use chute_model::engine::Engine;
use chute_model::scene::BaseSphere;
use chute_model::state::State;
use chute_model::testing::{
    free_scene, paper_law, paper_shape, two_particles, Placement, PAPER_LENGTH,
};
use common::gpu;
use glam::{DQuat, DVec3};

const L: f64 = PAPER_LENGTH;

#[test]
fn adapter_is_available() {
    assert!(
        chute_gpu::gpu_available(),
        "no wgpu adapter: install mesa-vulkan-drivers (llvmpipe) and libvulkan1 to run the GPU tests"
    );
}

/// Restitution e = |v_rel after| / |v_rel before| of a head-on collision.
fn restitution(a: Placement, b: Placement, zeta: f64) -> f64 {
    let scene = two_particles(zeta, zeta, 0.88, 0.0, a, b)
        .validate()
        .unwrap();
    let before = relative_velocity(&scene.initial).length();
    let mut e = gpu(&scene);
    let after = run_until_apart(&mut e, 10, 20_000);
    relative_velocity(&after).length() / before
}

// The linear spring-dashpot gives e_n exactly in continuous time (model.md §3); with
// Δt = t_c/50 velocity Verlet is off by O((Δt/t_c)²) ≈ 1e-3 and f32 adds ~1e-6, so 1% is
// the brief's bound with room to spare.
const E_TOLERANCE: f64 = 0.01;

#[test]
fn head_on_spheres_give_e_n() {
    let v = DVec3::new(0.1, 0.0, 0.0);
    let a = Placement::at(DVec3::new(1.0, 1.2, 1.1), DVec3::X).moving(v);
    let b = Placement::at(DVec3::new(1.0 + 1.02 * L, 1.2, 1.1), DVec3::X).moving(-v);
    let e = restitution(a, b, 1.0);
    assert!((e - 0.88).abs() < E_TOLERANCE * 0.88, "e = {e}");
}

#[test]
fn head_on_rods_give_e_n() {
    // End to end along the common axis, and side by side with parallel axes (the
    // parallel-segment branch: contact at the middle of the overlap, no torque).
    let v = DVec3::new(0.1, 0.0, 0.0);
    let zeta = 3.0;
    let end_to_end = (
        Placement::at(DVec3::new(1.0, 1.2, 1.1), DVec3::X).moving(v),
        Placement::at(DVec3::new(1.0 + 1.01 * L, 1.2, 1.1), DVec3::X).moving(-v),
    );
    let r = paper_shape(zeta).radius;
    let side_by_side = (
        Placement::at(DVec3::new(1.0, 1.2, 1.1), DVec3::Z).moving(v),
        Placement::at(DVec3::new(1.0 + 2.05 * r, 1.2, 1.1), DVec3::Z).moving(-v),
    );
    for (name, (a, b)) in [("end to end", end_to_end), ("side by side", side_by_side)] {
        let e = restitution(a, b, zeta);
        assert!((e - 0.88).abs() < E_TOLERANCE * 0.88, "{name}: e = {e}");
    }
}

#[test]
fn rod_pair_conserves_momentum() {
    // An oblique, spinning, frictional collision of two rods: F_ji = −F_ij bitwise (the
    // pair is evaluated in canonical order from both sides), so linear momentum changes
    // only by f32 rounding of the velocity updates, and angular momentum about the origin
    // only by rounding of the lever arms.
    let zeta = 3.0;
    let a = Placement {
        position: DVec3::new(1.0, 1.2, 1.1),
        orientation: DQuat::from_rotation_arc(DVec3::X, DVec3::new(1.0, 0.3, 0.2).normalize()),
        velocity: DVec3::new(0.15, 0.02, -0.01),
        angular_velocity: DVec3::new(0.5, -2.0, 1.0),
    };
    let b = Placement {
        position: DVec3::new(1.0 + 0.9 * L, 1.2 + 0.1 * L, 1.1 - 0.05 * L),
        orientation: DQuat::from_rotation_arc(DVec3::X, DVec3::new(0.2, 1.0, -0.4).normalize()),
        velocity: DVec3::new(-0.1, 0.0, 0.03),
        angular_velocity: DVec3::new(-1.0, 0.0, 3.0),
    };
    let scene = two_particles(zeta, zeta, 0.88, 0.5, a, b)
        .validate()
        .unwrap();
    let m = paper_shape(zeta).mass();
    let shape = paper_shape(zeta);
    let momenta = |s: &chute_model::state::State| {
        let p = m * (s.velocities[0] + s.velocities[1]);
        let mut l = DVec3::ZERO;
        for k in 0..2 {
            let q = s.orientations[k];
            let wb = q.inverse() * s.angular_velocities[k];
            let spin = q * DVec3::new(
                wb.x * shape.inertia_parallel(),
                wb.y * shape.inertia_perpendicular(),
                wb.z * shape.inertia_perpendicular(),
            );
            l += s.positions[k].cross(m * s.velocities[k]) + spin;
        }
        (p, l)
    };
    let (p0, l0) = momenta(&scene.initial);
    let mut e = gpu(&scene);
    let after = run_until_apart(&mut e, 10, 20_000);
    let (p1, l1) = momenta(&after);
    let p_scale = m * 0.25;
    let l_scale = 1.3 * m * 0.25 + shape.inertia_perpendicular() * 3.0;
    // The contact changed the momenta of each rod by O(1) of these scales; f32 rounding
    // over ~10^3 steps leaves ~1e-6 relative.
    assert!((p1 - p0).length() < 1e-5 * p_scale, "Δp = {}", p1 - p0);
    assert!(
        (l1 - l0).length() < 1e-4 * l_scale,
        "ΔL = {} of {}",
        l1 - l0,
        l0
    );
    let change = (after.velocities[0] - scene.initial.velocities[0]).length();
    assert!(change > 0.01, "the rods did not interact (Δv = {change})");
}

#[test]
fn contacts_across_periodic_seams() {
    // Two spheres straddling the x seam, two straddling the z seam (a second scene), each
    // moving towards the other through the seam: they must collide as in the interior.
    let shape = paper_shape(1.0);
    let law = paper_law(shape.mass(), 0.88, 0.0);
    let side = 20.0 * L;
    let v = 0.1;
    for axis in [0usize, 2] {
        let mut xa = DVec3::new(1.0, 1.2, 1.1);
        let mut xb = xa;
        xa[axis] = 0.01 * L;
        xb[axis] = side - 1.01 * L;
        let mut va = DVec3::ZERO;
        va[axis] = -v;
        let particles = [
            (0, Placement::at(xa, DVec3::X).moving(va)),
            (0, Placement::at(xb, DVec3::X).moving(-va)),
        ];
        let mut scene = free_scene(vec![shape.clone()], &particles, law.clone(), side);
        scene.physics.periodic = [true, false, true];
        let scene = scene.validate().unwrap();
        let mut e = gpu(&scene);
        let mut seen = None;
        for _ in 0..400 {
            e.step(5, true).unwrap();
            if let Some(c) = e.contacts().first() {
                seen = Some(*c);
                break;
            }
        }
        let c = seen.unwrap_or_else(|| panic!("no contact across the seam of axis {axis}"));
        assert_eq!((c.i, c.j), (0, 1));
        // Particle 1 sits across the seam below particle 0: the force on 0 points +axis.
        assert!(
            c.force[axis] > 0.0
                && c.force[axis].abs() > 1e3 * (c.force - c.force[axis] * unit(axis)).length(),
            "axis {axis}: force {}",
            c.force
        );
        // The contact point lies half-way between the two centres (minimum image): r from
        // each, to within the overlap (δ ≪ 0.01 L at this speed).
        let st = e.state();
        for k in 0..2 {
            let d = chute_model::geometry::minimum_image(
                c.point - st.positions[k],
                scene.physics.box_size,
                scene.physics.periodic,
            );
            assert!(
                (d.length() - 0.5 * L).abs() < 0.01 * L,
                "axis {axis}: point {} vs centre {}",
                c.point,
                st.positions[k]
            );
        }
        let after = run_until_apart(&mut e, 10, 20_000);
        let e_n = after.velocities[0][axis] / v;
        assert!(
            (e_n - 0.88).abs() < E_TOLERANCE * 0.88,
            "axis {axis}: e = {e_n}"
        );
    }
}

fn unit(axis: usize) -> DVec3 {
    let mut u = DVec3::ZERO;
    u[axis] = 1.0;
    u
}

#[test]
fn degenerate_segment_contacts_match_cpu() {
    // One force evaluation of each configuration on both engines: crossing axes (|d| = 0),
    // parallel overlapping cores, collinear end-to-end cores, a T, skew rods, rod on a
    // sphere. Records compared with the f64 CPU engine.
    let rod = paper_shape(3.0);
    let sphere = paper_shape(1.0);
    let r = rod.radius;
    let law = paper_law(rod.mass(), 0.88, 0.5);
    let c = DVec3::new(1.0, 1.2, 1.1);
    let x = DVec3::X;
    let y = DVec3::Y;
    let z = DVec3::Z;
    let cases: Vec<(&str, Vec<(u16, Placement)>)> = vec![
        (
            "crossing axes",
            vec![(0, Placement::at(c, x)), (0, Placement::at(c, z))],
        ),
        (
            "parallel overlapping",
            vec![
                (0, Placement::at(c, x)),
                (0, Placement::at(c + DVec3::new(0.3 * L, 1.8 * r, 0.0), x)),
            ],
        ),
        (
            "antiparallel overlapping",
            vec![
                (0, Placement::at(c, x)),
                (0, Placement::at(c + DVec3::new(-0.2 * L, 0.0, 1.9 * r), -x)),
            ],
        ),
        (
            "collinear",
            vec![
                (0, Placement::at(c, x)),
                (0, Placement::at(c + 0.98 * L * x, x)),
            ],
        ),
        (
            "T",
            vec![
                (0, Placement::at(c, x)),
                (
                    0,
                    Placement::at(c + DVec3::new(0.1 * L, 0.5 * L + 0.8 * r, 0.0), y),
                ),
            ],
        ),
        (
            "skew",
            vec![
                (0, Placement::at(c, DVec3::new(1.0, 0.2, 0.1))),
                (
                    0,
                    Placement::at(
                        c + DVec3::new(0.1 * L, 1.5 * r, 0.05 * L),
                        DVec3::new(0.3, 0.1, 1.0),
                    ),
                ),
            ],
        ),
        (
            "rod on sphere",
            vec![
                (0, Placement::at(c, x)),
                (
                    1,
                    Placement::at(c + DVec3::new(0.2 * L, r + 0.45 * L, 0.0), x),
                ),
            ],
        ),
    ];
    for (name, particles) in cases {
        let particles: Vec<(u16, Placement)> = particles
            .into_iter()
            .map(|(k, p)| (k, p.moving(DVec3::new(0.01, -0.02, 0.005))))
            .collect();
        let mut scene = free_scene(
            vec![rod.clone(), sphere.clone()],
            &particles,
            law.clone(),
            20.0 * L,
        );
        // Crossing cores overlap by 2r: a configuration to evaluate, not a blow-up.
        scene.physics.overlap_stop = 3.0;
        let scene = scene.validate().unwrap();
        let mut g = gpu(&scene);
        let mut cpu = CpuEngine::new(&scene).unwrap();
        g.step(1, true).unwrap();
        cpu.step(1, true).unwrap();
        let (gc, cc) = (g.contacts(), cpu.contacts());
        assert_eq!(gc.len(), 1, "{name}: GPU contacts {gc:?}");
        assert_eq!(cc.len(), 1, "{name}: CPU contacts {cc:?}");
        let (a, b) = (gc[0], cc[0]);
        assert_eq!((a.i, a.j), (b.i, b.j), "{name}");
        // f32 positions of O(1) carry 1e-7 absolute; an overlap of ~0.1 r makes the
        // force relatively sensitive by ~1e-7/(0.1 r) ≈ 5e-5: 1e-3 relative is safe.
        let scale = b.force.length();
        assert!(
            (a.force - b.force).length() < 1e-3 * scale,
            "{name}: {} vs {}",
            a.force,
            b.force
        );
        assert!(
            (a.point - b.point).length() < 1e-4 * L,
            "{name}: {} vs {}",
            a.point,
            b.point
        );
        assert!(a.force.is_finite() && scale > 0.0, "{name}");
    }
}

#[test]
fn record_partner_codes_decode_as_the_file_format() {
    // A rod lying on the wall with both core ends, a sphere on a base sphere, two touching
    // spheres: one force evaluation must record each kind of partner, with the codes of
    // `chute_formats::Partner`, at the points the CPU engine records them.
    let rod = paper_shape(3.0);
    let sphere = paper_shape(1.0);
    let (r, s) = (rod.radius, sphere.radius);
    let law = paper_law(rod.mass(), 0.88, 0.5);
    let base = BaseSphere {
        centre: DVec3::new(12.0 * L, 3.0 * L, 12.0 * L),
        radius: s,
    };
    let particles = [
        (
            0,
            Placement::at(DVec3::new(5.0 * L, 0.95 * r, 5.0 * L), DVec3::X),
        ),
        (
            1,
            Placement::at(base.centre + 1.95 * s * DVec3::Y, DVec3::X),
        ),
        (
            1,
            Placement::at(DVec3::new(5.0 * L, 5.0 * L, 12.0 * L), DVec3::X),
        ),
        (
            1,
            Placement::at(DVec3::new(5.0 * L + 1.95 * s, 5.0 * L, 12.0 * L), DVec3::X),
        ),
    ];
    let mut scene = free_scene(vec![rod.clone(), sphere.clone()], &particles, law, 20.0 * L);
    scene.physics.wall_y = Some(0.0);
    scene.base = vec![base];
    let scene = scene.validate().unwrap();
    let mut g = gpu(&scene);
    let mut cpu = CpuEngine::new(&scene).unwrap();
    g.step(1, true).unwrap();
    cpu.step(1, true).unwrap();
    let sorted = |mut c: Vec<chute_model::engine::ContactRecord>| {
        c.sort_by_key(|c| (c.i, c.j));
        c
    };
    let (gc, cc) = (sorted(g.contacts()), sorted(cpu.contacts()));
    let partners: Vec<(u32, Partner)> = gc.iter().map(|c| (c.i, Partner::decode(c.j))).collect();
    assert_eq!(
        partners,
        [
            (0, Partner::Wall(0)),
            (0, Partner::Wall(1)),
            (1, Partner::Base(0)),
            (2, Partner::Particle(3))
        ]
    );
    assert_eq!(gc.len(), cc.len(), "CPU contacts {cc:?}");
    for (a, b) in gc.iter().zip(&cc) {
        assert_eq!((a.i, a.j), (b.i, b.j));
        // f32 positions of O(1) carry 1e-7 absolute: 1e-4 l separates the two rod ends
        // (a core length apart) and any wrong contact point by far.
        assert!(
            (a.point - b.point).length() < 1e-4 * L,
            "{:?}: {} vs {}",
            Partner::decode(a.j),
            a.point,
            b.point
        );
    }
}

/// Relative velocity of particle 0 with respect to particle 1.
pub fn relative_velocity(s: &State) -> DVec3 {
    s.velocities[0] - s.velocities[1]
}

/// Steps `engine` until the two particles have stopped touching (no recorded contact and
/// separating), at most `max_steps`; returns the state.
pub fn run_until_apart(engine: &mut dyn Engine, chunk: u64, max_steps: u64) -> State {
    let mut taken = 0;
    let mut touched = false;
    while taken < max_steps {
        engine.step(chunk, true).expect("no blow-up");
        taken += chunk;
        let c = engine.contacts();
        if !c.is_empty() {
            touched = true;
        } else if touched {
            return engine.state();
        }
    }
    panic!("the particles did not collide and separate within {max_steps} steps");
}
