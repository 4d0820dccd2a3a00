//! The adapter the GPU engine (f32) runs on, for the precision setting and the report (the
//! f32 branches themselves are a setting of [`crate::study::plateau`]).

/// What the adapter offers for double precision.
pub struct Adapter {
    /// Name and backend of the adapter the GPU engine runs on.
    pub description: String,
    /// Whether the adapter has `SHADER_F64`.
    pub shader_f64: bool,
}

/// The adapter wgpu picks (as the GPU engine does), if any.
pub fn adapter() -> Option<Adapter> {
    let adapter = chute_gpu::preferred_adapter()?;
    let info = adapter.get_info();
    Some(Adapter {
        description: format!("{} ({:?})", info.name, info.backend),
        shader_f64: adapter.features().contains(wgpu::Features::SHADER_F64),
    })
}
