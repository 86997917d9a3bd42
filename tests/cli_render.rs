//! `kasumi render` end to end: a `.vol`-based scene through the reference and the splat
//! method, to EXR and PNG with `--stats`, and atomic output when a render fails.

mod common;

use std::path::Path;

use common::{kasumi, write_box_scene};
use kasumi::core::io::image_io::read_image;

#[test]
fn reference_renders_a_vol_scene_to_exr_and_png_with_stats() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let exr = dir.path().join("ref.exr");
    let stats = dir.path().join("stats.json");
    let out = kasumi(&["render", s(&scene), "-o", s(&exr), "--method", "reference", "--stats", s(&stats)]);
    assert!(out.status.success(), "{}", out.stderr);

    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    for key in ["total_seconds", "stage_seconds", "width", "height", "method", "backend", "adapter", "volumes"] {
        assert!(json.get(key).is_some(), "--stats lacks {key}: {json}");
    }
    assert_eq!((json["width"].as_u64(), json["height"].as_u64()), (Some(24), Some(16)));
    assert_eq!(json["method"], "reference");
    assert_eq!(json["backend"], "cpu");
    assert_eq!(json["volumes"], 1);
    assert_eq!(json["voxels"], 64);
    assert!(json["stage_seconds"]["reference"].as_f64().unwrap() > 0.0, "{json}");
    assert!(json["total_seconds"].as_f64().unwrap() >= json["stage_seconds"]["reference"].as_f64().unwrap());
    assert!(json["peak_memory_bytes"].as_u64().unwrap() > 1 << 20, "{json}");

    // The box is 2 units deep along the orthographic view, density 1, γ = 0.5: T = e⁻¹ through
    // its middle (the zero-padded fade adds exactly what the half cells inside lose), so the
    // EXR's alpha there is 1 − e⁻¹; outside the box nothing is in front: alpha 0, no radiance.
    let img = read_image(&exr).unwrap();
    assert_eq!((img.width(), img.height()), (24, 16));
    let centre = img.get(12, 8);
    let expected = 1.0 - (-1.0f32).exp();
    assert!((centre.w - expected).abs() < 0.01 * expected, "alpha {} vs 1 − T = {expected}", centre.w);
    assert!(centre.x > 0.0, "the lit box has radiance: {centre}");
    assert_eq!(img.get(0, 0), glam::Vec4::ZERO, "no background in the EXR");

    // The PNG is the same image over the background, tone-mapped.
    let png = dir.path().join("ref.png");
    let out = kasumi(&["render", s(&scene), "-o", s(&png), "--method", "reference"]);
    assert!(out.status.success(), "{}", out.stderr);
    let shown = read_image(&png).unwrap();
    let bg = glam::Vec3::new(0.1, 0.2, 0.3);
    assert!((shown.get(0, 0).truncate() - bg).abs().max_element() < 0.005, "background in the PNG");
    let over = centre.truncate() + (1.0 - centre.w) * bg;
    assert!((shown.get(12, 8).truncate() - over.min(glam::Vec3::ONE)).abs().max_element() < 0.01);

    // `--view agx --exposure 2` is the core's AgX of the EXR's radiance over the background,
    // four times as bright: every byte of the PNG.
    let agx = dir.path().join("agx.png");
    let out =
        kasumi(&["render", s(&scene), "-o", s(&agx), "--method", "reference", "--view", "agx", "--exposure", "2"]);
    assert!(out.status.success(), "{}", out.stderr);
    let tone = kasumi::core::ToneMap { background: bg, exposure: 2.0, view: kasumi::core::ViewTransform::Agx };
    let bytes = image::open(&agx).unwrap().to_rgb8().into_raw();
    assert_eq!(bytes, img.to_display8(tone), "AgX PNG");
    let standard = image::open(&png).unwrap().to_rgb8().into_raw();
    assert_ne!(bytes, standard, "the view transform changes the PNG");
    let out = kasumi(&["render", s(&scene), "-o", s(&agx), "--view", "filmic"]);
    assert!(!out.status.success() && out.stderr.contains("use one of standard, agx"), "{}", out.stderr);
}

