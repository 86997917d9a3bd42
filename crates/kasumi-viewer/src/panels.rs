//! The control panel: file, camera, lights, material, quality, method and timings.
//!
//! Every widget edits [`ViewerState`] (directly for plain values, through its methods for
//! anything with a convention attached, such as the light direction); the stages notice the
//! change on the next update. Widgets clamp to the model's ranges (albedo in `[0, 1]`,
//! `|g| < 1`, …), so an edit cannot make the scene invalid. What needs more than the state
//! (opening or saving a file, switching the compositor) comes back as an [`Action`] for the
//! app to carry out: the panel knows the app only through [`Panel`].

use std::path::{Path, PathBuf};

use egui::{DragValue, Ui};
use glam::Vec3;
use kasumi_core::MergeSettings;
use kasumi_core::light_pass::{BufferResolution, LightPassMode};
use kasumi_core::lod::LodSettings;
use kasumi_core::pipeline::StageTimes;
use kasumi_core::scene::{AttenuationCurve, Light, MaterialKind, Phase, Projection};
use kasumi_core::splat::Compositing;

use crate::light_gizmo::{self, GizmoFrame};
use crate::reference_job::ReferencePass;
use crate::state::{Method, ViewerState};
use crate::study_chart::Study;

/// Text fields of the file section.
#[derive(Clone, Debug, Default)]
pub(crate) struct Paths {
    open: String,
    save_scene: String,
    save_image: String,
}

impl Paths {
    /// Defaults next to the scene's file (or the working directory for the default scene).
    pub(crate) fn for_state(state: &ViewerState) -> Self {
        let stem = state.path.as_deref().and_then(Path::file_stem).map_or("default".into(), |s| s.to_string_lossy());
        Self {
            open: state.path.as_deref().map(|p| p.display().to_string()).unwrap_or_default(),
            save_scene: format!("{stem}-edited.ron"),
            save_image: format!("{stem}.png"),
        }
    }
}

/// What a click asks of the app, carried out after the panel is drawn.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Action {
    /// Open this scene file.
    Open(PathBuf),
    /// Open the built-in default scene.
    OpenDefault,
    /// Save the edited scene here.
    SaveScene(PathBuf),
    /// Save the image shown here (PNG or EXR by extension).
    SaveImage(PathBuf),
    /// Composite images on the CPU.
    UseCpu,
    /// Composite images on a GPU adapter if one exists.
    TryGpu,
    /// Upload the shown image again (a display toggle changed).
    Redraw,
    /// Show this frame of the scene's sequence.
    ShowFrame(u32),
}

/// The frames of an animated scene and the one shown.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Sequence {
    pub frames: std::ops::RangeInclusive<u32>,
    pub frame: u32,
    /// Advance a frame whenever the current one is refined.
    pub playing: bool,
}

impl Sequence {
    /// The sequence of `file`, at its first frame; `None` for a still.
    pub fn of(file: &kasumi_scenes::SceneFile) -> Option<Self> {
        file.animation.as_ref()?;
        let frames = file.frames();
        Some(Self { frame: *frames.start(), frames, playing: false })
    }

    /// The frame after the shown one, back to the first after the last.
    pub fn next(&self) -> u32 {
        if self.frame >= *self.frames.end() { *self.frames.start() } else { self.frame + 1 }
    }
}

/// The reference comparison as the method section shows it.
pub(crate) struct ReferenceReadout<'a> {
    /// Show `|splat − reference|` instead of the reference.
    pub show_difference: &'a mut bool,
    /// The latest finished pass.
    pub pass: Option<&'a ReferencePass>,
    /// The running job's progress, while it runs.
    pub progress: Option<f32>,
    /// `relL2` of the splat image against the latest full-size pass.
    pub rel_l2: Option<f64>,
    /// An error that stopped the job.
    pub error: Option<&'a str>,
}

