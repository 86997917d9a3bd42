//! Tiled headless rendering: small tiles give the untiled image (bit for bit) and the CPU
//! compositor's, on films that are not a multiple of the tile and with splats straddling tile
//! corners; films wider than the device's largest texture render; and allocations that cannot
//! succeed, or a destroyed device, come back as error values, not panics. Runs on lavapipe;
//! fails in CI without an adapter, skips elsewhere.

mod common;

use common::*;
use glam::{Mat3, Quat, Vec2, Vec3};
use kasumi_core::Image;
use kasumi_core::metrics::rel_l2;
use kasumi_core::scene::View;
use kasumi_core::splat::{CellBasis, Compositing, Splat, SplatStream};
use kasumi_gpu::error::checked;
use kasumi_gpu::{GpuError, HeadlessRenderer};

const FLIP_MAX: f64 = 0.01;
const REL_MAX: f64 = 0.01;
/// Tiled against untiled: the same pixels (in practice bit for bit).
const TILED_REL_MAX: f64 = 1e-6;

fn renderer_with_tile(side: u32) -> Option<HeadlessRenderer> {
    context().map(|c| HeadlessRenderer::new(c).with_max_tile(side))
}

fn max_diff(a: &Image, b: &Image) -> f32 {
    a.pixels().iter().zip(b.pixels()).map(|(a, b)| (*a - *b).abs().max_element()).fold(0.0, f32::max)
}

fn assert_same(name: &str, tiled: &Image, untiled: &Image) {
    assert_eq!((tiled.width(), tiled.height()), (untiled.width(), untiled.height()));
    let rel = rel_l2(tiled, untiled).expect("rel_l2");
    let worst = max_diff(tiled, untiled);
    eprintln!("{name}: tiled vs untiled relL2 {rel:.3e}, max difference {worst:e}");
    assert!(rel <= TILED_REL_MAX, "{name}: tiled differs from untiled by relL2 {rel:e} (max {worst:e})");
}

/// The point at `depth` in front of the image plane that `view` projects onto `pixel`.
fn at_pixel(view: &View, pixel: Vec2, depth: f32) -> Vec3 {
    let n = Vec2::new(2.0 * pixel.x / view.width as f32 - 1.0, 1.0 - 2.0 * pixel.y / view.height as f32);
    let (sx, sy) = (n.x * view.half_extent * view.aspect(), n.y * view.half_extent);
    if view.orthographic {
        view.position + depth * view.forward + sx * view.right + sy * view.up
    } else {
        view.position + depth * (view.forward + sx * view.right + sy * view.up)
    }
}

/// A rotated cloud of ≈ 2,100 splats of ≈ 3 px, an emissive core, and two faint splats
/// straddling the eye plane: one around the eye's axis (drawn over the whole image, so into
/// every tile) and one beside it (drawn over the tiles of the image's right part).
fn cloud(width: u32, height: u32) -> (View, SplatStream) {
    let view = perspective(Vec3::new(1.5, 1.0, 3.0), 40.0, width, height);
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
    ball(
        &mut s,
        6,
        0.06,
        Vec3::new(0.1, 0.05, 0.3),
        Quat::from_rotation_z(0.5),
        |_| 0.0,
        |r, _| Vec3::new(3.0, 1.5, 0.5) * (1.0 - r),
    );
    let basis = s.bases.len() as u32;
    s.bases.push(CellBasis::from_cell_axes(Mat3::from_diagonal(Vec3::splat(0.3))));
    let centre = view.position + 0.15 * view.forward;
    s.splats.push(Splat { centre: centre.into(), basis, sigma: 0.05, colour: [0.3, 0.4, 0.5], slope: 0 });
    let beside = centre + 0.4 * view.right;
    s.splats.push(Splat { centre: beside.into(), basis, sigma: 0.08, colour: [0.5, 0.3, 0.2], slope: 0 });
    sort_back_to_front(&view, &mut s);
    (view, s)
}

