//! Errors of the GPU renderer.

use thiserror::Error;

/// Why the GPU renderer could not run; callers (the CLI) fall back to the CPU compositor.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter fits the request.
    #[error(
        "no GPU adapter {wanted}; adapters found: {}. Install a Vulkan driver (e.g. Mesa lavapipe: \
         `apt-get install mesa-vulkan-drivers`), or set KASUMI_ADAPTER to a substring of one of the names above",
        if found.is_empty() { "none".to_string() } else { found.join("; ") }
    )]
    NoAdapter {
        /// What was asked for (`with FLOAT32_BLENDABLE`, `named like "nvidia"`).
        wanted: String,
        /// Every adapter seen, with its backend and whether it has the needed feature.
        found: Vec<String>,
    },
    /// The adapter refused to create a device.
    #[error("the adapter {adapter} refused a device: {source}")]
    RequestDevice {
        /// The adapter's name.
        adapter: String,
        /// wgpu's reason.
        source: wgpu::RequestDeviceError,
    },
    /// The stream does not fit the renderer's expectations.
    #[error("splat stream: {0}")]
    Stream(String),
    /// The target cannot be read back or rendered to.
    #[error("target: {0}")]
    Target(String),
    /// Waiting for the device or mapping the readback buffer failed.
    #[error("readback failed: {0}")]
    Readback(String),
}
