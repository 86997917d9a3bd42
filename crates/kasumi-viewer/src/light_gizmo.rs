//! The light-direction gizmo: a sphere seen through the current camera, with a dot where the
//! direction *towards the light* pierces it.
//!
//! Scenes store a directional light's *travel* direction (docs/model.md §2.1); people think of where
//! the light is. The gizmo therefore shows and edits `towards = −travel`, and says so in its
//! label. The sphere is drawn in the camera's frame (right, up, back), so dragging the dot right
//! moves the light to the right of the picture. A point in the disc lifts to the hemisphere
//! facing the camera or the one behind, whichever the light is on now (a filled dot in front,
//! a ring behind); the "flip" button moves it through the rim to the other side. Dragging
//! outside the disc clamps to the rim (the light exactly side-on).

use egui::{Color32, Pos2, Sense, Stroke, Ui, Vec2};
use glam::Vec3;

/// The camera frame the sphere is drawn in: unit right, up and back (towards the eye).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GizmoFrame {
    /// Screen right.
    pub right: Vec3,
    /// Screen up.
    pub up: Vec3,
    /// Out of the screen, towards the viewer.
    pub back: Vec3,
}

impl GizmoFrame {
    /// Disc coordinates (x right, y up, in the unit disc) of unit direction `d`, and whether it
    /// points towards the viewer.
    #[must_use]
    pub fn to_disc(&self, d: Vec3) -> (glam::Vec2, bool) {
        (glam::Vec2::new(d.dot(self.right), d.dot(self.up)), d.dot(self.back) >= 0.0)
    }

    /// The unit direction at disc point `p` on the front (`front`) or back hemisphere; points
    /// outside the disc clamp to the rim.
    #[must_use]
    pub fn from_disc(&self, p: glam::Vec2, front: bool) -> Vec3 {
        let p = if p.length() > 1.0 { p.normalize() } else { p };
        let z = (1.0 - p.length_squared()).max(0.0).sqrt();
        let z = if front { z } else { -z };
        (p.x * self.right + p.y * self.up + z * self.back).normalize()
    }
}

/// Draws the gizmo for the direction `towards` (unit, towards the light) and lets the user
/// drag it; returns true when it changed.
pub fn towards_light(ui: &mut Ui, towards: &mut Vec3, frame: GizmoFrame, diameter: f32) -> bool {
    let (rect, response) = ui.allocate_exact_size(Vec2::splat(diameter), Sense::drag());
    let centre = rect.center();
    let radius = 0.5 * diameter - 4.0;
    let (_, front) = frame.to_disc(*towards);
    let mut changed = false;
    if let Some(pointer) = response.interact_pointer_pos()
        && response.dragged()
    {
        let q = (pointer - centre) / radius;
        *towards = frame.from_disc(glam::Vec2::new(q.x, -q.y), front);
        changed = true;
    }
    let painter = ui.painter_at(rect);
    let visuals = ui.visuals();
    painter.circle(centre, radius, visuals.extreme_bg_color, Stroke::new(1.0, visuals.weak_text_color()));
    // The equator and meridian of the camera frame, as orientation cues.
    painter.line_segment([centre - Vec2::X * radius, centre + Vec2::X * radius], Stroke::new(0.5, Color32::GRAY));
    painter.line_segment([centre - Vec2::Y * radius, centre + Vec2::Y * radius], Stroke::new(0.5, Color32::GRAY));
    let (p, front) = frame.to_disc(*towards);
    let dot = Pos2::new(centre.x + p.x * radius, centre.y - p.y * radius);
    let sun = Color32::from_rgb(255, 200, 60);
    painter.line_segment([centre, dot], Stroke::new(1.5, sun));
    if front {
        painter.circle_filled(dot, 6.0, sun);
    } else {
        painter.circle_stroke(dot, 6.0, Stroke::new(2.0, sun));
    }
    changed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> GizmoFrame {
        let back = Vec3::new(0.3, 0.4, 0.8).normalize();
        let right = Vec3::Y.cross(back).normalize();
        GizmoFrame { right, up: back.cross(right), back }
    }

    #[test]
    fn disc_round_trip_on_both_hemispheres() {
        let f = frame();
        for d in [Vec3::new(0.2, 0.9, 0.1), Vec3::new(-0.5, -0.3, -0.8), Vec3::X] {
            let d = d.normalize();
            let (p, front) = f.to_disc(d);
            let back = f.from_disc(p, front);
            assert!((back - d).length() < 1e-4, "{d} → {p} {front} → {back}");
        }
    }

    #[test]
    fn outside_the_disc_clamps_to_the_rim() {
        let f = frame();
        let d = f.from_disc(glam::Vec2::new(3.0, 0.0), true);
        assert!((d - f.right).length() < 1e-5, "{d}");
    }
}
