//! The eframe application: a side panel of controls ([`crate::panels`]) and the 3D view.
//!
//! Each frame the view's size in *physical* pixels is measured, the state's edits are checked,
//! and [`SplatStages::update`] brings the image up to date, running only the stages whose
//! inputs changed. The image is tone-mapped exactly as PNG output is (`kasumi_core::image`:
//! over the background, `2^exposure`, clamped, sRGB) and drawn one texel per physical pixel
//! with nearest filtering, so the view region of a screenshot *is* the rendered image.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use egui::{Color32, ColorImage, Pos2, Rect, Sense, TextureHandle, TextureOptions, Vec2};
use kasumi_core::Image;
use kasumi_scenes::SceneFile;

use crate::camera_control::{ORBIT_RADIANS_PER_PIXEL, ZOOM_PER_SCROLL_POINT};
use crate::panels;
use crate::reference_job::{ReferenceJob, ReferencePass};
use crate::stages::{Compositor, SplatStages};
use crate::state::{Method, ViewerState};

/// Frames kept for the frame-time readout.
const FRAME_HISTORY: usize = 30;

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
    pub(crate) state: ViewerState,
    pub(crate) file: SceneFile,
    pub(crate) stages: SplatStages,
    texture: Option<TextureHandle>,
    /// The texture no longer shows [`Self::shown_image`] (a display toggle changed).
    pub(crate) texture_stale: bool,
    /// The method the texture was last made for.
    shown_method: Method,
    /// Size of the 3D view in physical pixels.
    pub(crate) view_size: [u32; 2],
    /// Last error of an edit, a load or a save, shown in the panel.
    pub(crate) message: Option<String>,
    pub(crate) reference: Option<ReferenceView>,
    /// Recent frame times, seconds (update + tone map + upload).
    pub(crate) frame_times: VecDeque<f64>,
    /// Text fields of the file section.
    pub(crate) paths: panels::Paths,
    screenshot: Option<Screenshot>,
    failure: Arc<Mutex<Option<String>>>,
}

impl ViewerApp {
    /// The app for `state`; `screenshot` saves the first complete view and closes; `failure`
    /// receives an error that should make the run fail (a screenshot that could not be saved).
    pub fn new(
        cc: &eframe::CreationContext<'_>,
        state: ViewerState,
        file: SceneFile,
        screenshot: Option<PathBuf>,
        failure: Arc<Mutex<Option<String>>>,
    ) -> Self {
        cc.egui_ctx.set_visuals(egui::Visuals::dark());
        let paths = panels::Paths::for_state(&state);
        let (compositor, no_gpu) = Compositor::best();
        Self {
            state,
            file,
            stages: SplatStages::new(compositor),
            texture: None,
            texture_stale: false,
            shown_method: Method::Splat,
            view_size: [0, 0],
            message: no_gpu.map(|why| format!("no GPU adapter, compositing on the CPU (slow): {why}")),
            reference: None,
            frame_times: VecDeque::with_capacity(FRAME_HISTORY),
            paths,
            screenshot: screenshot.map(|path| Screenshot {
                path,
                settled: 0,
                requested: false,
                slot: Arc::new(Mutex::new(None)),
            }),
            failure,
        }
    }

    /// Replaces the scene (after "open").
    pub(crate) fn replace(&mut self, state: ViewerState, file: SceneFile) {
        self.paths = panels::Paths::for_state(&state);
        self.state = state;
        self.file = file;
        self.stages.reset();
        self.reference = None;
    }

    /// The image currently shown: the splat image, or the reference / difference.
    pub(crate) fn shown_image(&self) -> &Image {
        match (&self.state.method, &self.reference) {
            (Method::Reference, Some(ReferenceView { show_difference: true, difference: Some(d), .. })) => d,
            (Method::Reference, Some(ReferenceView { pass: Some(p), .. })) => &p.image,
            _ => self.stages.image(),
        }
    }

