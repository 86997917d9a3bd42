//! Scene files: RON text describing a [`Scene`] (the schema is in `docs/scene-format.md`).
//!
//! A file is one [`SceneFile`]: a `version`, the film, camera, background, ambient and lights,
//! named materials and grids, volumes that place a grid with a material, and procedural
//! [`Generator`]s that append their own grids, materials and (many) volumes. Grids come from
//! Mitsuba 3 `.vol` files and OpenVDB `.vdb` / NanoVDB `.nvdb` files (paths relative to the
//! scene file), from arrays written in the file, or from the procedural shapes of
//! [`kasumi_core::procedural`].
//!
//! Every file is read only if it is a regular file (a FIFO, `/dev/zero` or a directory is
//! refused before it is opened) and never past its length; a scene file larger than
//! [`MAX_SCENE_BYTES`] is refused unread.
//!
//! Reading goes through three checks, each with an error that says where and what:
//!
//! 1. **Syntax and schema** ([`parse`]): ron reports the position, `serde_path_to_error` the
//!    field path, e.g. `scene.ron:12:21: volumes[0].transform.size: expected a 3-tuple of
//!    floats …`. Unknown fields are refused (a misspelt field would otherwise be ignored
//!    silently).
//! 2. **Building** ([`SceneFile::build`]): names must resolve (`volumes[2].grid: no grid named
//!    "smok"; the grids are "smoke", "ball"`), `.vol` files must exist and hold the channels
//!    asked for (the message names the scene file and the `.vol` file).
//! 3. **The model** ([`Scene::validate`]): ranges of every parameter, reported with the file.
//!
//! The RON extensions `implicit_some` (write `attenuation: (points: …)` rather than
//! `Some((points: …))`) and `unwrap_variant_newtypes` (write `Cloud(particles: 2000)` and
//! `Euler(0, 45, 0)`) are on for every file.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Quat, UVec3, Vec3};
use kasumi_core::io::input;
use kasumi_core::io::vdb::{self, VdbError};
use kasumi_core::io::vol::{VolError, VolGrid};
use kasumi_core::procedural;
use kasumi_core::scene::{Camera, Film, Grid, Light, Material, MaterialKind, Phase, Transform, Volume};
use kasumi_core::{ModelError, Scene};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::generator::Generator;
use crate::sky::Sky;

/// Largest scene file read (64 MiB): scene files are text that names its grids' files, so a
/// larger one is not a scene file (or holds a `Raw` grid that belongs in a `.vol` file).
pub const MAX_SCENE_BYTES: u64 = 64 << 20;

/// The scene-file version this build reads and writes.
pub const VERSION: u32 = 1;

/// The embedded default scene (`assets/default.ron`): what `kasumi` shows without arguments.
pub const DEFAULT_SCENE: &str = include_str!("../assets/default.ron");

/// The name the embedded default scene has in messages.
pub const DEFAULT_SCENE_NAME: &str = "<embedded assets/default.ron>";

/// A scene file as written: everything a [`Scene`] needs, with names instead of indices.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Format version; this build reads [`VERSION`].
    pub version: u32,
    /// Image size, and the exposure and view transform of PNG output.
    pub film: Film,
    /// The camera.
    pub camera: Camera,
    /// Background radiance, linear RGB, composited only into PNG output.
    #[serde(default)]
    pub background: Vec3,
    /// Uniform ambient radiance `Ia`, linear RGB.
    #[serde(default)]
    pub ambient: Vec3,
    /// Lights.
    #[serde(default)]
    pub lights: Vec<LightEntry>,
    /// Materials, referred to by `name` from [`VolumeEntry::material`].
    #[serde(default)]
    pub materials: Vec<Material>,
    /// Grids, referred to by name from [`VolumeEntry::grid`].
    #[serde(default)]
    pub grids: Vec<GridEntry>,
    /// Placed volumes.
    #[serde(default)]
    pub volumes: Vec<VolumeEntry>,
    /// Procedural generators, run in order after the explicit volumes.
    #[serde(default)]
    pub generators: Vec<Generator>,
    /// Frames and keyed fields, for a sequence ([`animation`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub animation: Option<Animation>,
}

/// A light as a scene file writes it: the core's lights, or a sky that the build draws as
/// many directional lights ([`crate::sky`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LightEntry {
    /// A parallel light: `direction` is the way its light travels (any non-zero length; the
    /// build normalises it), `irradiance` its RGB irradiance on a surface facing it.
    Directional {
        /// Travel direction.
        direction: Vec3,
        /// Irradiance, linear RGB.
        irradiance: Vec3,
    },
    /// A point light of RGB `intensity`; `Li = intensity / r²`.
    Point {
        /// World position.
        position: Vec3,
        /// Radiant intensity, linear RGB.
        intensity: Vec3,
    },
    /// Light from the whole sphere of directions.
    Sky(Sky),
}

impl From<Light> for LightEntry {
    fn from(light: Light) -> Self {
        match light {
            Light::Directional { direction, irradiance } => Self::Directional { direction, irradiance },
            Light::Point { position, intensity } => Self::Point { position, intensity },
        }
    }
}