#[test]
fn splat_agrees_with_the_reference_through_compare() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let (reference, splat) = (dir.path().join("r.exr"), dir.path().join("s.exr"));
    let out = kasumi(&["render", s(&scene), "-o", s(&reference), "--method", "reference"]);
    assert!(out.status.success(), "{}", out.stderr);
    let out = kasumi(&["render", s(&scene), "-o", s(&splat), "--method", "splat", "--size", "24x16"]);
    assert!(out.status.success(), "{}", out.stderr);

    let out = kasumi(&["compare", s(&splat), s(&reference), "--json", "--blocks", "2"]);
    assert!(out.status.success(), "{}", out.stderr);
    let json: serde_json::Value = serde_json::from_str(&out.stdout).unwrap();
    let rel = json["rel_l2"].as_f64().unwrap();
    // 4³ cells at 24×16 pixels are far from converged (7% measured); the bound catches a
    // broken pipeline or a broken compare, not the method's accuracy.
    assert!(rel < 0.15, "splat vs reference relL2 {rel} on a homogeneous 4³ box");
    assert!(json["psnr_db"].as_f64().unwrap() > 15.0, "{json}");
    let flip = json["flip_mean"].as_f64().unwrap();
    assert!((0.0..0.2).contains(&flip), "{json}");
    assert_eq!(json["flip_pixels_per_degree"], 67.0);
    assert!(json["rel_l2_blocks"][1].as_f64().unwrap() <= rel + 1e-9);

    let out = kasumi(&["compare", s(&splat), s(&reference)]);
    assert!(out.stdout.contains("relL2") && out.stdout.contains("PSNR") && out.stdout.contains("FLIP mean"));
}

#[test]
fn a_failed_render_leaves_no_file_and_keeps_an_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "").to_owned();
    let bad = dir.path().join("bad.ron");
    let text = std::fs::read_to_string(&scene).unwrap().replace("albedo: (0.8, 0.8, 0.8)", "albedo: (1.5, 0.8, 0.8)");
    std::fs::write(&bad, text).unwrap();

    let fresh = dir.path().join("fresh.png");
    let out = kasumi(&["render", s(&bad), "-o", s(&fresh)]);
    assert!(!out.status.success());
    assert!(out.stderr.contains("bad.ron") && out.stderr.contains("materials[0].albedo"), "{}", out.stderr);
    assert!(!fresh.exists());

    let old = dir.path().join("old.exr");
    std::fs::write(&old, b"previous").unwrap();
    let out = kasumi(&["render", s(&bad), "-o", s(&old), "--method", "reference"]);
    assert!(!out.status.success());
    assert_eq!(std::fs::read(&old).unwrap(), b"previous");
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(names.iter().all(|n| !n.to_string_lossy().ends_with(".tmp")), "{names:?}");
}

