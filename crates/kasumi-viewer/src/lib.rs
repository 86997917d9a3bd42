//! # kasumi-viewer
//!
//! The eframe/egui viewer: open a scene (the embedded default cloud when none is given), turn
//! the camera around it with the mouse and move the lights, with the splat pipeline's stages
//! re-run only as far as an edit requires — a light edit re-runs the light pass, a camera edit
//! only the view pass and the compositor ([`stages`]). The splats are drawn on egui's own wgpu
//! device by a paint callback ([`gpu_view`]); without `FLOAT32_BLENDABLE` there, a composited
//! image is shown as an egui texture. See `docs/viewer.md` for the controls.
//!
//! `kasumi view --bench` ([`mod@bench`]) drives the same state, stages and GPU view on a headless
//! device through a scripted orbit and a light sweep and prints the median frame times.
//!
//! ## Usage
//!
//! The viewer's state and stages run without a window: here the scripted orbit and light
//! sweep of `kasumi view --bench` on a small built-in scene, composited on the CPU.
//!
//! ```
//! use kasumi_viewer::bench::{self, BenchCompositor};
//! use kasumi_viewer::state::FrameMode;
//! use kasumi_viewer::ViewerState;
//!
//! let state = ViewerState::new(kasumi_core::test_scenes::hg_medium(48, 48), None)?;
//! let report = bench::run(state, [48, 48], &BenchCompositor::Cpu, FrameMode::Refined)?;
//! // Moving the camera never re-runs the light pass; moving the light always does.
//! assert_eq!(report.orbit.light_passes, 0);
//! assert_eq!(report.light_sweep.light_passes, bench::FRAMES);
//! println!("{report}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod app;
pub mod bench;
pub mod camera_control;
pub mod gpu_view;
pub mod light_gizmo;
mod panels;
pub mod reference_job;
pub mod scene_io;
pub mod stages;
pub mod state;
pub mod study_chart;

use std::path::PathBuf;

use kasumi_core::ModelError;
use kasumi_scenes::file::SceneFileError;
use thiserror::Error;

pub use app::ViewerApp;
pub use state::ViewerState;

/// What `kasumi view` and plain `cargo run` ask of the viewer.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewerOptions {
    /// Scene file to open; `None` opens the embedded default scene.
    pub scene: Option<PathBuf>,
    /// Print median frame times for a scripted orbit and light sweep instead of opening a
    /// window (headless: it needs no display).
    pub bench: bool,
    /// Size of the 3D view used by `bench`, in pixels.
    pub bench_size: [u32; 2],
    /// Inner size of the window, in points.
    pub window_size: [f32; 2],
    /// Save the 3D view region of the first complete frame to this PNG and close (used by
    /// the tests; the region is exactly the rendered image, one pixel per texel).
    pub screenshot: Option<PathBuf>,
}

impl Default for ViewerOptions {
    fn default() -> Self {
        Self { scene: None, bench: false, bench_size: [800, 600], window_size: [1180.0, 680.0], screenshot: None }
    }
}

/// Why the viewer could not run.
#[derive(Debug, Error)]
pub enum ViewerError {
    /// No display to open a window on.
    #[error(
        "no display found ({0}); the viewer needs a window. Render to a file instead with \
         `kasumi render SCENE -o out.png` (or run the viewer under `xvfb-run -a kasumi view`)"
    )]
    NoDisplay(String),
    /// The window or its graphics context could not be created.
    #[error(
        "cannot open the viewer window: {0}. Without a working display or GPU adapter, render to \
         a file with `kasumi render SCENE -o out.png`"
    )]
    Window(String),
    /// The scene file could not be read or built.
    #[error(transparent)]
    Scene(SceneFileError),
    /// The scene is invalid.
    #[error("invalid scene: {0}")]
    Model(#[from] ModelError),
    /// A pipeline stage failed.
    #[error(transparent)]
    Stage(#[from] stages::StageError),
    /// A file could not be written.
    #[error("cannot save: {0}")]
    Save(String),
}

/// Opens the viewer (or runs the benchmark when `opts.bench`), returning when the window is
/// closed.
pub fn run(opts: ViewerOptions) -> Result<(), ViewerError> {
    if !opts.bench {
        check_display()?;
    }
    let loaded = scene_io::load(opts.scene.as_deref())?;
    if opts.bench {
        let state = ViewerState::new(loaded.scene, loaded.path)?;
        for report in bench::run_best(state, opts.bench_size)? {
            println!("{report}");
        }
        return Ok(());
    }
    let file = loaded.file.clone();
    let state = ViewerState::new(loaded.scene, loaded.path)?;
    run_state(state, file, &opts).map(drop)
}

/// Opens the viewer on an already-built state (`file` is what "save" writes the edits back
/// into). This is what the tests drive after editing the state through the same methods the
/// panels call. Returns where the splats were drawn (egui's device, or the image path and why).
pub fn run_state(
    state: ViewerState,
    file: kasumi_scenes::SceneFile,
    opts: &ViewerOptions,
) -> Result<String, ViewerError> {
    check_display()?;
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default().with_inner_size(opts.window_size).with_title("kasumi"),
        renderer: eframe::Renderer::Wgpu,
        wgpu_options: gpu_view::wgpu_options(),
        // Tests run the viewer off the main thread (winit refuses that unless asked).
        event_loop_builder: Some(Box::new(|builder| {
            use winit::platform::wayland::EventLoopBuilderExtWayland;
            use winit::platform::x11::EventLoopBuilderExtX11;
            EventLoopBuilderExtX11::with_any_thread(builder, true);
            EventLoopBuilderExtWayland::with_any_thread(builder, true);
        })),
        ..eframe::NativeOptions::default()
    };
    let screenshot = opts.screenshot.clone();
    let outcome = std::sync::Arc::new(std::sync::Mutex::new(app::Outcome::default()));
    let app_outcome = std::sync::Arc::clone(&outcome);
    eframe::run_native(
        "kasumi",
        native,
        Box::new(move |cc| Ok(Box::new(ViewerApp::new(cc, state, file, screenshot, app_outcome)))),
    )
    .map_err(|e| ViewerError::Window(e.to_string()))?;
    let outcome = outcome.lock().map(|o| o.clone()).unwrap_or_default();
    match outcome.failure {
        Some(message) => Err(ViewerError::Save(message)),
        None => Ok(outcome.backend),
    }
}

/// Fails early, with a message that points to `kasumi render`, when there is no display.
fn check_display() -> Result<(), ViewerError> {
    if cfg!(target_os = "linux") {
        let has = |k: &str| std::env::var_os(k).is_some_and(|v| !v.is_empty());
        if !has("DISPLAY") && !has("WAYLAND_DISPLAY") {
            return Err(ViewerError::NoDisplay("neither DISPLAY nor WAYLAND_DISPLAY is set".into()));
        }
    }
    Ok(())
}
