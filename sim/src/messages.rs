//! A state as the messages of a run file: the particle frame and the contact frame of a
//! [`State`] (the run loop writes them; a checkpoint and back are
//! [`State::to_checkpoint`] and [`State::from_checkpoint`]).

use chute_formats::{ContactFrame, ParticleFrame};
use chute_model::engine::ContactRecord;
use chute_model::state::State;
use glam::DVec3;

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