/// A named grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridEntry {
    /// Name the volumes use.
    pub name: String,
    /// Where the values come from.
    pub source: GridSource,
}

/// Where a grid's values come from. Procedural shapes are sampled at the cell centres of the
/// unit cube (see [`kasumi_core::procedural`]); sizes and radii are in unit-cube units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum GridSource {
    /// A Mitsuba 3 `.vol` file; `path` is relative to the scene file.
    Vol {
        /// The `.vol` file.
        path: PathBuf,
        /// Channel holding the density.
        #[serde(default)]
        density_channel: u32,
        /// Channel holding temperatures in kelvin, if any.
        #[serde(default)]
        temperature_channel: Option<u32>,
        /// First of three channels holding an RGB emission colour, if any.
        #[serde(default)]
        emission_channel: Option<u32>,
    },
    /// A float grid of an OpenVDB `.vdb` or NanoVDB `.nvdb` file (told apart by their first
    /// bytes); `path` is relative to the scene file. The grid's active bounding box becomes
    /// the grid's unit cube (OpenVDB voxel centres, at integer indices, are the cell centres;
    /// see [`kasumi_core::io::vdb`]), held as one dense grid or, in the sparse layout, as one
    /// brick per non-empty 8³ block: each volume placing the grid then becomes one volume per
    /// brick, at the brick's place in the box, which renders the same field.
    Vdb {
        /// The `.vdb` or `.nvdb` file.
        path: PathBuf,
        /// Name of the density grid; may be left out when the file holds one grid.
        #[serde(default)]
        grid: Option<String>,
        /// Name of a grid of the same file holding temperatures in kelvin, sampled on the
        /// density grid's cells (for `Temperature` materials).
        #[serde(default)]
        temperature: Option<String>,
        /// Convert a level set (signed distance) to density:
        /// `clamp(−sdf / level_set_width, 0, 1)`. Without it level sets are refused.
        #[serde(default)]
        fog_from_level_set: bool,
        /// Width of that ramp in world units (default: the level set's background value, its
        /// narrow-band half-width).
        #[serde(default)]
        level_set_width: Option<f32>,
        /// `Dense`, `Sparse`, or `Auto` (the default): dense for small or mostly full active
        /// boxes ([`vdb::Layout::Auto`]).
        #[serde(default, skip_serializing_if = "is_auto")]
        layout: vdb::Layout,
    },
    /// Values written in the file, `x` fastest: `density[(z·ny + y)·nx + x]`.
    Raw {
        /// Cells along x, y, z.
        dims: UVec3,
        /// Density per cell.
        density: Vec<f32>,
        /// Temperature per cell in kelvin.
        #[serde(default)]
        temperature: Option<Vec<f32>>,
        /// Emission colour per cell.
        #[serde(default)]
        emission: Option<Vec<Vec3>>,
    },
    /// Constant density everywhere (a homogeneous box).
    Constant {
        /// Cells along x, y, z.
        dims: UVec3,
        /// The density.
        density: f32,
    },
    /// A sphere centred in the cube, constant to `radius − falloff`, smoothstep to 0 at `radius`.
    Sphere {
        /// Cells along x, y, z.
        dims: UVec3,
        /// Outer radius (≤ 0.5 stays inside the cube).
        radius: f32,
        /// Width of the soft edge.
        falloff: f32,
        /// Density inside.
        density: f32,
    },
    /// A Gaussian `peak · exp(−|u − ½|² / 2σ²)` centred in the cube.
    Gaussian {
        /// Cells along x, y, z.
        dims: UVec3,
        /// Standard deviation.
        sigma: f32,
        /// Density at the centre.
        peak: f32,
    },
    /// The smooth asymmetric test field [`procedural::asymmetric`] times `density`.
    Analytic {
        /// Cells along x, y, z.
        dims: UVec3,
        /// Scale of the field (its values are in `[0, 1]`).
        density: f32,
    },
}

/// One placed volume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeEntry {
    /// Name for messages and the viewer (default: the grid's name).
    #[serde(default)]
    pub name: Option<String>,
    /// Name of a grid in [`SceneFile::grids`].
    pub grid: String,
    /// Name of a material in [`SceneFile::materials`].
    pub material: String,
    /// Where the grid's unit cube goes.
    pub transform: Placement,
    /// Multiplies every density value of the grid for this volume.
    #[serde(default = "one")]
    pub density_scale: f32,
}

fn one() -> f32 {
    1.0
}

fn is_auto(layout: &vdb::Layout) -> bool {
    *layout == vdb::Layout::Auto
}

/// Placement of a grid's unit cube: scale to `size`, rotate, then put its centre (or its
/// `u = 0` corner) at the given point. Give `centre` or `corner`, not both; neither means
/// centred on the origin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// Size of the box along its own axes, world units.
    pub size: Vec3,
    /// World position of the box's centre; the rotation turns about it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre: Option<Vec3>,
    /// World position of the corner `u = (0, 0, 0)`; the rotation turns about it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corner: Option<Vec3>,
    /// Rotation (identity by default).
    #[serde(default)]
    pub rotation: Rotation,
}

