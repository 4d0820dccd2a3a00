//! The step pipeline: the order of the stage dispatches of one time step (engine.rs), and
//! the encoding of many steps into few submissions.

use chute_model::contact::registry;
use chute_model::plan::Effects;

use crate::stages::cells::Cells;
use crate::stages::forces::{Evaluation, Forces};
use crate::stages::integrate::Integrate;
use crate::stages::neighbours::Neighbours;
use crate::stages::traction::Traction;
use crate::stages::StageContext;
use crate::timing::StageClock;

/// Steps encoded per command buffer: enough to keep the queue busy without a CPU round
/// trip, few enough to bound the size of one command buffer (10 dispatches a step, 7 of them
/// indirect and empty unless the step rebuilds).
pub const STEPS_PER_SUBMISSION: u64 = 256;

/// Steps `first..first + count` of a call of `total` steps.
#[derive(Debug, Clone, Copy)]
pub struct StepRange {
    /// First step of this submission (0-based within the call).
    pub first: u64,
    /// Steps in this submission.
    pub count: u64,
    /// Steps in the call.
    pub total: u64,
    /// Record contacts in the last step of the call.
    pub record_last: bool,
}

/// Every compiled stage of a run.
pub struct StepPipeline {
    integrate: Integrate,
    cells: Cells,
    neighbours: Neighbours,
    forces: Forces,
    traction: Traction,
}

/// Bind groups and the indirect-argument buffer a step needs.
pub struct Bindings<'a> {
    /// Group 0 (particle buffers).
    pub group0: &'a wgpu::BindGroup,
    /// Group 1 (indirect arguments, for `decide`).
    pub group1: &'a wgpu::BindGroup,
    /// The indirect-argument buffer.
    pub dispatch_args: &'a wgpu::Buffer,
    /// Timestamps after each stage (`GpuEngine::stage_times` only).
    pub clock: Option<&'a StageClock>,
}

impl Bindings<'_> {
    /// Marks the end of `stage` on the clock, if any.
    fn mark(&self, pass: &mut wgpu::ComputePass, stage: &'static str) {
        if let Some(clock) = self.clock {
            clock.mark(pass, stage);
        }
    }

    /// Marks the start of a pass on the clock, if any.
    fn start(&self, pass: &mut wgpu::ComputePass) {
        if let Some(clock) = self.clock {
            clock.start(pass);
        }
    }
}

impl StepPipeline {
    /// Compiles every stage for `n` particles.
    pub fn new(ctx: &StageContext, n: u32) -> StepPipeline {
        StepPipeline {
            integrate: Integrate::new(ctx),
            cells: Cells::new(ctx),
            neighbours: Neighbours::new(ctx),
            forces: Forces::new(ctx),
            traction: Traction::new(ctx, n),
        }
    }

    /// Kernel names run per step, in order, for the plan.
    pub fn stage_names(&self, effects: &Effects) -> Vec<String> {
        let mut v = vec![
            "integrate::kick_drift (closing kick of the previous step fused)".to_string(),
            "cells::decide".into(),
            "cells::clear_cells (indirect, on rebuild)".into(),
            "cells::count_bodies (indirect, on rebuild)".into(),
            "cells::scan_cell_blocks (indirect, on rebuild)".into(),
            "cells::scan_block_sums (indirect, on rebuild)".into(),
            "cells::add_block_offsets (indirect, on rebuild)".into(),
            "cells::scatter_bodies (indirect, on rebuild)".into(),
            "neighbours::build_lists (indirect, on rebuild)".into(),
        ];
        let mut forces = format!("forces::contact_forces [{}", registry::description(effects));
        if effects.rods {
            forces.push_str(", segment-segment");
        }
        if effects.wall {
            forces.push_str(", wall");
        }
        forces.push(']');
        v.push(forces);
        v.push(
            "forces::contact_forces also writes each particle's base and wall force (last step of a call)"
                .into(),
        );
        v.push(format!(
            "traction::sum_fixed_forces ({} passes, last step of a call)",
            self.traction.pass_count()
        ));
        v.push("integrate::kick (last step of a call)".into());
        v
    }

    /// The force evaluation whose forces outlast the call, and the base traction of it.
    fn evaluate_last(
        &self,
        pass: &mut wgpu::ComputePass,
        n: u32,
        evaluation: Evaluation,
        b: &Bindings,
    ) {
        self.forces.evaluate(pass, n, evaluation);
        b.mark(pass, "forces (last step)");
        self.traction.reduce(pass, n);
        b.mark(pass, "traction");
    }

    /// A neighbour rebuild (if requested) and a force evaluation, without integration:
    /// the forces of the current configuration that the first kick needs.
    pub fn encode_forces_only(&self, pass: &mut wgpu::ComputePass, n: u32, b: &Bindings) {
        pass.set_bind_group(0, b.group0, &[]);
        b.start(pass);
        self.rebuild_if_requested(pass, b);
        self.evaluate_last(pass, n, Evaluation::Last, b);
    }

    fn rebuild_if_requested(&self, pass: &mut wgpu::ComputePass, b: &Bindings) {
        self.cells.decide(pass, b.group1);
        b.mark(pass, "decide");
        self.cells.sort(pass, b.dispatch_args);
        b.mark(pass, "cell list");
        self.neighbours.build(pass, b.dispatch_args);
        b.mark(pass, "neighbour list");
    }

    /// Encodes the steps of `range`; the closing half kick of each step is fused into the
    /// next step's kick, and the last one of the call stands alone.
    pub fn encode_steps(
        &self,
        pass: &mut wgpu::ComputePass,
        n: u32,
        range: StepRange,
        b: &Bindings,
    ) {
        pass.set_bind_group(0, b.group0, &[]);
        b.start(pass);
        let last = range.total - 1;
        for s in range.first..range.first + range.count {
            self.integrate.kick_drift(pass, n, s > 0);
            b.mark(pass, "kick_drift");
            self.rebuild_if_requested(pass, b);
            pass.set_bind_group(0, b.group0, &[]);
            if s != last {
                self.forces.evaluate(pass, n, Evaluation::Inner);
                b.mark(pass, "forces");
                continue;
            }
            let evaluation = if range.record_last {
                Evaluation::LastRecording
            } else {
                Evaluation::Last
            };
            self.evaluate_last(pass, n, evaluation, b);
            self.integrate.kick(pass, n);
            b.mark(pass, "kick");
        }
    }
}