#[test]
fn contradictory_options_fail_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let o = dir.path().join("o.png");
    let cases: [(&[&str], &str); 4] = [
        (&["--method", "reference", "--paper-mode"], "--paper-mode"),
        (&["--method", "reference", "--backend", "gpu"], "CPU only"),
        (&["--spp", "8"], "--method reference"),
        (&["--size", "10"], "is not WxH"),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["render", s(&scene), "-o", s(&o)];
        args.extend_from_slice(extra);
        let out = kasumi(&args);
        assert!(!out.status.success() && out.stderr.contains(expected), "{extra:?}: {}", out.stderr);
    }
    let out = kasumi(&["render", s(&scene), "-o", s(&dir.path().join("o.jpg"))]);
    assert!(out.stderr.contains("use a .png or .exr"), "{}", out.stderr);
    let out = kasumi(&["render", s(&scene), "-o", s(&dir.path().join("no/such/o.png"))]);
    assert!(out.stderr.contains("does not exist"), "{}", out.stderr);
    assert!(!o.exists());
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `--backend gpu` on lavapipe (or any adapter with FLOAT32_BLENDABLE) gives the CPU
/// compositor's image. Needs `mesa-vulkan-drivers`: fails without an adapter when `CI=true`,
/// skips with a message otherwise.
#[test]
fn the_gpu_backend_matches_the_cpu_compositor() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let (cpu, gpu, stats) = (dir.path().join("cpu.exr"), dir.path().join("gpu.exr"), dir.path().join("gpu.json"));
    let out = kasumi(&["render", s(&scene), "-o", s(&gpu), "--backend", "gpu", "--stats", s(&stats)]);
    if !out.status.success() && out.stderr.contains("no GPU adapter") {
        let why = format!("no GPU adapter (apt-get install -y mesa-vulkan-drivers): {}", out.stderr);
        kasumi_testkit::skip_or_fail("the_gpu_backend_matches_the_cpu_compositor", why);
        return;
    }
    assert!(out.status.success(), "{}", out.stderr);
    let out = kasumi(&["render", s(&scene), "-o", s(&cpu), "--backend", "cpu"]);
    assert!(out.status.success(), "{}", out.stderr);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(json["backend"], "gpu");
    assert!(!json["adapter"].as_str().unwrap().starts_with("cpu"), "{json}");
    let (a, r) = (read_image(&gpu).unwrap(), read_image(&cpu).unwrap());
    let rel = kasumi::core::metrics::rel_l2(&a, &r).unwrap();
    assert!(rel < 0.01, "GPU vs CPU compositor relL2 {rel}");

    // Layers composited on the GPU add up to the GPU's image as on the CPU.
    let layered = dir.path().join("layers.exr");
    let out = kasumi(&["render", s(&scene), "-o", s(&layered), "--backend", "gpu", "--layers", "lights,ambient"]);
    assert!(out.status.success(), "{}", out.stderr);
    let image = read_image(&layered).unwrap();
    let (layers, _) = kasumi::core::io::image_io::read_exr_layers(&layered).unwrap();
    let channel = |layer: &str, c: &str| {
        let l = layers.iter().find(|l| l.name == layer).unwrap_or_else(|| panic!("no layer {layer}"));
        l.channels.iter().find(|(n, _)| *n == c).unwrap().1.clone()
    };
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        let (light, ambient) = (channel("light0", name), channel("ambient", name));
        for (p, px) in image.pixels().iter().enumerate() {
            let sum = light[p] + ambient[p];
            assert!((sum - px[c]).abs() <= 1e-5, "{name} at {p}: layers {sum} vs image {}", px[c]);
        }
    }
}

#[test]
fn splat_renders_predict_their_error_and_warn_above_the_goal() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let (exr, stats) = (dir.path().join("s.exr"), dir.path().join("s.json"));
    let render = || kasumi(&["render", s(&scene), "-o", s(&exr), "--backend", "cpu", "--stats", s(&stats)]);
    // Four cells across a box of optical depth 1: a quarter of an optical depth per cell, where
    // the splat method is several % off (the test above measures 7%).
    let out = render();
    assert!(out.status.success(), "{}", out.stderr);
    assert!(
        out.stderr.contains("warning: ") && out.stderr.contains("box.ron: the splat method may be up to"),
        "{}",
        out.stderr
    );
    assert!(out.stderr.contains("optical depth per cell at density edges 0.250"), "{}", out.stderr);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    let predicted = json["predicted_rel_l2"].as_f64().unwrap();
    assert!(predicted > 0.03, "{json}");
    assert_eq!(json["predicted_terms"][0]["what"], "optical depth per cell at density edges", "{json}");

    // Fifty times thinner: within the goal, no warning, and the prediction is still recorded.
    let text = std::fs::read_to_string(&scene).unwrap().replace("gamma: 0.5", "gamma: 0.01");
    std::fs::write(&scene, text).unwrap();
    let out = render();
    assert!(out.status.success(), "{}", out.stderr);
    assert!(!out.stderr.contains("may be up to"), "{}", out.stderr);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert!(json["predicted_rel_l2"].as_f64().unwrap() < 0.03, "{json}");
}

