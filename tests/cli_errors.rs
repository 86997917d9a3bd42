//! Error messages of the CLI: they name the file, the line and column, the field, and say what
//! was expected; nothing panics.

mod common;

use common::{kasumi, write_box_scene};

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
    let write = |p: &std::path::Path, w: u32| {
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
