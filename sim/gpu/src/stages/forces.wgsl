// Contact forces and torques (engine.rs step 4, model.md §3; the law itself is
// sim/model/src/contact/, compiled ahead of this file), gathered per particle: thread i
// walks its sorted neighbour list and sums in that fixed order, with no float atomics.
// A particle pair is evaluated in canonical order (lower index first) from both sides,
// so the two threads compute bitwise the same force and spring and F_ji = −F_ij exactly.
// With TRACTION, the base and wall forces are also summed apart (the total rounds as
// without it) into `fixed_forces[i]`, which the traction stage reduces.

struct Contact {
    hit: bool,
    normal: vec3<f32>,   // from b to a
    overlap: f32,
    arm_a: vec3<f32>,    // c − x_a
    arm_b: vec3<f32>,    // c − x_b (b's periodic image next to a)
};

// The shape and pose of flowing particle i; its motion is loaded by `with_motion` only
// for partners actually in contact (most list entries are skin, not contacts).
fn flowing_geometry(i: u32) -> Body {
    let p = positions[i];
    let s = species[bitcast<u32>(p.w)];
    var b: Body;
    b.x = p.xyz;
    b.u = vec3<f32>(1.0, 0.0, 0.0);
    b.half_core = 0.0;
    if (RODS) {
        b.u = axis_of(orientations[i]);
        b.half_core = s.half_core;
    }
    b.radius = s.radius;
    b.mass = s.mass;
    return b;
}

fn with_motion(body: Body, i: u32) -> Body {
    var b = body;
    b.v = velocities[i].xyz;
    b.w = vec3<f32>(0.0);
    if (ROTATION) { b.w = omegas[i].xyz; }
    return b;
}

// The centre offset from the compensated centres: x_a − x_b of nearby centres is exact in
// f32 (Sterbenz) wherever they are, and the residuals add back the bits that storing
// each centre in one f32 lost. Without them the offset carries the rounding of the
// coordinates, ulp(x)/2: at x ~ 10^4 l (1250) 6e-5, the size of a collision's peak
// overlap, and the restitution was 9% off (tests/hard_cases.rs). The opaque unit keeps
// the compiler from reassociating the sum into (x_a + lo_a) − (x_b + lo_b), which would
// round the residuals away again.
fn centre_offset(a: Body, b: Body) -> vec3<f32> {
    return minimum_image(a.x - b.x) * params.one + (a.lo - b.lo);
}

fn contact_of(a: Body, b: Body) -> Contact {
    var c: Contact;
    let r = centre_offset(a, b);
    let st = closest_parameters(r, a, b);
    let d = r + st.x * a.u - st.y * b.u;
    let dist = length(d);
    let reach = a.radius + b.radius;
    c.overlap = reach - dist;
    c.hit = c.overlap > 0.0;
    if (!c.hit) { return c; }
    if (dist > 1e-5 * reach) {
        c.normal = d / dist;
    } else {
        // Axes cross (or centres coincide): the normal of the two axes, pointing from b to a.
        let axes = cross(a.u, b.u);
        if (dot(axes, axes) > 1e-12) {
            c.normal = normalize(axes) * select(1.0, -1.0, dot(axes, r) < 0.0);
        } else if (dot(r, r) > 1e-12 * reach * reach) {
            c.normal = normalize(r);
        } else {
            c.normal = vec3<f32>(0.0, 1.0, 0.0);
        }
    }
    let from_b = st.y * b.u + (b.radius - 0.5 * c.overlap) * c.normal;
    c.arm_b = from_b;
    c.arm_a = from_b - r;
    return c;
}

// The contact law (`contact_law`, compiled ahead of this file from the sub-models of
// sim/model/src/contact/) at the relative velocity of the two surfaces at the contact point.
fn pair_force(a: Body, b: Body, c: Contact, reduced_mass: f32, spring_old: vec3<f32>,
              stretch_time: f32) -> LawForce {
    let v_rel = a.v + cross(a.w, c.arm_a) - b.v - cross(b.w, c.arm_b);
    return contact_law(c.normal, c.overlap, v_rel, reduced_mass, spring_old, stretch_time);
}

// Spring of the pair (i, j) before this step: in place, or after a rebuild found by
// binary search in the previous sorted list of i.
fn old_spring(i: u32, slot: u32, j: u32, rebuilt: bool) -> vec3<f32> {
    if (!rebuilt) { return springs[slot_of(i, slot)].xyz; }
    var lo = 0u;
    var hi = neighbour_counts_previous[i];
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        if (neighbours_previous[slot_of(i, mid)] < j) { lo = mid + 1u; } else { hi = mid; }
    }
    if (lo < neighbour_counts_previous[i] && neighbours_previous[slot_of(i, lo)] == j) {
        return springs_previous[slot_of(i, lo)].xyz;
    }
    return vec3<f32>(0.0);
}

