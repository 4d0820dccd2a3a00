//! Scene builders shared by the engine tests and benches (CPU and GPU), reproducible from a
//! seed with the project's generator (re-exported here with its geometric draws).
//!
//! Units are the paper's: tip-to-tip length l = 1/8, ρ_p = 2500, g = 1, k_n = 2×10⁵ m g / l
//! (model.md §2–3), so t_c ≈ 4.97×10⁻³ sqrt(l/g) for every ζ.

pub use chute_formats::rng::SplitMix64;
use glam::{DQuat, DVec3};

pub use crate::random::RandomGeometry;

use crate::contact::{from_restitution, ContactLaw};
use crate::engine::Engine;
use crate::geometry::{minimum_image, segment_contact, ContactGeometry};
use crate::scene::{axis_of, BaseSphere, Physics, Scene, Shape};
use crate::state::State;

/// Tip-to-tip length of every particle of the paper.
pub const PAPER_LENGTH: f64 = 0.125;
/// Particle density of the paper.
pub const PAPER_DENSITY: f64 = 2500.0;
/// Chute inclination of the dense packings, degrees.
pub const PACKING_TILT_DEG: f64 = 24.0;

/// The paper's particle of aspect ratio ζ: l = 1/8, r = l/(2ζ), ρ_p = 2500.
pub fn paper_shape(zeta: f64) -> Shape {
    Shape::from_aspect_ratio(PAPER_LENGTH, zeta, PAPER_DENSITY)
}

/// The paper's contact law for particles of mass `mass`: k_n = 2×10⁵ m g / l (g = 1),
/// k_t = (2/7) k_n, γ_t = γ_n from e_n for a flowing pair (m_r = m/2), friction μ.
pub fn paper_law(mass: f64, e_n: f64, mu: f64) -> ContactLaw {
    from_restitution(2e5 * mass / PAPER_LENGTH, e_n, mass / 2.0, 2.0 / 7.0, mu)
}

/// Initial pose and motion of one particle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Centre of mass.
    pub position: DVec3,
    /// Orientation (axis q · x̂).
    pub orientation: DQuat,
    /// Centre-of-mass velocity.
    pub velocity: DVec3,
    /// Angular velocity (world frame).
    pub angular_velocity: DVec3,
}

impl Placement {
    /// At rest at `position` with axis `axis` (any unit vector).
    pub fn at(position: DVec3, axis: DVec3) -> Placement {
        Placement {
            position,
            orientation: DQuat::from_rotation_arc(DVec3::X, axis.normalize()),
            velocity: DVec3::ZERO,
            angular_velocity: DVec3::ZERO,
        }
    }
    /// The same placement moving with `velocity`.
    pub fn moving(self, velocity: DVec3) -> Placement {
        Placement { velocity, ..self }
    }
    /// The same placement spinning with `angular_velocity`.
    pub fn spinning(self, angular_velocity: DVec3) -> Placement {
        Placement {
            angular_velocity,
            ..self
        }
    }
}

/// A scene of particles of the given species placed as given, with no gravity, no base, no
/// wall, in a closed box of side `box_side` (not periodic), Δt = t_c/50 and skin l/10.
pub fn free_scene(
    shapes: Vec<Shape>,
    particles: &[(u16, Placement)],
    law: ContactLaw,
    box_side: f64,
) -> Scene {
    let mut initial = State::at_rest(particles.len());
    for (k, (_, p)) in particles.iter().enumerate() {
        initial.positions[k] = p.position;
        initial.orientations[k] = p.orientation;
        initial.velocities[k] = p.velocity;
        initial.angular_velocities[k] = p.angular_velocity;
    }
    let skin = 0.1 * shapes.iter().map(Shape::length).fold(0.0, f64::max);
    let mut physics = Physics {
        shapes,
        contact: law,
        gravity: DVec3::ZERO,
        box_size: DVec3::splat(box_side),
        periodic: [false; 3],
        wall_y: None,
        dt: 1.0,
        skin,
        overlap_warn: 0.1,
        overlap_stop: 0.9,
    };
    physics.dt = physics.contact_time() / 50.0;
    Scene {
        physics,
        particle_shape: particles.iter().map(|p| p.0).collect(),
        base: Vec::new(),
        initial,
    }
}

