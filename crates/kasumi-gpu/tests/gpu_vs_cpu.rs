//! The GPU pipeline against the CPU compositor on the same stream: FLIP mean ≤ 0.01 and
//! relL2 ≤ 1% (in practice both agree to float rounding), on the core's test scenes (through
//! the light and view passes) and on hand-made streams for the hard cases. Runs on lavapipe;
//! fails in CI without an adapter, skips elsewhere.

mod common;

use common::*;
use glam::{Quat, Vec3};
use kasumi_core::splat::{CellBasis, Compositing, Splat, SplatStream, pack_slope};

const FLIP_MAX: f64 = 0.01;
const REL_MAX: f64 = 0.01;

fn cloud_ball() -> (kasumi_core::scene::View, SplatStream) {
    let view = perspective(Vec3::new(1.5, 1.0, 3.0), 40.0, 128, 96);
    let mut s = SplatStream::default();
    ball(
        &mut s,
        16,
        0.1,
        Vec3::ZERO,
        Quat::from_euler(glam::EulerRot::XYZ, 0.3, 0.7, 0.1),
        |r| 8.0 * (1.0 - r * r),
        |_, u| Vec3::new(0.9 + 0.4 * u.x, 0.8, 0.7 + 0.3 * u.y),
    );
    sort_back_to_front(&view, &mut s);
    (view, s)
}

fn compare(name: &str, view: &kasumi_core::scene::View, stream: &SplatStream) {
    let Some(gpu) = gpu_render(view, stream, Compositing::Physical) else { return };
    let cpu = cpu_render(view, stream, Compositing::Physical);
    assert_close(name, &gpu, &cpu, FLIP_MAX, REL_MAX);
}

fn compare_scene(name: &str, scene: &kasumi_core::Scene) {
    let (view, stream) = scene_stream(scene);
    assert!(!stream.splats.is_empty(), "{name}: empty stream");
    compare(name, &view, &stream);
}

#[test]
fn test_scenes_match_the_cpu_compositor() {
    use kasumi_core::test_scenes as ts;
    let (w, h) = (96, 96);
    compare_scene("homogeneous_cube", &ts::homogeneous_cube(w, h));
    compare_scene("hg_medium", &ts::hg_medium(w, h));
    compare_scene("overlapping_spheres", &ts::overlapping_spheres(w, h));
    compare_scene("emissive_in_scattering_scene", &ts::emissive_in_scattering(w, h));
    compare_scene("point_light", &ts::point_light(w, h));
    compare_scene("phong_sphere", &ts::phong_sphere(w, h));
    compare_scene("thin_voxels", &ts::thin_voxels(w, h));
    compare_scene("asymmetric_two_lights", &ts::asymmetric_two_lights(w, h));
    compare_scene("many_boxes", &ts::many_boxes(2000, w, h));
}

#[test]
fn test_scenes_of_sub_pixel_voxels() {
    use kasumi_core::test_scenes as ts;
    // 32³ cells over 16 pixels (0.4 px a cell), 32³ over 24 px, 8³ spheres of 0.05–0.15 over
    // 40 px: all dilated to one pixel.
    compare_scene("homogeneous_cube_16px", &ts::homogeneous_cube(16, 16));
    compare_scene("asymmetric_24px", &ts::asymmetric_two_lights(24, 24));
    compare_scene("many_boxes_40px", &ts::many_boxes(2000, 40, 30));
}

/// The camera inside a medium: the cells around the eye straddle its plane and are drawn over
/// their cut box rectangles (`box_rect` on the GPU, `splat_pixel_bounds` on the CPU), those
/// beside it over part of the image only.
#[test]
fn camera_inside_the_medium() {
    let mut scene = kasumi_core::test_scenes::hg_medium(96, 72);
    let b = scene.volume_bounds(0);
    scene.camera.position = b.min + (b.max - b.min) * Vec3::new(0.4, 0.55, 0.6);
    scene.camera.target = scene.camera.position + Vec3::new(0.3, -0.1, -1.0);
    compare_scene("camera_inside", &scene);
}

