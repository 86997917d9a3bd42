//! The splat pipeline: one instanced convex polygon per splat, drawn in stream order.
//!
//! [`SplatRenderer`] owns a render pipeline for one target format and blend state and the
//! buffers of the stream it last prepared. The stream is uploaded as storage buffers (36-byte
//! splats, 96-byte bases) and drawn as `draw(0..6, 0..n)` triangle strips per chunk; chunks are
//! as large as the device's storage-binding and buffer limits allow, so a stream of any length
//! draws in a few calls, in order. The shader (`shaders/splat.wgsl`) is a port of
//! `kasumi_core::splat::splat_fragment`: it evaluates the exact tent³ line integral at each
//! pixel centre of [`splat_polygon`] (the silhouette of the kernel's support, outside which
//! every fragment is zero; for rotated cells about 60% of its bounding rectangle), so the output
//! matches the CPU compositor.
//!
//! The target may also be one tile of a larger image ([`Tile`], used by the headless renderer
//! for films beyond the device's texture and buffer limits): the shader works in image pixels
//! and only moves the clip and fragment positions by the tile's whole-pixel origin, so each
//! tile holds exactly the pixels of the untiled image.
//!
//! # Output convention
//!
//! With [`wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING`] (the physical model) the target
//! receives premultiplied radiance: over a cleared transparent-black target, `rgb` is the
//! volume's radiance without the background and `a = 1 − T`. Drawn over an engine's opaque
//! colour `C` it yields `rgb + T·C` (alpha `a + T·a_dst`), which is the physically right
//! composite of the volume in front of that surface.

use std::mem::offset_of;
use std::num::NonZeroU64;

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec2, Vec3};
use kasumi_core::scene::View;
use kasumi_core::splat::{CellBasis, Compositing, PixelArea, Splat, SplatStream, camera_box_bounds};

use crate::error::{GpuError, checked};
use crate::passes::{ShaderPipeline, colour_pass};

/// The WGSL of the splat pipeline.
pub const SPLAT_SHADER: &str = include_str!("../shaders/splat.wgsl");

const SPLAT_BYTES: u64 = size_of::<Splat>() as u64;
const BASIS_BYTES: u64 = size_of::<CellBasis>() as u64;

/// An engine's depth buffer, which ends every pixel's volume integral at the opaque surface it
/// stores: volumes behind geometry are hidden, volumes in front are untouched, and a surface
/// cutting through a volume cuts it exactly (not one splat at a time).
#[derive(Clone, Copy, Debug)]
pub struct EngineDepth<'a> {
    /// A depth-aspect view of the engine's depth texture (created with
    /// `TextureUsages::TEXTURE_BINDING`, one sample per pixel, the target's size); for combined
    /// depth-stencil formats use `TextureAspect::DepthOnly`. kasumi only reads it.
    pub view: &'a wgpu::TextureView,
    /// The engine's world → clip transform (wgpu clip space) that wrote it; any depth
    /// convention (standard or reversed Z) works, since kasumi unprojects the stored depth.
    pub clip_from_world: Mat4,
}

/// What a [`SplatRenderer`] draws into.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetDesc {
    /// Format of the colour target.
    pub format: wgpu::TextureFormat,
    /// How splats are blended into it.
    pub blend: wgpu::BlendState,
    /// Whether splats are cut by an [`EngineDepth`] (given to [`SplatRenderer::prepare`]).
    pub engine_depth: bool,
}

impl TargetDesc {
    /// The headless target of a compositing mode: `Physical` accumulates premultiplied in
    /// `Rgba32Float`; `Paper` blends into `Rgba8Unorm`, the paper's 8-bit framebuffer, whose
    /// every blend clamps to `[0, 1]`: premultiplied over of `α·J` is the paper's straight-alpha
    /// over (Eq. 11) and an emissive splat's `α = 0` turns it into its clamped additive blend
    /// (Eq. 12). Unlike the CPU compositor's `Paper`, which clamps in fp32, every blend is also
    /// rounded to 8 bits.
    #[must_use]
    pub fn for_compositing(compositing: Compositing) -> Self {
        let format = match compositing {
            Compositing::Physical => wgpu::TextureFormat::Rgba32Float,
            Compositing::Paper => wgpu::TextureFormat::Rgba8Unorm,
        };
        Self { format, blend: wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING, engine_depth: false }
    }
}

