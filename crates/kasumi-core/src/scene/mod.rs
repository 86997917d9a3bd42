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

/// Image size and the exposure used when writing 8-bit images.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Exposure in stops for PNG output: radiance × 2^exposure before the sRGB encode.
    #[serde(default)]
    pub exposure: f32,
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
            if !(t.scale.is_finite() && t.scale.min_element() > 0.0) {
                return Err(ModelError::new(
                    at("transform.scale"),
                    format!("{} must be finite and > 0 on every axis", t.scale),
                ));
            }
            if !(t.rotation.is_finite() && (t.rotation.length() - 1.0).abs() < 1e-3) {
                return Err(ModelError::new(at("transform.rotation"), "must be a finite unit quaternion"));
            }
            if !t.translation.is_finite() {
                return Err(ModelError::new(at("transform.translation"), "must be finite"));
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
