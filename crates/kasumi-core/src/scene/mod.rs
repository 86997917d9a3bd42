//! The scene model: shared grids, materials, placed volumes, lights, camera and film.
//!
//! Everything is plain data; the stages (light pass, view pass, compositors, reference) read a
//! [`Scene`] and never change it.

pub mod camera;
pub mod light;
pub mod material;
pub mod volume;

use std::sync::Arc;

use glam::Vec3;

pub use camera::{Camera, Projection, Ray, View};
pub use light::Light;
pub use material::{AttenuationCurve, Material, MaterialKind, Phase, TemperatureMap};
pub use volume::{Aabb, Grid, Transform, Volume};

use crate::error::ModelError;
use material::{finite_nonneg, finite_nonneg_rgb};

/// Largest absolute world coordinate of a volume's box, the camera's position and target.
///
/// Every renderer works in f32 (24-bit mantissa, about 7 decimal digits): at 10⁶ world units a
/// position is resolved to about 0.06 units, and far beyond that a ray's steps and a splat's
/// footprint round to nothing (a box of size 10³⁰ renders as nothing in the splat method and
/// black in the reference). The bound keeps positions where the renderers agree.
pub const MAX_COORDINATE: f32 = 1e6;

/// Smallest size of a volume's box on any axis, world units (f32 precision, as for
/// [`MAX_COORDINATE`]).
pub const MIN_SIZE: f32 = 1e-6;

/// Largest size of a volume's box on any axis, and largest orthographic image height, world
/// units (f32 precision, as for [`MAX_COORDINATE`]).
pub const MAX_SIZE: f32 = 1e6;

/// Largest ratio of the scene's extent (volumes and camera) to its smallest cell: f32 has 24
/// bits (1.7·10⁷ steps over any length), so beyond about 10⁷ a cell is no longer resolved
/// where the scene reaches farthest.
pub const MAX_EXTENT_OVER_CELL: f32 = 1e7;

/// Why the ranges exist, appended to their messages.
const F32_WHY: &str = "f32 positions (24-bit mantissa) lose the cells beyond it";

/// `x` as written in a scene file: plainly, or in exponent form when plain digits would run
/// long (f32's `Display` writes 1e30 with 31 digits).
fn number_text(x: f32) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e7).contains(&x.abs()) { format!("{x}") } else { format!("{x:e}") }
}

/// `v` as `(x, y, z)`, each as [`number_text`] writes it.
fn vec_text(v: Vec3) -> String {
    format!("({}, {}, {})", number_text(v.x), number_text(v.y), number_text(v.z))
}

/// Checks that every coordinate of the position `v` is finite and within ±[`MAX_COORDINATE`];
/// the error names `path` (procedural generators check their positions with it too).
pub fn check_coordinate(path: &str, v: Vec3) -> Result<(), ModelError> {
    if v.is_finite() && v.abs().max_element() <= MAX_COORDINATE {
        Ok(())
    } else {
        Err(ModelError::new(
            path,
            format!(
                "{} must be finite and within ±{MAX_COORDINATE:e} world units on every axis: {F32_WHY}",
                vec_text(v)
            ),
        ))
    }
}

/// Checks that every component of the size `v` is in [[`MIN_SIZE`], [`MAX_SIZE`]].
pub(crate) fn check_size(path: &str, v: Vec3) -> Result<(), ModelError> {
    if v.is_finite() && v.min_element() >= MIN_SIZE && v.max_element() <= MAX_SIZE {
        Ok(())
    } else {
        Err(ModelError::new(
            path,
            format!("{} must be in [{MIN_SIZE:e}, {MAX_SIZE:e}] world units on every axis: {F32_WHY}", vec_text(v)),
        ))
    }
}

/// Image size, and the exposure and view transform of 8-bit images.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Exposure in stops for 8-bit output: radiance × 2^exposure before the view transform.
    #[serde(default)]
    pub exposure: f32,
    /// How 8-bit output encodes radiance: `standard` (clamp, sRGB) or `agx`.
    #[serde(default, skip_serializing_if = "crate::image::ViewTransform::is_standard")]
    pub view: crate::image::ViewTransform,
}

/// A complete scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Shared voxel grids (templates); volumes refer to them by index.
    pub grids: Vec<Arc<Grid>>,
    /// Materials; volumes refer to them by index.
    pub materials: Vec<Material>,
    /// Placed instances.
    pub volumes: Vec<Volume>,
    /// Lights.
    pub lights: Vec<Light>,
    /// Uniform ambient radiance `Ia`, unshadowed.
    pub ambient: Vec3,
    /// Background radiance `Bbg`, composited only into PNG output.
    pub background: Vec3,
    /// The camera.
    pub camera: Camera,
    /// Image size and exposure.
    pub film: Film,
}