/// `--frames 1..3` renders three frames to `{frame:04}` files; a keyed irradiance of 1, 2, 3
/// scales the single-scattered radiance (no ambient) by exactly that, and a keyed camera
/// moves the box across the film.
#[test]
fn a_sequence_renders_each_frame_as_its_keys_say() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(
        dir.path(),
        r#"animation: (frames: (1, 3), tracks: {
            "lights[0].irradiance": [(1, (1.0, 1.0, 1.0)), (3, (3.0, 3.0, 3.0))],
            "camera.position": [(1, (0.0, 0.0, 5.0)), (2, (0.0, 0.0, 5.0)), (3, (1.0, 0.0, 5.0))],
            "camera.target": [(1, (0.0, 0.0, 0.0)), (2, (0.0, 0.0, 0.0)), (3, (1.0, 0.0, 0.0))],
        }),"#,
    );
    let out = dir.path().join("out/f_{frame:04}.exr");
    std::fs::create_dir(dir.path().join("out")).unwrap();
    let stats = dir.path().join("out/s_{frame}.json");
    let o = kasumi(&["render", s(&scene), "-o", s(&out), "--frames", "1..3", "--backend", "cpu", "--stats", s(&stats)]);
    assert!(o.status.success(), "{}", o.stderr);
    let frame = |f: u32| read_image(&dir.path().join(format!("out/f_{f:04}.exr"))).unwrap();
    let (a, b, c) = (frame(1), frame(2), frame(3));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/s_2.json")).unwrap()).unwrap();
    assert_eq!(json["frame"], 2);
    // Frames 1 and 2 share the camera: radiance doubles, opacity stays.
    let centre = (a.get(12, 8), b.get(12, 8));
    assert!(centre.0.x > 0.0 && (centre.1.x / centre.0.x - 2.0).abs() < 1e-4, "{centre:?}");
    assert!((centre.1.w - centre.0.w).abs() < 1e-6);
    // Frame 3 looks one unit to the right: the box moves 4 pixels left (the orthographic film
    // is 4 units over 16 pixels).
    let left = |img: &kasumi::core::Image| (0..24).find(|&x| img.get(x, 8).w > 0.01).unwrap();
    assert_eq!(left(&a) - left(&c), 4);

    // One output for several frames is refused before anything renders.
    let one = dir.path().join("one.exr");
    let o = kasumi(&["render", s(&scene), "-o", s(&one), "--frames", "1..2"]);
    assert!(!o.status.success() && o.stderr.contains("put {frame:04} in its name"), "{}", o.stderr);
    let o = kasumi(&["render", s(&scene), "-o", s(&out), "--frames", "3..4"]);
    assert!(!o.status.success() && o.stderr.contains("frame 4 is outside the scene's frames 1..=3"), "{}", o.stderr);
    assert!(!one.exists() && !dir.path().join("out/f_0004.exr").exists());
    std::fs::remove_file(dir.path().join("out/f_0003.exr")).unwrap();
    let o = kasumi(&["render", s(&scene), "-o", s(&out), "--frames", "3..4"]);
    assert!(!o.status.success() && !dir.path().join("out/f_0003.exr").exists(), "nothing renders: {}", o.stderr);
}