/// What the timings section shows.
pub(crate) struct Readout<'a> {
    /// Where the splats are drawn.
    pub draw_path: String,
    /// Where images are composited.
    pub compositor: String,
    /// Images are composited on a GPU.
    pub gpu: bool,
    /// The latest stage times.
    pub times: StageTimes,
    /// Median interval between frames rendered back to back, seconds (0 when idle).
    pub frame_interval: f64,
    /// The quality of the latest frame.
    pub mode: String,
    /// The 3D view's size in physical pixels.
    pub view_size: [u32; 2],
    /// Splats in the latest stream.
    pub splats: usize,
    /// Instances drawn at each view level.
    pub view_levels: &'a [usize],
    /// Instances lit at each light level.
    pub light_levels: &'a [usize],
    /// The scene's study, with the error it gives the current settings.
    pub study: Option<(&'a Study, Option<f64>)>,
}

/// The panel's view of the app: what it edits and what it shows.
pub(crate) struct Panel<'a> {
    pub state: &'a mut ViewerState,
    pub sequence: Option<&'a mut Sequence>,
    pub paths: &'a mut Paths,
    /// The last error of an edit, a load or a save.
    pub message: Option<&'a str>,
    pub reference: Option<ReferenceReadout<'a>>,
    pub readout: Readout<'a>,
}

/// Draws the whole panel and returns what the app should do.
pub(crate) fn show(panel: Panel<'_>, ui: &mut Ui) -> Vec<Action> {
    let Panel { state, sequence, paths, message, mut reference, readout } = panel;
    let mut actions = Vec::new();
    egui::ScrollArea::vertical().show(ui, |ui| {
        ui.heading("kasumi");
        ui.label(state.title());
        if let Some(m) = message {
            ui.colored_label(ui.visuals().warn_fg_color, m);
        }
        egui::CollapsingHeader::new("File").default_open(false).show(ui, |ui| file(paths, ui, &mut actions));
        if let Some(sequence) = sequence {
            egui::CollapsingHeader::new("Sequence")
                .default_open(true)
                .show(ui, |ui| frames(sequence, ui, &mut actions));
        }
        egui::CollapsingHeader::new("Camera").default_open(true).show(ui, |ui| camera(state, ui));
        egui::CollapsingHeader::new("Lights").default_open(true).show(ui, |ui| lights(state, ui));
        egui::CollapsingHeader::new("Material").default_open(false).show(ui, |ui| material(state, ui));
        egui::CollapsingHeader::new("Quality").default_open(false).show(ui, |ui| quality(state, ui));
        egui::CollapsingHeader::new("Method")
            .default_open(true)
            .show(ui, |ui| method(state, reference.as_mut(), ui, &mut actions));
        egui::CollapsingHeader::new("Timings").default_open(true).show(ui, |ui| timings(&readout, ui, &mut actions));
    });
    actions
}

fn vec3_row(ui: &mut Ui, label: &str, v: &mut Vec3, speed: f32) -> bool {
    ui.horizontal(|ui| {
        ui.label(label);
        let mut changed = false;
        for c in [&mut v.x, &mut v.y, &mut v.z] {
            changed |= ui.add(DragValue::new(c).speed(speed).max_decimals(3)).changed();
        }
        changed
    })
    .inner
}

/// An RGB quantity as a colour (max channel 1) times a strength.
fn colour_strength(ui: &mut Ui, label: &str, v: &mut Vec3, max: f32) {
    let strength = v.max_element();
    let mut colour = if strength > 0.0 { (*v / strength).to_array() } else { [1.0; 3] };
    let mut s = strength;
    ui.horizontal(|ui| {
        ui.label(label);
        let c = egui::color_picker::color_edit_button_rgb(ui, &mut colour).changed();
        let d = ui.add(DragValue::new(&mut s).speed(0.05).range(0.0..=max).max_decimals(3)).changed();
        if c || d {
            let colour = Vec3::from(colour);
            let m = colour.max_element();
            *v = if m > 0.0 { colour / m * s } else { Vec3::ZERO };
        }
    });
}

