//! Degenerate geometry, deep overlaps, mixed sizes, a single particle; thin rods' caps, in
//! piles and chutes; μ = 0 and 10; e_n = 1 over 10⁶ steps and e_n = 0.05; impacts at
//! 100 sqrt(g l); a pile compressed to φ = 0.64; nearly parallel rods sliding.

mod common;

use chute_formats::Partner;
use chute_model::geometry::{minimum_image, segment_contact};
use chute_model::random::RandomGeometry;
use chute_model::scene::axis_of;
use chute_model::state::State;
use chute_model::testing::{
    cap_contacts, chute_gravity, dense_packing, end_point_distance, overlapping_pairs, SplitMix64,
};

use chute_model::engine::{ContactRecord, Engine, EngineError};
use chute_model::scene::{Scene, Shape};
use chute_model::testing::{
    free_scene, paper_law, paper_shape, two_particles, Placement, PAPER_LENGTH,
};
use common::*;
use glam::DVec3;

/// Contacts of a static configuration: one step of Δt = 1e-6 t_c, so that nothing moves
/// or turns beyond relative round-off (1e-12 (ω Δt)²), with the guard raised so that deep
/// overlaps can be inspected.
fn first_contacts(mut scene: Scene) -> (Vec<ContactRecord>, f64) {
    scene.physics.overlap_stop = 10.0;
    scene.physics.dt = 1e-6 * scene.physics.contact_time();
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    let c = e.contacts();
    for r in &c {
        assert!(r.force.is_finite() && r.point.is_finite(), "{r:?}");
    }
    let s = e.state();
    assert!(s
        .positions
        .iter()
        .chain(&s.velocities)
        .chain(&s.angular_velocities)
        .all(|v| v.is_finite()));
    (c, e.take_max_overlap())
}

/// Two ζ = 3 rods, elastic and frictionless, so that a static contact force is k_n δ n
/// exactly (no dashpot or spring acting on the velocities of the first half step).
fn rods(a: Placement, b: Placement) -> Scene {
    two_particles(3.0, 3.0, 1.0, 0.0, a, b)
}

#[test]
fn exactly_parallel_and_antiparallel_rods() {
    let shape = paper_shape(3.0);
    let r = shape.radius;
    let h = 0.5 * shape.core_length;
    for axis_b in [DVec3::Z, -DVec3::Z] {
        // Side by side, j shifted along the axis by h/2: overlap interval [−h/2, h] in
        // i's frame, midpoint z = h/4 from i's centre.
        let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
        let b = Placement::at(DVec3::new(1.0 + 1.9 * r, 1.0, 1.0 + 0.5 * h), axis_b);
        let (c, overlap) = first_contacts(rods(a, b));
        assert_eq!(c.len(), 1);
        let f = c[0].force;
        // The normal is x exactly: no y or z component beyond round-off of the force.
        assert!(
            f.x < 0.0 && f.y.abs() < 1e-9 * f.length() && f.z.abs() < 1e-9 * f.length(),
            "{f}"
        );
        assert!(
            (c[0].point.z - (1.0 + 0.25 * h)).abs() < 1e-12,
            "point {}",
            c[0].point
        );
        assert!((overlap - 0.1).abs() < 1e-9, "overlap {overlap}");
    }
}

#[test]
fn crossing_axes_with_zero_distance() {
    for (offset, expected) in [
        (DVec3::new(0.0, 0.0, 1e-13), DVec3::Z),
        (DVec3::new(0.0, 0.0, -1e-13), -DVec3::Z),
        (DVec3::ZERO, DVec3::Z),
    ] {
        // Cores cross through each other: |d| = 0, n = ±normalize(u_i × u_j) = ±z.
        let a = Placement::at(DVec3::splat(1.0) + offset, DVec3::X);
        let b = Placement::at(DVec3::splat(1.0), DVec3::Y);
        let (c, overlap) = first_contacts(rods(a, b));
        assert_eq!(c.len(), 1);
        let n = c[0].force.normalize();
        assert!((n - expected).length() < 1e-9, "offset {offset}: n {n}");
        // δ = 2r: overlap ratio 2, finite forces, reported.
        assert!((overlap - 2.0).abs() < 1e-9, "{overlap}");
    }
}

#[test]
fn collinear_rods_end_to_end_and_overlapping() {
    let shape = paper_shape(3.0);
    let (r, l) = (shape.radius, shape.length());
    // Tip to tip with overlap 0.05 r: force along the common axis, k_n δ.
    let a = Placement::at(DVec3::splat(1.0), DVec3::X);
    let b = Placement::at(DVec3::new(1.0 + l - 0.05 * r, 1.0, 1.0), DVec3::X);
    let scene = rods(a, b);
    let k_n = scene.physics.contact.k_n;
    let (c, _) = first_contacts(scene);
    assert_eq!(c.len(), 1);
    let f = c[0].force;
    assert!(
        f.y.abs() < 1e-12 * f.length() && f.z.abs() < 1e-12 * f.length(),
        "{f}"
    );
    assert!((-f.x - k_n * 0.05 * r).abs() < 1e-9 * k_n * 0.05 * r, "{f}");
    // Cores overlapping on one line (d = 0 and parallel): n falls back to x_i − x_j.
    let b = Placement::at(
        DVec3::new(1.0 + 0.5 * shape.core_length, 1.0, 1.0),
        DVec3::X,
    );
    let (c, overlap) = first_contacts(rods(a, b));
    assert_eq!(c.len(), 1);
    assert!(c[0].force.x < 0.0 && c[0].force.normalize().x < -1.0 + 1e-12);
    assert!((overlap - 2.0).abs() < 1e-9);
}

