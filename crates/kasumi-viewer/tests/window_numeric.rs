//! After the camera and the light are set by numbers — through the same [`ViewerState`]
//! methods the panel's number fields call — the viewer's view region matches a direct render
//! of the scene file the viewer saves (FLIP mean ≤ 0.05). Run: `xvfb-run -a cargo test
//! --release -p kasumi-viewer --test window_numeric`.

mod common;

use glam::Vec3;
use kasumi_core::pipeline::render_splat;
use kasumi_core::scene::Projection;
use kasumi_viewer::{ViewerOptions, ViewerState, run_state, scene_io};

#[test]
fn numeric_edits_match_a_direct_render_of_the_saved_scene() {
    let test = "window_numeric";
    if !common::display_or_skip(test) {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let shot = dir.path().join("view.png");
    let saved = dir.path().join("edited.ron");
    let loaded = scene_io::load(None).expect("the default scene loads");
    let mut state = ViewerState::new(loaded.scene, None).expect("valid");
    state.show_overlays = false;
    let before = state.scene.camera;
    state
        .set_camera(
            Vec3::new(-22.0, 20.0, 22.0),
            Vec3::new(0.0, 12.5, 0.0),
            Projection::Perspective { fov_y_deg: 42.0 },
        )
        .expect("valid camera");
    // Light from the lower left behind the camera: a clearly different picture.
    state.set_light_towards(0, Vec3::new(-0.7, 0.3, 0.6)).expect("directional light");
    assert_ne!(state.scene.camera, before);
    let opts =
        ViewerOptions { window_size: [760.0, 340.0], screenshot: Some(shot.clone()), ..ViewerOptions::default() };
    let backend = match run_state(state.clone(), loaded.file.clone(), &opts) {
        Ok(backend) => backend,
        Err(e) => {
            common::window_failed_or_skip(test, &e);
            return;
        }
    };
    common::check_backend(test, &backend);
    let view = common::read_png(&shot);
    let origin = loaded.path.clone().unwrap_or_default();
    let lost =
        scene_io::save(&saved, &loaded.file, &origin, &state.scene, [view.width(), view.height()]).expect("saves");
    assert!(lost.is_empty(), "material edits lost: {lost:?}");
    let scene = kasumi_scenes::file::load(&saved).expect("the saved scene loads");
    assert_eq!((scene.film.width, scene.film.height), (view.width(), view.height()));
    let (direct, _) = render_splat(&scene, &state.settings).expect("direct render");
    let direct_tm = common::tone_mapped(&direct, scene.background, scene.film.exposure);
    let flip = common::flip(&view, &direct_tm);
    println!("{test}: {}×{} view, FLIP mean {flip:.2e} against the saved scene", view.width(), view.height());
    assert!(common::coverage(&direct) > 0.05, "the cloud is not in view");
    assert!(flip <= common::FLIP_BOUND, "FLIP mean {flip:.4} > {}", common::FLIP_BOUND);
}
