//! The GPU engine on dense packings: agreement with the f64 CPU engine, bit-identical
//! repeats, springs carried across rebuilds, neighbour-list growth, specialised plans,
//! blow-up detection, state round trip.

mod common;

use chute_cpu::CpuEngine;
use chute_model::contact::registry::{SubModel, Tangential};
use chute_model::engine::{Engine, EngineError};
use chute_model::random::RandomGeometry;
use chute_model::scene::Scene;
use chute_model::state::State;
use chute_model::testing::{dense_packing, PAPER_LENGTH};
use common::gpu;

const L: f64 = PAPER_LENGTH;

/// Velocity factor on `dense_packing` (±0.05 sqrt(g l)) that makes its particles collide
/// many times within a few hundred steps: the loose lattice leaves gaps of 0.02 l between
/// spheres and far wider ones between thin rods.
fn agitation(zeta: f64) -> f64 {
    if zeta > 1.0 {
        60.0
    } else {
        18.0
    }
}

/// A dense packing with agitated particles.
fn agitated(n: usize, zeta: f64, friction: bool, seed: u64) -> Scene {
    let mut s = dense_packing(n, zeta, friction, seed);
    for v in &mut s.initial.velocities {
        *v *= agitation(zeta);
    }
    s.validate().unwrap()
}

/// `n` ζ = 3 rods packed closely (solid fraction ~0.4, against 0.07 for the loose lattice of
/// `dense_packing`): axes near x (tilts below 0.05 rad, so no initial overlap), lattice
/// spacing 1.05 l along x and 2.3 r across, velocities ±1 sqrt(g l), over the rough base
/// of `dense_packing`.
fn rod_packing(n: usize, seed: u64) -> Scene {
    let mut s = dense_packing(n, 3.0, true, seed);
    let r = s.physics.shapes[0].radius;
    let mut rng = chute_model::testing::SplitMix64::new(seed);
    let side = s.physics.box_size.x;
    let (ax, across) = (1.05 * L, 2.3 * r);
    let nx = (side / ax).floor() as usize;
    let nz = (side / across).floor() as usize;
    let y0 = 2.0 * L;
    for k in 0..n {
        let (layer, cell) = (k / (nx * nz), k % (nx * nz));
        s.initial.positions[k] = glam::DVec3::new(
            ((cell / nz) as f64 + 0.5) * ax,
            y0 + layer as f64 * across,
            ((cell % nz) as f64 + 0.5) * across,
        );
        let tilt = glam::DVec3::new(1.0, rng.range(-0.05, 0.05), rng.range(-0.05, 0.05));
        s.initial.orientations[k] =
            glam::DQuat::from_rotation_arc(glam::DVec3::X, tilt.normalize());
        s.initial.velocities[k] = rng.vector(L.sqrt());
    }
    s.validate().unwrap()
}

/// GPU vs CPU on an agitated dense packing over 10^3 steps (20 t_c, hundreds of
/// collisions), for each effect combination.
fn compare_with_cpu(zeta: f64, friction: bool) {
    let scene = if zeta > 1.0 {
        rod_packing(300, 11)
    } else {
        agitated(300, zeta, friction, 11)
    };
    let mut g = gpu(&scene);
    let mut c = CpuEngine::new(&scene).unwrap();
    let mut contacts = (0, 0);
    for _ in 0..10 {
        g.step(100, true).unwrap();
        c.step(100, true).unwrap();
        let (gc, cc) = (g.contacts(), c.contacts());
        contacts.0 += gc.len();
        contacts.1 += cc.len();
    }
    let (a, b) = (g.state(), c.state());
    let dx = max_position_difference(&scene, &a, &b) / L;
    let (ga, ca) = (g.kinetic_energy(), c.kinetic_energy());
    let label = format!("ζ = {zeta}, friction {friction}");
    println!("{label}: contacts {contacts:?}, max |Δx| = {dx:e} l, E {ga:?} vs {ca:?}");
    assert!(
        contacts.1 > 100,
        "{label}: too few contacts ({contacts:?}) to test anything"
    );
    // Same contacts within 2% (a contact may open or close a step apart).
    let diff = contacts.0.abs_diff(contacts.1) as f64;
    assert!(
        diff <= 0.02 * contacts.1 as f64,
        "{label}: contacts GPU {} CPU {}",
        contacts.0,
        contacts.1
    );
    // f32 round-off (1e-7) grows through the collisions to 1e-4 … 5e-4 l at 10^3 steps
    // (measured on llvmpipe: 1.1e-4 l for both sphere cases, 4.8e-4 l for the rods); a
    // wrong force, missed contact or integration error gives O(1e-2 l) and more.
    assert!(dx < 2e-3, "{label}: positions differ by {dx} l");
    let e = |x: (f64, f64)| x.0 + x.1;
    assert!(
        (e(ga) - e(ca)).abs() < 1e-3 * e(ca),
        "{label}: kinetic energy {ga:?} vs {ca:?}"
    );
}

