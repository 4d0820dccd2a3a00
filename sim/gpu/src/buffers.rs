//! Device buffers, one per binding of `layout::binding`, allocated from the plan's effects:
//! a buffer an effect does not need is never created (a 16-byte placeholder is bound).

use chute_model::plan::{BufferInfo, Effects};

use crate::layout::{binding, slot, workgroup, Params, SpeciesGpu};

/// The plan name of the buffer at `binding`.
pub fn name(binding: u32) -> &'static str {
    binding::ALL[binding as usize].plan_name
}

/// The per-call snapshot (restored when a capacity overflowed): the dynamic state.
pub const SNAPSHOT: [u32; 12] = [
    binding::POSITIONS,
    binding::POSITION_RESIDUALS,
    binding::VELOCITIES,
    binding::ORIENTATIONS,
    binding::OMEGAS,
    binding::ANGULAR_MOMENTA,
    binding::FORCES,
    binding::TORQUES,
    binding::NEIGHBOURS,
    binding::NEIGHBOUR_COUNTS,
    binding::SPRINGS,
    binding::WALL_SPRINGS,
];

/// Sizes the buffers depend on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sizes {
    /// Flowing particles.
    pub particles: u64,
    /// Base spheres.
    pub base: u64,
    /// Species.
    pub species: u64,
    /// Cells.
    pub cells: u64,
    /// Neighbour slots per particle.
    pub capacity: u64,
    /// Contact records (0: not allocated yet).
    pub records: u64,
}

/// Bytes of each binding (0 = not allocated) for these effects and sizes.
pub fn byte_sizes(effects: &Effects, s: &Sizes) -> [u64; binding::COUNT as usize] {
    let v4 = 16 * s.particles;
    let bodies = s.particles + s.base;
    let slots = s.particles * s.capacity;
    let rot = effects.rotation;
    let fr = effects.friction;
    let on = |c: bool, b: u64| if c { b } else { 0 };
    [
        size_of::<Params>() as u64,
        size_of::<SpeciesGpu>() as u64 * s.species,
        4 * slot::LEN as u64,
        v4,
        v4,
        on(rot, v4),
        on(rot, v4),
        on(effects.rods, v4),
        v4,
        on(rot, v4),
        if effects.rods { 2 * v4 } else { v4 },
        4 * slots,
        4 * s.particles,
        on(fr, 16 * slots),
        on(fr, 4 * slots),
        on(fr, 4 * s.particles),
        on(fr, 16 * slots),
        on(fr && effects.wall, 2 * v4),
        16 * s.base,
        4 * s.cells,
        4 * (s.cells + 1),
        4 * bodies,
        4 * bodies,
        4 * bodies,
        32 * s.records,
        v4,
        4 * s.cells.div_ceil(workgroup::SCAN_THREADS as u64),
        v4,
    ]
}

/// All buffers of a run.
pub struct Buffers {
    /// By binding; `None` where the plan needs none.
    pub slots: Vec<Option<wgpu::Buffer>>,
    /// Snapshot copies by binding.
    pub snapshot: Vec<Option<wgpu::Buffer>>,
    /// Indirect dispatch arguments (group 1 of the cell stage).
    pub dispatch_args: wgpu::Buffer,
    /// Bound in place of absent buffers.
    placeholders: Vec<wgpu::Buffer>,
    /// Sizes allocated with.
    pub sizes: Sizes,
}

fn storage(
    device: &wgpu::Device,
    label: &str,
    bytes: u64,
    extra: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST
            | extra,
        mapped_at_creation: false,
    })
}

impl Buffers {
    /// Allocates every buffer the effects need.
    pub fn new(device: &wgpu::Device, effects: &Effects, sizes: Sizes) -> Buffers {
        let bytes = byte_sizes(effects, &sizes);
        let mut slots = Vec::new();
        let mut snapshot = Vec::new();
        let mut placeholders = Vec::new();
        for (b, &n) in bytes.iter().enumerate() {
            let b = b as u32;
            let buffer = if n == 0 {
                placeholders.push(storage(
                    device,
                    "placeholder",
                    16,
                    wgpu::BufferUsages::empty(),
                ));
                None
            } else if b == binding::PARAMS {
                Some(device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(name(b)),
                    size: n,
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }))
            } else {
                Some(storage(device, name(b), n, wgpu::BufferUsages::empty()))
            };
            let snap = if buffer.is_some() && SNAPSHOT.contains(&b) {
                Some(storage(
                    device,
                    &format!("snapshot_{}", name(b)),
                    n,
                    wgpu::BufferUsages::empty(),
                ))
            } else {
                None
            };
            slots.push(buffer);
            snapshot.push(snap);
        }
        let dispatch_args = storage(
            device,
            "dispatch_args",
            crate::stages::cells::DISPATCH_ARGS_BYTES,
            wgpu::BufferUsages::INDIRECT,
        );
        Buffers {
            slots,
            snapshot,
            dispatch_args,
            placeholders,
            sizes,
        }
    }

    /// The buffer at `binding`; panics when the plan allocated none (an engine bug).
    pub fn get(&self, binding: u32) -> &wgpu::Buffer {
        self.slots[binding as usize]
            .as_ref()
            .unwrap_or_else(|| panic!("buffer {} is not allocated", name(binding)))
    }

    /// True when `binding` is allocated.
    pub fn has(&self, binding: u32) -> bool {
        self.slots[binding as usize].is_some()
    }

    /// The buffers for the plan, snapshot copies included.
    pub fn infos(&self) -> Vec<BufferInfo> {
        let mut v = Vec::new();
        let named = |prefix: &str, b: usize, buf: &wgpu::Buffer| BufferInfo {
            name: format!("{prefix}{}", name(b as u32)),
            bytes: buf.size(),
        };
        for (b, buf) in self.slots.iter().enumerate() {
            if let Some(buf) = buf {
                v.push(named("", b, buf));
            }
        }
        for (b, buf) in self.snapshot.iter().enumerate() {
            if let Some(buf) = buf {
                v.push(named("snapshot_", b, buf));
            }
        }
        v.push(BufferInfo {
            name: "dispatch_args".into(),
            bytes: self.dispatch_args.size(),
        });
        v
    }

    /// Bind group 0 over every binding (placeholders where absent).
    pub fn bind_group(
        &self,
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
    ) -> wgpu::BindGroup {
        let mut spare = self.placeholders.iter();
        let entries: Vec<wgpu::BindGroupEntry> = self
            .slots
            .iter()
            .enumerate()
            .map(|(b, buf)| {
                let buffer = match buf {
                    Some(buf) => buf,
                    None => spare.next().expect("one placeholder per absent buffer"),
                };
                wgpu::BindGroupEntry {
                    binding: b as u32,
                    resource: buffer.as_entire_binding(),
                }
            })
            .collect();
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("chute-gpu group 0"),
            layout,
            entries: &entries,
        })
    }

    /// Copies the dynamic state into (`to_snapshot`) or out of the snapshot.
    pub fn copy_snapshot(&self, encoder: &mut wgpu::CommandEncoder, to_snapshot: bool) {
        for &b in &SNAPSHOT {
            if let (Some(live), Some(snap)) = (&self.slots[b as usize], &self.snapshot[b as usize])
            {
                if to_snapshot {
                    encoder.copy_buffer_to_buffer(live, 0, snap, 0, live.size());
                } else {
                    encoder.copy_buffer_to_buffer(snap, 0, live, 0, live.size());
                }
            }
        }
    }
}