#[test]
fn sphere_limits_zeta_one_and_one_plus_1e_6() {
    // ζ = 1 exactly is a sphere (L_c = 0, no division by it); ζ = 1 + 1e-6 a rod with a
    // core of 2e-6 r: the same head-on restitution as spheres to O(L_c/r).
    let restitution = |zeta: f64| {
        let s = paper_shape(zeta);
        let a = Placement::at(DVec3::splat(1.0), DVec3::new(0.3, 1.0, 0.2))
            .moving(DVec3::new(0.1, 0.0, 0.0));
        let b = Placement::at(DVec3::new(1.0 + 2.01 * s.radius, 1.0, 1.0), DVec3::Z)
            .moving(DVec3::new(-0.1, 0.0, 0.0));
        let scene = two_particles(zeta, zeta, 0.88, 0.5, a, b);
        assert_eq!(scene.physics.shapes[0].is_sphere(), zeta == 1.0);
        let mut e = engine(&scene);
        assert!(collide(&mut e, 10_000) > 0);
        let st = e.state();
        assert!(st.angular_velocities.iter().all(|w| w.is_finite()));
        (st.velocities[1] - st.velocities[0]).x / 0.2
    };
    let (sphere, near) = (restitution(1.0), restitution(1.0 + 1e-6));
    assert!((sphere - 0.88).abs() < 0.01 * 0.88, "{sphere}");
    assert!((near - sphere).abs() < 1e-5, "{near} vs {sphere}");
}

#[test]
fn deep_overlaps_are_finite_and_reported() {
    for zeta in [1.0, 3.0] {
        let s = paper_shape(zeta);
        for depth in [0.1, 0.5] {
            let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
            let b = Placement::at(
                DVec3::new(1.0 + (2.0 - depth) * s.radius, 1.0, 1.0),
                DVec3::Z,
            );
            let (c, overlap) = first_contacts(two_particles(zeta, zeta, 0.88, 0.5, a, b));
            assert_eq!(c.len(), 1);
            assert!(
                (overlap - depth).abs() < 1e-9 * depth,
                "ζ {zeta}: {overlap} vs {depth}"
            );
        }
    }
    // Beyond the guard the engine stops with a blow-up naming the remedy.
    let s = paper_shape(1.0);
    let a = Placement::at(DVec3::splat(1.0), DVec3::Z);
    let b = Placement::at(DVec3::new(1.0 + 1.0 * s.radius, 1.0, 1.0), DVec3::Z);
    let scene = two_particles(1.0, 1.0, 0.88, 0.5, a, b)
        .validate()
        .expect("valid");
    match chute_cpu::CpuEngine::new(&scene) {
        Err(EngineError::BlowUp { message, .. }) => {
            assert!(message.contains("time step"), "{message}")
        }
        other => panic!("expected a blow-up, got {:?}", other.err()),
    }
}

#[test]
fn rods_of_very_different_lengths() {
    // A long rod (l = 4/8, ζ = 8) and short spheres and rods (l = 1/8) around it.
    let long = Shape::from_aspect_ratio(4.0 * PAPER_LENGTH, 8.0, 2500.0);
    let shapes = vec![long.clone(), paper_shape(1.0), paper_shape(3.0)];
    let mut particles = vec![(0u16, Placement::at(DVec3::splat(1.0), DVec3::X))];
    for k in 0..6 {
        let x = 1.0 - 0.2 + 0.08 * k as f64;
        let y = 1.0 + long.radius + 0.98 * shapes[1 + k % 2].radius;
        particles.push((
            (1 + k % 2) as u16,
            Placement::at(DVec3::new(x, y, 1.0), DVec3::Z),
        ));
    }
    let scene = free_scene(
        shapes,
        &particles,
        paper_law(paper_shape(3.0).mass(), 0.88, 0.5),
        2.0,
    );
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    // Every short particle touches the long one, wherever along it (the cell size follows
    // the longest particle).
    let touching: std::collections::BTreeSet<u32> = e
        .contacts()
        .iter()
        .filter(|c| c.i == 0)
        .map(|c| c.j)
        .collect();
    assert_eq!(touching.len(), 6, "{:?}", e.contacts());
    e.step(2000, false).expect("runs");
}

#[test]
fn single_particle_falls_exactly() {
    // One sphere, no contacts: velocity Verlet is exact for constant gravity.
    let p = Placement::at(DVec3::new(1.0, 1.0, 1.0), DVec3::X).moving(DVec3::new(0.1, 0.2, 0.0));
    let shape = paper_shape(1.0);
    let mut scene = free_scene(
        vec![shape.clone()],
        &[(0, p)],
        paper_law(shape.mass(), 0.88, 0.5),
        2.0,
    );
    scene.physics.gravity = DVec3::new(0.3, -1.0, 0.0);
    let mut e = engine(&scene);
    e.step(1000, true).expect("step");
    let t = 1000.0 * scene.physics.dt;
    let expected = p.position + p.velocity * t + 0.5 * scene.physics.gravity * t * t;
    let s = e.state();
    assert!(
        (s.positions[0] - expected).length() < 1e-12,
        "{} vs {expected}",
        s.positions[0]
    );
    assert!(e.contacts().is_empty());
    assert!((s.time - t).abs() < 1e-15 && s.step == 1000);
}

// ---------------------------------------------------------------------------------------
// Issue 26, item 4: hard cases that must stay numerically stable (docs/accuracy-cost.md,
// "Hard cases", lists each with its measured margin).
// ---------------------------------------------------------------------------------------

/// The largest overlap δ / min(r_i, r_j) of any particle pair or particle–base-sphere pair
/// of `state`, by testing all pairs with the f64 reference geometry: the ratio the engine
/// reports, recomputed independently of its neighbour list.
fn largest_overlap(scene: &Scene, state: &State) -> f64 {
    let mut worst = 0.0f64;
    let image = |d: DVec3| minimum_image(d, scene.physics.box_size, scene.physics.periodic);
    for (i, j, g) in overlapping_pairs(scene, state) {
        worst = worst.max(g.overlap / scene.shape_of(i).radius.min(scene.shape_of(j).radius));
    }
    for i in 0..scene.len() {
        let a = scene.shape_of(i);
        let u_i = axis_of(state.orientations[i]);
        for base in &scene.base {
            let d0 = image(state.positions[i] - base.centre);
            if let Some(g) = segment_contact(
                d0,
                u_i,
                0.5 * a.core_length,
                a.radius,
                DVec3::X,
                0.0,
                base.radius,
            ) {
                worst = worst.max(g.overlap / a.radius.min(base.radius));
            }
        }
    }
    worst
}

/// Panics, naming `what` and the step, unless every value of `state` is finite.
fn assert_finite(state: &State, what: &str) {
    assert!(
        state
            .positions
            .iter()
            .chain(&state.velocities)
            .chain(&state.angular_velocities)
            .all(|v| v.is_finite())
            && state.orientations.iter().all(|q| q.is_finite())
            && state.springs.iter().all(|s| s.xi.is_finite()),
        "{what}: non-finite state at step {}",
        state.step
    );
}