#[test]
fn matches_cpu_frictionless_spheres() {
    compare_with_cpu(1.0, false);
}

#[test]
fn matches_cpu_frictional_spheres() {
    compare_with_cpu(1.0, true);
}

#[test]
fn matches_cpu_frictional_rods() {
    compare_with_cpu(3.0, true);
}

#[test]
fn repeated_runs_are_bit_identical() {
    let scene = rod_packing(300, 5);
    let run = || {
        let mut g = gpu(&scene);
        g.step(400, false).unwrap();
        g.state()
    };
    let (a, b) = (run(), run());
    assert!(
        !a.springs.is_empty(),
        "the run should have open frictional contacts"
    );
    assert_eq!(a, b, "two runs of the same scene differ");
}

#[test]
fn springs_survive_rebuilds() {
    // The same frictional packing with a skin of 1e-4 l (a rebuild every few steps) and of
    // 0.6 l (hardly any): springs carried across rebuilds make the runs bit-identical.
    let mut tight = agitated(300, 1.0, true, 9);
    tight.physics.skin = 1e-4 * L;
    let mut loose = tight.clone();
    loose.physics.skin = 0.6 * L;
    let mut a = gpu(&tight);
    let mut b = gpu(&loose);
    a.step(400, false).unwrap();
    b.step(400, false).unwrap();
    assert!(
        a.rebuild_count() > 20 * b.rebuild_count().max(1),
        "rebuilds: tight {} loose {}",
        a.rebuild_count(),
        b.rebuild_count()
    );
    let (sa, sb) = (a.state(), b.state());
    assert!(
        sa.springs.len() > 20,
        "too few open springs: {}",
        sa.springs.len()
    );
    assert_eq!(sa, sb);
}

#[test]
fn neighbour_overflow_grows_the_list() {
    let scene = rod_packing(300, 4);
    let mut small = chute_gpu::GpuEngine::with_capacity(&scene, 4).expect("GPU adapter");
    let mut normal = gpu(&scene);
    small.step(200, false).unwrap();
    normal.step(200, false).unwrap();
    assert!(
        small.neighbour_capacity() > 4,
        "capacity stayed {}",
        small.neighbour_capacity()
    );
    // The overflowing call was re-run from its start: nothing was dropped.
    assert_eq!(small.state(), normal.state());
}

#[test]
fn frictionless_plan_has_no_tangential_state() {
    let frictionless = gpu(&dense_packing(64, 1.0, false, 1).validate().unwrap());
    let p = frictionless.plan();
    assert!(!p.effects.friction && !p.effects.rotation && !p.effects.rods);
    assert!(!p.has_tangential_state(), "{:?}", p.buffers);
    assert!(!p
        .buffers
        .iter()
        .any(|b| b.name.contains("orientations") || b.name.contains("torques")));
    assert!(!p
        .stages
        .iter()
        .any(|s| s.contains("tangential") || s.contains("segment")));
    let rods = gpu(&dense_packing(64, 3.0, true, 1).validate().unwrap());
    let p = rods.plan();
    assert!(p.has_tangential_state() && p.effects.rods);
    assert!(p.stages.iter().any(|s| s.contains(Tangential::NAME)));
    assert!(p.total_bytes() > frictionless.plan().total_bytes());
}

