//! The eframe application: a side panel of controls (`panels.rs`) and the 3D view.
//!
//! Each frame the view's size in *physical* pixels is measured, the state's edits are checked,
//! and [`SplatStages::update`] brings the splat stream up to date, running only the stages
//! whose inputs changed. While something is dragged (the view, the light gizmo, a number) the
//! frame is rendered at the [`crate::state::Interaction`] quality, and refined on release.
//!
//! On egui's own wgpu device (when it has `FLOAT32_BLENDABLE`) the stream is uploaded into the
//! [`GpuView`] kept in egui-wgpu's `callback_resources` and drawn by a paint callback
//! ([`crate::gpu_view`]): accumulated in fp32 offscreen, tone-mapped into egui's pass, no
//! read-back. Otherwise — and for the reference method's images — an [`Image`] is composited
//! (the CPU compositor, or kasumi-gpu's headless one), tone-mapped on the CPU and shown as a
//! texture. Both tone maps are PNG output's (`kasumi_core::tone_map`: over the background,
//! `2^exposure`, the film's view transform), one texel per physical pixel, so the view region of a
//! screenshot *is* the rendered image.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use eframe::egui_wgpu;
use egui::{Color32, ColorImage, Pos2, Rect, Sense, TextureHandle, TextureOptions, Vec2};
use kasumi_core::Image;
use kasumi_core::io::image_io::{self, ToneMap};
use kasumi_scenes::SceneFile;

use crate::camera_control::{ORBIT_RADIANS_PER_PIXEL, ZOOM_PER_SCROLL_POINT};
use crate::gpu_view::{GpuView, Tone, ViewCallback};
use crate::reference_job::{ReferenceJob, ReferencePass};
use crate::scene_io;
use crate::stages::{Compositor, SplatStages};
use crate::state::{FrameMode, Method, ViewerState};
use crate::study_chart::Study;
use crate::{ViewerError, panels};
use kasumi_core::compositor::CpuCompositor;

/// Frames kept for the frame-time readout.
const FRAME_HISTORY: usize = 30;

/// How long after the last mouse-wheel step zooming counts as interaction.
const SCROLL_SETTLE: std::time::Duration = std::time::Duration::from_millis(300);

/// The reference shown by the method switch and its comparison with the splat image.
pub(crate) struct ReferenceView {
    /// The running job (dropped, and so cancelled, by any edit).
    pub job: ReferenceJob,
    /// The inputs it renders (to detect edits).
    pub scene_key: SceneKey,
    /// Latest finished pass.
    pub pass: Option<ReferencePass>,
    /// `relL2` of the splat image against the latest full-size pass.
    pub rel_l2: Option<f64>,
    /// `|splat − reference|` for the latest full-size pass.
    pub difference: Option<Image>,
    /// Show `|splat − reference|` instead of the reference.
    pub show_difference: bool,
    /// An error that stopped the job.
    pub error: Option<String>,
}

/// What a reference render depends on, compared to restart it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct SceneKey {
    camera: kasumi_core::scene::Camera,
    lights: Vec<kasumi_core::scene::Light>,
    materials: Vec<kasumi_core::scene::Material>,
    ambient: glam::Vec3,
    size: [u32; 2],
}

impl SceneKey {
    fn of(state: &ViewerState, size: [u32; 2]) -> Self {
        let s = &state.scene;
        Self { camera: s.camera, lights: s.lights.clone(), materials: s.materials.clone(), ambient: s.ambient, size }
    }
}

/// A pending screenshot of the view region (tests, `ViewerOptions::screenshot`).
struct Screenshot {
    path: PathBuf,
    /// Frames painted since the image last changed.
    settled: u32,
    requested: bool,
    slot: Arc<Mutex<Option<Arc<ColorImage>>>>,
}

