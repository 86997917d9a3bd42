//! Error messages of the CLI: they name the file, the line and column, the field, and say what
//! was expected; nothing panics.

mod common;

use std::path::Path;

use common::{Output, kasumi, snapshot, write_box_scene};

#[test]
fn scene_syntax_errors_name_file_line_column_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let text = std::fs::read_to_string(&scene).unwrap().replace("size: (2, 2, 2)", "size: 2");
    std::fs::write(&scene, text).unwrap();
    let out = kasumi(&["render", scene.to_str().unwrap(), "-o", dir.path().join("o.png").to_str().unwrap()]);
    assert!(!out.status.success());
    // `size` is on line 9 of the scene file.
    let expected = format!("{}:9:", scene.display());
    assert!(out.stderr.contains(&expected), "{}", out.stderr);
    assert!(out.stderr.contains("volumes[0].transform.size"), "{}", out.stderr);
    assert!(out.stderr.contains("write a vector as (x, y, z)"), "{}", out.stderr);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    assert!(out.stdout.is_empty(), "errors go to stderr: {}", out.stdout);
}

#[test]
fn a_missing_vol_file_names_both_files() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    std::fs::remove_file(dir.path().join("box.vol")).unwrap();
    let out = kasumi(&["render", scene.to_str().unwrap(), "-o", dir.path().join("o.exr").to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(out.stderr.contains("box.ron") && out.stderr.contains("box.vol"), "{}", out.stderr);
    assert!(out.stderr.contains("grids[0] \"box\""), "{}", out.stderr);
}

#[test]
fn unknown_fields_and_missing_scene_files_are_explained() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "ambiant: (0.1, 0.1, 0.1),");
    let out = kasumi(&["render", scene.to_str().unwrap(), "-o", dir.path().join("o.png").to_str().unwrap()]);
    assert!(out.stderr.contains("ambiant") && out.stderr.contains("expected one of"), "{}", out.stderr);
    let out = kasumi(&["render", "no-such-scene.ron", "-o", dir.path().join("o.png").to_str().unwrap()]);
    assert!(out.stderr.contains("no-such-scene.ron: cannot read the scene file"), "{}", out.stderr);
}