#[test]
fn small_tiles_match_the_untiled_render_and_the_cpu_compositor() {
    // 101×77 in tiles of 16: 7×5 tiles, the last column 5 px wide and the last row 13 px tall.
    let (view, stream) = cloud(101, 77);
    let Some(untiled) = gpu_render(&view, &stream, Compositing::Physical) else { return };
    let Some(r) = renderer_with_tile(16) else { return };
    // 300 splats a submission: each tile's share of the stream goes in several runs.
    let mut r = r.with_max_resident_splats(300);
    assert_eq!(r.tile_size(101, 77), [16, 16]);
    assert!(stream.splats.len() > 2000);
    let tiled = r.render(&view, &stream, Compositing::Physical).expect("tiled render");
    assert_same("cloud 101×77", &tiled, &untiled);
    let cpu = cpu_render(&view, &stream, Compositing::Physical);
    assert_close("tiled_cloud", &tiled, &cpu, FLIP_MAX, REL_MAX);

    // The 8-bit paper target reads back through the same tiles.
    let untiled = gpu_render(&view, &stream, Compositing::Paper).expect("an adapter, as above");
    let tiled = r.render(&view, &stream, Compositing::Paper).expect("tiled paper render");
    assert_same("cloud 101×77, paper", &tiled, &untiled);
}

#[test]
fn splats_straddling_tile_corners() {
    // Orthographic, 24 px a world unit, tiles of 16: splats centred on the corners where four
    // tiles meet, of several sizes (one dilated from 0.24 px), rotated, one emissive.
    let view = orthographic(Vec3::new(0.3, 0.2, 3.0), 2.0, 64, 48);
    let mut s = SplatStream::default();
    let shapes = [(0.3, 0.7), (0.15, 1.9), (0.01, 0.4), (0.05, 2.6)];
    for (cell, angle) in shapes {
        let axes = Mat3::from_quat(Quat::from_euler(glam::EulerRot::XYZ, angle, 0.6 * angle, 0.3)) * cell;
        s.bases.push(CellBasis::from_cell_axes(axes));
    }
    let corners = [(16.0, 16.0), (32.0, 32.0), (48.0, 16.0), (32.0, 16.0), (16.0, 32.0), (48.0, 32.0)];
    for (k, &(x, y)) in corners.iter().enumerate() {
        let basis = (k % shapes.len()) as u32;
        let centre = at_pixel(&view, Vec2::new(x, y), 2.0 + 0.1 * k as f32);
        let (sigma, colour) = if k == 4 { (0.0, [2.0, 1.0, 0.5]) } else { (6.0, [0.9, 0.7 + 0.05 * k as f32, 0.5]) };
        s.splats.push(Splat { centre: centre.into(), basis, sigma, colour, slope: 0 });
    }
    sort_back_to_front(&view, &mut s);
    let Some(untiled) = gpu_render(&view, &s, Compositing::Physical) else { return };
    let Some(mut r) = renderer_with_tile(16) else { return };
    let tiled = r.render(&view, &s, Compositing::Physical).expect("tiled render");
    assert_same("corners 64×48", &tiled, &untiled);
    // Every corner splat drew into all four tiles around it.
    for &(x, y) in &corners {
        let (x, y) = (x as u32, y as u32);
        for (px, py) in [(x - 1, y - 1), (x, y - 1), (x - 1, y), (x, y)] {
            assert!(tiled.get(px, py).w > 0.0 || tiled.get(px, py).x > 0.0, "nothing at ({px}, {py})");
        }
    }
    let cpu = cpu_render(&view, &s, Compositing::Physical);
    assert_close("tiled_corners", &tiled, &cpu, FLIP_MAX, REL_MAX);
}

#[test]
fn film_wider_than_the_largest_texture() {
    // A strip one pixel wider than the device's largest texture (16384 on lavapipe), 3 px tall:
    // with no tile cap it splits at the device's limit, into 16384 + 1 columns.
    let Some(r) = renderer_with_tile(u32::MAX) else { return };
    let mut r = r;
    let limit = r.context().device.limits().max_texture_dimension_2d;
    if limit > 1 << 16 {
        eprintln!("skipping: the device's largest texture, {limit}, makes the strip too long");
        return;
    }
    let (width, height) = (limit + 1, 3);
    assert_eq!(r.tile_size(width, height), [limit, height]);
    // 100 px a world unit.
    let view = orthographic(Vec3::new(0.0, 0.0, 3.0), 0.03, width, height);
    let mut s = SplatStream::default();
    let axes = Mat3::from_quat(Quat::from_rotation_z(0.4)) * 0.02;
    s.bases.push(CellBasis::from_cell_axes(axes));
    // A splat every 40 px, one on the seam between the tiles and one on the last column.
    let xs = (0..width / 40).map(|i| i as f32 * 40.0 + 20.0).chain([limit as f32, width as f32 - 0.5]);
    for (k, x) in xs.enumerate() {
        let centre = at_pixel(&view, Vec2::new(x, 1.5), 2.0);
        let colour = [0.5 + 0.5 * (k % 3) as f32 / 2.0, 0.8, 0.6];
        s.splats.push(Splat { centre: centre.into(), basis: 0, sigma: 20.0, colour, slope: 0 });
    }
    let t = std::time::Instant::now();
    let wide = r.render(&view, &s, Compositing::Physical).expect("a film wider than the largest texture");
    eprintln!("{width}×{height} in {:.2} s", t.elapsed().as_secs_f64());
    assert!(wide.get(limit - 1, 1).w > 0.1 && wide.get(limit, 1).w > 0.1, "the seam splat is cut");
    assert!(wide.get(width - 1, 1).w > 0.1, "the last column is empty");
    // The default tiles (4096) give the same image.
    let default = gpu_render(&view, &s, Compositing::Physical).expect("an adapter, as above");
    assert_same("strip, device-limit tiles vs 4096", &wide, &default);
    let cpu = cpu_render(&view, &s, Compositing::Physical);
    assert_close("wide_strip", &wide, &cpu, FLIP_MAX, REL_MAX);
}