/// `--layers all`: per light, ambient and emission layers that add up to the image within
/// 1e-5, the image itself unchanged, `depth.Z` where the opacity reaches 5%, and the metadata.
#[test]
fn exr_layers_add_up_to_the_image() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("layers.ron");
    std::fs::write(
        &scene,
        r#"(version: 1, film: (width: 32, height: 24),
            camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Perspective(fov_y_deg: 40)),
            ambient: (0.1, 0.2, 0.3),
            lights: [
                Directional(direction: (0, -1, 0), irradiance: (2, 2, 2)),
                Point(position: (1.5, 0.5, 1.5), intensity: (3, 1, 0.5)),
            ],
            materials: [
                (name: "cloud", gamma: 2.0, kind: Phase(albedo: (0.8, 0.8, 0.8), phase: HenyeyGreenstein(g: 0.5)), emission: (0.3, 0.1, 0.0)),
                (name: "glow", gamma: 1.0, kind: Emissive, emission: (1.0, 0.5, 0.2)),
            ],
            grids: [(name: "ball", source: Sphere(dims: (8, 8, 8), radius: 0.45, falloff: 0.1, density: 1.0))],
            volumes: [
                (grid: "ball", material: "cloud", transform: (size: (2, 2, 2), centre: (0, 0, 0))),
                (grid: "ball", material: "glow", transform: (size: (1, 1, 1), centre: (0.8, 0.6, 1.2))),
            ])"#,
    )
    .unwrap();
    let (plain, layered) = (dir.path().join("plain.exr"), dir.path().join("layered.exr"));
    for (out, extra) in [(&plain, None), (&layered, Some("all"))] {
        let mut args = vec!["render", s(&scene), "-o", s(out), "--backend", "cpu"];
        args.extend(extra.iter().flat_map(|l| ["--layers", *l]));
        let o = kasumi(&args);
        assert!(o.status.success(), "{}", o.stderr);
    }
    let image = read_image(&layered).unwrap();
    assert_eq!(image, read_image(&plain).unwrap(), "the layers leave the image as it was");
    let (layers, attributes) = kasumi::core::io::image_io::read_exr_layers(&layered).unwrap();
    let names: Vec<&str> = layers.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(names, ["", "ambient", "depth", "emission", "light0", "light1"]);
    let channel = |layer: &str, c: &str| {
        let l = layers.iter().find(|l| l.name == layer).unwrap();
        l.channels.iter().find(|(n, _)| *n == c).unwrap().1.clone()
    };
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        let sum: Vec<f32> = (0..image.pixels().len())
            .map(|p| ["light0", "light1", "ambient", "emission"].iter().map(|l| channel(l, name)[p]).sum())
            .collect();
        for (p, px) in image.pixels().iter().enumerate() {
            assert!((sum[p] - px[c]).abs() <= 1e-5, "{name} at {p}: layers {} vs image {}", sum[p], px[c]);
        }
        // Every part is there: each layer carries radiance somewhere.
        for l in ["light0", "light1", "ambient", "emission"] {
            assert!(channel(l, name).iter().any(|v| *v > 1e-4), "{l}.{name} is empty");
        }
    }
    // Depth: the first 5% of opacity lies on the near half of the ball (view depth 5 at its
    // centre, radius 0.9), and nowhere off it.
    let depth = channel("depth", "Z");
    let centre = depth[12 * 32 + 16];
    assert!((4.0..=5.0).contains(&centre), "depth at the centre {centre}");
    assert!(depth[0].is_infinite(), "no opacity at the corner");
    for (p, z) in depth.iter().enumerate() {
        assert_eq!(z.is_finite(), image.pixels()[p].w >= 0.05, "pixel {p}: depth {z}, alpha {}", image.pixels()[p].w);
    }
    let attr = |k: &str| attributes.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
    assert_eq!(attr("scene").as_deref(), Some(s(&scene)));
    assert_eq!(attr("lights").as_deref(), Some("2"));
    assert!(attr("settings").is_some_and(|v| v.contains("SplatSettings")));

    let o = kasumi(&["render", s(&scene), "-o", s(&dir.path().join("l.png")), "--layers", "all"]);
    assert!(!o.status.success() && o.stderr.contains("give -o a .exr name"), "{}", o.stderr);
    let o = kasumi(&["render", s(&scene), "-o", s(&layered), "--layers", "shadows"]);
    assert!(!o.status.success() && o.stderr.contains("is not a layer"), "{}", o.stderr);
}