#[test]
fn compare_refuses_images_of_different_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.exr"), dir.path().join("b.exr"));
    let write = |p: &Path, w: u32| {
        let img = kasumi::Image::from_pixels(w, 2, vec![glam::Vec4::ONE; 2 * w as usize]).unwrap();
        kasumi::core::io::image_io::write_exr(p, &img).unwrap();
    };
    write(&a, 3);
    write(&b, 4);
    let out = kasumi(&["compare", a.to_str().unwrap(), b.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(out.stderr.contains("image sizes differ: 3×2 vs reference 4×2"), "{}", out.stderr);
    let out = kasumi(&["compare", a.to_str().unwrap(), dir.path().join("none.exr").to_str().unwrap()]);
    assert!(out.stderr.contains("none.exr"), "{}", out.stderr);
}

/// Runs `kasumi args` in `dir` and asserts that it failed with a message holding every one of
/// `expected`, and that it changed no file in `dir` and left nothing new there.
fn refused(dir: &Path, args: &[&str], expected: &[&str]) -> Output {
    let before = snapshot(dir);
    let out = kasumi(args);
    assert!(!out.status.success(), "{args:?} succeeded: {}", out.stderr);
    for e in expected {
        assert!(out.stderr.contains(e), "{args:?}: {e:?} not in: {}", out.stderr);
    }
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    assert_eq!(snapshot(dir), before, "{args:?} changed {}", dir.display());
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn outputs_that_are_inputs_or_each_other_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let (scene, d) = (s(&scene), dir.path());
    let x = d.join("x.png");
    let same = "give each output its own file";
    let input = "choose another output path";
    refused(d, &["render", scene, "-o", s(&x), "--stats", s(&x), "--method", "reference"], &["x.png", same]);
    // Another spelling of the same path is the same file.
    let spelt = d.join(".").join("x.png");
    refused(d, &["render", scene, "-o", s(&x), "--stats", s(&spelt), "--method", "reference"], &["x.png", same]);
    refused(d, &["export", scene, "--mitsuba", scene], &["--mitsuba", "box.ron", input]);
    // --stats takes any extension: it must not overwrite the grid the scene reads.
    let vol = d.join("box.vol");
    refused(d, &["render", scene, "-o", s(&x), "--stats", s(&vol)], &["box.vol", "grid file", input]);
    // A scene file named x.png, rendered to x.png.
    std::fs::copy(scene, &x).unwrap();
    refused(d, &["render", s(&x), "-o", s(&x), "--method", "reference"], &["x.png", "scene file", input]);
    std::fs::remove_file(&x).unwrap();
    let hard = d.join("hard.png");
    std::fs::hard_link(scene, &hard).unwrap();
    refused(d, &["render", scene, "-o", s(&hard), "--method", "reference"], &["hard.png", "box.ron", "a link", input]);
    std::fs::remove_file(&hard).unwrap();
    #[cfg(unix)]
    {
        let link = d.join("link.png");
        std::os::unix::fs::symlink(scene, &link).unwrap();
        refused(d, &["render", scene, "-o", s(&link), "--method", "reference"], &["link.png", "box.ron", input]);
        std::fs::remove_file(&link).unwrap();
    }
    // export's grid files, named after OUT.xml's stem, must not overwrite the scene's grid.
    let text = std::fs::read_to_string(scene).unwrap().replace("box.vol", "out_grid0.vol");
    std::fs::write(d.join("s.ron"), text).unwrap();
    std::fs::copy(&vol, d.join("out_grid0.vol")).unwrap();
    refused(
        d,
        &["export", s(&d.join("s.ron")), "--mitsuba", s(&d.join("out.xml"))],
        &["out_grid0.vol", "grid file", "give it another name"],
    );
    refused(d, &["bench", "--scene", scene, "--json", scene], &["--json", "box.ron", input]);
    refused(
        d,
        &["table", "--assets", s(d), "--scenes", "box", "--sizes", "8x8", "--markdown", scene],
        &["--markdown", "box.ron", input],
    );
    let table = d.join("t.txt");
    refused(
        d,
        &["table", "--assets", s(d), "--scenes", "box", "--sizes", "8x8", "--markdown", s(&table), "--json", s(&table)],
        &["t.txt", same],
    );
}

/// Tests run as root, which ignores permission bits, so an unwritable folder is made here as
/// one that does not exist and as a path below a regular file; the check itself creates a file
/// in the folder, which also catches read-only folders and mounts for other users.
#[test]
fn unwritable_outputs_are_refused_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let (scene, d) = (s(&scene), dir.path());
    let folder = d.join("folder.png");
    std::fs::create_dir(&folder).unwrap();
    let args = |o: &Path| ["render", scene, "-o", s(o), "--method", "reference"].map(str::to_owned);
    let run = |o: &Path, expected: &[&str]| {
        let a = args(o);
        refused(d, &a.each_ref().map(String::as_str), expected)
    };
    run(&folder, &["folder.png", "is a folder", "give a file inside it"]);
    run(&d.join("missing").join("o.png"), &["missing", "does not exist", "create it first"]);
    run(&d.join("box.ron").join("o.png"), &["box.ron", "is a file, not a folder"]);
    assert!(std::fs::read_dir(&folder).unwrap().next().is_none(), "nothing written into the folder");
    #[cfg(unix)]
    {
        let out = refused(d, &["render", scene, "-o", s(&d.join("o.png")), "--stats", "/dev/null"], &["/dev/null"]);
        assert!(out.stderr.contains("not a regular file"), "{}", out.stderr);
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
    }
    refused(d, &["bench", "--scene", scene, "--json", s(&folder)], &["--json", "folder.png", "is a folder"]);
}

#[test]
fn a_refused_export_leaves_no_grid_files() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let (scene, d) = (s(&scene), dir.path());
    // Both used to write out_grid0.vol, then fail on the XML.
    let folder = d.join("out.xml");
    std::fs::create_dir(&folder).unwrap();
    refused(d, &["export", scene, "--mitsuba", s(&folder)], &["out.xml", "is a folder"]);
    refused(d, &["export", scene, "--mitsuba", s(&d.join("box.ron").join("x.xml"))], &["is a file, not a folder"]);
    let out = kasumi(&["export", scene, "--mitsuba", s(&d.join("ok.xml"))]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(d.join("ok.xml").is_file() && d.join("ok_grid0.vol").is_file(), "{:?}", snapshot(d).keys());
}