/// The viewer application.
pub struct ViewerApp {
    state: ViewerState,
    file: SceneFile,
    stages: SplatStages,
    /// Where the splats are drawn.
    draw_path: DrawPath,
    /// The view texture of the CPU path (splat image without a GPU view, reference images).
    texture: Option<TextureHandle>,
    /// The GPU view holds the current stream (the splat view can be painted).
    gpu_ready: bool,
    /// The current stream is composited on the CPU and shown as a texture although egui's device
    /// could draw it: the device is a software rasteriser, and the CPU compositor is expected
    /// to be faster for this stream ([`kasumi_gpu::faster_for`]).
    cpu_frame: bool,
    /// The quality the latest stream was rendered at, and its internal size.
    frame_mode: (FrameMode, [u32; 2]),
    /// The texture no longer shows [`Self::shown_image`] (a display toggle changed).
    texture_stale: bool,
    /// The method the texture was last made for.
    shown_method: Method,
    /// The tone map of the uploaded texture: a new exposure or view re-uploads it.
    shown_tone: ToneMap,
    /// The frames of an animated scene, `None` for a still.
    sequence: Option<panels::Sequence>,
    /// Size of the 3D view in physical pixels.
    view_size: [u32; 2],
    /// Last error of an edit, a load or a save, shown in the panel.
    message: Option<String>,
    reference: Option<ReferenceView>,
    /// Recent frame intervals while rendering continuously, seconds (CPU stages, upload and
    /// the GPU's drawing, as paced by the swap chain).
    frame_times: VecDeque<f64>,
    /// Start of the previous frame that changed the image.
    last_frame: Option<Instant>,
    /// Time of the last mouse-wheel zoom.
    last_scroll: Option<Instant>,
    /// What the stages read, as of the previous frame (to tell a drag that edits the scene).
    edit_key: Option<SceneKey>,
    /// Text fields of the file section.
    paths: panels::Paths,
    screenshot: Option<Screenshot>,
    outcome: Arc<Mutex<Outcome>>,
    /// The scene's `kasumi study`, when one is found (the live chart of the Timings panel).
    study: Option<Study>,
}

/// What a window run reports back to [`crate::run_state`]'s caller.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Where the splats were drawn (egui's device, or the image path and why), set when the
    /// window opened.
    pub backend: String,
    /// An error that should make the run fail (a screenshot that could not be saved).
    pub failure: Option<String>,
}

impl ViewerApp {
    /// The app for `state`; `screenshot` saves the first complete view and closes; `outcome`
    /// receives the drawing path and any error that should make the run fail.
    pub fn new(
        cc: &eframe::CreationContext<'_>,
        state: ViewerState,
        file: SceneFile,
        screenshot: Option<PathBuf>,
        outcome: Arc<Mutex<Outcome>>,
    ) -> Self {
        cc.egui_ctx.set_visuals(egui::Visuals::dark());
        let paths = panels::Paths::for_state(&state);
        let (study, study_error) = find_study(&state);
        let draw_path = DrawPath::of(cc.wgpu_render_state.as_ref());
        // Images are composited for the CPU path and for the reference comparison.
        let (compositor, no_gpu) = match &draw_path {
            DrawPath::EguiDevice { .. } => (Compositor::Cpu(CpuCompositor::default()), None),
            DrawPath::Texture { .. } => {
                let (c, why) = Compositor::auto();
                (c, why.map(|e| e.to_string()))
            }
        };
        let message = match (&draw_path, no_gpu) {
            (DrawPath::Texture { why }, Some(no)) => {
                Some(format!("CPU compositor (slow): egui's device {why}, and no other adapter: {no}"))
            }
            (DrawPath::Texture { why }, None) => {
                Some(format!("headless GPU compositor with read-back: egui's device {why}"))
            }
            (DrawPath::EguiDevice { .. }, _) => None,
        }
        .or(study_error);
        if let Ok(mut o) = outcome.lock() {
            o.backend = draw_path.describe();
        }
        Self {
            state,
            sequence: panels::Sequence::of(&file),
            file,
            stages: SplatStages::new(compositor),
            draw_path,
            texture: None,
            gpu_ready: false,
            cpu_frame: false,
            frame_mode: (FrameMode::Refined, [0, 0]),
            texture_stale: false,
            shown_method: Method::Splat,
            shown_tone: ToneMap::default(),
            view_size: [0, 0],
            message,
            reference: None,
            frame_times: VecDeque::with_capacity(FRAME_HISTORY),
            last_frame: None,
            last_scroll: None,
            edit_key: None,
            paths,
            screenshot: screenshot.map(|path| Screenshot {
                path,
                settled: 0,
                requested: false,
                slot: Arc::new(Mutex::new(None)),
            }),
            study,
            outcome,
        }
    }