/// A rotation in a scene file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Rotation {
    /// Euler angles in degrees, applied about world X first, then Y, then Z
    /// ([`Transform::rotation_from_euler_deg`]).
    Euler(Vec3),
    /// A unit quaternion `(x, y, z, w)`.
    Quat(Quat),
}

impl Default for Rotation {
    fn default() -> Self {
        Self::Euler(Vec3::ZERO)
    }
}

impl Rotation {
    /// The quaternion.
    #[must_use]
    pub fn quat(&self) -> Quat {
        match *self {
            Self::Euler(deg) => Transform::rotation_from_euler_deg(deg),
            Self::Quat(q) => q,
        }
    }
}

impl Placement {
    /// The core transform; errors name the field relative to the placement.
    pub fn transform(&self) -> Result<Transform, ModelError> {
        let rotation = self.rotation.quat();
        match (self.centre, self.corner) {
            (Some(_), Some(_)) => Err(ModelError::new("corner", "give either centre or corner, not both")),
            (None, Some(corner)) => Ok(Transform { scale: self.size, rotation, translation: corner }),
            (centre, None) => Ok(Transform::centred(centre.unwrap_or(Vec3::ZERO), self.size, rotation)),
        }
    }
}

/// A scene file that cannot be read; every variant names the file.
#[derive(Debug, Error)]
pub enum SceneFileError {
    /// The scene file could not be read.
    #[error("{path}: cannot read the scene file: {source}")]
    Io {
        /// The scene file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The text is not a valid scene file.
    #[error("{path}:{line}:{column}: {field}{message}")]
    Parse {
        /// The scene file.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// 1-based column of the problem.
        column: usize,
        /// Field path (`volumes[0].transform.size: `), empty at the top level.
        field: FieldPath,
        /// What ron found and expected.
        message: String,
    },
    /// The file declares a version this build does not read.
    #[error("{path}: scene file version {found}, but this kasumi reads version {VERSION}")]
    Version {
        /// The scene file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
    },
    /// A value is out of range or a name does not resolve.
    #[error("{path}: {error}")]
    Model {
        /// The scene file.
        path: PathBuf,
        /// Which field and why.
        error: ModelError,
    },
    /// A `.vol` file named by a grid could not be read.
    #[error("{path}: {field}: {source}")]
    Vol {
        /// The scene file.
        path: PathBuf,
        /// The grid entry (`grids[0] "smoke"`).
        field: String,
        /// The `.vol` error (it names the `.vol` file).
        source: VolError,
    },
    /// A `.vdb` or `.nvdb` file named by a grid could not be read as density.
    #[error("{path}: {field}: {source}")]
    Vdb {
        /// The scene file.
        path: PathBuf,
        /// The grid entry (`grids[0] "smoke"`).
        field: String,
        /// The reader's error (it names the `.vdb` file); boxed to keep every result small.
        source: Box<VdbError>,
    },
    /// The grids and volumes would take more memory than the build's limit.
    #[error(
        "{path}: {field}: the scene's grids and volumes need at least {}, above the memory limit of {}; make the grids or generators smaller (dims, particles, templates, template_resolution), or raise the limit (kasumi's --memory-limit)",
        bytes_text(*needed),
        bytes_text(*limit)
    )]
    Memory {
        /// The scene file.
        path: PathBuf,
        /// The entry that reached the limit (`grids[3] "fog"`, `generators[0]`).
        field: String,
        /// Bytes counted up to and including that entry.
        needed: u64,
        /// The limit.
        limit: u64,
    },
}

/// A field path shown before a parse message, or nothing at the top level.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldPath(pub String);

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() || self.0 == "." { Ok(()) } else { write!(f, "{}: ", self.0) }
    }
}

fn ron_options() -> ron::Options {
    use ron::extensions::Extensions;
    ron::Options::default().with_default_extension(Extensions::IMPLICIT_SOME | Extensions::UNWRAP_VARIANT_NEWTYPES)
}

/// ron names glam's types; say how to write them.
fn with_hint(message: String) -> String {
    if message.contains("`Vec3`") {
        message + "; write a vector as (x, y, z)"
    } else if message.contains("`Quat`") {
        message + "; write a quaternion as (x, y, z, w)"
    } else if message.contains("`UVec3`") {
        message + "; write cell counts as (nx, ny, nz)"
    } else {
        message
    }
}

/// Only the version, read before the full schema so that a file from another version gets a
/// version error rather than a confusing schema one.
#[derive(Deserialize)]
struct VersionProbe {
    version: Option<u32>,
}