impl Scene {
    /// Checks every parameter and reference; the error names the offending field.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (i, m) in self.materials.iter().enumerate() {
            m.validate(&format!("materials[{i}]"))?;
        }
        for (i, v) in self.volumes.iter().enumerate() {
            let at = |f: &str| format!("volumes[{i}].{f}");
            if v.grid >= self.grids.len() {
                return Err(ModelError::new(
                    at("grid"),
                    format!("index {} but there are {} grids", v.grid, self.grids.len()),
                ));
            }
            if v.material >= self.materials.len() {
                return Err(ModelError::new(
                    at("material"),
                    format!("index {} but there are {} materials", v.material, self.materials.len()),
                ));
            }
            finite_nonneg(&at("density_scale"), v.density_scale)?;
            let t = &v.transform;
            check_size(&at("transform.scale"), t.scale)?;
            if !(t.rotation.is_finite() && (t.rotation.length() - 1.0).abs() < 1e-3) {
                return Err(ModelError::new(at("transform.rotation"), "must be a finite unit quaternion"));
            }
            check_coordinate(&at("transform.translation"), t.translation)?;
            // The whole box, not only its corner, must stay in range: a centred box of the
            // largest size reaches half its size beyond its centre.
            let b = t.world_bounds(Vec3::ZERO);
            let far = b.min.abs().max(b.max.abs()).max_element();
            if far > MAX_COORDINATE {
                return Err(ModelError::new(
                    at("transform"),
                    format!(
                        "the box reaches {} world units from the origin (bounds {} to {}); every point of a volume must be within ±{MAX_COORDINATE:e} on every axis: {F32_WHY}",
                        number_text(far),
                        vec_text(b.min),
                        vec_text(b.max)
                    ),
                ));
            }
            if matches!(self.materials[v.material].kind, MaterialKind::Temperature { .. })
                && self.grids[v.grid].temperature().is_none()
            {
                return Err(ModelError::new(
                    at("grid"),
                    "a temperature material needs a grid with a temperature channel",
                ));
            }
        }
        for (i, l) in self.lights.iter().enumerate() {
            l.validate(&format!("lights[{i}]"))?;
        }
        finite_nonneg_rgb("ambient", self.ambient)?;
        finite_nonneg_rgb("background", self.background)?;
        self.camera.validate("camera")?;
        self.check_extent()?;
        if self.film.width == 0 || self.film.height == 0 || self.film.width > 16384 || self.film.height > 16384 {
            return Err(ModelError::new(
                "film",
                format!("{}×{} must be 1..=16384 on each side", self.film.width, self.film.height),
            ));
        }
        if !self.film.exposure.is_finite() {
            return Err(ModelError::new("film.exposure", "must be finite"));
        }
        Ok(())
    }

    /// The extent of the volumes and the camera over the smallest cell must stay below
    /// [`MAX_EXTENT_OVER_CELL`]; the error names the volume with the smallest cell.
    fn check_extent(&self) -> Result<(), ModelError> {
        let cell = |i: usize| {
            let v = &self.volumes[i];
            v.transform.cell_size(self.grid_of(v).dims()).min_element()
        };
        let Some(finest) = (0..self.volumes.len()).min_by(|&a, &b| cell(a).total_cmp(&cell(b))) else {
            return Ok(());
        };
        let bounds = self.bounds().union_point(self.camera.position);
        let extent = (bounds.max - bounds.min).max_element();
        let ratio = extent / cell(finest);
        if ratio < MAX_EXTENT_OVER_CELL {
            return Ok(());
        }
        Err(ModelError::new(
            format!("volumes[{finest}]"),
            format!(
                "its cells of {} world units are {ratio:.1e} times smaller than the scene's extent of {} (volumes and camera); the ratio must stay below {MAX_EXTENT_OVER_CELL:e}: {F32_WHY}",
                number_text(cell(finest)),
                number_text(extent)
            ),
        ))
    }

    /// The grid of volume `v`.
    #[must_use]
    pub fn grid_of(&self, v: &Volume) -> &Grid {
        &self.grids[v.grid]
    }

    /// The material of volume `v`.
    #[must_use]
    pub fn material_of(&self, v: &Volume) -> &Material {
        &self.materials[v.material]
    }

    /// World bounds of the support of volume `i` (the box grown by half a cell).
    #[must_use]
    pub fn volume_bounds(&self, i: usize) -> Aabb {
        let v = &self.volumes[i];
        v.transform.world_bounds(Volume::support_pad(self.grid_of(v)))
    }

    /// World bounds of all volumes.
    #[must_use]
    pub fn bounds(&self) -> Aabb {
        (0..self.volumes.len()).fold(Aabb::EMPTY, |b, i| b.union(self.volume_bounds(i)))
    }

    /// The camera resolved for the film size.
    #[must_use]
    pub fn view(&self) -> View {
        self.camera.view(self.film.width, self.film.height)
    }

    /// Total number of cells over all placed volumes (instances count their grid each time).
    #[must_use]
    pub fn voxel_count(&self) -> usize {
        self.volumes.iter().map(|v| self.grid_of(v).len()).sum()
    }
}
