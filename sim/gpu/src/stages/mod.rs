//! GPU stages: each `stage.rs` compiles its `stage.wgsl` (after `layout::prelude` and
//! `common.wgsl`) into pipelines specialised by the scene's effects, and encodes its
//! dispatches.

pub mod cells;
pub mod forces;
pub mod integrate;
pub mod neighbours;
pub mod traction;

use chute_model::plan::Effects;

use crate::layout::{self, binding};
use crate::wgsl::Access;

pub use crate::layout::WORKGROUP_SIZE;

const COMMON: &str = include_str!("common.wgsl");

/// What every stage compiles against.
pub struct StageContext<'a> {
    /// The device.
    pub device: &'a wgpu::Device,
    /// Layout of group 0 (all particle buffers).
    pub group0: &'a wgpu::BindGroupLayout,
    /// Layout of group 1 (indirect arguments, written by `cells::decide` only).
    pub group1: &'a wgpu::BindGroupLayout,
    /// Effects the pipelines are specialised for.
    pub effects: Effects,
}

/// Specialisation switches beyond the scene's effects.
#[derive(Debug, Clone, Copy, Default)]
pub struct Variant {
    /// Write contact records.
    pub record: bool,
    /// Start with the closing half kick of the previous step.
    pub close_previous_step: bool,
    /// Write each particle's base and wall force (for the base traction).
    pub traction: bool,
    /// Stride of one pass of the traction reduction (0 outside that stage: taken as 1).
    pub reduction_stride: u32,
}

impl StageContext<'_> {
    /// Compiles the generated prelude + `common.wgsl` + `source`.
    pub fn module(&self, label: &str, source: &str) -> wgpu::ShaderModule {
        let code = format!("{}\n{COMMON}\n{source}", layout::prelude());
        self.device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(code.into()),
            })
    }

    /// A compute pipeline for `entry`, with the override constants of the effects.
    pub fn pipeline(
        &self,
        module: &wgpu::ShaderModule,
        entry: &str,
        variant: Variant,
        with_group1: bool,
    ) -> wgpu::ComputePipeline {
        let e = &self.effects;
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let constants = [
            ("FRICTION", flag(e.friction)),
            ("RODS", flag(e.rods)),
            ("ROTATION", flag(e.rotation)),
            ("DAMPING", flag(e.damping)),
            ("WALL", flag(e.wall)),
            ("RECORD", flag(variant.record)),
            ("CLOSE_PREVIOUS_STEP", flag(variant.close_previous_step)),
            ("TRACTION", flag(variant.traction)),
            ("REDUCTION_STRIDE", variant.reduction_stride.max(1) as f64),
        ];
        let groups: Vec<Option<&wgpu::BindGroupLayout>> = if with_group1 {
            vec![Some(self.group0), Some(self.group1)]
        } else {
            vec![Some(self.group0)]
        };
        let layout = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(entry),
                bind_group_layouts: &groups,
                immediate_size: 0,
            });
        self.device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&layout),
                module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            })
    }
}

/// Layout of group 0, from the access of each binding in `layout::binding`.
pub fn group0_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    let entries: Vec<wgpu::BindGroupLayoutEntry> = binding::ALL
        .iter()
        .map(|b| {
            let ty = match b.access {
                Access::Uniform => wgpu::BufferBindingType::Uniform,
                Access::Read => wgpu::BufferBindingType::Storage { read_only: true },
                Access::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
            };
            storage_entry(b.index, ty)
        })
        .collect();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("chute-gpu group 0"),
        entries: &entries,
    })
}

/// Layout of group 1: the indirect dispatch arguments.
pub fn group1_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("chute-gpu group 1"),
        entries: &[storage_entry(
            0,
            wgpu::BufferBindingType::Storage { read_only: false },
        )],
    })
}

fn storage_entry(b: u32, ty: wgpu::BufferBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding: b,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// Workgroups covering `n` threads.
pub fn groups_for(n: u32) -> u32 {
    n.div_ceil(WORKGROUP_SIZE)
}
