//! Choosing where tensors live: burn's `flex` CPU backend by default, GPU backends when
//! compiled in (`vulkan`, `cuda` cargo features). The choice is made at run time from a name
//! (`--device`) or `AVIARY_DEVICE`, and logged.

pub use burn::tensor::Device;

use crate::LearnError;

/// Backends this build can use, in the order `auto` prefers them.
pub fn available() -> Vec<&'static str> {
    [
        #[cfg(feature = "cuda")]
        "cuda",
        #[cfg(feature = "vulkan")]
        "vulkan",
        "flex",
    ]
    .to_vec()
}

/// The device called `name` (`flex`, `vulkan`, `cuda`, or `auto` for the first available),
/// or the one `AVIARY_DEVICE` names when `name` is `None`.
pub fn select(name: Option<&str>) -> Result<(Device, &'static str), LearnError> {
    let env = std::env::var("AVIARY_DEVICE").ok();
    let wanted = name
        .map(str::to_string)
        .or(env)
        .unwrap_or_else(|| "flex".to_string());
    let wanted = if wanted == "auto" {
        available()[0].to_string()
    } else {
        wanted
    };
    let (device, label) = match wanted.as_str() {
        "flex" | "cpu" => (Device::flex(), "flex"),
        #[cfg(feature = "vulkan")]
        "vulkan" => (
            Device::vulkan(burn::tensor::DeviceKind::default()),
            "vulkan",
        ),
        #[cfg(feature = "cuda")]
        "cuda" => (Device::cuda(0), "cuda"),
        other => {
            return Err(LearnError::Device(format!(
                "unknown or not compiled-in device {other:?}; this build has: {}",
                available().join(", ")
            )));
        }
    };
    tracing::info!(device = label, "learner device");
    Ok((device, label))
}
