//! The OpenVDB and NanoVDB readers on real sample files (assets/smoke.vdb, tests/data/), the
//! `.vol` round trip, and corrupt, truncated and non-regular inputs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{IVec3, UVec3, Vec3};
use kasumi_core::io::vdb::{self, GridClass, LoadOptions, VdbError};
use kasumi_core::io::vol::VolGrid;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}
fn smoke() -> PathBuf {
    repo().join("assets/smoke.vdb")
}
fn data(name: &str) -> PathBuf {
    repo().join("tests/data").join(name)
}

#[test]
fn smoke_vdb_loads_with_its_active_voxels_and_box() {
    let t = Instant::now();
    let d = vdb::load_density(&smoke(), Some("density"), None, &LoadOptions::default()).unwrap();
    let elapsed = t.elapsed();
    println!("smoke.vdb: {} active voxels, dims {}, loaded in {elapsed:?}", d.active_voxels, d.dims);
    assert_eq!(d.class, GridClass::FogVolume);
    assert!((1_000_000..1_100_000).contains(&d.active_voxels), "{}", d.active_voxels);
    // The file's own bbox metadata: (1, 2, 1) to (111, 223, 112).
    assert_eq!(d.index_min, IVec3::new(1, 2, 1));
    assert_eq!(d.dims, UVec3::new(111, 222, 112));
    assert_eq!(d.density.len(), 111 * 222 * 112);
    let max = d.density.iter().copied().fold(0.0, f32::max);
    let mean = d.density.iter().map(|&v| f64::from(v)).sum::<f64>() / d.density.len() as f64;
    println!(
        "smoke.vdb: max density {max}, mean {mean}, voxel size {}, world {} .. {}",
        d.map.scale, d.world_min, d.world_max
    );
    assert!(max > 0.1 && max.is_finite(), "max density {max}");
    // Voxel centres at integer indices: the unit cube spans index min − ½ … max + ½.
    let lo = d.map.to_world(d.index_min.as_dvec3() - 0.5);
    assert_eq!(d.world_min, lo);
    assert!(((d.world_max - d.world_min) / d.map.scale - d.dims.as_dvec3()).abs().max_element() < 1e-9);
    let grid = kasumi_core::scene::Grid::try_new(d.dims, d.density).unwrap();
    assert!(grid.max_density() > 0.1);
}

#[test]
fn vdb_to_vol_and_back_gives_the_same_grid() {
    let d = vdb::load_density(&smoke(), None, None, &LoadOptions::default()).unwrap();
    let world = (d.world_min.as_vec3(), d.world_max.as_vec3());
    let vol = VolGrid { dims: d.dims, channels: 1, bbox: world, data: d.density.clone() };
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("smoke.vol");
    std::fs::write(&p, vol.to_bytes()).unwrap();
    let back = VolGrid::read(&p).unwrap();
    assert_eq!(back.dims, d.dims);
    assert_eq!(back.data, d.density, "same values, bit for bit");
    assert_eq!(back.bbox, world, "same world box");
}

#[test]
fn nanovdb_smoke_matches_the_openvdb_smoke() {
    let t = Instant::now();
    let n = vdb::load_density(&data("smoke-blosc.nvdb"), Some("density"), None, &LoadOptions::default()).unwrap();
    println!("smoke-blosc.nvdb: {} active voxels, dims {}, loaded in {:?}", n.active_voxels, n.dims, t.elapsed());
    let v = vdb::load_density(&smoke(), Some("density"), None, &LoadOptions::default()).unwrap();
    assert_eq!(n.name, "", "the sample's grid name is empty, and it answers to \"density\"");
    assert_eq!(n.active_voxels, v.active_voxels);
    assert_eq!((n.index_min, n.dims), (v.index_min, v.dims));
    // The two samples were written with different transforms (the NanoVDB one has an
    // identity map, the OpenVDB one a 0.476 voxel size and a translation): same index space,
    // different world placement.
    println!("maps: nvdb {:?}, vdb {:?}", n.map, v.map);
    // The NanoVDB file was made from the same smoke: values agree where both are defined.
    let worst = n.density.iter().zip(&v.density).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    println!("largest difference between the two: {worst}");
    assert!(worst < 1e-3, "{worst}");
    // Sparse views agree voxel for voxel, too.
    let sn = &vdb::read_grids(&data("smoke-blosc.nvdb"), &[None]).unwrap()[0];
    let sv = &vdb::read_grids(&smoke(), &[None]).unwrap()[0];
    assert_eq!(sn.leaves.len(), sv.leaves.len());
    assert_eq!(sn.active_bbox(), sv.active_bbox());
}

