//! One criterion group per stage of the splat pipeline, each with its throughput so that
//! criterion reports the per-unit cost (`thrpt` is units per second; its inverse is the cost
//! docs/PERFORMANCE.md states against its goal):
//!
//! - `light_pass`: [`light_pass::run`] on every non-empty voxel at level 0; one unit is a voxel
//!   and a light; `cloud_300` on the particles, `cloud_300_merged_256` on them merged into one
//!   grid of 256 cells, `cloud_300_merged_256_point_inside` on that grid lit by one point light
//!   at the middle of its bounds (a cube of perspective faces);
//! - `view_pass`: [`ViewPass::run`] (shade, cull, sort); one unit is a voxel;
//! - `composite_cpu/per_splat` and `composite_cpu/per_covered_pixel`: the CPU compositor on
//!   the view pass's stream, per splat and per pixel a splat covers (where its kernel is not
//!   zero), and `composite_cpu/per_small_splat` per splat on the same particles at 80×60, where a
//!   splat covers a few pixels;
//! - `composite_gpu/…`: the same on kasumi-gpu's headless compositor when a wgpu adapter exists
//!   (lavapipe without a GPU); skipped with the reason printed otherwise.
//!
//! The scene is `assets/cloud.ron` with 300 of its 75,290 particles (16³ templates, the
//! paper's light and framing) at 160×120, where most cells are about a pixel wide as in the
//! paper's cloud at its own size.
//!
//! ```text
//! cargo bench --bench stages
//! ```

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main, measurement::WallTime};
use glam::{Vec2, Vec3};
use kasumi_core::Image;
use kasumi_core::Scene;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::merge::{MergeSettings, merge_instances};
use kasumi_core::scene::Light;
use kasumi_core::scene::View;
use kasumi_core::splat::{Compositing, SplatRaster, SplatStream, splat_pixel_bounds};
use kasumi_core::view_pass::ViewPass;
use kasumi_gpu::{AdapterRequest, GpuContext, HeadlessRenderer};
use kasumi_scenes::generator::Generator;

fn scene() -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/cloud.ron");
    let mut file = kasumi_scenes::file::read(&path).expect("assets/cloud.ron reads");
    for g in &mut file.generators {
        if let Generator::Cloud(p) = g {
            p.particles = 300;
        }
    }
    let mut scene = file.build(&path).expect("assets/cloud.ron builds");
    (scene.film.width, scene.film.height) = (160, 120);
    scene
}

/// Pixels where a splat of `stream` is not zero, summed over the splats.
fn covered_pixels(view: &View, stream: &SplatStream) -> u64 {
    stream
        .splats
        .iter()
        .map(|s| {
            let basis = &stream.bases[s.basis as usize];
            let Some([x0, y0, x1, y1]) = splat_pixel_bounds(view, basis, s) else { return 0 };
            let raster = SplatRaster::new(view, basis, s);
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| Vec2::new(x as f32 + 0.5, y as f32 + 0.5)))
                .filter(|&p| {
                    let (rgb, a) = raster.fragment(p);
                    a > 0.0 || rgb.max_element() > 0.0
                })
                .count() as u64
        })
        .sum()
}

fn group<'a>(c: &'a mut Criterion, name: &str) -> BenchmarkGroup<'a, WallTime> {
    let mut g = c.benchmark_group(name);
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    g
}