/// Parses scene-file text; `path` names the file in errors.
pub fn parse(text: &str, path: &Path) -> Result<SceneFile, SceneFileError> {
    // Editors on Windows may start UTF-8 files with a byte-order mark, which ron reads as a
    // stray character ("Expected opening `(`"); it carries no meaning in UTF-8.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let parse_error = |e: ron::error::SpannedError, field: String| SceneFileError::Parse {
        path: path.to_owned(),
        line: e.span.start.line,
        column: e.span.start.col,
        field: FieldPath(field.trim_end_matches(".?").trim_end_matches('?').to_owned()),
        message: with_hint(e.code.to_string()),
    };
    // A probe that fails (bad syntax) falls through to the full parse, which reports it.
    if let Ok(VersionProbe { version: Some(found) }) = ron_options().from_str::<VersionProbe>(text)
        && found != VERSION
    {
        return Err(SceneFileError::Version { path: path.to_owned(), found });
    }
    let options = ron_options();
    let mut de = ron::Deserializer::from_str_with_options(text, &options).map_err(|e| parse_error(e, String::new()))?;
    let file: SceneFile = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        let spanned = de.span_error(e.into_inner());
        parse_error(spanned, field)
    })?;
    de.end().map_err(|e| parse_error(de.span_error(e), String::new()))?;
    Ok(file)
}

/// Reads, builds and validates the scene file at `path` within [`default_memory_limit`].
pub fn load(path: &Path) -> Result<Scene, SceneFileError> {
    read(path)?.build_within(path, default_memory_limit())
}

/// The memory a build may take by default: 80% of `MemTotal` in `/proc/meminfo`, which leaves
/// room for the rest of the machine; `None` (no limit) where that file cannot be read.
#[must_use]
pub fn default_memory_limit() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024 / 5 * 4)
}

/// `1.5 GiB`, `300.0 MiB`, `12 B`.
#[must_use]
pub fn bytes_text(bytes: u64) -> String {
    let b = bytes as f64;
    match bytes {
        0..1024 => format!("{bytes} B"),
        1024..0x10_0000 => format!("{:.1} KiB", b / 1024.0),
        0x10_0000..0x4000_0000 => format!("{:.1} MiB", b / 1048576.0),
        _ if b < 1099511627776.0 => format!("{:.1} GiB", b / 1073741824.0),
        _ => format!("{:.1} TiB", b / 1099511627776.0),
    }
}

/// Reads and parses the scene file at `path` without building it. Only a regular file of at
/// most [`MAX_SCENE_BYTES`] is read.
pub fn read(path: &Path) -> Result<SceneFile, SceneFileError> {
    let io = |source: std::io::Error| SceneFileError::Io { path: path.to_owned(), source };
    let bytes = input::read_bounded(path, "scene (.ron)", MAX_SCENE_BYTES).map_err(io)?;
    let text = String::from_utf8(bytes)
        .map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, format!("is not UTF-8 text ({e})"))))?;
    parse(&text, path)
}

/// The embedded default scene, parsed.
pub fn default_scene_file() -> Result<SceneFile, SceneFileError> {
    parse(DEFAULT_SCENE, Path::new(DEFAULT_SCENE_NAME))
}

/// The embedded default scene, built.
pub fn default_scene() -> Result<Scene, SceneFileError> {
    default_scene_file()?.build(Path::new(DEFAULT_SCENE_NAME))
}

impl SceneFile {
    /// Builds and validates the scene. `origin` is the scene file's path: relative `.vol` paths
    /// are resolved against its folder, and errors name it. No memory limit applies beyond the
    /// per-grid and per-generator bounds; [`SceneFile::build_within`] adds one.
    pub fn build(&self, origin: &Path) -> Result<Scene, SceneFileError> {
        self.build_within(origin, None)
    }

