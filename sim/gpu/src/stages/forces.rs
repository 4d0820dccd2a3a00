//! Force stage (`forces.wgsl`): contact forces, torques, springs, guards, records, and
//! each particle's base and wall force for the base traction.

use chute_model::contact::registry;

use super::{groups_for, StageContext, Variant};

/// Pipelines of the force stage: inner steps; the last step of a call (and the evaluation
/// of a state load), which also writes each particle's base and wall force; the same
/// recording contacts.
pub struct Forces {
    inner: wgpu::ComputePipeline,
    last: wgpu::ComputePipeline,
    last_recording: wgpu::ComputePipeline,
}

/// Which force evaluation of a call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evaluation {
    /// A step whose forces the next step's kick consumes: nothing leaves the kernel.
    Inner,
    /// The evaluation whose forces outlast the call: writes the base and wall forces.
    Last,
    /// [`Evaluation::Last`] that also writes contact records.
    LastRecording,
}

impl Forces {
    /// Compiles the stage.
    pub fn new(ctx: &StageContext) -> Forces {
        // The contact law's sub-models (their WGSL beside their f64 force in the model
        // crate), then the stage that calls it.
        let source = format!("{}\n{}", registry::wgsl(), include_str!("forces.wgsl"));
        let module = ctx.module("forces", &source);
        let last = Variant {
            traction: true,
            ..Variant::default()
        };
        let last_recording = Variant {
            record: true,
            ..last
        };
        Forces {
            inner: ctx.pipeline(&module, "contact_forces", Variant::default(), false),
            last: ctx.pipeline(&module, "contact_forces", last, false),
            last_recording: ctx.pipeline(&module, "contact_forces", last_recording, false),
        }
    }

    /// Evaluates forces and torques of `n` particles.
    pub fn evaluate(&self, pass: &mut wgpu::ComputePass, n: u32, evaluation: Evaluation) {
        pass.set_pipeline(match evaluation {
            Evaluation::Inner => &self.inner,
            Evaluation::Last => &self.last,
            Evaluation::LastRecording => &self.last_recording,
        });
        pass.dispatch_workgroups(groups_for(n), 1, 1);
    }
}
