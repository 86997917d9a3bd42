//! Headless rendering: a stream into offscreen tiles, read back as a [`kasumi_core::Image`].
//!
//! **Tiles.** A film is drawn one tile at a time into one tile-sized target, which is then read
//! back into its place in the image. A tile is at most [`HeadlessRenderer::max_tile`] pixels a
//! side ([`DEFAULT_MAX_TILE`], 4096: a 256 MiB `Rgba32Float` target, and as much again to read
//! it back), at most the device's `max_texture_dimension_2d`, and no taller than the rows whose
//! readback (256-byte aligned rows) fits the device's `max_buffer_size`. A film within one tile
//! is drawn exactly as before tiling; each tile of a larger one draws, in stream order, the
//! splats whose [`splat_quad_bounds`] touch it (every fragment outside those bounds is exactly
//! zero, see [`crate::renderer`]), with the view offset to the tile, so the image is the
//! untiled one (tested bit for bit). The device then never holds more than one tile, so every
//! film the scene format allows (16384×16384) renders, with the image itself (16 bytes a pixel)
//! in host memory.
//!
//! **Runs.** Streams (or a tile's share of one) larger than
//! [`HeadlessRenderer::max_resident_splats`] (a 75,000-particle cloud is tens of millions of
//! splats) are uploaded, drawn and submitted a run at a time into the same target, waiting for
//! each run before the next overwrites its buffers; the order, and so the image, is the same as
//! in one draw.
//!
//! **Errors.** Every allocation, upload and submission runs in [`crate::error::checked`]'s error
//! scopes, and errors that escape them are recorded by the [`GpuContext`]'s device: out of
//! memory, a lost device, a failed mapping and wgpu's validation errors come back as
//! [`GpuError`]s, never as panics.

use std::panic::AssertUnwindSafe;

use glam::Vec4;
use kasumi_core::Image;
use kasumi_core::scene::View;
use kasumi_core::splat::{Compositing, Splat, SplatStream};

use crate::context::GpuContext;
use crate::error::{GpuError, checked};
use crate::passes::{colour_pass, render_target};
use crate::renderer::{SplatRenderer, TargetDesc, Tile, check_bases, check_view, splat_quad_bounds};

/// Default cap on splats held on the device at once: 8 Mi splats, 256 MiB.
pub const DEFAULT_MAX_RESIDENT_SPLATS: usize = 8 << 20;

/// Default largest tile side, in pixels: 4096, a 256 MiB `Rgba32Float` target (plus its
/// readback buffer, as large).
pub const DEFAULT_MAX_TILE: u32 = 4096;

/// Bytes a texel of the largest target format (`Rgba32Float`) takes: tiles are sized for it.
const MAX_TEXEL_BYTES: u32 = 16;

/// Renders splat streams offscreen on a [`GpuContext`].
#[derive(Debug)]
pub struct HeadlessRenderer {
    context: GpuContext,
    physical: Option<SplatRenderer>,
    paper: Option<SplatRenderer>,
    max_resident_splats: usize,
    max_splats_per_draw: Option<u32>,
    max_tile: u32,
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
            max_tile: DEFAULT_MAX_TILE,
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

    /// The largest tile side asked for, in pixels (the device's limits may make tiles smaller:
    /// see [`HeadlessRenderer::tile_size`]).
    #[must_use]
    pub fn max_tile(&self) -> u32 {
        self.max_tile
    }

    /// Sets the largest tile side in pixels (at least 1; [`DEFAULT_MAX_TILE`] by default).
    /// Smaller tiles need less device memory (16 bytes a pixel for the target, as much for its
    /// readback) and cost one submission and readback each, plus the splats drawn into several
    /// tiles; the image does not change. Larger ones are capped by the device's limits.
    #[must_use]
    pub fn with_max_tile(mut self, side: u32) -> Self {
        self.max_tile = side.max(1);
        self
    }

    /// The tile a `width`×`height` film is drawn in: the film itself when it fits in
    /// [`HeadlessRenderer::max_tile`] and the device's limits, else the largest tile that does
    /// (the film's right and bottom tiles may be smaller).
    #[must_use]
    pub fn tile_size(&self, width: u32, height: u32) -> [u32; 2] {
        let limits = self.context.device.limits();
        let side = self.max_tile.min(limits.max_texture_dimension_2d).max(1);
        let w = width.clamp(1, side);
        // The readback buffer holds the tile's rows at their aligned pitch.
        let rows = limits.max_buffer_size / u64::from(row_pitch(w, MAX_TEXEL_BYTES));
        let h = height.clamp(1, side).min(u32::try_from(rows).unwrap_or(u32::MAX)).max(1);
        [w, h]
    }

