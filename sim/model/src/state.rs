//! The dynamical state of the flowing particles, in f64, as engines import and export it.

use chute_formats::{Checkpoint, TangentialSpring};
use glam::{DQuat, DVec3};

/// One tangential spring: the elongation ξ of the contact of flowing particle `i` with
/// partner `j` (a `chute_formats::Partner` code). Engines that keep both directions of a
/// pair store both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spring {
    /// Flowing particle i.
    pub i: u32,
    /// Partner code of j.
    pub j: u32,
    /// Elongation ξ.
    pub xi: DVec3,
}

/// Positions, orientations, velocities, angular velocities and contact memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct State {
    /// Step index.
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// Centres of mass (periodic axes wrapped into [0, L)).
    pub positions: Vec<DVec3>,
    /// Unit quaternions; the rod axis is q · x̂.
    pub orientations: Vec<DQuat>,
    /// Centre-of-mass velocities.
    pub velocities: Vec<DVec3>,
    /// Angular velocities in the world frame.
    pub angular_velocities: Vec<DVec3>,
    /// Tangential springs of open contacts.
    pub springs: Vec<Spring>,
}

impl State {
    /// The full state as a checkpoint of `backend` (f64, springs included).
    pub fn to_checkpoint(&self, backend: &str) -> Checkpoint {
        Checkpoint {
            step: self.step,
            time: self.time,
            backend: backend.to_string(),
            positions: self.positions.iter().map(|v| v.to_array()).collect(),
            orientations: self.orientations.iter().map(|q| q.to_array()).collect(),
            velocities: self.velocities.iter().map(|v| v.to_array()).collect(),
            angular_velocities: self
                .angular_velocities
                .iter()
                .map(|v| v.to_array())
                .collect(),
            tangential_springs: self
                .springs
                .iter()
                .map(|s| TangentialSpring {
                    i: s.i,
                    j: s.j,
                    xi: s.xi.to_array(),
                })
                .collect(),
            engine_state: Vec::new(),
        }
    }

    /// The state stored in a checkpoint.
    pub fn from_checkpoint(c: &Checkpoint) -> State {
        State {
            step: c.step,
            time: c.time,
            positions: c.positions.iter().map(|&v| DVec3::from_array(v)).collect(),
            orientations: c
                .orientations
                .iter()
                .map(|&q| DQuat::from_array(q))
                .collect(),
            velocities: c.velocities.iter().map(|&v| DVec3::from_array(v)).collect(),
            angular_velocities: c
                .angular_velocities
                .iter()
                .map(|&v| DVec3::from_array(v))
                .collect(),
            springs: c
                .tangential_springs
                .iter()
                .map(|s| Spring {
                    i: s.i,
                    j: s.j,
                    xi: DVec3::from_array(s.xi),
                })
                .collect(),
        }
    }

    /// A state of `n` particles at rest at the origin, axes along x.
    pub fn at_rest(n: usize) -> State {
        State {
            positions: vec![DVec3::ZERO; n],
            orientations: vec![DQuat::IDENTITY; n],
            velocities: vec![DVec3::ZERO; n],
            angular_velocities: vec![DVec3::ZERO; n],
            ..State::default()
        }
    }
}
