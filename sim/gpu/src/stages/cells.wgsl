// Cell list by counting sort (engine.rs step 3), run only on steps whose drift flagged a
// rebuild: `decide` writes the workgroup counts of the indirect dispatches that follow
// (zero when no rebuild is due), so the decision never leaves the GPU.

// Indirect dispatch arguments: particles, cells, bodies (particles + base spheres), scan.
@group(1) @binding(0) var<storage, read_write> dispatch_args: array<u32>;

fn groups(n: u32) -> u32 { return (n + WG - 1u) / WG; }

@compute @workgroup_size(1)
fn decide() {
    let rebuild = atomicExchange(&control[C_REBUILD_REQUEST], 0u);
    atomicStore(&control[C_REBUILT], rebuild);
    atomicAdd(&control[C_STEP_IN_CALL], 1u);
    atomicAdd(&control[C_REBUILD_COUNT], rebuild);
    let on = select(0u, 1u, rebuild != 0u);
    let bodies = n_particles() + n_base();
    dispatch_args[0] = on * groups(n_particles());
    dispatch_args[3] = on * groups(params.cells.w);
    dispatch_args[6] = on * groups(bodies);
    dispatch_args[9] = on;
    for (var k = 0u; k < 4u; k = k + 1u) {
        dispatch_args[3u * k + 1u] = 1u;
        dispatch_args[3u * k + 2u] = 1u;
    }
}

@compute @workgroup_size(WG)
fn clear_cells(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x < params.cells.w) { atomicStore(&cell_counts[gid.x], 0u); }
}

// Cell coordinate along axis k; clamped on open axes (monotone, so neighbouring cells stay
// neighbours and no pair is lost).
fn cell_coordinate(x: f32, k: u32) -> i32 {
    let n = i32(params.cells[k]);
    let c = i32(floor((x - params.cell_origin[k]) * params.cell_inv[k]));
    return clamp(c, 0, n - 1);
}

fn cell_index(c: vec3<i32>) -> u32 {
    let n = params.cells;
    return (u32(c.z) * n.y + u32(c.y)) * n.x + u32(c.x);
}

fn body_centre(b: u32) -> vec3<f32> {
    if (b < n_particles()) { return positions[b].xyz; }
    return base_spheres[b - n_particles()].xyz;
}

@compute @workgroup_size(WG)
fn count_bodies(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= n_particles() + n_base()) { return; }
    let x = body_centre(b);
    let c = vec3<i32>(cell_coordinate(x.x, 0u), cell_coordinate(x.y, 1u),
                      cell_coordinate(x.z, 2u));
    let cell = cell_index(c);
    body_cells[b] = cell;
    body_ranks[b] = atomicAdd(&cell_counts[cell], 1u);
}

const SCAN_THREADS: u32 = 256u;
var<workgroup> partial: array<u32, SCAN_THREADS>;

// Exclusive prefix sum of the cell counts by one workgroup: each thread sums a contiguous
// chunk, the chunk sums are scanned in shared memory, then each chunk is written.
@compute @workgroup_size(SCAN_THREADS)
fn scan_cells(@builtin(local_invocation_id) lid: vec3<u32>) {
    let n = params.cells.w;
    let chunk = (n + SCAN_THREADS - 1u) / SCAN_THREADS;
    let lo = min(lid.x * chunk, n);
    let hi = min(lo + chunk, n);
    var sum = 0u;
    for (var c = lo; c < hi; c = c + 1u) { sum = sum + atomicLoad(&cell_counts[c]); }
    partial[lid.x] = sum;
    workgroupBarrier();
    for (var offset = 1u; offset < SCAN_THREADS; offset = offset * 2u) {
        var add = 0u;
        if (lid.x >= offset) { add = partial[lid.x - offset]; }
        workgroupBarrier();
        partial[lid.x] = partial[lid.x] + add;
        workgroupBarrier();
    }
    var running = partial[lid.x] - sum;
    for (var c = lo; c < hi; c = c + 1u) {
        cell_starts[c] = running;
        running = running + atomicLoad(&cell_counts[c]);
    }
    if (lid.x == SCAN_THREADS - 1u) { cell_starts[n] = partial[lid.x]; }
}

@compute @workgroup_size(WG)
fn scatter_bodies(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= n_particles() + n_base()) { return; }
    cell_bodies[cell_starts[body_cells[b]] + body_ranks[b]] = b;
}
