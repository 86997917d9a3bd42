//! Level of detail on the instanced cumulus of `assets/cloud.ron` (its camera, light and film,
//! 500×424): per stage times, splats drawn, memory and relL2 with LOD off, at bias 1 and at
//! bias 2, against the LOD-off image and against the reference on nine 8×8 tiles. Heavy, so
//! ignored; docs/PERFORMANCE.md §"Level of detail" has its output:
//!
//! `KASUMI_LOD_PARTICLES=10000 cargo test --release -p kasumi-scenes --test lod_cloud -- --ignored --nocapture`
//!
//! Environment: `KASUMI_LOD_PARTICLES` (default 10,000) the particle count,
//! `KASUMI_LOD_RES` (default 16) the template resolution, `KASUMI_LOD_SPP` (default 2) the
//! reference's rays per pixel per axis, `KASUMI_LOD_BIASES` (default `2,1`) the LOD biases run
//! before LOD off.

use std::path::Path;
use std::time::Instant;

use glam::{Vec2, Vec4};
use kasumi_core::compositor::{CpuCompositor, DEFAULT_TILE};
use kasumi_core::light_pass::{self, LightPassSettings};
use kasumi_core::lit::LitScene;
use kasumi_core::lod::{Lod, LodSettings};
use kasumi_core::metrics::rel_l2;
use kasumi_core::progress::NoProgress;
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::splat::{Compositing, Splat, SplatStream};
use kasumi_core::view_pass::ViewPass;
use kasumi_core::{Image, Scene};
use kasumi_scenes::cloud::Params;

/// The peak resident memory of this process so far, bytes (Linux `VmHWM`).
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<usize>().ok().map(|kb| kb * 1024)
}

/// `assets/cloud.ron` with `particles` particles on templates of `resolution³`.
fn cloud(particles: u32, resolution: u32) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/cloud.ron");
    let mut s = kasumi_scenes::file::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    s.grids.clear();
    s.materials.clear();
    s.volumes.clear();
    Params { particles, template_resolution: resolution, ..Params::default() }.append_to(&mut s).unwrap();
    s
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
    let s = cloud(particles, resolution);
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