#[test]
fn an_8192_square_film_renders_in_default_tiles() {
    // 4 tiles of 4096²; the whole film in one tile would be a 1 GiB target and 1 GiB readback.
    let Some(mut r) = renderer_with_tile(kasumi_gpu::DEFAULT_MAX_TILE) else { return };
    let side = 8192;
    assert_eq!(r.tile_size(side, side), [4096, 4096]);
    let view = perspective(Vec3::new(0.0, 0.0, 3.0), 40.0, side, side);
    let mut s = SplatStream::default();
    // 4³ cells of 0.1 (≈ 330 px each) around the centre, where the four tiles meet.
    ball(&mut s, 4, 0.1, Vec3::ZERO, Quat::from_rotation_y(0.5), |_| 3.0, |_, u| Vec3::new(0.8, 0.6 + 0.2 * u.x, 0.4));
    sort_back_to_front(&view, &mut s);
    let t = std::time::Instant::now();
    let gpu = r.render(&view, &s, Compositing::Physical).expect("8192² render");
    eprintln!("8192² on the GPU in {:.2} s", t.elapsed().as_secs_f64());
    // Frees the device's tile before the CPU image is made.
    drop(r);
    let centre = gpu.get(side / 2, side / 2);
    assert!(centre.w > 0.5 && gpu.pixels().iter().all(|p| p.is_finite()), "centre {centre}");
    let cpu = cpu_render(&view, &s, Compositing::Physical);
    let rel = rel_l2(&gpu, &cpu).expect("rel_l2");
    eprintln!("8192²: relL2 {rel:.3e} against the CPU compositor, max difference {:e}", max_diff(&gpu, &cpu));
    assert!(rel <= REL_MAX, "relL2 {rel}");
}

#[test]
fn a_buffer_beyond_the_device_limit_is_an_error_value() {
    let Some(ctx) = context() else { return };
    let desc = wgpu::BufferDescriptor {
        label: Some("too large"),
        size: ctx.device.limits().max_buffer_size.saturating_add(1),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    };
    // Through kasumi's error scopes, as every allocation of the renderer.
    let caught =
        checked(&ctx.device, || "asking for one byte past max_buffer_size".into(), || ctx.device.create_buffer(&desc));
    match caught {
        Err(e @ GpuError::Validation { .. }) => {
            let msg = e.to_string();
            eprintln!("{msg}");
            assert!(msg.contains("one byte past max_buffer_size") && msg.contains("maximum buffer size"), "{msg}");
        }
        Err(e) => panic!("expected a validation error, got {e}"),
        Ok(_) => panic!("a buffer past max_buffer_size was created"),
    }
    // Outside any scope wgpu's default handler would panic; the context's records it.
    drop(ctx.device.create_buffer(&desc));
    match ctx.take_uncaptured_error() {
        Some(GpuError::Validation { detail, .. }) => assert!(detail.contains("maximum buffer size"), "{detail}"),
        other => panic!("expected the recorded validation error, got {other:?}"),
    }
    assert!(ctx.take_uncaptured_error().is_none(), "taken once");
}