/// Force on particle 0 from particle 1 in a record list of one pair.
fn force_on_first(c: &[ContactRecord]) -> DVec3 {
    assert_eq!(c.len(), 1, "{c:?}");
    if c[0].i == 0 {
        c[0].force
    } else {
        -c[0].force
    }
}

#[test]
fn caps_of_zeta_10_and_20_rods_match_closed_form_cap_contacts() {
    // The hemispherical caps of thin rods: a cap–cap contact (both closest core points at
    // tips) and a cap–side contact (j's tip on i's cylinder). Closed form: with n̂ the unit
    // vector from i's core point to j's, at core distance D = 2r − δ, the force on i is
    // −k_n δ n̂ and the contact point is i's core point + (r − δ/2) n̂ (the middle of the
    // overlap). Static, elastic, frictionless (`first_contacts`): the only error is
    // round-off of positions ~1 against δ = 0.02 r ≥ 6e-5, i.e. ~1e-12 relative: bound
    // 1e-9 on the force and overlap, 1e-12 absolute on the point (as the cases above).
    for zeta in [10.0, 20.0] {
        let h = 0.5 * paper_shape(zeta).core_length;
        for case in cap_contacts(zeta, 0.02) {
            let name = case.name;
            let (c, overlap) = first_contacts(case.scene);
            let f = force_on_first(&c);
            assert!(
                (f - case.force).length() < 1e-9 * case.force.length(),
                "ζ {zeta} {name}: F {f} vs {}",
                case.force
            );
            assert!(
                (overlap - 0.02).abs() < 1e-9 * 0.02,
                "ζ {zeta} {name}: δ/r {overlap}"
            );
            assert!(
                (c[0].point - case.point).length() < 1e-12,
                "ζ {zeta} {name}: point {} vs {}",
                c[0].point,
                case.point
            );
            // The point lies on 1's cap (beyond its core end), and on 0's cap or cylinder.
            let along_1 = (c[0].point - case.centres[1]).dot(case.axes[1]);
            let along_0 = (c[0].point - case.centres[0]).dot(case.axes[0]);
            assert!(along_1 < -h, "ζ {zeta} {name}: not on 1's cap");
            assert_eq!(along_0 > h, name == "cap–cap", "ζ {zeta} {name}: {along_0}");
        }
    }
}

/// Runs `scene` for `steps` steps in calls of `every`, checking after each call that the
/// state is finite and that no pair overlaps beyond what the engine reported; returns
/// (largest overlap δ/r the engine reported, largest found by testing all pairs, contacts
/// at the end, fastest material point |v| + |ω| (h + r) seen).
fn run_checking_overlaps(
    scene: &Scene,
    steps: u64,
    every: u64,
    what: &str,
) -> (f64, f64, usize, f64) {
    let mut e = engine(scene);
    let (mut reported, mut found, mut fastest) = (e.take_max_overlap(), 0.0f64, 0.0f64);
    for _ in 0..steps / every {
        e.step(every, false)
            .unwrap_or_else(|err| panic!("{what}: {err}"));
        let state = e.state();
        assert_finite(&state, what);
        reported = reported.max(e.take_max_overlap());
        found = found.max(largest_overlap(scene, &state));
        // The engine's report covers every step of the call, the sample only its end.
        assert!(
            found <= reported * (1.0 + 1e-12),
            "{what}: an overlap δ/r = {found} beyond the reported {reported} at step {}",
            state.step
        );
        for i in 0..scene.len() {
            let s = scene.shape_of(i);
            let reach = 0.5 * s.core_length + s.radius;
            fastest = fastest
                .max(state.velocities[i].length() + state.angular_velocities[i].length() * reach);
        }
    }
    e.step(1, true).expect("last step");
    (reported, found, e.contacts().len(), fastest)
}

#[test]
fn zeta_10_and_20_rods_in_a_pile_and_a_chute_stay_finite_and_never_pass_through() {
    // 48 thin rods dropped from a loose lattice onto the rough base (they slip between the
    // base spheres to the wall too): straight down (a pile) and on a 30° chute (μ = 0.5,
    // steeper than the 24° of the packings, so it shears), 10⁵ steps (3.5 time units: the
    // top layer falls 0.3, lands and settles). A rod passing through another would cross
    // δ = 2r. Asserted: finite states; no core closer to another core or base sphere than
    // r_i + r_j − δ, with δ/r the largest overlap the engine reports (an all-pairs check
    // every 50 steps); and that overlap within the closed form of the fastest impact: a
    // linear spring stopped from a relative speed v reaches δ ≤ v sqrt(m_r/k_n), with
    // v ≤ 2 v_max (m_r = m/2, pairs) or v_max (m_r = m, the base) so δ ≤ √2 v_max
    // sqrt(m/k_n), v_max the fastest material point sampled (|v| + |ω|(h + r)) plus what
    // gravity adds between samples (50 Δt g). A tip impact has a smaller effective mass
    // and the dashpot only lowers the peak. The engine's guard (overlap_stop = 0.9) is
    // never reached. Measured: docs/accuracy-cost.md, "Hard cases".
    for zeta in [10.0, 20.0] {
        for (name, tilt) in [("pile", 0.0), ("chute", 30.0)] {
            let mut scene = dense_packing(48, zeta, true, 3);
            scene.physics.gravity = chute_gravity(tilt);
            let what = format!("ζ {zeta} {name}");
            let (reported, found, contacts, fastest) =
                run_checking_overlaps(&scene, 100_000, 50, &what);
            let shape = &scene.physics.shapes[0];
            let v_max = fastest + 50.0 * scene.physics.dt;
            let bound = 2f64.sqrt() * v_max * (shape.mass() / scene.physics.contact.k_n).sqrt()
                / shape.radius;
            println!(
                "{what}: reported δ/r {reported:.3e}, sampled {found:.3e}, impact bound \
                 {bound:.3e}, {contacts} contacts at the end"
            );
            assert!(reported <= bound, "{what}: δ/r {reported} above {bound}");
            assert!(reported < scene.physics.overlap_stop);
            // The rods must have landed on the base and on each other for this to test
            // anything: at least one contact per two rods (more in the pile).
            assert!(contacts >= 24 && found > 0.0, "{what}: {contacts} contacts");
        }
    }
}

