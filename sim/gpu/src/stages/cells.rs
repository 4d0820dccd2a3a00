//! Cell-list stage (`cells.wgsl`): rebuild decision and counting sort of bodies by cell,
//! dispatched indirectly so that steps without a rebuild launch empty grids.

use super::{StageContext, Variant};

/// Byte offsets of the indirect arguments written by `decide`.
const PARTICLES: u64 = 0;
const CELLS: u64 = 12;
const BODIES: u64 = 24;
const ONE: u64 = 36;
const SCAN_BLOCKS: u64 = 48;

/// Bytes of the indirect-argument buffer.
pub const DISPATCH_ARGS_BYTES: u64 = 60;

/// Pipelines of the cell stage.
pub struct Cells {
    decide: wgpu::ComputePipeline,
    clear: wgpu::ComputePipeline,
    count: wgpu::ComputePipeline,
    scan_blocks: wgpu::ComputePipeline,
    scan_block_sums: wgpu::ComputePipeline,
    add_block_offsets: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
}

impl Cells {
    /// Compiles the stage.
    pub fn new(ctx: &StageContext) -> Cells {
        let module = ctx.module("cells", include_str!("cells.wgsl"));
        let v = Variant::default();
        Cells {
            decide: ctx.pipeline(&module, "decide", v, true),
            clear: ctx.pipeline(&module, "clear_cells", v, false),
            count: ctx.pipeline(&module, "count_bodies", v, false),
            scan_blocks: ctx.pipeline(&module, "scan_cell_blocks", v, false),
            scan_block_sums: ctx.pipeline(&module, "scan_block_sums", v, false),
            add_block_offsets: ctx.pipeline(&module, "add_block_offsets", v, false),
            scatter: ctx.pipeline(&module, "scatter_bodies", v, false),
        }
    }

    /// Reads and clears the rebuild request; writes the indirect arguments.
    pub fn decide(&self, pass: &mut wgpu::ComputePass, group1: &wgpu::BindGroup) {
        pass.set_pipeline(&self.decide);
        pass.set_bind_group(1, group1, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }

    /// The counting sort, empty unless `decide` asked for a rebuild.
    pub fn sort(&self, pass: &mut wgpu::ComputePass, args: &wgpu::Buffer) {
        pass.set_pipeline(&self.clear);
        pass.dispatch_workgroups_indirect(args, CELLS);
        pass.set_pipeline(&self.count);
        pass.dispatch_workgroups_indirect(args, BODIES);
        pass.set_pipeline(&self.scan_blocks);
        pass.dispatch_workgroups_indirect(args, SCAN_BLOCKS);
        pass.set_pipeline(&self.scan_block_sums);
        pass.dispatch_workgroups_indirect(args, ONE);
        pass.set_pipeline(&self.add_block_offsets);
        pass.dispatch_workgroups_indirect(args, CELLS);
        pass.set_pipeline(&self.scatter);
        pass.dispatch_workgroups_indirect(args, BODIES);
    }

    /// Offset of the per-particle indirect arguments (for the list build).
    pub fn particle_args() -> u64 {
        PARTICLES
    }
}
