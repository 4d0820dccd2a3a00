// The contact law on the GPU (model.md §3), composed from the sub-models the registry
// (registry.rs) includes ahead of this file: normal_force, normal_dashpot and
// tangential_dashpot, tangential_force. The f64 reference is `contact_force` in mod.rs.

struct LawForce {
    force: vec3<f32>,    // on the first body
    spring: vec3<f32>,   // the updated tangential spring (zero without friction)
};

// The force F_n n + F_t of a contact of normal n and overlap δ with relative velocity
// v_rel at the contact point; spring_old is its tangential spring before this step, which
// stretches over stretch_time (Δt in a step, 0 in the evaluation that starts a run).
fn contact_law(n: vec3<f32>, overlap: f32, v_rel: vec3<f32>, reduced_mass: f32,
               spring_old: vec3<f32>, stretch_time: f32) -> LawForce {
    let vn = dot(v_rel, n);
    var f_n = normal_force(overlap);
    if (DAMPING) { f_n = f_n - normal_dashpot(reduced_mass, vn); }
    var out: LawForce;
    out.force = f_n * n;
    out.spring = vec3<f32>(0.0);
    if (FRICTION) {
        let vt = v_rel - vn * n;
        var dashpot = vec3<f32>(0.0);
        if (DAMPING) { dashpot = tangential_dashpot(reduced_mass, vt); }
        let t = tangential_force(spring_old, n, vt, dashpot, f_n, stretch_time);
        out.force = out.force + t.force;
        out.spring = t.spring;
    }
    return out;
}
