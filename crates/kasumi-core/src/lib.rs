//! # kasumi-core
//!
//! The pure-Rust core of kasumi, a renderer for clouds, lightning, fire and other gaseous
//! phenomena made of many small 3D textures, with first-order scattering and self-shadowing.
//! It implements the method of Ota et al. 2002 ("OpenGL-based rendering of three-dimensional
//! textures taking into account first order light scattering"): voxels sorted along each light
//! and shaded through 2D shadow buffers, then sorted back to front from the camera and
//! composited as splats — made to converge to one physical model, which a reference ray
//! marcher here computes independently.
//!
//! Data flows one way, one module per stage:
//! scene → light pass → lit voxels → view sort → compositor → image.
//!
//! ## Conventions
//!
//! | thing | convention |
//! |---|---|
//! | space | right-handed, y up; world units arbitrary (scenes say what a unit is) |
//! | colour | linear Rec.709 RGB everywhere; sRGB only when writing 8-bit images |
//! | placement | a volume's grid fills the unit cube `[0,1]³`, mapped to the world by scale, then rotation (unit quaternion; scene files also take Euler degrees applied about X, then Y, then Z), then translation ([`scene::Transform`]) |
//! | grid values | at cell centres `((i+0.5)/nx, …)`; the density is the trilinear interpolation of the grid padded with one cell of zeros on every side, so it fades to zero over the half cell around the box (exactly what a tent³ splat kernel reproduces) |
//! | camera | perspective with a *full vertical* field of view, or orthographic; pixel `(i, j)`, `i` the column and `j` the row, covers `[i, i+1)×[j, j+1)`, row 0 at the top |
//! | pixel value | the *average* radiance over the pixel's area (a box filter), not a point sample |
//! | lights | directional: the direction its light *travels*, and irradiance E (RGB); point: position, intensity I (RGB), `Li = I/r²` |
//! | output | EXR and engine targets hold premultiplied radiance without the background, `alpha = 1 − T` (T the transmittance of the whole ray); the background is composited only into PNG output |
//! | ambient | `Ia` is a uniform ambient radiance (RGB), unshadowed |
//!
//! ## The model
//!
//! Extinction `σt(x) = Σk γk·ρk(x)` over absorbing volumes. The source per unit extinction of
//! volume k seen along ωv is `Jk = Iek + Ambk + Σi Li·Ti·fk(ωl,i, ωv)` (`shading.rs`). Shadows
//! `Ti = exp(−∫ σ't)` towards each light use `ρ' = trilinear(c(values))`, `c` the material's
//! attenuation curve. Along an eye ray
//! `B = ∫ T(0,t)·[Σk γk·ρk·Jk + Σe εe] dt + T(0,∞)·Bbg`, where non-absorbing emissive volumes
//! add `εe = γe·ρe·Iee` per unit length and are in neither `σt` nor the shadows. Per-voxel
//! emission (an emission channel, or a temperature map) is evaluated at the cells and
//! interpolated weighted by density, so the emitted power is trilinear in the cells' powers
//! (`shading::emission_at`). docs/model.md derives the model and its discretisation.

//! ## Usage
//!
//! Build a scene (here a built-in test scene; scene files load through `kasumi-scenes`),
//! render it with the splat method on the CPU and with the reference, compare, and write the
//! image:
//!
//! ```
//! use kasumi_core::{NoProgress, ReferenceSettings, SplatSettings, metrics, reference, render_splat, test_scenes};
//!
//! let scene = test_scenes::hg_medium(48, 48);
//! let (splat, times) = render_splat(&scene, &SplatSettings::default())?;
//! let truth = reference::render(&scene, &ReferenceSettings::default(), &NoProgress)?;
//! let error = metrics::rel_l2(&splat, &truth)?;
//! assert!(error < 0.1, "{error}");
//! println!("splat in {:.3} s, {:.2}% from the reference", times.total(), 100.0 * error);
//!
//! # #[cfg(feature = "image-files")] {
//! use kasumi_core::io::image_io::{ToneMap, write_image};
//! let out = std::env::temp_dir().join("kasumi-doc-hg-medium.png");
//! write_image(&out, &splat, ToneMap::of(&scene))?;
//! # std::fs::remove_file(out)?;
//! # }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A viewer or engine keeps a [`stages::Stages`] instead of calling [`pipeline::render_splat`],
//! so that a camera move re-runs only the view pass, and draws [`stages::Stages::stream`] with
//! its own compositor (kasumi-gpu's `SplatRenderer` on its device, or [`CpuCompositor`]).
//!
//! The names re-exported at the top are what a tool or an engine needs; each stage's module
//! holds its settings, statistics and the explanation of its algorithm.

// The stages, in the order data flows through them, and what they share.
pub mod compositor;
pub mod light_pass;
pub mod lit;
pub mod lod;
pub mod merge;
pub mod occlusion;
pub mod pipeline;
pub mod reference;
pub mod refine;
pub mod scene;
pub mod splat;
pub mod stages;
pub mod view_pass;

// Files, measurements and studies.
pub mod io;
pub mod metrics;
pub mod predict;
pub mod procedural;
pub mod study;
pub mod test_scenes;
pub mod variation;

mod blackbody;
mod error;
mod image;
mod kernel;
mod progress;
mod shading;

pub use compositor::CpuCompositor;
pub use error::ModelError;
pub use image::{Image, ToneMap, ViewTransform, tone_map};
pub use merge::{MergeSettings, MergeStats, merge_instances};
pub use occlusion::OcclusionSettings;
pub use pipeline::{Quality, SplatSettings, StreamReport, render_splat, splat_stream};
pub use progress::{Cancelled, NoProgress, Progress};
pub use reference::ReferenceSettings;
pub use scene::{Aabb, Camera, Film, Grid, Light, Material, Scene, Transform, View, Volume};
pub use splat::{Compositing, SplatStream};
pub use stages::Stages;
