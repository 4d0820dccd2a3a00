//! Force stage (`forces.wgsl`): contact forces, torques, springs, guards, records.

use super::{groups_for, StageContext, Variant};

/// Pipelines of the force stage: plain, and recording contacts.
pub struct Forces {
    plain: wgpu::ComputePipeline,
    recording: wgpu::ComputePipeline,
}

impl Forces {
    /// Compiles the stage.
    pub fn new(ctx: &StageContext) -> Forces {
        let module = ctx.module("forces", include_str!("forces.wgsl"));
        let rec = Variant {
            record: true,
            ..Variant::default()
        };
        Forces {
            plain: ctx.pipeline(&module, "contact_forces", Variant::default(), false),
            recording: ctx.pipeline(&module, "contact_forces", rec, false),
        }
    }

    /// Evaluates forces and torques of `n` particles.
    pub fn evaluate(&self, pass: &mut wgpu::ComputePass, n: u32, record: bool) {
        pass.set_pipeline(if record { &self.recording } else { &self.plain });
        pass.dispatch_workgroups(groups_for(n), 1, 1);
    }
}
