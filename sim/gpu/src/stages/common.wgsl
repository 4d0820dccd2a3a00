// Declarations shared by every stage: the run constants, the particle buffers and the
// helpers of the contact geometry. Each stage module is this file followed by its own.

// Specialisation of the step (set per pipeline from `Effects`): a disabled effect is
// constant-folded away when the pipeline is compiled, so its code never runs.
override FRICTION: bool = false;
override RODS: bool = false;
override ROTATION: bool = false;
override DAMPING: bool = false;
override WALL: bool = false;
override RECORD: bool = false;
override CLOSE_PREVIOUS_STEP: bool = false;
// Write each particle's base and wall force (the force pass of the last step of a call).
override TRACTION: bool = false;
// Distance between the entries one pass of the traction reduction adds (256^pass).
override REDUCTION_STRIDE: u32 = 1u;
override WG: u32 = 64u;

struct Params {
    box_size: vec4<f32>,      // L_x, L_y, L_z, 1.0 (opaque unit, see integrate.wgsl)
    periodic: vec4<u32>,      // 1 on periodic axes
    gravity: vec4<f32>,       // g, w = Δt
    law: vec4<f32>,           // k_n, k_t, γ_n, γ_t
    law2: vec4<f32>,          // μ, skin, overlap_stop, wall_y
    cells: vec4<u32>,         // n_x, n_y, n_z, n_cells
    cell_origin: vec4<f32>,   // lower corner of the cell grid
    cell_inv: vec4<f32>,      // cells per unit length on each axis
    stencil_lo: vec4<i32>,    // lowest cell offset searched per axis
    stencil_hi: vec4<i32>,    // highest cell offset searched per axis
    counts: vec4<u32>,        // N flowing, N base, neighbour capacity, record capacity
};

struct Species {
    radius: f32,
    half_core: f32,
    mass: f32,
    inv_mass: f32,
    inv_inertia_parallel: f32,
    inv_inertia_perpendicular: f32,
    bounding_radius: f32,
    pad: f32,
};

// Slots of the control buffer (integer atomics only).
const C_REBUILD_REQUEST: u32 = 0u;
const C_REBUILT: u32 = 1u;
const C_BLOWUP_STEP: u32 = 2u;
const C_BLOWUP_PARTICLE: u32 = 3u;
const C_BLOWUP_KIND: u32 = 4u;
const C_MAX_OVERLAP: u32 = 5u;
const C_NEIGHBOURS_NEEDED: u32 = 6u;
const C_RECORD_COUNT: u32 = 7u;
const C_STEP_IN_CALL: u32 = 8u;
const C_STRETCH_SPRINGS: u32 = 9u;
const C_REBUILD_COUNT: u32 = 10u;
const BLOWUP_NON_FINITE: u32 = 1u;
const BLOWUP_OVERLAP: u32 = 2u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> species: array<Species>;
@group(0) @binding(2) var<storage, read_write> control: array<atomic<u32>>;
// xyz = centre, w = species index (bits)
@group(0) @binding(3) var<storage, read_write> positions: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> velocities: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> orientations: array<vec4<f32>>;
// world angular velocity ω
@group(0) @binding(6) var<storage, read_write> omegas: array<vec4<f32>>;
// world angular momentum L (rods)
@group(0) @binding(7) var<storage, read_write> angular_momenta: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> forces: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> torques: array<vec4<f32>>;
// core tips (end 0, end 1) at the last neighbour-list build
@group(0) @binding(10) var<storage, read_write> tip_references: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read_write> neighbours: array<u32>;
@group(0) @binding(12) var<storage, read_write> neighbour_counts: array<u32>;
@group(0) @binding(13) var<storage, read_write> springs: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read_write> neighbours_previous: array<u32>;
@group(0) @binding(15) var<storage, read_write> neighbour_counts_previous: array<u32>;
@group(0) @binding(16) var<storage, read_write> springs_previous: array<vec4<f32>>;
@group(0) @binding(17) var<storage, read_write> wall_springs: array<vec4<f32>>;
// xyz = centre, w = radius
@group(0) @binding(18) var<storage, read> base_spheres: array<vec4<f32>>;
@group(0) @binding(19) var<storage, read_write> cell_counts: array<atomic<u32>>;
@group(0) @binding(20) var<storage, read_write> cell_starts: array<u32>;
@group(0) @binding(21) var<storage, read_write> body_cells: array<u32>;
@group(0) @binding(22) var<storage, read_write> body_ranks: array<u32>;
@group(0) @binding(23) var<storage, read_write> cell_bodies: array<u32>;
// per contact: (force on i, bits of i), (point, bits of partner code)
@group(0) @binding(24) var<storage, read_write> records: array<vec4<f32>>;
// Rounding residual of each centre: the position is positions.xyz + this (compensated
// summation of the drift; see `integrate.wgsl`).
@group(0) @binding(25) var<storage, read_write> position_residuals: array<vec4<f32>>;
// Totals of the 256-cell blocks of the cell-count scan, then their exclusive prefix.
@group(0) @binding(26) var<storage, read_write> cell_block_sums: array<u32>;
// Per particle: the force of the base spheres and the wall on it (TRACTION), then, in
// place, the partial sums of the traction reduction; entry 0 ends as the total.
@group(0) @binding(27) var<storage, read_write> fixed_forces: array<vec4<f32>>;

