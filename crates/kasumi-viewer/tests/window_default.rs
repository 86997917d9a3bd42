//! The viewer, under a real window (Xvfb in CI), shows the default scene exactly as a direct
//! render of the same camera, size and tone map: the 3D view region of a screenshot, overlays
//! hidden, against `kasumi_core::pipeline::render_splat` (what `kasumi render --method splat
//! --backend cpu` runs). Run: `xvfb-run -a cargo test --release -p kasumi-viewer --test
//! window_default`.
//!
//! One window per test binary: winit allows one event loop per process.

mod common;

use kasumi_core::pipeline::render_splat;
use kasumi_viewer::{ViewerOptions, ViewerState, run_state, scene_io};

#[test]
fn view_region_matches_a_direct_render_of_the_default_scene() {
    let test = "window_default";
    if !common::display_or_skip(test) {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let shot = dir.path().join("view.png");
    let loaded = scene_io::load(None).expect("the default scene loads");
    let mut state = ViewerState::new(loaded.scene, None).expect("valid");
    state.show_overlays = false;
    let opts =
        ViewerOptions { window_size: [780.0, 320.0], screenshot: Some(shot.clone()), ..ViewerOptions::default() };
    let backend = match run_state(state.clone(), loaded.file, &opts) {
        Ok(backend) => backend,
        Err(e) => {
            common::window_failed_or_skip(test, &e);
            return;
        }
    };
    common::check_backend(test, &backend);
    let view = common::read_png(&shot);
    let scene = state.scene_for_size(view.width(), view.height());
    let (direct, _) = render_splat(&scene, &state.settings).expect("direct render");
    let direct_tm = common::tone_mapped(&direct, scene.background, scene.film.exposure);
    let flip = common::flip(&view, &direct_tm);
    let coverage = common::coverage(&direct);
    println!(
        "{test}: {}×{} view, cloud covers {:.0}%, FLIP mean {flip:.2e}",
        view.width(),
        view.height(),
        100.0 * coverage
    );
    assert!(coverage > 0.05, "the cloud covers only {:.1}% of the view", 100.0 * coverage);
    assert!(flip <= common::FLIP_BOUND, "FLIP mean {flip:.4} > {}", common::FLIP_BOUND);
}
