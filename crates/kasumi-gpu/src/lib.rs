//! # kasumi-gpu
//!
//! kasumi's wgpu splat renderer: the view-sorted, shaded voxel stream of
//! [`kasumi_core::splat`] drawn as one instanced polygon per splat (in a few draws when the stream
//! exceeds the device's buffer limits), with the same exact tent³ kernel, sub-pixel dilation and
//! premultiplied compositing as the CPU compositor (docs/model.md §3.2), so both agree to FLIP ≤ 0.01.
//!
//! Two ways in:
//! - **Headless** ([`HeadlessRenderer`] on a [`GpuContext`]): kasumi picks an adapter with
//!   `FLOAT32_BLENDABLE` (Vulkan first; `KASUMI_ADAPTER=substring` overrides), accumulates in
//!   `Rgba32Float` and reads back a [`kasumi_core::Image`]. [`GpuError::NoAdapter`] tells the
//!   caller to fall back to the CPU compositor.
//! - **Bring your own device** ([`SplatRenderer`]): an engine creates the pipeline for its own
//!   target format, blend state and optional depth buffer ([`TargetDesc`], [`EngineDepth`]),
//!   calls [`SplatRenderer::prepare`] with its `Device` and `Queue`, then
//!   [`SplatRenderer::record`] into its own encoder and texture view (or
//!   [`SplatRenderer::draw`] into its own render pass). The output is premultiplied radiance,
//!   `alpha = 1 − T` (see [`renderer`] for the convention over an engine's colour).
//!
//! The shaders live in `shaders/` at the workspace root; [`SPLAT_SHADER`] embeds the pipeline's.

pub mod context;
pub mod error;
pub mod headless;
pub mod passes;
pub mod renderer;

pub use context::{ADAPTER_ENV, AdapterRequest, GpuContext};
pub use error::GpuError;
pub use headless::HeadlessRenderer;
pub use passes::{ShaderPipeline, colour_pass, render_target};
pub use renderer::{
    EngineDepth, SPLAT_SHADER, SplatRenderer, TargetDesc, clip_from_world, splat_polygon, splat_quad_bounds,
};