/// The view uniform; layout matches `ViewUniform` in `shaders/splat.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct ViewUniform {
    position: [f32; 3],
    half_extent: f32,
    forward: [f32; 3],
    orthographic: u32,
    right: [f32; 3],
    width: f32,
    up: [f32; 3],
    height: f32,
    tile: [f32; 4],
    world_from_clip: [[f32; 4]; 4],
}

/// Where a target lies in the image, in pixels: the target's texel `(x, y)` is the image's
/// pixel `(origin[0] + x, origin[1] + y)`, and the target is `size` texels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// The image pixel at the target's texel (0, 0).
    pub origin: [u32; 2],
    /// The target's size in texels.
    pub size: [u32; 2],
}

impl Tile {
    /// The target that is the whole image of `view`.
    #[must_use]
    pub fn whole(view: &View) -> Self {
        Self { origin: [0, 0], size: [view.width, view.height] }
    }
}

/// A projection matrix (wgpu clip space, depth 0 at `near`, 1 at `far`) that agrees with `view`:
/// what an engine whose camera *is* the kasumi view can use for its opaque geometry and pass
/// as [`EngineDepth::clip_from_world`].
#[must_use]
pub fn clip_from_world(view: &View, near: f32, far: f32) -> Mat4 {
    // Rows of the map world → (right, up, forward) view coordinates, forward = view depth z.
    let row = |axis: Vec3| axis.extend(-axis.dot(view.position));
    let (sx, sy) = (1.0 / (view.half_extent * view.aspect()), 1.0 / view.half_extent);
    let (x, y, z) = (row(view.right) * sx, row(view.up) * sy, row(view.forward));
    let rows = if view.orthographic {
        // z_ndc = (z − near) / (far − near), w = 1.
        let k = 1.0 / (far - near);
        [x, y, z * k - glam::Vec4::W * (near * k), glam::Vec4::W]
    } else {
        // z_ndc = far·(z − near) / ((far − near)·z), w = z.
        let k = far / (far - near);
        [x, y, z * k - glam::Vec4::W * (near * k), z]
    };
    Mat4::from_cols(rows[0], rows[1], rows[2], rows[3]).transpose()
}

/// One storage buffer of splats and the bind group that draws it.
#[derive(Debug)]
struct Chunk {
    buffer: wgpu::Buffer,
    bind_group: Option<wgpu::BindGroup>,
    count: u32,
}

/// The splat pipeline for one target, and the stream it last prepared.
#[derive(Debug)]
pub struct SplatRenderer {
    desc: TargetDesc,
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    depth_layout: Option<wgpu::BindGroupLayout>,
    depth_bind_group: Option<wgpu::BindGroup>,
    uniform: wgpu::Buffer,
    bases: Option<(wgpu::Buffer, u64)>,
    chunks: Vec<Chunk>,
    splats_per_draw: u64,
}

