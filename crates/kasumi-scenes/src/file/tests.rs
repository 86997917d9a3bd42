//! Scene-file tests: the shipped scenes build, round trips, and every kind of error message.

use std::path::{Path, PathBuf};

use glam::{UVec3, Vec3};
use kasumi_core::io::vol::VolGrid;

use super::*;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

/// A minimal valid file with `volumes` spliced into it.
fn minimal(extra: &str) -> String {
    format!(
        "(version: 1, film: (width: 8, height: 6), \
         camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Perspective(fov_y_deg: 40)), \
         materials: [(name: \"m\", gamma: 1.0, kind: Phase(albedo: (0.5, 0.5, 0.5), phase: Isotropic))], \
         grids: [(name: \"g\", source: Constant(dims: (2, 2, 2), density: 1.0))], {extra})"
    )
}

fn err(text: &str) -> String {
    match parse(text, Path::new("scene.ron")).and_then(|f| f.build(Path::new("scene.ron"))) {
        Ok(_) => panic!("expected an error for {text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_default_scene_builds() {
    let scene = default_scene().unwrap();
    assert!(scene.volumes.len() >= 1000, "{} volumes", scene.volumes.len());
    assert!(scene.grids.len() < 20, "particles share templates");
    assert_eq!(scene.lights.len(), 1);
}

#[test]
fn the_complete_example_builds_and_is_the_one_in_the_docs() {
    let path = assets().join("example.ron");
    let scene = load(&path).unwrap();
    assert_eq!(scene.materials.len(), 6, "five named materials and the cloud's");
    assert_eq!(scene.volumes.len(), 6 + 200);
    // The .vol grid was found relative to the scene file and keeps its x-fastest layout.
    assert_eq!(scene.grids[0].dims(), UVec3::new(12, 10, 8));
    // Directions are normalised on reading.
    let Light::Directional { direction, .. } = scene.lights[0] else { panic!() };
    assert!((direction.length() - 1.0).abs() < 1e-6);
    // Euler degrees: 30° about y.
    let q = scene.volumes[1].transform.rotation;
    assert!((q * Vec3::X - Vec3::new(30f32.to_radians().cos(), 0.0, -30f32.to_radians().sin())).length() < 1e-5);
    // Centre vs corner placement.
    assert!((scene.volumes[0].transform.to_world(Vec3::splat(0.5)) - Vec3::new(-1.3, 0.8, 0.0)).length() < 1e-5);
    assert_eq!(scene.volumes[5].transform.translation, Vec3::new(-3.0, -0.2, -2.0));
    let docs = std::fs::read_to_string(assets().join("../docs/scene-format.md")).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(docs.contains(text.trim()), "docs/scene-format.md must contain assets/example.ron verbatim");
}

#[test]
fn to_ron_reads_back_to_the_same_file() {
    let file = read(&assets().join("example.ron")).unwrap();
    let text = file.to_ron();
    assert_eq!(parse(&text, Path::new("saved.ron")).unwrap(), file, "{text}");
}

#[test]
fn syntax_errors_name_file_line_and_column() {
    let e = err("(\n  version: 1,\n  film: (width: 8 height: 6),\n)");
    assert!(e.starts_with("scene.ron:3:"), "{e}");
    assert!(e.contains("film"), "{e}");
}

#[test]
fn type_errors_name_the_field_and_what_was_expected() {
    let text = minimal("volumes: [(grid: \"g\", material: \"m\", transform: (size: \"big\"))]");
    let e = err(&text);
    assert!(e.starts_with("scene.ron:1:"), "{e}");
    assert!(e.contains("volumes[0].transform.size"), "{e}");
    assert!(e.to_lowercase().contains("expected"), "{e}");
}

#[test]
fn unknown_and_missing_fields_are_reported() {
    let e = err(&minimal("volumes: [(grid: \"g\", material: \"m\", transform: (size: (1, 1, 1), centr: (0, 0, 0)))]"));
    assert!(e.contains("volumes[0].transform") && e.contains("centr"), "{e}");
    let e = err(&minimal("volumes: [(grid: \"g\", transform: (size: (1, 1, 1)))]"));
    assert!(e.contains("volumes[0]") && e.contains("material"), "{e}");
    // Optional fields of the core's types are checked too: a typo is not a silent default.
    let e = err(&minimal("").replace("phase: Isotropic)", "phase: Isotropic), emision: (1, 1, 1)"));
    assert!(e.contains("materials[0].emision") && e.contains("expected one of"), "{e}");
    let e = err(&minimal("").replace("height: 6)", "height: 6, exposur: 1)"));
    assert!(e.contains("film.exposur"), "{e}");
    let e = err("(film: (width: 8, height: 6))");
    assert!(e.contains("version"), "{e}");
}

#[test]
fn names_must_resolve() {
    let e = err(&minimal("volumes: [(grid: \"gg\", material: \"m\", transform: (size: (1, 1, 1)))]"));
    assert_eq!(e, "scene.ron: volumes[0].grid: no grid named \"gg\"; the grids are \"g\"");
    let e = err(&minimal("volumes: [(grid: \"g\", material: \"x\", transform: (size: (1, 1, 1)))]"));
    assert!(e.contains("volumes[0].material: no material named \"x\""), "{e}");
}

#[test]
fn model_errors_are_reported_with_the_file() {
    let text = minimal("lights: [Directional(direction: (0, -1, 0), irradiance: (1, -1, 1))]");
    assert!(err(&text).starts_with("scene.ron: lights[0].irradiance:"), "{}", err(&text));
    let text = minimal("volumes: [(grid: \"g\", material: \"m\", transform: (size: (1, 0, 1)))]");
    assert!(err(&text).contains("volumes[0].transform.size: "), "{}", err(&text));
    let text = minimal(
        "volumes: [(grid: \"g\", material: \"m\", transform: (size: (1, 1, 1), centre: (0, 0, 0), corner: (0, 0, 0)))]",
    );
    assert!(err(&text).contains("volumes[0].transform.corner: give either centre or corner"), "{}", err(&text));
    let text = minimal("generators: [Cloud(particles: 0)]");
    assert!(err(&text).contains("generators[0].Cloud.particles"), "{}", err(&text));
    // The parser spells the variant the same way.
    let text = minimal("generators: [Cloud(particles: \"many\")]");
    assert!(err(&text).contains("generators[0].Cloud.particles"), "{}", err(&text));
    let raw = "grids: [(name: \"r\", source: Raw(dims: (2, 1, 1), density: [1.0]))]";
    let text = minimal("").replace("grids: [(name: \"g\", source: Constant(dims: (2, 2, 2), density: 1.0))], ", raw);
    assert!(err(&text).contains("grids[0].source.density: 1 values for 2×1×1"), "{}", err(&text));
}

#[test]
fn versions_other_than_this_one_are_refused() {
    let e = err(&minimal("").replace("version: 1", "version: 7"));
    assert_eq!(e, "scene.ron: scene file version 7, but this kasumi reads version 1");
}

#[test]
fn vol_files_are_relative_to_the_scene_and_errors_name_both_files() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    let vol = VolGrid { dims: UVec3::new(3, 2, 1), channels: 2, bbox: (Vec3::ZERO, Vec3::ONE), data: vec![0.5; 12] };
    std::fs::write(dir.path().join("data/g.vol"), vol.to_bytes()).unwrap();
    let scene_path = dir.path().join("s.ron");
    let with = |source: &str| {
        minimal("volumes: [(grid: \"v\", material: \"m\", transform: (size: (1, 1, 1)))]").replace(
            "(name: \"g\", source: Constant(dims: (2, 2, 2), density: 1.0))",
            &format!("(name: \"v\", source: {source})"),
        )
    };
    std::fs::write(&scene_path, with("Vol(path: \"data/g.vol\", temperature_channel: 1)")).unwrap();
    let scene = load(&scene_path).unwrap();
    assert_eq!(scene.grids[0].dims(), UVec3::new(3, 2, 1));
    assert!(scene.grids[0].temperature().is_some());

    std::fs::write(&scene_path, with("Vol(path: \"data/missing.vol\")")).unwrap();
    let e = load(&scene_path).unwrap_err().to_string();
    assert!(e.contains("s.ron") && e.contains("grids[0] \"v\"") && e.contains("missing.vol"), "{e}");

    std::fs::write(&scene_path, with("Vol(path: \"data/g.vol\", emission_channel: 0)")).unwrap();
    let e = load(&scene_path).unwrap_err().to_string();
    assert!(e.contains("s.ron") && e.contains("g.vol") && e.contains("the file has 2 channel(s)"), "{e}");

    let e = load(&dir.path().join("nope.ron")).unwrap_err().to_string();
    assert!(e.contains("nope.ron: cannot read the scene file"), "{e}");
}

#[test]
fn a_byte_order_mark_is_skipped() {
    let text = format!("\u{feff}{}", minimal(""));
    assert!(parse(&text, Path::new("scene.ron")).is_ok());
}

#[test]
fn sizes_and_positions_beyond_f32_precision_are_refused_in_the_files_words() {
    let volume =
        |transform: &str| minimal(&format!("volumes: [(grid: \"g\", material: \"m\", transform: {transform})]"));
    let e = err(&volume("(size: (1e30, 1, 1))"));
    assert!(e.contains("volumes[0].transform.size: ") && e.contains("1e6") && e.contains("f32"), "{e}");
    let e = err(&volume("(size: (1e-9, 1, 1))"));
    assert!(e.contains("volumes[0].transform.size: ") && e.contains("[1e-6, 1e6]"), "{e}");
    let e = err(&volume("(size: (1, 1, 1), corner: (2e6, 0, 0))"));
    assert!(e.contains("volumes[0].transform.corner: ") && e.contains("±1e6"), "{e}");
    let e = err(&volume("(size: (1, 1, 1), centre: (0, -3e7, 0))"));
    assert!(e.contains("volumes[0].transform.centre: ") && e.contains("±1e6"), "{e}");
    // In range on its own, but the box reaches beyond.
    let e = err(&volume("(size: (1e6, 1, 1), centre: (9e5, 0, 0))"));
    assert!(e.contains("volumes[0].transform: the box reaches"), "{e}");
    let e = err(&minimal("").replace("position: (0, 0, 5)", "position: (0, 0, 5e9)"));
    assert!(e.contains("camera.position: ") && e.contains("±1e6"), "{e}");
    let e = err(&minimal("").replace("target: (0, 0, 0)", "target: (0, 0, -1e7)"));
    assert!(e.contains("camera.target: "), "{e}");
    // Each value in range, but a cell of 1e-6 in a scene a few units across is not resolved.
    let tiny = minimal("volumes: [(grid: \"g\", material: \"m\", transform: (size: (2e-6, 2e-6, 2e-6)))]");
    let e = err(&tiny.replace("position: (0, 0, 5)", "position: (0, 0, 50)"));
    assert!(e.contains("volumes[0]: its cells") && e.contains("below 1e7"), "{e}");
}

#[test]
fn the_temperature_material_of_the_docs_table_parses() {
    let docs = std::fs::read_to_string(assets().join("../docs/scene-format.md")).unwrap();
    let start = docs.find("| `Temperature(").expect("the Temperature row of the materials table") + 3;
    let kind = &docs[start..start + docs[start..].find('`').unwrap()];
    let text = minimal("").replace("kind: Phase(albedo: (0.5, 0.5, 0.5), phase: Isotropic)", &format!("kind: {kind}"));
    let file = parse(&text, Path::new("scene.ron")).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert!(matches!(file.materials[0].kind, MaterialKind::Temperature { .. }));
}

/// The build's error for `text` within `limit` bytes.
fn over_limit(text: &str, limit: u64) -> String {
    let file = parse(text, Path::new("scene.ron")).unwrap();
    match file.build_within(Path::new("scene.ron"), Some(limit)) {
        Ok(_) => panic!("expected a memory refusal for {text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn scenes_over_the_memory_limit_are_refused_before_their_grids_are_built() {
    // Three 256 MiB boxes in 600 MiB: the third is refused from its dims alone, before the
    // check of its density (which would fail) and before a byte of it is allocated.
    let text = "(version: 1, film: (width: 8, height: 6), \
         camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Perspective(fov_y_deg: 40)), \
         grids: [(name: \"a\", source: Constant(dims: (4, 4, 4), density: 1)), \
                 (name: \"b\", source: Constant(dims: (400, 400, 400), density: 1)), \
                 (name: \"c\", source: Constant(dims: (400, 400, 400), density: -1))])";
    let e = over_limit(text, 300 << 20);
    assert!(e.contains("scene.ron: grids[2] \"c\":"), "{e}");
    assert!(e.contains("at least 488.3 MiB, above the memory limit of 300.0 MiB"), "{e}");
    assert!(e.contains("--memory-limit"), "{e}");
    // Within the limit the same file fails on what is wrong with it.
    let file = parse(text, Path::new("scene.ron")).unwrap();
    let e = file.build_within(Path::new("scene.ron"), Some(1 << 30)).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("density") && e.contains("-1"), "{e}");
}

#[test]
fn grids_read_from_files_and_generators_count_towards_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let vol =
        VolGrid { dims: UVec3::splat(32), channels: 1, bbox: (Vec3::ZERO, Vec3::ONE), data: vec![0.5; 32 * 32 * 32] };
    std::fs::write(dir.path().join("g.vol"), vol.to_bytes()).unwrap();
    let scene = dir.path().join("scene.ron");
    let text = minimal("").replace("Constant(dims: (2, 2, 2), density: 1.0)", "Vol(path: \"g.vol\")");
    let file = parse(&text, &scene).unwrap();
    // 32³ × 4 B = 128 KiB.
    let e = file.build_within(&scene, Some(100 << 10)).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("grids[0] \"g\": the scene's grids and volumes need at least 128.0 KiB"), "{e}");
    assert!(file.build_within(&scene, Some(200 << 10)).is_ok());

    let cloud = minimal("generators: [Cloud(particles: 50, templates: 2, template_resolution: 16)]");
    let e = over_limit(&cloud, 4 << 10);
    assert!(e.contains("scene.ron: generators[0]: the scene's grids and volumes need at least"), "{e}");
}

