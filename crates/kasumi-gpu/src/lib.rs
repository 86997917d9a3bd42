//! # kasumi-gpu
//!
//! kasumi's wgpu splat renderer: the view-sorted, shaded voxel stream of
//! [`kasumi_core::splat`] drawn as one instanced polygon per splat (in a few draws when the stream
//! exceeds the device's buffer limits), with the same exact tent³ kernel, sub-pixel box filter and
//! premultiplied compositing as the CPU compositor (docs/model.md §3.2), so both agree to FLIP ≤ 0.01.
//!
//! Two ways in:
//! - **Headless** ([`HeadlessRenderer`] on a [`GpuContext`]): kasumi picks an adapter with
//!   `FLOAT32_BLENDABLE` (Vulkan first; `KASUMI_ADAPTER=substring` overrides), accumulates in
//!   `Rgba32Float` and reads back a [`kasumi_core::Image`]. [`GpuError::NoAdapter`] tells the
//!   caller to fall back to the CPU compositor. Films larger than a tile (at most 4096 px a
//!   side by default, [`HeadlessRenderer::with_max_tile`], and within the device's texture and
//!   buffer limits) are drawn tile by tile into one tile-sized target, each tile drawing only
//!   the splats that touch it, with the same pixels as one untiled draw ([`headless`]).
//! - **Bring your own device** ([`SplatRenderer`]): an engine creates the pipeline for its own
//!   target format, blend state and optional depth buffer ([`TargetDesc`], [`EngineDepth`]),
//!   calls [`SplatRenderer::prepare`] with its `Device` and `Queue`, then
//!   [`SplatRenderer::record`] into its own encoder and texture view (or
//!   [`SplatRenderer::draw`] into its own render pass). The output is premultiplied radiance,
//!   `alpha = 1 − T` (see [`renderer`] for the convention over an engine's colour).
//!
//! wgpu reports out-of-memory, validation and device-loss errors to a handler that panics by
//! default; kasumi-gpu runs its allocations, uploads and submissions in error scopes
//! ([`error::checked`]) and its devices record what escapes them
//! ([`GpuContext::take_uncaptured_error`]), so they reach the caller as [`GpuError`]s.
//!
//! The shaders live in `shaders/` at the workspace root; [`SPLAT_SHADER`] embeds the pipeline's.

//! ## Usage
//!
//! Composite a scene's splat stream with whatever the machine has (the GPU when an adapter with
//! `FLOAT32_BLENDABLE` exists, else the CPU compositor, the same image either way):
//!
//! ```
//! use kasumi_core::pipeline::{SplatSettings, splat_stream};
//! use kasumi_gpu::Compositor;
//!
//! let scene = kasumi_core::test_scenes::hg_medium(32, 32);
//! let settings = SplatSettings::default();
//! let report = splat_stream(&scene, &settings)?;
//! let (mut compositor, why) = Compositor::auto();
//! if let Some(why) = why {
//!     eprintln!("compositing on the CPU: {why}");
//! }
//! let image = compositor.render(&report.view, &report.stream, settings.compositing)?;
//! assert_eq!((image.width(), image.height()), (32, 32));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod compositor;
pub mod context;
pub mod error;
pub mod headless;
pub mod passes;
pub mod renderer;

pub use compositor::{Compositor, CompositorKind, faster_for};
// The versions kasumi-gpu is built against, so an engine names the same types: a `wgpu::Device`
// of another wgpu major version is a different type.
pub use context::{ADAPTER_ENV, AdapterRequest, GpuContext, is_software_rasteriser};
pub use error::GpuError;
pub use headless::{DEFAULT_MAX_TILE, HeadlessRenderer};
pub use passes::{ShaderPipeline, colour_pass, render_target};
pub use renderer::{
    EngineDepth, SPLAT_SHADER, SplatRenderer, TargetDesc, Tile, clip_from_world, splat_polygon, splat_quad_bounds,
};
pub use {glam, kasumi_core, wgpu};
