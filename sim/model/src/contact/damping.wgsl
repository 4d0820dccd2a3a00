// Dashpot of the viscous damping (model.md §3, the f64 reference in damping.rs): γ_n m_r v_n
// along the normal, γ_t m_r v_t across it.
fn normal_dashpot(reduced_mass: f32, vn: f32) -> f32 {
    return params.law.gamma_n * reduced_mass * vn;
}

fn tangential_dashpot(reduced_mass: f32, vt: vec3<f32>) -> vec3<f32> {
    return params.law.gamma_t * reduced_mass * vt;
}
