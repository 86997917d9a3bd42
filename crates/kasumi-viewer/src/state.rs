//! What the viewer edits: the scene, the camera orbit and the render settings, with the
//! operations the panels, the mouse, the benchmark and the tests all go through.
//!
//! Keeping every edit behind these methods is what lets the tests say "the image after setting
//! the camera and the light by numbers matches a direct render of the saved scene": the test
//! calls the same methods the widgets call.

use std::path::{Path, PathBuf};

use glam::Vec3;
use kasumi_core::lod::LodSettings;
use kasumi_core::merge::MergeSettings;
use kasumi_core::pipeline::SplatSettings;
use kasumi_core::scene::{Camera, Light, Projection};
use kasumi_core::{ModelError, Scene};

use crate::camera_control::Orbit;
use crate::light_gizmo::GizmoFrame;

/// Scenes of more level-0 voxels than this open with instance merging on.
pub const MERGE_ABOVE_VOXELS: usize = 20_000_000;

/// Cells of a merged grid along its longest axis when merging is on: cells of about 5 px for
/// the paper's cloud filling an 800×600 view (docs/viewer.md).
pub const MERGE_CELLS: u32 = 128;

/// Which renderer draws the 3D view.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Method {
    /// The splat pipeline (interactive).
    #[default]
    Splat,
    /// A progressive reference render of the same view, with its difference to the splat
    /// image.
    Reference,
}

/// How the viewer lowers its quality while the user drags (the camera, a light, a slider), and
/// refines when the mouse is released.
///
/// Dragging re-renders every frame, so each frame must be cheap: the view is rendered at
/// `1/downscale` of its size (shown with nearest upscaling) at a coarser level of detail in
/// both passes, and the view levels chosen at the start of the drag are held. (An orbit never
/// re-runs the light pass anyway: its levels come from the shadow buffer, not the camera.) On
/// release the view is rendered once more at full size with [`ViewerState::settings`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interaction {
    /// Lower the quality while dragging at all.
    pub enabled: bool,
    /// Internal resolution divisor while dragging (1: full size).
    pub downscale: u32,
    /// Level-of-detail bias while dragging: the largest drawn cell in internal pixels, and the
    /// largest cell of the light pass in shadow-buffer texels (`LodSettings::light_bias`).
    pub lod_bias: f32,
    /// Largest optical depth per cell that coarsening may reach while dragging.
    pub lod_max_tau: f32,
}

impl Default for Interaction {
    fn default() -> Self {
        // Measured at 800×600 on lavapipe (docs/viewer.md): a quarter of the resolution and
        // coarse cells are what bring a frame near 15 fps; half the resolution is 3–4× slower.
        // The τ cap is lifted to what a preview tolerates: the merged cloud's core holds
        // τ > 2 per cell even at level 0, which would keep every preview at full detail.
        Self { enabled: true, downscale: 4, lod_bias: 16.0, lod_max_tau: 16.0 }
    }
}

/// Which quality a frame was rendered at.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FrameMode {
    /// [`ViewerState::settings`] at the view's full size.
    #[default]
    Refined,
    /// [`Interaction`]'s lower quality, while the user drags.
    Interactive,
}

/// The viewer's editable state.
#[derive(Clone, Debug)]
pub struct ViewerState {
    /// The scene being edited (its film size is the saved size; the view uses the window's).
    pub scene: Scene,
    /// File the scene came from; `None` for the embedded default.
    pub path: Option<PathBuf>,
    /// The camera the scene was opened with (for "reset").
    pub initial_camera: Camera,
    /// The camera as the mouse moves it.
    pub orbit: Orbit,
    /// Splat pipeline settings (of refined frames, and of `kasumi render`).
    pub settings: SplatSettings,
    /// The lower quality used while dragging.
    pub interaction: Interaction,
    /// Which renderer the view shows.
    pub method: Method,
    /// Show the overlays (timings, light arrow) drawn over the 3D view.
    pub show_overlays: bool,
}