impl SplatRenderer {
    /// A pipeline drawing into `desc`'s target on `device`. Chunks are as large as the device's
    /// limits allow.
    #[must_use]
    pub fn new(device: &wgpu::Device, desc: &TargetDesc) -> Self {
        let limits = device.limits();
        let bytes = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        // Whole multiples of the offset alignment keep chunk boundaries valid binding offsets.
        let align = u64::from(limits.min_storage_buffer_offset_alignment).max(SPLAT_BYTES);
        let splats_per_draw = (bytes / align * align / SPLAT_BYTES).clamp(1, u64::from(u32::MAX));
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("kasumi splat"),
            source: wgpu::ShaderSource::Wgsl(SPLAT_SHADER.into()),
        });
        let storage = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: true },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kasumi splat"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: NonZeroU64::new(size_of::<ViewUniform>() as u64),
                    },
                    count: None,
                },
                storage(1),
                storage(2),
            ],
        });
        let depth_layout = desc.engine_depth.then(|| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("kasumi engine depth"),
                entries: &[wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Depth,
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                }],
            })
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kasumi splat"),
            bind_group_layouts: &[Some(&layout), depth_layout.as_ref()],
            immediate_size: 0,
        });
        let pipeline = ShaderPipeline {
            label: "kasumi splat",
            module: &module,
            layout: Some(&pipeline_layout),
            fragment_entry: if desc.engine_depth { "fs_occluded" } else { "fs_main" },
            topology: wgpu::PrimitiveTopology::TriangleStrip,
            target: wgpu::ColorTargetState {
                format: desc.format,
                blend: Some(desc.blend),
                write_mask: wgpu::ColorWrites::ALL,
            },
            depth_stencil: None,
        }
        .create(device);
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kasumi view"),
            size: size_of::<ViewUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self {
            desc: *desc,
            pipeline,
            layout,
            depth_layout,
            depth_bind_group: None,
            uniform,
            bases: None,
            chunks: Vec::new(),
            splats_per_draw,
        }
    }

    /// Caps the splats one draw call takes (and one storage buffer holds) below the device's
    /// limits: streams then split into more draws. For tests of the chunking, and for devices
    /// whose limits overstate what they can allocate.
    #[must_use]
    pub fn with_max_splats_per_draw(mut self, n: u32) -> Self {
        let align = (256 / SPLAT_BYTES) as u32;
        self.splats_per_draw = u64::from(n.max(align) / align * align);
        self
    }

    /// The target this renderer draws into.
    #[must_use]
    pub fn target(&self) -> &TargetDesc {
        &self.desc
    }

    /// Splats per draw call (and per storage buffer).
    #[must_use]
    pub fn splats_per_draw(&self) -> u64 {
        self.splats_per_draw
    }

    /// Uploads `stream` for `view` (which must be the engine's camera when drawing into an
    /// engine's frame). `depth` is required when the target has
    /// [`TargetDesc::engine_depth`] and refused otherwise.
    pub fn prepare(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        view: &View,
        depth: Option<EngineDepth<'_>>,
        stream: &SplatStream,
    ) -> Result<(), GpuError> {
        self.prepare_splats(device, queue, view, depth, &stream.bases, &stream.splats)
    }

    /// [`SplatRenderer::prepare`] with the bases and a run of the splats (streams too large to
    /// hold on the device at once are prepared and drawn a run at a time).
    pub fn prepare_splats(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        view: &View,
        depth: Option<EngineDepth<'_>>,
        bases: &[CellBasis],
        splats: &[Splat],
    ) -> Result<(), GpuError> {
        self.prepare_tile(device, queue, view, Tile::whole(view), depth, bases, splats)
    }

    /// [`SplatRenderer::prepare_splats`] into a target that is `tile` of `view`'s image. Out
    /// of memory and other wgpu errors of the upload are returned, not raised on the device.
    #[allow(clippy::too_many_arguments, reason = "prepare_splats' arguments and the tile")]
    pub fn prepare_tile(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        view: &View,
        tile: Tile,
        depth: Option<EngineDepth<'_>>,
        bases: &[CellBasis],
        splats: &[Splat],
    ) -> Result<(), GpuError> {
        check_view(view)?;
        check_bases(bases, splats)?;
        if tile.size[0] == 0 || tile.size[1] == 0 {
            return Err(GpuError::Target(format!("tile size {}×{} must be at least 1×1", tile.size[0], tile.size[1])));
        }
        let world_from_clip = match (&self.depth_layout, depth) {
            (Some(_), Some(d)) => self.bind_depth(device, d)?,
            (None, None) => Mat4::IDENTITY,
            (Some(_), None) => {
                return Err(GpuError::Target(
                    "the target was made with engine_depth but prepare got no EngineDepth".into(),
                ));
            }
            (None, Some(_)) => {
                return Err(GpuError::Target(
                    "prepare got an EngineDepth but the target was made without engine_depth".into(),
                ));
            }
        };
        let during = || format!("uploading {} splats and {} bases", splats.len(), bases.len());
        checked(device, during, || {
            queue.write_buffer(&self.uniform, 0, bytemuck::bytes_of(&view_uniform(view, tile, world_from_clip)));
            self.upload_bases(device, queue, bases);
            self.upload_splats(device, queue, splats);
            self.bind(device);
        })
        .inspect_err(|_| {
            // Buffers that failed to allocate are invalid: draw nothing, reallocate next time.
            self.bases = None;
            self.chunks.clear();
        })
    }

    /// Points the prepared stream at another depth buffer of the same camera (an engine that
    /// allocates its depth texture per frame, or resizes it), without uploading the stream
    /// again. The target must have been made with [`TargetDesc::engine_depth`].
    pub fn set_engine_depth(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        depth: EngineDepth<'_>,
    ) -> Result<(), GpuError> {
        if self.depth_layout.is_none() {
            return Err(GpuError::Target("set_engine_depth on a target made without engine_depth".into()));
        }
        let during = || "binding the engine's depth buffer".to_owned();
        let world_from_clip = checked(device, during, || self.bind_depth(device, depth))??;
        let offset = offset_of!(ViewUniform, world_from_clip) as u64;
        queue.write_buffer(&self.uniform, offset, bytemuck::bytes_of(&world_from_clip.to_cols_array_2d()));
        Ok(())
    }

    /// Binds `depth` for the next draws and returns the inverse of its projection.
    fn bind_depth(&mut self, device: &wgpu::Device, depth: EngineDepth<'_>) -> Result<Mat4, GpuError> {
        let Some(layout) = &self.depth_layout else {
            return Err(GpuError::Target("the target was made without engine_depth".into()));
        };
        let inverse = depth.clip_from_world.inverse();
        if !inverse.is_finite() {
            return Err(GpuError::Target("EngineDepth::clip_from_world is not invertible".into()));
        }
        self.depth_bind_group = Some(device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kasumi engine depth"),
            layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(depth.view) }],
        }));
        Ok(inverse)
    }

    fn upload_bases(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, bases: &[CellBasis]) {
        // An empty storage binding is invalid: keep at least one (unused) basis.
        let bytes = (bases.len() as u64).max(1) * BASIS_BYTES;
        if self.bases.as_ref().is_none_or(|(_, cap)| *cap < bytes) {
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("kasumi bases"),
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.bases = Some((buffer, bytes));
        }
        if let Some((buffer, _)) = &self.bases {
            queue.write_buffer(buffer, 0, bytemuck::cast_slice(bases));
        }
    }

    fn upload_splats(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, splats: &[Splat]) {
        let per = self.splats_per_draw as usize;
        let runs = splats.chunks(per);
        for chunk in &mut self.chunks {
            chunk.count = 0;
        }
        for (i, run) in runs.enumerate() {
            let bytes = run.len() as u64 * SPLAT_BYTES;
            let reuse = self.chunks.get(i).is_some_and(|c| c.buffer.size() >= bytes);
            if reuse {
                queue.write_buffer(&self.chunks[i].buffer, 0, bytemuck::cast_slice(run));
            } else {
                // Not `create_buffer_init`: it maps the new buffer and `expect`s the mapping, so
                // a failed allocation panics; a written buffer reports it to the error scope.
                let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("kasumi splats"),
                    size: bytes,
                    usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                queue.write_buffer(&buffer, 0, bytemuck::cast_slice(run));
                let chunk = Chunk { buffer, bind_group: None, count: 0 };
                if i < self.chunks.len() {
                    self.chunks[i] = chunk;
                } else {
                    self.chunks.push(chunk);
                }
            }
            self.chunks[i].count = run.len() as u32;
        }
        // Spare chunks from a longer earlier stream stay allocated for reuse but draw nothing.
    }

    fn bind(&mut self, device: &wgpu::Device) {
        let Some((bases, _)) = &self.bases else { return };
        for chunk in &mut self.chunks {
            chunk.bind_group = (chunk.count > 0).then(|| {
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("kasumi splats"),
                    layout: &self.layout,
                    entries: &[
                        wgpu::BindGroupEntry { binding: 0, resource: self.uniform.as_entire_binding() },
                        wgpu::BindGroupEntry { binding: 1, resource: bases.as_entire_binding() },
                        wgpu::BindGroupEntry { binding: 2, resource: chunk.buffer.as_entire_binding() },
                    ],
                })
            });
        }
    }

    /// Splats the last [`SplatRenderer::prepare`] uploaded.
    #[must_use]
    pub fn prepared_splats(&self) -> u64 {
        self.chunks.iter().map(|c| u64::from(c.count)).sum()
    }

    /// Draws the prepared stream into an engine's open render pass, in stream order. The pass
    /// must have one colour attachment of the [`TargetDesc`]'s format and no depth attachment
    /// (or a read-only one, since the shader only reads the [`EngineDepth`] texture).
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        pass.set_pipeline(&self.pipeline);
        if let Some(depth) = &self.depth_bind_group {
            pass.set_bind_group(1, depth, &[]);
        }
        for chunk in &self.chunks {
            if let Some(bind_group) = &chunk.bind_group {
                pass.set_bind_group(0, bind_group, &[]);
                pass.draw(0..6, 0..chunk.count);
            }
        }
    }

    /// Records the prepared stream into `encoder` as one render pass over `target`, keeping
    /// what is there (`LoadOp::Load`).
    pub fn record(&self, encoder: &mut wgpu::CommandEncoder, target: &wgpu::TextureView) {
        let mut pass = colour_pass(encoder, "kasumi splats", target, wgpu::LoadOp::Load);
        self.draw(&mut pass);
    }
}