    /// Renders `stream` (back to front) for `view` and reads it back: premultiplied radiance
    /// without the background, `alpha = 1 − T`. Films larger than a tile
    /// ([`HeadlessRenderer::tile_size`]) are drawn and read back tile by tile. Errors of the
    /// device (out of memory, lost device, validation) are returned.
    pub fn render(&mut self, view: &View, stream: &SplatStream, compositing: Compositing) -> Result<Image, GpuError> {
        self.context.check_lost()?;
        check_view(view)?;
        // Checked on the whole stream so that errors name the splat's index in it, not in a run.
        check_bases(&stream.bases, &stream.splats)?;
        let desc = TargetDesc::for_compositing(compositing);
        let tile = self.tile_size(view.width, view.height);
        let slot = match compositing {
            Compositing::Physical => &mut self.physical,
            Compositing::Paper => &mut self.paper,
        };
        let device = &self.context.device;
        let mut renderer = match slot.take() {
            Some(r) => r,
            None => {
                let r = checked(device, || "creating the splat pipeline".into(), || SplatRenderer::new(device, &desc))?;
                match self.max_splats_per_draw {
                    Some(n) => r.with_max_splats_per_draw(n),
                    None => r,
                }
            }
        };
        let job =
            Job { context: &self.context, view, stream, format: desc.format, max_resident: self.max_resident_splats };
        let image = job.render(&mut renderer, Grid::new(view, tile));
        // Kept for the next render even after an error: its buffers are reallocated as needed.
        *slot = Some(renderer);
        let image = image?;
        match self.context.take_uncaptured_error() {
            Some(e) => Err(e),
            None => Ok(image),
        }
    }
}

/// A film cut into tiles of `tile` pixels, row by row; the last column and row may be smaller.
#[derive(Clone, Copy, Debug)]
struct Grid {
    size: [u32; 2],
    tile: [u32; 2],
    columns: u32,
    rows: u32,
}

impl Grid {
    fn new(view: &View, tile: [u32; 2]) -> Self {
        let size = [view.width, view.height];
        Self { size, tile, columns: size[0].div_ceil(tile[0]), rows: size[1].div_ceil(tile[1]) }
    }

    fn count(&self) -> usize {
        self.columns as usize * self.rows as usize
    }

    /// Tile `index`'s origin and the size of its part of the film.
    fn tile(&self, index: usize) -> ([u32; 2], [u32; 2]) {
        let (column, row) = ((index % self.columns as usize) as u32, (index / self.columns as usize) as u32);
        let origin = [column * self.tile[0], row * self.tile[1]];
        (origin, [self.tile[0].min(self.size[0] - origin[0]), self.tile[1].min(self.size[1] - origin[1])])
    }

    /// For each tile, the indices (in stream order) of the splats whose pixel bounds touch it.
    fn bin(&self, view: &View, stream: &SplatStream) -> Result<Vec<Vec<u32>>, GpuError> {
        if u32::try_from(stream.splats.len()).is_err() {
            return Err(GpuError::Stream(format!(
                "{} splats: a film of several tiles takes at most {} splats",
                stream.splats.len(),
                u32::MAX
            )));
        }
        let mut bins = vec![Vec::new(); self.count()];
        for (i, splat) in (0u32..).zip(&stream.splats) {
            let Some(basis) = stream.bases.get(splat.basis as usize) else { continue };
            // The GPU draws nothing for a splat without bounds.
            let Some([x0, y0, x1, y1]) = splat_quad_bounds(view, basis, splat) else { continue };
            for row in y0 / self.tile[1]..=(y1 - 1) / self.tile[1] {
                for column in x0 / self.tile[0]..=(x1 - 1) / self.tile[0] {
                    bins[row as usize * self.columns as usize + column as usize].push(i);
                }
            }
        }
        Ok(bins)
    }
}

/// One [`HeadlessRenderer::render`] call.
struct Job<'a> {
    context: &'a GpuContext,
    view: &'a View,
    stream: &'a SplatStream,
    format: wgpu::TextureFormat,
    max_resident: usize,
}