/// Two paper particles of aspect ratios `zeta_a`, `zeta_b` (law from the lighter one, see
/// [`paper_law`]) placed as given in a free scene (no gravity).
pub fn two_particles(
    zeta_a: f64,
    zeta_b: f64,
    e_n: f64,
    mu: f64,
    a: Placement,
    b: Placement,
) -> Scene {
    let shapes = vec![paper_shape(zeta_a), paper_shape(zeta_b)];
    let mass = shapes[0].mass().min(shapes[1].mass());
    free_scene(
        shapes,
        &[(0, a), (1, b)],
        paper_law(mass, e_n, mu),
        20.0 * PAPER_LENGTH,
    )
}

/// Gravity of magnitude 1 on a chute tilted by `theta_deg`: g (sin θ, −cos θ, 0).
pub fn chute_gravity(theta_deg: f64) -> DVec3 {
    let t = theta_deg.to_radians();
    DVec3::new(t.sin(), -t.cos(), 0.0)
}

/// A small chute-like box of `n` paper particles of aspect ratio ζ: periodic x and z, a
/// rough base of touching-free spheres of radius l/2 resting on the flat wall y = 0 (a
/// jittered square lattice), particles on a loose cubic lattice (spacing 1.02 l, so no two
/// bounding spheres overlap whatever the orientations) above the base, random orientations
/// and small random velocities (±0.05 sqrt(g l)), g = 1 tilted by 24°, e_n = 0.88,
/// k_t = (2/7) k_n, μ = 0.5 with `friction` (else 0), Δt = t_c/50. The box is about
/// 16 lattice layers deep in particles and square in x–z (at least 4 l wide, so the minimum
/// image is unambiguous). Deterministic from `seed`.
pub fn dense_packing(n: usize, zeta: f64, friction: bool, seed: u64) -> Scene {
    let l = PAPER_LENGTH;
    let shape = paper_shape(zeta);
    let mass = shape.mass();
    let spacing = 1.02 * l;
    let per_row = ((n as f64 / 16.0).sqrt().ceil() as usize).max(4);
    let side = per_row as f64 * spacing;
    let layers = n.div_ceil(per_row * per_row).max(1);
    let mut rng = SplitMix64::new(seed);
    let base_radius = 0.5 * l;
    let mut base = Vec::with_capacity(per_row * per_row);
    for a in 0..per_row {
        for b in 0..per_row {
            let jitter = rng.vector(0.009 * l);
            base.push(BaseSphere {
                centre: DVec3::new(
                    (a as f64 + 0.5) * spacing + jitter.x,
                    base_radius,
                    (b as f64 + 0.5) * spacing + jitter.z,
                ),
                radius: base_radius,
            });
        }
    }
    let mut initial = State::at_rest(n);
    let y0 = 2.0 * base_radius + 0.5 * spacing + 0.01 * l;
    let speed = 0.05 * (l).sqrt();
    for k in 0..n {
        let layer = k / (per_row * per_row);
        let in_layer = k % (per_row * per_row);
        initial.positions[k] = DVec3::new(
            ((in_layer / per_row) as f64 + 0.5) * spacing,
            y0 + layer as f64 * spacing,
            ((in_layer % per_row) as f64 + 0.5) * spacing,
        );
        initial.orientations[k] = rng.orientation();
        initial.velocities[k] = rng.vector(speed);
    }
    let law = paper_law(mass, 0.88, if friction { 0.5 } else { 0.0 });
    let mut physics = Physics {
        shapes: vec![shape],
        contact: law,
        gravity: chute_gravity(PACKING_TILT_DEG),
        box_size: DVec3::new(side, y0 + (layers as f64 + 1.0) * spacing, side),
        periodic: [true, false, true],
        wall_y: Some(0.0),
        dt: 1.0,
        skin: 0.1 * l,
        overlap_warn: 0.1,
        overlap_stop: 0.9,
    };
    physics.dt = physics.contact_time() / 50.0;
    Scene {
        physics,
        particle_shape: vec![0; n],
        base,
        initial,
    }
}