    /// Replaces the scene (after "open").
    fn replace(&mut self, state: ViewerState, file: SceneFile) {
        self.paths = panels::Paths::for_state(&state);
        let (study, error) = find_study(&state);
        self.study = study;
        if error.is_some() {
            self.message = error;
        }
        self.state = state;
        self.sequence = panels::Sequence::of(&file);
        self.file = file;
        self.stages.reset();
        self.gpu_ready = false;
        self.reference = None;
    }

    /// Builds and shows frame `frame` of the sequence; the pipeline starts afresh (the
    /// volumes changed).
    fn show_frame(&mut self, frame: u32) {
        let Some(sequence) = self.sequence.as_mut() else { return };
        let shown = scene_io::frame(&self.file, self.state.path.as_deref(), frame)
            .and_then(|scene| self.state.show_frame(scene).map_err(ViewerError::Model));
        match shown {
            Ok(()) => {
                sequence.frame = frame;
                self.stages.reset();
                self.reference = None;
            }
            Err(e) => {
                sequence.playing = false;
                self.message = Some(format!("frame {frame}: {e}"));
            }
        }
    }

    /// Draws the control panel and carries out what it asks.
    fn controls(&mut self, ui: &mut egui::Ui) {
        let study = self.study.as_ref().map(|study| {
            let (settings, _) = self.state.frame_settings(self.frame_mode.0, self.view_size);
            (study, study.error_for(&settings))
        });
        let readout = panels::Readout {
            draw_path: self.draw_path.describe(),
            compositor: self.stages.compositor().describe(),
            gpu: self.stages.compositor().gpu_renderer().is_some(),
            times: self.stages.times(),
            frame_interval: median(&self.frame_times),
            mode: self.mode_label(),
            view_size: self.view_size,
            splats: self.stages.splat_count(),
            view_levels: self.stages.instances_per_level(),
            light_levels: self.stages.instances_per_light_level(),
            study,
        };
        let reference = self.reference.as_mut().map(|r| panels::ReferenceReadout {
            show_difference: &mut r.show_difference,
            pass: r.pass.as_ref(),
            progress: r.job.is_running().then(|| r.job.progress()),
            rel_l2: r.rel_l2,
            error: r.error.as_deref(),
        });
        let panel = panels::Panel {
            state: &mut self.state,
            sequence: self.sequence.as_mut(),
            paths: &mut self.paths,
            message: self.message.as_deref(),
            reference,
            readout,
        };
        for action in panels::show(panel, ui) {
            self.apply(action);
        }
    }

    /// Carries out one of the panel's actions; failures go to the panel's message line.
    fn apply(&mut self, action: panels::Action) {
        use panels::Action;
        match action {
            Action::Open(path) => match scene_io::load(Some(&path)).and_then(|l| {
                let file = l.file.clone();
                Ok((ViewerState::new(l.scene, l.path)?, file))
            }) {
                Ok((state, file)) => {
                    self.replace(state, file);
                    self.message = None;
                }
                Err(e) => self.message = Some(e.to_string()),
            },
            Action::OpenDefault => match scene_io::load(None) {
                Ok(l) => match ViewerState::new(l.scene, None) {
                    Ok(state) => self.replace(state, l.file),
                    Err(e) => self.message = Some(e.to_string()),
                },
                Err(e) => self.message = Some(e.to_string()),
            },
            Action::SaveScene(path) => {
                let origin =
                    self.state.path.clone().unwrap_or_else(|| PathBuf::from(kasumi_scenes::file::DEFAULT_SCENE_NAME));
                self.message =
                    Some(match scene_io::save(&path, &self.file, &origin, &self.state.scene, self.view_size) {
                        Ok(lost) if lost.is_empty() => format!("saved {}", path.display()),
                        Ok(lost) => {
                            format!("saved {}; edits of material(s) {} are not kept", path.display(), lost.join(", "))
                        }
                        Err(e) => e.to_string(),
                    });
            }
            Action::SaveImage(path) => {
                let s = &self.state.scene;
                let tone = ToneMap::of(s);
                self.message = Some(match self.shown_image() {
                    Ok(image) => match image_io::write_image(&path, image, tone) {
                        Ok(()) => format!("saved {}", path.display()),
                        Err(e) => e.to_string(),
                    },
                    Err(e) => e,
                });
            }
            Action::UseCpu => {
                self.stages.set_compositor(Compositor::Cpu(CpuCompositor::default()));
                self.texture_stale = true;
            }
            Action::TryGpu => {
                let (c, why) = Compositor::auto();
                self.message = why.map(|w| format!("no GPU adapter: {w}"));
                self.stages.set_compositor(c);
                self.texture_stale = true;
            }
            Action::Redraw => self.texture_stale = true,
            Action::ShowFrame(frame) => self.show_frame(frame),
        }
    }

