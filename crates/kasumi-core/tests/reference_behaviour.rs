//! The reference's contract beyond accuracy: cancellation and progress, tile rendering,
//! determinism, bad input, finite shadow segments for point lights, the BVH against brute
//! force, and (ignored, slow) the 100,000-box stress scene.
//!
//! Run the stress scene with
//! `cargo test --release -p kasumi-core --test reference_behaviour -- --ignored --nocapture`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use glam::Vec3;
use kasumi_core::reference::bvh::{Bvh, safe_recip};
use kasumi_core::reference::{ReferenceError, ReferenceSettings, acceleration_memory_bytes, render, render_tiles};
use kasumi_core::scene::Aabb;
use kasumi_core::test_scenes;
use kasumi_core::{Cancelled, NoProgress, Progress};

/// Cancels after `after` tiles have been reported.
struct CancelAfter {
    after: u64,
    calls: AtomicU64,
    last_done: AtomicU64,
}

impl Progress for CancelAfter {
    fn advance(&self, done: u64, _total: u64) {
        self.calls.fetch_add(1, Ordering::SeqCst);
        self.last_done.fetch_max(done, Ordering::SeqCst);
    }

    fn is_cancelled(&self) -> bool {
        self.calls.load(Ordering::SeqCst) >= self.after
    }
}

fn fast() -> ReferenceSettings {
    ReferenceSettings { spp: 1, step: 0.5, ..ReferenceSettings::default() }
}

#[test]
fn cancellation_stops_the_render() {
    let scene = test_scenes::overlapping_spheres(64, 64);
    let progress = CancelAfter { after: 2, calls: AtomicU64::new(0), last_done: AtomicU64::new(0) };
    let result = render(&scene, &ReferenceSettings { tile_size: 8, ..fast() }, &progress);
    assert!(matches!(result, Err(ReferenceError::Cancelled(Cancelled))), "expected a cancellation");
    assert!(result.unwrap_err().is_cancelled());
    // 64 tiles of 8 × 8; a couple may be in flight when the flag flips, not all of them.
    assert!(progress.calls.load(Ordering::SeqCst) < 64, "the render went on after the cancel");
}

#[test]
fn progress_reaches_the_total() {
    struct Track(AtomicU64, AtomicU64);
    impl Progress for Track {
        fn advance(&self, done: u64, total: u64) {
            self.0.fetch_max(done, Ordering::SeqCst);
            self.1.store(total, Ordering::SeqCst);
        }
        fn is_cancelled(&self) -> bool {
            false
        }
    }
    let scene = test_scenes::emissive_in_scattering(40, 24);
    let track = Track(AtomicU64::new(0), AtomicU64::new(0));
    render(&scene, &fast(), &track).expect("renders");
    assert_eq!(track.1.load(Ordering::SeqCst), 40 * 24, "total is the pixel count");
    assert_eq!(track.0.load(Ordering::SeqCst), 40 * 24, "every pixel reported done");
}

#[test]
fn tiles_match_the_full_render_and_determinism() {
    let scene = test_scenes::asymmetric_two_lights(48, 40);
    let full = render(&scene, &fast(), &NoProgress).expect("renders");
    let again = render(&scene, &ReferenceSettings { tile_size: 5, ..fast() }, &NoProgress).expect("renders");
    assert_eq!(full, again, "the image must not depend on the tiling or the thread schedule");
    let tiles = [[3, 4, 20, 9], [30, 30, 48, 40]];
    let part = render_tiles(&scene, &fast(), &tiles, &NoProgress).expect("renders");
    for y in 0..40 {
        for x in 0..48 {
            let inside = tiles.iter().any(|t| (t[0]..t[2]).contains(&x) && (t[1]..t[3]).contains(&y));
            let expected = if inside { full.get(x, y) } else { glam::Vec4::ZERO };
            assert_eq!(part.get(x, y), expected, "pixel ({x}, {y})");
        }
    }
    assert!(full.pixels().iter().any(|p| p.w > 0.1), "the scene is visible");
}

#[test]
fn bad_input_is_an_error() {
    let scene = test_scenes::homogeneous_cube(16, 16);
    let err = render_tiles(&scene, &fast(), &[[0, 0, 17, 4]], &NoProgress).unwrap_err();
    assert!(matches!(err, ReferenceError::Tile { index: 0, .. }), "{err}");
    let err = render_tiles(&scene, &fast(), &[[0, 0, 4, 4], [5, 5, 5, 9]], &NoProgress).unwrap_err();
    assert!(matches!(err, ReferenceError::Tile { index: 1, .. }), "{err}");
    let err = render(&scene, &ReferenceSettings { step: 0.0, ..fast() }, &NoProgress).unwrap_err();
    assert!(err.to_string().contains("settings.step"), "{err}");
    let mut broken = scene.clone();
    broken.volumes[0].material = 7;
    let err = render(&broken, &fast(), &NoProgress).unwrap_err();
    assert!(err.to_string().contains("volumes[0].material"), "{err}");
}

