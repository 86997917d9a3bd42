//! The 3D view on egui's own wgpu device: splats accumulated offscreen, then tone-mapped into
//! egui's render pass. No read-back.
//!
//! The physical model composites premultiplied radiance in fp32 (docs/model.md §3.3), which needs a
//! blendable `Rgba32Float` target (`Features::FLOAT32_BLENDABLE`); egui's pass draws into the
//! 8-bit surface. So a frame is two passes on egui's command encoder:
//!
//! 1. **Accumulate** ([`GpuView::record`], from the paint callback's `prepare`): kasumi-gpu's
//!    [`SplatRenderer`] draws the uploaded stream, back to front, into an offscreen target of the
//!    compositing mode's format ([`TargetDesc::for_compositing`]: `Rgba32Float` for the physical
//!    blend, `Rgba8Unorm` for the paper's clamped 8-bit one), cleared to transparent black. It
//!    runs only when a new stream was uploaded, so repaints for the panel alone cost one
//!    fullscreen triangle.
//! 2. **Tone map** ([`GpuView::paint`], from the callback's `paint`): `shaders/tonemap.wgsl`
//!    draws one triangle over the callback's viewport, composites over the background, scales
//!    by `2^exposure` and applies the film's view transform (standard sRGB or AgX) —
//!    `kasumi_core::tone_map`, the PNG output's tone map. eframe picks a non-sRGB surface (`Rgba8Unorm`/`Bgra8Unorm`, egui
//!    blends in gamma space), so the shader encodes itself; on an sRGB target it writes linear
//!    values and lets the hardware encode.
//!
//! The accumulation may be smaller than the view (a lower internal resolution while the user
//! drags): the tone map then reads the texel under each pixel (nearest).
//!
//! Buffers grow only: the splat storage buffers are kept by the [`SplatRenderer`] and rewritten
//! in place (`Queue::write_buffer`), the accumulation is recreated only when its size or format
//! changes. The window keeps a [`GpuView`] in egui-wgpu's `callback_resources`; `kasumi view
//! --bench` drives the same type on a headless device ([`GpuView::render_offscreen`]).

use bytemuck::{Pod, Zeroable};
use eframe::egui_wgpu;
use eframe::wgpu;
use glam::Vec3;
use kasumi_core::ViewTransform;
use kasumi_core::scene::View;
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_gpu::{GpuError, ShaderPipeline, SplatRenderer, TargetDesc, colour_pass};

/// The WGSL of the tone-map pass.
pub const TONEMAP_SHADER: &str = include_str!("../shaders/tonemap.wgsl");

/// The tone-map uniform; layout matches `Tone` in `shaders/tonemap.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct ToneUniform {
    background: [f32; 3],
    scale: f32,
    origin: [f32; 2],
    view_size: [f32; 2],
    encode: u32,
    view: u32,
    pad: [u32; 2],
}

/// How the accumulation is shown, and where.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tone {
    /// Colour behind the volumes (linear).
    pub background: Vec3,
    /// Exposure in stops.
    pub exposure: f32,
    /// The view transform.
    pub view: ViewTransform,
    /// Top-left pixel of the view in the framebuffer.
    pub origin: [f32; 2],
    /// Size of the view in framebuffer pixels.
    pub view_size: [f32; 2],
}

/// The offscreen target splats accumulate into.
#[derive(Debug)]
struct Accumulation {
    view: wgpu::TextureView,
    format: wgpu::TextureFormat,
    size: [u32; 2],
}

/// Splat and tone-map pipelines on one device, and the stream they last uploaded.
#[derive(Debug)]
pub struct GpuView {
    /// Splat pipelines: physical, paper (created on first use).
    renderers: [Option<SplatRenderer>; 2],
    compositing: Compositing,
    accumulation: Option<Accumulation>,
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    uniform: wgpu::Buffer,
    bind_group: Option<wgpu::BindGroup>,
    output_format: wgpu::TextureFormat,
    /// A stream was uploaded and not yet drawn into the accumulation.
    pending: bool,
}

impl GpuView {
    /// True when `device` can accumulate physically (`FLOAT32_BLENDABLE`); without it the
    /// window falls back to the CPU compositor.
    #[must_use]
    pub fn supported(device: &wgpu::Device) -> bool {
        device.features().contains(wgpu::Features::FLOAT32_BLENDABLE)
    }

