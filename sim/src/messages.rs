//! A state as the messages of a run file and back: the particle frame, the contact frame
//! and the checkpoint of a [`State`], and the [`State`] of a checkpoint (the run loop writes
//! them, resume reads a checkpoint back).

use chute_formats::{Checkpoint, ContactFrame, ParticleFrame, TangentialSpring};
use chute_model::engine::ContactRecord;
use chute_model::state::{Spring, State};
use glam::{DQuat, DVec3};

/// A particle frame of `state` (single precision, as the format stores frames).
pub fn particle_frame(state: &State) -> ParticleFrame {
    let v3 = |v: &DVec3| v.as_vec3().to_array();
    ParticleFrame {
        step: state.step,
        time: state.time,
        positions: state.positions.iter().map(v3).collect(),
        orientations: state
            .orientations
            .iter()
            .map(|q| [q.x as f32, q.y as f32, q.z as f32, q.w as f32])
            .collect(),
        velocities: state.velocities.iter().map(v3).collect(),
        angular_velocities: state.angular_velocities.iter().map(v3).collect(),
    }
}

/// A contact frame of `contacts` at `state`'s step.
pub fn contact_frame(state: &State, contacts: &[ContactRecord]) -> ContactFrame {
    ContactFrame {
        step: state.step,
        time: state.time,
        i: contacts.iter().map(|c| c.i).collect(),
        j: contacts.iter().map(|c| c.j).collect(),
        force: contacts
            .iter()
            .map(|c| c.force.as_vec3().to_array())
            .collect(),
        point: contacts
            .iter()
            .map(|c| c.point.as_vec3().to_array())
            .collect(),
    }
}

/// The full state as a checkpoint (f64, springs included).
pub fn checkpoint_of(state: &State, backend: &str) -> Checkpoint {
    Checkpoint {
        step: state.step,
        time: state.time,
        backend: backend.to_string(),
        positions: state.positions.iter().map(|v| v.to_array()).collect(),
        orientations: state
            .orientations
            .iter()
            .map(|q| [q.x, q.y, q.z, q.w])
            .collect(),
        velocities: state.velocities.iter().map(|v| v.to_array()).collect(),
        angular_velocities: state
            .angular_velocities
            .iter()
            .map(|v| v.to_array())
            .collect(),
        tangential_springs: state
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
pub fn state_of(c: &Checkpoint) -> State {
    State {
        step: c.step,
        time: c.time,
        positions: c.positions.iter().map(|&v| DVec3::from_array(v)).collect(),
        orientations: c
            .orientations
            .iter()
            .map(|&[x, y, z, w]| DQuat::from_xyzw(x, y, z, w))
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