    /// The image currently shown: the splat image (composited now if the view shows it on the
    /// GPU), or the reference / difference.
    fn shown_image(&mut self) -> Result<&Image, String> {
        match (&self.state.method, &self.reference) {
            (Method::Reference, Some(ReferenceView { show_difference: true, difference: Some(d), .. })) => Ok(d),
            (Method::Reference, Some(ReferenceView { pass: Some(p), .. })) => Ok(&p.image),
            _ => self.stages.composite().map_err(|e| e.to_string()),
        }
    }

    /// The quality of this frame: interactive while something is dragged or the wheel turns
    /// (a refined frame follows [`SCROLL_SETTLE`] after the last wheel step) — once the drag
    /// has changed what the stages read: dragging the exposure keeps the refined frame.
    fn frame_mode(&mut self, ctx: &egui::Context) -> FrameMode {
        let scrolling = self.last_scroll.is_some_and(|t| t.elapsed() < SCROLL_SETTLE);
        if scrolling {
            ctx.request_repaint_after(SCROLL_SETTLE);
        }
        let key = SceneKey::of(&self.state, self.view_size);
        let edited = self.edit_key.as_ref() != Some(&key) || self.frame_mode.0 == FrameMode::Interactive;
        self.edit_key = Some(key);
        let dragging = ctx.dragged_id().is_some() || scrolling;
        if dragging && edited && self.state.method == Method::Splat && self.state.interaction.enabled {
            FrameMode::Interactive
        } else {
            FrameMode::Refined
        }
    }

    /// Runs the stages for the current state; true when the splat stream changed.
    fn update_splats(&mut self, ctx: &egui::Context, frame: &eframe::Frame) -> bool {
        if let Err(e) = self.state.validate_edits() {
            self.message = Some(e.to_string());
            return false;
        }
        let mode = self.frame_mode(ctx);
        let (settings, size) = self.state.frame_settings(mode, self.view_size);
        // Hold the levels of detail through a drag, so that an orbit skips the light pass.
        let hold = mode == FrameMode::Interactive && self.frame_mode.0 == FrameMode::Interactive;
        let ran = match self.stages.update(&self.state.scene, size, &settings, hold) {
            Ok(ran) => ran,
            Err(e) => {
                self.message = Some(e.to_string());
                return false;
            }
        };
        if !ran.view {
            return false;
        }
        self.frame_mode = (mode, size);
        self.cpu_frame =
            matches!(self.draw_path, DrawPath::EguiDevice { software: true, .. }) && self.stages.cpu_is_faster();
        if let (DrawPath::EguiDevice { .. }, false, Some(render_state), Some((view, stream))) =
            (&self.draw_path, self.cpu_frame, frame.wgpu_render_state(), self.stages.stream())
        {
            let t = Instant::now();
            let mut renderer = render_state.renderer.write();
            let uploaded = renderer
                .callback_resources
                .get_mut::<GpuView>()
                .map(|gpu| gpu.upload(&render_state.device, &render_state.queue, view, stream, settings.compositing));
            drop(renderer);
            match uploaded {
                Some(Ok(())) => self.gpu_ready = true,
                Some(Err(e)) => self.message = Some(e.to_string()),
                None => self.message = Some("the GPU view's resources are missing".into()),
            }
            self.stages.set_composite_time(t.elapsed().as_secs_f64());
        }
        true
    }