impl ViewerState {
    /// The state for a validated `scene` loaded from `path`.
    pub fn new(scene: Scene, path: Option<PathBuf>) -> Result<Self, ModelError> {
        scene.validate()?;
        let orbit = Orbit::from_camera(&scene.camera);
        let merge = (scene.voxel_count() > MERGE_ABOVE_VOXELS).then(|| MergeSettings::with_cells(MERGE_CELLS));
        Ok(Self {
            initial_camera: scene.camera,
            scene,
            path,
            orbit,
            settings: SplatSettings {
                // Scenes of many voxels are drawn merged (kasumi_core::merge): at the paper's
                // 75,290 particles the instances overlap six deep and a frame would be 150 M
                // splats; merged it is well under a million (docs/viewer.md).
                merge,
                ..SplatSettings::default()
            },
            interaction: Interaction::default(),
            method: Method::Splat,
            show_overlays: true,
        })
    }

    /// Shows another frame of the scene's sequence: its scene, seen from the camera the frame
    /// keys. Edits of the shown frame are not carried to the next.
    pub fn show_frame(&mut self, scene: Scene) -> Result<(), ModelError> {
        scene.validate()?;
        self.orbit = Orbit::from_camera(&scene.camera);
        self.scene = scene;
        Ok(())
    }

    /// The settings and internal size of a frame in `mode` for a view of `size` pixels.
    #[must_use]
    pub fn frame_settings(&self, mode: FrameMode, size: [u32; 2]) -> (SplatSettings, [u32; 2]) {
        let i = &self.interaction;
        if mode == FrameMode::Refined || !i.enabled {
            return (self.settings, size);
        }
        let mut settings = self.settings;
        let lod = settings.lod.get_or_insert_with(LodSettings::default);
        lod.bias = lod.bias.max(i.lod_bias);
        // A light drag re-runs the light pass every frame: at the refined light levels (one
        // texel per cell) it would cost as much as the rest of the frame.
        lod.light_bias = lod.light_bias.max(i.lod_bias);
        lod.max_tau = lod.max_tau.max(i.lod_max_tau);
        let d = i.downscale.max(1);
        (settings, [size[0].div_ceil(d).max(1), size[1].div_ceil(d).max(1)])
    }

    /// Sets the camera by numbers (numeric entry): position, target and projection; the up
    /// vector becomes +y, as the orbit keeps it.
    pub fn set_camera(&mut self, position: Vec3, target: Vec3, projection: Projection) -> Result<(), ModelError> {
        let camera = Camera { position, target, up: Vec3::Y, projection };
        camera.validate("camera")?;
        self.scene.camera = camera;
        self.orbit = Orbit::from_camera(&camera);
        Ok(())
    }

    /// Applies an orbit edit (rotate, pan, zoom) to the scene's camera.
    pub fn edit_orbit(&mut self, edit: impl FnOnce(&mut Orbit)) {
        edit(&mut self.orbit);
        self.orbit.apply(&mut self.scene.camera);
    }

    /// Back to the camera the scene was opened with.
    pub fn reset_camera(&mut self) {
        self.scene.camera = self.initial_camera;
        self.orbit = Orbit::from_camera(&self.initial_camera);
    }

    /// The gizmo frame of the current camera (right, up, back).
    #[must_use]
    pub fn gizmo_frame(&self) -> GizmoFrame {
        let view = self.scene.camera.view(1, 1);
        GizmoFrame { right: view.right, up: view.up, back: -view.forward }
    }

    /// Direction towards directional light `i` (the negated travel direction the scene
    /// stores); `None` for a point light or a bad index.
    #[must_use]
    pub fn light_towards(&self, i: usize) -> Option<Vec3> {
        match self.scene.lights.get(i)? {
            Light::Directional { direction, .. } => Some(-*direction),
            Light::Point { .. } => None,
        }
    }