#[test]
fn compare_refuses_nonsense_values_and_fails_above_a_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (a, b, png) = (d.join("a.exr"), d.join("b.exr"), d.join("a.png"));
    let image = |v: f32| kasumi::Image::from_pixels(4, 2, vec![glam::Vec4::new(v, v, v, 1.0); 8]).unwrap();
    kasumi::core::io::image_io::write_exr(&a, &image(1.0)).unwrap();
    kasumi::core::io::image_io::write_exr(&b, &image(1.25)).unwrap();
    let tone = kasumi::core::io::image_io::ToneMap::default();
    kasumi::core::io::image_io::write_png(&png, &image(0.5), tone).unwrap();
    let compare = |extra: &[&'static str]| [&["compare", s(&a), s(&b)], extra].concat();
    refused(d, &compare(&["--exposure", "NaN"]), &["--exposure", "finite"]);
    refused(d, &compare(&["--exposure", "inf"]), &["--exposure", "finite"]);
    refused(d, &compare(&["--ppd", "0"]), &["--ppd", "> 0"]);
    refused(d, &compare(&["--ppd", "-5"]), &["--ppd", "> 0"]);
    refused(d, &compare(&["--ppd", "NaN"]), &["--ppd", "finite"]);
    refused(d, &compare(&["--blocks", "0"]), &["--blocks", "≥ 1"]);
    refused(d, &compare(&["--blocks", "3"]), &["--blocks 3", "smaller side", "1..=2"]);
    refused(d, &compare(&["--fail-above", "-1"]), &["--fail-above", "≥ 0"]);
    // relL2 = 0.25 / 1.25 = 0.2.
    let out = kasumi(&compare(&["--fail-above", "0.1"]));
    assert_eq!(out.status.code(), Some(3), "{}", out.stderr);
    assert!(out.stdout.contains("relL2      0.200000"), "the metrics are printed first: {}", out.stdout);
    assert!(out.stderr.contains("above --fail-above 0.1"), "{}", out.stderr);
    let out = kasumi(&compare(&["--fail-above", "0.1", "--json"]));
    assert_eq!(out.status.code(), Some(3), "{}", out.stderr);
    assert!(out.stdout.contains("\"rel_l2\""), "{}", out.stdout);
    let out = kasumi(&compare(&["--fail-above", "0.3", "--blocks", "2"]));
    assert_eq!(out.status.code(), Some(0), "{}", out.stderr);
    assert!(!out.stderr.contains("warning"), "{}", out.stderr);
    let out = kasumi(&["compare", s(&png), s(&b)]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(out.stderr.contains("warning") && out.stderr.contains("background"), "{}", out.stderr);
    let help = kasumi(&["compare", "--help"]);
    assert!(help.stdout.contains("3 when relL2 is above --fail-above"), "{}", help.stdout);
}

#[test]
fn a_zero_camera_up_is_not_called_parallel() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let text = std::fs::read_to_string(&scene).unwrap();
    let o = dir.path().join("o.png");
    let rule = "up must be a non-zero vector not parallel to the view direction";
    std::fs::write(&scene, text.replace("up: (0, 1, 0)", "up: (0, 0, 0)")).unwrap();
    let out = refused(dir.path(), &["render", s(&scene), "-o", s(&o), "--method", "reference"], &["box.ron", rule]);
    assert!(out.stderr.contains("camera.up: is the zero vector"), "{}", out.stderr);
    assert!(!out.stderr.contains("is parallel"), "{}", out.stderr);
    std::fs::write(&scene, text.replace("up: (0, 1, 0)", "up: (0, 0, 2)")).unwrap();
    let out = refused(dir.path(), &["render", s(&scene), "-o", s(&o), "--method", "reference"], &["box.ron", rule]);
    assert!(out.stderr.contains("camera.up: is parallel to the view direction"), "{}", out.stderr);
}

#[test]
fn sizes_beyond_f32_precision_are_refused_in_the_scene_files_words() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let text = std::fs::read_to_string(&scene).unwrap();
    let o = dir.path().join("o.png");
    std::fs::write(&scene, text.replace("size: (2, 2, 2)", "size: (1e30, 2, 2)")).unwrap();
    let out = refused(dir.path(), &["render", s(&scene), "-o", s(&o)], &["box.ron", "volumes[0].transform.size: "]);
    assert!(out.stderr.contains("1e6") && out.stderr.contains("f32"), "{}", out.stderr);
    assert!(!out.stderr.contains("scale"), "the file's field is size: {}", out.stderr);
    std::fs::write(&scene, text.replace("position: (0, 0, 5)", "position: (0, 0, 5e12)")).unwrap();
    refused(dir.path(), &["render", s(&scene), "-o", s(&o)], &["camera.position: ", "±1e6"]);
}

#[test]
fn a_byte_order_mark_at_the_start_of_a_scene_file_is_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let text = std::fs::read_to_string(&scene).unwrap();
    std::fs::write(&scene, format!("\u{feff}{text}")).unwrap();
    let o = dir.path().join("o.exr");
    let out = kasumi(&["render", s(&scene), "-o", s(&o), "--method", "reference", "--spp", "1"]);
    assert!(out.status.success(), "{}", out.stderr);
}