fn view_uniform(view: &View, tile: Tile, world_from_clip: Mat4) -> ViewUniform {
    ViewUniform {
        position: view.position.into(),
        half_extent: view.half_extent,
        forward: view.forward.into(),
        orthographic: u32::from(view.orthographic),
        right: view.right.into(),
        width: view.width as f32,
        up: view.up.into(),
        height: view.height as f32,
        tile: [tile.origin[0] as f32, tile.origin[1] as f32, tile.size[0] as f32, tile.size[1] as f32],
        world_from_clip: world_from_clip.to_cols_array_2d(),
    }
}

/// Every splat's basis index exists.
pub(crate) fn check_bases(bases: &[CellBasis], splats: &[Splat]) -> Result<(), GpuError> {
    match splats.iter().position(|s| s.basis as usize >= bases.len()) {
        Some(bad) => Err(GpuError::Stream(format!(
            "splats[{bad}].basis = {} but the stream has {} bases",
            splats[bad].basis,
            bases.len()
        ))),
        None => Ok(()),
    }
}

pub(crate) fn check_view(view: &View) -> Result<(), GpuError> {
    let axes_finite = [view.position, view.forward, view.right, view.up].iter().all(|v| v.is_finite());
    if view.width == 0 || view.height == 0 {
        return Err(GpuError::Target(format!("view size {}×{} must be at least 1×1", view.width, view.height)));
    }
    if !(axes_finite && view.half_extent.is_finite() && view.half_extent > 0.0) {
        return Err(GpuError::Target("view: position, axes and half_extent must be finite (half_extent > 0)".into()));
    }
    Ok(())
}

