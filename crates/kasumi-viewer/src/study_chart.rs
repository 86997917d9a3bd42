//! The live speed–accuracy chart: the current frame placed on the scene's study.
//!
//! When `kasumi study` has measured the open scene (`study/<stem>/points.json` or
//! `docs/study/<stem>/points.json` under the working folder or the scene's folder), the
//! Timings panel draws its points (error against time, log–log), its Pareto front, and the
//! current frame: at the median frame time, and at the error the study measured for the
//! current splat settings — a vertical line where the study has no point for them.

use std::path::{Path, PathBuf};

use egui::{Color32, Pos2, Rect, Sense, Stroke, Ui, Vec2};
use kasumi_core::pipeline::SplatSettings;
use kasumi_core::study::{self, StudyPoint};

/// A scene's study, as read from its `points.json`.
#[derive(Clone, Debug)]
pub struct Study {
    /// The file it came from.
    pub path: PathBuf,
    /// Its points.
    pub points: Vec<StudyPoint>,
}

impl Study {
    /// The study of the scene at `scene_path` (`None`: the embedded default, stem `default`),
    /// if one exists and reads; a file that exists but does not read is reported as an error.
    pub fn find(scene_path: Option<&Path>) -> Option<Result<Self, study::StudyError>> {
        let stem = scene_path.and_then(Path::file_stem).map_or_else(|| "default".into(), |s| s.to_string_lossy());
        let here = PathBuf::from(".");
        let beside = scene_path.and_then(Path::parent).map(Path::to_path_buf);
        let roots: Vec<&Path> = std::iter::once(here.as_path()).chain(beside.as_deref()).collect();
        let path = study::find(&stem, &roots)?;
        Some(study::read_json(&path).map(|points| Self { path, points }))
    }

    /// The error the study measured for `settings`, when it has a splat point at exactly them.
    #[must_use]
    pub fn error_for(&self, settings: &SplatSettings) -> Option<f64> {
        self.points.iter().find(|p| p.splat_settings().as_ref() == Some(settings)).map(|p| p.rel_l2)
    }

    /// Draws the chart, 100% wide and 150 points high, with the current frame at
    /// `frame_seconds` (and `error`, when known).
    pub fn show(&self, ui: &mut Ui, frame_seconds: f64, error: Option<f64>) {
        let (rect, _) = ui.allocate_exact_size(Vec2::new(ui.available_width(), 150.0), Sense::hover());
        let painter = ui.painter_at(rect);
        let visuals = ui.visuals();
        painter.rect_filled(rect, 2.0, visuals.extreme_bg_color);
        let pts: Vec<(f64, f64)> = self
            .points
            .iter()
            .filter(|p| p.wall_seconds > 0.0 && p.rel_l2 > 0.0)
            .map(|p| (p.wall_seconds, p.rel_l2))
            .collect();
        let Some(axes) = Axes::new(
            pts.iter().copied().chain(std::iter::once((frame_seconds.max(1e-4), error.unwrap_or(0.0)))),
            rect,
        ) else {
            return;
        };
        let grey = visuals.weak_text_color();
        for &p in &pts {
            painter.circle_filled(axes.at(p), 2.5, grey);
        }
        let mut front: Vec<&StudyPoint> = self.points.iter().filter(|p| p.on_front && p.rel_l2 > 0.0).collect();
        front.sort_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds));
        let line: Vec<Pos2> = front.iter().map(|p| axes.at((p.wall_seconds, p.rel_l2))).collect();
        painter.add(egui::Shape::line(line, Stroke::new(1.0, visuals.text_color())));
        let goal = axes.y(0.03);
        if rect.y_range().contains(goal) {
            painter.hline(rect.x_range(), goal, Stroke::new(1.0, Color32::from_rgb(200, 60, 60)));
        }
        let now = Color32::from_rgb(40, 140, 255);
        match error {
            Some(e) => {
                painter.circle_filled(axes.at((frame_seconds, e)), 5.0, now);
            }
            None => {
                painter.vline(axes.x(frame_seconds), rect.y_range(), Stroke::new(2.0, now));
            }
        }
        let font = egui::FontId::proportional(11.0);
        let label = match error {
            Some(e) => format!("this frame: {:.1} ms, {:.2}% relL2 (study)", 1e3 * frame_seconds, 100.0 * e),
            None => format!("this frame: {:.1} ms (settings not in the study)", 1e3 * frame_seconds),
        };
        painter.text(
            rect.left_top() + Vec2::new(4.0, 2.0),
            egui::Align2::LEFT_TOP,
            label,
            font.clone(),
            visuals.text_color(),
        );
        let axes_text = format!(
            "{} s … {} s, {:.2}% … {:.1}%; red: 3%",
            short(axes.x0),
            short(axes.x1),
            100.0 * axes.y0,
            100.0 * axes.y1
        );
        painter.text(rect.left_bottom() + Vec2::new(4.0, -2.0), egui::Align2::LEFT_BOTTOM, axes_text, font, grey);
    }
}

