//! Orbit, pan and zoom: the mouse's view of a [`Camera`].
//!
//! The camera is kept as spherical coordinates about its target (yaw about world +y, pitch
//! above the horizontal plane, distance), the usual "turntable" of DCC tools: orbiting can never
//! roll the horizon, and the pole is avoided by clamping the pitch just short of ±90°, which
//! keeps the scene's `up = +y` valid ([`Camera::validate`] rejects an up parallel to the view).
//! Pan moves the target in the image plane by the world size of the dragged pixels at the
//! target's depth, so the point under the cursor stays under it; zoom scales the distance
//! geometrically, so each wheel step is the same ratio at every scale.

use glam::Vec3;
use kasumi_core::scene::{Camera, Projection};

/// Largest pitch magnitude, radians (just short of the pole).
const MAX_PITCH: f32 = 1.55;

/// Smallest orbit distance, world units.
const MIN_DISTANCE: f32 = 1e-3;

/// A camera as the mouse moves it: a target, a distance and two angles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Orbit {
    /// Point orbited about and looked at.
    pub target: Vec3,
    /// Distance from the target to the eye.
    pub distance: f32,
    /// Angle about +y, radians; 0 puts the eye on +z of the target.
    pub yaw: f32,
    /// Angle above the horizontal plane, radians, in `[−MAX_PITCH, MAX_PITCH]`.
    pub pitch: f32,
}

impl Orbit {
    /// The orbit that reproduces `camera`'s position and target (its up is replaced by +y).
    #[must_use]
    pub fn from_camera(camera: &Camera) -> Self {
        let d = camera.position - camera.target;
        let distance = d.length().max(MIN_DISTANCE);
        let pitch = (d.y / distance).clamp(-1.0, 1.0).asin().clamp(-MAX_PITCH, MAX_PITCH);
        let yaw = d.x.atan2(d.z);
        Self { target: camera.target, distance, yaw, pitch }
    }

    /// Unit vector from the target to the eye.
    #[must_use]
    pub fn back(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        Vec3::new(cp * sy, sp, cp * cy)
    }

    /// Eye position.
    #[must_use]
    pub fn position(&self) -> Vec3 {
        self.target + self.distance * self.back()
    }

    /// Writes position, target and up into `camera`, keeping its projection.
    pub fn apply(&self, camera: &mut Camera) {
        camera.position = self.position();
        camera.target = self.target;
        camera.up = Vec3::Y;
    }

    /// Turns the eye about the target by `dx`, `dy` radians (yaw, pitch).
    pub fn rotate(&mut self, dx: f32, dy: f32) {
        self.yaw = (self.yaw + dx).rem_euclid(core::f32::consts::TAU);
        self.pitch = (self.pitch + dy).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// Moves the target by `dx`, `dy` pixels of an image `height` pixels tall seen through
    /// `projection`, so the content follows the cursor.
    pub fn pan(&mut self, dx: f32, dy: f32, height: f32, projection: Projection) {
        let world_per_px = match projection {
            Projection::Perspective { fov_y_deg } => 2.0 * self.distance * (0.5 * fov_y_deg.to_radians()).tan(),
            Projection::Orthographic { height: h } => h,
        } / height.max(1.0);
        let forward = -self.back();
        let right = forward.cross(Vec3::Y).normalize();
        let up = right.cross(forward);
        self.target += world_per_px * (-dx * right + dy * up);
    }

    /// Scales the distance by `factor` (< 1 moves closer).
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance * factor).max(MIN_DISTANCE);
        }
    }
}

/// Radians of orbit per pixel dragged.
pub const ORBIT_RADIANS_PER_PIXEL: f32 = 0.01;

/// Distance factor per unit of scroll (egui's points): `exp(−k·scroll)`.
pub const ZOOM_PER_SCROLL_POINT: f32 = 0.002;

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera {
            position: Vec3::new(3.0, 2.0, 5.0),
            target: Vec3::new(0.5, 0.2, -0.1),
            up: Vec3::Y,
            projection: Projection::Perspective { fov_y_deg: 40.0 },
        }
    }

    #[test]
    fn round_trips_a_camera() {
        let c = camera();
        let mut out = c;
        Orbit::from_camera(&c).apply(&mut out);
        assert!((out.position - c.position).length() < 1e-5, "{} vs {}", out.position, c.position);
        assert_eq!(out.target, c.target);
    }

    #[test]
    fn rotation_keeps_distance_and_clamps_pitch() {
        let mut o = Orbit::from_camera(&camera());
        let d = o.distance;
        o.rotate(1.0, 10.0);
        assert!((o.position() - o.target).length() - d < 1e-4);
        assert_eq!(o.pitch, MAX_PITCH);
        let mut c = camera();
        o.apply(&mut c);
        assert!(c.validate("camera").is_ok(), "the pole clamp keeps +y a valid up");
    }

    #[test]
    fn pan_moves_the_target_in_the_image_plane() {
        let mut o = Orbit::from_camera(&camera());
        let before = o;
        o.pan(100.0, 0.0, 600.0, Projection::Perspective { fov_y_deg: 40.0 });
        let moved = o.target - before.target;
        assert!(moved.dot(before.back()).abs() < 1e-5, "no motion along the view axis");
        // Dragging right moves the content right, i.e. the target left.
        let right = (-before.back()).cross(Vec3::Y).normalize();
        let expect = 100.0 / 600.0 * 2.0 * before.distance * 20f32.to_radians().tan();
        assert!((moved.dot(right) + expect).abs() < 1e-4, "{} vs {}", moved.dot(right), -expect);
    }

    #[test]
    fn zoom_is_geometric_and_bounded() {
        let mut o = Orbit::from_camera(&camera());
        let d = o.distance;
        o.zoom(0.5);
        assert!((o.distance - 0.5 * d).abs() < 1e-5);
        o.zoom(0.0);
        o.zoom(f32::NAN);
        assert!((o.distance - 0.5 * d).abs() < 1e-5, "bad factors are ignored");
    }
}