/// Relative growth of the silhouette about the projected centre (`MARGIN` in the shader), which
/// covers the pixels that the rasteriser's sub-pixel snapping of the vertices would drop.
const MARGIN: f32 = 1.0 / 128.0;

/// Supports reaching farther than this many image half-sizes from the view axis cover the whole
/// image (`GUARD_IMAGES` in the shader): beyond, f32 clip coordinates lose sub-pixel precision.
const GUARD_IMAGES: f32 = 8.0;

/// The convex polygon the GPU draws for `splat` (the CPU mirror of the vertex stage of
/// `shaders/splat.wgsl`), six pixel-space vertices in loop order (some may repeat); the vertex
/// stage draws them as the strip 0, 1, 5, 2, 4, 3. Every fragment outside it is exactly zero.
///
/// It is the silhouette of the kernel's support, the parallelepiped `centre ± axes` (the cube
/// `[−1, 1]³` in kernel coordinates), grown by 1/128 about the projected centre; a box-filtered
/// sub-pixel splat draws the rectangle of [`PixelArea::support`] instead (grown alike and
/// clamped to the image).
/// Along each cell axis `i` the eye, `e = M·(eye − centre)` in kernel coordinates (or at
/// infinity against `M·forward` for orthographic views), sees the face of sign `near_i` or,
/// with `|e_i| ≤ 1`, neither ("edge-on"). With three faces seen the silhouette is the loop of
/// the six corners other than the nearest and the farthest (Schmalstieg & Tobler, *Fast
/// projected area computation for 3D bounding boxes*, JGT 1999), each differing from the next in
/// one coordinate: `near` with the flips {0}, {0,1}, {1}, {1,2}, {2}, {2,0}. A corner whose
/// unflipped axes are all edge-on is `near` itself instead, which yields the silhouette of two
/// seen faces, and of one (its four corners; repeated corners span empty triangles). Supports
/// straddling the eye plane or reaching beyond 8 image half-sizes get the rectangle of
/// [`box_rect`]. `None` for a cell without volume or wholly behind the eye.
#[must_use]
pub fn splat_polygon(view: &View, basis: &CellBasis, splat: &Splat) -> Option<[Vec2; 6]> {
    let centre = Vec3::from(splat.centre);
    let axis = |i: usize| Vec3::new(basis.axes[i][0], basis.axes[i][1], basis.axes[i][2]);
    let (a, m) = ([axis(0), axis(1), axis(2)], basis.to_kernel_mat());
    let projected = view.project(centre);
    let (c, z) = projected.unwrap_or((Vec2::ZERO, 0.0));
    let z_min = z - a.iter().map(|a| a.dot(view.forward).abs()).sum::<f32>();
    let d = centre - view.position;
    let radius = basis.axes[0][3] + basis.axes[1][3] + basis.axes[2][3];
    let depth = if view.orthographic { 1.0 } else { z_min };
    let reach = (Vec2::new(d.dot(view.right).abs(), d.dot(view.up).abs()) + radius) / depth;
    let half_image = Vec2::new(view.half_extent * view.aspect(), view.half_extent);
    let whole = (!view.orthographic && z_min <= 0.0) || reach.cmpgt(GUARD_IMAGES * half_image).any();
    let rect = |[lo, hi]: [Vec2; 2]| [lo, Vec2::new(hi.x, lo.y), hi, hi, Vec2::new(lo.x, hi.y), Vec2::new(lo.x, hi.y)];
    if let Some(area) = PixelArea::new(view, basis, centre) {
        if area.mass <= 0.0 {
            return None;
        }
        let (lo, hi) = area.support();
        let grow = (hi - area.centre) * MARGIN;
        let size = Vec2::new(view.width as f32, view.height as f32);
        return Some(rect([(lo - grow).clamp(Vec2::ZERO, size), (hi + grow).clamp(Vec2::ZERO, size)]));
    }
    if whole {
        let along = |u: Vec3| a.iter().map(|a| a.dot(u).abs()).sum::<f32>();
        let half = Vec3::new(along(view.right), along(view.up), along(view.forward));
        return Some(rect(box_rect(view, centre, half)?));
    }
    let e = if view.orthographic { -(m * view.forward) } else { m * (view.position - centre) };
    let edge_on = if view.orthographic { e.cmpeq(Vec3::ZERO) } else { e.abs().cmple(Vec3::ONE) };
    let near = Vec3::select(e.cmpge(Vec3::ZERO), Vec3::ONE, Vec3::NEG_ONE);
    let corner = |l: usize| {
        let flip = [l <= 1 || l == 5, (1..=3).contains(&l), l >= 3];
        let drop = (0..3).all(|i| flip[i] || edge_on.test(i));
        let k = Vec3::from_array(std::array::from_fn(|i| if flip[i] && !drop { -near[i] } else { near[i] }));
        let (p, _) = view.project(centre + k.x * a[0] + k.y * a[1] + k.z * a[2])?;
        Some(c + (p - c) * (1.0 + MARGIN))
    };
    Some([corner(0)?, corner(1)?, corner(2)?, corner(3)?, corner(4)?, corner(5)?])
}

