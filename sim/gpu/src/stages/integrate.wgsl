// Time integration (engine.rs steps 1, 2 and 5): velocity Verlet for the centres, the
// exact torque-free motion of a symmetric top for rods (a sphere's orientation is not
// integrated).

// Hamilton product a ⊗ b of (x, y, z, w) quaternions.
fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(
        a.w * b.xyz + b.w * a.xyz + cross(a.xyz, b.xyz),
        a.w * b.w - dot(a.xyz, b.xyz),
    );
}

// The exact torque-free motion of a rod (a symmetric top, model.md §4) over Δt:
// q ← exp(Δt L/(2 I_⊥)) q exp(Δt Ω x̂/2), Ω = (L·u)(1/I_∥ − 1/I_⊥): a precession about
// the fixed L and a spin about the rod's axis.
fn free_top(q: vec4<f32>, l: vec3<f32>, s: Species) -> vec4<f32> {
    let spin = params.dt * dot(l, axis_of(q))
        * (s.inv_inertia_parallel - s.inv_inertia_perpendicular);
    let about_axis = vec4<f32>(sin(0.5 * spin), 0.0, 0.0, cos(0.5 * spin));
    let p = params.dt * s.inv_inertia_perpendicular * l;
    let angle = length(p);
    var about_l = vec4<f32>(0.0, 0.0, 0.0, 1.0);
    if (angle > 0.0) {
        about_l = vec4<f32>(p * (sin(0.5 * angle) / angle), cos(0.5 * angle));
    }
    return normalize(quat_mul(quat_mul(about_l, q), about_axis));
}

// Half kick of velocity and spin with the forces of the current configuration.
fn half_kick(i: u32, s: Species) {
    let h = 0.5 * params.dt;
    let f = forces[i].xyz;
    var v = velocities[i].xyz;
    v = v + h * (f * s.inv_mass + params.gravity);
    velocities[i] = vec4<f32>(v, 0.0);
    if (ROTATION) {
        let tau = torques[i].xyz;
        if (RODS) {
            let l = angular_momenta[i].xyz + h * tau;
            angular_momenta[i] = vec4<f32>(l, 0.0);
        } else {
            let w = omegas[i].xyz + h * tau * s.inv_inertia_perpendicular;
            omegas[i] = vec4<f32>(w, 0.0);
        }
    }
}

// The drift x ← x + Δt v as a compensated (two-sum) update of (hi, lo): in plain f32 a
// displacement of ~1e-5 added to x ~ 1 loses up to half an ulp (6e-8) every step, a
// systematic error of ~5e-4 l over 10^3 steps (measured against the f64 engine); the
// residual lo keeps the lost bits. Periodic axes wrap hi into [0, L) with the rounding of
// the wrap moved into lo as well.
//
// The shader compilers (llvmpipe's LLVM at least) reassociate float arithmetic and fold
// y − ((hi0 + y) − hi0) to 0; multiplying by a uniform 1.0 they cannot see through keeps
// the rounding step.
fn drift(i: u32, inc: vec3<f32>) -> vec3<f32> {
    let one = params.one;
    let hi0 = positions[i].xyz;
    let y = position_residuals[i].xyz + inc;
    var hi = (hi0 + y) * one;
    var lo = y - (hi - hi0) * one;
    let l = params.box_size;
    for (var k = 0u; k < 3u; k = k + 1u) {
        if (params.periodic[k] != 0u) {
            if (hi[k] < 0.0) {
                let t = (hi[k] + l[k]) * one;
                lo[k] = lo[k] + (hi[k] - (t - l[k]) * one);
                hi[k] = t;
            }
            // Exact for hi in [L, 2L) (Sterbenz); also catches hi + L rounding to L.
            if (hi[k] >= l[k]) { hi[k] = hi[k] - l[k]; }
        }
    }
    position_residuals[i] = vec4<f32>(lo, 0.0);
    return hi;
}

// Steps 5 (of the previous step, when CLOSE_PREVIOUS_STEP), 1 and 2; flags a neighbour
// rebuild when a core tip moved more than skin/2 since the last build.
@compute @workgroup_size(WORKGROUP_SIZE)
fn kick_drift(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n_particles) { return; }
    let s = species_of(i);
    if (CLOSE_PREVIOUS_STEP) { half_kick(i, s); }
    half_kick(i, s);
    let x = drift(i, params.dt * velocities[i].xyz);
    positions[i] = vec4<f32>(x, positions[i].w);
    var u = vec3<f32>(1.0, 0.0, 0.0);
    // Only rods turn: a sphere's orientation has no effect on its motion and is not
    // integrated (model.md §4); rod scenes turn their spheres as rods of zero core.
    if (RODS) {
        let l = angular_momenta[i].xyz;
        let q = free_top(orientations[i], l, s);
        omegas[i] = vec4<f32>(rod_omega(q, l, s), 0.0);
        orientations[i] = q;
        u = axis_of(q);
    }
    if (!is_finite3(x)) { flag_blowup(i, BLOWUP_NON_FINITE); }
    let half_skin = 0.5 * params.skin;
    var moved = length(minimum_image(x - tip_references[tip_slot(i, 0u)].xyz)) > half_skin;
    if (RODS) {
        let tip0 = x - s.half_core * u;
        let tip1 = x + s.half_core * u;
        moved = length(minimum_image(tip0 - tip_references[tip_slot(i, 0u)].xyz)) > half_skin
            || length(minimum_image(tip1 - tip_references[tip_slot(i, 1u)].xyz)) > half_skin;
    }
    if (moved) { atomicOr(&control[C_REBUILD_REQUEST], 1u); }
}

// Step 5 alone: the closing half kick of the last step of a call.
@compute @workgroup_size(WORKGROUP_SIZE)
fn kick(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n_particles) { return; }
    let s = species_of(i);
    half_kick(i, s);
    if (RODS) {
        omegas[i] = vec4<f32>(rod_omega(orientations[i], angular_momenta[i].xyz, s), 0.0);
    }
}
