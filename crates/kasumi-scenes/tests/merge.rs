//! The automatic instance merge (`kasumi_core::merge::auto_merge`, the default of `kasumi
//! render`) on generated clouds and on sparse clumps: it merges a cloud of overlapping
//! particles into cells of about a pixel, follows the film, leaves small scenes alone, and
//! detects the clumped media where merging fails (docs/lod.md §5) and leaves them unmerged.

mod common;

use std::path::Path;

use kasumi_core::merge::{AUTO_MAX_CLUMPING, MergeSettings, auto_merge, merge_instances};
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat, splat_stream};
use kasumi_core::{Scene, test_scenes};

/// The paper's cloud (its camera and light) with `particles` particles of `resolution³` on a
/// film of `size`.
fn cloud(particles: u32, resolution: u32, size: [u32; 2]) -> Scene {
    let mut s = common::paper_cloud(particles, resolution);
    (s.film.width, s.film.height) = (size[0], size[1]);
    s
}

#[test]
fn a_particle_cloud_is_merged_into_cells_of_about_a_pixel() {
    let small = cloud(3000, 8, [128, 96]);
    let coarser = auto_merge(&small, [64, 48]).expect("3,000 overlapping particles are worth merging");
    let m = auto_merge(&small, [128, 96]).expect("and at twice the film");
    assert_eq!(m.max_clumping, Some(AUTO_MAX_CLUMPING));
    // Cells follow the film (until the particles' own cells or the cap).
    assert!(m.cells > coarser.cells * 3 / 2 && m.cells <= 2 * coarser.cells + 1, "{} then {}", coarser.cells, m.cells);
    let (merged, stats) = merge_instances(&small, &m).unwrap();
    println!("{} cells: {stats:?}", m.cells);
    assert_eq!((stats.groups, stats.instances, stats.refused), (1, 3000, 0));
    assert!(stats.clumping < 0.1 * AUTO_MAX_CLUMPING, "clumping {}", stats.clumping);
    assert_eq!(merged.volumes.len(), 1);

    // Merged, the cloud stays close to the particles drawn one by one, with far fewer splats.
    let one_by_one = SplatSettings::default();
    let auto = SplatSettings { merge: Some(m), ..SplatSettings::default() };
    let (a, _) = render_splat(&small, &one_by_one).unwrap();
    let (b, _) = render_splat(&small, &auto).unwrap();
    let (sa, sb) = (splat_stream(&small, &one_by_one).unwrap(), splat_stream(&small, &auto).unwrap());
    let e = rel_l2(&b, &a).unwrap();
    println!("merged vs one by one: relL2 {:.2}%, splats {} vs {}", 100.0 * e, sb.stats.splats, sa.stats.splats);
    assert!(e < MERGED_CLOUD_DIFFERS, "merged vs one by one: {:.2}%", 100.0 * e);
    assert!(sb.stats.splats < sa.stats.splats, "{} vs {}", sb.stats.splats, sa.stats.splats);
}

/// How far the auto-merged 3,000-particle cloud may be from its particles drawn one by one.
const MERGED_CLOUD_DIFFERS: f64 = 0.08;

#[test]
fn sparse_clumps_are_detected_and_left_unmerged() {
    // 1,500 isolated spheres of 8³ cells: merging them into 16–64 cells adds 17–40 points of
    // relL2 against the reference (kasumi-core's tests/lod.rs).
    let s = test_scenes::many_boxes(1500, 96, 72);
    let m = auto_merge(&s, [96, 72]).expect("a group large enough to look at");
    let (kept, stats) = merge_instances(&s, &m).unwrap();
    println!("{} cells: {stats:?}", m.cells);
    assert_eq!((stats.groups, stats.refused), (0, 1));
    assert!(stats.clumping > 2.0 * AUTO_MAX_CLUMPING, "clumping {}", stats.clumping);
    assert_eq!(kept.volumes.len(), s.volumes.len());
    // Forced, the same cells merge (and the clumping is still measured, for a warning).
    let (_, forced) = merge_instances(&s, &MergeSettings::with_cells(m.cells)).unwrap();
    assert_eq!((forced.groups, forced.refused), (1, 0));
    assert_eq!(forced.clumping, stats.clumping);
    // What the pipeline draws with the automatic settings: the instances themselves.
    let drawn = splat_stream(&s, &SplatSettings { merge: Some(m), ..SplatSettings::default() }).unwrap();
    assert_eq!((drawn.stats.merge.groups, drawn.stats.merge.refused), (0, 1));
}

#[test]
fn small_scenes_are_not_merged() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/small-cloud.ron");
    let s = kasumi_scenes::file::load(&path).unwrap();
    // 1,000 particles of 4³ cells: a merged grid of pixel cells would be larger than them.
    assert_eq!(auto_merge(&s, [640, 480]), None);
    // Too few instances to group.
    assert_eq!(auto_merge(&test_scenes::many_boxes(10, 32, 32), [32, 32]), None);
}