fn record(i: u32, code: u32, force: vec3<f32>, point: vec3<f32>) {
    let k = atomicAdd(&control[C_RECORD_COUNT], 1u);
    if (k < params.record_capacity) {
        records[2u * k] = vec4<f32>(force, bitcast<f32>(i));
        records[2u * k + 1u] = vec4<f32>(point, bitcast<f32>(code));
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn contact_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let n = params.n_particles;
    if (i >= n) { return; }
    var me = with_motion(flowing_geometry(i), i);
    me.lo = position_residuals[i].xyz;
    let rebuilt = atomicLoad(&control[C_REBUILT]) != 0u;
    // Springs stretch by v_t Δt in a step, not in the evaluation that starts a run.
    let stretch_time = select(0.0, params.dt, atomicLoad(&control[C_STRETCH_SPRINGS]) != 0u);
    let count = neighbour_counts[i];
    var f = vec3<f32>(0.0);
    var tau = vec3<f32>(0.0);
    var fixed = vec3<f32>(0.0);
    var worst = 0.0;
    for (var k = 0u; k < count; k = k + 1u) {
        let j = neighbours[slot_of(i, k)];
        var c: Contact;
        var pf: LawForce;
        var fi: vec3<f32>;
        var arm: vec3<f32>;
        var code: u32;
        var rmin: f32;
        if (j < n) {
            var other = flowing_geometry(j);
            let i_first = i < j;
            var a = other;
            var b = me;
            if (i_first) { a = me; b = other; }
            c = contact_of(a, b);
            // The partner's residual is loaded only where it can decide or change a
            // contact: without it the offset is off by |lo_j| ≤ ulp(x_j)/2 (plus a wrap's
            // ulp(L)), bounded by 2^-22 (|x_j|₁ + |L|₁) with margin, and the f32 rounding
            // of the coarse overlap by 1e-6 (r_a + r_b). Both threads of a pair skip only
            // where the exact overlap is negative, and both evaluate the contact from the
            // same full offsets otherwise, so their forces stay bitwise opposite.
            let l = params.box_size;
            let slack = 2.4e-7 * (dot(abs(other.x), vec3<f32>(1.0)) + l.x + l.y + l.z)
                + 1e-6 * (me.radius + other.radius);
            if (c.overlap > -slack) {
                other.lo = position_residuals[j].xyz;
                if (i_first) { b = other; } else { a = other; }
                c = contact_of(a, b);
            }
            if (c.hit) {
                other = with_motion(other, j);
                if (i_first) { b = other; } else { a = other; }
                var spring = vec3<f32>(0.0);
                if (FRICTION) { spring = old_spring(i, k, j, rebuilt); }
                let m_r = a.mass * b.mass / (a.mass + b.mass);
                pf = pair_force(a, b, c, m_r, spring, stretch_time);
                if (i_first) { fi = pf.force; arm = c.arm_a; } else { fi = -pf.force; arm = c.arm_b; }
            }
            code = j;
            rmin = min(me.radius, other.radius);
        } else {
            let bs = base_spheres[j - n];
            var b: Body;
            b.x = bs.xyz;
            b.u = vec3<f32>(1.0, 0.0, 0.0);
            b.half_core = 0.0;
            b.radius = bs.w;
            b.v = vec3<f32>(0.0);
            b.w = vec3<f32>(0.0);
            b.mass = 0.0;
            c = contact_of(me, b);
            if (c.hit) {
                var spring = vec3<f32>(0.0);
                if (FRICTION) { spring = old_spring(i, k, j, rebuilt); }
                pf = pair_force(me, b, c, me.mass, spring, stretch_time);
                fi = pf.force;
                arm = c.arm_a;
            }
            code = BASE_FLAG | (j - n);
            rmin = min(me.radius, bs.w);
        }
        if (c.hit) {
            f = f + fi;
            if (TRACTION && j >= n) { fixed = fixed + fi; }
            if (ROTATION) { tau = tau + cross(arm, fi); }
            worst = max(worst, c.overlap / rmin);
            if (RECORD && ((j < n && i < j) || j >= n)) { record(i, code, fi, me.x + arm); }
        }
        if (FRICTION) {
            var kept = vec3<f32>(0.0);
            if (c.hit) { kept = pf.spring; }
            springs[slot_of(i, k)] = vec4<f32>(kept, 0.0);
        }
    }
    if (WALL) {
        let wall_y = params.wall_y;
        var ends = 1u;
        if (RODS && me.half_core > 0.0) { ends = 2u; }
        for (var e = 0u; e < ends; e = e + 1u) {
            var tip = me.x;
            if (RODS) { tip = me.x + select(-me.half_core, me.half_core, e == 1u) * me.u; }
            // The height with the residual, as `centre_offset` (exact difference first).
            let overlap = me.radius - ((tip.y - wall_y) * params.one + me.lo.y);
            var kept = vec3<f32>(0.0);
            if (overlap > 0.0) {
                var c: Contact;
                c.hit = true;
                c.normal = vec3<f32>(0.0, 1.0, 0.0);
                c.overlap = overlap;
                c.arm_a = tip - me.x + vec3<f32>(0.0, wall_y - tip.y - 0.5 * overlap, 0.0);
                c.arm_b = vec3<f32>(0.0);
                var wall: Body;
                wall.v = vec3<f32>(0.0);
                wall.w = vec3<f32>(0.0);
                let pf = pair_force(me, wall, c, me.mass, wall_springs[2u * i + e].xyz,
                                    stretch_time);
                f = f + pf.force;
                if (TRACTION) { fixed = fixed + pf.force; }
                if (ROTATION) { tau = tau + cross(c.arm_a, pf.force); }
                worst = max(worst, overlap / me.radius);
                kept = pf.spring;
                if (RECORD) { record(i, select(WALL_END0, WALL_END1, e == 1u), pf.force, me.x + c.arm_a); }
            }
            if (FRICTION) { wall_springs[2u * i + e] = vec4<f32>(kept, 0.0); }
        }
    }
    forces[i] = vec4<f32>(f, 0.0);
    if (TRACTION) { fixed_forces[i] = vec4<f32>(fixed, 0.0); }
    if (ROTATION) { torques[i] = vec4<f32>(tau, 0.0); }
    if (worst > 0.0) { atomicMax(&control[C_MAX_OVERLAP], bitcast<u32>(worst)); }
    if (worst > params.overlap_stop) { flag_blowup(i, BLOWUP_OVERLAP); }
    if (!is_finite3(f) || !is_finite3(tau)) { flag_blowup(i, BLOWUP_NON_FINITE); }
}
