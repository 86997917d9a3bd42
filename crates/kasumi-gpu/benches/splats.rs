//! Splats per second: kasumi's pipeline vs a raw instanced-quad draw of the same count and
//! pixel rectangles on the same adapter (`shaders/raw_quad.wgsl`), and the CPU compositor vs the
//! GPU on a test scene. Both GPU draws are timed from encoding to the finished submission with
//! the stream already on the device, into the same `Rgba32Float` target with the same blend.
//!
//! ```text
//! cargo bench --workspace --bench splats
//! ```

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::{Mat3, Vec3};
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::scene::{Camera, Projection, View};
use kasumi_core::splat::{CellBasis, Compositing, Splat, SplatStream};
use kasumi_core::view_pass::ViewPass;
use kasumi_core::{Image, test_scenes};
use kasumi_gpu::{
    AdapterRequest, GpuContext, HeadlessRenderer, ShaderPipeline, SplatRenderer, TargetDesc, colour_pass,
    splat_polygon, splat_quad_bounds,
};
use wgpu::util::DeviceExt;

const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

/// `count` splats of cells `cell_px` pixels wide scattered over a 512² orthographic view; axis
/// aligned, or each in one of 64 random rotations (as the cloud's particles).
fn stream(count: usize, cell_px: f32, rotated: bool) -> (View, SplatStream) {
    let view = Camera {
        position: Vec3::new(0.0, 0.0, 3.0),
        target: Vec3::ZERO,
        up: Vec3::Y,
        projection: Projection::Orthographic { height: 2.0 },
    }
    .view(512, 512);
    let h = cell_px * 2.0 / 512.0;
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut unit = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let cell = Mat3::from_diagonal(Vec3::splat(h));
    let bases: Vec<CellBasis> = if rotated {
        (0..64)
            .map(|_| {
                let axis = Vec3::new(unit(), unit(), unit()).normalize_or(Vec3::X);
                CellBasis::from_cell_axes(Mat3::from_axis_angle(axis, unit() * std::f32::consts::PI) * cell)
            })
            .collect()
    } else {
        vec![CellBasis::from_cell_axes(cell)]
    };
    let mut splats: Vec<Splat> = (0..count as u32)
        .map(|i| Splat {
            centre: [unit() * 0.9, unit() * 0.9, unit()],
            basis: i % bases.len() as u32,
            sigma: 2.0 / h,
            colour: [0.8, 0.7, 0.6],
            slope: 0,
        })
        .collect();
    splats.sort_by(|a, b| a.centre[2].total_cmp(&b.centre[2]));
    (view, SplatStream { bases, splats })
}

/// Pixels a frame draws: the areas of kasumi's polygons and of the raw quads' rectangles.
fn covered_pixels(view: &View, stream: &SplatStream) -> (f64, f64) {
    stream.splats.iter().fold((0.0, 0.0), |(polygons, rects), s| {
        let basis = &stream.bases[s.basis as usize];
        let area = splat_polygon(view, basis, s)
            .map_or(0.0, |p| (0..6).map(|i| f64::from(p[i].perp_dot(p[(i + 1) % 6]))).sum::<f64>().abs() / 2.0);
        let rect = splat_quad_bounds(view, basis, s).map_or(0.0, |[x0, y0, x1, y1]| f64::from((x1 - x0) * (y1 - y0)));
        (polygons + area, rects + rect)
    })
}

fn target(device: &wgpu::Device, view: &View) -> wgpu::TextureView {
    device
        .create_texture(&wgpu::TextureDescriptor {
            label: Some("bench target"),
            size: wgpu::Extent3d { width: view.width, height: view.height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
        .create_view(&wgpu::TextureViewDescriptor::default())
}

/// The baseline: the same instances as bare rectangles.
struct RawQuads {
    pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
    count: u32,
}

impl RawQuads {
    fn new(device: &wgpu::Device, view: &View, stream: &SplatStream) -> Self {
        let rects: Vec<[f32; 4]> = stream
            .splats
            .iter()
            .map(|s| {
                splat_quad_bounds(view, &stream.bases[s.basis as usize], s).map_or([0.0; 4], |b| b.map(|v| v as f32))
            })
            .collect();
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("raw quad"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../shaders/raw_quad.wgsl").into()),
        });
        let pipeline = ShaderPipeline {
            label: "raw quad",
            module: &module,
            layout: None,
            fragment_entry: "fs_main",
            topology: wgpu::PrimitiveTopology::TriangleStrip,
            target: wgpu::ColorTargetState {
                format: FORMAT,
                blend: Some(wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING),
                write_mask: wgpu::ColorWrites::ALL,
            },
            depth_stencil: None,
        }
        .create(device);
        let size = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("raw quad size"),
            contents: bytemuck::cast_slice(&[view.width as f32, view.height as f32, 0.0, 0.0]),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let rects = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("raw quad rects"),
            contents: bytemuck::cast_slice(&rects),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raw quad"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: size.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: rects.as_entire_binding() },
            ],
        });
        Self { pipeline, bind_group, count: stream.splats.len() as u32 }
    }

    fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.draw(0..4, 0..self.count);
    }
}

