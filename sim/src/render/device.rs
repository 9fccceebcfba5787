//! A headless wgpu device: no window, no display server.
//!
//! Honours wgpu's environment overrides: `WGPU_BACKEND` (e.g. `vulkan`, `gl`),
//! `WGPU_ADAPTER_NAME` (substring of the adapter name), `WGPU_POWER_PREF`, and
//! `WGPU_DEBUG`/`WGPU_VALIDATION` for wgpu's instance flags. On a CPU-only Linux machine the
//! adapter is Mesa's lavapipe (Vulkan, package `mesa-vulkan-drivers`) or llvmpipe (GL).

use super::RenderError;

/// The device and what it runs on.
pub struct RenderDevice {
    /// The wgpu device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's description.
    pub info: wgpu::AdapterInfo,
}

impl std::fmt::Debug for RenderDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RenderDevice")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .finish()
    }
}

impl RenderDevice {
    /// Creates a device on the adapter the environment selects (or the default one).
    pub fn new() -> Result<Self, RenderError> {
        // Without WGPU_BACKEND, try the native APIs (Vulkan/Metal/DX12) first and GL only if
        // none offers an adapter: probing GL initialises EGL, which is slow and noisy on
        // headless machines.
        let explicit = wgpu::Backends::from_env();
        let attempts = match explicit {
            Some(b) => vec![b],
            None => vec![wgpu::Backends::PRIMARY, wgpu::Backends::GL],
        };
        let mut last_error = String::from("no backend tried");
        let mut found = None;
        for backends in attempts {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle().with_env();
            desc.backends = backends;
            // Validation layers only when asked for (wgpu turns them on in debug builds, and
            // the tests run with debug assertions).
            desc.flags = wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL.with_env();
            let instance = wgpu::Instance::new(desc);
            match pollster::block_on(wgpu::util::initialize_adapter_from_env_or_default(
                &instance, None,
            )) {
                Ok(a) => {
                    found = Some(a);
                    break;
                }
                Err(e) => last_error = format!("{backends:?}: {e}"),
            }
        }
        let adapter = found.ok_or(RenderError::NoAdapter(last_error))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("aviary-render"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| RenderError::Device(e.to_string()))?;
        tracing::info!(adapter = %info.name, backend = ?info.backend, device_type = ?info.device_type, driver = %info.driver_info, "render device");
        Ok(Self {
            device,
            queue,
            info,
        })
    }

    /// The adapter's name (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)").
    pub fn adapter_name(&self) -> &str {
        &self.info.name
    }

    /// The backend in lower case (`vulkan`, `gl`, ...).
    pub fn backend_name(&self) -> String {
        format!("{:?}", self.info.backend).to_lowercase()
    }
}