#[test]
fn generator_sizes_and_positions_beyond_f32_precision_are_refused_by_name() {
    let e = err(&minimal("generators: [Cloud(particles: 10, size: (1e12, 1, 1))]"));
    assert!(e.contains("generators[0].Cloud.size.x: 1000000000000 must be in [1e-6, 1e6] world units"), "{e}");
    let e = err(&minimal("generators: [Explosion(particles: 10, centre: (0, 3e9, 0))]"));
    assert!(e.contains("generators[0].Explosion.centre:") && e.contains("within ±1e6 world units"), "{e}");
    let e = err(&minimal("generators: [Lightning(segments: 10, ground_y: -1e30)]"));
    assert!(e.contains("generators[0].Lightning.ground_y:") && e.contains("≥ −1e6"), "{e}");
}

/// Every shipped still means the same after the round trip through JSON that frames take, and
/// the shipped sequence's frames are its keys.
#[test]
fn every_asset_is_its_own_frame() {
    for entry in std::fs::read_dir(assets()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            let file = read(&path).unwrap();
            if file.animation.is_none() {
                assert_eq!(file.at_frame(1).unwrap(), file, "{}", path.display());
            }
        }
    }
    let sequence = read(&assets().join("explosion-sequence.ron")).unwrap();
    assert_eq!(sequence.frames(), 1..=48);
    let still = read(&assets().join("explosion.ron")).unwrap();
    let time = |f: &SceneFile| match &f.generators[0] {
        Generator::Explosion(p) => p.time,
        _ => panic!("an explosion"),
    };
    assert_eq!((time(&sequence.at_frame(1).unwrap()), time(&sequence.at_frame(48).unwrap())), (0.4, 2.4));
    let middle = sequence.at_frame(24).unwrap();
    assert_eq!(middle.camera.position, Vec3::new(15.0, 6.0, 26.0));
    assert!((time(&middle) - (0.4 + 2.0 * 23.0 / 47.0)).abs() < 1e-6);
    assert_eq!(time(&still), 1.6);
}