#[test]
fn frictionless_contacts_carry_no_tangential_force() {
    // μ = 0 (dense_packing without friction): every contact force of a settling ζ = 3 rod
    // pile lies along the reference geometry's normal, to the round-off of one product
    // (F = f n: 1e-15 relative; bound 1e-12), and no tangential spring is ever kept.
    let scene = dense_packing(48, 3.0, false, 4);
    assert_eq!(scene.physics.contact.mu, 0.0);
    let mut e = engine(&scene);
    let mut checked = 0;
    for _ in 0..600 {
        e.step(100, true).expect("steps");
        let state = e.state();
        assert_finite(&state, "μ = 0 pile");
        assert!(state.springs.is_empty(), "{} springs", state.springs.len());
        for c in e.contacts() {
            let i = c.i as usize;
            let (a, u_i) = (scene.shape_of(i), axis_of(state.orientations[i]));
            let (x_j, u_j, h_j, r_j) = match Partner::decode(c.j) {
                Partner::Particle(j) => {
                    let b = scene.shape_of(j as usize);
                    (
                        state.positions[j as usize],
                        axis_of(state.orientations[j as usize]),
                        0.5 * b.core_length,
                        b.radius,
                    )
                }
                Partner::Base(k) => {
                    let b = &scene.base[k as usize];
                    (b.centre, DVec3::X, 0.0, b.radius)
                }
                Partner::Wall(_) => {
                    // The wall's normal is y exactly.
                    assert!(c.force.x == 0.0 && c.force.z == 0.0, "{c:?}");
                    continue;
                }
            };
            let d0 = minimum_image(
                state.positions[i] - x_j,
                scene.physics.box_size,
                scene.physics.periodic,
            );
            let g = segment_contact(d0, u_i, 0.5 * a.core_length, a.radius, u_j, h_j, r_j)
                .expect("a recorded contact overlaps");
            let tangential = c.force - c.force.dot(g.normal) * g.normal;
            assert!(
                tangential.length() <= 1e-12 * c.force.length(),
                "step {}: F_t {tangential} of F {}",
                state.step,
                c.force
            );
            checked += 1;
        }
    }
    assert!(checked > 500, "too few contacts to be a test: {checked}");
}

/// A ζ = 3 rod lying on the wall along a slope of θ, at its static normal overlap
/// δ = m g cos θ / (2 k_n) per end, at rest: the normal force starts at its final value,
/// and the tangential springs load from zero to m g sin θ.
fn rod_on_slope(theta_deg: f64, mu: f64) -> Scene {
    let shape = paper_shape(3.0);
    let law = paper_law(shape.mass(), 0.88, mu);
    let delta = shape.mass() * theta_deg.to_radians().cos() / (2.0 * law.k_n);
    let rod = Placement::at(DVec3::new(1.0, shape.radius - delta, 1.0), DVec3::X);
    let mut scene = free_scene(vec![shape], &[(0, rod)], law, 2.0);
    scene.physics.gravity = chute_gravity(theta_deg);
    scene.physics.wall_y = Some(0.0);
    scene
}

#[test]
fn friction_mu_10_never_reaches_the_coulomb_cap_on_a_30_degree_slope() {
    // The friction at the wall acts r below the centre, so its torque shifts the normal
    // load to the front end: N_back = (m g/2)(cos θ − sin θ r/h), and the back end needs
    // F_t/N = tan θ / (1 − tan θ r/h) (r/h = 1/2 for ζ = 3), and twice the load while the
    // springs overshoot: 2.7 at 30°, but at 45° and 60° the back end lifts (0 and < 0) and
    // the cap binds there even at μ = 10 (seen). At 30° and μ = 10 the rod sticks with the
    // cap well above the load, so the run
    // is bit for bit the run at μ = 10⁶ (a cap that bound even once would change it); at
    // μ = 0.5 the same rod slides (the test can tell). The springs stay finite and bounded:
    // each end carries half the slope load, ξ_eq = m g sin θ / (2 k_t); a linear spring
    // loaded from zero overshoots its static value at most twice (undamped step response),
    // so |ξ| ≤ 2 ξ_eq at every step; at rest k_t Σξ balances m g sin θ to 1e-6 (as in
    // `resting_rod_sticks_below_friction_angle`).
    let theta = 30.0f64;
    let run = |mu: f64| {
        let scene = rod_on_slope(theta, mu);
        let mut e = engine(&scene);
        let mut largest = 0.0f64;
        for k in 0..20_000 {
            e.step(if k < 2000 { 1 } else { 10 }, false).expect("steps");
            let s = e.state();
            assert_finite(&s, "μ = 10 slope");
            largest = largest.max(
                s.springs
                    .iter()
                    .map(|sp| sp.xi.length())
                    .fold(0.0, f64::max),
            );
        }
        (e.state(), largest, scene)
    };
    let (stuck, largest, scene) = run(10.0);
    let (unbounded, _, _) = run(1e6);
    assert_eq!(stuck, unbounded, "the cap bound at μ = 10");
    let (sliding, _, _) = run(0.5);
    assert!(
        sliding.velocities[0].x > 0.1,
        "at μ = 0.5 the rod must slide: {}",
        sliding.velocities[0]
    );
    let xi_eq =
        paper_shape(3.0).mass() * theta.to_radians().sin() / (2.0 * scene.physics.contact.k_t);
    println!("μ = 10: largest |ξ| = {:.4} ξ_eq", largest / xi_eq);
    assert!(largest <= 2.0 * xi_eq, "|ξ| {largest:e} vs ξ_eq {xi_eq:e}");
    assert_eq!(stuck.springs.len(), 2);
    let total: f64 = stuck.springs.iter().map(|sp| sp.xi.x).sum();
    assert!(
        (total - 2.0 * xi_eq).abs() < 1e-6 * xi_eq,
        "Σξ {total:e} vs {:e}",
        2.0 * xi_eq
    );
    assert!(
        stuck.velocities[0].length() < 1e-9,
        "{}",
        stuck.velocities[0]
    );
}

/// Total energy of an elastic frictionless scene without gravity: kinetic energy plus
/// k_n δ²/2 = |F|²/(2 k_n) per recorded contact (F = k_n δ n exactly at e_n = 1, μ = 0).
fn elastic_energy(e: &mut chute_cpu::CpuEngine, k_n: f64) -> f64 {
    kinetic(e)
        + e.contacts()
            .iter()
            .map(|c| c.force.length_squared() / (2.0 * k_n))
            .sum::<f64>()
}