impl Job<'_> {
    fn render(&self, renderer: &mut SplatRenderer, grid: Grid) -> Result<Image, GpuError> {
        let device = &self.context.device;
        let [tw, th] = grid.tile;
        let texel = texel_bytes(self.format)?;
        let (texture, target) = checked(
            device,
            || {
                format!(
                    "allocating the {tw}×{th} {:?} tile target ({})",
                    self.format,
                    mib(u64::from(tw) * u64::from(th) * u64::from(texel))
                )
            },
            || render_target(device, "kasumi tile", grid.tile, self.format, wgpu::TextureUsages::COPY_SRC),
        )?;
        let pitch = row_pitch(tw, texel);
        let readback = readback_buffer(device, pitch, th)?;
        // Allocated after the device's buffers, which fail sooner and cheaper.
        let mut pixels = host_image(grid.size)?;
        let bins = if grid.count() > 1 { Some(grid.bin(self.view, self.stream)?) } else { None };
        let mut staging: Vec<Splat> = Vec::new();
        for index in 0..grid.count() {
            let (origin, valid) = grid.tile(index);
            let tile = Tile { origin, size: grid.tile };
            let mut load = wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT);
            let mut draw = |run: &[Splat]| {
                self.draw(renderer, tile, valid, &target, load, run)?;
                load = wgpu::LoadOp::Load;
                Ok::<(), GpuError>(())
            };
            match &bins {
                // An empty stream (or tile) still clears the target once.
                _ if self.stream.splats.is_empty() => draw(&[])?,
                None => {
                    for run in self.stream.splats.chunks(self.max_resident) {
                        draw(run)?;
                    }
                }
                Some(bins) if bins[index].is_empty() => draw(&[])?,
                Some(bins) => {
                    for run in bins[index].chunks(self.max_resident) {
                        staging.clear();
                        staging.extend(run.iter().map(|&i| self.stream.splats[i as usize]));
                        draw(&staging)?;
                    }
                }
            }
            let at = origin[1] as usize * grid.size[0] as usize + origin[0] as usize;
            let region = Region { size: valid, pitch, out_stride: grid.size[0] as usize };
            copy_out(device, &self.context.queue, &texture, self.format, &readback, region, &mut pixels[at..])?;
            self.context.check_lost()?;
        }
        Image::from_pixels(grid.size[0], grid.size[1], pixels)
            .ok_or_else(|| GpuError::Readback("pixel count mismatch".into()))
    }

    /// Uploads `run` for `tile`, draws it into the tile's `valid` part of `target` and waits.
    fn draw(
        &self,
        renderer: &mut SplatRenderer,
        tile: Tile,
        valid: [u32; 2],
        target: &wgpu::TextureView,
        load: wgpu::LoadOp<wgpu::Color>,
        run: &[Splat],
    ) -> Result<(), GpuError> {
        let (device, queue) = (&self.context.device, &self.context.queue);
        renderer.prepare_tile(device, queue, self.view, tile, None, &self.stream.bases, run)?;
        let during = || format!("drawing {} splats into the tile at {:?}", run.len(), tile.origin);
        checked(device, during, || {
            let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("kasumi") });
            {
                let mut pass = colour_pass(&mut encoder, "kasumi splats", target, load);
                // The right and bottom tiles overhang the film: no fragments there.
                pass.set_scissor_rect(0, 0, valid[0], valid[1]);
                renderer.draw(&mut pass);
            }
            queue.submit([encoder.finish()]);
        })?;
        // The next run rewrites the same buffers; waiting also bounds the staging memory.
        wait(device)?;
        self.context.check_lost()
    }
}

/// `bytes` as `N MiB`.
fn mib(bytes: u64) -> String {
    format!("{} MiB", bytes.div_ceil(1 << 20))
}