fn animated(tracks: &str, frames: &str) -> SceneFile {
    let text = minimal(&format!(
        "volumes: [(grid: \"g\", material: \"m\", transform: (size: (1, 1, 1)))], \
         lights: [Directional(direction: (1, 0, 0), irradiance: (1, 1, 1))], \
         generators: [Explosion(seed: 3, particles: 10)], \
         animation: (frames: {frames}, tracks: {{ {tracks} }})"
    ));
    parse(&text, Path::new("a.ron")).unwrap()
}

#[test]
fn tracks_interpolate_numbers_and_hold_everything_else() {
    let file = animated(
        "\"camera.position\": [(1, (0.0, 0.0, 5.0)), (5, (4.0, 0.0, 1.0))], \
         \"lights[0].irradiance\": [(3, (2.0, 2.0, 2.0))], \
         \"generators[0].time\": [(1, 0.0), (5, 2.0)], \
         \"generators[0].seed\": [(1, 1), (5, 9)], \
         \"camera.projection.fov_y_deg\": [(1, 40.0), (2, 20.0)], \
         \"materials[0].name\": [(1, \"m\"), (4, \"n\")], \
         \"volumes[0].material\": [(1, \"m\"), (4, \"n\")], \
         \"volumes[0].transform.rotation.Euler\": [(1, (0.0, 0.0, 0.0)), (5, (0.0, 80.0, 0.0))]",
        "(1, 5)",
    );
    assert_eq!(file.frames(), 1..=5);
    let at = |f| file.at_frame(f).unwrap();
    assert_eq!(at(1).camera.position, Vec3::new(0.0, 0.0, 5.0));
    assert_eq!(at(2).camera.position, Vec3::new(1.0, 0.0, 4.0));
    assert_eq!(at(5).camera.position, Vec3::new(4.0, 0.0, 1.0));
    let LightEntry::Directional { irradiance, .. } = at(1).lights[0] else { panic!() };
    assert_eq!(irradiance, Vec3::splat(2.0), "one key holds everywhere");
    let Generator::Explosion(p) = &at(4).generators[0] else { panic!() };
    assert_eq!((p.time, p.seed), (1.5, 7), "integers round");
    let kasumi_core::scene::Projection::Perspective { fov_y_deg } = at(3).camera.projection else { panic!() };
    assert_eq!(fov_y_deg, 20.0, "after the last key it holds");
    assert_eq!((at(3).materials[0].name.as_str(), at(4).materials[0].name.as_str()), ("m", "n"), "names step");
    assert!(at(3).animation.is_none());
    assert_eq!(at(2).volumes[0].transform.rotation, Rotation::Euler(Vec3::new(0.0, 20.0, 0.0)));
    // Frames build to different scenes; the file itself builds its first frame.
    let built = file.build(Path::new("a.ron")).unwrap();
    assert_eq!(built.camera.position, Vec3::new(0.0, 0.0, 5.0));
    assert_ne!(at(5).build(Path::new("a.ron")).unwrap().volumes, built.volumes, "the explosion's time moved");
}