fn frames(sequence: &mut Sequence, ui: &mut Ui, actions: &mut Vec<Action>) {
    ui.horizontal(|ui| {
        let mut frame = sequence.frame;
        if ui.add(egui::Slider::new(&mut frame, sequence.frames.clone()).text("frame")).changed() {
            actions.push(Action::ShowFrame(frame));
        }
        if ui.button(if sequence.playing { "Pause" } else { "Play" }).clicked() {
            sequence.playing = !sequence.playing;
        }
    });
}

fn file(paths: &mut Paths, ui: &mut Ui, actions: &mut Vec<Action>) {
    ui.horizontal(|ui| {
        ui.text_edit_singleline(&mut paths.open);
        if ui.button("Open").clicked() {
            actions.push(Action::Open(PathBuf::from(paths.open.trim())));
        }
    });
    if ui.button("Open the default scene").clicked() {
        actions.push(Action::OpenDefault);
    }
    ui.horizontal(|ui| {
        ui.text_edit_singleline(&mut paths.save_scene);
        if ui.button("Save scene").clicked() {
            actions.push(Action::SaveScene(PathBuf::from(paths.save_scene.trim())));
        }
    });
    ui.horizontal(|ui| {
        ui.text_edit_singleline(&mut paths.save_image);
        if ui.button("Save image").on_hover_text("PNG: tone-mapped over the background; EXR: linear").clicked() {
            actions.push(Action::SaveImage(PathBuf::from(paths.save_image.trim())));
        }
    });
}

fn camera(state: &mut ViewerState, ui: &mut Ui) {
    ui.label("Drag: orbit · right/middle or shift-drag: pan · wheel: zoom · double-click: reset");
    let c = state.scene.camera;
    let (mut position, mut target, mut projection) = (c.position, c.target, c.projection);
    let mut changed = vec3_row(ui, "position", &mut position, 0.1);
    changed |= vec3_row(ui, "target", &mut target, 0.1);
    ui.horizontal(|ui| match &mut projection {
        Projection::Perspective { fov_y_deg } => {
            ui.label("vertical fov °");
            changed |= ui.add(DragValue::new(fov_y_deg).speed(0.2).range(1.0..=170.0)).changed();
        }
        Projection::Orthographic { height } => {
            ui.label("ortho height");
            changed |= ui.add(DragValue::new(height).speed(0.1).range(1e-3..=1e6)).changed();
        }
    });
    if changed && state.set_camera(position, target, projection).is_err() {
        // Target on the eye or looking straight up: keep the previous camera.
        ui.label("(that camera is degenerate)");
    }
    ui.horizontal(|ui| {
        if ui.button("Reset camera").clicked() {
            state.reset_camera();
        }
        ui.checkbox(&mut state.show_overlays, "overlays");
    });
    ui.horizontal(|ui| {
        ui.label("exposure (stops)");
        ui.add(DragValue::new(&mut state.scene.film.exposure).speed(0.05).range(-20.0..=20.0));
        let film = &mut state.scene.film;
        egui::ComboBox::from_id_salt("view transform").selected_text(film.view.name()).show_ui(ui, |ui| {
            for (view, name) in kasumi_core::ViewTransform::ALL {
                ui.selectable_value(&mut film.view, view, name);
            }
        });
    });
}