    /// Starts, restarts or polls the reference job; true when a new pass arrived.
    fn update_reference(&mut self, ctx: &egui::Context) -> bool {
        if self.state.method != Method::Reference {
            self.reference = None;
            return false;
        }
        let key = SceneKey::of(&self.state, self.view_size);
        if self.reference.as_ref().is_none_or(|r| r.scene_key != key) {
            let show_difference = self.reference.as_ref().is_some_and(|r| r.show_difference);
            let ctx = ctx.clone();
            let scene = self.state.scene_for_size(self.view_size[0], self.view_size[1]);
            self.reference = Some(ReferenceView {
                job: ReferenceJob::start(scene, move || ctx.request_repaint()),
                scene_key: key,
                pass: None,
                rel_l2: None,
                difference: None,
                show_difference,
                error: None,
            });
        }
        let splat = match self.stages.composite() {
            Ok(image) => image,
            Err(e) => {
                self.message = Some(e.to_string());
                return false;
            }
        };
        let Some(r) = self.reference.as_mut() else { return false };
        match r.job.take_latest() {
            Some(Ok(pass)) => {
                if pass.downscale == 1 {
                    r.rel_l2 = kasumi_core::metrics::rel_l2(splat, &pass.image).ok();
                    r.difference = Some(difference(splat, &pass.image));
                }
                r.pass = Some(pass);
                true
            }
            Some(Err(e)) => {
                r.error = Some(e);
                false
            }
            None => {
                if r.job.is_running() {
                    ctx.request_repaint_after(std::time::Duration::from_millis(200));
                }
                false
            }
        }
    }

    /// True when the splat view is drawn by the paint callback (not from a texture).
    fn paints_on_gpu(&self) -> bool {
        matches!(self.draw_path, DrawPath::EguiDevice { .. }) && self.state.method == Method::Splat && !self.cpu_frame
    }

    /// Uploads the shown image as the view texture, tone-mapped like PNG output (the CPU path
    /// and the reference method).
    fn upload(&mut self, ctx: &egui::Context) {
        let tone = ToneMap::of(&self.state.scene);
        let image = match self.shown_image() {
            Ok(image) => image,
            Err(e) => {
                self.message = Some(e);
                return;
            }
        };
        let (w, h) = (image.width() as usize, image.height() as usize);
        if w == 0 || h == 0 {
            return;
        }
        let rgb = image.to_display8(tone);
        let colour = ColorImage::from_rgb([w, h], &rgb);
        match &mut self.texture {
            Some(t) => t.set(colour, TextureOptions::NEAREST),
            None => self.texture = Some(ctx.load_texture("kasumi-view", colour, TextureOptions::NEAREST)),
        }
    }