    /// Points directional light `i` so that its light comes *from* `towards` (any non-zero
    /// vector; it is normalised). The scene stores the travel direction `−towards`.
    pub fn set_light_towards(&mut self, i: usize, towards: Vec3) -> Result<(), ModelError> {
        let at = format!("lights[{i}]");
        let t = towards.normalize_or_zero();
        if !t.is_finite() || t == Vec3::ZERO {
            return Err(ModelError::new(format!("{at}.direction"), "the direction towards the light must be non-zero"));
        }
        match self.scene.lights.get_mut(i) {
            Some(Light::Directional { direction, .. }) => {
                *direction = -t;
                Ok(())
            }
            Some(Light::Point { .. }) => Err(ModelError::new(at, "is a point light; set its position instead")),
            None => Err(ModelError::new(at, format!("there are {} lights", self.scene.lights.len()))),
        }
    }

    /// Adds a white directional light coming from above the camera's right shoulder.
    pub fn add_light(&mut self) {
        let f = self.gizmo_frame();
        let towards = (f.right + f.up + f.back).normalize();
        self.scene.lights.push(Light::Directional { direction: -towards, irradiance: Vec3::ONE });
    }

    /// Removes light `i` (no-op for a bad index).
    pub fn remove_light(&mut self, i: usize) {
        if i < self.scene.lights.len() {
            self.scene.lights.remove(i);
        }
    }

    /// Checks what the panels can change (lights, materials, ambient, camera): cheap enough for
    /// every frame, unlike a full [`Scene::validate`] of every volume.
    pub fn validate_edits(&self) -> Result<(), ModelError> {
        for (i, m) in self.scene.materials.iter().enumerate() {
            m.validate(&format!("materials[{i}]"))?;
        }
        for (i, l) in self.scene.lights.iter().enumerate() {
            l.validate(&format!("lights[{i}]"))?;
        }
        if !(self.scene.ambient.is_finite() && self.scene.ambient.min_element() >= 0.0) {
            return Err(ModelError::new("ambient", "must be finite with every channel ≥ 0"));
        }
        self.scene.camera.validate("camera")
    }

    /// The scene as it would be saved for a `width × height` image: the current camera and
    /// edits, the film resized.
    #[must_use]
    pub fn scene_for_size(&self, width: u32, height: u32) -> Scene {
        let mut s = self.scene.clone();
        s.film.width = width;
        s.film.height = height;
        s
    }

    /// Name shown in the title bar.
    #[must_use]
    pub fn title(&self) -> String {
        self.path.as_deref().map_or_else(|| "default scene".to_owned(), |p: &Path| p.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kasumi_core::test_scenes;

    fn state() -> ViewerState {
        ViewerState::new(test_scenes::hg_medium(64, 64), None).unwrap()
    }

    #[test]
    fn light_towards_is_the_negated_travel_direction() {
        let mut s = state();
        let towards = Vec3::new(1.0, 2.0, 0.5);
        s.set_light_towards(0, towards).unwrap();
        let Light::Directional { direction, .. } = s.scene.lights[0] else { panic!("directional") };
        assert!((direction + towards.normalize()).length() < 1e-6);
        assert!((s.light_towards(0).unwrap() - towards.normalize()).length() < 1e-6);
        assert!(s.set_light_towards(0, Vec3::ZERO).is_err());
        assert!(s.set_light_towards(9, Vec3::X).is_err());
        assert!(s.validate_edits().is_ok());
    }

    #[test]
    fn numeric_camera_feeds_the_orbit() {
        let mut s = state();
        let p = Vec3::new(0.0, 1.0, 4.0);
        s.set_camera(p, Vec3::ZERO, Projection::Perspective { fov_y_deg: 30.0 }).unwrap();
        assert!((s.orbit.position() - p).length() < 1e-5);
        assert!(s.set_camera(p, p, Projection::Perspective { fov_y_deg: 30.0 }).is_err());
        s.edit_orbit(|o| o.rotate(0.5, 0.0));
        assert!((s.scene.camera.position.length() - p.length()).abs() < 1e-4);
        s.reset_camera();
        assert_eq!(s.scene.camera, s.initial_camera);
    }

    #[test]
    fn lights_can_be_added_and_removed() {
        let mut s = state();
        let n = s.scene.lights.len();
        s.add_light();
        assert_eq!(s.scene.lights.len(), n + 1);
        assert!(s.validate_edits().is_ok());
        s.remove_light(n);
        s.remove_light(99);
        assert_eq!(s.scene.lights.len(), n);
    }
}