#[test]
fn blow_up_is_reported() {
    let mut scene = agitated(100, 1.0, false, 2);
    scene.physics.dt *= 40.0;
    let mut g = gpu(&scene);
    match g.step(2000, false) {
        Err(EngineError::BlowUp { message, .. }) => {
            assert!(message.contains("time step"), "{message}")
        }
        other => panic!("expected a blow-up, got {other:?}"),
    }
}

#[test]
fn state_round_trip_continues_the_run() {
    // Export after 200 steps, import into a fresh engine, continue: the same as running
    // on, up to the forces at the hand-over (re-evaluated from the f32 state, springs
    // unstretched, as in the CPU engine), so close but not bitwise.
    let scene = agitated(300, 1.0, true, 6);
    let mut a = gpu(&scene);
    a.step(200, false).unwrap();
    let mid = a.state();
    let mut b = gpu(&scene);
    b.set_state(&mid);
    assert_eq!(b.state().springs.len(), mid.springs.len());
    a.step(50, false).unwrap();
    b.step(50, false).unwrap();
    let (sa, sb) = (a.state(), b.state());
    assert_eq!(sa.step, 250);
    assert_eq!(sb.step, 250);
    // One force evaluation differs by one spring stretch v_t Δt: δx ~ 1e-9 l, grown by
    // chaos over 50 steps to well below 1e-5 l.
    let dx = max_position_difference(&scene, &sa, &sb) / L;
    assert!(dx < 1e-5, "{dx}");
}

/// Largest position difference (minimum image on periodic axes) between two states.
pub fn max_position_difference(scene: &Scene, a: &State, b: &State) -> f64 {
    a.positions
        .iter()
        .zip(&b.positions)
        .map(|(x, y)| {
            chute_model::geometry::minimum_image(
                *x - *y,
                scene.physics.box_size,
                scene.physics.periodic,
            )
            .length()
        })
        .fold(0.0, f64::max)
}

/// Free flight under gravity of spread-out particles (no contacts) for 2000 steps, the
/// box origin at 0 or at `offset`: largest error against the exact parabola (velocity
/// Verlet integrates constant acceleration exactly), GPU and a host emulation of plain f32
/// accumulation `x ← x + Δt v`.
fn free_flight_errors(offset: f64) -> (f64, f64) {
    let mut scene = dense_packing(64, 1.0, false, 3);
    scene.base.clear();
    scene.physics.wall_y = None;
    scene.physics.periodic = [false; 3];
    let spread = 3.0 * L;
    let mut rng = chute_model::testing::SplitMix64::new(1);
    for (k, (x, v)) in scene
        .initial
        .positions
        .iter_mut()
        .zip(&mut scene.initial.velocities)
        .enumerate()
    {
        *x = glam::DVec3::new(
            offset + (k % 4) as f64 * spread + 0.3,
            offset + ((k / 4) % 4) as f64 * spread + 0.3,
            offset + (k / 16) as f64 * spread + 0.3,
        );
        *v = rng.vector(0.3);
    }
    scene.physics.box_size = glam::DVec3::splat(offset + 16.0 * spread);
    let scene = scene.validate().unwrap();
    let steps = 2000u64;
    let mut g = gpu(&scene);
    g.step(steps, false).unwrap();
    let got = g.state();
    let (dt, gv) = (scene.physics.dt, scene.physics.gravity);
    let t = steps as f64 * dt;
    let mut gpu_err = 0.0f64;
    let mut f32_err = 0.0f64;
    for k in 0..scene.len() {
        let (x0, v0) = (scene.initial.positions[k], scene.initial.velocities[k]);
        let exact = x0 + v0 * t + 0.5 * gv * t * t;
        gpu_err = gpu_err.max((got.positions[k] - exact).length());
        let (mut x, mut v) = (x0.as_vec3(), v0.as_vec3());
        let (h, g32) = (dt as f32, gv.as_vec3());
        for _ in 0..steps {
            v += 0.5 * h * g32;
            x += h * v;
            v += 0.5 * h * g32;
        }
        f32_err = f32_err.max((x.as_dvec3() - exact).length());
    }
    (gpu_err / L, f32_err / L)
}