/// The image-pixel rectangle `[lo, hi]`, clamped to the image, of the camera-space box of
/// half-extents `half` about `centre`: what the GPU draws for supports its polygon does not
/// (straddling the eye plane, or reaching beyond 8 image half-sizes). A box straddling the eye
/// plane is cut there: a side holding the eye's axis runs to the image's edge and the other is
/// bounded over the far depth `z + half.z` ([`camera_box_bounds`], as the CPU's
/// `splat_pixel_bounds`, grown by half a pixel against rounding). `None` when the box lies
/// wholly behind the eye.
fn box_rect(view: &View, centre: Vec3, half: Vec3) -> Option<[Vec2; 2]> {
    let d = centre - view.position;
    let c = Vec3::new(d.dot(view.right), d.dot(view.up), d.dot(view.forward));
    let (lo, hi) = camera_box_bounds(view, c, half)?;
    let half_image = Vec2::new(view.half_extent * view.aspect(), view.half_extent);
    let (s_lo, s_hi) = (lo.clamp(-half_image, half_image), hi.clamp(-half_image, half_image));
    let size = Vec2::new(view.width as f32, view.height as f32);
    // Image plane → pixels, y down (`View::project`).
    let pixel = |s: Vec2| (Vec2::new(s.x, -s.y) / half_image + 1.0) * 0.5 * size;
    let (p_lo, p_hi) = (pixel(Vec2::new(s_lo.x, s_hi.y)), pixel(Vec2::new(s_hi.x, s_lo.y)));
    Some([(p_lo - 0.5).max(Vec2::ZERO), (p_hi + 0.5).min(size)])
}

/// The pixel rectangle `[x0, x1) × [y0, y1)` that holds every pixel centre the GPU draws for
/// `splat`: the bounding box of [`splat_polygon`], clipped to the image. Every fragment outside
/// it is exactly zero, so it is a tighter stand-in for
/// [`kasumi_core::splat::splat_pixel_bounds`]. `None` when nothing is drawn.
#[must_use]
pub fn splat_quad_bounds(view: &View, basis: &CellBasis, splat: &Splat) -> Option<[u32; 4]> {
    let polygon = splat_polygon(view, basis, splat)?;
    let lo = polygon.iter().fold(Vec2::INFINITY, |lo, &p| lo.min(p));
    let hi = polygon.iter().fold(Vec2::NEG_INFINITY, |hi, &p| hi.max(p));
    let x0 = lo.x.floor().max(0.0);
    let y0 = lo.y.floor().max(0.0);
    let x1 = hi.x.ceil().min(view.width as f32);
    let y1 = hi.y.ceil().min(view.height as f32);
    (x0 < x1 && y0 < y1).then_some([x0 as u32, y0 as u32, x1 as u32, y1 as u32])
}

