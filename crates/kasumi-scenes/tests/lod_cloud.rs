//! Level of detail on generated clouds, all heavy and so ignored: the quality sweep behind
//! `Quality`, the peak memory per stage, and the instanced cumulus of `assets/cloud.ron` (its
//! camera, light and film, 500×424): per stage times, splats drawn, memory and relL2 with LOD
//! off, at bias 1 and at bias 2, against the LOD-off image and against the reference on nine
//! 8×8 tiles. docs/PERFORMANCE.md §"Level of detail" has its output:
//!
//! `KASUMI_LOD_PARTICLES=10000 cargo test --release -p kasumi-scenes --test lod_cloud lod_on_the_instanced_cloud -- --ignored --nocapture`
//!
//! Environment: `KASUMI_LOD_PARTICLES` (default 10,000) the particle count,
//! `KASUMI_LOD_RES` (default 16) the template resolution, `KASUMI_LOD_SPP` (default 2) the
//! reference's rays per pixel per axis, `KASUMI_LOD_BIASES` (default `2,1`) the LOD biases run
//! before LOD off.

mod common;

use std::path::Path;
use std::time::Instant;

use common::paper_cloud;
use glam::{Vec2, Vec4};
use kasumi_core::NoProgress;
use kasumi_core::compositor::{CpuCompositor, DEFAULT_TILE};
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::lod::{Lod, LodSettings};
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::splat::{Compositing, Splat, SplatStream};
use kasumi_core::view_pass::ViewPass;
use kasumi_core::{Image, Scene, test_scenes};
use kasumi_scenes::cloud::Params;

/// The peak resident memory of this process so far, bytes (Linux `VmHWM`).
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<usize>().ok().map(|kb| kb * 1024)
}

/// Nine 8×8 tiles centred in a 3×3 grid over the film rectangle the scene's bounds project
/// to (the tiles of `kasumi table`, docs/TABLE1.md).
fn tiles(s: &Scene) -> Vec<[u32; 4]> {
    let view = s.view();
    let b = s.bounds();
    let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
    for i in 0..8 {
        let c = glam::Vec3::select(glam::BVec3::new(i & 1 != 0, i & 2 != 0, i & 4 != 0), b.max, b.min);
        if let Some((p, _)) = view.project(c) {
            (lo, hi) = (lo.min(p), hi.max(p));
        }
    }
    let size = Vec2::new(s.film.width as f32, s.film.height as f32);
    let (lo, hi) = (lo.clamp(Vec2::ZERO, size - 8.0), hi.clamp(Vec2::splat(8.0), size));
    let mut out = Vec::new();
    for ty in 0..3 {
        for tx in 0..3 {
            let c = lo + (hi - lo) * Vec2::new(tx as f32 + 0.5, ty as f32 + 0.5) / 3.0;
            let x0 = (c.x as u32).saturating_sub(4).min(s.film.width - 8);
            let y0 = (c.y as u32).saturating_sub(4).min(s.film.height - 8);
            out.push([x0, y0, x0 + 8, y0 + 8]);
        }
    }
    out
}

/// The pixels of `tiles` of `img`, laid side by side into one strip.
fn strip(img: &Image, tiles: &[[u32; 4]]) -> Image {
    let mut pixels: Vec<Vec4> = Vec::new();
    for y in 0..8 {
        for t in tiles {
            pixels.extend((t[0]..t[2]).map(|x| img.get(x, t[1] + y)));
        }
    }
    Image::from_pixels(8 * tiles.len() as u32, 8, pixels).unwrap()
}

struct Run {
    image: Image,
    light: f64,
    lod: f64,
    view: f64,
    composite: f64,
    splats: usize,
    records: usize,
    per_level: Vec<usize>,
}

fn run(s: &Scene, lod: Option<LodSettings>) -> Run {
    let view = s.view();
    let t = Instant::now();
    let (scene, per_level) = match lod {
        Some(l) => {
            let (scene, stats) = Lod::new(s, &l).unwrap().apply(s, &view, &l);
            (scene, stats.per_level)
        }
        None => (s.clone(), vec![s.volumes.len()]),
    };
    let lod_time = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut lit = LitScene::new(&scene);
    light_pass::run(&scene, &LightPassSettings::default(), &mut lit).unwrap();
    let light = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut stream = SplatStream::default();
    ViewPass::new().run(&scene, &lit, &view, &mut stream);
    let view_time = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut image = Image::new(view.width, view.height);
    CpuCompositor::new(DEFAULT_TILE).composite(&view, &stream, Compositing::Physical, &mut image);
    let composite = t.elapsed().as_secs_f64();
    Run {
        image,
        light,
        lod: lod_time,
        view: view_time,
        composite,
        splats: stream.splats.len(),
        records: lit.record_bytes(),
        per_level,
    }
}