#[test]
fn a_target_the_device_cannot_allocate_is_an_error_value() {
    // A 12000² Rgba32Float target (2.1 GiB) in one piece, as the renderer allocated before
    // tiling: lavapipe refuses allocations over 2 GiB at once, which panicked in wgpu's default
    // error handler. The renderer's tiles never ask for that much (their readback, at least as
    // large, is capped by max_buffer_size), so the tile target's allocation is made directly,
    // through the same error scope. A device with the memory allocates it.
    let Some(ctx) = context() else { return };
    let lavapipe = ctx.adapter_info().name.contains("llvmpipe");
    let side = 12_000;
    let allocated = checked(
        &ctx.device,
        || format!("allocating a {side}×{side} tile target"),
        || {
            kasumi_gpu::render_target(
                &ctx.device,
                "too large",
                [side, side],
                wgpu::TextureFormat::Rgba32Float,
                wgpu::TextureUsages::COPY_SRC,
            )
        },
    );
    match allocated {
        Err(e @ GpuError::OutOfMemory { .. }) => {
            let msg = e.to_string();
            eprintln!("{msg}");
            assert!(msg.contains("12000×12000 tile target") && msg.contains("create_texture"), "{msg}");
        }
        Err(e) => panic!("expected out of memory, got {e}"),
        Ok(_) if lavapipe => panic!("lavapipe allocated 2.1 GiB in one piece; this test needs a new provocation"),
        Ok(_) => eprintln!("the device had the memory for a {side}² target"),
    }
    assert!(ctx.take_uncaptured_error().is_none(), "the error was caught in its scope");
    // The device still renders, and a 12000² film renders in tiles.
    let mut r = HeadlessRenderer::new(ctx);
    let (view, stream) = cloud(40, 30);
    let img = r.render(&view, &stream, Compositing::Physical).expect("a small render after the failure");
    assert_close("after_oom", &img, &cpu_render(&view, &stream, Compositing::Physical), FLIP_MAX, REL_MAX);
    assert_eq!(r.tile_size(side, side), [4096, 4096]);
}

/// What tiling costs: a 4096² film of a small scene (`many_boxes(300)`, through the light and
/// view passes) in one tile and in tiles of 2048, 1024 and 512, interleaved rounds, medians of
/// the render (upload, draw, readback). Numbers in docs/gpu.md; seconds on lavapipe:
/// `cargo test --release -p kasumi-gpu --test tiles -- --ignored --nocapture tiling_cost`.
#[test]
#[ignore = "a measurement: tens of seconds on lavapipe"]
fn tiling_cost_at_4096() {
    let side = 4096;
    let (view, stream) = scene_stream(&kasumi_core::test_scenes::many_boxes(300, side, side));
    let Some(ctx) = context() else { return };
    let mut r = HeadlessRenderer::new(ctx);
    let sides = [4096, 2048, 1024, 512];
    let mut seconds = vec![Vec::new(); sides.len()];
    let mut reference: Option<Image> = None;
    for _round in 0..3 {
        for (i, &tile) in sides.iter().enumerate() {
            r = r.with_max_tile(tile);
            let t = std::time::Instant::now();
            let img = r.render(&view, &stream, Compositing::Physical).expect("render");
            seconds[i].push(t.elapsed().as_secs_f64());
            match &reference {
                Some(one) => assert_eq!(max_diff(&img, one), 0.0, "tiles of {tile} differ"),
                None => reference = Some(img),
            }
        }
    }
    eprintln!("{side}² film, {} splats", stream.splats.len());
    for (tile, mut s) in sides.into_iter().zip(seconds) {
        s.sort_by(f64::total_cmp);
        let tiles = side.div_ceil(tile).pow(2);
        eprintln!("tile {tile}: {tiles} tiles, median {:.3} s (runs {s:.3?})", s[s.len() / 2]);
    }
}

#[test]
fn a_destroyed_device_is_an_error_value() {
    let Some(ctx) = context() else { return };
    ctx.device.destroy();
    let mut r = HeadlessRenderer::new(ctx);
    let (view, stream) = cloud(16, 8);
    // wgpu announces the loss later (at a poll), so the first failure may be the destroyed
    // device's invalid buffers; either way an error, not a panic.
    match r.render(&view, &stream, Compositing::Physical) {
        Err(e @ (GpuError::DeviceLost { .. } | GpuError::Validation { .. })) => eprintln!("{e}"),
        Err(e) => panic!("expected a lost device or invalid resources, got {e}"),
        Ok(_) => panic!("rendered on a destroyed device"),
    }
}