fn lights(state: &mut ViewerState, ui: &mut Ui) {
    let frame: GizmoFrame = state.gizmo_frame();
    let mut remove = None;
    for i in 0..state.scene.lights.len() {
        ui.push_id(i, |ui| {
            ui.separator();
            ui.horizontal(|ui| {
                ui.strong(format!("light {i}"));
                if ui.small_button("remove").clicked() {
                    remove = Some(i);
                }
            });
            if let Some(mut towards) = state.light_towards(i) {
                ui.label("direction towards the light (drag the dot; ring = behind the cloud)");
                ui.horizontal(|ui| {
                    let mut changed = light_gizmo::towards_light(ui, &mut towards, frame, 110.0);
                    ui.vertical(|ui| {
                        for (name, c) in [("x", &mut towards.x), ("y", &mut towards.y), ("z", &mut towards.z)] {
                            ui.horizontal(|ui| {
                                ui.label(name);
                                changed |= ui.add(DragValue::new(c).speed(0.01).range(-1.0..=1.0)).changed();
                            });
                        }
                        if ui.button("flip").on_hover_text("through the rim to the other hemisphere").clicked() {
                            towards -= 2.0 * towards.dot(frame.back) * frame.back;
                            changed = true;
                        }
                    });
                    if changed {
                        // A zero vector is refused and the light stays where it was.
                        let _ = state.set_light_towards(i, towards);
                    }
                });
            }
            match &mut state.scene.lights[i] {
                Light::Directional { irradiance, .. } => colour_strength(ui, "irradiance", irradiance, 1e4),
                Light::Point { position, intensity } => {
                    vec3_row(ui, "position", position, 0.1);
                    colour_strength(ui, "intensity", intensity, 1e8);
                }
            }
        });
    }
    if let Some(i) = remove {
        state.remove_light(i);
    }
    ui.separator();
    if ui.button("Add a directional light").clicked() {
        state.add_light();
    }
    colour_strength(ui, "ambient", &mut state.scene.ambient, 1e3);
}

fn material(state: &mut ViewerState, ui: &mut Ui) {
    for (i, m) in state.scene.materials.iter_mut().enumerate() {
        ui.push_id(i, |ui| {
            ui.strong(&m.name);
            ui.horizontal(|ui| {
                ui.label("γ (extinction per density)");
                ui.add(DragValue::new(&mut m.gamma).speed(0.05).range(0.0..=1e4));
            });
            if let MaterialKind::Phase { albedo, phase } = &mut m.kind {
                ui.horizontal(|ui| {
                    ui.label("albedo");
                    let mut a = albedo.to_array();
                    if egui::color_picker::color_edit_button_rgb(ui, &mut a).changed() {
                        *albedo = Vec3::from(a).clamp(Vec3::ZERO, Vec3::ONE);
                    }
                });
                phase_ui(ui, phase);
            }
            attenuation_ui(ui, &mut m.attenuation);
            ui.separator();
        });
    }
}

fn phase_ui(ui: &mut Ui, phase: &mut Phase) {
    let g_range = -0.99..=0.99;
    match phase {
        Phase::HenyeyGreenstein { g } => {
            ui.horizontal(|ui| {
                ui.label("phase g");
                ui.add(DragValue::new(g).speed(0.01).range(g_range));
            });
        }
        Phase::RayleighHg { rayleigh_weight, g } => {
            ui.horizontal(|ui| {
                ui.label("phase g");
                ui.add(DragValue::new(g).speed(0.01).range(g_range));
            });
            ui.horizontal(|ui| {
                ui.label("Rayleigh weight");
                ui.add(DragValue::new(rayleigh_weight).speed(0.01).range(0.0..=1.0));
            });
        }
        Phase::Isotropic | Phase::Rayleigh => {
            ui.label(format!("phase: {phase:?}"));
        }
    }
}

