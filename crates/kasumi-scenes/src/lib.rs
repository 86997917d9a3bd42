//! # kasumi-scenes
//!
//! Scene files and procedural generators. [`file`](mod@file) reads and writes kasumi's RON
//! scene files (schema in `docs/scene-format.md`) and holds the embedded default scene;
//! [`generator`] is the list of generators a file can call. The generators are the seed
//! paper's phenomena: a cumulus [`cloud`], a branching [`lightning`] bolt and a fireball
//! [`explosion`]. Each has a `Params` struct whose `Default` is the paper's scene and whose
//! `append_to` adds seeded, deterministic templates, materials and instances to a
//! [`kasumi_core::Scene`].

//!
//! ## Usage
//!
//! ```
//! use kasumi_core::pipeline::{SplatSettings, render_splat};
//! use std::path::Path;
//!
//! let text = r#"(
//!     version: 1,
//!     film: (width: 32, height: 24),
//!     camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Orthographic(height: 4)),
//!     lights: [Directional(direction: (0, -1, 0), irradiance: (2, 2, 2))],
//!     materials: [(name: "fog", gamma: 0.5, kind: Phase(albedo: (0.8, 0.8, 0.8), phase: Isotropic))],
//!     grids: [(name: "ball", source: Sphere(dims: (16, 16, 16), radius: 0.45, falloff: 0.1, density: 1))],
//!     volumes: [(grid: "ball", material: "fog", transform: (size: (2, 2, 2)))],
//! )"#;
//! let scene = kasumi_scenes::file::parse(text, Path::new("inline.ron"))?.build(Path::new("inline.ron"))?;
//! let (image, _) = render_splat(&scene, &SplatSettings::default())?;
//! assert!(image.pixels().iter().any(|p| p.x > 0.0));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod cloud;
pub mod explosion;
pub mod file;
pub mod generator;
pub mod lightning;
pub mod mitsuba;
pub mod noise;
pub mod sky;

pub use file::{SceneFile, SceneFileError};
pub use generator::Generator;
