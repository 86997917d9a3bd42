//! # kasumi-scenes
//!
//! Scene files and procedural generators. [`file`] reads and writes kasumi's RON scene files
//! (schema in `docs/scene-format.md`) and holds the embedded default scene; [`generator`] is
//! the list of generators a file can call. The generators are the seed paper's phenomena: a
//! cumulus [`cloud`], a branching [`lightning`] bolt and a fireball [`explosion`]. Each has a
//! `Params` struct whose `Default` is the paper's scene and whose `append_to` adds seeded,
//! deterministic templates, materials and instances to a [`kasumi_core::Scene`].

pub mod cloud;
pub mod explosion;
pub mod file;
pub mod generator;
pub mod lightning;
pub mod mitsuba;
pub mod noise;

pub use file::{SceneFile, SceneFileError};
pub use generator::Generator;