/// The attenuation curve as editable `(ρ, c)` points; the first stays at `(0, 0)` and the
/// others are kept increasing in ρ and non-decreasing in c, as the model requires.
fn attenuation_ui(ui: &mut Ui, curve: &mut Option<AttenuationCurve>) {
    let mut on = curve.is_some();
    if ui.checkbox(&mut on, "attenuation curve (shadows only)").changed() {
        *curve = on.then(|| AttenuationCurve { points: vec![(0.0, 0.0), (0.5, 0.25), (1.0, 1.0)] });
    }
    let Some(c) = curve else { return };
    let mut remove = None;
    for k in 1..c.points.len() {
        let (lo_x, lo_y) = c.points[k - 1];
        ui.horizontal(|ui| {
            let (x, y) = &mut c.points[k];
            ui.label("ρ");
            ui.add(DragValue::new(x).speed(0.01).range(lo_x + 1e-3..=1e3));
            ui.label("c");
            ui.add(DragValue::new(y).speed(0.01).range(lo_y..=1e3));
            if ui.small_button("−").clicked() {
                remove = Some(k);
            }
        });
    }
    if let Some(k) = remove
        && c.points.len() > 2
    {
        c.points.remove(k);
    }
    if ui.small_button("add point").clicked()
        && let Some(&(x, y)) = c.points.last()
    {
        c.points.push((x + 0.5, y + 0.5));
    }
}

fn quality(state: &mut ViewerState, ui: &mut Ui) {
    let light = &mut state.settings.light;
    ui.horizontal(|ui| {
        ui.label("shadow buffer");
        let mut auto = matches!(light.resolution, BufferResolution::Auto { .. });
        if ui.radio_value(&mut auto, true, "auto").clicked() {
            light.resolution = BufferResolution::Auto { texels_per_cell: 1.0 };
        }
        if ui.radio_value(&mut auto, false, "fixed").clicked() {
            light.resolution = BufferResolution::Texels(256);
        }
    });
    match &mut light.resolution {
        BufferResolution::Auto { texels_per_cell } => {
            ui.horizontal(|ui| {
                ui.label("texels per cell");
                ui.add(DragValue::new(texels_per_cell).speed(0.05).range(0.125..=8.0));
            });
        }
        BufferResolution::Texels(n) => {
            ui.horizontal(|ui| {
                ui.label("texels per side");
                ui.add(DragValue::new(n).speed(4).range(8..=4096));
            });
        }
    }
    ui.horizontal(|ui| {
        ui.label("light pass");
        ui.radio_value(&mut light.mode, LightPassMode::Slabs, "slabs");
        ui.radio_value(&mut light.mode, LightPassMode::PaperBoxes, "paper (per box)");
    });
    let mut lod_on = state.settings.lod.is_some();
    if ui.checkbox(&mut lod_on, "level of detail").changed() {
        state.settings.lod = lod_on.then(LodSettings::default);
    }
    if let Some(lod) = &mut state.settings.lod {
        ui.horizontal(|ui| {
            ui.label("LOD bias (largest cell, px)").on_hover_text("coarser levels where cells are smaller than this");
            ui.add(DragValue::new(&mut lod.bias).speed(0.05).range(0.125..=64.0));
        });
        ui.horizontal(|ui| {
            ui.label("coarsest level");
            ui.add(DragValue::new(&mut lod.max_level).speed(0.05).range(0..=8));
            ui.label("max τ per cell");
            ui.add(DragValue::new(&mut lod.max_tau).speed(0.01).range(0.01..=16.0));
        });
    }
    let mut merge_on = state.settings.merge.is_some();
    let merge = ui
        .checkbox(&mut merge_on, "merge instances")
        .on_hover_text("each group of many instances of one material drawn as one grid (kasumi render --merge)");
    if merge.changed() {
        state.settings.merge = merge_on.then(|| MergeSettings::with_cells(crate::state::MERGE_CELLS));
    }
    if let Some(m) = &mut state.settings.merge {
        ui.horizontal(|ui| {
            ui.label("merged cells (longest axis)");
            ui.add(DragValue::new(&mut m.cells).speed(1).range(2..=1024));
        });
    }
    let i = &mut state.interaction;
    ui.checkbox(&mut i.enabled, "lower quality while dragging");
    if i.enabled {
        ui.horizontal(|ui| {
            ui.label("internal resolution 1/");
            ui.add(DragValue::new(&mut i.downscale).speed(0.05).range(1..=8));
        });
        ui.horizontal(|ui| {
            ui.label("LOD bias");
            ui.add(DragValue::new(&mut i.lod_bias).speed(0.05).range(0.125..=64.0));
            ui.label("max τ");
            ui.add(DragValue::new(&mut i.lod_max_tau).speed(0.01).range(0.01..=16.0));
        });
    }
    ui.horizontal(|ui| {
        ui.label("blending");
        ui.radio_value(&mut state.settings.compositing, Compositing::Physical, "physical");
        ui.radio_value(&mut state.settings.compositing, Compositing::Paper, "paper look");
    });
}

