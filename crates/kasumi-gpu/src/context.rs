//! The headless context: choosing an adapter and requesting its device.
//!
//! kasumi accumulates in `Rgba32Float`, which needs [`wgpu::Features::FLOAT32_BLENDABLE`]
//! (docs/model.md §3.3: fp16 loses thin splats). The default choice is the adapter that has it, ranked
//! by device type (discrete, integrated, virtual, other, CPU) and then by backend (Vulkan first:
//! on Mesa the GL llvmpipe adapter lacks the feature while the Vulkan one has it). The device is
//! requested with the adapter's own limits, since `Limits::default()` caps buffers at 256 MiB.
//! `KASUMI_ADAPTER=substring` (or [`AdapterRequest::name_contains`]) picks an adapter by name.
//!
//! wgpu's default handler of errors that no error scope catches panics, and a lost device is
//! only announced to a callback. The device gets its own handler and callback instead, which
//! record the first such error for [`GpuContext::take_uncaptured_error`] and the loss for
//! [`GpuContext::check_lost`]; the headless renderer returns both as [`GpuError`]s.

use std::sync::{Arc, Mutex, PoisonError};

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
    faults: Arc<Faults>,
}

/// What the device's handlers recorded.
#[derive(Debug, Default)]
struct Faults {
    /// The first error no scope caught since the last [`GpuContext::take_uncaptured_error`].
    uncaptured: Mutex<Option<GpuError>>,
    /// Why and how the device was lost: (reason, message).
    lost: Mutex<Option<(String, String)>>,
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
        let faults = Arc::new(Faults::default());
        let sink = Arc::clone(&faults);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut first = sink.uncaptured.lock().unwrap_or_else(PoisonError::into_inner);
            // The first error is the cause; later ones are usually its consequences.
            if first.is_none() {
                *first = Some(GpuError::from_wgpu("outside kasumi's error scopes", &e));
            }
        }));
        let sink = Arc::clone(&faults);
        device.set_device_lost_callback(move |reason, message| {
            *sink.lost.lock().unwrap_or_else(PoisonError::into_inner) = Some((format!("{reason:?}"), message));
        });
        Ok(Self { adapter, device, queue, info, faults })
    }

    /// The first wgpu error on this device that no error scope caught (from any thread) since
    /// the last call, which wgpu's default handler would have turned into a panic.
    pub fn take_uncaptured_error(&self) -> Option<GpuError> {
        self.faults.uncaptured.lock().unwrap_or_else(PoisonError::into_inner).take()
    }

    /// [`GpuError::DeviceLost`] once the device is lost (it stays lost).
    pub fn check_lost(&self) -> Result<(), GpuError> {
        match &*self.faults.lost.lock().unwrap_or_else(PoisonError::into_inner) {
            Some((reason, message)) => Err(GpuError::DeviceLost { reason: reason.clone(), message: message.clone() }),
            None => Ok(()),
        }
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

/// True when the adapter is a software rasteriser (lavapipe, llvmpipe): it runs on the CPU's
/// cores, beside the CPU compositor, so each stream goes to whichever is faster for it
/// ([`crate::faster_for`]).
#[must_use]
pub fn is_software_rasteriser(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}
