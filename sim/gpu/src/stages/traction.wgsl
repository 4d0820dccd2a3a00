// Base traction (Engine::base_traction): the base and wall forces that the force pass of
// the last step wrote per particle, summed in place by a tree of fixed shape. Pass p adds
// the entries k·256^p (k = 256 w … 256 w + 255) of workgroup w pairwise, halving the
// stride within the workgroup, and stores the sum at entry 256 w·256^p; after the last
// pass entry 0 holds the total. No atomics and no scheduling enter the order of the
// additions, so repeated runs give the same bits; the depth is log₂ N additions.

var<workgroup> sums: array<vec3<f32>, REDUCTION_THREADS>;

@compute @workgroup_size(REDUCTION_THREADS)
fn sum_fixed_forces(@builtin(local_invocation_id) lid: vec3<u32>,
                    @builtin(workgroup_id) wid: vec3<u32>) {
    let first = wid.x * REDUCTION_THREADS;
    let k = (first + lid.x) * REDUCTION_STRIDE;
    var v = vec3<f32>(0.0);
    if (k < params.n_particles) { v = fixed_forces[k].xyz; }
    sums[lid.x] = v;
    workgroupBarrier();
    for (var half = REDUCTION_THREADS / 2u; half > 0u; half = half / 2u) {
        if (lid.x < half) { sums[lid.x] = sums[lid.x] + sums[lid.x + half]; }
        workgroupBarrier();
    }
    if (lid.x == 0u) { fixed_forces[first * REDUCTION_STRIDE] = vec4<f32>(sums[0], 0.0); }
}
