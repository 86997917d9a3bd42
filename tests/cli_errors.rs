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
