struct Tangential {
    force: vec3<f32>,
    spring: vec3<f32>,
};

// The history spring with the Coulomb cap (model.md §3 steps 1–4, the f64 reference in
// tangential.rs): rotate ξ into the tangent plane keeping its length, stretch, trial force
// −k_t ξ − dashpot, cap at μ |F_n|.
fn tangential_force(spring_old: vec3<f32>, n: vec3<f32>, vt: vec3<f32>, dashpot: vec3<f32>,
                    f_n: f32, stretch_time: f32) -> Tangential {
    let k_t = params.law.k_t;
    var xi = spring_old - dot(spring_old, n) * n;
    let old_len2 = dot(spring_old, spring_old);
    let new_len2 = dot(xi, xi);
    // A projection below 1e-6 of the old length (f32 round-off of a spring along the new
    // normal) resets the spring rather than amplifying noise.
    if (new_len2 > 1e-12 * old_len2) {
        xi = xi * sqrt(old_len2 / new_len2);
    } else {
        xi = vec3<f32>(0.0);
    }
    xi = xi + vt * stretch_time;
    var ft = -k_t * xi - dashpot;
    let limit = params.law.mu * abs(f_n);
    let ft2 = dot(ft, ft);
    if (ft2 > limit * limit) {
        ft = ft * (limit / sqrt(ft2));
        xi = -(ft + dashpot) / k_t;
    }
    var out: Tangential;
    out.force = ft;
    out.spring = xi;
    return out;
}