#[test]
fn level_sets_are_refused_unless_converted() {
    let p = data("sphere.vdb");
    let e = vdb::load_density(&p, None, None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("sphere.vdb") && e.contains("level set") && e.contains("fog_from_level_set"), "{e}");
    let opts = LoadOptions { fog_from_level_set: true, ..LoadOptions::default() };
    let d = vdb::load_density(&p, None, None, &opts).unwrap();
    assert_eq!(d.class, GridClass::LevelSet);
    let (nx, ny, nz) = (d.dims.x as usize, d.dims.y as usize, d.dims.z as usize);
    let at = |x: usize, y: usize, z: usize| d.density[(z * ny + y) * nx + x];
    assert_eq!(at(nx / 2, ny / 2, nz / 2), 1.0, "the inside is dense");
    assert_eq!(at(0, 0, 0), 0.0, "the corner of the box is outside the sphere");
    assert!(d.density.iter().all(|v| (0.0..=1.0).contains(v)));
    let inside = d.density.iter().filter(|&&v| v > 0.5).count() as f64 / d.density.len() as f64;
    // A sphere fills π/6 ≈ 0.52 of its box.
    assert!((0.4..0.6).contains(&inside), "{inside}");
}

#[test]
fn point_grids_are_refused() {
    let e = vdb::load_density(&data("sphere_points.vdb"), None, None, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, VdbError::Unsupported { .. }), "{e}");
    let e = e.to_string();
    assert!(e.contains("sphere_points.vdb") && e.contains("point data grid") && e.contains("rasterise"), "{e}");
}

#[test]
fn missing_grids_list_what_the_file_holds() {
    let e = vdb::load_density(&smoke(), Some("temperature"), None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("no grid named \"temperature\"") && e.contains("\"density\" (Tree_float_5_4_3)"), "{e}");
    let small = LoadOptions { max_cells: 1000, ..LoadOptions::default() };
    let e = vdb::load_density(&smoke(), None, None, &small).unwrap_err().to_string();
    assert!(e.contains("111×222×112") && e.contains("1000 cells"), "{e}");
}

/// Cuts and corrupts every sample file; each result must be an error or a grid, never a
/// panic.
#[test]
fn truncated_and_corrupted_files_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let files = [smoke(), data("smoke-blosc.nvdb"), data("sphere.vdb")];
    let opts = LoadOptions { fog_from_level_set: true, ..LoadOptions::default() };
    let mut errors = 0;
    for (k, f) in files.iter().enumerate() {
        let bytes = std::fs::read(f).unwrap();
        let ext = f.extension().unwrap().to_str().unwrap();
        let p = dir.path().join(format!("bad{k}.{ext}"));
        let len = bytes.len();
        let cuts = [0, 4, 8, 20, 60, 100, 200, 400, 4000, len / 3, len / 2, len - 100, len - 1];
        for cut in cuts {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            let r = vdb::load_density(&p, None, None, &opts);
            let e = r.expect_err(&format!("{} cut at {cut} must fail", f.display())).to_string();
            assert!(e.contains(&format!("bad{k}.{ext}")), "{e}");
            errors += 1;
        }
        // Flipped bytes: headers, node masks, compressed data.
        let mut seed = 12345u64;
        for i in 0..60 {
            let mut bad = bytes.clone();
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let at = if i < 30 { (seed >> 33) as usize % 600.min(len) } else { (seed >> 33) as usize % len };
            bad[at] ^= 1 << (seed % 8);
            std::fs::write(&p, &bad).unwrap();
            if vdb::load_density(&p, None, None, &opts).is_err() {
                errors += 1;
            }
        }
    }
    assert!(errors > 39);
}

#[test]
fn non_regular_files_are_refused_quickly() {
    let e = vdb::load_density(Path::new("/dev/zero"), None, None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("/dev/zero") && e.contains("character device"), "{e}");
    let e = VolGrid::read(Path::new("/dev/zero")).unwrap_err().to_string();
    assert!(e.contains("/dev/zero") && e.contains("not a regular file"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let e = vdb::load_density(dir.path(), None, None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("a directory"), "{e}");
    #[cfg(unix)]
    {
        let fifo = dir.path().join("pipe.vol");
        let ok = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
        if ok {
            let e = VolGrid::read(&fifo).unwrap_err().to_string();
            assert!(e.contains("FIFO"), "{e}");
            let e = vdb::load_density(&fifo, None, None, &LoadOptions::default()).unwrap_err().to_string();
            assert!(e.contains("FIFO"), "{e}");
        }
    }
}

#[test]
fn world_boxes_place_the_grid_as_the_file_does() {
    let d = vdb::load_density(
        &data("sphere.vdb"),
        None,
        None,
        &LoadOptions { fog_from_level_set: true, ..Default::default() },
    )
    .unwrap();
    // The sample sphere is centred on the origin.
    let c = (0.5 * (d.world_min + d.world_max)).as_vec3();
    assert!(c.abs().max_element() < 2.0 * d.map.scale.x as f32, "{c}");
    assert!(Vec3::ZERO.distance(c) < 1.0);
}
