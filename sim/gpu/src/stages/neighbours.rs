//! Neighbour-list stage (`neighbours.wgsl`): sorted per-particle lists from the cells.

use super::{StageContext, Variant};

/// Pipeline of the list build.
pub struct Neighbours {
    build: wgpu::ComputePipeline,
}

impl Neighbours {
    /// Compiles the stage.
    pub fn new(ctx: &StageContext) -> Neighbours {
        let module = ctx.module("neighbours", include_str!("neighbours.wgsl"));
        Neighbours {
            build: ctx.pipeline(&module, "build_lists", Variant::default(), false),
        }
    }

    /// Builds the lists (indirect: empty unless a rebuild was decided).
    pub fn build(&self, pass: &mut wgpu::ComputePass, args: &wgpu::Buffer) {
        pass.set_pipeline(&self.build);
        pass.dispatch_workgroups_indirect(args, super::cells::Cells::particle_args());
    }
}