    /// [`SceneFile::build`], refusing a scene whose grids and volumes would take more than
    /// `memory_limit` bytes before it allocates them: a procedural grid's size is known from
    /// its `dims` and checked before it is filled, a file's grid is counted as it is read, and
    /// a generator is counted when it is done. Each of those is bounded (512³ cells a grid,
    /// 10 M particles a generator), so no build passes the limit by more than one of them.
    ///
    /// A sequence builds its first frame; [`SceneFile::at_frame`] picks another.
    pub fn build_within(&self, origin: &Path, memory_limit: Option<u64>) -> Result<Scene, SceneFileError> {
        let model = |error: ModelError| SceneFileError::Model { path: origin.to_owned(), error };
        if self.version != VERSION {
            return Err(SceneFileError::Version { path: origin.to_owned(), found: self.version });
        }
        let framed = |g: &GridEntry| g.source.path().and_then(Path::to_str).is_some_and(animation::has_frame);
        if self.animation.is_some() || self.grids.iter().any(framed) {
            return self.at_frame(*self.frames().start()).map_err(model)?.build_within(origin, memory_limit);
        }
        let base = origin.parent().unwrap_or(Path::new(""));
        let grid_names = unique_names("grids", self.grids.iter().map(|g| g.name.as_str())).map_err(model)?;
        let material_names =
            unique_names("materials", self.materials.iter().map(|m| m.name.as_str())).map_err(model)?;
        let over = |field: String, needed: u64| match memory_limit {
            Some(limit) if needed > limit => {
                Err(SceneFileError::Memory { path: origin.to_owned(), field, needed, limit })
            }
            _ => Ok(()),
        };
        let mut used = 0u64;
        let mut grids: Vec<Arc<Grid>> = Vec::with_capacity(self.grids.len());
        let mut slots = Vec::with_capacity(self.grids.len());
        for (i, entry) in self.grids.iter().enumerate() {
            let field = || format!("grids[{i}] {:?}", entry.name);
            if let Some(bytes) = entry.source.bytes_before_build() {
                over(field(), used + bytes)?;
            }
            let built = entry.source.build(base).map_err(|e| match e {
                SourceError::Model(e) => model(e.within(&format!("grids[{i}].source"))),
                SourceError::Vol(source) => SceneFileError::Vol {
                    path: origin.to_owned(),
                    field: format!("grids[{i}] {:?}", entry.name),
                    source,
                },
                SourceError::Vdb(source) => SceneFileError::Vdb {
                    path: origin.to_owned(),
                    field: format!("grids[{i}] {:?}", entry.name),
                    source: Box::new(source),
                },
            })?;
            let before = grids.len();
            slots.push(built.into_slot(&mut grids));
            used += grids[before..].iter().map(|g| g.channel_bytes()).sum::<u64>();
            over(field(), used)?;
        }
        let mut volumes = Vec::with_capacity(self.volumes.len());
        // The scene's volumes made from each volume entry (several for a sparse grid).
        let mut from_entry = Vec::with_capacity(self.volumes.len());
        for (i, v) in self.volumes.iter().enumerate() {
            let at = |f: &str| format!("volumes[{i}].{f}");
            let grid = resolve(&grid_names, &v.grid, "grid").map_err(|e| model(ModelError::new(at("grid"), e)))?;
            let material = resolve(&material_names, &v.material, "material")
                .map_err(|e| model(ModelError::new(at("material"), e)))?;
            let transform = v.transform.transform().map_err(|e| model(e.within(&at("transform"))))?;
            let name = v.name.clone().unwrap_or_else(|| v.grid.clone());
            let first = volumes.len();
            match &slots[grid] {
                Slot::One(grid) => {
                    volumes.push(Volume { name, grid: *grid, material, transform, density_scale: v.density_scale });
                }
                Slot::Bricks(set) => {
                    for (k, b) in set.bricks.iter().enumerate() {
                        volumes.push(Volume {
                            name: format!("{name} brick {k}"),
                            grid: b.grid,
                            material,
                            transform: brick_transform(&transform, set.dims, b.offset, b.dims),
                            density_scale: v.density_scale * b.scale,
                        });
                    }
                }
            }
            from_entry.push(first..volumes.len());
            used += ((volumes.len() - first) * size_of::<Volume>()) as u64;
            over(format!("volumes[{i}]"), used)?;
        }
        let mut scene = Scene {
            grids,
            materials: self.materials.clone(),
            volumes,
            // Set below, once the generators' materials tell a sky how many directions it needs.
            lights: Vec::new(),
            ambient: self.ambient,
            background: self.background,
            camera: self.camera,
            film: self.film,
        };
        // Which generator made which volumes, to name it when one of them fails validation.
        let mut made_by = Vec::with_capacity(self.generators.len());
        for (i, g) in self.generators.iter().enumerate() {
            let first = scene.volumes.len();
            let grids_before = scene.grids.len();
            g.append_to(&mut scene).map_err(|e| model(e.within(&format!("generators[{i}]"))))?;
            used += scene.grids[grids_before..].iter().map(|g| g.channel_bytes()).sum::<u64>()
                + ((scene.volumes.len() - first) * size_of::<Volume>()) as u64;
            over(format!("generators[{i}]"), used)?;
            made_by.push(first..scene.volumes.len());
        }
        // The file's lights come first, then those the generators made.
        let generated = std::mem::take(&mut scene.lights);
        scene.lights = self.core_lights(&scene.materials, base).map_err(model)?;
        scene.lights.extend(generated);
        scene.validate().map_err(|e| model(self.in_file_terms(e, &from_entry, &made_by)))?;
        Ok(scene)
    }

    /// A core error about `volumes[N]` in the file's words: the file writes `size` where the
    /// core has `Transform::scale` and `centre` or `corner` where it has `translation`, the
    /// scene's volumes `from_entry[i]` come from the file's `volumes[i]` (several bricks of a
    /// sparse grid, or one volume), and volumes past those were made by a generator
    /// (`made_by[k]` holds generator `k`'s volumes).
    fn in_file_terms(
        &self,
        mut e: ModelError,
        from_entry: &[std::ops::Range<usize>],
        made_by: &[std::ops::Range<usize>],
    ) -> ModelError {
        let Some((index, rest)) = e
            .path
            .strip_prefix("volumes[")
            .and_then(|r| r.split_once(']'))
            .and_then(|(n, rest)| Some((n.parse::<usize>().ok()?, rest.to_owned())))
        else {
            return e;
        };
        let found = from_entry.iter().position(|r| r.contains(&index));
        if let Some((n, entry)) = found.and_then(|n| Some((n, self.volumes.get(n)?))) {
            e.path = format!("volumes[{n}]{rest}");
            let range = &from_entry[n];
            if range.len() > 1 {
                e.reason = format!(
                    "{} (in brick {} of the {} of its sparse grid)",
                    e.reason,
                    index - range.start,
                    range.len()
                );
            }
            if let Some(field) = rest.strip_prefix(".transform.scale") {
                e.path = format!("volumes[{n}].transform.size{field}");
            } else if let Some(field) = rest.strip_prefix(".transform.translation") {
                let given = if entry.transform.corner.is_some() { "corner" } else { "centre" };
                e.path = format!("volumes[{n}].transform.{given}{field}");
                if given == "centre" {
                    e.reason =
                        format!("{} (the value is the box's corner u = 0 that the centre and size give)", e.reason);
                }
            }
        } else if let Some(k) = made_by.iter().position(|r| r.contains(&index)) {
            e.path = format!("generators[{k}]: volumes[{index}]{rest}");
        }
        e
    }

