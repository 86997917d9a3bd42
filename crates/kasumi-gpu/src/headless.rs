//! Headless rendering: a stream into an offscreen target, read back as a [`kasumi_core::Image`].
//!
//! Streams larger than [`HeadlessRenderer::max_resident_splats`] (a 75,000-particle cloud is
//! tens of millions of splats) are uploaded, drawn and submitted a run at a time into the same
//! target, waiting for each run before the next overwrites its buffers; the order, and so the
//! image, is the same as in one draw.

use glam::Vec4;
use kasumi_core::Image;
use kasumi_core::scene::View;
use kasumi_core::splat::{Compositing, SplatStream};

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::renderer::{SplatRenderer, TargetDesc, check_frames};

/// Default cap on splats held on the device at once: 8 Mi splats, 256 MiB.
pub const DEFAULT_MAX_RESIDENT_SPLATS: usize = 8 << 20;

/// Renders splat streams offscreen on a [`GpuContext`].
#[derive(Debug)]
pub struct HeadlessRenderer {
    context: GpuContext,
    physical: Option<SplatRenderer>,
    paper: Option<SplatRenderer>,
    max_resident_splats: usize,
    max_splats_per_draw: Option<u32>,
}

impl HeadlessRenderer {
    /// A renderer on `context`.
    #[must_use]
    pub fn new(context: GpuContext) -> Self {
        Self {
            context,
            physical: None,
            paper: None,
            max_resident_splats: DEFAULT_MAX_RESIDENT_SPLATS,
            max_splats_per_draw: None,
        }
    }

    /// The device this renders on (its adapter name goes into `--stats`).
    #[must_use]
    pub fn context(&self) -> &GpuContext {
        &self.context
    }

    /// Splats uploaded and drawn per submission.
    #[must_use]
    pub fn max_resident_splats(&self) -> usize {
        self.max_resident_splats
    }

    /// Sets the splats uploaded per submission (at least 1).
    #[must_use]
    pub fn with_max_resident_splats(mut self, n: usize) -> Self {
        self.max_resident_splats = n.max(1);
        self
    }

    /// Caps the splats per draw call below the device's limits (see
    /// [`SplatRenderer::with_max_splats_per_draw`]).
    #[must_use]
    pub fn with_max_splats_per_draw(mut self, n: u32) -> Self {
        self.max_splats_per_draw = Some(n);
        self.physical = None;
        self.paper = None;
        self
    }

    /// Renders `stream` (back to front) for `view` and reads it back: premultiplied radiance
    /// without the background, `alpha = 1 − T`.
    pub fn render(&mut self, view: &View, stream: &SplatStream, compositing: Compositing) -> Result<Image, GpuError> {
        let limit = self.context.device.limits().max_texture_dimension_2d;
        if view.width > limit || view.height > limit {
            return Err(GpuError::Target(format!(
                "image {}×{} exceeds the adapter's largest texture, {limit}×{limit}",
                view.width, view.height
            )));
        }
        // Checked on the whole stream so that errors name the splat's index in it, not in a run.
        check_frames(&stream.frames, &stream.splats)?;
        let desc = TargetDesc::for_compositing(compositing);
        let device = &self.context.device;
        let queue = &self.context.queue;
        let slot = match compositing {
            Compositing::Physical => &mut self.physical,
            Compositing::Paper => &mut self.paper,
        };
        let cap = self.max_splats_per_draw;
        let renderer = slot.get_or_insert_with(|| {
            let r = SplatRenderer::new(device, &desc);
            match cap {
                Some(n) => r.with_max_splats_per_draw(n),
                None => r,
            }
        });
        let (texture, target) = crate::render_target(
            device,
            "kasumi target",
            [view.width, view.height],
            desc.format,
            wgpu::TextureUsages::COPY_SRC,
        );
        // An empty stream still clears the target once.
        let runs: Vec<&[kasumi_core::splat::Splat]> =
            if stream.splats.is_empty() { vec![&[]] } else { stream.splats.chunks(self.max_resident_splats).collect() };
        let mut load = wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT);
        for run in runs {
            renderer.prepare_splats(device, queue, view, None, &stream.frames, run)?;
            let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("kasumi") });
            renderer.record_pass(&mut encoder, &target, load);
            queue.submit([encoder.finish()]);
            // The next run rewrites the same buffers; waiting also bounds the staging memory.
            wait(device)?;
            load = wgpu::LoadOp::Load;
        }
        read_back(device, queue, &texture, desc.format)
    }
}

fn wait(device: &wgpu::Device) -> Result<(), GpuError> {
    device.poll(wgpu::PollType::wait_indefinitely()).map(drop).map_err(|e| GpuError::Readback(e.to_string()))
}

/// Copies `texture` (`Rgba32Float` or `Rgba8Unorm`) into an [`Image`].
pub fn read_back(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    format: wgpu::TextureFormat,
) -> Result<Image, GpuError> {
    let texel: u32 = match format {
        wgpu::TextureFormat::Rgba32Float => 16,
        wgpu::TextureFormat::Rgba8Unorm => 4,
        f => return Err(GpuError::Target(format!("cannot read back {f:?}; use Rgba32Float or Rgba8Unorm"))),
    };
    let (width, height) = (texture.width(), texture.height());
    let row = (width * texel).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("kasumi readback"),
        size: u64::from(row) * u64::from(height),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("kasumi readback") });
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(height) },
        },
        wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
    );
    queue.submit([encoder.finish()]);
    let (tx, rx) = std::sync::mpsc::channel();
    buffer.map_async(wgpu::MapMode::Read, .., move |r| drop(tx.send(r)));
    wait(device)?;
    rx.recv().map_err(|e| GpuError::Readback(e.to_string()))?.map_err(|e| GpuError::Readback(e.to_string()))?;
    let pixels = {
        let data = buffer.get_mapped_range(..).map_err(|e| GpuError::Readback(e.to_string()))?;
        let mut pixels = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height as usize {
            let line = &data[y * row as usize..][..(width * texel) as usize];
            pixels.extend(line.chunks_exact(texel as usize).map(|t| match texel {
                16 => Vec4::from_array(bytemuck::pod_read_unaligned::<[f32; 4]>(t)),
                _ => Vec4::new(t[0].into(), t[1].into(), t[2].into(), t[3].into()) / 255.0,
            }));
        }
        pixels
    };
    buffer.unmap();
    Image::from_pixels(width, height, pixels).ok_or_else(|| GpuError::Readback("pixel count mismatch".into()))
}