/// A dense packing of `n` paper rods of aspect ratio ζ lying nearly along x (axes tilted
/// at random by up to ±1e-6 rad, not exactly parallel), side by side on a lattice 2% wider than contact (1.02 l
/// along the axis, 1.02·2r across), in a chute box like [`dense_packing`]'s (periodic x
/// and z, rough base, wall at y = 0, g tilted by 24°, the same contact law and Δt). The
/// neighbour list of such a packing is as dense as in a flowing rod bed, which a lattice
/// of randomly oriented rods is not. Deterministic from `seed`.
pub fn aligned_packing(n: usize, zeta: f64, friction: bool, seed: u64) -> Scene {
    let mut scene = dense_packing(n, zeta, friction, seed);
    let shape = scene.physics.shapes[0].clone();
    let (along, across) = (1.02 * shape.length(), 1.02 * 2.0 * shape.radius);
    // About as many rods along z as lattice rows in x·(along/across), ~16 layers deep.
    let nx = ((n as f64 * across * across / (16.0 * along * along))
        .cbrt()
        .ceil() as usize)
        .max(3);
    let nz = (((n as f64 / 16.0) / nx as f64).ceil() as usize).max(8);
    let per_layer = nx * nz;
    let base_top = 2.0 * scene.base.first().map_or(0.0, |b| b.radius);
    let mut rng = SplitMix64::new(seed ^ 0x5EED);
    for k in 0..n {
        let (a, c, layer) = (k % nx, (k / nx) % nz, k / per_layer);
        scene.initial.positions[k] = DVec3::new(
            (a as f64 + 0.5) * along,
            base_top + (layer as f64 + 0.6) * across,
            (c as f64 + 0.5) * across,
        );
        let tilt = rng.vector(1e-6);
        scene.initial.orientations[k] =
            DQuat::from_rotation_arc(DVec3::X, (DVec3::X + tilt).normalize());
    }
    let layers = n.div_ceil(per_layer);
    scene.physics.box_size = DVec3::new(
        nx as f64 * along,
        base_top + (layers as f64 + 2.0) * across,
        nz as f64 * across,
    );
    let base_radius = 0.5 * PAPER_LENGTH;
    let (bx, bz) = (
        ((scene.physics.box_size.x / (1.02 * 2.0 * base_radius)) as usize).max(1),
        ((scene.physics.box_size.z / (1.02 * 2.0 * base_radius)) as usize).max(1),
    );
    scene.base = (0..bx * bz)
        .map(|k| BaseSphere {
            centre: DVec3::new(
                ((k % bx) as f64 + 0.5) * scene.physics.box_size.x / bx as f64,
                base_radius,
                ((k / bx) as f64 + 0.5) * scene.physics.box_size.z / bz as f64,
            ),
            radius: base_radius,
        })
        .collect();
    scene
}

/// A random-position rough base (model.md §2 option): `count` fixed spheres of radius `radius`
/// resting on the wall y = 0 (centres at y = radius), uniform over the x–z rectangle
/// `[0, side_x) × [0, side_z)`; overlaps allowed. Deterministic from `seed`.
pub fn random_base(
    side_x: f64,
    side_z: f64,
    count: usize,
    radius: f64,
    seed: u64,
) -> Vec<BaseSphere> {
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|_| BaseSphere {
            centre: DVec3::new(rng.range(0.0, side_x), radius, rng.range(0.0, side_z)),
            radius,
        })
        .collect()
}

/// A bed of `n` paper particles of aspect ratio ζ (`dense_packing`, μ = 0.5) on a chute
/// tilted by `tilt_deg`, meant to come to rest there (below the friction angle): its
/// contacts are strongly damped (e_n = 0.2) so that it settles in ~10⁵ steps.
pub fn resting_bed(n: usize, zeta: f64, tilt_deg: f64, seed: u64) -> Scene {
    let mut scene = dense_packing(n, zeta, true, seed);
    scene.physics.gravity = chute_gravity(tilt_deg);
    scene.physics.contact = paper_law(scene.physics.shapes[0].mass(), 0.2, 0.5);
    scene
}