/// Encodes one pass over `target` with `draw`, submits it and waits for the device.
fn run_pass(ctx: &GpuContext, target: &wgpu::TextureView, draw: impl FnOnce(&mut wgpu::RenderPass<'_>)) {
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
    {
        let mut pass = colour_pass(&mut encoder, "bench", target, wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT));
        draw(&mut pass);
    }
    ctx.queue.submit([encoder.finish()]);
    ctx.device.poll(wgpu::PollType::wait_indefinitely()).expect("device poll");
}

fn pipelines(c: &mut Criterion) {
    let ctx = match GpuContext::new(&AdapterRequest::from_env()) {
        Ok(ctx) => ctx,
        Err(e) => {
            eprintln!("skipping the GPU benchmarks: {e}");
            return;
        }
    };
    eprintln!("adapter: {}", ctx.adapter_name());
    for (count, cell_px, rotated) in [(100_000usize, 1.0f32, false), (20_000, 6.0, false), (20_000, 6.0, true)] {
        let (view, stream) = stream(count, cell_px, rotated);
        let (polygons, rects) = covered_pixels(&view, &stream);
        let rotation = if rotated { ", rotated" } else { "" };
        eprintln!(
            "{count} splats, {cell_px}-px cells{rotation}: kasumi draws {polygons:.0} px, raw quads {rects:.0} px"
        );
        let target = target(&ctx.device, &view);
        let mut kasumi = SplatRenderer::new(&ctx.device, &TargetDesc::for_compositing(Compositing::Physical));
        kasumi.prepare(&ctx.device, &ctx.queue, &view, None, &stream).expect("prepare");
        let raw = RawQuads::new(&ctx.device, &view, &stream);
        let mut g =
            c.benchmark_group(format!("splats_{count}_cell_{cell_px}px{}", if rotated { "_rotated" } else { "" }));
        g.throughput(Throughput::Elements(count as u64))
            .sample_size(10)
            .warm_up_time(Duration::from_secs(1))
            .measurement_time(Duration::from_secs(4));
        g.bench_function("kasumi", |b| b.iter(|| run_pass(&ctx, &target, |p| kasumi.draw(p))));
        g.bench_function("raw_quad", |b| b.iter(|| run_pass(&ctx, &target, |p| raw.draw(p))));
        g.finish();
    }
    cpu_vs_gpu(c, ctx);
}

/// The whole compositing step of `kasumi render` on a test scene: CPU compositor vs the GPU
/// (upload, draw and readback).
fn cpu_vs_gpu(c: &mut Criterion, ctx: GpuContext) {
    let scene = test_scenes::many_boxes(400, 320, 240);
    let mut lit = LitScene::new(&scene);
    light_pass::run(&scene, &LightPassSettings::default(), &mut lit).expect("light pass");
    let view = scene.view();
    let mut stream = SplatStream::default();
    ViewPass::new().run(&scene, &lit, &view, &mut stream);
    let mut gpu = HeadlessRenderer::new(ctx);
    let mut cpu = CpuCompositor::default();
    let mut image = Image::new(view.width, view.height);
    let mut g = c.benchmark_group(format!("composite_many_boxes_400_{}_splats", stream.splats.len()));
    g.throughput(Throughput::Elements(stream.splats.len() as u64))
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(10));
    g.bench_function("cpu", |b| b.iter(|| cpu.composite(&view, &stream, Compositing::Physical, black_box(&mut image))));
    g.bench_function("gpu", |b| {
        b.iter(|| black_box(gpu.render(&view, &stream, Compositing::Physical).expect("render")))
    });
    g.finish();
}

criterion_group!(benches, pipelines);
criterion_main!(benches);