/// Bytes a row of `width` texels takes in a readback buffer (wgpu aligns rows to 256 bytes).
fn row_pitch(width: u32, texel: u32) -> u32 {
    (width * texel).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

fn texel_bytes(format: wgpu::TextureFormat) -> Result<u32, GpuError> {
    match format {
        wgpu::TextureFormat::Rgba32Float => Ok(16),
        wgpu::TextureFormat::Rgba8Unorm => Ok(4),
        f => Err(GpuError::Target(format!("cannot read back {f:?}; use Rgba32Float or Rgba8Unorm"))),
    }
}

/// The image's pixels on the host, zeroed; an error, not an abort, when there is no memory.
fn host_image(size: [u32; 2]) -> Result<Vec<Vec4>, GpuError> {
    let n = size[0] as usize * size[1] as usize;
    let mut pixels = Vec::new();
    pixels.try_reserve_exact(n).map_err(|e| GpuError::OutOfMemory {
        during: format!("allocating the {}×{} image on the host ({})", size[0], size[1], mib(n as u64 * 16)),
        detail: e.to_string(),
    })?;
    pixels.resize(n, Vec4::ZERO);
    Ok(pixels)
}

fn readback_buffer(device: &wgpu::Device, pitch: u32, rows: u32) -> Result<wgpu::Buffer, GpuError> {
    let size = u64::from(pitch) * u64::from(rows);
    checked(
        device,
        || format!("allocating a {} readback buffer ({rows} rows of {pitch} bytes)", mib(size)),
        || {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("kasumi readback"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        },
    )
}

/// Waits for the device's work. wgpu 30 panics in `Device::poll` when the device is lost (its
/// error is no `PollError`), so that panic is caught and returned as [`GpuError::DeviceLost`].
fn wait(device: &wgpu::Device) -> Result<(), GpuError> {
    match std::panic::catch_unwind(AssertUnwindSafe(|| device.poll(wgpu::PollType::wait_indefinitely()))) {
        Ok(Ok(_)) => Ok(()),
        Ok(Err(e)) => Err(GpuError::Readback(format!("waiting for the device: {e}"))),
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| (*s).to_string()))
                .unwrap_or_default();
            Err(GpuError::DeviceLost { reason: "while waiting for the device".into(), message })
        }
    }
}

/// The part of a target [`copy_out`] reads and where its rows go.
#[derive(Clone, Copy, Debug)]
struct Region {
    /// Texels read, from the target's origin.
    size: [u32; 2],
    /// Bytes a row takes in the readback buffer (a multiple of 256).
    pitch: u32,
    /// Pixels from one row to the next in the output.
    out_stride: usize,
}

/// Copies `region` of `texture` through `buffer` into `out` (row `y` at `out[y · out_stride..]`).
fn copy_out(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    format: wgpu::TextureFormat,
    buffer: &wgpu::Buffer,
    region: Region,
    out: &mut [Vec4],
) -> Result<(), GpuError> {
    let texel = texel_bytes(format)?;
    let [width, height] = region.size;
    let (tx, rx) = std::sync::mpsc::channel();
    checked(
        device,
        || format!("reading back {width}×{height} texels"),
        || {
            let mut encoder =
                device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("kasumi readback") });
            encoder.copy_texture_to_buffer(
                texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(region.pitch),
                        rows_per_image: Some(height),
                    },
                },
                wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            );
            queue.submit([encoder.finish()]);
            buffer.map_async(wgpu::MapMode::Read, .., move |r| drop(tx.send(r)));
        },
    )?;
    wait(device)?;
    // Waiting for the device runs the mapping's callback; no result means it never ran.
    rx.try_recv()
        .map_err(|_| GpuError::Readback("the readback buffer was not mapped".into()))?
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let copied = buffer.get_mapped_range(..).map_err(|e| GpuError::Readback(e.to_string())).map(|data| {
        for (y, line) in data.chunks_exact(region.pitch as usize).take(height as usize).enumerate() {
            let texels = line[..(width * texel) as usize].chunks_exact(texel as usize).map(|t| match texel {
                16 => Vec4::from_array(bytemuck::pod_read_unaligned::<[f32; 4]>(t)),
                _ => Vec4::new(t[0].into(), t[1].into(), t[2].into(), t[3].into()) / 255.0,
            });
            for (dst, src) in out[y * region.out_stride..][..width as usize].iter_mut().zip(texels) {
                *dst = src;
            }
        }
    });
    buffer.unmap();
    copied
}

/// Copies `texture` (`Rgba32Float` or `Rgba8Unorm`) into an [`Image`]. Errors of the device
/// (a texture too large for one readback buffer, a lost device) are returned.
pub fn read_back(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    format: wgpu::TextureFormat,
) -> Result<Image, GpuError> {
    let (width, height) = (texture.width(), texture.height());
    let pitch = row_pitch(width, texel_bytes(format)?);
    let buffer = readback_buffer(device, pitch, height)?;
    let mut pixels = host_image([width, height])?;
    let region = Region { size: [width, height], pitch, out_stride: width as usize };
    copy_out(device, queue, texture, format, &buffer, region, &mut pixels)?;
    Image::from_pixels(width, height, pixels).ok_or_else(|| GpuError::Readback("pixel count mismatch".into()))
}
