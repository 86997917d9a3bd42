//! The OpenVDB and NanoVDB readers on real sample files (assets/smoke.vdb, tests/data/), the
//! `.vol` round trip, and corrupt, truncated and non-regular inputs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{DVec3, IVec3, UVec3, Vec3};
use kasumi_core::io::vdb::{self, BrickValues, GridClass, Layout, LoadOptions, Loaded, VdbError};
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

mod vdb_writer;
use vdb_writer::mostly_empty;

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

#[test]
fn a_mostly_empty_large_grid_loads_sparse_with_memory_of_its_leaves() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("far.vdb");
    std::fs::write(&p, mostly_empty().0).unwrap();
    // Dense, its 1000³ box is refused; the message names the way out.
    let e = vdb::load_density(&p, None, None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("far.vdb") && e.contains("1000×1000×1000") && e.contains("layout: Sparse"), "{e}");
    for layout in [Layout::Auto, Layout::Sparse] {
        let opts = LoadOptions { layout, ..LoadOptions::default() };
        let Loaded::Sparse(b) = vdb::load(&p, None, None, &opts).unwrap() else { panic!("{layout:?}: not sparse") };
        assert_eq!((b.index_min, b.dims), (IVec3::ZERO, UVec3::splat(1000)));
        assert_eq!(b.active_voxels, 2 + 512);
        assert_eq!(b.bricks.len(), 3, "two leaves and one tile");
        assert_eq!(b.stored_cells(), 2 * 512, "memory of the leaves only, not of the 10⁹-cell box");
        let offsets: Vec<UVec3> = b.bricks.iter().map(|k| k.offset).collect();
        assert_eq!(offsets, [UVec3::ZERO, UVec3::new(0, 0, 8), UVec3::splat(992)]);
        assert_eq!(b.bricks[1].values, BrickValues::Constant(0.25));
        let BrickValues::Cells(v) = &b.bricks[2].values else { panic!() };
        assert_eq!((v[511], v.iter().filter(|&&x| x > 0.0).count()), (0.5, 1), "x fastest: (7, 7, 7) is last");
        assert_eq!(b.world_min, DVec3::splat(-0.25));
        assert_eq!(b.world_max, DVec3::splat(499.75));
    }
    // The brick limit names the file, the grid and the fix.
    let opts = LoadOptions { layout: Layout::Sparse, max_bricks: 2, ..LoadOptions::default() };
    let e = vdb::load(&p, None, None, &opts).unwrap_err().to_string();
    assert!(e.contains("far.vdb") && e.contains("\"density\"") && e.contains("3 bricks") && e.contains("crop"), "{e}");
    let opts = LoadOptions { layout: Layout::Sparse, max_brick_cells: 1000, ..LoadOptions::default() };
    let e = vdb::load(&p, None, None, &opts).unwrap_err().to_string();
    assert!(e.contains("far.vdb") && e.contains("1000 cells") && e.contains("crop"), "{e}");
}

#[test]
fn sparse_bricks_hold_exactly_the_dense_cells() {
    for (file, fog) in [(smoke(), false), (data("smoke-blosc.nvdb"), false), (data("sphere.vdb"), true)] {
        let opts = |layout| LoadOptions { fog_from_level_set: fog, layout, ..LoadOptions::default() };
        let Loaded::Dense(d) = vdb::load(&file, None, None, &opts(Layout::Auto)).unwrap() else {
            panic!("{}: Auto keeps small boxes dense", file.display())
        };
        let Loaded::Sparse(s) = vdb::load(&file, None, None, &opts(Layout::Sparse)).unwrap() else { panic!() };
        assert_eq!((s.index_min, s.dims, s.world_min, s.world_max), (d.index_min, d.dims, d.world_min, d.world_max));
        let mut covered = 0usize;
        for b in &s.bricks {
            let n = b.dims.element_product() as usize;
            for i in 0..n {
                let c = b.offset
                    + UVec3::new(
                        i as u32 % b.dims.x,
                        (i as u32 / b.dims.x) % b.dims.y,
                        i as u32 / (b.dims.x * b.dims.y),
                    );
                let dense = d.density[((c.z * d.dims.y + c.y) * d.dims.x + c.x) as usize];
                let v = match &b.values {
                    BrickValues::Cells(v) => v[i],
                    BrickValues::Constant(v) => *v,
                };
                assert_eq!(v, dense, "{}: cell {c}", file.display());
                covered += usize::from(v > 0.0);
            }
        }
        let nonzero = d.density.iter().filter(|&&v| v > 0.0).count();
        assert_eq!(covered, nonzero, "{}: every non-zero cell is in one brick", file.display());
        println!(
            "{}: {} bricks, {} of {} cells stored",
            file.display(),
            s.bricks.len(),
            s.stored_cells(),
            d.density.len()
        );
    }
}

#[test]
fn sparse_bricks_carry_temperatures_on_their_own_cells() {
    let opts = LoadOptions { layout: Layout::Sparse, ..LoadOptions::default() };
    let Loaded::Sparse(s) = vdb::load(&smoke(), None, Some("density"), &opts).unwrap() else { panic!() };
    for b in &s.bricks {
        // With temperatures no brick is constant: each keeps its cells' own values.
        let (BrickValues::Cells(v), Some(t)) = (&b.values, &b.temperature) else { panic!("{b:?}") };
        assert_eq!(v, t);
    }
}

#[test]
fn lying_and_truncated_descriptors_are_refused_before_the_grid_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("lie.vdb");
    let (bytes, pos_at) = mostly_empty();
    // The end offset points a terabyte past the end of the file.
    let mut lie = bytes.clone();
    lie[pos_at + 16..pos_at + 24].copy_from_slice(&(1i64 << 40).to_le_bytes());
    std::fs::write(&p, &lie).unwrap();
    let e = vdb::load_density(&p, None, None, &LoadOptions::default()).unwrap_err();
    let VdbError::Format { offset, .. } = &e else { panic!("{e}") };
    assert_eq!(*offset, pos_at as u64, "{e}");
    let e = e.to_string();
    assert!(e.contains("lie.vdb") && e.contains(&format!("byte {pos_at}")) && e.contains("1099511627776"), "{e}");
    // Cut inside the leaves' values: refused from the descriptor, not deep in the tree.
    std::fs::write(&p, &bytes[..bytes.len() - 100]).unwrap();
    let e = vdb::load_density(&p, None, None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains(&format!("byte {pos_at}: grid descriptor 0")) && e.contains("truncated"), "{e}");
    // A 9 GiB file (sparse on disk) whose descriptor lies: refused from its offsets, unread,
    // not for its length.
    let big = dir.path().join("big.vdb");
    std::fs::write(&big, &lie).unwrap();
    std::fs::OpenOptions::new().write(true).open(&big).unwrap().set_len(9 << 30).unwrap();
    let t = Instant::now();
    let e = vdb::load_density(&big, None, None, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains(&format!("byte {pos_at}: grid descriptor 0")), "{e}");
    // The same 9 GiB file with an honest descriptor: only the grid's bytes are read.
    std::fs::write(&big, &bytes).unwrap();
    std::fs::OpenOptions::new().write(true).open(&big).unwrap().set_len(9 << 30).unwrap();
    let Loaded::Sparse(b) = vdb::load(&big, None, None, &LoadOptions::default()).unwrap() else { panic!() };
    assert_eq!(b.bricks.len(), 3);
    println!("9 GiB files answered in {:?}", t.elapsed());
}