#[test]
#[ignore = "minutes: the instanced cloud at 500×424 and a reference on nine tiles"]
fn lod_on_the_instanced_cloud() {
    let env = |name: &str, default: u32| std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default);
    let (particles, resolution, spp) =
        (env("KASUMI_LOD_PARTICLES", 10_000), env("KASUMI_LOD_RES", 16), env("KASUMI_LOD_SPP", 2));
    let biases: Vec<f32> = std::env::var("KASUMI_LOD_BIASES")
        .unwrap_or_else(|_| "2,1".into())
        .split(',')
        .map(|b| b.trim().parse().unwrap_or_else(|_| panic!("KASUMI_LOD_BIASES: {b:?} is not a number")))
        .collect();
    let s = paper_cloud(particles, resolution);
    let tiles = tiles(&s);
    let t = Instant::now();
    let settings = ReferenceSettings { spp, ..ReferenceSettings::default() };
    let reference = reference::render_tiles(&s, &settings, &tiles, &NoProgress).unwrap();
    println!("reference on 9 tiles ({spp}×{spp} rays per pixel): {:.1} s", t.elapsed().as_secs_f64());
    let r = strip(&reference, &tiles);
    println!(
        "cloud: {particles} particles on {resolution}³ templates, {} instanced voxels, {}×{}",
        s.voxel_count(),
        s.film.width,
        s.film.height
    );
    println!(
        "| LOD | instances per level | splats | lod (s) | light (s) | view (s) | composite (s) | total (s) | relL2 vs reference (tiles) | Ti records (MiB) | splat stream (MiB) | peak RSS so far (MiB) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    // LOD on first: the peak RSS is monotone, so only the first row's is its own.
    let mut configs: Vec<(String, Option<LodSettings>)> = biases
        .iter()
        .map(|&bias| (format!("bias {bias}"), Some(LodSettings { bias, ..LodSettings::default() })))
        .collect();
    configs.push(("off".into(), None));
    let runs: Vec<(String, Run)> = configs
        .into_iter()
        .map(|(name, l)| {
            let run = run(&s, l);
            let rss = peak_rss().map_or(f64::NAN, |b| b as f64 / 1048576.0);
            println!(
                "| {name} | {:?} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2}% | {:.1} | {:.1} | {rss:.0} |",
                run.per_level,
                run.splats,
                run.lod,
                run.light,
                run.view,
                run.composite,
                run.lod + run.light + run.view + run.composite,
                100.0 * rel_l2(&strip(&run.image, &tiles), &r).unwrap(),
                run.records as f64 / 1048576.0,
                (run.splats * size_of::<Splat>()) as f64 / 1048576.0,
            );
            (name, run)
        })
        .collect();
    let (off, on) = runs.split_last().map(|(off, on)| (&off.1, on)).unwrap();
    for (name, run) in on {
        println!("{name}: relL2 vs LOD off (whole image) {:.2}%", 100.0 * rel_l2(&run.image, &off.image).unwrap());
        assert!(run.splats <= off.splats, "LOD must not draw more splats");
    }
}

/// The scenes of the quality sweep: four core scenes at 64×64, the sub-pixel spheres and a
/// small cloud (`assets/small-cloud.ron`'s camera and sun, 1,500 particles on 8³ templates,
/// 160×120), each with its reference.
fn sweep_scenes() -> Vec<(&'static str, Scene, Image)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/small-cloud.ron");
    let mut cloud = kasumi_scenes::file::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    cloud.grids.clear();
    cloud.materials.clear();
    cloud.volumes.clear();
    Params { particles: 1500, template_resolution: 8, ..Default::default() }.append_to(&mut cloud).unwrap();
    (cloud.film.width, cloud.film.height) = (160, 120);
    [
        ("hg_medium", test_scenes::hg_medium(64, 64)),
        ("overlapping_spheres", test_scenes::overlapping_spheres(64, 64)),
        ("point_light", test_scenes::point_light(64, 64)),
        ("asymmetric_two_lights", test_scenes::asymmetric_two_lights(64, 64)),
        ("many_boxes 1500", test_scenes::many_boxes(1500, 96, 72)),
        ("cloud 1500 × 8³", cloud),
    ]
    .into_iter()
    .map(|(name, s)| {
        let t = Instant::now();
        let r =
            reference::render(&s, &ReferenceSettings { spp: 2, ..ReferenceSettings::default() }, &NoProgress).unwrap();
        println!("reference {name}: {:.1} s", t.elapsed().as_secs_f64());
        (name, s, r)
    })
    .collect()
}