#[test]
fn grid_files_outside_the_scene_folder_get_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let o = dir.path().join("o.exr");
    let render = |scene: &Path| kasumi(&["render", s(scene), "-o", s(&o), "--method", "reference", "--spp", "1"]);
    let out = render(&scene);
    assert!(out.status.success() && !out.stderr.contains("note"), "{}", out.stderr);
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    let text = std::fs::read_to_string(&scene).unwrap();
    std::fs::write(sub.join("up.ron"), text.replace("\"box.vol\"", "\"../box.vol\"")).unwrap();
    let out = render(&sub.join("up.ron"));
    assert!(out.status.success(), "{}", out.stderr);
    assert!(out.stderr.contains("note") && out.stderr.contains("../box.vol"), "{}", out.stderr);
    assert!(out.stderr.contains("outside the scene's folder"), "{}", out.stderr);
    let absolute = dir.path().join("box.vol");
    let text = text.replace("\"box.vol\"", &format!("{:?}", absolute.display().to_string()));
    std::fs::write(sub.join("abs.ron"), text).unwrap();
    let out = render(&sub.join("abs.ron"));
    assert!(out.status.success() && out.stderr.contains(s(&absolute)), "{}", out.stderr);
}

#[test]
fn a_vol_file_of_another_kind_is_shown_as_hex() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let mut bytes = b"<!DOCTYPE html>\n\x1b[31m".to_vec();
    bytes.resize(4096, b'x');
    std::fs::write(dir.path().join("box.vol"), bytes).unwrap();
    let o = dir.path().join("o.png");
    let out = refused(dir.path(), &["render", s(&scene), "-o", s(&o)], &["box.vol", "3c 21 44 4f 43 54 59 50,"]);
    assert!(!out.stderr.contains("DOCTYPE") && !out.stderr.contains('\x1b'), "{}", out.stderr);
}

#[test]
fn absurd_reference_work_is_refused_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let o = dir.path().join("o.exr");
    let reference =
        |extra: &[&'static str]| [&["render", s(&scene), "-o", s(&o), "--method", "reference"], extra].concat();
    let out = refused(dir.path(), &reference(&["--spp", "100000"]), &["box.ron", "estimated", "--force"]);
    assert!(out.stderr.contains("100000² rays"), "{}", out.stderr);
    refused(dir.path(), &reference(&["--step", "1e-9"]), &["estimated", "steps", "--force"]);
    // --force lets the time through; the memory limit still applies, and is checked first.
    refused(dir.path(), &reference(&["--step", "1e-9", "--force", "--memory-limit", "1K"]), &["--memory-limit"]);
}

#[test]
fn renders_beyond_the_memory_limit_are_refused_with_the_estimate() {
    let dir = tempfile::tempdir().unwrap();
    // 1000 instances of one 512³ grid, each filling a 1024² image: terabytes of splats.
    let volumes: Vec<String> =
        (0..1000).map(|_| "(grid: \"big\", material: \"m\", transform: (size: (4, 4, 4)))".to_owned()).collect();
    let text = format!(
        r#"(version: 1, film: (width: 1024, height: 1024),
    camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Orthographic(height: 4)),
    lights: [Directional(direction: (0, -1, 0), irradiance: (1, 1, 1))],
    materials: [(name: "m", gamma: 0.01, kind: Phase(albedo: (0.8, 0.8, 0.8), phase: Isotropic))],
    grids: [(name: "big", source: Constant(dims: (512, 512, 512), density: 1))],
    volumes: [{}])"#,
        volumes.join(",\n")
    );
    let scene = dir.path().join("big.ron");
    std::fs::write(&scene, text).unwrap();
    let o = dir.path().join("o.png");
    // Drawn one by one (merged, the instances would make one grid of 514³ cells that fits).
    let out = refused(
        dir.path(),
        &["render", s(&scene), "-o", s(&o), "--merge", "off"],
        &["big.ron", "needs an estimated", "TiB"],
    );
    assert!(out.stderr.contains("--memory-limit BYTES|NG"), "{}", out.stderr);
    // `bench` refuses it too, before drawing anything.
    refused(dir.path(), &["bench", "--scene", s(&scene), "--level", "0"], &["big.ron", "needs an estimated", "TiB"]);
    // The box scene fits by default, not in a kibibyte.
    let small = write_box_scene(dir.path(), "");
    let o = dir.path().join("s.exr");
    let args = ["render", s(&small), "-o", s(&o), "--backend", "cpu"];
    refused(dir.path(), &[&args[..], &["--memory-limit", "1K"]].concat(), &["above 1.0 KiB (--memory-limit)"]);
    refused(dir.path(), &[&args[..], &["--memory-limit", "lots"]].concat(), &["\"lots\"", "8G"]);
    let out = kasumi(&[&args[..], &["--memory-limit", "0.5G"]].concat());
    assert!(out.status.success(), "{}", out.stderr);
    // The scene's own grids count before they are built: forty 512³ boxes (20 GiB) stop at the
    // second, and `render` names it with the flag.
    let grids: Vec<String> =
        (0..40).map(|i| format!("(name: \"g{i}\", source: Constant(dims: (512, 512, 512), density: 1))")).collect();
    let text = format!(
        r#"(version: 1, film: (width: 8, height: 8),
    camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Orthographic(height: 4)),
    grids: [{}])"#,
        grids.join(",\n")
    );
    let boxes = dir.path().join("boxes.ron");
    std::fs::write(&boxes, text).unwrap();
    let out = refused(
        dir.path(),
        &["render", s(&boxes), "-o", s(&o), "--memory-limit", "600M"],
        &[
            "boxes.ron: grids[1] \"g1\": the scene's grids and volumes need at least 1.0 GiB, above the memory limit of 600.0 MiB",
        ],
    );
    assert!(out.stderr.contains("--memory-limit"), "{}", out.stderr);
}