#[test]
fn bad_tracks_and_frames_are_refused_by_name() {
    let case = |tracks: &str, frames: &str, frame: u32| match animated(tracks, frames).at_frame(frame) {
        Ok(_) => panic!("expected an error for {tracks} at {frame}"),
        Err(e) => e.to_string(),
    };
    let e = case("\"camera.positon\": [(1, (0.0, 0.0, 1.0))]", "(1, 3)", 1);
    assert!(e.contains("animation.tracks[\"camera.positon\"]") && e.contains("positon"), "{e}");
    let e = case("\"lights[3].direction\": [(1, (0.0, 0.0, 1.0))]", "(1, 3)", 1);
    assert!(e.contains("index 3 is past the end of a list of 1"), "{e}");
    let e = case("\"camera.position\": [(1, 2.0)]", "(1, 3)", 1);
    assert!(e.contains("camera.position") && e.contains("the field's own type"), "{e}");
    let e = case("\"camera.position\": [(3, (0.0, 0.0, 1.0)), (2, (0.0, 0.0, 2.0))]", "(1, 3)", 1);
    assert!(e.contains("out of order"), "{e}");
    let e = case("\"camera.position\": []", "(1, 3)", 1);
    assert!(e.contains("no keys"), "{e}");
    let e = case("", "(1, 3)", 4);
    assert!(e.contains("frame 4 is outside the scene's frames 1..=3"), "{e}");
    let e = case("", "(5, 1)", 5);
    assert!(e.contains("first ≤ last"), "{e}");
    let plain = parse(&minimal(""), Path::new("a.ron")).unwrap();
    let e = plain.at_frame(2).unwrap_err().to_string();
    assert!(e.contains("add `animation: (frames: (1, 2))`"), "{e}");
}

