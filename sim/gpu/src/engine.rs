//! `GpuEngine`: the `Engine` implementation over the stages and buffers.

use bytemuck::{Pod, Zeroable};
use chute_formats::Partner;
use chute_model::engine::{ContactRecord, Engine, EngineError};
use chute_model::plan::{Effects, Plan};
use chute_model::scene::Scene;
use chute_model::state::{Spring, State};
use glam::{DQuat, DVec3, Vec4};

use crate::buffers::{Buffers, Sizes};
use crate::device::Gpu;
use crate::layout::{self, binding, blowup, slot, Grid, LawConstants, Params, SpeciesGpu};
use crate::pipeline::{Bindings, StepPipeline, StepRange, STEPS_PER_SUBMISSION};
use crate::stages::{self, StageContext};
use crate::timing::StageClock;

mod stage_times;

/// The wgpu DEM engine (f32 storage, WGSL compute; see the crate documentation).
pub struct GpuEngine {
    gpu: Gpu,
    scene: Scene,
    effects: Effects,
    grid: Grid,
    group0_layout: wgpu::BindGroupLayout,
    group1_layout: wgpu::BindGroupLayout,
    pipeline: StepPipeline,
    buffers: Buffers,
    group0: wgpu::BindGroup,
    group1: wgpu::BindGroup,
    plan: Plan,
    step: u64,
    time: f64,
    /// Orientations and angular velocities when the plan integrates no rotation: they stay
    /// what `set_state` gave.
    fixed_orientations: Vec<DQuat>,
    fixed_omegas: Vec<DVec3>,
    max_overlap: f64,
    /// Records written by the last `step(_, true)` (0 after any other call).
    record_count: u32,
    /// Neighbour-list builds so far (read back at the end of each `step`).
    rebuilds: u32,
    /// Why the last `set_state` could not load (a capacity beyond the device); returned
    /// by the next `step`.
    pending: Option<EngineError>,
    /// Timestamps after each stage while `stage_times` runs; `None` otherwise.
    clock: Option<StageClock>,
}

/// Capacity growth factor and margin once a build needed more slots than allocated.
fn grown_capacity(needed: u32) -> u32 {
    (needed + needed / 4 + 4).next_multiple_of(4)
}