#[test]
fn elastic_spheres_conserve_energy_over_a_million_steps() {
    // Six spheres (e_n = 1, μ = 0) in a periodic box of side 4 l, no gravity, random
    // velocities (±0.6 per component): 10⁶ steps (2×10⁴ t_c) of repeated binary
    // collisions (221 counted). Velocity Verlet is symplectic: between collisions the
    // energy is exact, and each collision changes it by O((π Δt/t_c)²) = 4e-3 of the
    // pair's energy at most, with a sign set by the phase of the step at which the
    // contact starts, so the errors do not add up. Bound: the project's energy-drift
    // tolerance for 1000 t_c (docs/accuracy-cost.md: 1e-3) over the whole 2×10⁴ t_c,
    // which an error growing linearly in time (a non-symplectic scheme) would exceed
    // twentyfold. Measured: 2.9e-4 (largest excursion inside a contact 9.2e-4).
    let shape = paper_shape(1.0);
    let mut rng = SplitMix64::new(11);
    let side = 4.0 * PAPER_LENGTH;
    let particles: Vec<(u16, Placement)> = (0..6)
        .map(|k| {
            // A 3 × 2 × 1 lattice, every other sphere shifted in z: 1.3 r apart at least.
            let p = DVec3::new(
                (k % 3) as f64 + 0.5,
                (k / 3) as f64 + 0.5,
                0.5 + 0.3 * (k % 2) as f64,
            ) * DVec3::new(side / 3.0, side / 2.0, side);
            (0, Placement::at(p, DVec3::X).moving(rng.vector(0.6)))
        })
        .collect();
    let mut scene = free_scene(
        vec![shape.clone()],
        &particles,
        paper_law(shape.mass(), 1.0, 0.0),
        side,
    );
    scene.physics.periodic = [true; 3];
    let k_n = scene.physics.contact.k_n;
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    assert!(
        e.contacts().is_empty(),
        "the start must be free of overlaps"
    );
    let e0 = elastic_energy(&mut e, k_n);
    let (mut collisions, mut touching) = (0u64, std::collections::BTreeSet::new());
    let mut worst = 0.0f64;
    for _ in 0..100_000 {
        e.step(10, true).expect("steps");
        let now: std::collections::BTreeSet<(u32, u32)> =
            e.contacts().iter().map(|c| (c.i, c.j)).collect();
        collisions += now.difference(&touching).count() as u64;
        touching = now;
        worst = worst.max((elastic_energy(&mut e, k_n) / e0 - 1.0).abs());
    }
    let drift = elastic_energy(&mut e, k_n) / e0 - 1.0;
    println!("{collisions} collisions, drift {drift:e}, largest excursion {worst:e}");
    assert_eq!(e.state().step, 1_000_001);
    assert!(
        collisions > 100,
        "too few collisions to be a test: {collisions}"
    );
    assert!(
        drift.abs() < 1e-3,
        "drift {drift:e} after {collisions} collisions"
    );
}

/// A head-on collision along x of two equal particles of aspect ratio ζ (rods side by side,
/// axes along z), relative speed `v_rel`, surfaces 0.01 r apart, at Δt = t_c / `divisor`.
fn head_on_pair(zeta: f64, e_n: f64, v_rel: f64, divisor: f64) -> Scene {
    let s = paper_shape(zeta);
    let gap = 0.005 * s.radius;
    let v = DVec3::new(0.5 * v_rel, 0.0, 0.0);
    let a = Placement::at(DVec3::new(1.0 - s.radius - gap, 1.0, 1.0), DVec3::Z).moving(v);
    let b = Placement::at(DVec3::new(1.0 + s.radius + gap, 1.0, 1.0), DVec3::Z).moving(-v);
    let mut scene = two_particles(zeta, zeta, e_n, 0.0, a, b);
    scene.physics.dt = scene.physics.contact_time() / divisor;
    scene
}

/// Restitution −v_rel,x(after) / v_rel,x(before) of a head-on pair, after the contact has
/// ended and 10 t_c more have passed without a new one (no sticking).
fn rebound(scene: &Scene, v_rel: f64) -> f64 {
    let mut e = engine(scene);
    let divisor = scene.physics.contact_time() / scene.physics.dt;
    assert!(collide(&mut e, (20.0 * divisor) as u64) > 0, "no contact");
    let after = e.state();
    assert_finite(&after, "rebound");
    e.step((10.0 * divisor) as u64, true).expect("apart");
    assert!(e.contacts().is_empty(), "the pair stuck together");
    let apart = e.state();
    // Moving apart: the gap grows at the rebound speed.
    let gap = |s: &State| (s.positions[1] - s.positions[0]).x;
    assert!(gap(&apart) > gap(&after));
    (after.velocities[1] - after.velocities[0]).x / v_rel
}

#[test]
fn strongly_damped_impacts_rebound_at_e_n_0_05() {
    // e_n = 0.05: γ_n Δt = −2 ln(e_n) Δt/t_c = 0.12 at t_c/50. The dashpot force jumps
    // from 0 to γ_n m_r v at the onset and is met at a random phase of the step, and the
    // exit step may miss up to one step of it: |e − e_n| ≤ γ_n Δt (1 + e_n) to first order
    // (10% margin for the second-order terms). At t_c/50 that allows 0.14, more than e_n
    // itself, so the default Δt can only be required to rebound (no sticking, e > 0) within
    // that bound; at t_c/2000 the bound is 3.4e-3, 7% of e_n. Spheres, ζ = 3 and ζ = 10
    // rods side by side.
    // The error must also vanish to first order: Δt 40 times smaller, the error at least 20
    // times smaller (first order gives 40, a non-converging scheme 1).
    for zeta in [1.0, 3.0, 10.0] {
        let mut errors = Vec::new();
        for divisor in [50.0, 2000.0] {
            let scene = head_on_pair(zeta, 0.05, 0.2, divisor);
            let e = rebound(&scene, 0.2);
            errors.push((e - 0.05).abs());
            let bound = 1.1 * -2.0 * 0.05f64.ln() / divisor * 1.05;
            println!("ζ {zeta}, t_c/{divisor}: e = {e:.5}, bound ±{bound:.4}");
            assert!(e > 0.0, "ζ {zeta} t_c/{divisor}: e = {e}");
            assert!(
                (e - 0.05).abs() < bound,
                "ζ {zeta} t_c/{divisor}: e = {e}, bound {bound}"
            );
        }
        assert!(errors[1] < errors[0] / 20.0, "ζ {zeta}: errors {errors:?}");
    }
}