/// The measured sweep behind `Quality` (docs/lod.md §3): every `SweepPoint` on every sweep
/// scene, relL2 against the reference and splat time (light + view + composite, CPU), and per
/// quality level the cheapest point meeting its budget:
/// `cargo test --release --workspace --test lod_cloud quality_sweep -- --ignored --nocapture`.
#[test]
#[ignore = "minutes: 18 settings on six scenes and their references"]
fn quality_sweep() {
    use kasumi_core::pipeline::{Quality, SweepPoint};
    let scenes = sweep_scenes();
    let points = SweepPoint::all();
    let mut rows = Vec::new();
    println!(
        "| bias | texels per cell | occlusion ε | {} | max added | time (s) |",
        scenes.iter().map(|s| s.0).collect::<Vec<_>>().join(" | ")
    );
    println!("|---|---|---|{}---|---|", "---|".repeat(scenes.len()));
    let mut finest: Option<Vec<f64>> = None;
    for p in &points {
        let (mut errors, mut time) = (Vec::new(), 0.0);
        for (_, s, r) in &scenes {
            let (img, t) = render_splat(s, &p.settings()).unwrap();
            errors.push(rel_l2(&img, r).unwrap());
            time += t.total();
        }
        let base = finest.get_or_insert_with(|| errors.clone());
        let added = errors.iter().zip(base.iter()).map(|(e, b)| e - b).fold(0.0, f64::max);
        println!(
            "| {} | {} | {} | {} | {:.2}% | {:.2} |",
            p.bias,
            p.texels_per_cell,
            p.occlusion.map_or("off".to_string(), |e| e.to_string()),
            errors.iter().map(|e| format!("{:.2}%", 100.0 * e)).collect::<Vec<_>>().join(" | "),
            100.0 * added,
            time
        );
        rows.push((*p, added, time));
    }
    for q in Quality::ALL {
        let best = rows.iter().filter(|r| r.1 <= q.budget()).min_by(|a, b| a.2.total_cmp(&b.2)).unwrap();
        println!(
            "{}: budget {:.1}% → cheapest {:?} ({:.2}% added, {:.2} s); mapped to {:?}",
            q.name(),
            100.0 * q.budget(),
            best.0,
            100.0 * best.1,
            best.2,
            q.point()
        );
        let mapped = rows.iter().find(|r| r.0 == q.point()).unwrap();
        assert!(mapped.1 <= q.budget(), "{}: the mapped point adds {:.2}%", q.name(), 100.0 * mapped.1);
    }
}

/// Peak resident bytes per stage (Linux `VmHWM`, reset between stages through
/// `/proc/self/clear_refs`) on the cloud generator, divided by the instanced voxels of all
/// grids and levels: `KASUMI_MEM_PARTICLES=10000 cargo test --release --workspace --test lod_cloud
/// memory_per_stage -- --ignored --nocapture` (docs/lod.md §4).
#[test]
#[ignore = "a minute: a 10,000-particle cloud through the light and view passes"]
fn memory_per_stage() {
    use kasumi_core::pipeline::{light_stage, view_stage};
    fn status(key: &str) -> usize {
        let s = std::fs::read_to_string("/proc/self/status").expect("Linux /proc/self/status");
        let line = s.lines().find(|l| l.starts_with(key)).expect("a VmHWM/VmRSS line");
        line.split_whitespace().nth(1).and_then(|v| v.parse::<usize>().ok()).expect("kB") * 1024
    }
    let reset = || std::fs::write("/proc/self/clear_refs", "5").expect("/proc/self/clear_refs");
    let particles = std::env::var("KASUMI_MEM_PARTICLES").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000u32);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/small-cloud.ron");
    let mut s = kasumi_scenes::file::load(&path).unwrap();
    s.grids.clear();
    s.materials.clear();
    s.volumes.clear();
    Params { particles, template_resolution: 8, ..Default::default() }.append_to(&mut s).unwrap();
    let voxels = s.voxel_count();
    let settings = SplatSettings::default();
    let view = s.view();
    let base = status("VmRSS:");
    reset();
    let lod = Lod::new(&s, &LodSettings::default()).unwrap();
    let light = light_stage(&s, Some(&lod), &settings, &view).unwrap();
    let light_peak = status("VmHWM:");
    reset();
    let mut stream = SplatStream::default();
    view_stage(&s, Some(&lod), &settings, &light, &view, &mut ViewPass::new(), &mut stream);
    let view_peak = status("VmHWM:");
    let after = status("VmRSS:");
    // A second frame with the same buffers (a viewer's steady state): shading scratch and
    // stream are both scene-sized then.
    let mut pass = ViewPass::new();
    view_stage(&s, Some(&lod), &settings, &light, &view, &mut pass, &mut stream);
    reset();
    view_stage(&s, Some(&lod), &settings, &light, &view, &mut pass, &mut stream);
    let frame_peak = status("VmHWM:");
    let per = |b: usize| b as f64 / voxels as f64;
    println!(
        "cloud {particles} × 8³: {voxels} instanced voxels, {} splats, Ti records {} B",
        stream.splats.len(),
        light.lit.record_bytes()
    );
    println!("| stage | peak RSS (MiB) | above the scene (B per voxel) |");
    println!("|---|---|---|");
    println!("| scene loaded | {:.1} | - |", base as f64 / 1048576.0);
    println!("| light pass | {:.1} | {:.1} |", light_peak as f64 / 1048576.0, per(light_peak - base));
    println!("| view pass | {:.1} | {:.1} |", view_peak as f64 / 1048576.0, per(view_peak - base));
    println!("| after (stream + records) | {:.1} | {:.1} |", after as f64 / 1048576.0, per(after - base));
    println!("| next frame, buffers reused | {:.1} | {:.1} |", frame_peak as f64 / 1048576.0, per(frame_peak - base));
    assert!(view_peak >= after);
}