#[test]
fn a_cloud_of_many_particles_is_merged_unless_asked_not_to() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("cloud.ron");
    // The paper's cloud's camera and light, with 3,000 particles of 8³ cells.
    let paper = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/cloud.ron")).unwrap();
    let start = paper.find("generators:").expect("cloud.ron has generators");
    let end = start + paper[start..].find("\n    ],").expect("the generator list ends") + "\n    ],".len();
    let small = format!(
        "{}generators: [Cloud(particles: 3000, template_resolution: 8)],{}",
        &paper[..start],
        &paper[end..].trim_start_matches(',')
    );
    std::fs::write(&scene, small).unwrap();
    let run = |extra: &[&str]| {
        let (exr, stats) = (dir.path().join("c.exr"), dir.path().join("s.json"));
        let mut args = vec!["render", s(&scene), "-o", s(&exr), "--size", "128x96", "--stats", s(&stats)];
        args.extend_from_slice(extra);
        let out = kasumi(&args);
        assert!(out.status.success(), "{}", out.stderr);
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        (out.stderr, json["splat"]["merge"].clone())
    };
    let (said, merge) = run(&[]);
    assert_eq!((merge["groups"].as_u64(), merge["instances"].as_u64()), (Some(1), Some(3000)), "{merge}");
    assert!(merge["clumping"].as_f64().unwrap() < 0.01, "{merge}");
    assert!(said.contains("merged 3000 instances") && said.contains("--merge off"), "{said}");
    let (said, merge) = run(&["--merge", "off"]);
    assert_eq!(merge["groups"].as_u64(), Some(0), "{merge}");
    assert!(!said.contains("merged"), "{said}");
    let (_, merge) = run(&["--merge", "32"]);
    assert_eq!(merge["groups"].as_u64(), Some(1), "{merge}");
    let out = kasumi(&["render", s(&scene), "-o", "x.exr", "--merge", "1"]);
    assert!(!out.status.success() && out.stderr.contains("auto, off or a number of cells"), "{}", out.stderr);
}

#[test]
fn a_hard_edged_box_is_refined_unless_asked_not_to() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    // γ 2 over the 2-unit box: a light grazing a face crosses 4 optical depths (the refinement
    // threshold is 2); at 96×64 a cell is 8 pixels wide.
    let text = std::fs::read_to_string(&scene).unwrap().replace("gamma: 0.5", "gamma: 2.0");
    std::fs::write(&scene, text).unwrap();
    let run = |extra: &[&str]| {
        let (exr, stats) = (dir.path().join("b.exr"), dir.path().join("s.json"));
        let mut args = vec!["render", s(&scene), "-o", s(&exr), "--size", "96x64", "--stats", s(&stats)];
        args.extend_from_slice(extra);
        let out = kasumi(&args);
        assert!(out.status.success(), "{}", out.stderr);
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        (out.stderr, json["splat"]["refine"].clone(), read_image(&exr).unwrap())
    };
    let (said, refine, refined) = run(&[]);
    assert_eq!(refine["per_level"], serde_json::json!([1]), "{refine}");
    assert_eq!((refine["voxels_before"].as_u64(), refine["voxels_after"].as_u64()), (Some(64), Some(729)));
    assert!(said.contains("refined 1 instance") && said.contains("--refine off"), "{said}");
    let (said, refine, own) = run(&["--refine", "off"]);
    assert_eq!(refine["per_level"], serde_json::json!([]), "{refine}");
    assert!(!said.contains("refined"), "{said}");
    assert_ne!(refined, own, "refinement changes the image");
    let (_, refine, _) = run(&["--refine", "2"]);
    assert_eq!(refine["per_level"], serde_json::json!([0, 1]), "two levels: 4 px cells stay above a pixel");
    let (_, refine, _) = run(&["--paper-mode"]);
    assert_eq!(refine["per_level"], serde_json::json!([]), "the paper's method draws its own cells");
    let out = kasumi(&["render", s(&scene), "-o", "x.exr", "--refine", "5"]);
    assert!(!out.status.success() && out.stderr.contains("auto, off or a number of levels"), "{}", out.stderr);
    let out = kasumi(&["render", s(&scene), "-o", "x.exr", "--method", "reference", "--refine", "off"]);
    assert!(!out.status.success() && out.stderr.contains("--refine change the splat method only"), "{}", out.stderr);
}