#[test]
fn grid_paths_take_the_frame_number() {
    assert_eq!(animation::with_frame("smoke_{frame:04}.vdb", 7).unwrap(), "smoke_0007.vdb");
    assert_eq!(animation::with_frame("{frame}/{frame:02}.vol", 123).unwrap(), "123/123.vol");
    assert_eq!(animation::with_frame("plain.vol", 3).unwrap(), "plain.vol");
    for bad in ["x{frame", "x{frame:4}", "x{frames}", "x{frame:0}"] {
        let e = animation::with_frame(bad, 1).unwrap_err();
        assert!(e.contains(bad), "{e}");
    }
    let dir = tempfile::tempdir().unwrap();
    for f in 1..=2 {
        let vol =
            VolGrid { dims: UVec3::new(2, 2, 2), channels: 1, bbox: (Vec3::ZERO, Vec3::ONE), data: vec![f as f32; 8] };
        std::fs::write(dir.path().join(format!("d_{f:03}.vol")), vol.to_bytes()).unwrap();
    }
    let text =
        minimal("volumes: [(grid: \"g\", material: \"m\", transform: (size: (1, 1, 1)))], animation: (frames: (1, 2))")
            .replace("source: Constant(dims: (2, 2, 2), density: 1.0)", "source: Vol(path: \"d_{frame:03}.vol\")");
    let scene_path = dir.path().join("seq.ron");
    let file = parse(&text, &scene_path).unwrap();
    let density = |f: u32| file.at_frame(f).unwrap().build(&scene_path).unwrap().grids[0].density()[0];
    assert_eq!((density(1), density(2)), (1.0, 2.0));
    let e = file.at_frame(3).unwrap_err().to_string();
    assert!(e.contains("outside"), "{e}");
}

