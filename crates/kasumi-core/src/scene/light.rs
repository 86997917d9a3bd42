//! Lights.

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::ModelError;
use crate::scene::material::finite_nonneg_rgb;

/// A light source.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Light {
    /// A parallel light: `direction` is the way its light travels (unit), `irradiance` its RGB
    /// irradiance on a surface facing it.
    Directional {
        /// Travel direction, unit length.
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
}

impl Light {
    /// Unit direction from `x` towards the light, and the distance to it (∞ for directional).
    #[must_use]
    pub fn towards(&self, x: Vec3) -> (Vec3, f32) {
        match *self {
            Self::Directional { direction, .. } => (-direction, f32::INFINITY),
            Self::Point { position, .. } => {
                let d = position - x;
                let r = d.length();
                (d / r.max(f32::MIN_POSITIVE), r)
            }
        }
    }

    /// Unshadowed incident radiance scale `Li` at `x` (irradiance or `I / r²`).
    #[must_use]
    pub fn incident(&self, x: Vec3) -> Vec3 {
        match *self {
            Self::Directional { irradiance, .. } => irradiance,
            Self::Point { position, intensity } => intensity / (position - x).length_squared().max(1e-12),
        }
    }

    /// Checks the parameters; `path` names the light in errors.
    pub fn validate(&self, path: &str) -> Result<(), ModelError> {
        match *self {
            Self::Directional { direction, irradiance } => {
                if !(direction.is_finite() && (direction.length() - 1.0).abs() < 1e-3) {
                    return Err(ModelError::new(
                        format!("{path}.direction"),
                        format!("{direction} must be a finite unit vector (the way the light travels)"),
                    ));
                }
                finite_nonneg_rgb(&format!("{path}.irradiance"), irradiance)
            }
            Self::Point { position, intensity } => {
                if !position.is_finite() {
                    return Err(ModelError::new(format!("{path}.position"), "must be finite"));
                }
                finite_nonneg_rgb(&format!("{path}.intensity"), intensity)
            }
        }
    }
}