    /// The file as pretty RON text, which [`parse`] reads back to the same value.
    #[must_use]
    pub fn to_ron(&self) -> String {
        use ron::extensions::Extensions;
        let pretty = ron::ser::PrettyConfig::new()
            .struct_names(false)
            .extensions(Extensions::IMPLICIT_SOME | Extensions::UNWRAP_VARIANT_NEWTYPES);
        // Serialising plain data into a String cannot fail: no map keys are non-strings and
        // every float is written as it is.
        ron::ser::to_string_pretty(self, pretty).unwrap_or_else(|e| format!("// cannot serialise: {e}"))
    }
}

/// Most lights a file may come to once its skies are drawn as directional lights.
pub const MAX_LIGHTS: usize = 4096;

impl SceneFile {
    /// The file's lights as the core's, for a scene of `materials`: directional lights
    /// normalised (a zero or non-finite direction is left for [`Scene::validate`] to report),
    /// each sky as the directional lights its error budget asks for given the materials'
    /// phase functions ([`crate::sky::LoadedSky::directions_for`]), its image read relative to
    /// `base` (the scene file's folder).
    pub fn core_lights(&self, materials: &[Material], base: &Path) -> Result<Vec<Light>, ModelError> {
        let mut phases: Vec<Phase> = Vec::new();
        for m in materials {
            if let MaterialKind::Phase { phase, .. } = m.kind
                && !phases.contains(&phase)
            {
                phases.push(phase);
            }
        }
        let mut lights = Vec::with_capacity(self.lights.len());
        for (i, entry) in self.lights.iter().enumerate() {
            match entry {
                &LightEntry::Directional { direction, irradiance } => {
                    let unit = if direction.length() > 0.0 && direction.is_finite() {
                        direction.normalize()
                    } else {
                        direction
                    };
                    lights.push(Light::Directional { direction: unit, irradiance });
                }
                &LightEntry::Point { position, intensity } => lights.push(Light::Point { position, intensity }),
                LightEntry::Sky(sky) => {
                    let sky = sky.load(base, &format!("lights[{i}]"))?;
                    lights.extend(sky.lights(sky.directions_for(&phases)));
                }
            }
            if lights.len() > MAX_LIGHTS {
                return Err(ModelError::new(
                    format!("lights[{i}]"),
                    format!(
                        "the lights come to {} (skies count their directions), above {MAX_LIGHTS}: each is a light pass; use fewer or give skies fewer directions",
                        lights.len()
                    ),
                ));
            }
        }
        Ok(lights)
    }
}

/// Index of every name; duplicates are an error naming the list.
fn unique_names<'a>(list: &str, names: impl Iterator<Item = &'a str>) -> Result<Vec<(&'a str, usize)>, ModelError> {
    let mut out: Vec<(&str, usize)> = Vec::new();
    for (i, n) in names.enumerate() {
        if let Some((_, j)) = out.iter().find(|(m, _)| *m == n) {
            return Err(ModelError::new(
                format!("{list}[{i}].name"),
                format!("{n:?} is already the name of {list}[{j}]"),
            ));
        }
        out.push((n, i));
    }
    Ok(out)
}

fn resolve(names: &[(&str, usize)], name: &str, what: &str) -> Result<usize, String> {
    names.iter().find(|(n, _)| *n == name).map(|(_, i)| *i).ok_or_else(|| {
        let known: Vec<String> = names.iter().map(|(n, _)| format!("{n:?}")).collect();
        if known.is_empty() {
            format!("no {what} named {name:?}: the file defines no {what}s")
        } else {
            format!("no {what} named {name:?}; the {what}s are {}", known.join(", "))
        }
    })
}

/// Most cells a procedural grid, or the active box of a `.vdb` grid, may have (512³): more is
/// a typo (or a file that needs cropping), and would exhaust memory.
const MAX_CELLS: u64 = 1 << 27;

fn check_cells(dims: UVec3) -> Result<(), ModelError> {
    let n = dims.as_u64vec3().element_product();
    if dims.min_element() == 0 || n > MAX_CELLS {
        return Err(ModelError::new("dims", format!("{dims} must have every side ≥ 1 and at most {MAX_CELLS} cells")));
    }
    Ok(())
}

enum SourceError {
    Model(ModelError),
    Vol(VolError),
    Vdb(VdbError),
}

impl From<ModelError> for SourceError {
    fn from(e: ModelError) -> Self {
        Self::Model(e)
    }
}