/// A log–log mapping of data onto a rectangle.
struct Axes {
    rect: Rect,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Axes {
    /// The decades around the positive values of `pts`, `None` without any.
    fn new(pts: impl Iterator<Item = (f64, f64)>, rect: Rect) -> Option<Self> {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
        for (x, y) in pts {
            if x > 0.0 && x.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
            }
            if y > 0.0 && y.is_finite() {
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        (x1 > 0.0 && y1 > 0.0).then(|| Self { rect, x0: x0 / 2.0, x1: x1 * 2.0, y0: y0 / 2.0, y1: y1 * 2.0 })
    }

    fn x(&self, v: f64) -> f32 {
        let t = (v.max(1e-12) / self.x0).ln() / (self.x1 / self.x0).ln();
        self.rect.left() + (t as f32) * self.rect.width()
    }

    fn y(&self, v: f64) -> f32 {
        let t = (v.max(1e-12) / self.y0).ln() / (self.y1 / self.y0).ln();
        self.rect.bottom() - (t as f32) * self.rect.height()
    }

    fn at(&self, (x, y): (f64, f64)) -> Pos2 {
        Pos2::new(self.x(x), self.y(y))
    }
}

fn short(v: f64) -> String {
    if v >= 1.0 { format!("{v:.1}") } else { format!("{v:.3}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(method: &str, settings: &SplatSettings, seconds: f64, err: f64) -> StudyPoint {
        StudyPoint {
            scene: "s".into(),
            method: method.into(),
            label: "l".into(),
            settings: serde_json::to_string(settings).unwrap(),
            param: None,
            wall_seconds: seconds,
            cpu_seconds: None,
            rel_l2: err,
            rel_l2_blocks: err,
            flip: 0.0,
            peak_memory_bytes: None,
            splats: None,
            faulty_pixels: 0,
            on_front: true,
            thumbnail: String::new(),
            error_map: String::new(),
        }
    }

    #[test]
    fn the_study_is_found_beside_the_scene_and_knows_its_settings() {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("fog.ron");
        assert!(Study::find(Some(&scene)).is_none());
        let d = SplatSettings::default();
        let paper = SplatSettings::paper();
        let pts = vec![point("splat", &d, 0.1, 0.02), point("splat", &paper, 0.2, 0.05)];
        std::fs::create_dir_all(dir.path().join("study/fog")).unwrap();
        std::fs::write(dir.path().join("study/fog/points.json"), serde_json::to_string(&pts).unwrap()).unwrap();
        let study = Study::find(Some(&scene)).unwrap().unwrap();
        assert_eq!(study.error_for(&d), Some(0.02));
        assert_eq!(study.error_for(&paper), Some(0.05));
        assert_eq!(study.error_for(&SplatSettings { occlusion: None, ..d }), None);
        std::fs::write(dir.path().join("study/fog/points.json"), "not json").unwrap();
        assert!(Study::find(Some(&scene)).unwrap().unwrap_err().to_string().contains("not a kasumi study"));
    }

    #[test]
    fn axes_map_decades_linearly() {
        let rect = Rect::from_min_size(Pos2::ZERO, Vec2::new(100.0, 100.0));
        let a = Axes::new([(0.5, 0.005), (2.0, 0.02)].into_iter(), rect).unwrap();
        assert!((a.x(1.0) - 50.0).abs() < 1e-3 && (a.y(0.01) - 50.0).abs() < 1e-3);
        assert!(Axes::new(std::iter::empty(), rect).is_none());
    }
}