#[test]
fn head_on_impacts_at_100_times_the_flow_speed_report_or_stop_at_the_overlap_guard() {
    // Impact speed 100 sqrt(g l) = 35: the linear spring's peak overlap is
    // δ* = (v/ω_d) e^(−β t*) sin(ω_d t*), tan(ω_d t*) = ω_d/β (β = γ_n/2,
    // ω_d = π/t_c), scale-free in v: δ*/r = 0.30 for spheres (r = l/2).
    let v_rel = 100.0 * PAPER_LENGTH.sqrt();
    let peak = |scene: &Scene| {
        let law = &scene.physics.contact;
        let t_c = scene.physics.contact_time();
        let (beta, omega) = (0.5 * law.gamma_n, std::f64::consts::PI / t_c);
        let t = (omega / beta).atan() / omega;
        v_rel / omega * (-beta * t).exp() * (omega * t).sin() / scene.physics.shapes[0].radius
    };
    // Spheres: above overlap_warn (the run loop warns), below overlap_stop: the engine
    // reports the peak, sampled at the steps, to (ω_d Δt)²/8 = 5e-4 of it, plus the
    // Verlet frequency error (ω Δt)²/24 = 2e-4, plus the dashpot force's jump at the onset
    // met at a random phase of the step, up to γ_n Δt/2 = 2.6e-3 of the impact: bound 4e-3
    // (measured 1.3e-3). The law is linear, so the
    // restitution is e_n as at any speed (bound 1.1 γ_n Δt, `collisions.rs`).
    let scene = head_on_pair(1.0, 0.88, v_rel, 50.0);
    let mut e = engine(&scene);
    assert!(collide(&mut e, 1000) > 0);
    let reported = e.take_max_overlap();
    let expected = peak(&scene);
    println!("spheres at {v_rel:.1}: δ/r {reported:.4}, closed form {expected:.4}");
    assert!(
        reported > scene.physics.overlap_warn && reported < scene.physics.overlap_stop,
        "δ/r {reported}"
    );
    assert!(
        (reported / expected - 1.0).abs() < 4e-3,
        "{reported} vs {expected}"
    );
    let st = e.state();
    assert_finite(&st, "fast spheres");
    let restitution = (st.velocities[1] - st.velocities[0]).x / v_rel;
    let gamma_dt = -2.0 * 0.88f64.ln() / 50.0;
    assert!(
        (restitution - 0.88).abs() < 1.1 * gamma_dt,
        "e = {restitution}"
    );

    // Thinner rods: δ*/r grows as ζ (the same δ*, r = l/(2ζ)): 1.19 at ζ = 4, 2.97 at
    // ζ = 10, where the cores would pass through each other (δ > 2r). The engine must stop
    // at overlap_stop = 0.9 with a blow-up naming the step (the one where δ crossed 0.9 r),
    // the particle and the remedy; up to that step the state is finite.
    for zeta in [4.0, 10.0] {
        let scene = head_on_pair(zeta, 0.88, v_rel, 50.0);
        let expected = peak(&scene);
        assert!(expected > scene.physics.overlap_stop, "{expected}");
        let mut e = engine(&scene);
        let mut last = e.state();
        let error = loop {
            match e.step(1, false) {
                Ok(()) => last = e.state(),
                Err(err) => break err,
            }
            assert!(last.step < 1000, "no blow-up: δ/r {}", e.take_max_overlap());
        };
        assert_finite(&last, "fast rods before the guard");
        match error {
            EngineError::BlowUp {
                step,
                particle,
                message,
            } => {
                println!("ζ {zeta} at {v_rel:.1}: {message} (step {step}, particle {particle})");
                assert_eq!(step, last.step + 1, "{message}");
                assert!(particle <= 1);
                // δ reaches 0.9 r within the first half of the contact (25 steps).
                assert!((1..=25).contains(&step), "step {step}");
                assert!(
                    message.contains("overlap_stop") && message.contains("time step"),
                    "{message}"
                );
            }
            other => panic!("expected a blow-up, got {other:?}"),
        }
    }
    // With the guard raised above the peak (ζ = 4: 1.19 < 2, the cores do not cross) the
    // same impact completes with finite values: the guard, not the arithmetic, stops it.
    let mut scene = head_on_pair(4.0, 0.88, v_rel, 50.0);
    let expected = peak(&scene);
    scene.physics.overlap_stop = 2.0;
    let mut e = engine(&scene);
    assert!(collide(&mut e, 1000) > 0);
    let reported = e.take_max_overlap();
    assert!(
        (reported / expected - 1.0).abs() < 4e-3,
        "{reported} vs {expected}"
    );
    let st = e.state();
    assert_finite(&st, "fast rods, guard raised");
    let restitution = (st.velocities[1] - st.velocities[0]).x / v_rel;
    assert!(
        (restitution - 0.88).abs() < 1.1 * gamma_dt,
        "e = {restitution}"
    );
}

