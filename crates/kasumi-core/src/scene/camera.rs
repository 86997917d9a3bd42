//! Cameras and the pixel ↔ ray mapping every renderer shares.
//!
//! Pixel `(i, j)` (column, row) covers `[i, i+1) × [j, j+1)` in continuous pixel coordinates,
//! row 0 at the top. A pixel's value is the average radiance over that square.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

use super::{MAX_SIZE, MIN_SIZE, check_coordinate};
use crate::error::ModelError;

/// How the camera projects.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Projection {
    /// Perspective with the *full vertical* field of view in degrees.
    Perspective {
        /// Full vertical field of view, degrees, in (0, 180).
        fov_y_deg: f32,
    },
    /// Orthographic; `height` is the world height the image spans.
    Orthographic {
        /// World units covered by the image's height.
        height: f32,
    },
}

/// A camera looking from `position` at `target`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Eye position (perspective) or a point on the image plane (orthographic).
    pub position: Vec3,
    /// Point the camera looks at.
    pub target: Vec3,
    /// Up hint.
    pub up: Vec3,
    /// Projection.
    pub projection: Projection,
}

/// A ray `origin + t·dir`, `dir` unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Start point.
    pub origin: Vec3,
    /// Unit direction.
    pub dir: Vec3,
}

/// The camera resolved for one image size: the orthonormal frame and scale factors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Eye or image-plane centre.
    pub position: Vec3,
    /// Unit forward.
    pub forward: Vec3,
    /// Unit right.
    pub right: Vec3,
    /// Unit up (orthogonal to forward and right).
    pub up: Vec3,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Perspective: `tan(fov_y / 2)`; orthographic: half the world height.
    pub half_extent: f32,
    /// True for orthographic.
    pub orthographic: bool,
}

impl Camera {
    /// Checks the camera; `path` names it in errors.
    pub fn validate(&self, path: &str) -> Result<(), ModelError> {
        if !(self.position.is_finite() && self.target.is_finite() && self.up.is_finite()) {
            return Err(ModelError::new(path, "position, target and up must be finite"));
        }
        check_coordinate(&format!("{path}.position"), self.position)?;
        check_coordinate(&format!("{path}.target"), self.target)?;
        let f = self.target - self.position;
        if f.length() < 1e-6 {
            return Err(ModelError::new(format!("{path}.target"), "must differ from position"));
        }
        // Both cases fail the same rule but need different fixes, so the message names which.
        let rule = "up must be a non-zero vector not parallel to the view direction";
        let up = self.up.normalize_or_zero();
        if up == Vec3::ZERO {
            return Err(ModelError::new(format!("{path}.up"), format!("is the zero vector; {rule}, e.g. (0, 1, 0)")));
        }
        if f.normalize().cross(up).length() < 1e-4 {
            return Err(ModelError::new(
                format!("{path}.up"),
                format!("is parallel to the view direction (target − position); {rule}"),
            ));
        }
        match self.projection {
            Projection::Perspective { fov_y_deg } if !(fov_y_deg > 0.0 && fov_y_deg < 179.0) => {
                Err(ModelError::new(format!("{path}.projection.fov_y_deg"), format!("{fov_y_deg} must be in (0, 179)")))
            }
            Projection::Orthographic { height } if !(MIN_SIZE..=MAX_SIZE).contains(&height) => Err(ModelError::new(
                format!("{path}.projection.height"),
                format!(
                    "{height} must be in [{MIN_SIZE:e}, {MAX_SIZE:e}] world units: f32 positions (24-bit mantissa) lose the cells beyond it"
                ),
            )),
            _ => Ok(()),
        }
    }

    /// Resolves the camera for a `width × height` image.
    #[must_use]
    pub fn view(&self, width: u32, height: u32) -> View {
        let forward = (self.target - self.position).normalize();
        let right = forward.cross(self.up).normalize();
        let up = right.cross(forward);
        let (half_extent, orthographic) = match self.projection {
            Projection::Perspective { fov_y_deg } => ((0.5 * fov_y_deg.to_radians()).tan(), false),
            Projection::Orthographic { height } => (0.5 * height, true),
        };
        View { position: self.position, forward, right, up, width, height, half_extent, orthographic }
    }
}

impl View {
    /// `width / height`.
    #[must_use]
    pub fn aspect(&self) -> f32 {
        self.width as f32 / self.height as f32
    }

    /// Screen coordinates in [-1, 1] (x right, y up) of continuous pixel position `p`.
    #[must_use]
    pub(crate) fn pixel_to_ndc(&self, p: Vec2) -> Vec2 {
        Vec2::new(2.0 * p.x / self.width as f32 - 1.0, 1.0 - 2.0 * p.y / self.height as f32)
    }

    /// The ray through continuous pixel position `p`.
    #[must_use]
    pub fn ray(&self, p: Vec2) -> Ray {
        let n = self.pixel_to_ndc(p);
        let sx = n.x * self.half_extent * self.aspect();
        let sy = n.y * self.half_extent;
        if self.orthographic {
            Ray { origin: self.position + sx * self.right + sy * self.up, dir: self.forward }
        } else {
            Ray { origin: self.position, dir: (self.forward + sx * self.right + sy * self.up).normalize() }
        }
    }

    /// Continuous pixel position and view depth (distance along `forward`) of world point `x`;
    /// `None` when it lies behind a perspective camera.
    #[must_use]
    pub fn project(&self, x: Vec3) -> Option<(Vec2, f32)> {
        let d = x - self.position;
        let z = d.dot(self.forward);
        let (sx, sy) = if self.orthographic {
            (d.dot(self.right), d.dot(self.up))
        } else {
            if z <= 0.0 {
                return None;
            }
            (d.dot(self.right) / z, d.dot(self.up) / z)
        };
        let nx = sx / (self.half_extent * self.aspect());
        let ny = sy / self.half_extent;
        Some((Vec2::new((nx + 1.0) * 0.5 * self.width as f32, (1.0 - ny) * 0.5 * self.height as f32), z))
    }

    /// World length that one pixel spans at view depth `z`.
    #[must_use]
    pub fn pixel_world_size(&self, z: f32) -> f32 {
        let h = 2.0 * self.half_extent / self.height as f32;
        if self.orthographic { h } else { h * z.max(0.0) }
    }
}