/// What a grid source builds: one grid, or the bricks of a sparse grid.
enum Built {
    One(Grid),
    Bricks(BrickSet<Arc<Grid>>),
}

/// A sparse grid: the cells of a `dims` box, of which only `bricks` are stored; `G` is a
/// brick's grid (built) or its index in the scene's grids (placed).
struct BrickSet<G> {
    dims: UVec3,
    bricks: Vec<PlacedBrick<G>>,
}

/// One brick: the cells `offset .. offset + dims` of its set's box, drawn with `grid` at
/// `scale` times the volume's density scale (a constant brick is a shared grid of ones).
struct PlacedBrick<G> {
    grid: G,
    offset: UVec3,
    dims: UVec3,
    scale: f32,
}

/// Where a grid entry's grids are in the scene.
enum Slot {
    One(usize),
    Bricks(BrickSet<usize>),
}

impl Built {
    /// Appends the grids to `grids`; constant bricks of the same size share one grid of ones.
    fn into_slot(self, grids: &mut Vec<Arc<Grid>>) -> Slot {
        match self {
            Self::One(g) => {
                grids.push(Arc::new(g));
                Slot::One(grids.len() - 1)
            }
            Self::Bricks(set) => {
                // Only the grids of ones are shared (the set holds them more than once).
                let mut shared: Vec<(Arc<Grid>, usize)> = Vec::new();
                let bricks = set
                    .bricks
                    .into_iter()
                    .map(|b| {
                        let known = shared.iter().find(|(g, _)| Arc::ptr_eq(g, &b.grid)).map(|(_, i)| *i);
                        let grid = known.unwrap_or_else(|| {
                            if Arc::strong_count(&b.grid) > 1 {
                                shared.push((b.grid.clone(), grids.len()));
                            }
                            grids.push(b.grid);
                            grids.len() - 1
                        });
                        PlacedBrick { grid, offset: b.offset, dims: b.dims, scale: b.scale }
                    })
                    .collect();
                Slot::Bricks(BrickSet { dims: set.dims, bricks })
            }
        }
    }
}

/// The placement of the cells `offset .. offset + dims` of a `box_dims` grid whose unit cube
/// `parent` places: the same rotation, the sub-box's size and corner (computed in f64 so that
/// the bricks' cell centres land where the whole grid's would, to f32 rounding).
fn brick_transform(parent: &Transform, box_dims: UVec3, offset: UVec3, dims: UVec3) -> Transform {
    let size = parent.scale.as_dvec3();
    let cell = size / box_dims.as_dvec3();
    let corner = (cell * offset.as_dvec3()).as_vec3();
    Transform {
        scale: (cell * dims.as_dvec3()).as_vec3(),
        rotation: parent.rotation,
        translation: (parent.translation.as_dvec3() + (parent.rotation * corner).as_dvec3()).as_vec3(),
    }
}

impl GridSource {
    /// The file the grid reads, if it reads one.
    #[must_use]
    pub fn path(&self) -> Option<&Path> {
        match self {
            Self::Vol { path, .. } | Self::Vdb { path, .. } => Some(path),
            _ => None,
        }
    }

    /// The file the grid reads, mutable.
    pub fn path_mut(&mut self) -> Option<&mut PathBuf> {
        match self {
            Self::Vol { path, .. } | Self::Vdb { path, .. } => Some(path),
            _ => None,
        }
    }

    /// Bytes the grid will take, where that is known before building it: the procedural
    /// shapes' `dims` (one density value a cell). Files are counted once read.
    fn bytes_before_build(&self) -> Option<u64> {
        match self {
            Self::Constant { dims, .. }
            | Self::Sphere { dims, .. }
            | Self::Gaussian { dims, .. }
            | Self::Analytic { dims, .. } => Some(4 * dims.as_u64vec3().element_product()),
            Self::Vol { .. } | Self::Vdb { .. } | Self::Raw { .. } => None,
        }
    }

