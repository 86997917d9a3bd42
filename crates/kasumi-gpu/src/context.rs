//! The headless context: choosing an adapter and requesting its device.
//!
//! kasumi accumulates in `Rgba32Float`, which needs [`wgpu::Features::FLOAT32_BLENDABLE`]
//! (docs/model.md §3.3: fp16 loses thin splats). The default choice is the adapter that has it, ranked
//! by device type (discrete, integrated, virtual, other, CPU) and then by backend (Vulkan first:
//! on Mesa the GL llvmpipe adapter lacks the feature while the Vulkan one has it). The device is
//! requested with the adapter's own limits, since `Limits::default()` caps buffers at 256 MiB.
//! `KASUMI_ADAPTER=substring` (or [`AdapterRequest::name_contains`]) picks an adapter by name.

use crate::error::GpuError;

/// Environment variable that selects an adapter whose name contains its value
/// (case-insensitive), e.g. `KASUMI_ADAPTER=llvmpipe`.
pub const ADAPTER_ENV: &str = "KASUMI_ADAPTER";

/// Which adapter to use.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AdapterRequest {
    /// Only adapters whose name contains this (case-insensitive); `None`: any.
    pub name_contains: Option<String>,
}

impl AdapterRequest {
    /// The request [`ADAPTER_ENV`] describes (any adapter when it is unset or empty).
    #[must_use]
    pub fn from_env() -> Self {
        let name_contains = std::env::var(ADAPTER_ENV).ok().filter(|s| !s.trim().is_empty());
        Self { name_contains }
    }

    /// Where an adapter with `info` and `features` ranks for this request (lower is better:
    /// device type, then backend), or `None` when it lacks `FLOAT32_BLENDABLE` or the name does
    /// not match. [`GpuContext::new`] takes the best; an app that creates its own device (the
    /// viewer, through eframe) ranks with the same rule.
    #[must_use]
    pub fn rank(&self, info: &wgpu::AdapterInfo, features: wgpu::Features) -> Option<(u8, u8)> {
        let blendable = features.contains(wgpu::Features::FLOAT32_BLENDABLE);
        let named = self.name_contains.as_ref().is_none_or(|n| info.name.to_lowercase().contains(&n.to_lowercase()));
        (blendable && named).then(|| (device_rank(info.device_type), backend_rank(info.backend)))
    }

    fn describe(&self) -> String {
        match &self.name_contains {
            Some(n) => format!("named like {n:?} with FLOAT32_BLENDABLE (from the option or {ADAPTER_ENV})"),
            None => "with FLOAT32_BLENDABLE".to_string(),
        }
    }
}

/// A device and queue on the chosen adapter.
#[derive(Debug)]
pub struct GpuContext {
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The device, with [`wgpu::Features::FLOAT32_BLENDABLE`] and the adapter's limits.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
}

fn device_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn backend_rank(b: wgpu::Backend) -> u8 {
    match b {
        wgpu::Backend::Vulkan => 0,
        wgpu::Backend::Metal => 1,
        wgpu::Backend::Dx12 => 2,
        wgpu::Backend::Gl => 3,
        _ => 4,
    }
}

impl GpuContext {
    /// Chooses an adapter for `request` and opens its device; [`GpuError::NoAdapter`] lists what
    /// was found when nothing fits.
    pub fn new(request: &AdapterRequest) -> Result<Self, GpuError> {
        pollster::block_on(Self::new_async(request))
    }

    /// [`GpuContext::new`], for async callers.
    pub async fn new_async(request: &AdapterRequest) -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
        let mut found = Vec::new();
        let mut best: Option<(wgpu::Adapter, (u8, u8))> = None;
        for adapter in adapters {
            let info = adapter.get_info();
            let blendable = adapter.features().contains(wgpu::Features::FLOAT32_BLENDABLE);
            found.push(format!(
                "{} ({:?}, {:?}{})",
                info.name,
                info.backend,
                info.device_type,
                if blendable { "" } else { ", no FLOAT32_BLENDABLE" }
            ));
            let Some(rank) = request.rank(&info, adapter.features()) else { continue };
            if best.as_ref().is_none_or(|(_, b)| rank < *b) {
                best = Some((adapter, rank));
            }
        }
        let Some((adapter, _)) = best else {
            return Err(GpuError::NoAdapter { wanted: request.describe(), found });
        };
        let info = adapter.get_info();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("kasumi"),
                required_features: wgpu::Features::FLOAT32_BLENDABLE,
                required_limits: adapter.limits(),
                ..Default::default()
            })
            .await
            .map_err(|source| GpuError::RequestDevice { adapter: info.name.clone(), source })?;
        Ok(Self { adapter, device, queue, info })
    }

    /// `name (backend)`, for `--stats`: `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    #[must_use]
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// The adapter's full description.
    #[must_use]
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }
}