fn stages(c: &mut Criterion) {
    let scene = scene();
    let settings = LightPassSettings::default();
    // Each stage's input is made here, so that any one group can run alone (a filter).
    let mut lit = LitScene::new(&scene);
    light_pass::run(&scene, &settings, &mut lit).expect("lights");
    let voxels: u64 = scene.volumes.iter().map(|v| lit.occupancy(v.grid).len() as u64).sum();

    let mut g = group(c, "light_pass");
    g.throughput(Throughput::Elements(voxels * scene.lights.len() as u64));
    g.bench_function("cloud_300", |b| b.iter(|| light_pass::run(&scene, &settings, &mut lit).expect("lights")));
    g.finish();
    // The same particles merged into one grid of 256 cells, as `kasumi render` merges large
    // clouds: one volume of 1.8 M voxels, whose records no longer fit in the cache.
    let (merged, _) = merge_instances(&scene, &MergeSettings::with_cells(256)).expect("merges");
    let mut merged_lit = LitScene::new(&merged);
    let merged_voxels: u64 = merged.volumes.iter().map(|v| merged_lit.occupancy(v.grid).len() as u64).sum();
    let mut g = group(c, "light_pass");
    g.throughput(Throughput::Elements(merged_voxels * merged.lights.len() as u64));
    g.bench_function("cloud_300_merged_256", |b| {
        b.iter(|| light_pass::run(&merged, &settings, &mut merged_lit).expect("lights"));
    });
    g.finish();
    // The merged grid lit by one point light at the middle of its bounds instead, as the
    // lightning's bolt lights its cloud: a cube of perspective faces, exact texel rays.
    let mut inside = merged.clone();
    let b = inside.bounds();
    inside.lights = vec![Light::Point { position: 0.5 * (b.min + b.max), intensity: Vec3::ONE }];
    let mut inside_lit = LitScene::new(&inside);
    let mut g = group(c, "light_pass");
    g.throughput(Throughput::Elements(merged_voxels));
    g.bench_function("cloud_300_merged_256_point_inside", |b| {
        b.iter(|| light_pass::run(&inside, &settings, &mut inside_lit).expect("lights"));
    });
    g.finish();

    let view = scene.view();
    let mut pass = ViewPass::new();
    let mut stream = SplatStream::default();
    pass.run(&scene, &lit, &view, &mut stream);
    let mut g = group(c, "view_pass");
    g.throughput(Throughput::Elements(voxels));
    g.bench_function("cloud_300", |b| b.iter(|| pass.run(&scene, &lit, &view, &mut stream)));
    g.finish();

    let covered = covered_pixels(&view, &stream);
    eprintln!(
        "stages: {voxels} voxels, {} splats, {covered} covered pixels ({:.1} a splat)",
        stream.splats.len(),
        covered as f64 / stream.splats.len() as f64
    );
    let mut compositor = CpuCompositor::default();
    let mut image = Image::new(view.width, view.height);
    for (name, units) in [("per_splat", stream.splats.len() as u64), ("per_covered_pixel", covered)] {
        let mut g = group(c, "composite_cpu");
        g.throughput(Throughput::Elements(units));
        g.bench_function(name, |b| {
            b.iter(|| compositor.composite(&view, &stream, Compositing::Physical, &mut image));
        });
        g.finish();
    }
    // The same particles on a film a quarter the size, where cells are about half a pixel and a
    // splat covers a few pixels: the size the compositor's goal is stated for.
    let mut small = scene.clone();
    (small.film.width, small.film.height) = (80, 60);
    let small_view = small.view();
    let mut small_stream = SplatStream::default();
    pass.run(&small, &lit, &small_view, &mut small_stream);
    eprintln!(
        "stages: {} splats at 80×60, {:.1} covered pixels a splat",
        small_stream.splats.len(),
        covered_pixels(&small_view, &small_stream) as f64 / small_stream.splats.len() as f64
    );
    let mut g = group(c, "composite_cpu");
    g.throughput(Throughput::Elements(small_stream.splats.len() as u64));
    g.bench_function("per_small_splat", |b| {
        b.iter(|| compositor.composite(&small_view, &small_stream, Compositing::Physical, &mut image));
    });
    g.finish();
    match GpuContext::new(&AdapterRequest::from_env()) {
        Ok(gpu) => {
            let mut renderer = HeadlessRenderer::new(gpu);
            for (name, units) in [("per_splat", stream.splats.len() as u64), ("per_covered_pixel", covered)] {
                let mut g = group(c, "composite_gpu");
                g.throughput(Throughput::Elements(units));
                g.bench_function(name, |b| {
                    b.iter(|| black_box(renderer.render(&view, &stream, Compositing::Physical).expect("composites")));
                });
                g.finish();
            }
        }
        Err(e) => eprintln!("composite_gpu skipped: {e}"),
    }
}

criterion_group!(benches, stages);
criterion_main!(benches);
