//! `Vdb` grid sources in scene files, and bounded reading of scene and grid files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{UVec3, Vec3};
use kasumi_core::io::vdb::{self, LoadOptions};
use kasumi_core::io::vol::VolGrid;
use kasumi_core::scene::Light;
use kasumi_core::{NoProgress, Scene};
use kasumi_scenes::file;

#[path = "../../kasumi-core/tests/vdb_writer/mod.rs"]
mod vdb_writer;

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

/// `assets/smoke-vdb.ron` at `film` pixels with the grid in `layout`.
fn smoke_scene(layout: &str, film: u32) -> Scene {
    let path = repo().join("assets/smoke-vdb.ron");
    let text = std::fs::read_to_string(&path).unwrap();
    let source = "Vdb(path: \"smoke.vdb\", grid: \"density\")";
    assert!(text.contains(source));
    let text = text
        .replace(source, &format!("Vdb(path: \"smoke.vdb\", grid: \"density\", layout: {layout})"))
        .replace("film: (width: 240, height: 320)", &format!("film: (width: {film}, height: {film})"));
    file::parse(&text, &path).unwrap().build(&path).unwrap()
}

/// The smoke scene's camera moved off the grid's axes: looking along −z, every cell of a
/// z-slice has the same view depth, and the view pass blends equal depths in generation
/// order, which the bricks change.
fn off_axis(mut s: Scene) -> Scene {
    s.camera.position = Vec3::new(1.3, 3.0, 9.0);
    s
}

/// A sun along −y: the light pass lays its shadow-buffer texels from the light-space
/// footprint of the volumes' boxes, which the bricks keep only for a light along a grid axis.
fn axis_light(mut s: Scene) -> Scene {
    s.lights = vec![Light::Directional { direction: Vec3::new(0.0, -1.0, 0.0), irradiance: Vec3::splat(9.0) }];
    s
}

#[test]
fn sparse_bricks_carry_the_dense_field_exactly() {
    let dense = smoke_scene("Dense", 8);
    let sparse = smoke_scene("Sparse", 8);
    assert_eq!((dense.volumes.len(), dense.grids.len()), (1, 1));
    assert!(sparse.volumes.len() > 1000, "{} bricks", sparse.volumes.len());
    // Memory follows the bricks: at most one 8³ block per brick, fewer cells than the box.
    let bytes = |s: &Scene| s.grids.iter().map(|g| g.channel_bytes()).sum::<u64>();
    println!(
        "smoke.vdb: dense {} bytes, sparse {} bytes in {} bricks",
        bytes(&dense),
        bytes(&sparse),
        sparse.volumes.len()
    );
    assert!(bytes(&sparse) <= sparse.volumes.len() as u64 * 512 * 4);
    assert!(bytes(&sparse) < bytes(&dense));
    assert!(
        sparse.volumes.iter().all(|v| v.material == 0 && v.transform.rotation == dense.volumes[0].transform.rotation)
    );
    // The field at points spread over the box: Σ over bricks of their density, each brick
    // sampled in its own unit cube, is the dense grid's.
    let field = |s: &Scene, x: Vec3| -> f32 {
        s.volumes.iter().map(|v| v.density_scale * s.grid_of(v).sample_density(v.transform.to_local(x))).sum()
    };
    let t = dense.volumes[0].transform;
    let max = dense.grids[0].max_density();
    let mut seed = 7u64;
    let mut next = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut worst = 0.0f32;
    for _ in 0..3000 {
        let x = t.to_world(Vec3::new(next(), next(), next()) * 1.02 - 0.01);
        let (d, s) = (field(&dense, x), field(&sparse, x));
        worst = worst.max((d - s).abs());
    }
    println!("largest field difference {worst:e} (max density {max})");
    assert!(worst <= 1e-5 * max, "{worst}");
}

