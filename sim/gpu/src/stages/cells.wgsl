// Cell list by counting sort (engine.rs step 3), run only on steps whose drift flagged a
// rebuild: `decide` writes the workgroup counts of the indirect dispatches that follow
// (zero when no rebuild is due), so the decision never leaves the GPU.

// Indirect dispatch arguments: particles, cells, bodies (particles + base spheres), one
// workgroup, 256-cell scan blocks.
@group(1) @binding(0) var<storage, read_write> dispatch_args: array<u32>;

fn groups(n: u32) -> u32 { return (n + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE; }

@compute @workgroup_size(1)
fn decide() {
    let rebuild = atomicExchange(&control[C_REBUILD_REQUEST], 0u);
    atomicStore(&control[C_REBUILT], rebuild);
    atomicAdd(&control[C_STEP_IN_CALL], 1u);
    atomicAdd(&control[C_REBUILD_COUNT], rebuild);
    let on = select(0u, 1u, rebuild != 0u);
    let bodies = params.n_particles + params.n_base;
    dispatch_args[0] = on * groups(params.n_particles);
    dispatch_args[3] = on * groups(params.n_cells);
    dispatch_args[6] = on * groups(bodies);
    dispatch_args[9] = on;
    dispatch_args[12] = on * ((params.n_cells + SCAN_THREADS - 1u) / SCAN_THREADS);
    for (var k = 0u; k < 5u; k = k + 1u) {
        dispatch_args[3u * k + 1u] = 1u;
        dispatch_args[3u * k + 2u] = 1u;
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn clear_cells(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x < params.n_cells) { atomicStore(&cell_counts[gid.x], 0u); }
}

fn body_centre(b: u32) -> vec3<f32> {
    if (b < params.n_particles) { return positions[b].xyz; }
    return base_spheres[b - params.n_particles].xyz;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn count_bodies(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= params.n_particles + params.n_base) { return; }
    let x = body_centre(b);
    let c = vec3<i32>(cell_coordinate(x.x, 0u), cell_coordinate(x.y, 1u),
                      cell_coordinate(x.z, 2u));
    let cell = cell_index(c);
    body_cells[b] = cell;
    body_ranks[b] = atomicAdd(&cell_counts[cell], 1u);
}

var<workgroup> partial: array<u32, SCAN_THREADS>;

// Inclusive scan of `partial` across the workgroup (Hillis–Steele); returns this thread's.
fn workgroup_inclusive_scan(t: u32, value: u32) -> u32 {
    partial[t] = value;
    workgroupBarrier();
    for (var offset = 1u; offset < SCAN_THREADS; offset = offset * 2u) {
        var add = 0u;
        if (t >= offset) { add = partial[t - offset]; }
        workgroupBarrier();
        partial[t] = partial[t] + add;
        workgroupBarrier();
    }
    return partial[t];
}

// Exclusive prefix sum of the cell counts in three passes, so that every GPU core takes
// part at any cell count: (1) each workgroup scans its block of 256 cells and writes the
// block total, (2) one workgroup scans the block totals (a few per thread), (3) each cell
// adds its block's offset.
@compute @workgroup_size(SCAN_THREADS)
fn scan_cell_blocks(@builtin(local_invocation_id) lid: vec3<u32>,
                    @builtin(workgroup_id) wid: vec3<u32>) {
    let n = params.n_cells;
    let c = wid.x * SCAN_THREADS + lid.x;
    var count = 0u;
    if (c < n) { count = atomicLoad(&cell_counts[c]); }
    let inclusive = workgroup_inclusive_scan(lid.x, count);
    if (c < n) { cell_starts[c] = inclusive - count; }
    if (lid.x == SCAN_THREADS - 1u) { cell_block_sums[wid.x] = inclusive; }
}

@compute @workgroup_size(SCAN_THREADS)
fn scan_block_sums(@builtin(local_invocation_id) lid: vec3<u32>) {
    let blocks = (params.n_cells + SCAN_THREADS - 1u) / SCAN_THREADS;
    let chunk = (blocks + SCAN_THREADS - 1u) / SCAN_THREADS;
    let lo = min(lid.x * chunk, blocks);
    let hi = min(lo + chunk, blocks);
    var sum = 0u;
    for (var b = lo; b < hi; b = b + 1u) { sum = sum + cell_block_sums[b]; }
    let inclusive = workgroup_inclusive_scan(lid.x, sum);
    var running = inclusive - sum;
    for (var b = lo; b < hi; b = b + 1u) {
        let total = cell_block_sums[b];
        cell_block_sums[b] = running;
        running = running + total;
    }
    if (lid.x == SCAN_THREADS - 1u) { cell_starts[params.n_cells] = inclusive; }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn add_block_offsets(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c < params.n_cells) {
        cell_starts[c] = cell_starts[c] + cell_block_sums[c / SCAN_THREADS];
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn scatter_bodies(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if (b >= params.n_particles + params.n_base) { return; }
    cell_bodies[cell_starts[body_cells[b]] + body_ranks[b]] = b;
}