#[test]
fn pile_compressed_to_random_close_packing_stays_finite_and_comes_to_rest() {
    // 64 frictionless spheres placed at random in a periodic cube at φ = 0.3, compressed
    // affinely in 40 stages (box and positions scaled by 0.9937, each stage adding at most
    // 1.2% of r of overlap), each followed by 2000 strongly damped steps (e_n = 0.2,
    // 40 t_c) from rest, to φ = 0.64 (random close packing); then agitated (±0.05 per
    // component) and held for 3×10⁴ steps with the paper's e_n = 0.88. Asserted: finite
    // forces; no overlap beyond overlap_warn = 0.1 r; the total energy (kinetic + k_n δ²/2
    // over all pairs) never rises beyond Verlet's in-contact oscillation (no explosion:
    // the contacts only dissipate, nothing drives the packing), and the kinetic energy
    // ends tenfold below the agitation. Measured: the quenched packing holds stored
    // energy that the agitation releases once (K rises to 59 K_0 while E falls), then it
    // decays: E 65 → 4.8, K/K_0 = 0.012, largest δ/r 0.026.
    let shape = paper_shape(1.0);
    let n = 64;
    let volume = 4.0 / 3.0 * std::f64::consts::PI * shape.radius.powi(3);
    let side_at = |phi: f64| (n as f64 * volume / phi).cbrt();
    let start = side_at(0.3);
    let mut rng = SplitMix64::new(21);
    // Random sequential addition (disorder: a quenched lattice would stay a lattice and
    // jam at its own φ, 0.52 for a simple cubic one), 1% clear of contact.
    let mut placed: Vec<DVec3> = Vec::new();
    while placed.len() < n {
        let p = DVec3::new(
            rng.range(0.0, start),
            rng.range(0.0, start),
            rng.range(0.0, start),
        );
        let clear = placed.iter().all(|q| {
            minimum_image(p - *q, DVec3::splat(start), [true; 3]).length() > 2.02 * shape.radius
        });
        if clear {
            placed.push(p);
        }
    }
    let particles: Vec<(u16, Placement)> = placed
        .iter()
        .map(|&p| (0, Placement::at(p, DVec3::X)))
        .collect();
    let mut scene = free_scene(
        vec![shape.clone()],
        &particles,
        paper_law(shape.mass(), 0.2, 0.0),
        start,
    );
    scene.physics.periodic = [true; 3];
    let stages = 40;
    let factor = (side_at(0.64) / start).powf(1.0 / stages as f64);
    let mut state = scene.initial.clone();
    let mut worst = 0.0f64;
    for stage in 0..=stages {
        if stage > 0 {
            for p in &mut state.positions {
                *p *= factor;
            }
            scene.physics.box_size *= factor;
        }
        scene.initial = state.clone();
        // Quenched before each stage: only the compression's overlaps drive the motion.
        scene.initial.velocities.fill(DVec3::ZERO);
        let mut e = engine(&scene);
        e.step(2000, false)
            .unwrap_or_else(|err| panic!("stage {stage}: {err}"));
        let o = e.take_max_overlap();
        worst = worst.max(o);
        state = e.state();
        assert_finite(&state, "compression");
    }
    let phi = n as f64 * volume / scene.physics.box_size.element_product();
    assert!((phi - 0.64).abs() < 1e-9, "φ = {phi}");
    // The hold at e_n = 0.88.
    scene.physics.contact = paper_law(shape.mass(), 0.88, 0.0);
    scene.physics.dt = scene.physics.contact_time() / 50.0;
    // Agitated at ±0.05 per component (0.15 sqrt(g l)), the packing must calm down.
    for v in &mut state.velocities {
        *v = rng.vector(0.05);
    }
    scene.initial = state;
    let mut e = engine(&scene);
    e.step(1, true).expect("step");
    let contacts = e.contacts();
    assert!(contacts.iter().all(|c| c.force.is_finite()));
    let k_n = scene.physics.contact.k_n;
    let total =
        |e: &mut chute_cpu::CpuEngine| kinetic(e) + elastic_reference(&scene, &e.state(), k_n);
    let (k0, e0) = (kinetic(&mut e), total(&mut e));
    let mut history = Vec::new();
    let mut last = e0;
    for _ in 0..30 {
        e.step(1000, false).expect("hold");
        let now = total(&mut e);
        // Verlet's energy inside a contact oscillates by O((π Δt/t_c)²) = 4e-3 of the
        // contact energy about the conserved one; the dashpots only remove energy.
        assert!(
            now.is_finite() && now <= last * (1.0 + 4e-3),
            "E {now} after {last}"
        );
        history.push(kinetic(&mut e) / k0);
        last = now;
    }
    println!("hold: E {e0:.3e} → {last:.3e}");
    let kinetic_now = kinetic(&mut e);
    println!("hold: K/K0 every 1000 steps {history:.2?}");
    worst = worst.max(e.take_max_overlap());
    e.step(1, true).expect("step");
    assert!(e.contacts().iter().all(|c| c.force.is_finite()));
    println!(
        "φ = 0.64: {} contacts, largest δ/r {worst:.3e}, kinetic {k0:.3e} → {kinetic_now:.3e}",
        contacts.len()
    );
    assert!(
        contacts.len() >= n,
        "{} contacts: not a packing",
        contacts.len()
    );
    assert!(worst < scene.physics.overlap_warn, "δ/r {worst}");
    // Calmed: the dashpots take 23% of the normal energy per collision (1 − e_n²), so
    // 3×10⁴ steps (600 t_c) bring the agitation down by more than tenfold.
    assert!(kinetic_now < 0.1 * k0, "{kinetic_now} vs {k0}");
}

/// Elastic energy k_n δ²/2 summed over every overlapping particle pair of `state`
/// (reference geometry, all pairs).
fn elastic_reference(scene: &Scene, state: &State, k_n: f64) -> f64 {
    overlapping_pairs(scene, state)
        .iter()
        .map(|(_, _, g)| 0.5 * k_n * g.overlap * g.overlap)
        .sum()
}

