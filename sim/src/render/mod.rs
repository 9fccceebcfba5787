//! Off-screen rendering with wgpu: first-person RGB, instance-id masks and planar depth from
//! one pass, many views per submission; top-down maps; augmented-reality composites.
//!
//! Meshes come from the world's own colliders (one unit-mesh instance per collider part), so
//! what the camera sees is what the physics collides with.

pub mod ar;
pub mod bench;
pub mod camera;
mod device;
mod frame;
pub mod mesh;
mod renderer;
pub mod scene;

pub use camera::{Camera, Intrinsics, Mount, Projection};
pub use device::RenderDevice;
pub use frame::{Frame, class_colour};
pub use renderer::{Pending, Renderer, ViewRequest};
pub use scene::{Lighting, Randomisation, Scene};

/// Rendering errors.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No GPU or software adapter could be found.
    #[error(
        "no graphics adapter found ({0}). On a CPU-only Debian or Ubuntu machine install Mesa's \
         software Vulkan driver: `apt-get install mesa-vulkan-drivers libvulkan1` (or set \
         WGPU_BACKEND=gl to use llvmpipe through EGL)"
    )]
    NoAdapter(String),
    /// The device could not be created or failed.
    #[error("graphics device: {0}")]
    Device(String),
    /// A batch with no views.
    #[error("a render batch needs at least one view")]
    EmptyBatch,
    /// Views of one batch have different image sizes or projections.
    #[error("all views of a batch must have the same image size and projection")]
    MixedSizes,
    /// Zero-sized images.
    #[error("image size {0}x{1} is invalid")]
    ImageSize(u32, u32),
    /// More than two batches submitted without waiting.
    #[error("two batches are already pending: wait for one first")]
    TooManyPending,
    /// An image file could not be written or read.
    #[error("image file {0}")]
    Image(String),
}