#[test]
fn rotated_cloud_in_perspective() {
    let (view, stream) = cloud_ball();
    compare("rotated_cloud", &view, &stream);
}

/// Sources that vary across each splat (`Splat::slope`, up to the packed range and back to
/// none) evaluate alike on both.
#[test]
fn sloped_sources_match() {
    let (view, mut stream) = cloud_ball();
    let n = stream.splats.len() as f32;
    for (i, s) in stream.splats.iter_mut().enumerate() {
        let k = i as f32 / n;
        s.slope = pack_slope(Vec3::new(4.0 * k - 2.0, 1.5 * (7.0 * k).sin(), if i % 5 == 0 { 0.0 } else { 0.6 }));
    }
    compare("sloped_sources", &view, &stream);
}

#[test]
fn twenty_thousand_thin_splats() {
    // 20,000 splats of α = 1e-4 on the same pixels: T = (1 − 1e-4)^20000 ≈ 0.135 at the centre,
    // which fp16 accumulation cannot reach (docs/model.md §3.3).
    let view = orthographic(Vec3::new(0.0, 0.0, 2.0), 1.0, 64, 64);
    let h = 0.05;
    let sigma = -(1.0f32 - 1e-4).ln() / h;
    let bases = vec![CellBasis::from_cell_axes(glam::Mat3::from_diagonal(Vec3::splat(h)))];
    let splats = (0..20_000)
        .map(|k| Splat {
            centre: [0.0, 0.0, -0.5 + k as f32 * 5e-5],
            basis: 0,
            sigma,
            colour: [1.0, 0.8, 0.6],
            slope: 0,
        })
        .collect();
    let stream = SplatStream { bases, splats };
    let Some(gpu) = gpu_render(&view, &stream, Compositing::Physical) else { return };
    let cpu = cpu_render(&view, &stream, Compositing::Physical);
    assert_close("thin_splats", &gpu, &cpu, FLIP_MAX, REL_MAX);
    // The splats project onto the corner of pixel (31, 31), whose centre is half a pixel off
    // in x and y: its ray sees F = h·(1 − d/h)², d = 0.5 px = 1/128 world.
    let f = h * (1.0 - (1.0 / 128.0) / h).powi(2);
    let a = gpu.get(31, 31).w;
    let expected = 1.0 - (-sigma * f * 20_000.0).exp();
    assert!((a - expected).abs() < 0.01, "alpha {a}, expected {expected}");
}

#[test]
fn emissive_volume_inside_scattering_volume() {
    let view = perspective(Vec3::new(-1.0, 0.5, 3.2), 35.0, 112, 112);
    let mut s = SplatStream::default();
    ball(&mut s, 14, 0.1, Vec3::ZERO, Quat::from_rotation_y(0.4), |r| 4.0 * (1.0 - r * r), |_, _| Vec3::splat(0.5));
    ball(
        &mut s,
        8,
        0.08,
        Vec3::new(0.05, 0.0, 0.0),
        Quat::from_rotation_z(0.6),
        |_| 0.0,
        |r, _| Vec3::new(4.0, 2.0, 0.5) * (1.0 - r),
    );
    sort_back_to_front(&view, &mut s);
    compare("emissive_in_scattering", &view, &s);
}

#[test]
fn sub_pixel_voxels_keep_their_mass() {
    // Cells of 0.004 at distance ≈ 3 project to ≈ 0.23 px and are dilated to one pixel.
    let view = perspective(Vec3::new(0.0, 0.0, 3.0), 40.0, 128, 128);
    let mut s = SplatStream::default();
    ball(
        &mut s,
        24,
        0.004,
        Vec3::ZERO,
        Quat::from_rotation_x(0.5),
        |r| 50.0 * (1.0 - r * r),
        |_, u| Vec3::new(1.0, 0.6 + 0.4 * u.x, 0.5),
    );
    sort_back_to_front(&view, &mut s);
    compare("sub_pixel_voxels", &view, &s);
}