fn n_particles() -> u32 { return params.counts.x; }
fn n_base() -> u32 { return params.counts.y; }
fn capacity() -> u32 { return params.counts.z; }
fn dt() -> f32 { return params.gravity.w; }

// Index of neighbour slot k of particle i: slot-major, so that the threads of a warp
// (consecutive i) touch consecutive words at the same k.
fn slot_of(i: u32, k: u32) -> u32 { return k * params.counts.x + i; }

fn species_of(i: u32) -> Species {
    return species[bitcast<u32>(positions[i].w)];
}

// Rotates v by the unit quaternion q = (x, y, z, w).
fn rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

fn rotate_inverse(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    return rotate(vec4<f32>(-q.xyz, q.w), v);
}

// Rod axis u = q · x̂.
fn axis_of(q: vec4<f32>) -> vec3<f32> {
    return rotate(q, vec3<f32>(1.0, 0.0, 0.0));
}

// Minimum image of a difference vector on the periodic axes.
fn minimum_image(d: vec3<f32>) -> vec3<f32> {
    var r = d;
    let l = params.box_size.xyz;
    if (params.periodic.x != 0u) { r.x = r.x - l.x * round(r.x / l.x); }
    if (params.periodic.y != 0u) { r.y = r.y - l.y * round(r.y / l.y); }
    if (params.periodic.z != 0u) { r.z = r.z - l.z * round(r.z / l.z); }
    return r;
}

fn is_finite3(v: vec3<f32>) -> bool {
    let e = vec3<u32>(0x7f800000u);
    let bits = bitcast<vec3<u32>>(v) & e;
    return all(bits != e);
}

// World angular velocity of a rod: ω = R I⁻¹ Rᵀ L with the body axis along x.
fn rod_omega(q: vec4<f32>, l: vec3<f32>, s: Species) -> vec3<f32> {
    let lb = rotate_inverse(q, l);
    let wb = vec3<f32>(lb.x * s.inv_inertia_parallel, lb.yz * s.inv_inertia_perpendicular);
    return rotate(q, wb);
}

fn flag_blowup(i: u32, kind: u32) {
    atomicMin(&control[C_BLOWUP_STEP], atomicLoad(&control[C_STEP_IN_CALL]));
    atomicMin(&control[C_BLOWUP_PARTICLE], i);
    atomicOr(&control[C_BLOWUP_KIND], kind);
}

// A body of a contact: core segment x + s u, s ∈ [−half_core, half_core], sphero-radius,
// motion and mass.
struct Body {
    x: vec3<f32>,
    u: vec3<f32>,
    half_core: f32,
    radius: f32,
    v: vec3<f32>,
    w: vec3<f32>,
    mass: f32,
};

// Parameters (s, t) of the closest points x_a + s u_a, x_b + t u_b of two core segments
// with centre offset r = x_a − x_b; spheres, parallel cores (middle of the overlap of
// the projections) and clamped ends included, no division by a vanishing length.
fn closest_parameters(r: vec3<f32>, a: Body, b: Body) -> vec2<f32> {
    if (!RODS) { return vec2<f32>(0.0); }
    let ha = a.half_core;
    let hb = b.half_core;
    let ab = dot(a.u, b.u);
    let ar = dot(a.u, r);
    let br = dot(b.u, r);
    if (ha == 0.0) { return vec2<f32>(0.0, clamp(br, -hb, hb)); }
    if (hb == 0.0) { return vec2<f32>(clamp(-ar, -ha, ha), 0.0); }
    let denom = 1.0 - ab * ab;
    var s: f32;
    if (denom > 1e-6) {
        s = clamp((ab * br - ar) / denom, -ha, ha);
    } else {
        let lo = max(-ha, -ar - hb);
        let hi = min(ha, -ar + hb);
        s = clamp(0.5 * (lo + hi), -ha, ha);
    }
    var t = ab * s + br;
    if (t < -hb) {
        t = -hb;
        s = clamp(ab * t - ar, -ha, ha);
    } else if (t > hb) {
        t = hb;
        s = clamp(ab * t - ar, -ha, ha);
    }
    return vec2<f32>(s, t);
}

// Cell coordinate along axis k (cells and neighbours stages); clamped on open axes
// (monotone, so neighbouring cells stay neighbours and no pair is lost).
fn cell_coordinate(x: f32, k: u32) -> i32 {
    let n = i32(params.cells[k]);
    let c = i32(floor((x - params.cell_origin[k]) * params.cell_inv[k]));
    return clamp(c, 0, n - 1);
}

fn cell_index(c: vec3<i32>) -> u32 {
    let n = params.cells;
    return (u32(c.z) * n.y + u32(c.y)) * n.x + u32(c.x);
}
