//! Errors of the GPU renderer, and the error scopes that turn wgpu's errors into them.
//!
//! wgpu reports most failures (out of memory, a size beyond the device's limits, a lost device)
//! not as return values but to the device's error handler, whose default panics. kasumi-gpu
//! runs every allocation, upload and submission inside [`checked`]'s error scopes, and the
//! devices it creates ([`crate::GpuContext`]) record whatever escapes a scope, so every such
//! failure reaches the caller as a [`GpuError`].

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
    /// The device (or the host, for the image) had no memory for an allocation.
    #[error(
        "out of memory {during}: {detail}. Smaller tiles (HeadlessRenderer::with_max_tile) or the CPU \
         compositor need less GPU memory"
    )]
    OutOfMemory {
        /// What kasumi was doing (`allocating the 4096×4096 Rgba32Float tile target`).
        during: String,
        /// wgpu's report.
        detail: String,
    },
    /// wgpu refused an operation: a size beyond the device's limits, an invalid resource.
    #[error("wgpu refused {during}: {detail}")]
    Validation {
        /// What kasumi was doing.
        during: String,
        /// wgpu's description.
        detail: String,
    },
    /// The driver failed in a way WebGPU does not classify (e.g. a system limit).
    #[error("internal GPU error {during}: {detail}")]
    Internal {
        /// What kasumi was doing.
        during: String,
        /// wgpu's description.
        detail: String,
    },
    /// The device was lost (driver reset, device destroyed); it cannot render again and a new
    /// [`crate::GpuContext`] is needed.
    #[error("the GPU device was lost ({reason}): {message}")]
    DeviceLost {
        /// wgpu's reason (`Unknown`, `Destroyed`).
        reason: String,
        /// The driver's message.
        message: String,
    },
}

impl GpuError {
    /// The error of `error`, raised while doing `during`.
    #[must_use]
    pub fn from_wgpu(during: impl Into<String>, error: &wgpu::Error) -> Self {
        let during = during.into();
        // wgpu's Display of an out-of-memory error is only "Out of Memory"; its sources say
        // which call failed and why.
        let detail = chain(error);
        match error {
            wgpu::Error::OutOfMemory { .. } => Self::OutOfMemory { during, detail },
            wgpu::Error::Validation { .. } => Self::Validation { during, detail },
            wgpu::Error::Internal { .. } => Self::Internal { during, detail },
        }
    }
}

/// `error` and its sources, one line.
fn chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string().trim().to_string();
    let mut source = error.source();
    while let Some(e) = source {
        let line = e.to_string();
        let line = line.trim();
        // wgpu's descriptions already hold their sources' text.
        if !line.is_empty() && !text.contains(line) {
            text.push_str(": ");
            text.push_str(line);
        }
        source = e.source();
    }
    // One line, without the trailing full stop the messages above add their own after.
    text.split_whitespace().collect::<Vec<_>>().join(" ").trim_end_matches('.').to_string()
}

/// Runs `f`, which uses `device`, inside out-of-memory, validation and internal error scopes,
/// and returns its value or the error the scopes caught (`during` says what `f` does, for the
/// message). Resources `f` returns alongside an error are invalid and must not be used; wgpu
/// drops them safely.
///
/// Error scopes are per thread: only what `f` does on the calling thread is caught.
pub fn checked<T>(
    device: &wgpu::Device,
    during: impl FnOnce() -> String,
    f: impl FnOnce() -> T,
) -> Result<T, GpuError> {
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let internal = device.push_error_scope(wgpu::ErrorFilter::Internal);
    let value = f();
    // Scopes pop in reverse order; the futures are ready at once on native backends.
    let errors =
        [pollster::block_on(internal.pop()), pollster::block_on(validation.pop()), pollster::block_on(oom.pop())];
    // Out of memory first: a failed allocation makes its later uses invalid, and the
    // allocation is the cause.
    match errors.into_iter().flatten().min_by_key(|e| !matches!(e, wgpu::Error::OutOfMemory { .. })) {
        Some(e) => Err(GpuError::from_wgpu(during(), &e)),
        None => Ok(value),
    }
}
