//! The GPU data layout, defined once here for host and shaders: the binding table, the
//! workgroup sizes, the run constants (`Params`, with the contact law's `LawConstants`
//! generated from the law's registry), the species table, the control-buffer
//! slots, the blow-up kinds and the partner codes, from which [`prelude`] generates the
//! WGSL declarations every stage is compiled with (see `wgsl.rs`); and the cell grid.

use chute_formats::Partner;
use chute_model::contact::{registry, ContactLaw};
use chute_model::engine::EngineError;
use chute_model::scene::Scene;

use crate::wgsl::{gpu_struct, GpuStruct, WgslType};

/// Binding indices of group 0, with each binding's WGSL variable and plan name.
pub mod binding {
    use crate::wgsl::bindings;

    bindings! {
        /// Uniform run constants.
        PARAMS = 0: Uniform params: "Params", "params";
        /// Species table.
        SPECIES = 1: Read species: "array<Species>", "species";
        /// Control flags and counters (integer atomics, see `slot`).
        CONTROL = 2: ReadWrite control: "array<atomic<u32>>", "control";
        /// Centres (xyz) and species index (w, bits).
        POSITIONS = 3: ReadWrite positions: "array<vec4<f32>>", "positions";
        /// Velocities.
        VELOCITIES = 4: ReadWrite velocities: "array<vec4<f32>>", "velocities";
        /// Orientations.
        ORIENTATIONS = 5: ReadWrite orientations: "array<vec4<f32>>", "orientations";
        /// World angular velocities ω.
        OMEGAS = 6: ReadWrite omegas: "array<vec4<f32>>", "angular_velocities";
        /// World angular momenta L (rods).
        ANGULAR_MOMENTA = 7: ReadWrite angular_momenta: "array<vec4<f32>>", "angular_momenta";
        /// Forces.
        FORCES = 8: ReadWrite forces: "array<vec4<f32>>", "forces";
        /// Torques.
        TORQUES = 9: ReadWrite torques: "array<vec4<f32>>", "torques";
        /// Core tips at the last neighbour-list build: ends 0 and 1 of a rod, one per sphere
        /// (`tip_slot` in `common.wgsl`).
        TIP_REFERENCES = 10: ReadWrite tip_references: "array<vec4<f32>>", "tip_references";
        /// Neighbour lists.
        NEIGHBOURS = 11: ReadWrite neighbours: "array<u32>", "neighbour_lists";
        /// Neighbour counts.
        NEIGHBOUR_COUNTS = 12: ReadWrite neighbour_counts: "array<u32>", "neighbour_counts";
        /// Tangential springs per neighbour slot.
        SPRINGS = 13: ReadWrite springs: "array<vec4<f32>>", "tangential_springs";
        /// Neighbour lists before the last rebuild.
        NEIGHBOURS_PREVIOUS = 14:
            ReadWrite neighbours_previous: "array<u32>", "neighbour_lists_previous";
        /// Neighbour counts before the last rebuild.
        NEIGHBOUR_COUNTS_PREVIOUS = 15:
            ReadWrite neighbour_counts_previous: "array<u32>", "neighbour_counts_previous";
        /// Springs before the last rebuild.
        SPRINGS_PREVIOUS = 16:
            ReadWrite springs_previous: "array<vec4<f32>>", "tangential_springs_previous";
        /// Wall springs, two per particle.
        WALL_SPRINGS = 17: ReadWrite wall_springs: "array<vec4<f32>>", "wall_tangential_springs";
        /// Base spheres: centre (xyz) and radius (w).
        BASE_SPHERES = 18: Read base_spheres: "array<vec4<f32>>", "base_spheres";
        /// Bodies per cell (atomic).
        CELL_COUNTS = 19: ReadWrite cell_counts: "array<atomic<u32>>", "cell_counts";
        /// Exclusive prefix of the cell counts.
        CELL_STARTS = 20: ReadWrite cell_starts: "array<u32>", "cell_starts";
        /// Cell of each body.
        BODY_CELLS = 21: ReadWrite body_cells: "array<u32>", "body_cells";
        /// Rank of each body in its cell.
        BODY_RANKS = 22: ReadWrite body_ranks: "array<u32>", "body_ranks";
        /// Bodies sorted by cell.
        CELL_BODIES = 23: ReadWrite cell_bodies: "array<u32>", "cell_bodies";
        /// Contact records, two entries each: (force on i, bits of i), (point, bits of the
        /// partner code).
        RECORDS = 24: ReadWrite records: "array<vec4<f32>>", "contact_records";
        /// Rounding residual of each centre: the position is positions.xyz + this
        /// (compensated summation of the drift, see `integrate.wgsl`).
        POSITION_RESIDUALS = 25:
            ReadWrite position_residuals: "array<vec4<f32>>", "position_residuals";
        /// Totals of the cell-count scan blocks, then their exclusive prefix.
        CELL_BLOCK_SUMS = 26: ReadWrite cell_block_sums: "array<u32>", "cell_block_sums";
        /// Per particle the force of the base spheres and the wall on it, then in place
        /// the partial sums of the traction reduction; entry 0 ends as the base traction.
        FIXED_FORCES = 27: ReadWrite fixed_forces: "array<vec4<f32>>", "fixed_forces";
    }