/// The weight M g of the flowing particles of `scene`.
pub fn weight(scene: &Scene) -> DVec3 {
    let mass: f64 = (0..scene.len()).map(|i| scene.shape_of(i).mass()).sum();
    mass * scene.physics.gravity
}

/// Brings the bed of `engine` (running `scene`) to rest: steps it in calls of 10³ steps
/// until its base traction is within `tolerance` of the weight M g, relative, or
/// `max_steps` have passed; returns the steps taken and that relative error. The traction
/// is M g − dP/dt (the pair forces cancel), so this waits until the bed is at rest to that
/// accuracy: a bed that keeps creeping or sliding never gets there.
///
/// The contact law damps only relative motion at a contact, and a rolling contact has
/// none: a rod balanced across another rocks like a seesaw without loss, for ever (seen
/// in a ζ = 2 bed: period 5×10⁵ steps, traction 3×10⁻⁴ off M g). So in the second half of
/// `max_steps` the bed is quenched, every velocity and angular velocity set to zero,
/// whenever its kinetic energy has passed a maximum (it fell between two calls after
/// rising): at the bottom of a swing, where little potential energy is left. A
/// relaxation, as in FIRE, kept to beds that do not rest by themselves: a bed quenched
/// while it still settles comes to rest in another packing (one that the GPU engine's
/// f32 forces set creeping, measured: its mean traction over 3000 steps 1.2×10⁻⁴ off M g
/// against 3×10⁻⁶ for the bed settled without).
pub fn rest(engine: &mut dyn Engine, scene: &Scene, tolerance: f64, max_steps: u64) -> (u64, f64) {
    const CALL: u64 = 1_000;
    let w = weight(scene);
    let kinetic = |e: &mut dyn Engine| {
        let (t, r) = e.kinetic_energy();
        t + r
    };
    let (mut steps, mut last) = (0, kinetic(engine));
    loop {
        engine.step(CALL, false).expect("a resting bed steps");
        steps += CALL;
        let error = (engine.base_traction() - w).length() / w.length();
        if error < tolerance || steps >= max_steps {
            return (steps, error);
        }
        let now = kinetic(engine);
        if 2 * steps > max_steps && now < last {
            quench(engine);
            last = 0.0;
        } else {
            last = now;
        }
    }
}

/// Sets every velocity and angular velocity of `engine`'s state to zero.
fn quench(engine: &mut dyn Engine) {
    let mut state = engine.state();
    state.velocities.fill(DVec3::ZERO);
    state.angular_velocities.fill(DVec3::ZERO);
    engine.set_state(&state);
}

/// Every touching particle–particle pair of `state` (i < j) with its contact geometry,
/// found by testing all pairs with the f64 reference geometry and the minimum image: what
/// an engine's neighbour list must find, computed without one.
pub fn overlapping_pairs(scene: &Scene, state: &State) -> Vec<(usize, usize, ContactGeometry)> {
    let mut pairs = Vec::new();
    for i in 0..scene.len() {
        let (a, u_i) = (scene.shape_of(i), axis_of(state.orientations[i]));
        for j in (i + 1)..scene.len() {
            let (b, u_j) = (scene.shape_of(j), axis_of(state.orientations[j]));
            let (size, periodic) = (scene.physics.box_size, scene.physics.periodic);
            let d0 = minimum_image(state.positions[i] - state.positions[j], size, periodic);
            let h = (0.5 * a.core_length, 0.5 * b.core_length);
            if let Some(g) = segment_contact(d0, u_i, h.0, a.radius, u_j, h.1, b.radius) {
                pairs.push((i, j, g));
            }
        }
    }
    pairs
}

/// One of the two cap contacts of [`cap_contacts`]: the scene (particle 0 along x at
/// (1, 1, 1), particle 1 touching it) and the closed-form contact.
pub struct CapContact {
    /// "cap–cap" or "cap–side".
    pub name: &'static str,
    /// Two elastic frictionless rods in contact.
    pub scene: Scene,
    /// Unit vector from particle 0's closest core point to particle 1's.
    pub normal: DVec3,
    /// The force on particle 0: −k_n δ n̂.
    pub force: DVec3,
    /// The contact point, the middle of the overlap: 0's core point + (r − δ/2) n̂.
    pub point: DVec3,
    /// Centres and axes of the two rods.
    pub centres: [DVec3; 2],
    /// Axes of the two rods.
    pub axes: [DVec3; 2],
}