#[cfg(test)]
mod tests {
    use glam::{Mat3, Quat};
    use kasumi_core::scene::{Camera, Projection};
    use kasumi_core::splat::{splat_fragment, splat_pixel_bounds};

    use super::*;

    /// Twice the signed area of the triangle (a, b, c).
    fn cross(a: Vec2, b: Vec2, c: Vec2) -> f32 {
        (b - a).perp_dot(c - a)
    }

    /// The strip the vertex stage draws: 0, 1, 5, 2, 4, 3 of the loop.
    fn strip_triangles(p: &[Vec2; 6]) -> [[Vec2; 3]; 4] {
        [[p[0], p[1], p[5]], [p[1], p[5], p[2]], [p[5], p[2], p[4]], [p[2], p[4], p[3]]]
    }

    fn covers(p: &[Vec2; 6], x: Vec2) -> bool {
        strip_triangles(p).iter().any(|[a, b, c]| {
            let (u, v, w) = (cross(*a, *b, x), cross(*b, *c, x), cross(*c, *a, x));
            (u >= 0.0 && v >= 0.0 && w >= 0.0) || (u <= 0.0 && v <= 0.0 && w <= 0.0)
        })
    }

    /// Area of the convex hull of `points` (monotone chain).
    fn hull_area(points: &mut [Vec2]) -> f32 {
        points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        let mut hull: Vec<Vec2> = Vec::new();
        for pass in 0..2 {
            let start = hull.len();
            let iter: Box<dyn Iterator<Item = &Vec2>> =
                if pass == 0 { Box::new(points.iter()) } else { Box::new(points.iter().rev()) };
            for &q in iter {
                while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                    hull.pop();
                }
                hull.push(q);
            }
            hull.pop();
        }
        (0..hull.len()).map(|i| hull[i].perp_dot(hull[(i + 1) % hull.len()])).sum::<f32>().abs() / 2.0
    }

    /// Every pixel the GPU's polygon leaves out is exactly zero (checked over the CPU's
    /// conservative bounds), and the polygon is the silhouette itself: its strip's triangles
    /// add up to the area of the convex hull of the 8 projected corners (grown by the margin),
    /// so they also never overlap (an overlap would blend a pixel twice). Rotated, sheared and
    /// axis-aligned cells (whose faces are edge-on), perspective and orthographic, box-filtered and
    /// eye-straddling supports (those beside the eye drawn over part of the image only).
    #[test]
    fn polygon_drops_only_zero_fragments() {
        let perspective = |position: Vec3| {
            Camera {
                position,
                target: Vec3::ZERO,
                up: Vec3::Y,
                projection: Projection::Perspective { fov_y_deg: 40.0 },
            }
            .view(64, 48)
        };
        let orthographic = |position: Vec3| {
            Camera { position, target: Vec3::ZERO, up: Vec3::Y, projection: Projection::Orthographic { height: 2.0 } }
                .view(40, 40)
        };
        let views = [
            perspective(Vec3::new(0.7, 0.4, 3.0)),
            perspective(Vec3::new(0.0, 0.0, 3.0)),
            orthographic(Vec3::new(0.0, 0.0, 3.0)),
            orthographic(Vec3::new(1.0, 2.0, 2.5)),
        ];
        let shear = Mat3::from_cols(Vec3::X, Vec3::new(0.6, 1.0, 0.0), Vec3::new(-0.3, 0.4, 0.8));
        let (mut polygon_px, mut rect_px, mut whole, mut cut, mut boxed) = (0u64, 0u64, 0, 0, 0);
        for view in &views {
            for (k, cell) in [0.3f32, 0.05, 0.004].into_iter().enumerate() {
                let rot = Mat3::from_quat(Quat::from_euler(glam::EulerRot::XYZ, 0.4 * k as f32, 0.9, 0.2));
                for shape in [rot, rot * shear, Mat3::IDENTITY] {
                    let basis = CellBasis::from_cell_axes(shape * Mat3::from_diagonal(Vec3::splat(cell)));
                    let centres = [
                        Vec3::ZERO,
                        Vec3::new(0.37, -0.21, 0.4),
                        Vec3::new(-0.9, 0.6, -0.3),
                        // Straddling the eye plane of the perspective views, around the eye and
                        // beside it.
                        view.position + 0.5 * cell * view.forward,
                        view.position + 0.5 * cell * view.forward + 1.5 * cell * view.right,
                        view.position - 0.3 * cell * view.forward - 1.2 * cell * (view.up + view.right),
                    ];
                    for centre in centres {
                        let splat = Splat { centre: centre.into(), basis: 0, sigma: 5.0, colour: [1.0; 3], slope: 0 };
                        let depth = (centre - view.position).dot(view.forward);
                        let straddles = !view.orthographic && depth < 2.0 * cell;
                        // Straddling supports are checked over the whole image.
                        let Some([x0, y0, x1, y1]) = (if straddles {
                            Some([0, 0, view.width, view.height])
                        } else {
                            splat_pixel_bounds(view, &basis, &splat)
                        }) else {
                            continue;
                        };
                        let Some(polygon) = splat_polygon(view, &basis, &splat) else {
                            assert!(straddles, "a cell with area in front of the eye draws a polygon");
                            continue;
                        };
                        let rect = splat_quad_bounds(view, &basis, &splat).unwrap_or([0; 4]);
                        let (mut in_polygon, mut in_rect) = (0, 0);
                        for y in y0..y1 {
                            for x in x0..x1 {
                                let pixel = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                                let inside = covers(&polygon, pixel);
                                in_polygon += u64::from(inside);
                                in_rect +=
                                    u64::from((rect[0]..rect[2]).contains(&x) && (rect[1]..rect[3]).contains(&y));
                                if inside {
                                    continue;
                                }
                                let (c, a) = splat_fragment(view, &basis, &splat, pixel);
                                assert!(
                                    c == Vec3::ZERO && a == 0.0,
                                    "pixel ({x}, {y}), cell {shape} at {centre}: {c} {a}"
                                );
                            }
                        }
                        let fan: f32 =
                            strip_triangles(&polygon).iter().map(|[a, b, c]| cross(*a, *b, *c).abs() / 2.0).sum();
                        let image = (view.width * view.height) as f32;
                        if fan == image && polygon[0] == Vec2::ZERO {
                            whole += 1;
                            continue;
                        }
                        if straddles {
                            cut += 1;
                            assert!(
                                fan < 0.75 * image,
                                "a cell beside the eye draws part of the image: {fan} of {image}"
                            );
                            continue;
                        }
                        if shape != Mat3::IDENTITY {
                            (polygon_px, rect_px) = (polygon_px + in_polygon, rect_px + in_rect);
                        }
                        if let Some(area) = PixelArea::new(view, &basis, centre) {
                            // The box filter's rectangle, grown by the margin, within the image.
                            boxed += 1;
                            let (lo, hi) = area.support();
                            let grow = (hi - area.centre) * MARGIN;
                            let size = Vec2::new(view.width as f32, view.height as f32);
                            let side = (hi + grow).clamp(Vec2::ZERO, size) - (lo - grow).clamp(Vec2::ZERO, size);
                            assert!((fan - side.x * side.y).abs() <= 1e-3 * fan, "box-filtered at {centre}: {fan}");
                            continue;
                        }
                        let (c, _) = view.project(centre).expect("in front");
                        let mut corners: Vec<Vec2> = (0..8)
                            .map(|i| {
                                let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
                                let corner = centre + shape * Vec3::new(sign(1), sign(2), sign(4)) * cell;
                                let (p, _) = view.project(corner).expect("in front");
                                c + (p - c) * (1.0 + MARGIN)
                            })
                            .collect();
                        let hull = hull_area(&mut corners);
                        assert!(
                            (fan - hull).abs() <= 1e-3 * hull,
                            "cell {shape} at {centre}: strip {fan} vs hull {hull}"
                        );
                    }
                }
            }
        }
        assert!(whole >= 3 && cut >= 3 && boxed >= 3, "{whole} whole-image, {cut} cut and {boxed} box-filtered cases");
        eprintln!("rotated cells' pixels drawn: {polygon_px} polygon vs {rect_px} bounding rectangle");
        assert!(polygon_px * 10 < rect_px * 8, "the polygon should be tighter ({polygon_px} vs {rect_px} pixels)");
    }
}
