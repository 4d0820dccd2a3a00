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

impl From<&Spring> for TangentialSpring {
    fn from(s: &Spring) -> TangentialSpring {
        TangentialSpring {
            i: s.i,
            j: s.j,
            xi: s.xi.to_array(),
        }
    }
}

impl From<&TangentialSpring> for Spring {
    fn from(s: &TangentialSpring) -> Spring {
        Spring {
            i: s.i,
            j: s.j,
            xi: DVec3::from_array(s.xi),
        }
    }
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
        let arrays = |v: &[DVec3]| v.iter().map(|v| v.to_array()).collect();
        Checkpoint {
            step: self.step,
            time: self.time,
            backend: backend.to_string(),
            positions: arrays(&self.positions),
            orientations: self.orientations.iter().map(|q| q.to_array()).collect(),
            velocities: arrays(&self.velocities),
            angular_velocities: arrays(&self.angular_velocities),
            tangential_springs: self.springs.iter().map(TangentialSpring::from).collect(),
            engine_state: Vec::new(),
        }
    }

    /// The state stored in a checkpoint.
    pub fn from_checkpoint(c: &Checkpoint) -> State {
        let vectors = |v: &[[f64; 3]]| v.iter().map(|&v| DVec3::from_array(v)).collect();
        State {
            step: c.step,
            time: c.time,
            positions: vectors(&c.positions),
            orientations: c
                .orientations
                .iter()
                .map(|&q| DQuat::from_array(q))
                .collect(),
            velocities: vectors(&c.velocities),
            angular_velocities: vectors(&c.angular_velocities),
            springs: c.tangential_springs.iter().map(Spring::from).collect(),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A state survives the checkpoint and back exactly (every field, springs included).
    #[test]
    fn checkpoint_round_trip_is_exact() {
        let mut state = State::at_rest(2);
        state.step = 17;
        state.time = 0.1 + 0.2;
        state.positions[1] = DVec3::new(1.0 / 3.0, -2.5e-17, 7.0);
        state.orientations[0] = DQuat::from_rotation_z(0.3);
        state.velocities[1] = DVec3::new(-1e300, 5e-324, 0.0);
        state.angular_velocities[0] = DVec3::new(0.0, -0.0, 1.0);
        state.springs.push(Spring {
            i: 1,
            j: 0x8000_0003,
            xi: DVec3::new(1e-9, 0.0, -3.0),
        });
        let c = state.to_checkpoint("cpu");
        assert_eq!(c.backend, "cpu");
        assert_eq!(State::from_checkpoint(&c), state);
    }
}