    /// Pipelines for a render pass whose colour target has `output_format` (egui's).
    #[must_use]
    pub fn new(device: &wgpu::Device, output_format: wgpu::TextureFormat) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("kasumi tone map"),
            source: wgpu::ShaderSource::Wgsl(TONEMAP_SHADER.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kasumi tone map"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(size_of::<ToneUniform>() as u64),
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    // Unfilterable: Rgba32Float is, without FLOAT32_FILTERABLE; read by textureLoad.
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kasumi tone map"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = ShaderPipeline {
            label: "kasumi tone map",
            module: &module,
            layout: Some(&pipeline_layout),
            fragment_entry: "fs_main",
            topology: wgpu::PrimitiveTopology::TriangleList,
            // Opaque: the view shows the background wherever the volumes are thin.
            target: wgpu::ColorTargetState { format: output_format, blend: None, write_mask: wgpu::ColorWrites::ALL },
            depth_stencil: None,
        }
        .create(device);
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kasumi tone map"),
            size: size_of::<ToneUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self {
            renderers: [None, None],
            compositing: Compositing::Physical,
            accumulation: None,
            pipeline,
            layout,
            uniform,
            bind_group: None,
            output_format,
            pending: false,
        }
    }

    /// Uploads `stream` for `view` (the accumulation's size is the view's), to be drawn by the
    /// next [`Self::record`]. The splat buffers are reused and grow only.
    pub fn upload(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        view: &View,
        stream: &SplatStream,
        compositing: Compositing,
    ) -> Result<(), GpuError> {
        let limit = device.limits().max_texture_dimension_2d;
        if view.width > limit || view.height > limit {
            return Err(GpuError::Target(format!(
                "view {}×{} exceeds the adapter's largest texture, {limit}×{limit}",
                view.width, view.height
            )));
        }
        let desc = TargetDesc::for_compositing(compositing);
        let size = [view.width, view.height];
        if self.accumulation.as_ref().is_none_or(|a| a.size != size || a.format != desc.format) {
            let (_, view) = kasumi_gpu::render_target(
                device,
                "kasumi accumulation",
                size,
                desc.format,
                wgpu::TextureUsages::TEXTURE_BINDING,
            );
            self.bind_group = Some(device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("kasumi tone map"),
                layout: &self.layout,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: self.uniform.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&view) },
                ],
            }));
            self.accumulation = Some(Accumulation { view, format: desc.format, size });
        }
        let slot = match compositing {
            Compositing::Physical => 0,
            Compositing::Paper => 1,
        };
        let renderer = self.renderers[slot].get_or_insert_with(|| SplatRenderer::new(device, &desc));
        renderer.prepare(device, queue, view, None, stream)?;
        self.compositing = compositing;
        self.pending = true;
        Ok(())
    }

    /// True once a stream has been uploaded (there is something to show).
    #[must_use]
    pub fn has_image(&self) -> bool {
        self.accumulation.is_some()
    }

    /// Size of the accumulation (the internal resolution), `[0, 0]` before the first upload.
    #[must_use]
    pub fn internal_size(&self) -> [u32; 2] {
        self.accumulation.as_ref().map_or([0, 0], |a| a.size)
    }

    /// Writes the tone-map uniform (takes effect at the next submission).
    pub fn set_tone(&self, queue: &wgpu::Queue, tone: &Tone) {
        let uniform = ToneUniform {
            background: tone.background.to_array(),
            scale: tone.exposure.exp2(),
            origin: tone.origin,
            view_size: tone.view_size,
            encode: u32::from(!self.output_format.is_srgb()),
            view: match tone.view {
                ViewTransform::Standard => 0,
                ViewTransform::Agx => 1,
            },
            pad: [0; 2],
        };
        queue.write_buffer(&self.uniform, 0, bytemuck::bytes_of(&uniform));
    }

    /// Draws the uploaded stream into the accumulation (cleared first) if it has not been
    /// drawn yet; true when it recorded.
    pub fn record(&mut self, encoder: &mut wgpu::CommandEncoder) -> bool {
        let slot = match self.compositing {
            Compositing::Physical => 0,
            Compositing::Paper => 1,
        };
        let (Some(target), Some(renderer), true) = (&self.accumulation, &self.renderers[slot], self.pending) else {
            return false;
        };
        // An empty pass clears; the splats then blend over transparent black.
        drop(colour_pass(encoder, "kasumi clear", &target.view, wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT)));
        renderer.record(encoder, &target.view);
        self.pending = false;
        true
    }

    /// Draws the tone-mapped accumulation over the pass's viewport.
    pub fn paint(&self, pass: &mut wgpu::RenderPass<'_>) {
        if let Some(bind_group) = &self.bind_group {
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.draw(0..3, 0..1);
        }
    }

    /// One whole frame into `target` (a view of a texture of the output format), submitted:
    /// what the paint callback does inside egui's frame, for `kasumi view --bench`. Returns
    /// when the device has finished it, so that the time measured is the frame's.
    pub fn render_offscreen(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        target: &wgpu::TextureView,
        tone: &Tone,
    ) -> Result<(), GpuError> {
        self.set_tone(queue, tone);
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("kasumi view") });
        self.record(&mut encoder);
        {
            let mut pass =
                colour_pass(&mut encoder, "kasumi tone map", target, wgpu::LoadOp::Clear(wgpu::Color::BLACK));
            self.paint(&mut pass);
        }
        queue.submit([encoder.finish()]);
        device.poll(wgpu::PollType::wait_indefinitely()).map(drop).map_err(|e| GpuError::Target(e.to_string()))
    }
}

