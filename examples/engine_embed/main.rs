//! kasumi inside an engine's frame: the "engine" opens its own wgpu device (default limits, no
//! optional features), owns an `Rgba8Unorm` colour texture and a depth buffer, draws an opaque
//! quad that cuts through a cloud, and then has kasumi record the cloud into the same encoder,
//! each pixel's volume ended at the surface in that depth buffer. The result is a PNG.
//!
//! ```text
//! cargo run --release -p kasumi-gpu --example engine_embed [-- out.png]
//! ```

mod opaque;

use glam::{Mat3, Vec3, Vec4};
use kasumi_core::scene::{Camera, Projection};
use kasumi_core::splat::{Splat, SplatFrame, SplatStream};
use kasumi_gpu::{EngineDepth, SplatRenderer, TargetDesc, clip_from_world};

/// A 32³ ball of cloud, brighter on top, sorted back to front for a camera at `eye`.
fn cloud(eye: Vec3, forward: Vec3) -> SplatStream {
    let n = 32;
    let cell = 1.6 / n as f32;
    let mut splats = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let u = (Vec3::new(i as f32, j as f32, k as f32) + 0.5) / n as f32 * 2.0 - 1.0;
                let r = u.length();
                // A lumpy ball: a few sine lobes on the radius.
                let lobes = 0.15 * ((5.0 * u.x).sin() * (4.0 * u.y).cos() + (6.0 * u.z).sin());
                let density = (1.0 - r + lobes).clamp(0.0, 0.4) / 0.4;
                if density <= 0.0 {
                    continue;
                }
                let light = 0.25 + 0.75 * (0.5 + 0.5 * u.y).powi(2);
                splats.push(Splat {
                    centre: (u * 0.8).into(),
                    frame: 0,
                    sigma: 6.0 * density,
                    colour: (Vec3::new(1.0, 0.97, 0.92) * light).into(),
                });
            }
        }
    }
    let depth = |s: &Splat| (Vec3::from(s.centre) - eye).dot(forward);
    splats.sort_by(|a, b| depth(b).total_cmp(&depth(a)));
    SplatStream { frames: vec![SplatFrame::from_cell_axes(Mat3::from_diagonal(Vec3::splat(cell)))], splats }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "engine_embed.png".into());
    let (width, height) = (480, 320);

    // The engine's device: nothing kasumi-specific requested.
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))?;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default()))?;
    println!("engine adapter: {} ({:?})", adapter.get_info().name, adapter.get_info().backend);

    // One camera shared by the engine and kasumi: the engine's projection is `clip`.
    let camera = Camera {
        position: Vec3::new(0.6, 0.4, 3.0),
        target: Vec3::ZERO,
        up: Vec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
    };
    let view = camera.view(width, height);
    let clip = clip_from_world(&view, 0.1, 100.0);

    // The engine's frame: its target, its depth buffer, an opaque slab cutting through the
    // cloud's right part (behind the cloud's front, in front of its back).
    let format = wgpu::TextureFormat::Rgba8Unorm;
    let colour = opaque::target(&device, width, height, format);
    let depth = opaque::target(&device, width, height, opaque::DEPTH_FORMAT);
    let colour_view = colour.create_view(&wgpu::TextureViewDescriptor::default());
    let depth_view = depth.create_view(&wgpu::TextureViewDescriptor::default());
    let slab = opaque::OpaqueQuad::new(
        &device,
        format,
        clip,
        [Vec3::new(0.1, -1.2, 0.3), Vec3::new(1.5, -1.2, -0.2), Vec3::new(0.1, 1.2, 0.3), Vec3::new(1.5, 1.2, -0.2)],
        Vec4::new(0.15, 0.35, 0.2, 1.0),
    );

    // kasumi, told the engine's target format and blend, and given its depth buffer.
    let desc = TargetDesc { format, blend: wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING, engine_depth: true };
    let mut kasumi = SplatRenderer::new(&device, &desc);
    let stream = cloud(view.position, view.forward);
    kasumi.prepare(&device, &queue, &view, Some(EngineDepth { view: &depth_view, clip_from_world: clip }), &stream)?;
    println!(
        "{} splats in {} draw(s)",
        stream.splats.len(),
        stream.splats.len().div_ceil(kasumi.splats_per_draw() as usize)
    );

    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("engine frame") });
    slab.record(&mut encoder, &colour_view, &depth_view);
    kasumi.record(&mut encoder, &colour_view);
    queue.submit([encoder.finish()]);

    // The target holds premultiplied radiance: the cloud over the slab, alpha 1 − T elsewhere.
    let image = kasumi_gpu::headless::read_back(&device, &queue, &colour, format)?;
    let sky = Vec3::new(0.35, 0.5, 0.8);
    image::save_buffer(&out, &image.to_srgb8(sky, 0.0), width, height, image::ColorType::Rgb8)?;
    println!("wrote {out}");
    Ok(())
}
