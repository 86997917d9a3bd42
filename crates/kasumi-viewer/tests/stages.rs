//! The viewer's incremental stages and its headless benchmark, without a window.

use glam::Vec3;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::test_scenes;
use kasumi_viewer::stages::{Compositor, SplatStages};
use kasumi_viewer::{ViewerState, bench, scene_io};

fn state() -> ViewerState {
    ViewerState::new(test_scenes::overlapping_spheres(96, 72), None).expect("valid")
}

/// The image the stages keep equals a from-scratch render of the same scene.
fn assert_matches_direct(state: &ViewerState, stages: &SplatStages) {
    let scene = state.scene_for_size(96, 72);
    let (direct, _) = render_splat(&scene, &SplatSettings::default()).expect("renders");
    let e = rel_l2(stages.image(), &direct).expect("comparable");
    assert!(e < 1e-6, "incremental image differs from a direct render: relL2 {e}");
}

#[test]
fn camera_edits_skip_the_light_pass_and_light_edits_run_it() {
    let mut s = state();
    let mut stages = SplatStages::new(Compositor::Cpu(CpuCompositor::default()));
    let settings = SplatSettings::default();
    let ran = stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert!(ran.light_pass && ran.view, "first frame runs everything");
    let ran = stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert!(!ran.light_pass && !ran.view, "nothing changed, nothing runs");

    s.edit_orbit(|o| o.rotate(0.4, 0.1));
    let ran = stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert!(!ran.light_pass && ran.view, "a camera move re-runs only the view: {ran:?}");
    assert_matches_direct(&s, &stages);

    let t = s.light_towards(0).unwrap();
    s.set_light_towards(0, t + Vec3::new(0.3, 0.2, 0.0)).unwrap();
    let ran = stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert!(ran.light_pass && ran.view, "a light move re-runs the light pass");
    assert_matches_direct(&s, &stages);

    // Irradiance only scales Li, which the view pass applies.
    if let kasumi_core::scene::Light::Directional { irradiance, .. } = &mut s.scene.lights[0] {
        *irradiance *= 2.0;
    }
    let ran = stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert!(!ran.light_pass && ran.view, "irradiance needs no light pass: {ran:?}");
    assert_matches_direct(&s, &stages);

    s.add_light();
    let ran = stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert!(ran.light_pass, "a new light needs its shadows");
    assert_matches_direct(&s, &stages);
    s.remove_light(1);
    stages.update(&s.scene, [96, 72], &settings).unwrap();
    assert_matches_direct(&s, &stages);
}

#[test]
fn bench_reports_both_scripts() {
    let report = bench::run(state(), [64, 48], Compositor::Cpu(CpuCompositor::default())).expect("bench runs");
    assert_eq!(report.size, [64, 48]);
    assert!(report.splats > 0);
    for t in [report.orbit, report.light_sweep] {
        assert!(t.median > 0.0 && t.min <= t.median && t.median <= t.max, "{t:?}");
    }
    assert_eq!(report.orbit.stages[0], 0.0, "the orbit never runs the light pass");
    assert!(report.light_sweep.stages[0] > 0.0, "the sweep runs the light pass every frame");
    let text = report.to_string();
    assert!(text.contains("orbit") && text.contains("light sweep"), "{text}");
}

#[test]
fn saving_round_trips_the_edits() {
    let loaded = scene_io::load(None).expect("default scene");
    let mut s = ViewerState::new(loaded.scene, None).unwrap();
    s.set_light_towards(0, Vec3::new(0.1, 1.0, 0.2)).unwrap();
    s.edit_orbit(|o| o.rotate(1.0, 0.2));
    s.scene.ambient = Vec3::new(0.1, 0.2, 0.3);
    if let kasumi_core::scene::MaterialKind::Phase { albedo, .. } = &mut s.scene.materials[0].kind {
        *albedo = Vec3::splat(0.8);
    }
    s.scene.materials[0].gamma = 4.0;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("edited.ron");
    let lost = scene_io::save(&path, &loaded.file, &s.scene, [320, 200]).expect("saves");
    assert!(lost.is_empty(), "{lost:?}");
    let back = kasumi_scenes::file::load(&path).expect("reloads");
    assert_eq!(back.camera, s.scene.camera);
    assert_eq!(back.lights, s.scene.lights);
    assert_eq!(back.ambient, s.scene.ambient);
    assert_eq!(back.materials, s.scene.materials);
    assert_eq!((back.film.width, back.film.height), (320, 200));
    assert_eq!(back.volumes.len(), s.scene.volumes.len());
}

#[test]
fn a_bad_scene_path_is_an_error_naming_the_file() {
    let e = scene_io::load(Some(std::path::Path::new("/nonexistent/scene.ron"))).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/scene.ron"), "{e}");
}