#[test]
fn sparse_and_dense_smoke_render_alike() {
    use kasumi_core::metrics::rel_l2;
    use kasumi_core::pipeline::{SplatSettings, render_splat};
    use kasumi_core::reference::{self, ReferenceSettings};
    // Level of detail and culling off: each brick would pick its own level.
    let settings = SplatSettings { lod: None, occlusion: None, ..SplatSettings::default() };
    let splat = |s: &Scene| render_splat(s, &settings).unwrap().0;
    let dense = axis_light(off_axis(smoke_scene("Dense", 96)));
    let sparse = axis_light(off_axis(smoke_scene("Sparse", 96)));
    let e = rel_l2(&splat(&sparse), &splat(&dense)).unwrap();
    println!("splat, 96×96, light along −y: relL2 {e:e}");
    // The splat's source slope reads each cell's face neighbours in its own grid, so a brick's
    // boundary cells slope as if the medium ended at its faces (5.2e-4, 2026-12-23; 1e-5 holds
    // with one source per splat).
    assert!(e < 1e-3, "{e}");
    // The scene's own low sun: the shadow buffers' texels lie elsewhere, a discretisation
    // difference (module docs of kasumi_core::io::vdb).
    let (dense, sparse) = (smoke_scene("Dense", 96), smoke_scene("Sparse", 96));
    let e = rel_l2(&splat(&sparse), &splat(&dense)).unwrap();
    println!("splat, 96×96, assets/smoke-vdb.ron as it is: relL2 {e:e}");
    assert!(e < 1e-3, "{e}");
    // The reference integrates shadows exactly; its eye steps are cut at every brick, so the
    // two differ by its O(h²) quadrature error: 1.4·10⁻⁴ at the default quarter-cell step,
    // under 10⁻⁵ from a sixteenth (measured at 96×96). A 1/32 step on 48×48 keeps it short.
    let rs = ReferenceSettings { spp: 1, step: 1.0 / 32.0, ..ReferenceSettings::default() };
    let dense = axis_light(off_axis(smoke_scene("Dense", 48)));
    let sparse = axis_light(off_axis(smoke_scene("Sparse", 48)));
    let a = reference::render(&dense, &rs, &NoProgress).unwrap();
    let b = reference::render(&sparse, &rs, &NoProgress).unwrap();
    let e = rel_l2(&b, &a).unwrap();
    println!("reference, 48×48, step 1/32: relL2 {e:e}");
    assert!(e < 1e-5, "{e}");
}

#[test]
fn a_mostly_empty_large_vdb_becomes_a_few_brick_volumes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("far.vdb"), vdb_writer::mostly_empty().0).unwrap();
    let p = dir.path().join("s.ron");
    std::fs::write(&p, scene("Vdb(path: \"far.vdb\")")).unwrap();
    let s = file::load(&p).unwrap();
    // Two leaves and one tile of a 1000³ box: three volumes, the tile an instance of ones.
    assert_eq!(s.volumes.len(), 3);
    assert_eq!(s.grids.len(), 3);
    assert_eq!(s.grids.iter().map(|g| g.channel_bytes()).sum::<u64>(), 3 * 512 * 4);
    assert_eq!(s.voxel_count(), 3 * 512);
    let tile = &s.volumes[1];
    assert_eq!((tile.density_scale, s.grid_of(tile).max_density()), (0.25, 1.0));
    // Placed where the dense layout puts those cells: the unit box holds 1000 cells a side.
    let cell = 1.0 / 1000.0;
    let corner = Vec3::splat(-0.5);
    for (v, offset) in s.volumes.iter().zip([Vec3::ZERO, Vec3::new(0.0, 0.0, 8.0), Vec3::splat(992.0)]) {
        assert!((v.transform.translation - (corner + offset * cell)).abs().max_element() < 1e-6, "{v:?}");
        assert!((v.transform.scale - Vec3::splat(8.0 * cell)).abs().max_element() < 1e-7, "{v:?}");
    }
    assert_eq!(s.volumes[2].name, "g brick 2");
    // Forced dense, the box is refused with the way out.
    std::fs::write(&p, scene("Vdb(path: \"far.vdb\", layout: Dense)")).unwrap();
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("s.ron") && e.contains("far.vdb") && e.contains("layout: Sparse"), "{e}");
    // The layout round-trips, and Auto is not written.
    let text = scene("Vdb(path: \"far.vdb\", layout: Sparse)");
    let f = file::parse(&text, Path::new("s.ron")).unwrap();
    assert!(f.to_ron().contains("layout: Sparse"));
    assert_eq!(file::parse(&f.to_ron(), Path::new("s.ron")).unwrap(), f);
    let f = file::parse(&scene("Vdb(path: \"far.vdb\")"), Path::new("s.ron")).unwrap();
    assert!(!f.to_ron().contains("layout"));
}
