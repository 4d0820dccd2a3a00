// Per-particle neighbour lists from the cell list, sorted by partner index (flowing
// particles 0..N, then base spheres N + b), so that forces gathered per particle sum in a
// fixed order. A partner enters the list when its core comes within r_i + r_j + skin of
// the core of i (candidates found through the bounding spheres, R = L_c/2 + r, in the
// cells); the list then holds every contact until some core tip moves skin/2, because no
// point of a segment moves further than its farther tip. For rods this keeps about a
// fifth of the bounding-sphere candidates. The old list and its springs move to the *_previous buffers first, where
// the force stage looks springs of continuing contacts up.

// Inserts partner j into the sorted list of i (insertion sort in place).
fn insert_sorted(i: u32, count: u32, j: u32) {
    var k = count;
    loop {
        if (k == 0u) { break; }
        let prev = neighbours[slot_of(i, k - 1u)];
        if (prev < j) { break; }
        neighbours[slot_of(i, k)] = prev;
        k = k - 1u;
    }
    neighbours[slot_of(i, k)] = j;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn build_lists(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let n = params.n_particles;
    if (i >= n) { return; }
    let cap = params.capacity;
    if (FRICTION) {
        let old = neighbour_counts[i];
        neighbour_counts_previous[i] = old;
        for (var k = 0u; k < old; k = k + 1u) {
            neighbours_previous[slot_of(i, k)] = neighbours[slot_of(i, k)];
            springs_previous[slot_of(i, k)] = springs[slot_of(i, k)];
        }
    }
    let p = positions[i];
    let x = p.xyz;
    let s = species[bitcast<u32>(p.w)];
    var me: Body;
    me.x = x;
    me.u = vec3<f32>(1.0, 0.0, 0.0);
    if (RODS) { me.u = axis_of(orientations[i]); }
    me.half_core = s.half_core;
    let skin = params.skin;
    let home = vec3<i32>(cell_coordinate(x.x, 0u), cell_coordinate(x.y, 1u),
                         cell_coordinate(x.z, 2u));
    let lo = params.stencil_lo;
    let hi = params.stencil_hi;
    let ncell = vec3<i32>(params.cells);
    var count = 0u;
    for (var dz = lo.z; dz <= hi.z; dz = dz + 1) {
        for (var dy = lo.y; dy <= hi.y; dy = dy + 1) {
            for (var dx = lo.x; dx <= hi.x; dx = dx + 1) {
                var c = home + vec3<i32>(dx, dy, dz);
                var inside = true;
                for (var k = 0u; k < 3u; k = k + 1u) {
                    if (params.periodic[k] != 0u) {
                        c[k] = (c[k] + ncell[k]) % ncell[k];
                    } else if (c[k] < 0 || c[k] >= ncell[k]) {
                        inside = false;
                    }
                }
                if (!inside) { continue; }
                let cell = cell_index(c);
                let end = cell_starts[cell + 1u];
                for (var m = cell_starts[cell]; m < end; m = m + 1u) {
                    let j = cell_bodies[m];
                    if (j == i) { continue; }
                    var reach: f32;
                    var other: Body;
                    other.u = vec3<f32>(1.0, 0.0, 0.0);
                    other.half_core = 0.0;
                    if (j < n) {
                        let pj = positions[j];
                        let sj = species[bitcast<u32>(pj.w)];
                        other.x = pj.xyz;
                        other.radius = sj.radius;
                        reach = s.bounding_radius + sj.bounding_radius;
                        if (RODS) {
                            other.u = axis_of(orientations[j]);
                            other.half_core = sj.half_core;
                        }
                    } else {
                        let b = base_spheres[j - n];
                        other.x = b.xyz;
                        other.radius = b.w;
                        reach = s.bounding_radius + b.w;
                    }
                    let d = minimum_image(x - other.x);
                    let cutoff = reach + skin;
                    var near = dot(d, d) < cutoff * cutoff;
                    if (RODS && near) {
                        let st = closest_parameters(d, me, other);
                        let gap = d + st.x * me.u - st.y * other.u;
                        let core_cutoff = s.radius + other.radius + skin;
                        near = dot(gap, gap) < core_cutoff * core_cutoff;
                    }
                    if (near) {
                        if (count < cap) { insert_sorted(i, count, j); }
                        count = count + 1u;
                    }
                }
            }
        }
    }
    atomicMax(&control[C_NEIGHBOURS_NEEDED], count);
    neighbour_counts[i] = min(count, cap);
    tip_references[tip_slot(i, 0u)] = vec4<f32>(x - s.half_core * me.u, 0.0);
    if (RODS) { tip_references[tip_slot(i, 1u)] = vec4<f32>(x + s.half_core * me.u, 0.0); }
}