#[test]
fn chunked_draws_match_one_draw() {
    let (view, stream) = cloud_ball();
    let Some(one) = gpu_render(&view, &stream, Compositing::Physical) else { return };
    let ctx = context().expect("the shared renderer found an adapter");
    // 256 splats per draw, 1000 per submission: many draws and runs, same order.
    let mut r = kasumi_gpu::HeadlessRenderer::new(ctx).with_max_splats_per_draw(256).with_max_resident_splats(1000);
    assert!(stream.splats.len() > 2000, "the test needs several runs");
    let chunked = r.render(&view, &stream, Compositing::Physical).expect("chunked render");
    let worst =
        one.pixels().iter().zip(chunked.pixels()).map(|(a, b)| (*a - *b).abs().max_element()).fold(0.0, f32::max);
    assert!(worst <= 1e-6, "chunked differs from one draw by {worst}");
}

#[test]
fn paper_look_matches_clamped_8_bit_blending() {
    let (view, mut stream) = cloud_ball();
    // Colours above 1 exercise the clamp of the straight-alpha source; emissive splats the
    // clamped additive blend.
    for (i, s) in stream.splats.iter_mut().enumerate() {
        s.colour = (Vec3::from(s.colour) * 1.6).into();
        if i % 7 == 0 {
            s.sigma = 0.0;
            s.colour = [3.0, 1.5, 0.5];
        }
    }
    let Some(gpu) = gpu_render(&view, &stream, Compositing::Paper) else { return };
    let cpu = cpu_render(&view, &stream, Compositing::Paper);
    // The GPU rounds every blend to 8 bits (the paper's framebuffer), the CPU clamps in fp32.
    assert_close("paper_look", &gpu, &cpu, FLIP_MAX, 0.02);
}

#[test]
fn empty_stream_clears_to_transparent() {
    let view = perspective(Vec3::new(0.0, 0.0, 3.0), 40.0, 16, 8);
    let Some(img) = gpu_render(&view, &SplatStream::default(), Compositing::Physical) else { return };
    assert!(img.pixels().iter().all(|p| *p == glam::Vec4::ZERO));
}

#[test]
fn bad_frame_index_is_a_clear_error() {
    let view = perspective(Vec3::new(0.0, 0.0, 3.0), 40.0, 16, 8);
    let stream =
        SplatStream { bases: vec![CellBasis::default()], splats: vec![Splat { basis: 3, ..Splat::default() }] };
    let Some(r) = renderer() else { return };
    let err = r.lock().unwrap_or_else(std::sync::PoisonError::into_inner).render(&view, &stream, Compositing::Physical);
    let msg = err.expect_err("basis 3 of 1").to_string();
    assert!(msg.contains("splats[0].basis = 3"), "{msg}");
}

/// The 75,000-particle cloud (tens of millions of splats) streams through the device in runs
/// of [`kasumi_gpu::headless::DEFAULT_MAX_RESIDENT_SPLATS`] and chunks of the device's limits.
/// Minutes on lavapipe: `cargo test --release -p kasumi-gpu --test gpu_vs_cpu -- --ignored`.
#[test]
#[ignore = "minutes on lavapipe"]
fn seventy_five_thousand_particle_cloud_renders() {
    let (view, stream) = scene_stream(&kasumi_core::test_scenes::many_boxes(75_000, 320, 240));
    let t = std::time::Instant::now();
    let Some(img) = gpu_render(&view, &stream, Compositing::Physical) else { return };
    eprintln!("{} splats in {:.1} s", stream.splats.len(), t.elapsed().as_secs_f64());
    assert!(stream.splats.len() > kasumi_gpu::headless::DEFAULT_MAX_RESIDENT_SPLATS, "needs several runs");
    assert!(img.pixels().iter().all(|p| p.is_finite()));
    let covered = img.pixels().iter().filter(|p| p.w > 0.5).count();
    assert!(covered > img.pixels().len() / 20, "only {covered} pixels covered");
}
