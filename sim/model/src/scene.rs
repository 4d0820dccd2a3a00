//! The scene an engine runs: the [`Physics`] of the run (every constant in one place), the
//! base and the flowing particles.
//!
//! The physics is read once from a scene file by `chute-sim`'s `config` (or built by tests
//! and by the set-up of the base); [`Scene::validate`] checks that the parts fit together.

use glam::{DQuat, DVec3};

use crate::contact::{damping, ContactLaw};
use crate::state::State;

/// A particle species: a spherocylinder of sphero-radius `radius` around a core segment of
/// length `core_length` along the body x axis (`core_length == 0` is a sphere).
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// Sphero-radius r.
    pub radius: f64,
    /// Core length L_c.
    pub core_length: f64,
    /// Material density ρ_p.
    pub density: f64,
}

impl Shape {
    /// Shape with tip-to-tip length `l` and aspect ratio ζ = l / (2r) (model.md §2).
    pub fn from_aspect_ratio(length: f64, zeta: f64, density: f64) -> Shape {
        let radius = length / (2.0 * zeta);
        Shape {
            radius,
            core_length: (length - 2.0 * radius).max(0.0),
            density,
        }
    }
    /// Mass m = ρ_p (π r² L_c + 4/3 π r³).
    pub fn mass(&self) -> f64 {
        self.cylinder_mass() + self.caps_mass()
    }
    fn cylinder_mass(&self) -> f64 {
        self.density * std::f64::consts::PI * self.radius.powi(2) * self.core_length
    }
    fn caps_mass(&self) -> f64 {
        self.density * 4.0 / 3.0 * std::f64::consts::PI * self.radius.powi(3)
    }
    /// I_∥ = m_c r²/2 + (2/5) m_s r².
    pub fn inertia_parallel(&self) -> f64 {
        let r2 = self.radius * self.radius;
        self.cylinder_mass() * r2 / 2.0 + 0.4 * self.caps_mass() * r2
    }
    /// I_⊥ = m_c (r²/4 + L_c²/12) + m_s (2r²/5 + L_c²/4 + 3 L_c r/8).
    pub fn inertia_perpendicular(&self) -> f64 {
        let (r, lc) = (self.radius, self.core_length);
        self.cylinder_mass() * (r * r / 4.0 + lc * lc / 12.0)
            + self.caps_mass() * (0.4 * r * r + lc * lc / 4.0 + 3.0 * lc * r / 8.0)
    }
    /// Angular momentum L = R I Rᵀ ω of this body with orientation `q` (body axis x) and
    /// angular velocity `omega` (model.md §4): both engines import a state's ω through it
    /// (their rod integrators advance L). Divides by 1/I, as the CPU engine's stored
    /// reciprocals do, so that its import is bit for bit what it was.
    pub fn angular_momentum(&self, q: DQuat, omega: DVec3) -> DVec3 {
        let body = q.inverse() * omega;
        let inv_par = 1.0 / self.inertia_parallel();
        let inv_perp = 1.0 / self.inertia_perpendicular();
        q * DVec3::new(body.x / inv_par, body.y / inv_perp, body.z / inv_perp)
    }
    /// Aspect ratio ζ = l / (2r) (model.md §2).
    pub fn aspect_ratio(&self) -> f64 {
        self.length() / (2.0 * self.radius)
    }
    /// Tip-to-tip length l = L_c + 2r.
    pub fn length(&self) -> f64 {
        self.core_length + 2.0 * self.radius
    }
    /// True when the core has zero length.
    pub fn is_sphere(&self) -> bool {
        self.core_length == 0.0
    }
}

/// A fixed base sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseSphere {
    /// Centre.
    pub centre: DVec3,
    /// Radius.
    pub radius: f64,
}

/// The constants of a run, besides its bodies: the species table, the contact law, gravity,
/// the cell with its periodic axes and wall, and the step settings. A scene file is read
/// into one `Physics` (by `chute-sim`'s `config`, which checks every range and names the
/// key of a value out of range); the engines, the file header and resume all read it there.
#[derive(Debug, Clone, PartialEq)]
pub struct Physics {
    /// Species table.
    pub shapes: Vec<Shape>,
    /// Contact law (one for all pairs; its sub-models are in [`crate::contact`]).
    pub contact: ContactLaw,
    /// Gravity vector.
    pub gravity: DVec3,
    /// Box size; periodic axes wrap at [0, L).
    pub box_size: DVec3,
    /// Periodicity of x, y, z.
    pub periodic: [bool; 3],
    /// Height of the flat wall (normal +y), if any.
    pub wall_y: Option<f64>,
    /// Time step.
    pub dt: f64,
    /// Neighbour-list skin (extra range beyond contact).
    pub skin: f64,
    /// Overlap δ / r above which the run loop warns.
    pub overlap_warn: f64,
    /// Overlap δ / r above which the engine stops with a blow-up error.
    pub overlap_stop: f64,
}

impl Physics {
    /// Smallest mass of a species (sets the contact time).
    pub fn min_mass(&self) -> f64 {
        self.shapes
            .iter()
            .map(Shape::mass)
            .fold(f64::INFINITY, f64::min)
    }
    /// Binary contact time t_c of the lightest pair (m_r = m/2).
    pub fn contact_time(&self) -> f64 {
        damping::contact_time(self.contact.k_n, self.contact.e_n, self.min_mass() / 2.0)
    }
}

/// Everything an engine needs to run: the physics, the fixed base and the flowing
/// particles with their initial state.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The constants of the run.
    pub physics: Physics,
    /// Species of each flowing particle (an index into `physics.shapes`).
    pub particle_shape: Vec<u16>,
    /// Fixed base spheres.
    pub base: Vec<BaseSphere>,
    /// Initial state.
    pub initial: State,
}

/// A scene that cannot run, with the reason.
#[derive(Debug, thiserror::Error)]
#[error("invalid scene: {0}")]
pub struct SceneError(pub String);

impl Scene {
    /// Checks that the parts fit together (a species for every particle, a state for every
    /// particle); returns the scene unchanged when they do. The ranges of the physics are
    /// the scene file's to check, where an error can name the key.
    pub fn validate(self) -> Result<Scene, SceneError> {
        let n = self.particle_shape.len();
        let err = |m: String| Err(SceneError(m));
        if self.physics.shapes.is_empty() {
            return err("no particle species".into());
        }
        if let Some(k) = self
            .particle_shape
            .iter()
            .find(|&&k| k as usize >= self.physics.shapes.len())
        {
            return err(format!("particle species index {k} out of range"));
        }
        let st = &self.initial;
        if st.positions.len() != n
            || st.orientations.len() != n
            || st.velocities.len() != n
            || st.angular_velocities.len() != n
        {
            return err(format!("initial state arrays do not match {n} particles"));
        }
        Ok(self)
    }

    /// Number of flowing particles.
    pub fn len(&self) -> usize {
        self.particle_shape.len()
    }
    /// True when there are no flowing particles.
    pub fn is_empty(&self) -> bool {
        self.particle_shape.is_empty()
    }
    /// Shape of particle `i`.
    pub fn shape_of(&self, i: usize) -> &Shape {
        &self.physics.shapes[self.particle_shape[i] as usize]
    }
}

/// Rod axis u = q · (1, 0, 0) (body x axis), the convention of the file format too.
pub fn axis_of(q: DQuat) -> DVec3 {
    q * DVec3::X
}