    /// The 3D view: image, mouse controls, overlays.
    fn view(&mut self, ui: &mut egui::Ui) -> Rect {
        let ppp = ui.ctx().pixels_per_point();
        let avail = ui.available_rect_before_wrap();
        // Snap to physical pixels so that one texel covers one pixel.
        let min = Pos2::new((avail.min.x * ppp).ceil() / ppp, (avail.min.y * ppp).ceil() / ppp);
        let px = ((avail.max - min) * ppp).floor().max(Vec2::splat(1.0));
        self.view_size = [px.x as u32, px.y as u32];
        let rect = Rect::from_min_size(min, px / ppp);
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        let d = response.drag_delta();
        let pan = response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (response.dragged_by(egui::PointerButton::Primary) && ui.input(|i| i.modifiers.shift));
        if d != Vec2::ZERO {
            let projection = self.state.scene.camera.projection;
            let height = self.view_size[1] as f32;
            if pan {
                self.state.edit_orbit(|o| o.pan(d.x * ppp, d.y * ppp, height, projection));
            } else if response.dragged_by(egui::PointerButton::Primary) {
                self.state.edit_orbit(|o| o.rotate(-d.x * ORBIT_RADIANS_PER_PIXEL, d.y * ORBIT_RADIANS_PER_PIXEL));
            }
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.last_scroll = Some(Instant::now());
                self.state.edit_orbit(|o| o.zoom((-ZOOM_PER_SCROLL_POINT * scroll).exp()));
            }
        }
        if response.double_clicked() {
            self.state.reset_camera();
        }
        let painter = ui.painter_at(rect);
        if self.paints_on_gpu() {
            if self.gpu_ready {
                let s = &self.state.scene;
                let tone = Tone {
                    background: s.background,
                    exposure: s.film.exposure,
                    view: s.film.view,
                    origin: [(rect.min.x * ppp).round(), (rect.min.y * ppp).round()],
                    view_size: [px.x, px.y],
                };
                painter.add(egui_wgpu::Callback::new_paint_callback(rect, ViewCallback { tone }));
            }
        } else if let Some(t) = &self.texture {
            let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
            painter.image(t.id(), rect, uv, Color32::WHITE);
        }
        if self.state.show_overlays {
            self.overlays(&painter, rect);
        }
        rect
    }

    /// Text in the corner of the view: quality mode, frame and stage times.
    fn overlays(&self, painter: &egui::Painter, rect: Rect) {
        let t = self.stages.times();
        let composite = if self.paints_on_gpu() { "GPU upload" } else { "composite" };
        let text = format!(
            "{}  {}×{}  {} splats  levels {:?}\nlight {:.0} ms  view {:.0} ms  {composite} {:.0} ms\nframe {:.0} ms (median of {})",
            self.mode_label(),
            self.view_size[0],
            self.view_size[1],
            self.stages.splat_count(),
            self.stages.instances_per_level(),
            1e3 * t.light_pass,
            1e3 * t.view_pass,
            1e3 * t.composite,
            1e3 * median(&self.frame_times),
            self.frame_times.len(),
        );
        painter.text(
            rect.left_top() + Vec2::splat(8.0),
            egui::Align2::LEFT_TOP,
            text,
            egui::FontId::monospace(12.0),
            Color32::from_white_alpha(220),
        );
    }

    /// Which quality the shown splat frame was rendered at.
    fn mode_label(&self) -> String {
        let (mode, size) = self.frame_mode;
        match mode {
            FrameMode::Refined => "refined".to_owned(),
            FrameMode::Interactive => format!("interactive ({}×{} internal)", size[0], size[1]),
        }
    }

    /// Drives a pending screenshot: waits until the image has been shown unchanged for two
    /// frames, asks for one, then saves the view region and closes the window.
    fn screenshot(&mut self, ctx: &egui::Context, rect: Rect, changed: bool) {
        let shown = if self.paints_on_gpu() { self.gpu_ready } else { self.texture.is_some() };
        // A screenshot shows a refined frame (a pointer held over the view may not be).
        let refined = self.frame_mode.0 == FrameMode::Refined;
        let Some(shot) = &mut self.screenshot else { return };
        ctx.request_repaint();
        let taken = shot.slot.lock().ok().and_then(|mut s| s.take());
        if let Some(image) = taken {
            let ppp = ctx.pixels_per_point();
            let result = save_region(&image, rect, ppp, &shot.path);
            if let Err(e) = result
                && let Ok(mut o) = self.outcome.lock()
            {
                o.failure = Some(e);
            }
            self.screenshot = None;
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        }
        let reference_busy = self.state.method == Method::Reference
            && self.reference.as_ref().is_some_and(|r| r.job.is_running() || r.pass.is_none());
        if changed || reference_busy || !shown || !refined {
            shot.settled = 0;
        } else if !shot.requested {
            shot.settled += 1;
            if shot.settled >= 2 {
                shot.requested = true;
                let slot = Arc::clone(&shot.slot);
                let waker = ctx.clone();
                ctx.request_screenshot(move |image| {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(image);
                    }
                    waker.request_repaint();
                });
            }
        }
    }
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        if self.shown_method != self.state.method {
            self.shown_method = self.state.method;
            self.texture_stale = true;
        }
        let tone = ToneMap::of(&self.state.scene);
        if self.shown_tone != tone {
            self.shown_tone = tone;
            self.texture_stale = true;
        }
        egui::Panel::right("controls").default_size(330.0).show(ui, |ui| self.controls(ui));
        let mut rect = Rect::NOTHING;
        let mut changed = false;
        egui::CentralPanel::no_frame().show(ui, |ui| {
            rect = self.view(ui);
            let t = Instant::now();
            let splats = self.update_splats(&ctx, frame);
            let reference = self.update_reference(&ctx);
            let stale = std::mem::take(&mut self.texture_stale);
            changed = splats || reference || stale;
            if (splats && !self.paints_on_gpu()) || reference || stale {
                self.upload(&ctx);
            }
            if changed {
                // Intervals between frames rendered back to back (not the idle gaps between edits).
                if let Some(last) = self.last_frame.filter(|l| t.duration_since(*l).as_secs_f64() < 2.0) {
                    if self.frame_times.len() == FRAME_HISTORY {
                        self.frame_times.pop_front();
                    }
                    self.frame_times.push_back(t.duration_since(last).as_secs_f64());
                }
                self.last_frame = Some(t);
                ctx.request_repaint();
            }
        });
        self.screenshot(&ctx, rect, changed);
        // Playing: the next frame once this one is refined and shown.
        if let Some(next) = self.sequence.as_ref().filter(|s| s.playing).map(panels::Sequence::next)
            && !changed
            && self.frame_mode.0 == FrameMode::Refined
        {
            self.show_frame(next);
            ctx.request_repaint();
        }
    }
}

