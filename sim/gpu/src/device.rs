//! The wgpu device: adapter selection and device creation (blocking).

use std::sync::{Arc, Mutex};

use chute_model::engine::EngineError;

/// An open device with its queue.
pub struct Gpu {
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter name and backend, for reports.
    pub description: String,
    /// The first uncaptured device error (validation, out of memory), if any.
    pub error: Arc<Mutex<Option<String>>>,
}

/// The instance descriptor: wgpu's defaults and environment, without wgpu's validation of
/// indirect dispatches. That validation adds a dispatch, two barriers and bind-group
/// changes to each of the 7 indirect dispatches of every step, and on Mesa llvmpipe the
/// process grew by ~0.33 MB per step without bound (18 GB over the 50k steps of the resume
/// test, until the machine swapped and the run stalled); it also made a 64-rod step 20×
/// slower. The engine needs no such validation: `cells::decide` writes workgroup counts of
/// at most 65535 (the WebGPU limit), since the host bounds the bodies in
/// `GpuEngine::with_capacity` and the cells in `layout::grid_for`.
fn instance_descriptor() -> wgpu::InstanceDescriptor {
    let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    descriptor
        .flags
        .remove(wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL);
    descriptor
}

/// The adapter the engine opens: wgpu's high-performance choice (a hardware GPU where
/// there is one, else Mesa's llvmpipe), or `None` without any Vulkan driver.
pub fn preferred_adapter() -> Option<wgpu::Adapter> {
    let instance = wgpu::Instance::new(instance_descriptor());
    pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        compatible_surface: None,
        apply_limit_buckets: false,
    }))
    .ok()
}

/// True when a wgpu adapter (hardware, or Mesa's llvmpipe) can be opened.
pub fn gpu_available() -> bool {
    preferred_adapter().is_some()
}

impl Gpu {
    /// Opens the preferred adapter with its full limits (the engine binds more storage
    /// buffers per stage than the WebGPU defaults allow).
    pub fn open() -> Result<Gpu, EngineError> {
        let adapter = preferred_adapter().ok_or_else(|| {
            EngineError::Device(
                "no wgpu adapter found: install a Vulkan driver (on Debian/Ubuntu \
                 `apt-get install libvulkan1 mesa-vulkan-drivers` for llvmpipe)"
                    .into(),
            )
        })?;
        let info = adapter.get_info();
        check_storage_buffers(&info, &adapter.limits())?;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("chute-gpu"),
            // Timestamps only for `GpuEngine::stage_times`; requesting them changes nothing else.
            required_features: adapter.features() & crate::timing::FEATURES,
            required_limits: adapter.limits(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| EngineError::Device(format!("request_device on {}: {e}", info.name)))?;
        let error = Arc::new(Mutex::new(None));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink.lock().expect("error slot poisoned");
            slot.get_or_insert_with(|| e.to_string());
        }));
        Ok(Gpu {
            device,
            queue,
            description: format!("{} ({:?})", info.name, info.backend),
            error,
        })
    }
}

/// Storage buffers the engine binds in one compute stage (every binding of group 0 but the
/// uniform run constants).
fn storage_buffers_needed() -> u32 {
    crate::layout::binding::ALL
        .iter()
        .filter(|b| !matches!(b.access, crate::wgsl::Access::Uniform))
        .count() as u32
}

/// The refusal of an adapter that cannot bind the engine's storage buffers in one stage
/// (wgpu's GL backend and WebGPU's defaults allow 8–16): named, with the way out, before
/// any buffer is made, rather than wgpu's validation error at the first bind group.
fn check_storage_buffers(
    info: &wgpu::AdapterInfo,
    limits: &wgpu::Limits,
) -> Result<(), EngineError> {
    let needed = storage_buffers_needed();
    let offered = limits.max_storage_buffers_per_shader_stage;
    if offered >= needed {
        return Ok(());
    }
    Err(EngineError::Device(format!(
        "adapter {} ({:?}) offers {offered} storage buffers per compute stage; the GPU engine \
         binds {needed}: use a Vulkan driver (on a machine without a GPU, Mesa's llvmpipe: \
         `apt-get install libvulkan1 mesa-vulkan-drivers`) or the CPU engine",
        info.name, info.backend
    )))
}

impl Gpu {
    /// The first device error since the last call, as an engine error.
    pub fn take_error(&self) -> Result<(), EngineError> {
        match self.error.lock().expect("error slot poisoned").take() {
            Some(e) => Err(EngineError::Device(e)),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn adapter_info() -> wgpu::AdapterInfo {
        wgpu::AdapterInfo {
            name: "test adapter".into(),
            ..wgpu::AdapterInfo::new(wgpu::DeviceType::Other, wgpu::Backend::Gl)
        }
    }

    #[test]
    fn an_adapter_with_too_few_storage_buffers_is_refused_by_name_and_limit() {
        let limits = wgpu::Limits {
            max_storage_buffers_per_shader_stage: 16,
            ..wgpu::Limits::default()
        };
        let message = check_storage_buffers(&adapter_info(), &limits)
            .expect_err("16 storage buffers cannot hold the engine's bindings")
            .to_string();
        assert!(message.contains("test adapter"), "{message}");
        assert!(message.contains("offers 16"), "{message}");
        assert!(
            message.contains(&format!("binds {}", storage_buffers_needed())),
            "{message}"
        );
    }

    #[test]
    fn an_adapter_with_enough_storage_buffers_passes() {
        let limits = wgpu::Limits {
            max_storage_buffers_per_shader_stage: storage_buffers_needed(),
            ..wgpu::Limits::default()
        };
        assert!(check_storage_buffers(&adapter_info(), &limits).is_ok());
        assert_eq!(storage_buffers_needed(), crate::layout::binding::COUNT - 1);
    }
}
