//! Integration stage (`integrate.wgsl`): half kicks, drift, rotation, rebuild flag.

use super::{groups_for, StageContext, Variant};

/// Pipelines of the integration stage.
pub struct Integrate {
    kick_drift_first: wgpu::ComputePipeline,
    kick_drift_closing: wgpu::ComputePipeline,
    kick: wgpu::ComputePipeline,
}

impl Integrate {
    /// Compiles the stage for the context's effects.
    pub fn new(ctx: &StageContext) -> Integrate {
        let module = ctx.module("integrate", include_str!("integrate.wgsl"));
        let closing = Variant {
            close_previous_step: true,
            ..Variant::default()
        };
        Integrate {
            kick_drift_first: ctx.pipeline(&module, "kick_drift", Variant::default(), false),
            kick_drift_closing: ctx.pipeline(&module, "kick_drift", closing, false),
            kick: ctx.pipeline(&module, "kick", Variant::default(), false),
        }
    }

    /// Steps 1–2; with `close_previous`, step 5 of the previous step first (same forces).
    pub fn kick_drift(&self, pass: &mut wgpu::ComputePass, n: u32, close_previous: bool) {
        let p = if close_previous {
            &self.kick_drift_closing
        } else {
            &self.kick_drift_first
        };
        pass.set_pipeline(p);
        pass.dispatch_workgroups(groups_for(n), 1, 1);
    }

    /// Step 5 of the last step of a call.
    pub fn kick(&self, pass: &mut wgpu::ComputePass, n: u32) {
        pass.set_pipeline(&self.kick);
        pass.dispatch_workgroups(groups_for(n), 1, 1);
    }
}