/// Neighbour slots per particle for a dense packing (solid fraction 0.65) of the smallest
/// species: the mean count of cores within r_i + r_j + skin, from Onsager's isotropic
/// excluded volume V = 32π/3 a³ + 8π a² L_c + π a L_c² with a = r + skin/2, plus 30 % and
/// 8 slots of margin; overflow grows it at run time.
fn estimated_capacity(scene: &Scene) -> u32 {
    let a = scene
        .physics
        .shapes
        .iter()
        .map(|s| s.radius)
        .fold(0.0, f64::max)
        + 0.5 * scene.physics.skin;
    let lc = scene
        .physics
        .shapes
        .iter()
        .map(|s| s.core_length)
        .fold(0.0, f64::max);
    let pi = std::f64::consts::PI;
    let excluded = 32.0 * pi / 3.0 * a.powi(3) + 8.0 * pi * a * a * lc + pi * a * lc * lc;
    let v_min = scene
        .physics
        .shapes
        .iter()
        .map(|s| s.mass() / s.density)
        .fold(f64::INFINITY, f64::min);
    let n = (1.3 * 0.65 * excluded / v_min).ceil() as u32 + 8;
    n.clamp(16, 256).next_multiple_of(4)
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Record {
    force: [f32; 3],
    i: u32,
    point: [f32; 3],
    j: u32,
}

impl GpuEngine {
    /// Opens the device and uploads `scene` (blocking); `EngineError::Device` when no
    /// adapter exists.
    pub fn new(scene: &Scene) -> Result<GpuEngine, EngineError> {
        Self::with_capacity(scene, estimated_capacity(scene))
    }

    /// As [`GpuEngine::with_capacity`], with the contact-record buffer allocated at
    /// `records` slots from the start (it still grows on overflow); for tests.
    pub fn with_capacities(
        scene: &Scene,
        capacity: u32,
        records: u64,
    ) -> Result<GpuEngine, EngineError> {
        let mut engine = Self::with_capacity(scene, capacity)?;
        engine.reallocate(capacity, records.max(1))?;
        Ok(engine)
    }

    /// As [`GpuEngine::new`] with an initial neighbour capacity per particle (it still
    /// grows on overflow); for tests and benchmarks.
    pub fn with_capacity(scene: &Scene, capacity: u32) -> Result<GpuEngine, EngineError> {
        let effects = Effects::of(scene);
        let grid = layout::grid_for(scene)?;
        let bodies = (scene.len() + scene.base.len()) as u64;
        if bodies > layout::MAX_THREADS_PER_DISPATCH {
            return Err(EngineError::Capacity(format!(
                "{} particles and {} base spheres exceed the {} threads of one dispatch of \
                 the GPU engine",
                scene.len(),
                scene.base.len(),
                layout::MAX_THREADS_PER_DISPATCH
            )));
        }
        if scene.len() as u64 * capacity as u64 > 1 << 31 {
            return Err(EngineError::Capacity(format!(
                "{} particles × {capacity} neighbour slots exceed the u32 indexing of the GPU engine",
                scene.len()
            )));
        }
        let gpu = Gpu::open()?;
        let group0_layout = stages::group0_layout(&gpu.device);
        let group1_layout = stages::group1_layout(&gpu.device);
        let ctx = StageContext {
            device: &gpu.device,
            group0: &group0_layout,
            group1: &group1_layout,
            effects,
        };
        let pipeline = StepPipeline::new(&ctx, scene.len() as u32);
        let sizes = Sizes {
            particles: scene.len() as u64,
            base: scene.base.len() as u64,
            species: scene.physics.shapes.len() as u64,
            cells: grid.cell_count() as u64,
            capacity: capacity as u64,
            records: 0,
        };
        let buffers = Self::allocate(&gpu, &effects, sizes)?;
        let (group0, group1) = Self::bind(&gpu, &buffers, &group0_layout, &group1_layout);
        let plan = Plan {
            backend: "gpu".into(),
            effects,
            buffers: buffers.infos(),
            contact_time: scene.physics.contact_time(),
            dt: scene.physics.dt,
            stages: pipeline.stage_names(&effects),
        };
        let mut engine = GpuEngine {
            gpu,
            scene: scene.clone(),
            effects,
            grid,
            group0_layout,
            group1_layout,
            pipeline,
            buffers,
            group0,
            group1,
            plan,
            step: 0,
            time: 0.0,
            fixed_orientations: Vec::new(),
            fixed_omegas: Vec::new(),
            max_overlap: 0.0,
            record_count: 0,
            rebuilds: 0,
            pending: None,
            clock: None,
        };
        engine.upload_constants();
        engine.set_state(&scene.initial);
        if let Some(e) = engine.pending.take() {
            return Err(e);
        }
        engine.check_device()?;
        Ok(engine)
    }

    /// The adapter the engine runs on.
    pub fn device_description(&self) -> &str {
        &self.gpu.description
    }

    /// Neighbour-list builds since the engine was created, as of the last `step`.
    pub fn rebuild_count(&self) -> u32 {
        self.rebuilds
    }

    /// Neighbour slots per particle currently allocated.
    pub fn neighbour_capacity(&self) -> u32 {
        self.buffers.sizes.capacity as u32
    }

    /// Buffers for `sizes`, or a capacity error naming the buffer beyond the device limit.
    fn allocate(gpu: &Gpu, effects: &Effects, sizes: Sizes) -> Result<Buffers, EngineError> {
        let limit = gpu.device.limits().max_storage_buffer_binding_size;
        let bytes = crate::buffers::byte_sizes(effects, &sizes);
        if let Some((b, &n)) = bytes.iter().enumerate().find(|(_, &n)| n > limit) {
            return Err(EngineError::Capacity(format!(
                "buffer {} needs {n} bytes, above the device's storage binding limit of {limit} \
                 ({} particles, {} neighbour slots each): use fewer particles per device",
                crate::buffers::name(b as u32),
                sizes.particles,
                sizes.capacity
            )));
        }
        Ok(Buffers::new(&gpu.device, effects, sizes))
    }

    fn bind(
        gpu: &Gpu,
        buffers: &Buffers,
        l0: &wgpu::BindGroupLayout,
        l1: &wgpu::BindGroupLayout,
    ) -> (wgpu::BindGroup, wgpu::BindGroup) {
        let g0 = buffers.bind_group(&gpu.device, l0);
        let g1 = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("chute-gpu group 1"),
            layout: l1,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: buffers.dispatch_args.as_entire_binding(),
            }],
        });
        (g0, g1)
    }

    fn rebind(&mut self) {
        let (g0, g1) = Self::bind(
            &self.gpu,
            &self.buffers,
            &self.group0_layout,
            &self.group1_layout,
        );
        self.group0 = g0;
        self.group1 = g1;
        self.plan.buffers = self.buffers.infos();
    }

    fn check_device(&self) -> Result<(), EngineError> {
        self.gpu.take_error()
    }

    fn params(&self) -> Params {
        let s = &self.scene.physics;
        let g = &self.grid;
        let f = |v: f64| v as f32;
        Params {
            box_size: s.box_size.as_vec3().to_array(),
            one: 1.0,
            gravity: s.gravity.as_vec3().to_array(),
            dt: f(s.dt),
            cells: g.cells,
            n_cells: g.cell_count(),
            periodic: s.periodic.map(u32::from),
            cell_origin: g.origin,
            cell_inv: g.inv_size,
            stencil_lo: g.stencil.map(|(lo, _)| lo),
            stencil_hi: g.stencil.map(|(_, hi)| hi),
            law: LawConstants::of(&s.contact),
            skin: f(s.skin),
            overlap_stop: f(s.overlap_stop),
            wall_y: f(s.wall_y.unwrap_or(0.0)),
            n_particles: self.scene.len() as u32,
            n_base: self.scene.base.len() as u32,
            capacity: self.buffers.sizes.capacity as u32,
            record_capacity: self.buffers.sizes.records as u32,
            ..Params::zeroed()
        }
    }

    fn write<T: Pod>(&self, b: u32, data: &[T]) {
        if !data.is_empty() {
            self.gpu
                .queue
                .write_buffer(self.buffers.get(b), 0, bytemuck::cast_slice(data));
        }
    }

    fn write_control(&self, first: usize, values: &[u32]) {
        self.gpu.queue.write_buffer(
            self.buffers.get(binding::CONTROL),
            4 * first as u64,
            bytemuck::cast_slice(values),
        );
    }

    fn upload_constants(&self) {
        self.write(binding::PARAMS, &[self.params()]);
        let species: Vec<SpeciesGpu> = self
            .scene
            .physics
            .shapes
            .iter()
            .map(|s| SpeciesGpu {
                radius: s.radius as f32,
                half_core: (0.5 * s.core_length) as f32,
                mass: s.mass() as f32,
                inv_mass: (1.0 / s.mass()) as f32,
                inv_inertia_parallel: (1.0 / s.inertia_parallel()) as f32,
                inv_inertia_perpendicular: (1.0 / s.inertia_perpendicular()) as f32,
                bounding_radius: (0.5 * s.core_length + s.radius) as f32,
                pad: 0.0,
            })
            .collect();
        self.write(binding::SPECIES, &species);
        if !self.scene.base.is_empty() {
            let base: Vec<Vec4> = self
                .scene
                .base
                .iter()
                .map(|b| b.centre.as_vec3().extend(b.radius as f32))
                .collect();
            self.write(binding::BASE_SPHERES, &base);
        }
        let mut control = [0u32; slot::LEN];
        control[slot::BLOWUP_STEP] = u32::MAX;
        control[slot::BLOWUP_PARTICLE] = u32::MAX;
        control[slot::STRETCH_SPRINGS] = 1;
        self.write_control(0, &control);
    }

    /// Reads a buffer back (blocking).
    fn read(&self, b: u32) -> Vec<u8> {
        let src = self.buffers.get(b);
        self.read_buffer(src, src.size())
    }

    /// Reads the first `size` bytes of `src` back (blocking).
    fn read_buffer(&self, src: &wgpu::Buffer, size: u64) -> Vec<u8> {
        let device = &self.gpu.device;
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
        self.gpu.queue.submit([enc.finish()]);
        staging.map_async(wgpu::MapMode::Read, .., |r| {
            r.expect("mapping a readback buffer failed");
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device lost while reading back");
        let data = staging
            .get_mapped_range(..)
            .expect("mapped readback")
            .to_vec();
        staging.unmap();
        data
    }

    fn read_vec4(&self, b: u32) -> Vec<Vec4> {
        bytemuck::pod_collect_to_vec(&self.read(b))
    }

    fn read_u32(&self, b: u32) -> Vec<u32> {
        bytemuck::pod_collect_to_vec(&self.read(b))
    }

    fn n(&self) -> usize {
        self.scene.len()
    }

    /// Writes neighbour rows with their springs (canonical: the spring on the lower index
    /// of a particle pair), then asks for a rebuild so the next build carries them over.
    fn write_rows(&self, rows: &[Vec<(u32, Vec4)>]) {
        let cap = self.buffers.sizes.capacity as usize;
        let mut list = vec![0u32; self.n() * cap];
        let mut counts = vec![0u32; self.n()];
        let mut springs = vec![
            Vec4::ZERO;
            if self.effects.friction {
                self.n() * cap
            } else {
                0
            }
        ];
        let n = self.n();
        for (i, row) in rows.iter().enumerate() {
            counts[i] = row.len() as u32;
            for (k, &(j, xi)) in row.iter().enumerate() {
                // Slot-major layout (see `slot_of` in common.wgsl).
                list[k * n + i] = j;
                if self.effects.friction {
                    springs[k * n + i] = xi;
                }
            }
        }
        self.write(binding::NEIGHBOURS, &list);
        self.write(binding::NEIGHBOUR_COUNTS, &counts);
        if self.effects.friction {
            self.write(binding::SPRINGS, &springs);
        }
        self.write_control(slot::REBUILD_REQUEST, &[1]);
    }

    /// The rows (partner, spring) of the current lists.
    fn read_rows(&self) -> Vec<Vec<(u32, Vec4)>> {
        let list = self.read_u32(binding::NEIGHBOURS);
        let counts = self.read_u32(binding::NEIGHBOUR_COUNTS);
        let springs = if self.effects.friction {
            self.read_vec4(binding::SPRINGS)
        } else {
            Vec::new()
        };
        let n = self.n();
        (0..n)
            .map(|i| {
                (0..counts[i] as usize)
                    .map(|k| {
                        let slot = k * n + i;
                        (list[slot], springs.get(slot).copied().unwrap_or(Vec4::ZERO))
                    })
                    .collect()
            })
            .collect()
    }

    /// Reallocates with `capacity` neighbour slots (and `records` record slots), keeping
    /// the particle data on the device and moving the rows over.
    fn reallocate(&mut self, capacity: u32, records: u64) -> Result<(), EngineError> {
        let rows = self.read_rows();
        let sizes = Sizes {
            capacity: capacity as u64,
            records,
            ..self.buffers.sizes
        };
        let fresh = Self::allocate(&self.gpu, &self.effects, sizes)?;
        let old = std::mem::replace(&mut self.buffers, fresh);
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        for b in 0..binding::COUNT {
            let keep = !matches!(
                b,
                binding::NEIGHBOURS
                    | binding::NEIGHBOUR_COUNTS
                    | binding::SPRINGS
                    | binding::NEIGHBOURS_PREVIOUS
                    | binding::NEIGHBOUR_COUNTS_PREVIOUS
                    | binding::SPRINGS_PREVIOUS
                    | binding::RECORDS
                    | binding::PARAMS
            );
            if let (true, Some(from), Some(to)) = (
                keep,
                &old.slots[b as usize],
                &self.buffers.slots[b as usize],
            ) {
                enc.copy_buffer_to_buffer(from, 0, to, 0, from.size());
            }
        }
        self.gpu.queue.submit([enc.finish()]);
        self.write(binding::PARAMS, &[self.params()]);
        self.write_rows(&rows);
        self.rebind();
        Ok(())
    }

    fn bindings(&self) -> Bindings<'_> {
        Bindings {
            group0: &self.group0,
            group1: &self.group1,
            dispatch_args: &self.buffers.dispatch_args,
            clock: self.clock.as_ref(),
        }
    }

    fn encode_and_submit(&self, n: u64, record_last: bool) -> Result<(), EngineError> {
        let np = self.n() as u32;
        let mut first = 0;
        let mut snapshot_taken = false;
        while first < n {
            let count = STEPS_PER_SUBMISSION.min(n - first);
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            if !snapshot_taken {
                self.buffers.copy_snapshot(&mut enc, true);
                snapshot_taken = true;
            }
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("steps"),
                    timestamp_writes: None,
                });
                let range = StepRange {
                    first,
                    count,
                    total: n,
                    record_last,
                };
                self.pipeline
                    .encode_steps(&mut pass, np, range, &self.bindings());
            }
            self.gpu.queue.submit([enc.finish()]);
            // Non-blocking: lets wgpu retire finished submissions of a long call.
            self.gpu
                .device
                .poll(wgpu::PollType::Poll)
                .map_err(|e| EngineError::Device(format!("device lost: {e}")))?;
            first += count;
        }
        Ok(())
    }

    fn restore_snapshot(&self) {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        self.buffers.copy_snapshot(&mut enc, false);
        self.gpu.queue.submit([enc.finish()]);
    }

    /// Uploads `state` and evaluates its forces; returns the neighbour count the initial
    /// build needed (above the capacity, the caller grows and loads again).
    fn load_state(&mut self, state: &State) -> Result<u32, EngineError> {
        let n = self.n();
        self.step = state.step;
        self.time = state.time;
        let positions: Vec<Vec4> = (0..n)
            .map(|i| {
                state.positions[i]
                    .as_vec3()
                    .extend(f32::from_bits(self.scene.particle_shape[i] as u32))
            })
            .collect();
        let residuals: Vec<Vec4> = (0..n)
            .map(|i| {
                (state.positions[i] - positions[i].truncate().as_dvec3())
                    .as_vec3()
                    .extend(0.0)
            })
            .collect();
        self.write(binding::POSITIONS, &positions);
        self.write(binding::POSITION_RESIDUALS, &residuals);
        self.write(binding::VELOCITIES, &padded(&state.velocities));
        if self.effects.rotation {
            let q: Vec<Vec4> = state
                .orientations
                .iter()
                .map(|q| Vec4::from(q.normalize().as_quat()))
                .collect();
            self.write(binding::ORIENTATIONS, &q);
            self.write(binding::OMEGAS, &padded(&state.angular_velocities));
            if self.effects.rods {
                let l: Vec<Vec4> = (0..n)
                    .map(|i| {
                        let q = state.orientations[i].normalize();
                        let l = self
                            .scene
                            .shape_of(i)
                            .angular_momentum(q, state.angular_velocities[i]);
                        l.as_vec3().extend(0.0)
                    })
                    .collect();
                self.write(binding::ANGULAR_MOMENTA, &l);
            }
        } else {
            self.fixed_orientations = state.orientations.clone();
            self.fixed_omegas = state.angular_velocities.clone();
        }
        let mut rows: Vec<Vec<(u32, Vec4)>> = vec![Vec::new(); n];
        let mut wall = vec![Vec4::ZERO; 2 * n];
        if self.effects.friction {
            for s in &state.springs {
                let xi = s.xi.as_vec3().extend(0.0);
                let i = s.i as usize;
                match Partner::decode(s.j) {
                    Partner::Wall(end) => wall[2 * i + end as usize] = xi,
                    Partner::Base(b) => rows[i].push((n as u32 + b, xi)),
                    Partner::Particle(j) => {
                        // Both rows of the pair hold the spring, in its canonical
                        // orientation: a state may list a pair once (the CPU engine's) or
                        // from both sides (this engine's).
                        let canonical = if s.i < j { xi } else { -xi };
                        rows[i].push((j, canonical));
                        rows[j as usize].push((s.i, canonical));
                    }
                }
            }
            for row in &mut rows {
                row.sort_by_key(|&(j, _)| j);
                row.dedup_by_key(|&mut (j, _)| j);
            }
            let longest = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
            if longest > self.neighbour_capacity() {
                let records = self.buffers.sizes.records;
                self.reallocate(grown_capacity(longest), records)?;
            }
            if self.effects.wall {
                self.write(binding::WALL_SPRINGS, &wall);
            }
        }
        self.write_control(slot::NEIGHBOURS_NEEDED, &[0]);
        self.write_rows(&rows);
        // Forces of this configuration for the first kick; springs are not stretched (as in
        // the CPU engine), so a resumed run does not stretch them twice.
        self.write_control(slot::STRETCH_SPRINGS, &[0]);
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("initial forces"),
                timestamp_writes: None,
            });
            self.pipeline
                .encode_forces_only(&mut pass, n as u32, &self.bindings());
        }
        self.gpu.queue.submit([enc.finish()]);
        self.write_control(slot::STRETCH_SPRINGS, &[1]);
        self.record_count = 0;
        Ok(self.read_u32(binding::CONTROL)[slot::NEIGHBOURS_NEEDED])
    }
}