    /// The WGSL declarations of all bindings.
    pub fn wgsl() -> String {
        ALL.iter().map(|b| b.wgsl()).collect()
    }
}

/// Workgroup sizes, the same names in WGSL.
pub mod workgroup {
    use crate::wgsl::u32_consts;

    u32_consts! {
        u32, prefix "";
        /// Threads per workgroup of the per-particle kernels: 64 keeps every SIMD lane of
        /// llvmpipe and a warp pair on NVIDIA busy while leaving registers for the force
        /// loop.
        WORKGROUP_SIZE = 64,
        /// Cells one workgroup of the cell-count scan covers.
        SCAN_THREADS = 256,
        /// Entries one workgroup of the traction reduction adds.
        REDUCTION_THREADS = 256,
    }
}

pub use workgroup::WORKGROUP_SIZE;

gpu_struct! {
    /// Run constants, the uniform buffer `params`: vec3s stay 16-aligned, each followed by
    /// a scalar, so that WGSL's layout is the `#[repr(C)]` one.
    pub struct Params as Params {
        /// L_x, L_y, L_z.
        pub box_size: [f32; 3],
        /// 1.0, an opaque unit the shader compiler cannot fold (see `integrate.wgsl`).
        pub one: f32,
        /// Gravity g.
        pub gravity: [f32; 3],
        /// Time step Δt.
        pub dt: f32,
        /// Cells per axis.
        pub cells: [u32; 3],
        /// Total cell count.
        pub n_cells: u32,
        /// 1 on periodic axes.
        pub periodic: [u32; 3],
        /// Padding to 16 bytes.
        pub pad0: u32,
        /// Lower corner of the cell grid.
        pub cell_origin: [f32; 3],
        /// Padding to 16 bytes.
        pub pad1: f32,
        /// Cells per unit length on each axis.
        pub cell_inv: [f32; 3],
        /// Padding to 16 bytes.
        pub pad2: f32,
        /// Lowest cell offset searched per axis.
        pub stencil_lo: [i32; 3],
        /// Padding to 16 bytes.
        pub pad3: i32,
        /// Highest cell offset searched per axis.
        pub stencil_hi: [i32; 3],
        /// Padding to 16 bytes.
        pub pad4: i32,
        /// Neighbour-list skin.
        pub skin: f32,
        /// Largest δ / min(r_i, r_j) before a blow-up.
        pub overlap_stop: f32,
        /// Height of the flat wall.
        pub wall_y: f32,
        /// Padding to 16 bytes.
        pub pad5: f32,
        /// Flowing particles N.
        pub n_particles: u32,
        /// Base spheres.
        pub n_base: u32,
        /// Neighbour slots per particle.
        pub capacity: u32,
        /// Contact-record capacity.
        pub record_capacity: u32,
        /// The contact law's parameters (`params.law.k_n`, …).
        pub law: LawConstants,
    }
}

/// Slots of the contact law's constants in [`Params`]: room for the parameters of the
/// registered sub-models (`LawConstants::of` checks that they fit), a multiple of four so
/// that the block keeps the 16-byte alignment of a uniform buffer.
pub const LAW_SLOTS: usize = 8;

/// The contact law's parameters as the shaders read them, `params.law.<name>`: generated
/// from the registry of the law's sub-models (`chute_model::contact::registry::parameters`,
/// names and values in register order), the slots after them unused. A sub-model's WGSL
/// reads the parameters it declares; nothing here names one.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LawConstants(pub [f32; LAW_SLOTS]);

impl WgslType for LawConstants {
    const WGSL: &'static str = "LawConstants";
}

impl LawConstants {
    /// The registered parameters of `law`, in f32.
    pub fn of(law: &ContactLaw) -> LawConstants {
        let mut slots = [0.0; LAW_SLOTS];
        for (k, p) in registry::parameters().enumerate() {
            assert!(
                k < LAW_SLOTS,
                "the contact law has more than LAW_SLOTS = {LAW_SLOTS} parameters: raise it"
            );
            slots[k] = (p.value)(law) as f32;
        }
        LawConstants(slots)
    }

