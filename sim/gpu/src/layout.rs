//! Host mirrors of the GPU data layout: the binding indices, the workgroup size, the run
//! constants (`Params`), the species table, the control-buffer slots and the cell grid.

use bytemuck::{Pod, Zeroable};
use chute_model::engine::EngineError;
use chute_model::scene::Scene;

/// Binding indices of group 0 (must match `common.wgsl`).
pub mod binding {
    /// Uniform run constants.
    pub const PARAMS: u32 = 0;
    /// Species table.
    pub const SPECIES: u32 = 1;
    /// Control flags and counters.
    pub const CONTROL: u32 = 2;
    /// Centres and species index.
    pub const POSITIONS: u32 = 3;
    /// Velocities.
    pub const VELOCITIES: u32 = 4;
    /// Orientations.
    pub const ORIENTATIONS: u32 = 5;
    /// World angular velocities.
    pub const OMEGAS: u32 = 6;
    /// World angular momenta (rods).
    pub const ANGULAR_MOMENTA: u32 = 7;
    /// Forces.
    pub const FORCES: u32 = 8;
    /// Torques.
    pub const TORQUES: u32 = 9;
    /// Core tips at the last build.
    pub const TIP_REFERENCES: u32 = 10;
    /// Neighbour lists.
    pub const NEIGHBOURS: u32 = 11;
    /// Neighbour counts.
    pub const NEIGHBOUR_COUNTS: u32 = 12;
    /// Tangential springs per neighbour slot.
    pub const SPRINGS: u32 = 13;
    /// Neighbour lists before the last rebuild.
    pub const NEIGHBOURS_PREVIOUS: u32 = 14;
    /// Neighbour counts before the last rebuild.
    pub const NEIGHBOUR_COUNTS_PREVIOUS: u32 = 15;
    /// Springs before the last rebuild.
    pub const SPRINGS_PREVIOUS: u32 = 16;
    /// Wall springs, two per particle.
    pub const WALL_SPRINGS: u32 = 17;
    /// Base spheres.
    pub const BASE_SPHERES: u32 = 18;
    /// Bodies per cell (atomic).
    pub const CELL_COUNTS: u32 = 19;
    /// Exclusive prefix of the cell counts.
    pub const CELL_STARTS: u32 = 20;
    /// Cell of each body.
    pub const BODY_CELLS: u32 = 21;
    /// Rank of each body in its cell.
    pub const BODY_RANKS: u32 = 22;
    /// Bodies sorted by cell.
    pub const CELL_BODIES: u32 = 23;
    /// Contact records.
    pub const RECORDS: u32 = 24;
    /// Rounding residuals of the centres.
    pub const POSITION_RESIDUALS: u32 = 25;
    /// Block totals of the cell-count scan.
    pub const CELL_BLOCK_SUMS: u32 = 26;
    /// Base and wall force per particle, reduced in place to the base traction.
    pub const FIXED_FORCES: u32 = 27;
    /// Number of bindings.
    pub const COUNT: u32 = 28;
}

/// Threads per workgroup of the per-particle kernels: 64 keeps every SIMD lane of
/// llvmpipe and a warp pair on NVIDIA busy while leaving registers for the force loop.
pub const WORKGROUP_SIZE: u32 = 64;

/// Run constants, a uniform buffer (layout of `Params` in `common.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Params {
    /// L_x, L_y, L_z, and 1.0 (an opaque unit the shader compiler cannot fold).
    pub box_size: [f32; 4],
    /// 1 on periodic axes.
    pub periodic: [u32; 4],
    /// Gravity, w = Δt.
    pub gravity: [f32; 4],
    /// k_n, k_t, γ_n, γ_t.
    pub law: [f32; 4],
    /// μ, skin, overlap_stop, wall_y.
    pub law2: [f32; 4],
    /// Cells per axis and their total.
    pub cells: [u32; 4],
    /// Lower corner of the cell grid.
    pub cell_origin: [f32; 4],
    /// Cells per unit length on each axis.
    pub cell_inv: [f32; 4],
    /// Lowest cell offset searched per axis.
    pub stencil_lo: [i32; 4],
    /// Highest cell offset searched per axis.
    pub stencil_hi: [i32; 4],
    /// N flowing, N base, neighbour capacity per particle, contact-record capacity.
    pub counts: [u32; 4],
}

/// One species as the shaders read it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct SpeciesGpu {
    /// Sphero-radius r.
    pub radius: f32,
    /// L_c / 2.
    pub half_core: f32,
    /// Mass m.
    pub mass: f32,
    /// 1 / m.
    pub inv_mass: f32,
    /// 1 / I_∥.
    pub inv_inertia_parallel: f32,
    /// 1 / I_⊥.
    pub inv_inertia_perpendicular: f32,
    /// Bounding-sphere radius L_c/2 + r.
    pub bounding_radius: f32,
    /// Padding to 32 bytes.
    pub pad: f32,
}