#[test]
fn compensated_drift_tracks_f64() {
    for offset in [0.0, 64.0] {
        let (gpu_err, f32_err) = free_flight_errors(offset);
        println!("offset {offset}: GPU {gpu_err:e} l, plain f32 {f32_err:e} l");
        // Plain f32 loses up to half an ulp of x per step: 2000 × 6e-8 ≈ 1e-3 l near x ~ 1
        // (measured 8.8e-4 l) and 64× that at x ~ 64. The compensated drift is limited by
        // the f32 velocity, whose 4000 half kicks of 1.6e-5 each round by up to 1.5e-8
        // (half an ulp of 0.3): ≤ 6e-5 in v, ≤ 2e-6 = 1.7e-5 l in x at t = 0.07 (measured
        // 8.3e-6 l). 5e-5 l bounds it at both offsets.
        assert!(
            gpu_err < 5e-5,
            "offset {offset}: compensated drift error {gpu_err} l"
        );
        assert!(
            f32_err > 10.0 * gpu_err,
            "offset {offset}: {f32_err} vs {gpu_err}"
        );
    }
}

#[test]
fn contact_record_overflow_grows() {
    // Two record slots for hundreds of contacts: the recording call is re-run with a
    // larger buffer and returns every contact, as an engine with room from the start.
    let scene = agitated(300, 1.0, true, 8);
    let mut small = chute_gpu::GpuEngine::with_capacities(&scene, 32, 2).expect("GPU adapter");
    let mut normal = gpu(&scene);
    small.step(300, true).unwrap();
    normal.step(300, true).unwrap();
    let (a, b) = (small.contacts(), normal.contacts());
    assert!(a.len() > 20, "too few contacts: {}", a.len());
    assert_eq!(a, b);
    assert_eq!(small.state(), normal.state());
}

#[test]
fn splitting_a_run_into_calls_changes_nothing() {
    // The closing half kick is fused into the next step inside a call and stands alone at
    // its end, with the same two additions either way; recording contacts reads, never
    // changes, the step. So 300 steps in one call or in calls of 1, 99 and 200 agree bitwise.
    let scene = rod_packing(300, 12);
    let mut one = gpu(&scene);
    one.step(300, false).unwrap();
    let mut split = gpu(&scene);
    split.step(1, true).unwrap();
    split.step(99, false).unwrap();
    split.step(200, true).unwrap();
    assert!(!split.contacts().is_empty());
    assert_eq!(one.state(), split.state());
}

#[test]
fn many_cells_match_cpu() {
    // 10^4 spheres under a tall open box: ~7×10⁴ cells, so the cell scan runs ~290 blocks
    // (more than one per thread of the block-total pass) and the lists must still hold
    // every contact the CPU engine finds.
    let mut scene = dense_packing(10_000, 1.0, false, 21);
    scene.physics.box_size.y = 200.0 * L;
    for v in &mut scene.initial.velocities {
        *v *= agitation(1.0);
    }
    let scene = scene.validate().unwrap();
    let mut g = gpu(&scene);
    let mut c = CpuEngine::new(&scene).unwrap();
    let mut contacts = (0, 0);
    for _ in 0..4 {
        g.step(60, true).unwrap();
        c.step(60, true).unwrap();
        contacts.0 += g.contacts().len();
        contacts.1 += c.contacts().len();
    }
    assert!(contacts.1 > 1000, "{contacts:?}");
    // Same bound as the 300-particle comparison (one contact may open a step apart).
    let diff = contacts.0.abs_diff(contacts.1) as f64;
    assert!(diff <= 0.02 * contacts.1 as f64, "contacts {contacts:?}");
    let dx = max_position_difference(&scene, &g.state(), &c.state()) / L;
    assert!(dx < 2e-3, "{dx}");
    assert!(g
        .plan()
        .buffers
        .iter()
        .any(|b| b.name == "cell_block_sums" && b.bytes > 4 * 256));
}