fn method(
    state: &mut ViewerState,
    reference: Option<&mut ReferenceReadout<'_>>,
    ui: &mut Ui,
    actions: &mut Vec<Action>,
) {
    ui.horizontal(|ui| {
        ui.radio_value(&mut state.method, Method::Splat, "splat");
        ui.radio_value(&mut state.method, Method::Reference, "reference (progressive)");
    });
    let Some(r) = reference else { return };
    if ui.checkbox(r.show_difference, "show |splat − reference|").changed() {
        actions.push(Action::Redraw);
    }
    if let Some(p) = r.pass {
        ui.label(format!(
            "pass {}/{}: {}×{} at {}×{} rays per pixel, {:.1} s",
            p.pass.0,
            p.pass.1,
            p.image.width(),
            p.image.height(),
            p.spp,
            p.spp,
            p.seconds
        ));
    }
    if let Some(progress) = r.progress {
        ui.add(egui::ProgressBar::new(progress).show_percentage());
    }
    if let Some(e) = r.rel_l2 {
        ui.label(format!("relL2 (splat vs reference) = {:.2}%", 100.0 * e));
    }
    if let Some(e) = r.error {
        ui.colored_label(ui.visuals().error_fg_color, e);
    }
}

fn timings(r: &Readout<'_>, ui: &mut Ui, actions: &mut Vec<Action>) {
    ui.label(&r.draw_path);
    ui.horizontal(|ui| {
        ui.label(format!("images: {}", r.compositor));
        if r.gpu && ui.small_button("use CPU").clicked() {
            actions.push(Action::UseCpu);
        } else if !r.gpu && ui.small_button("try GPU").clicked() {
            actions.push(Action::TryGpu);
        }
    });
    let t = r.times;
    egui::Grid::new("timings").show(ui, |ui| {
        for (name, s) in [("light pass", t.light_pass), ("view pass", t.view_pass), ("composite / upload", t.composite)]
        {
            ui.label(name);
            ui.label(format!("{:.1} ms", 1e3 * s));
            ui.end_row();
        }
        ui.label("frame interval (median)");
        ui.label(format!("{:.1} ms", 1e3 * r.frame_interval));
        ui.end_row();
        ui.label("last frame");
        ui.label(&r.mode);
        ui.end_row();
        ui.label("view size");
        ui.label(format!("{}×{}", r.view_size[0], r.view_size[1]));
        ui.end_row();
        ui.label("splats");
        ui.label(r.splats.to_string());
        ui.end_row();
        ui.label("instances per view level");
        ui.label(format!("{:?}", r.view_levels));
        ui.end_row();
        ui.label("instances per light level");
        ui.label(format!("{:?}", r.light_levels));
        ui.end_row();
    });
    ui.label(
        "A light edit re-runs the light pass; a camera edit only the view pass and compositor (light levels come \
         from the shadow buffer, not the camera).",
    );
    if let Some((study, error)) = r.study {
        ui.separator();
        ui.label(format!("speed against accuracy ({})", study.path.display()));
        let seconds = if r.frame_interval > 0.0 { r.frame_interval } else { t.total() };
        study.show(ui, seconds, error);
    }
}