/// The hemispherical caps of two rods of aspect ratio ζ overlapping by δ = `overlap_over_r`
/// r: a cap–cap contact (both closest core points at tips: particle 1's tip off particle
/// 0's tip along an oblique n̂, its axis pointing away, u₁ · n̂ > 0 and n̂ · x > 0) and a
/// cap–side contact (particle 1's tip above 0's cylinder at s = 0.3 h). At core distance
/// D = 2r − δ the contact is closed-form, for both engines to be checked against.
pub fn cap_contacts(zeta: f64, overlap_over_r: f64) -> [CapContact; 2] {
    let s = paper_shape(zeta);
    let (r, h) = (s.radius, 0.5 * s.core_length);
    let delta = overlap_over_r * r;
    let c_0 = DVec3::splat(1.0);
    let case = |name, p_0: DVec3, normal: DVec3, u_1: DVec3| {
        let c_1 = p_0 + (2.0 * r - delta) * normal + h * u_1;
        let scene = two_particles(
            zeta,
            zeta,
            1.0,
            0.0,
            Placement::at(c_0, DVec3::X),
            Placement::at(c_1, u_1),
        );
        let k_n = scene.physics.contact.k_n;
        CapContact {
            name,
            scene,
            normal,
            force: -k_n * delta * normal,
            point: p_0 + (r - 0.5 * delta) * normal,
            centres: [c_0, c_1],
            axes: [DVec3::X, u_1],
        }
    };
    let (tip, foot) = (c_0 + h * DVec3::X, c_0 + 0.3 * h * DVec3::X);
    [
        case(
            "cap–cap",
            tip,
            DVec3::new(1.0, 0.7, 0.2).normalize(),
            DVec3::new(0.3, 1.0, 0.5).normalize(),
        ),
        case(
            "cap–side",
            foot,
            DVec3::Y,
            DVec3::new(0.4, 1.0, 0.3).normalize(),
        ),
    ]
}

/// Exact distance between core segments `x_i ± h u_i` and `x_j ± h u_j` (d0 = x_i − x_j)
/// whose closest points lie on the boundary of the parameter square (segments that do not
/// cross, such as nearly parallel ones in one plane): the least of the four end-point to
/// segment distances, each a clamped projection, well conditioned at any angle.
pub fn end_point_distance(d0: DVec3, u_i: DVec3, u_j: DVec3, h: f64) -> f64 {
    let to_segment = |p: DVec3, u: DVec3| (p - p.dot(u).clamp(-h, h) * u).length();
    [-h, h]
        .iter()
        .flat_map(|&s| {
            [
                to_segment(d0 + s * u_i, u_j),
                to_segment(-d0 + s * u_j, u_i),
            ]
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_is_deterministic_and_valid() {
        let a = dense_packing(300, 3.0, true, 7);
        let b = dense_packing(300, 3.0, true, 7);
        assert_eq!(a.initial, b.initial);
        let c = dense_packing(300, 3.0, true, 8);
        assert_ne!(a.initial, c.initial);
        let a = a.validate().expect("valid scene");
        // Bounding spheres (diameter l) never overlap on a 1.02 l lattice.
        for i in 0..a.len() {
            for j in 0..i {
                let d = a.initial.positions[i] - a.initial.positions[j];
                assert!(d.length() >= PAPER_LENGTH, "{i} {j}");
            }
        }
    }

    #[test]
    fn paper_contact_time() {
        // model.md §3: t_c ≈ 4.97e-3 sqrt(l/g) for every ζ (3 significant figures).
        for zeta in [1.01, 1.5, 3.0] {
            let s = dense_packing(10, zeta, false, 1);
            let t_c = s.physics.contact_time() / PAPER_LENGTH.sqrt();
            assert!((t_c - 4.97e-3).abs() < 5e-6, "{zeta}: {t_c}");
        }
    }
}
