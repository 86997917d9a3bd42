//! `Vdb` grid sources in scene files, and bounded reading of scene and grid files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{UVec3, Vec3};
use kasumi_core::io::vdb::{self, LoadOptions};
use kasumi_core::io::vol::VolGrid;
use kasumi_scenes::file;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A minimal scene with one grid `g` from `source`, placed in a unit box.
fn scene(source: &str) -> String {
    format!(
        "(version: 1, film: (width: 8, height: 6), \
         camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Perspective(fov_y_deg: 40)), \
         materials: [(name: \"m\", gamma: 1.0, kind: Phase(albedo: (0.5, 0.5, 0.5), phase: Isotropic))], \
         grids: [(name: \"g\", source: {source})], \
         volumes: [(grid: \"g\", material: \"m\", transform: (size: (1, 1, 1)))])"
    )
}

/// Writes `text` as `s.ron` in a folder holding copies of the sample files.
fn setup(text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(repo().join("assets/smoke.vdb"), dir.path().join("smoke.vdb")).unwrap();
    for f in ["sphere.vdb", "sphere_points.vdb", "smoke-blosc.nvdb"] {
        std::fs::copy(repo().join("tests/data").join(f), dir.path().join(f)).unwrap();
    }
    let p = dir.path().join("s.ron");
    std::fs::write(&p, text).unwrap();
    (dir, p)
}

#[test]
fn the_smoke_vdb_scene_builds_with_the_files_proportions() {
    let path = repo().join("assets/smoke-vdb.ron");
    let t = Instant::now();
    let scene = file::load(&path).unwrap();
    println!("assets/smoke-vdb.ron built in {:?}", t.elapsed());
    assert_eq!(scene.grids[0].dims(), UVec3::new(111, 222, 112));
    let d =
        vdb::load_density(&repo().join("assets/smoke.vdb"), Some("density"), None, &LoadOptions::default()).unwrap();
    let world = (d.world_max - d.world_min).as_vec3();
    let size = scene.volumes[0].transform.scale;
    assert!((size / world - Vec3::splat(size.x / world.x)).abs().max_element() < 1e-4, "{size} vs {world}");
    assert_eq!(scene.grids[0].density(), &d.density[..]);
}

#[test]
fn nvdb_files_and_unnamed_grids_load_through_the_same_source() {
    let (_dir, p) = setup(&scene("Vdb(path: \"smoke-blosc.nvdb\", grid: \"density\")"));
    let s = file::load(&p).unwrap();
    assert_eq!(s.grids[0].dims(), UVec3::new(111, 222, 112));
    // Only the density grid's name is served by an unnamed grid, not a temperature's.
    std::fs::write(&p, scene("Vdb(path: \"smoke-blosc.nvdb\", grid: \"density\", temperature: \"heat\")")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("smoke-blosc.nvdb") && e.contains("no grid named \"heat\""), "{e}");
    // With a grid of the same file as temperature (the plumbing; its values are ≥ 0).
    std::fs::write(&p, scene("Vdb(path: \"smoke.vdb\", temperature: \"density\")")).unwrap();
    let s = file::load(&p).unwrap();
    assert_eq!(s.grids[0].temperature().unwrap(), s.grids[0].density());
}

#[test]
fn level_sets_points_and_missing_grids_are_explained() {
    let (_dir, p) = setup(&scene("Vdb(path: \"sphere.vdb\")"));
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("s.ron") && e.contains("grids[0] \"g\"") && e.contains("sphere.vdb"), "{e}");
    assert!(e.contains("level set") && e.contains("fog_from_level_set: true"), "{e}");
    std::fs::write(&p, scene("Vdb(path: \"sphere.vdb\", fog_from_level_set: true)")).unwrap();
    let s = file::load(&p).unwrap();
    assert!((s.grids[0].max_density() - 1.0).abs() < 1e-6);
    std::fs::write(&p, scene("Vdb(path: \"sphere.vdb\", fog_from_level_set: true, level_set_width: -1)")).unwrap();
    assert!(file::load(&p).unwrap_err().to_string().contains("level_set_width"));

    std::fs::write(&p, scene("Vdb(path: \"sphere_points.vdb\")")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("sphere_points.vdb") && e.contains("point data grid"), "{e}");

    std::fs::write(&p, scene("Vdb(path: \"smoke.vdb\", grid: \"heat\")")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("no grid named \"heat\"") && e.contains("\"density\""), "{e}");

    std::fs::write(&p, scene("Vdb(path: \"nope.vdb\")")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("nope.vdb") && e.contains("No such file"), "{e}");
}

#[test]
fn negative_vol_densities_name_the_file_and_byte() {
    let (dir, p) = setup(&scene("Vol(path: \"neg.vol\")"));
    let mut data = vec![0.5f32; 8];
    data[5] = -0.25;
    let vol = VolGrid { dims: UVec3::new(2, 2, 2), channels: 1, bbox: (Vec3::ZERO, Vec3::ONE), data };
    std::fs::write(dir.path().join("neg.vol"), vol.to_bytes()).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("neg.vol: byte 68") && e.contains("-0.25"), "{e}");
}

#[test]
fn scene_files_that_are_not_regular_or_too_large_are_refused_quickly() {
    let e = file::load(Path::new("/dev/zero")).unwrap_err().to_string();
    assert!(e.contains("/dev/zero") && e.contains("character device"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let e = file::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("a directory"), "{e}");
    // A sparse 65 MiB file: refused from its length, unread.
    let big = dir.path().join("big.ron");
    std::fs::File::create(&big).unwrap().set_len(file::MAX_SCENE_BYTES + 1).unwrap();
    let e = file::load(&big).unwrap_err().to_string();
    assert!(e.contains("big.ron") && e.contains("67108865 bytes"), "{e}");
    #[cfg(unix)]
    {
        let fifo = dir.path().join("pipe.ron");
        if std::process::Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success()) {
            let e = file::load(&fifo).unwrap_err().to_string();
            assert!(e.contains("FIFO"), "{e}");
        }
    }
    // Grid files given as /dev/zero are refused the same way.
    let p = dir.path().join("s.ron");
    std::fs::write(&p, scene("Vol(path: \"/dev/zero\")")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("/dev/zero") && e.contains("character device"), "{e}");
    std::fs::write(&p, scene("Vdb(path: \"/dev/zero\")")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("/dev/zero") && e.contains("character device"), "{e}");
}

#[test]
fn vdb_sources_round_trip_through_ron() {
    let text = scene("Vdb(path: \"smoke.vdb\", grid: \"density\", fog_from_level_set: false)");
    let f = file::parse(&text, Path::new("s.ron")).unwrap();
    assert_eq!(file::parse(&f.to_ron(), Path::new("s.ron")).unwrap(), f);
}