/// Where the 3D view's splats are drawn.
pub(crate) enum DrawPath {
    /// On egui's own device, by the paint callback.
    EguiDevice {
        /// The adapter's name and backend.
        adapter: String,
        /// The adapter is a software rasteriser (lavapipe), on the same cores as the CPU
        /// compositor: each stream goes to the one expected to be faster.
        software: bool,
    },
    /// From an image composited off egui's device, as a texture.
    Texture {
        /// Why egui's device cannot draw them.
        why: String,
    },
}

impl DrawPath {
    /// The GPU view on egui's device when it has `FLOAT32_BLENDABLE` (its [`GpuView`] is put
    /// into `callback_resources`), else the texture path.
    fn of(render_state: Option<&egui_wgpu::RenderState>) -> Self {
        let Some(rs) = render_state else { return Self::Texture { why: "is not wgpu".into() } };
        let info = rs.adapter.get_info();
        let adapter = format!("{} ({:?})", info.name, info.backend);
        if !GpuView::supported(&rs.device) {
            return Self::Texture { why: format!("on {adapter} lacks FLOAT32_BLENDABLE") };
        }
        rs.renderer.write().callback_resources.insert(GpuView::new(&rs.device, rs.target_format));
        Self::EguiDevice { adapter, software: kasumi_gpu::is_software_rasteriser(&info) }
    }

    /// A short description for the panel.
    pub(crate) fn describe(&self) -> String {
        match self {
            Self::EguiDevice { adapter, software: false } => format!("GPU view on egui's device: {adapter}"),
            Self::EguiDevice { adapter, software: true } => {
                format!("GPU view on egui's device: {adapter}, or the CPU compositor where faster")
            }
            Self::Texture { why } => format!("image path (egui's device {why})"),
        }
    }
}

/// `|a − b|` per channel (alpha 1 where they differ at all), for the difference view.
fn difference(a: &Image, b: &Image) -> Image {
    let pixels = a.pixels().iter().zip(b.pixels()).map(|(p, q)| (*p - *q).abs().truncate().extend(1.0)).collect();
    Image::from_pixels(a.width(), a.height(), pixels).unwrap_or_else(|| Image::new(a.width(), a.height()))
}

/// Median of the recent frame times (0 when empty).
fn median(times: &VecDeque<f64>) -> f64 {
    let mut v: Vec<f64> = times.iter().copied().collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Saves the physical-pixel region of `rect` of a screenshot as an RGB PNG.
fn save_region(image: &ColorImage, rect: Rect, ppp: f32, path: &std::path::Path) -> Result<(), String> {
    let x0 = (rect.min.x * ppp).round() as usize;
    let y0 = (rect.min.y * ppp).round() as usize;
    let w = ((rect.width() * ppp).round() as usize).min(image.size[0].saturating_sub(x0));
    let h = ((rect.height() * ppp).round() as usize).min(image.size[1].saturating_sub(y0));
    if w == 0 || h == 0 {
        return Err(format!("the view region {rect:?} is outside the {:?} screenshot", image.size));
    }
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            let c = image.pixels[y * image.size[0] + x];
            rgb.extend_from_slice(&[c.r(), c.g(), c.b()]);
        }
    }
    let buffer = image::RgbImage::from_raw(w as u32, h as u32, rgb).ok_or("screenshot buffer size")?;
    buffer.save(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// The study of `state`'s scene and, when one exists but does not read, why.
fn find_study(state: &ViewerState) -> (Option<Study>, Option<String>) {
    match Study::find(state.path.as_deref()) {
        Some(Ok(s)) => (Some(s), None),
        Some(Err(e)) => (None, Some(format!("study not shown: {e}"))),
        None => (None, None),
    }
}
