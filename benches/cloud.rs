//! The splat pipeline end to end on a reduced cumulus: `assets/cloud.ron` with 301 of its
//! 75,290 particles and 8³ templates (the framing, light and generator otherwise the paper's)
//! at 250×212, half the Table 1 size. Three measurements:
//!
//! - `stream`: [`pipeline::splat_stream`] alone (validation, level of detail, light pass, view
//!   pass and sort): the stages before a compositor;
//! - `end_to_end_cpu`: that plus the CPU compositor;
//! - `end_to_end_gpu`: that plus kasumi-gpu's headless compositor (upload, draw, readback),
//!   when a wgpu adapter exists (lavapipe on the development machine); skipped with the reason
//!   printed otherwise.
//!
//! ```text
//! cargo bench --workspace --bench cloud
//! ```
//!
//! And on the whole paper's cloud (75,290 particles on 16³ templates, 500×424), merged into one
//! grid of 128 cells as the viewer draws it (docs/lod.md §5):
//!
//! - `cloud_75k_merged/merge`: `merge::merge_instances` alone;
//! - `cloud_75k_merged/stream`: merge, level of detail, light pass, view pass and culling.
//!
//! And the compositor alone on that cloud at its defaults (`cloud_75k/composite_cpu`): the
//! automatic merge's grid of about 8 M splats narrower than a pixel, one cell basis, at
//! 500×424, where it is the render's largest stage; its throughput is splats.
//!
//! And the camera inside a medium (`assets/haze.ron`, 128³ cells at 320×240) against the same
//! haze seen from outside, end to end with each compositor (`haze_128/{inside,outside}_{cpu,gpu}`).
//!
//! docs/benchmarks.md has the measured numbers and the error of the same images against the
//! reference.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::Vec3;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::merge::{MergeSettings, auto_merge, merge_instances};
use kasumi_core::pipeline::{self, SplatSettings};
use kasumi_core::{Image, Scene};
use kasumi_gpu::{AdapterRequest, GpuContext, HeadlessRenderer};
use kasumi_scenes::generator::Generator;

/// The paper's cloud with a 250th of its particles and 8³ templates, at 250×212.
fn reduced_cloud() -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/cloud.ron");
    let mut file = kasumi_scenes::file::read(&path).expect("assets/cloud.ron reads");
    for g in &mut file.generators {
        if let Generator::Cloud(p) = g {
            p.particles = (p.particles / 250).max(1);
            p.template_resolution = p.template_resolution.min(8);
        }
    }
    let mut scene = file.build(&path).expect("assets/cloud.ron builds");
    (scene.film.width, scene.film.height) = (250, 212);
    scene
}

/// One end-to-end frame of `scene`: the stream, then the CPU compositor.
fn frame_cpu(scene: &Scene, settings: &SplatSettings, compositor: &mut CpuCompositor) -> Image {
    let pipeline::StreamReport { view, stream, .. } = pipeline::splat_stream(scene, settings).expect("renders");
    let mut image = Image::new(view.width, view.height);
    compositor.composite(&view, &stream, settings.compositing, &mut image);
    image
}

/// One end-to-end frame of `scene`: the stream, then kasumi-gpu's headless compositor.
fn frame_gpu(scene: &Scene, settings: &SplatSettings, renderer: &mut HeadlessRenderer) -> Image {
    let pipeline::StreamReport { view, stream, .. } = pipeline::splat_stream(scene, settings).expect("renders");
    renderer.render(&view, &stream, settings.compositing).expect("composites")
}

fn cloud(c: &mut Criterion) {
    let scene = reduced_cloud();
    let settings = SplatSettings::default();
    let mut group = c.benchmark_group("cloud_301");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(10));
    group.bench_function("stream", |b| {
        b.iter(|| black_box(pipeline::splat_stream(&scene, &settings).expect("renders")));
    });
    group.bench_function("end_to_end_cpu", |b| {
        let mut compositor = CpuCompositor::new(settings.tile);
        b.iter(|| black_box(frame_cpu(&scene, &settings, &mut compositor)));
    });
    match GpuContext::new(&AdapterRequest::from_env()) {
        Ok(gpu) => {
            let mut renderer = HeadlessRenderer::new(gpu);
            group.bench_function("end_to_end_gpu", |b| {
                b.iter(|| black_box(frame_gpu(&scene, &settings, &mut renderer)));
            });
        }
        Err(e) => eprintln!("cloud_301/end_to_end_gpu skipped: {e}"),
    }
    group.finish();
}

fn merged(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/cloud.ron");
    let scene = kasumi_scenes::file::load(&path).expect("assets/cloud.ron builds");
    let merge = MergeSettings::with_cells(128);
    let settings = SplatSettings { merge: Some(merge), ..SplatSettings::default() };
    let mut group = c.benchmark_group("cloud_75k_merged");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(10));
    group.bench_function("merge", |b| b.iter(|| black_box(merge_instances(&scene, &merge).expect("merges"))));
    group.bench_function("stream", |b| {
        b.iter(|| black_box(pipeline::splat_stream(&scene, &settings).expect("renders")));
    });
    group.finish();
}

fn paper_cloud(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/cloud.ron");
    let scene = kasumi_scenes::file::load(&path).expect("assets/cloud.ron builds");
    let merge = auto_merge(&scene, [scene.film.width, scene.film.height]);
    let settings = SplatSettings { merge, ..SplatSettings::default() };
    let pipeline::StreamReport { view, stream, .. } = pipeline::splat_stream(&scene, &settings).expect("renders");
    let mut group = c.benchmark_group("cloud_75k");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(20));
    group.throughput(Throughput::Elements(stream.splats.len() as u64));
    let mut compositor = CpuCompositor::new(settings.tile);
    let mut image = Image::new(view.width, view.height);
    group.bench_function("composite_cpu", |b| {
        b.iter(|| compositor.composite(&view, &stream, settings.compositing, &mut image));
    });
    group.finish();
}

fn haze(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/haze.ron");
    let inside = kasumi_scenes::file::load(&path).expect("assets/haze.ron builds");
    let mut outside = inside.clone();
    outside.camera.position = Vec3::new(0.0, 0.0, 3.5);
    let settings = SplatSettings::default();
    let mut group = c.benchmark_group("haze_128");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(10));
    let mut gpu = GpuContext::new(&AdapterRequest::from_env()).map(HeadlessRenderer::new);
    if let Err(e) = &gpu {
        eprintln!("haze_128/*_gpu skipped: {e}");
    }
    for (name, scene) in [("inside", &inside), ("outside", &outside)] {
        group.bench_function(format!("{name}_cpu"), |b| {
            let mut compositor = CpuCompositor::new(settings.tile);
            b.iter(|| black_box(frame_cpu(scene, &settings, &mut compositor)));
        });
        if let Ok(renderer) = &mut gpu {
            group
                .bench_function(format!("{name}_gpu"), |b| b.iter(|| black_box(frame_gpu(scene, &settings, renderer))));
        }
    }
    group.finish();
}

criterion_group!(benches, cloud, merged, paper_cloud, haze);
criterion_main!(benches);