    /// The WGSL struct: one f32 member per registered parameter, named as it, then the
    /// unused slots.
    pub fn wgsl() -> String {
        let names: Vec<String> = registry::parameters().map(|p| p.name.to_string()).collect();
        let unused = (names.len()..LAW_SLOTS).map(|k| format!("unused{k}"));
        let members: String = (names.iter().cloned().chain(unused))
            .map(|name| format!("    {name}: f32,\n"))
            .collect();
        format!("struct {} {{\n{members}}};\n", Self::WGSL)
    }
}

gpu_struct! {
    /// One species as the shaders read it.
    pub struct SpeciesGpu as Species {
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
}

/// Control-buffer slots (`C_` + name in WGSL).
pub mod slot {
    use crate::wgsl::u32_consts;

    u32_consts! {
        usize, prefix "C_";
        /// A drift saw a tip move more than skin/2.
        REBUILD_REQUEST = 0,
        /// The current step rebuilt the lists.
        REBUILT = 1,
        /// First step (within the call, 1-based) that blew up; u32::MAX when none.
        BLOWUP_STEP = 2,
        /// Smallest index of a blowing-up particle.
        BLOWUP_PARTICLE = 3,
        /// The `blowup` kinds seen, or-ed.
        BLOWUP_KIND = 4,
        /// Bits of the largest δ / min(r_i, r_j).
        MAX_OVERLAP = 5,
        /// Largest neighbour count a build needed.
        NEIGHBOURS_NEEDED = 6,
        /// Contact records written (may exceed the capacity).
        RECORD_COUNT = 7,
        /// Steps taken in the current call.
        STEP_IN_CALL = 8,
        /// 1 when springs stretch by v_t Δt (steps), 0 in the force evaluation of
        /// `set_state`.
        STRETCH_SPRINGS = 9,
        /// Neighbour-list builds since the engine was created.
        REBUILD_COUNT = 10,
    }

    /// Number of slots.
    pub const LEN: usize = 16;
}

/// Blow-up kind bits of the `BLOWUP_KIND` slot (`BLOWUP_` + name in WGSL).
pub mod blowup {
    use crate::wgsl::u32_consts;

    u32_consts! {
        u32, prefix "BLOWUP_";
        /// A non-finite position, force or torque.
        NON_FINITE = 1,
        /// An overlap above `Scene::overlap_stop`.
        OVERLAP = 2,
    }
}

/// The partner codes of the contact records as WGSL constants, from the file format's
/// encoding: `BASE_FLAG | b` for base sphere b, `WALL_END0` and `WALL_END1` for the wall
/// at core end 0 and 1 (a flowing partner is its index).
fn partner_codes_wgsl() -> String {
    format!(
        "const BASE_FLAG: u32 = {:#x}u;\nconst WALL_END0: u32 = {:#x}u;\n\
         const WALL_END1: u32 = {:#x}u;\n",
        Partner::Base(0).encode(),
        Partner::Wall(0).encode(),
        Partner::Wall(1).encode(),
    )
}

/// The WGSL declarations generated from this module, which `common.wgsl` and every stage
/// are compiled after.
pub fn prelude() -> String {
    [
        workgroup::WGSL.to_string(),
        LawConstants::wgsl(),
        Params::wgsl(),
        SpeciesGpu::wgsl(),
        slot::WGSL.to_string(),
        blowup::WGSL.to_string(),
        partner_codes_wgsl(),
        binding::wgsl(),
    ]
    .join("\n")
}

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
        .physics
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
    let cutoff = (r_flow + r_flow.max(r_base) + scene.physics.skin) * (1.0 + 1e-4);
    let mut extents = [(0.0f64, 0.0f64); 3];
    for (k, e) in extents.iter_mut().enumerate() {
        let mut lo = 0.0f64;
        let mut hi = scene.physics.box_size[k];
        if !scene.physics.periodic[k] {
            // Open axes: cover the base spheres and the wall too; bodies beyond the grid
            // are clamped into its end cells (still found, as clamping is monotone).
            for b in &scene.base {
                lo = lo.min(b.centre[k] - b.radius);
                hi = hi.max(b.centre[k] + b.radius);
            }
            if k == 1 {
                if let Some(w) = scene.physics.wall_y {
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
        if scene.physics.periodic[k] && (n < 2 || extent < 2.0 * cutoff) {
            return Err(EngineError::Capacity(format!(
                "periodic box length {extent} on axis {k} is below twice the pair cut-off \
                 {cutoff} (2 R + skin): the minimum image is ambiguous; enlarge the box"
            )));
        }
        grid.cells[k] = n;
        grid.origin[k] = lo as f32;
        grid.inv_size[k] = (n as f64 / extent) as f32;
        grid.stencil[k] = match (scene.physics.periodic[k], n) {
            (true, 2) => (0, 1),
            (_, 1) => (0, 0),
            _ => (-1, 1),
        };
    }
    Ok(grid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wgsl::GpuStruct;
    use wgpu::naga;

    /// The prelude parsed and validated by naga, the shader compiler wgpu runs.
    fn parsed_prelude() -> naga::Module {
        let module = naga::front::wgsl::parse_str(&prelude())
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&prelude())));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module)
        .expect("the prelude breaks a WGSL layout rule");
        module
    }

    /// Members (name, offset, size) and total size of a struct.
    type Layout = (Vec<(String, usize, usize)>, usize);

    /// The layout of `T` in WGSL (as naga lays out the prelude) and on the host.
    fn layouts<T: GpuStruct>(module: &naga::Module) -> (Layout, Layout) {
        let ty = module
            .types
            .iter()
            .map(|(_, ty)| ty)
            .find(|ty| ty.name.as_deref() == Some(T::WGSL_NAME))
            .unwrap_or_else(|| panic!("no struct {} in the prelude", T::WGSL_NAME));
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{} is not a struct", T::WGSL_NAME);
        };
        let wgsl = members
            .iter()
            .map(|m| {
                let size = module.types[m.ty].inner.size(module.to_ctx());
                (m.name.clone().unwrap(), m.offset as usize, size as usize)
            })
            .collect();
        let host = T::MEMBERS
            .iter()
            .map(|m| (m.name.to_string(), m.offset, m.size))
            .collect();
        ((wgsl, *span as usize), (host, size_of::<T>()))
    }

    /// Every member has the same name, offset and size in WGSL as on the host, and the
    /// structs the same size, so the shaders read a buffer field for field as written.
    #[test]
    fn wgsl_structs_match_the_host_layout() {
        let module = parsed_prelude();
        let (wgsl, host) = layouts::<Params>(&module);
        assert_eq!(wgsl, host, "Params: WGSL vs host");
        let (wgsl, host) = layouts::<SpeciesGpu>(&module);
        assert_eq!(wgsl, host, "Species: WGSL vs host");
    }

    /// The shaders read each registered parameter of the contact law from the member of
    /// its name, and that member holds its value: the WGSL struct's members are the
    /// registry's names in order, then the unused slots, and `LawConstants::of` writes each
    /// value at its member's offset (a law whose five parameters all differ).
    #[test]
    fn law_constants_follow_the_registry() {
        let module = parsed_prelude();
        let ty = module
            .types
            .iter()
            .map(|(_, ty)| ty)
            .find(|ty| ty.name.as_deref() == Some("LawConstants"))
            .expect("no struct LawConstants in the prelude");
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("LawConstants is not a struct");
        };
        assert_eq!(*span as usize, size_of::<LawConstants>());
        let names: Vec<&str> = members.iter().map(|m| m.name.as_deref().unwrap()).collect();
        let registered: Vec<&str> = registry::parameters().map(|p| p.name).collect();
        assert_eq!(names[..registered.len()], registered[..]);
        assert_eq!(names.len(), LAW_SLOTS);
        let law = ContactLaw {
            k_n: 1000.0,
            k_t: 300.0,
            gamma_n: 7.0,
            gamma_t: 5.0,
            mu: 0.4,
            e_n: 0.9,
        };
        let constants = LawConstants::of(&law);
        let fields = [
            ("k_n", law.k_n),
            ("k_t", law.k_t),
            ("gamma_n", law.gamma_n),
            ("gamma_t", law.gamma_t),
            ("mu", law.mu),
        ];
        for (name, value) in fields {
            let member = members.iter().find(|m| m.name.as_deref() == Some(name));
            let offset = member.unwrap_or_else(|| panic!("no member {name}")).offset as usize;
            assert_eq!(constants.0[offset / 4], value as f32, "{name}");
        }
    }

    /// A vec3 after a lone scalar is 16-aligned in WGSL but not in `repr(C)`: the
    /// comparison above must see the difference.
    #[test]
    fn a_misaligned_vec3_is_caught() {
        gpu_struct! {
            /// A layout WGSL pads differently.
            pub struct Misaligned as Misaligned {
                /// A scalar.
                pub a: f32,
                /// A vec3 at offset 4 on the host, 16 in WGSL.
                pub b: [f32; 3],
            }
        }
        let module = naga::front::wgsl::parse_str(&Misaligned::wgsl()).unwrap();
        let (wgsl, host) = layouts::<Misaligned>(&module);
        assert_ne!(wgsl, host);
    }
}
