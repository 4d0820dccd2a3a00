// Normal force of the linear spring (model.md §3, the f64 reference in normal.rs): k_n δ.
fn normal_force(overlap: f32) -> f32 {
    return params.law.k_n * overlap;
}