/// The paint callback of the 3D view: its `prepare` accumulates a newly uploaded stream on
/// egui's encoder, its `paint` tone-maps into egui's pass. The [`GpuView`] itself lives in
/// egui-wgpu's `callback_resources` (the app uploads into it before egui paints).
#[derive(Clone, Copy, Debug)]
pub struct ViewCallback {
    /// How to show the accumulation this frame.
    pub tone: Tone,
}

impl egui_wgpu::CallbackTrait for ViewCallback {
    fn prepare(
        &self,
        _device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(view) = resources.get_mut::<GpuView>() {
            view.set_tone(queue, &self.tone);
            view.record(encoder);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        if let Some(view) = resources.get::<GpuView>() {
            view.paint(pass);
        }
    }
}

/// eframe's wgpu options for the viewer: the adapter kasumi-gpu's [`kasumi_gpu::GpuContext`]
/// would choose (`FLOAT32_BLENDABLE`, discrete before integrated before CPU, Vulkan first,
/// `KASUMI_ADAPTER` to pick by name) among those that can present to the window, else the
/// first that can; its device with `FLOAT32_BLENDABLE` when it has it and the adapter's own
/// limits (`Limits::default()` caps buffers at 256 MiB).
#[must_use]
pub fn wgpu_options() -> egui_wgpu::WgpuConfiguration {
    let mut setup = egui_wgpu::WgpuSetupCreateNew::without_display_handle();
    let request = kasumi_gpu::AdapterRequest::from_env();
    setup.native_adapter_selector = Some(std::sync::Arc::new(move |adapters, surface| {
        let presentable: Vec<&wgpu::Adapter> =
            adapters.iter().filter(|a| surface.is_none_or(|s| a.is_surface_supported(s))).collect();
        let best = presentable
            .iter()
            .filter_map(|a| Some((request.rank(&a.get_info(), a.features())?, *a)))
            .min_by_key(|(rank, _)| *rank);
        match best.map(|(_, a)| a).or(presentable.first().copied()) {
            Some(a) => Ok(a.clone()),
            None => Err(format!("none of the {} wgpu adapters can present to this window", adapters.len())),
        }
    }));
    setup.device_descriptor = std::sync::Arc::new(|adapter| wgpu::DeviceDescriptor {
        label: Some("kasumi viewer"),
        required_features: adapter.features() & wgpu::Features::FLOAT32_BLENDABLE,
        required_limits: adapter.limits(),
        ..Default::default()
    });
    egui_wgpu::WgpuConfiguration { wgpu_setup: egui_wgpu::WgpuSetup::CreateNew(setup), ..Default::default() }
}