    /// The grid; relative `.vol`, `.vdb` and `.nvdb` paths are resolved against `base`.
    fn build(&self, base: &Path) -> Result<Built, SourceError> {
        if let Self::Constant { dims, .. }
        | Self::Sphere { dims, .. }
        | Self::Gaussian { dims, .. }
        | Self::Analytic { dims, .. } = self
        {
            check_cells(*dims)?;
        }
        Ok(Built::One(match self {
            Self::Vol { path, density_channel, temperature_channel, emission_channel } => {
                let full = base.join(path);
                let vol = VolGrid::read(&full).map_err(SourceError::Vol)?;
                let channel = |field: &str, c: u32, width: u32| {
                    if c + width <= vol.channels {
                        Ok(vol.channel(c))
                    } else {
                        Err(SourceError::Vol(VolError::Format {
                            path: full.clone(),
                            offset: 20,
                            reason: format!(
                                "{field} = {c} asks for channel {}, but the file has {} channel(s)",
                                c + width - 1,
                                vol.channels
                            ),
                        }))
                    }
                };
                // Negative values are named by their byte offset in the `.vol` file, which is
                // where a user can look for them.
                let non_negative = |field: &str, c: u32, values: Vec<f32>| match values.iter().position(|v| *v < 0.0) {
                    None => Ok(values),
                    Some(i) => Err(SourceError::Vol(VolError::Format {
                        path: full.clone(),
                        offset: vol.value_offset(i, c),
                        reason: format!("{field} {c}: cell {i} holds {}, but values must be ≥ 0", values[i]),
                    })),
                };
                let density = non_negative(
                    "density_channel",
                    *density_channel,
                    channel("density_channel", *density_channel, 1)?,
                )?;
                let mut grid = Grid::try_new(vol.dims, density)?;
                if let Some(c) = temperature_channel {
                    let t = non_negative("temperature_channel", *c, channel("temperature_channel", *c, 1)?)?;
                    grid = grid.with_temperature(t)?;
                }
                if let Some(c) = emission_channel {
                    let (r, g, b) = (channel("emission_channel", *c, 3)?, vol.channel(c + 1), vol.channel(c + 2));
                    grid = grid
                        .with_emission(r.iter().zip(&g).zip(&b).map(|((&r, &g), &b)| Vec3::new(r, g, b)).collect())?;
                }
                grid
            }
            // The one source that may build bricks rather than one grid.
            Self::Vdb { path, grid, temperature, fog_from_level_set, level_set_width, layout } => {
                let options = vdb::LoadOptions {
                    fog_from_level_set: *fog_from_level_set,
                    level_set_width: *level_set_width,
                    max_cells: MAX_CELLS,
                    layout: *layout,
                    ..vdb::LoadOptions::default()
                };
                return vdb_source(&base.join(path), grid.as_deref(), temperature.as_deref(), &options);
            }
            Self::Raw { dims, density, temperature, emission } => {
                let mut grid = Grid::try_new(*dims, density.clone())?;
                if let Some(t) = temperature {
                    grid = grid.with_temperature(t.clone())?;
                }
                if let Some(e) = emission {
                    grid = grid.with_emission(e.clone())?;
                }
                grid
            }
            Self::Constant { dims, density } => {
                // `procedural::constant_box` fills cell by cell through a closure; one fill is
                // five times faster, which matters for a 512³ box.
                if !(density.is_finite() && *density >= 0.0) {
                    return Err(ModelError::new("density", format!("{density} must be a finite number ≥ 0")).into());
                }
                Grid::try_new(*dims, vec![*density; dims.as_u64vec3().element_product() as usize])?
            }
            Self::Sphere { dims, radius, falloff, density } => {
                procedural::smooth_sphere(*dims, *radius, *falloff, *density)?
            }
            Self::Gaussian { dims, sigma, peak } => procedural::gaussian_blob(*dims, *sigma, *peak)?,
            Self::Analytic { dims, density } => procedural::asymmetric_field(*dims, *density)?,
        }))
    }
}

/// A `Vdb` source's grid: one grid in the dense layout, bricks in the sparse one.
fn vdb_source(
    path: &Path,
    grid: Option<&str>,
    temperature: Option<&str>,
    options: &vdb::LoadOptions,
) -> Result<Built, SourceError> {
    let loaded = vdb::load(path, grid, temperature, options).map_err(SourceError::Vdb)?;
    Ok(match loaded {
        vdb::Loaded::Dense(d) => {
            let mut g = Grid::try_new(d.dims, d.density)?;
            if let Some(t) = d.temperature {
                g = g.with_temperature(t)?;
            }
            Built::One(g)
        }
        vdb::Loaded::Sparse(b) => Built::Bricks(bricks(b)?),
    })
}

/// A sparse grid's bricks as grids: cells as they are, constant bricks as instances of one
/// grid of ones per brick size, their value carried as density scale (the renderers apply
/// the scale before a material's attenuation curve, so this is exact).
fn bricks(b: vdb::Bricks) -> Result<BrickSet<Arc<Grid>>, ModelError> {
    let mut ones: Vec<(UVec3, Arc<Grid>)> = Vec::new();
    let mut out = Vec::with_capacity(b.bricks.len());
    for brick in b.bricks {
        let (grid, scale) = match brick.values {
            vdb::BrickValues::Cells(values) => {
                let mut g = Grid::try_new(brick.dims, values)?;
                if let Some(t) = brick.temperature {
                    g = g.with_temperature(t)?;
                }
                (Arc::new(g), 1.0)
            }
            vdb::BrickValues::Constant(v) => {
                let shared = ones.iter().find(|(d, _)| *d == brick.dims).map(|(_, g)| g.clone());
                let g = match shared {
                    Some(g) => g,
                    None => {
                        let n = brick.dims.as_u64vec3().element_product() as usize;
                        let g = Arc::new(Grid::try_new(brick.dims, vec![1.0; n])?);
                        ones.push((brick.dims, g.clone()));
                        g
                    }
                };
                (g, v)
            }
        };
        out.push(PlacedBrick { grid, offset: brick.offset, dims: brick.dims, scale });
    }
    Ok(BrickSet { dims: b.dims, bricks: out })
}

#[cfg(test)]
mod tests;

pub mod animation;
pub use animation::Animation;