/// A point light's shadow rays end at the light: the dense slab behind it in
/// [`test_scenes::point_light`] must not darken the blob, while a directional light from the
/// same side is blocked by it.
#[test]
fn point_light_shadows_end_at_the_light() {
    let with_slab = test_scenes::point_light(40, 40);
    let mut without = with_slab.clone();
    without.volumes.truncate(1);
    // Only the blob's own pixels: the left part of the image, away from the slab.
    let tiles = [[0, 8, 14, 32]];
    let a = render_tiles(&with_slab, &fast(), &tiles, &NoProgress).expect("renders");
    let b = render_tiles(&without, &fast(), &tiles, &NoProgress).expect("renders");
    assert!(b.pixels().iter().map(|p| p.x).sum::<f32>() > 0.0, "the blob is lit");
    assert_eq!(a, b, "the slab behind the light changed the blob");

    let light_dir = |s: &mut kasumi_core::Scene| {
        s.lights = vec![kasumi_core::scene::Light::Directional { direction: Vec3::NEG_X, irradiance: Vec3::ONE }];
    };
    let (mut blocked, mut open) = (with_slab, without);
    light_dir(&mut blocked);
    light_dir(&mut open);
    let a = render_tiles(&blocked, &fast(), &tiles, &NoProgress).expect("renders");
    let b = render_tiles(&open, &fast(), &tiles, &NoProgress).expect("renders");
    let sum = |i: &kasumi_core::Image| i.pixels().iter().map(|p| p.x).sum::<f32>();
    assert!(sum(&a) < 0.5 * sum(&b), "a directional light must be shadowed by the slab");
}

#[test]
fn bvh_finds_exactly_the_boxes_a_ray_crosses() {
    let scene = test_scenes::many_boxes(3000, 16, 16);
    let boxes: Vec<Aabb> = (0..scene.volumes.len()).map(|i| scene.volume_bounds(i)).collect();
    let bvh = Bvh::build(&boxes);
    for k in 0..200 {
        let a = k as f32 * 0.731;
        let o = Vec3::new(3.0 * a.cos(), 0.5 * (a * 1.3).sin(), 3.0 * a.sin());
        let d = (Vec3::new(0.1 * (a * 2.1).cos(), 0.05 * a.sin(), 0.0) - o).normalize();
        let (t_min, t_max) = (0.5, if k % 2 == 0 { f32::INFINITY } else { 3.0 });
        let mut found = Vec::new();
        bvh.for_each_hit(o, d, t_min, t_max, |i| found.push(i));
        found.sort_unstable();
        let inv = safe_recip(d);
        let brute: Vec<u32> =
            (0..boxes.len() as u32).filter(|&i| boxes[i as usize].intersect(o, inv, t_min, t_max).is_some()).collect();
        assert_eq!(found, brute, "ray {k}");
    }
    assert!(bvh.memory_bytes() < 64 * boxes.len(), "BVH memory must be linear and small");
}

/// The stress scene of docs/reference.md: 100,000 overlapping spheres of 8³ at 160 × 120.
#[test]
#[ignore = "slow: the 100,000-box stress render (see docs/reference.md)"]
fn hundred_thousand_boxes() {
    let start = Instant::now();
    let scene = test_scenes::many_boxes(100_000, 160, 120);
    let built = start.elapsed().as_secs_f64();
    let bvh = acceleration_memory_bytes(&scene).expect("valid scene");
    // One ray a pixel, one-cell eye and shadow steps: the exact shadow split would cost
    // O(overlap²) per cell with ~12 spheres overlapping.
    let settings = ReferenceSettings { spp: 1, step: 1.0, shadow_step: Some(1.0), ..ReferenceSettings::default() };
    let start = Instant::now();
    let image = render(&scene, &settings, &NoProgress).expect("renders");
    let seconds = start.elapsed().as_secs_f64();
    let alpha = image.pixels().iter().map(|p| p.w).sum::<f32>() / image.pixels().len() as f32;
    println!(
        "100k boxes at 160×120, spp 1×1, step {}, shadow step {:?}: render {seconds:.1} s (scene built in {built:.2} s), \
         BVH {:.2} MiB, peak RSS {}, mean alpha {alpha:.3}",
        settings.step,
        settings.shadow_step,
        bvh as f64 / (1 << 20) as f64,
        peak_rss()
    );
    assert!(alpha > 0.05, "the cloud is visible");
}

fn peak_rss() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM")).map(|l| l.split_whitespace().skip(1).collect()))
        .unwrap_or_else(|| "unknown".into())
}