/// Control-buffer slots (see `common.wgsl`).
pub mod slot {
    /// A drift saw a tip move more than skin/2.
    pub const REBUILD_REQUEST: usize = 0;
    /// The current step rebuilt the lists.
    pub const REBUILT: usize = 1;
    /// First step (within the call, 1-based) that blew up; u32::MAX when none.
    pub const BLOWUP_STEP: usize = 2;
    /// Smallest index of a blowing-up particle.
    pub const BLOWUP_PARTICLE: usize = 3;
    /// Bit 1: non-finite value; bit 2: overlap above overlap_stop.
    pub const BLOWUP_KIND: usize = 4;
    /// Bits of the largest δ / min(r_i, r_j).
    pub const MAX_OVERLAP: usize = 5;
    /// Largest neighbour count a build needed.
    pub const NEIGHBOURS_NEEDED: usize = 6;
    /// Contact records written (may exceed the capacity).
    pub const RECORD_COUNT: usize = 7;
    /// Steps taken in the current call.
    pub const STEP_IN_CALL: usize = 8;
    /// 1 when springs stretch by v_t Δt (steps), 0 in the force evaluation of `set_state`.
    pub const STRETCH_SPRINGS: usize = 9;
    /// Neighbour-list builds since the engine was created.
    pub const REBUILD_COUNT: usize = 10;
    /// Number of slots.
    pub const LEN: usize = 16;
}

/// Blow-up kind bit: a non-finite position, force or torque.
pub const BLOWUP_NON_FINITE: u32 = 1;
/// Blow-up kind bit: an overlap above `Scene::overlap_stop`.
pub const BLOWUP_OVERLAP: u32 = 2;

/// The cell grid of the neighbour search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Cells per axis.
    pub cells: [u32; 3],
    /// Lower corner.
    pub origin: [f32; 3],
    /// Cells per unit length.
    pub inv_size: [f32; 3],
    /// Lowest and highest offsets searched per axis.
    pub stencil: [(i32, i32); 3],
}

impl Grid {
    /// Total cell count.
    pub fn cell_count(&self) -> u32 {
        self.cells.iter().product()
    }
}

/// Threads of the largest one-dimensional dispatch (65535 workgroups, the WebGPU limit
/// per dimension, of `stages::WORKGROUP_SIZE`).
pub const MAX_THREADS_PER_DISPATCH: u64 = 65535 * WORKGROUP_SIZE as u64;

/// Largest bounding radius of a flowing particle (L_c/2 + r).
pub fn max_bounding_radius(scene: &Scene) -> f64 {
    scene
        .shapes
        .iter()
        .map(|s| 0.5 * s.core_length + s.radius)
        .fold(0.0, f64::max)
}

/// A cell grid whose cells are at least as wide as the longest pair cut-off
/// (R_i + R_j + skin), so the 27 surrounding cells hold every candidate; in a box much
/// larger than the particles need (a sparse scene) the cells widen so that there are at
/// most about 8 per body (at least 4096, at most one dispatch), keeping the cell arrays
/// small.
pub fn grid_for(scene: &Scene) -> Result<Grid, EngineError> {
    let r_flow = max_bounding_radius(scene);
    let r_base = scene.base.iter().map(|b| b.radius).fold(0.0, f64::max);
    // A relative margin keeps cells wider than the cut-off after f32 rounding of 1/size.
    let cutoff = (r_flow + r_flow.max(r_base) + scene.skin) * (1.0 + 1e-4);
    let mut extents = [(0.0f64, 0.0f64); 3];
    for (k, e) in extents.iter_mut().enumerate() {
        let mut lo = 0.0f64;
        let mut hi = scene.box_size[k];
        if !scene.periodic[k] {
            // Open axes: cover the base spheres and the wall too; bodies beyond the grid
            // are clamped into its end cells (still found, as clamping is monotone).
            for b in &scene.base {
                lo = lo.min(b.centre[k] - b.radius);
                hi = hi.max(b.centre[k] + b.radius);
            }
            if k == 1 {
                if let Some(w) = scene.wall_y {
                    lo = lo.min(w);
                }
            }
        }
        *e = (lo, hi - lo);
    }
    // One thread per cell in one dispatch dimension (65535 workgroups of 64) bounds it too.
    let max_cells = (8 * (scene.len() + scene.base.len()))
        .clamp(4096, MAX_THREADS_PER_DISPATCH as usize) as f64;
    let mut width = cutoff;
    let count = |w: f64| -> f64 { extents.iter().map(|e| (e.1 / w).floor().max(1.0)).product() };
    while count(width) > max_cells {
        width *= 1.1;
    }
    let mut grid = Grid {
        cells: [1; 3],
        origin: [0.0; 3],
        inv_size: [0.0; 3],
        stencil: [(0, 0); 3],
    };
    for (k, &(lo, extent)) in extents.iter().enumerate() {
        let n = (extent / width).floor().max(1.0) as u32;
        if scene.periodic[k] && (n < 2 || extent < 2.0 * cutoff) {
            return Err(EngineError::Capacity(format!(
                "periodic box length {extent} on axis {k} is below twice the pair cut-off \
                 {cutoff} (2 R + skin): the minimum image is ambiguous; enlarge the box"
            )));
        }
        grid.cells[k] = n;
        grid.origin[k] = lo as f32;
        grid.inv_size[k] = (n as f64 / extent) as f32;
        grid.stencil[k] = match (scene.periodic[k], n) {
            (true, 2) => (0, 1),
            (_, 1) => (0, 0),
            _ => (-1, 1),
        };
    }
    Ok(grid)
}