#[test]
fn nearly_parallel_rods_sliding_for_1e5_steps_keep_the_force_within_k_n_h_sin_theta_of_exact() {
    // Rod j (ζ = 3) lies on rod i, which lies on the wall; gravity −y, e_n = 1, μ = 0; j's
    // axis is tilted by 1e-6 rad in the vertical plane (the parallel threshold of the
    // geometry, sin² = 1e-12) and j slides along x at 0.019 across 80% of i's core in 10⁵
    // steps, so the closest core points move from one end of the overlap to the other and
    // j rocks about its contact (a V-shaped potential in its tilt: the angle stays ~1e-6,
    // crossing the threshold both ways).
    // Asserted at every step: (1) the pair force is k_n δ with δ within h sin θ of the
    // exact overlap 2r − dist (`end_point_distance`): the closest-point and parallel
    // branches put the point anywhere on the overlap, whose distances differ by at most
    // h sin θ (`force_is_continuous_through_parallel`), and no more, so the force never
    // jumps by more than 2 k_n h sin θ beyond what the motion changes (measured: 6.6% of
    // m g where the parallel branch takes over, the model's resolution at
    // PARALLEL_SIN2 = 1e-12); (2) finite values, j on i for 90% of the steps at least (an
    // elastic rod rocking on another bounces off now and then); (3) the total energy
    // (kinetic + m g y + k_n δ²/2 per contact) changes by no more than the jumps' work and
    // Verlet's error.
    let shape = paper_shape(3.0);
    let (r, h, m) = (shape.radius, 0.5 * shape.core_length, shape.mass());
    let law = paper_law(m, 1.0, 0.0);
    let (k_n, g) = (law.k_n, 1.0);
    let steps = 100_000u64;
    let speed = 0.8 * 2.0 * h / (steps as f64 * law_dt(&law, m));
    let eps = 1e-6f64;
    let y_i = r - m * g / k_n; // the wall carries 2 m g on two ends
    let y_j = y_i + 2.0 * r - m * g / k_n;
    let i = Placement::at(DVec3::new(1.0, y_i, 1.0), DVec3::X);
    let j = Placement::at(
        DVec3::new(1.0 - 0.8 * h, y_j, 1.0),
        DVec3::new(eps.cos(), eps.sin(), 0.0),
    )
    .moving(DVec3::new(speed, 0.0, 0.0));
    let mut scene = free_scene(vec![shape.clone()], &[(0, i), (0, j)], law, 2.0);
    scene.physics.gravity = DVec3::new(0.0, -g, 0.0);
    scene.physics.wall_y = Some(0.0);
    let mut e = engine(&scene);
    let energy = |e: &mut chute_cpu::CpuEngine, s: &State| {
        kinetic(e)
            + s.positions.iter().map(|p| m * g * p.y).sum::<f64>()
            + e.contacts()
                .iter()
                .map(|c| c.force.length_squared() / (2.0 * k_n))
                .sum::<f64>()
    };
    e.step(1, true).expect("step");
    let s0 = e.state();
    let e0 = energy(&mut e, &s0);
    let sliding = 0.5 * m * speed * speed;
    let (mut worst_gap, mut worst_energy, mut largest_jump, mut below) =
        (0.0f64, 0.0f64, 0.0f64, 0u64);
    let mut apart = 0u64;
    let (mut jump_work, mut largest_elastic) = (0.0f64, 0.0f64);
    let mut previous_gap: Option<f64> = None;
    let mut worst_excess = f64::MIN;
    let mut largest_sin = 0.0f64;
    for _ in 1..steps {
        e.step(1, true).expect("step");
        let s = e.state();
        assert_finite(&s, "sliding rods");
        let pair: Vec<ContactRecord> = e
            .contacts()
            .into_iter()
            .filter(|c| matches!(Partner::decode(c.j), Partner::Particle(_)))
            .collect();
        if pair.is_empty() {
            // An elastic rod rocking on another bounces off it now and then.
            apart += 1;
            previous_gap = None;
            worst_energy = worst_energy.max((energy(&mut e, &s) - e0).abs() / sliding);
            continue;
        }
        assert_eq!(pair.len(), 1);
        let (u_i, u_j) = (axis_of(s.orientations[0]), axis_of(s.orientations[1]));
        let sin = u_i.cross(u_j).length();
        below += u64::from(sin * sin < 1e-12);
        largest_sin = largest_sin.max(sin);
        let exact = 2.0 * r - end_point_distance(s.positions[0] - s.positions[1], u_i, u_j, h);
        let delta = pair[0].force.length() / k_n;
        // Positions ~1 carry 1e-16 of rounding: distances to ~1e-15, bound 1e-14.
        let allowed = h * sin + 1e-14;
        assert!(
            (delta - exact).abs() <= allowed,
            "step {}: δ {delta:e} vs exact {exact:e}, allowed {allowed:e}",
            s.step
        );
        worst_gap = worst_gap.max((delta - exact).abs() / (h * sin).max(1e-300));
        // The part of the step's change of δ that the motion does not make: a jump of the
        // engine's closest points (the parallel branch's midpoint against the exact end).
        if let Some(p) = previous_gap {
            let excess = ((delta - exact) - p).abs();
            largest_jump = largest_jump.max(excess * k_n / (m * g));
            jump_work += k_n * delta * excess;
        }
        previous_gap = Some(delta - exact);
        largest_elastic = largest_elastic.max(0.5 * k_n * delta * delta);
        // Energy: Verlet's oscillation inside a contact, O((π Δt/t_c)²) = 4e-3 of the
        // contact's energy (elastic plus as much in bounce), plus the work k_n δ Δδ of
        // every jump of δ.
        let error = (energy(&mut e, &s) - e0).abs();
        worst_excess = worst_excess.max(error - jump_work);
        worst_energy = worst_energy.max(error / sliding);
    }
    let end = e.state();
    let travelled = end.positions[1].x - s0.positions[1].x;
    println!(
        "near-parallel: {apart} steps apart, steps below the threshold {below}, |δ − exact| ≤ {worst_gap:.3} h sin θ, \
         largest jump of F {largest_jump:.3e} m g, jump work {:.3e} of the sliding energy, energy error {worst_energy:.3e} of the sliding energy, travelled {:.3} of 2h",
        jump_work / sliding,
        travelled / (2.0 * h)
    );
    println!(
        "energy error beyond the jump work {:.3e} of the largest contact energy",
        worst_excess / largest_elastic
    );
    // (3) The energy changes by the work of the jumps (bounded above) and otherwise by
    // Verlet's error inside contacts, (π Δt/t_c)² = 4e-3 of a contact's energy each time
    // j lands again: bound 2e-2 of the largest contact energy (measured 1e-2).
    assert!(
        worst_excess <= 2e-2 * largest_elastic,
        "energy error {worst_excess:e} beyond the jumps' work, contact energy {largest_elastic:e}"
    );
    // The jumps themselves: two successive errors of at most h sin θ each.
    assert!(
        largest_jump <= 2.0 * k_n * h * largest_sin / (m * g),
        "jump {largest_jump} m g, sin θ ≤ {largest_sin:e}"
    );
    assert!(
        below > 0 && below < steps,
        "the threshold must be crossed: {below}"
    );
    assert!(
        (travelled / (1.6 * h) - 1.0).abs() < 0.05,
        "travelled {travelled}"
    );
    assert!(apart < steps / 10, "j was off i for {apart} steps");
}

/// Δt = t_c/50 of `law` for particles of mass `m` (as `free_scene` sets it).
fn law_dt(law: &chute_model::contact::ContactLaw, m: f64) -> f64 {
    chute_model::contact::damping::contact_time(law.k_n, law.e_n, m / 2.0) / 50.0
}