impl Engine for GpuEngine {
    fn backend(&self) -> &'static str {
        "gpu"
    }

    fn step(&mut self, n: u64, record_last: bool) -> Result<(), EngineError> {
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        self.record_count = 0;
        if n == 0 {
            return Ok(());
        }
        if record_last && self.buffers.sizes.records == 0 {
            let records = 4 * self.n() as u64 + 64;
            self.reallocate(self.neighbour_capacity(), records)?;
        }
        loop {
            self.write_control(slot::BLOWUP_STEP, &[u32::MAX, u32::MAX, 0, 0, 0, 0, 0]);
            self.encode_and_submit(n, record_last)?;
            self.check_device()?;
            let control = self.read_u32(binding::CONTROL);
            let needed = control[slot::NEIGHBOURS_NEEDED];
            self.rebuilds = control[slot::REBUILD_COUNT];
            let records = control[slot::RECORD_COUNT] as u64;
            let cap = self.neighbour_capacity();
            if needed > cap || (record_last && records > self.buffers.sizes.records) {
                // A list or the record buffer was too short somewhere in this call: go
                // back to its start, grow, and run it again (deterministic, so the redo
                // gives the trajectory an unbounded buffer would have).
                self.restore_snapshot();
                let new_cap = if needed > cap {
                    grown_capacity(needed)
                } else {
                    cap
                };
                let new_records = if records > self.buffers.sizes.records {
                    records + records / 4 + 64
                } else {
                    self.buffers.sizes.records
                };
                self.reallocate(new_cap, new_records)?;
                continue;
            }
            self.step += n;
            self.time += n as f64 * self.scene.physics.dt;
            self.max_overlap = self
                .max_overlap
                .max(f32::from_bits(control[slot::MAX_OVERLAP]) as f64);
            self.record_count = if record_last { records as u32 } else { 0 };
            if control[slot::BLOWUP_STEP] != u32::MAX {
                let kind = control[slot::BLOWUP_KIND];
                let mut what = Vec::new();
                if kind & blowup::NON_FINITE != 0 {
                    what.push("a non-finite position, force or torque".to_string());
                }
                if kind & blowup::OVERLAP != 0 {
                    // The call runs on to its end after the flag, so the largest overlap
                    // it saw may have grown past the one at the flagged step.
                    what.push(format!(
                        "an overlap above overlap_stop = {} (largest δ/r of the call, which \
                         ran on to its end: {:.3})",
                        self.scene.physics.overlap_stop,
                        f32::from_bits(control[slot::MAX_OVERLAP]),
                    ));
                }
                return Err(EngineError::BlowUp {
                    step: self.step - n + control[slot::BLOWUP_STEP] as u64,
                    particle: control[slot::BLOWUP_PARTICLE],
                    message: format!(
                        "{}; reduce the time step (now {:e}, t_c/Δt = {:.1}) or soften the initial packing",
                        what.join(" and "),
                        self.scene.physics.dt,
                        self.scene.physics.contact_time() / self.scene.physics.dt
                    ),
                });
            }
            return Ok(());
        }
    }

    fn state(&mut self) -> State {
        let n = self.n();
        let x = self.read_vec4(binding::POSITIONS);
        let lo = self.read_vec4(binding::POSITION_RESIDUALS);
        let v = self.read_vec4(binding::VELOCITIES);
        let (orientations, angular_velocities) = if self.effects.rotation {
            let q = self.read_vec4(binding::ORIENTATIONS);
            let w = self.read_vec4(binding::OMEGAS);
            (
                q.iter().map(|q| DQuat::from_vec4(q.as_dvec4())).collect(),
                w.iter().map(|w| w.truncate().as_dvec3()).collect(),
            )
        } else {
            (self.fixed_orientations.clone(), self.fixed_omegas.clone())
        };
        let mut springs = Vec::new();
        if self.effects.friction {
            for (i, row) in self.read_rows().into_iter().enumerate() {
                for (j, xi) in row {
                    if xi == Vec4::ZERO {
                        continue;
                    }
                    let xi = xi.truncate().as_dvec3();
                    let (code, xi) = if (j as usize) < n {
                        (j, if (i as u32) < j { xi } else { -xi })
                    } else {
                        (Partner::Base(j - n as u32).encode(), xi)
                    };
                    springs.push(Spring {
                        i: i as u32,
                        j: code,
                        xi,
                    });
                }
            }
            if self.effects.wall {
                let wall = self.read_vec4(binding::WALL_SPRINGS);
                for (k, xi) in wall.iter().enumerate() {
                    if *xi != Vec4::ZERO {
                        springs.push(Spring {
                            i: (k / 2) as u32,
                            j: Partner::Wall((k % 2) as u8).encode(),
                            xi: xi.truncate().as_dvec3(),
                        });
                    }
                }
            }
        }
        State {
            step: self.step,
            time: self.time,
            positions: x[..n]
                .iter()
                .zip(&lo)
                .map(|(hi, lo)| hi.truncate().as_dvec3() + lo.truncate().as_dvec3())
                .collect(),
            orientations,
            velocities: v[..n].iter().map(|p| p.truncate().as_dvec3()).collect(),
            angular_velocities,
            springs,
        }
    }

    fn set_state(&mut self, state: &State) {
        self.pending = None;
        loop {
            let needed = match self.load_state(state) {
                Ok(needed) => needed,
                Err(e) => {
                    self.pending = Some(e);
                    return;
                }
            };
            if needed <= self.neighbour_capacity() {
                return;
            }
            let records = self.buffers.sizes.records;
            if let Err(e) = self.reallocate(grown_capacity(needed), records) {
                self.pending = Some(e);
                return;
            }
        }
    }

    fn contacts(&mut self) -> Vec<ContactRecord> {
        if self.record_count == 0 {
            return Vec::new();
        }
        let raw: Vec<Record> = bytemuck::pod_collect_to_vec(&self.read(binding::RECORDS));
        let mut v: Vec<ContactRecord> = raw[..self.record_count as usize]
            .iter()
            .map(|r| ContactRecord {
                i: r.i,
                j: r.j,
                force: glam::Vec3::from(r.force).as_dvec3(),
                point: glam::Vec3::from(r.point).as_dvec3(),
            })
            .collect();
        v.sort_by_key(|c| (c.i, c.j));
        v
    }

    fn take_max_overlap(&mut self) -> f64 {
        std::mem::take(&mut self.max_overlap)
    }

    fn base_traction(&mut self) -> DVec3 {
        // Entry 0 of `fixed_forces` holds the sum the traction stage left there.
        let total: Vec<Vec4> = bytemuck::pod_collect_to_vec(
            &self.read_buffer(self.buffers.get(binding::FIXED_FORCES), 16),
        );
        -total[0].truncate().as_dvec3()
    }

    fn kinetic_energy(&mut self) -> (f64, f64) {
        let n = self.n();
        let v = self.read_vec4(binding::VELOCITIES);
        let translational: f64 = (0..n)
            .map(|i| {
                0.5 * self.scene.shape_of(i).mass() * v[i].truncate().as_dvec3().length_squared()
            })
            .sum();
        // Without integrated rotation there is no rotational energy to account for (as in
        // the CPU engine).
        let rotational = if !self.effects.rotation {
            0.0
        } else if self.effects.rods {
            let w = self.read_vec4(binding::OMEGAS);
            let l = self.read_vec4(binding::ANGULAR_MOMENTA);
            (0..n)
                .map(|i| 0.5 * w[i].truncate().as_dvec3().dot(l[i].truncate().as_dvec3()))
                .sum()
        } else {
            let w = self.read_vec4(binding::OMEGAS);
            (0..n)
                .map(|i| {
                    0.5 * self.scene.shape_of(i).inertia_perpendicular()
                        * w[i].truncate().as_dvec3().length_squared()
                })
                .sum()
        };
        (translational, rotational)
    }

    fn plan(&self) -> &Plan {
        &self.plan
    }
}

/// Vectors as f32 with a zero fourth lane (the GPU's `vec4<f32>` storage layout).
fn padded(v: &[DVec3]) -> Vec<Vec4> {
    v.iter().map(|v| v.as_vec3().extend(0.0)).collect()
}