#[test]
fn long_renders_print_progress_lines_when_stderr_is_not_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let o = dir.path().join("o.exr");
    // A line at every tile rather than every 10 s, so that a short render shows them.
    let args = ["render", s(&scene), "-o", s(&o), "--method", "reference", "--size", "64x64"];
    let out = common::kasumi_env(&args, &[("KASUMI_PROGRESS_SECONDS", Some("0"))]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(out.stderr.contains("kasumi: reference: ") && out.stderr.contains("% ("), "{}", out.stderr);
    // Splat renders name the stage each line is about.
    let args = ["render", s(&scene), "-o", s(&o), "--backend", "cpu", "--size", "64x64"];
    let out = common::kasumi_env(&args, &[("KASUMI_PROGRESS_SECONDS", Some("0"))]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(out.stderr.contains("kasumi: splat: light pass: 25% (16 of 64)"), "{}", out.stderr);
    assert!(out.stderr.contains("kasumi: splat: composite: 25% (1 of 4)"), "{}", out.stderr);
}

#[test]
fn no_xdg_runtime_dir_message_without_one() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let o = dir.path().join("o.png");
    // The splat method looks for a GPU adapter, which loads the Vulkan and Wayland libraries.
    let out = common::kasumi_env(&["render", s(&scene), "-o", s(&o)], &[("XDG_RUNTIME_DIR", None)]);
    assert!(out.status.success(), "{}", out.stderr);
    assert!(!out.stderr.contains("XDG_RUNTIME_DIR"), "{}", out.stderr);
}

/// SIGTERM (as `kill` sends) during a render: the run ends with status 130, leaves no
/// temporary file and no output (an interrupted write would leave the old file).
#[cfg(unix)]
#[test]
fn a_terminated_render_leaves_no_temporary_files() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    let scene = write_box_scene(dir.path(), "");
    let o = dir.path().join("o.exr");
    // Estimated well above a minute, so the estimate is printed: the signal comes after it, once
    // the handler is surely installed, while the render runs.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_kasumi"))
        .args(["render", s(&scene), "-o", s(&o), "--method", "reference", "--size", "2000x2000", "--spp", "16"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    while !seen.contains("estimated time") {
        let mut line = String::new();
        assert!(stderr.read_line(&mut line).unwrap() > 0, "kasumi ended before estimating: {seen}");
        seen += &line;
    }
    let kill = std::process::Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{status:?}: {seen}");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(!left.iter().any(|n| n.to_string_lossy().ends_with(".tmp")), "{left:?}");
    assert!(!o.exists(), "no output from an interrupted render");
}

/// Output into a pipe whose reader has gone (`kasumi compare A B | head -1`) ends the run as a
/// closed pipe stops a program, status 141, without a panic message.
#[test]
fn a_closed_output_pipe_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.exr");
    let image = kasumi::Image::from_pixels(2, 2, vec![glam::Vec4::ONE; 4]).unwrap();
    kasumi::core::io::image_io::write_exr(&a, &image).unwrap();
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kasumi"))
        .args(["compare", s(&a), s(&a)])
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