    /// Runs the stages for the current state; true when the splat image changed.
    fn update_splats(&mut self) -> bool {
        if let Err(e) = self.state.validate_edits() {
            self.message = Some(e.to_string());
            return false;
        }
        match self.stages.update(&self.state.scene, self.view_size, &self.state.settings) {
            Ok(ran) => ran.view,
            Err(e) => {
                self.message = Some(e.to_string());
                false
            }
        }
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
        let splat = self.stages.image();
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

    /// Uploads `image` as the view texture, tone-mapped like PNG output.
    fn upload(&mut self, ctx: &egui::Context) {
        let image = self.shown_image();
        let (w, h) = (image.width() as usize, image.height() as usize);
        if w == 0 || h == 0 {
            return;
        }
        let film = self.state.scene.film;
        let rgb = image.to_srgb8(self.state.scene.background, film.exposure);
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
                self.state.edit_orbit(|o| o.zoom((-ZOOM_PER_SCROLL_POINT * scroll).exp()));
            }
        }
        if response.double_clicked() {
            self.state.reset_camera();
        }
        let painter = ui.painter_at(rect);
        if let Some(t) = &self.texture {
            let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
            painter.image(t.id(), rect, uv, Color32::WHITE);
        }
        if self.state.show_overlays {
            self.overlays(&painter, rect);
        }
        rect
    }

    /// Text in the corner of the view: method, frame and stage times.
    fn overlays(&self, painter: &egui::Painter, rect: Rect) {
        let t = self.stages.times();
        let text = format!(
            "{}×{}  {} splats\nlight {:.0} ms  view {:.0} ms  composite {:.0} ms\nframe {:.0} ms (median of {})",
            self.view_size[0],
            self.view_size[1],
            self.stages.splat_count(),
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

    /// Drives a pending screenshot: waits until the image has been shown unchanged for two
    /// frames, asks for one, then saves the view region and closes the window.
    fn screenshot(&mut self, ctx: &egui::Context, rect: Rect, changed: bool) {
        let Some(shot) = &mut self.screenshot else { return };
        ctx.request_repaint();
        let taken = shot.slot.lock().ok().and_then(|mut s| s.take());
        if let Some(image) = taken {
            let ppp = ctx.pixels_per_point();
            let result = save_region(&image, rect, ppp, &shot.path);
            if let Err(e) = result
                && let Ok(mut f) = self.failure.lock()
            {
                *f = Some(e);
            }
            self.screenshot = None;
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        }
        let reference_busy = self.state.method == Method::Reference
            && self.reference.as_ref().is_some_and(|r| r.job.is_running() || r.pass.is_none());
        if changed || reference_busy || self.texture.is_none() {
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
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        if self.shown_method != self.state.method {
            self.shown_method = self.state.method;
            self.texture_stale = true;
        }
        egui::Panel::right("controls").default_size(330.0).show(ui, |ui| panels::show(self, ui));
        let mut rect = Rect::NOTHING;
        let mut changed = false;
        egui::CentralPanel::no_frame().show(ui, |ui| {
            rect = self.view(ui);
            let t = Instant::now();
            let splats = self.update_splats();
            let reference = self.update_reference(&ctx);
            changed = splats || reference || std::mem::take(&mut self.texture_stale);
            if changed {
                self.upload(&ctx);
                if self.frame_times.len() == FRAME_HISTORY {
                    self.frame_times.pop_front();
                }
                self.frame_times.push_back(t.elapsed().as_secs_f64());
                ctx.request_repaint();
            }
        });
        self.screenshot(&ctx, rect, changed);
    }
}

/// `|a − b|` per channel (alpha 1 where they differ at all), for the difference view.
fn difference(a: &Image, b: &Image) -> Image {
    let pixels = a.pixels().iter().zip(b.pixels()).map(|(p, q)| (*p - *q).abs().truncate().extend(1.0)).collect();
    Image::from_pixels(a.width(), a.height(), pixels).unwrap_or_else(|| Image::new(a.width(), a.height()))
}

/// Median of the recent frame times (0 when empty).
pub(crate) fn median(times: &VecDeque<f64>) -> f64 {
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