#[test]
fn skies_count_their_directions_towards_the_light_limit() {
    let sky = "Sky(zenith: (1, 1, 1), horizon: (1, 1, 1), ground: (1, 1, 1), directions: Some(1024))";
    let skies = [sky; 5].join(", ");
    let e = err(&minimal(&format!("lights: [{skies}]")));
    assert!(e.contains("lights[4]") && e.contains("5120") && e.contains("4096"), "{e}");
    let file = parse(&minimal(&format!("lights: [{sky}]")), Path::new("s.ron")).unwrap();
    assert_eq!(file.build(Path::new("s.ron")).unwrap().lights.len(), 1024);
}

#[test]
fn an_image_sky_is_read_relative_to_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("env")).unwrap();
    // 16×8 lat-long: black, with the top row (straight up) at radiance 4.
    let pixels = (0..8)
        .flat_map(|y| (0..16).map(move |_| if y == 0 { glam::Vec4::new(4.0, 4.0, 4.0, 1.0) } else { glam::Vec4::W }));
    let image = kasumi_core::Image::from_pixels(16, 8, pixels.collect()).unwrap();
    kasumi_core::io::image_io::write_exr(&dir.path().join("env/sky.exr"), &image).unwrap();
    let scene_path = dir.path().join("s.ron");
    let text = minimal("lights: [Sky(image: \"env/sky.exr\", strength: 0.5, directions: Some(32))]");
    let scene = parse(&text, &scene_path).unwrap().build(&scene_path).unwrap();
    // The top row covers 2π(1 − cos(π/8)) sr; all of it arrives from above.
    let expected = 0.5 * 4.0 * 2.0 * std::f32::consts::PI * (1.0 - (std::f32::consts::PI / 8.0).cos());
    let mut sum = Vec3::ZERO;
    for light in &scene.lights {
        let Light::Directional { direction, irradiance } = *light else { panic!() };
        assert!(direction.y < 0.0, "only light from above: {direction}");
        sum += irradiance;
    }
    assert!(scene.lights.len() < 32, "black directions are left out");
    assert!((sum.x - expected).abs() < 0.01 * expected, "{sum} vs {expected}");
    let e = err(&minimal("lights: [Sky(image: \"env/none.exr\")]"));
    assert!(e.contains("lights[0].image") && e.contains("none.exr"), "{e}");
}
