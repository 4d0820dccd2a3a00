//! Traction stage (`traction.wgsl`): the base traction summed from the per-particle base
//! and wall forces of the last force evaluation, by a tree of fixed shape (the same bits
//! on every run), in place in `fixed_forces`.

use super::{StageContext, Variant};
use crate::layout::workgroup::REDUCTION_THREADS;

/// One pipeline per pass: pass p adds groups of 256 entries 256^p apart.
pub struct Traction {
    passes: Vec<(u32, wgpu::ComputePipeline)>,
}

impl Traction {
    /// Compiles the passes that reduce `n` particles to one entry (⌈log₂₅₆ n⌉, at least 1).
    pub fn new(ctx: &StageContext, n: u32) -> Traction {
        let module = ctx.module("traction", include_str!("traction.wgsl"));
        let mut passes = Vec::new();
        let mut stride = 1u32;
        loop {
            let v = Variant {
                reduction_stride: stride,
                ..Variant::default()
            };
            passes.push((stride, ctx.pipeline(&module, "sum_fixed_forces", v, false)));
            if stride as u64 * REDUCTION_THREADS as u64 >= n as u64 {
                break;
            }
            stride *= REDUCTION_THREADS;
        }
        Traction { passes }
    }

    /// Sums the base and wall forces of `n` particles into entry 0 of `fixed_forces`.
    pub fn reduce(&self, pass: &mut wgpu::ComputePass, n: u32) {
        for (stride, pipeline) in &self.passes {
            pass.set_pipeline(pipeline);
            pass.dispatch_workgroups(n.div_ceil(stride * REDUCTION_THREADS), 1, 1);
        }
    }

    /// Passes per reduction (for the plan).
    pub fn pass_count(&self) -> usize {
        self.passes.len()
    }
}
