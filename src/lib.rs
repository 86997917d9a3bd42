//! # kasumi
//!
//! A volume renderer for gaseous phenomena (clouds, lightning, fire) made of many small 3D
//! textures, after Ota et al. 2002: voxels sorted along each light and shaded through 2D shadow
//! buffers, then sorted back to front from the camera and composited as splats, converging to
//! one physical model that a reference ray marcher computes independently.
//!
//! This crate is the facade: it re-exports the workspace's crates and owns the `kasumi`
//! binary, whose subcommands are `render`, `compare`, `export`, `table`, `bench`, `study`
//! (speed against accuracy, charted, for a user's scene) and `view`; docs/cli.md describes
//! them.
//!
//! - [`core`]: the scene model, the splat method's stages, the CPU compositor, the reference
//!   ray marcher, metrics and image I/O (pure Rust).
//! - [`gpu`]: the wgpu splat renderer, headless or inside an engine's device.
//! - [`scenes`]: scene files and the cloud, lightning and explosion generators.
//! - [`viewer`]: the eframe/egui viewer.
//!
//! ## Usage
//!
//! Load a scene file, render it with the splat method, and write the image:
//!
//! ```
//! use kasumi::core::io::image_io::{ToneMap, write_image};
//! use kasumi::core::{SplatSettings, render_splat};
//! use std::path::Path;
//!
//! let mut scene = kasumi::scenes::file::load(Path::new("assets/small-cloud.ron"))?;
//! (scene.film.width, scene.film.height) = (64, 48);
//! let (image, times) = render_splat(&scene, &SplatSettings::default())?;
//! println!("{}×{} in {:.2} s", image.width(), image.height(), times.total());
//! let out = std::env::temp_dir().join("kasumi-doc-small-cloud.png");
//! write_image(&out, &image, ToneMap::of(&scene))?;
//! # std::fs::remove_file(out)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub use kasumi_core as core;
pub use kasumi_gpu as gpu;
pub use kasumi_scenes as scenes;
pub use kasumi_viewer as viewer;

pub use kasumi_core::{Image, ModelError, Scene};
