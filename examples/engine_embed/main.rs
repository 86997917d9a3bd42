//! kasumi inside an engine's frame: the "engine" opens its own wgpu device (default limits, no
//! optional features), owns an `Rgba8Unorm` colour texture and a depth buffer, draws an opaque
//! quad that cuts through a cloud, and then has kasumi record the cloud into the same encoder,
//! each pixel's volume ended at the surface in that depth buffer. The result is a PNG.
//!
//! The cloud is a kasumi scene (a lumpy ball of scattering medium lit by a low sun) run through
//! the same stages the CLI and the viewer use (`kasumi_core::stages::Stages`): the first frame
//! runs the light pass and the view pass, and a camera move re-runs only the view pass.
//!
//! ```text
//! cargo run --release -p kasumi-gpu --example engine_embed [-- out.png]
//! ```

mod opaque;

use std::sync::Arc;

use glam::{Quat, UVec3, Vec3, Vec4};
use kasumi_core::pipeline::SplatSettings;
use kasumi_core::procedural;
use kasumi_core::scene::{Camera, Film, Light, Material, MaterialKind, Phase, Projection, Scene, Transform, Volume};
use kasumi_core::stages::Stages;
use kasumi_gpu::{EngineDepth, SplatRenderer, TargetDesc, clip_from_world};

/// A 32³ lumpy ball of cloud (a few sine lobes on the radius) in a 1.6-unit box at the origin,
/// lit by a low sun.
fn cloud_scene(camera: Camera, width: u32, height: u32) -> Result<Scene, kasumi_core::ModelError> {
    let grid = procedural::sample_unit(UVec3::splat(32), |u| {
        let u = u * 2.0 - 1.0;
        let lobes = 0.15 * ((5.0 * u.x).sin() * (4.0 * u.y).cos() + (6.0 * u.z).sin());
        (1.0 - u.length() + lobes).clamp(0.0, 0.4) / 0.4
    })?;
    Ok(Scene {
        grids: vec![Arc::new(grid)],
        materials: vec![Material {
            name: "cloud".into(),
            gamma: 6.0,
            kind: MaterialKind::Phase { albedo: Vec3::splat(0.9), phase: Phase::HenyeyGreenstein { g: 0.3 } },
            emission: Vec3::ZERO,
            attenuation: None,
        }],
        volumes: vec![Volume {
            name: "cloud".into(),
            grid: 0,
            material: 0,
            transform: Transform::centred(Vec3::ZERO, Vec3::splat(1.6), Quat::IDENTITY),
            density_scale: 1.0,
        }],
        lights: vec![Light::Directional {
            direction: Vec3::new(0.5, -0.6, -0.4).normalize(),
            irradiance: Vec3::new(6.0, 5.8, 5.4),
        }],
        ambient: Vec3::new(0.15, 0.2, 0.3),
        background: Vec3::ZERO,
        camera,
        film: Film { width, height, exposure: 0.0, view: Default::default() },
    })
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
    // The engine keeps one `Stages` for the life of the scene. A first look from further round
    // runs both passes; the real camera then re-runs only the view pass (the shadow buffers do
    // not depend on the camera).
    let settings = SplatSettings::default();
    let mut scene = cloud_scene(camera, width, height)?;
    let mut stages = Stages::new();
    scene.camera.position = Vec3::new(-2.0, 0.8, 2.2);
    let first = stages.update(&scene, [width, height], &settings, false)?;
    scene.camera = camera;
    let moved = stages.update(&scene, [width, height], &settings, false)?;
    println!(
        "first frame: light pass {}, view pass {}; after the camera move: light pass {}, view pass {}",
        first.light_pass, first.view, moved.light_pass, moved.view
    );
    let (stream_view, stream) = stages.stream().ok_or("the stages drew no view")?;
    debug_assert_eq!(stream_view.position, view.position);
    kasumi.prepare(&device, &queue, &view, Some(EngineDepth { view: &depth_view, clip_from_world: clip }), stream)?;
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
    image::save_buffer(
        &out,
        &image.to_display8(kasumi_core::ToneMap { background: sky, ..Default::default() }),
        width,
        height,
        image::ColorType::Rgb8,
    )?;
    println!("wrote {out}");
    Ok(())
}
