//! The plan of a run: which physical effects a scene needs, and what they cost in memory.
//!
//! Engines build their step pipeline from [`Effects`] and nothing else, so a frictionless
//! sphere scene runs no tangential or rotational code and allocates no springs.

use crate::contact::registry;
use crate::scene::{Physics, Scene};

/// Physical effects a scene calls for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Effects {
    /// The registered tangential force is on (μ > 0 and k_t > 0 for the Coulomb spring):
    /// tangential springs.
    pub friction: bool,
    /// Some species has a core (segment–segment contacts, full inertia tensor).
    pub rods: bool,
    /// Orientation and angular velocity are integrated (rods, or friction).
    pub rotation: bool,
    /// The registered damping is on (e_n < 1 for the viscous dashpot): the dashpot terms.
    pub damping: bool,
    /// Fixed base spheres present.
    pub base: bool,
    /// Flat wall present.
    pub wall: bool,
}

impl Effects {
    /// The effects `scene` needs.
    pub fn of(scene: &Scene) -> Effects {
        Effects::of_physics(&scene.physics, !scene.base.is_empty())
    }

    /// The effects of a scene with this physics, with or without base spheres: what
    /// [`Effects::of`] finds, before any scene is built.
    pub fn of_physics(physics: &Physics, base: bool) -> Effects {
        let friction = registry::has_friction(&physics.contact);
        let rods = physics.shapes.iter().any(|s| s.core_length > 0.0);
        Effects {
            friction,
            rods,
            rotation: rods || friction,
            damping: registry::has_damping(&physics.contact),
            base,
            wall: physics.wall_y.is_some(),
        }
    }
    /// Names of the active effects, for printing.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        for (on, name) in [
            (self.friction, "friction"),
            (self.rods, "rods"),
            (self.rotation, "rotation"),
            (self.damping, "damping"),
            (self.base, "base"),
            (self.wall, "wall"),
        ] {
            if on {
                v.push(name);
            }
        }
        v
    }
}

/// One allocated buffer of an engine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BufferInfo {
    /// What it holds.
    pub name: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// An inspectable plan: effects, buffers, and the step settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Backend name.
    pub backend: String,
    /// Active effects.
    pub effects: Effects,
    /// Buffers with their sizes.
    pub buffers: Vec<BufferInfo>,
    /// Contact time t_c.
    pub contact_time: f64,
    /// Time step Δt.
    pub dt: f64,
    /// Kernels (GPU) or stages (CPU) run per step, in order.
    pub stages: Vec<String>,
}

impl Plan {
    /// Total bytes of all buffers.
    pub fn total_bytes(&self) -> u64 {
        self.buffers.iter().map(|b| b.bytes).sum()
    }
    /// True when no buffer holds tangential state.
    pub fn has_tangential_state(&self) -> bool {
        self.buffers.iter().any(|b| b.name.contains("tangential"))
    }
}
