//! Occlusion culling on clouds: splats before and after, time saved and the error added.
//! `cargo test --release --workspace --test occlusion -- --nocapture` (the cloud sizes of
//! docs/lod.md §2 with `--ignored`).

use std::path::Path;
use std::time::Instant;

use glam::Vec3;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::metrics::rel_l2;
use kasumi_core::occlusion::OcclusionSettings;
use kasumi_core::pipeline::{SplatSettings, splat_stream};
use kasumi_core::{Image, Scene};

fn small_cloud() -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/small-cloud.ron");
    kasumi_scenes::file::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

struct Run {
    image: Image,
    splats: usize,
    view: f64,
    composite: f64,
}

fn run(s: &Scene, occlusion: Option<OcclusionSettings>) -> Run {
    let settings = SplatSettings { occlusion, ..SplatSettings::default() };
    let kasumi_core::pipeline::StreamReport { view, stream, times, .. } = splat_stream(s, &settings).unwrap();
    let t = Instant::now();
    let mut image = Image::new(view.width, view.height);
    CpuCompositor::default().composite(&view, &stream, settings.compositing, &mut image);
    Run { image, splats: stream.splats.len(), view: times.view_pass, composite: t.elapsed().as_secs_f64() }
}

fn table(name: &str, s: &Scene, settings: &[OcclusionSettings]) -> Vec<(f64, usize, usize)> {
    let off = run(s, None);
    let opaque = off.image.pixels().iter().filter(|p| p.w > 0.999).count();
    println!("{name}: {} of {} pixels have T < 1e-3", opaque, off.image.pixels().len());
    println!("| scene | ε | texel px | splats | view pass (s) | composite (s) | relL2 vs off |");
    println!("|---|---|---|---|---|---|---|");
    println!("| {name} | off | - | {} | {:.3} | {:.3} | - |", off.splats, off.view, off.composite);
    settings
        .iter()
        .map(|o| {
            let r = run(s, Some(*o));
            let e = rel_l2(&r.image, &off.image).unwrap();
            println!(
                "| {name} | {} | {} | {} ({:.1}%) | {:.3} | {:.3} | {:.3}% |",
                o.epsilon,
                o.texel_px,
                r.splats,
                100.0 * r.splats as f64 / off.splats as f64,
                r.view,
                r.composite,
                100.0 * e
            );
            (e, r.splats, off.splats)
        })
        .collect()
}

/// Culling keeps the bound of `kasumi_core::occlusion`: on opaque media every pixel moves by at
/// most `ε·Jmax` (and alpha by at most `ε`), and the voxels behind are dropped.
#[test]
fn culling_keeps_its_bound_on_opaque_media() {
    // (scene, extinction factor, least fraction culled at one-pixel texels). The cubes at a
    // film where their refined half cells are wider than a pixel: box-filtered cells do not
    // occlude.
    for (name, mut s, gamma_factor, min_culled) in [
        ("homogeneous_cube", kasumi_core::test_scenes::homogeneous_cube(128, 128), 10.0, 0.25),
        ("hg_medium", kasumi_core::test_scenes::hg_medium(128, 128), 10.0, 0.25),
        ("overlapping_spheres", kasumi_core::test_scenes::overlapping_spheres(64, 64), 20.0, 0.0),
    ] {
        for m in &mut s.materials {
            m.gamma *= gamma_factor;
        }
        let stream = splat_stream(&s, &SplatSettings::default()).unwrap().stream;
        let j_max = stream.splats.iter().map(|p| p.colour.iter().copied().fold(0.0, f32::max)).fold(0.0, f32::max);
        let off = run(&s, None);
        for texel_px in [1, 2, 4] {
            let o = OcclusionSettings { epsilon: 1e-3, texel_px };
            let on = run(&s, Some(o));
            let worst = on
                .image
                .pixels()
                .iter()
                .zip(off.image.pixels())
                .map(|(a, b)| ((*a - *b).truncate().abs().max_element(), (a.w - b.w).abs()))
                .fold((0.0f32, 0.0f32), |m, d| (m.0.max(d.0), m.1.max(d.1)));
            println!(
                "{name}, texel {texel_px}: {} of {} splats kept, max |ΔL| {:.2e} (ε·Jmax {:.2e}), max |Δα| {:.2e}",
                on.splats,
                off.splats,
                worst.0,
                o.epsilon * j_max,
                worst.1
            );
            assert!(worst.0 <= 1.01 * o.epsilon * j_max + 1e-6, "{name} texel {texel_px}: ΔL {worst:?}");
            assert!(worst.1 <= 1.01 * o.epsilon + 1e-6, "{name} texel {texel_px}: Δα {worst:?}");
            if texel_px == 1 {
                let culled = 1.0 - on.splats as f64 / off.splats as f64;
                assert!(culled >= min_culled, "{name}: {culled} culled");
            }
        }
    }
}

/// Whole bricks hidden before shading keep the same bound: on a dense cloud of many
/// instances, bricks behind the front ones are never shaded, and no pixel
/// moves by more than `ε·Jmax` from the unculled image.
#[test]
fn hidden_bricks_keep_the_bound() {
    // 200 spheres of 16³ cells with flat cores, four times their usual size: cells of 1–3 px,
    // the cloud opaque a few spheres deep.
    let mut s = kasumi_core::test_scenes::many_boxes(200, 256, 256);
    s.grids[0] =
        std::sync::Arc::new(kasumi_core::procedural::smooth_sphere(glam::UVec3::splat(16), 0.5, 0.15, 1.0).unwrap());
    for v in &mut s.volumes {
        let t = v.transform;
        v.transform = kasumi_core::scene::Transform::centred(t.to_world(Vec3::splat(0.5)), 4.0 * t.scale, t.rotation);
    }
    let off_settings = SplatSettings { occlusion: None, ..SplatSettings::default() };
    let off = splat_stream(&s, &off_settings).unwrap();
    let j_max = off.stream.splats.iter().map(|p| p.colour.iter().copied().fold(0.0, f32::max)).fold(0.0, f32::max);
    let on = splat_stream(&s, &SplatSettings::default()).unwrap();
    let draw = |r: &kasumi_core::pipeline::StreamReport| {
        let mut image = Image::new(r.view.width, r.view.height);
        CpuCompositor::default().composite(&r.view, &r.stream, off_settings.compositing, &mut image);
        image
    };
    let (a, b) = (draw(&on), draw(&off));
    let worst = a
        .pixels()
        .iter()
        .zip(b.pixels())
        .map(|(a, b)| ((*a - *b).truncate().abs().max_element(), (a.w - b.w).abs()))
        .fold((0.0f32, 0.0f32), |m, d| (m.0.max(d.0), m.1.max(d.1)));
    let stats = &on.stats;
    println!(
        "{} of {} splats kept, {} voxels occluded ({} before shading, {} of {} instances whole); max |ΔL| {:.2e} (ε·Jmax {:.2e}), max |Δα| {:.2e}",
        stats.splats,
        off.stats.splats,
        stats.occluded,
        stats.occluded_unshaded,
        stats.occluded_volumes,
        s.volumes.len(),
        worst.0,
        1e-3 * j_max,
        worst.1
    );
    assert!(stats.occluded_unshaded > stats.occluded / 4, "bricks behind the front of the cloud are never shaded");
    assert_eq!(stats.splats + stats.occluded, off.stats.splats, "every voxel is drawn or occluded");
    assert!(worst.0 <= 1.01e-3 * j_max + 1e-6, "ΔL {worst:?}");
    assert!(worst.1 <= 1.01e-3 + 1e-6, "Δα {worst:?}");
}

/// `assets/small-cloud.ron` with its cloud replaced by `particles` particles on `resolution³`
/// templates (the generator's default overlap).
fn cloud(particles: u32, resolution: u32) -> Scene {
    let mut s = small_cloud();
    s.grids.clear();
    s.materials.clear();
    s.volumes.clear();
    kasumi_scenes::cloud::Params { particles, template_resolution: resolution, ..Default::default() }
        .append_to(&mut s)
        .unwrap();
    s
}

#[test]
#[ignore = "minutes: CPU compositing of three clouds three times each"]
fn occlusion_culling_on_clouds() {
    let settings: Vec<OcclusionSettings> =
        [(1e-3, 1), (1e-3, 2)].map(|(epsilon, texel_px)| OcclusionSettings { epsilon, texel_px }).to_vec();
    for (name, s) in [
        ("small-cloud.ron".to_string(), small_cloud()),
        ("cloud 1500 × 8³".to_string(), cloud(1500, 8)),
        ("cloud 10000 × 8³".to_string(), cloud(10_000, 8)),
    ] {
        for (e, _, _) in table(&name, &s, &settings) {
            assert!(e < 0.002, "{name}: culling adds {:.3}% relL2", 100.0 * e);
        }
    }
}

/// What the culling pass costs against what it removes, the view pass timed alone on reused
/// buffers (a viewer's next frame): median of 5 runs each, interleaved.
#[test]
#[ignore = "a minute: view passes on a 10,000-particle cloud"]
fn culling_pass_cost() {
    use kasumi_core::lod::Lod;
    use kasumi_core::pipeline::{light_stage, view_stage};
    use kasumi_core::splat::SplatStream;
    use kasumi_core::view_pass::ViewPass;
    let mut s = cloud(10_000, 8);
    for (w, h) in [(640, 480), (1600, 1200)] {
        s.film.width = w;
        s.film.height = h;
        let view = s.view();
        let on = SplatSettings { occlusion: Some(OcclusionSettings::default()), ..SplatSettings::default() };
        let lod = Lod::new(&s, on.lod.as_ref().unwrap()).unwrap();
        let light = light_stage(&s, Some(&lod), &on, &view).unwrap();
        let mut times = [Vec::new(), Vec::new()];
        let mut kept = [0, 0];
        let (mut pass, mut out) = (ViewPass::new(), SplatStream::default());
        for _ in 0..5 {
            for (i, occlusion) in [None, on.occlusion].into_iter().enumerate() {
                let settings = SplatSettings { occlusion, ..on };
                let t = Instant::now();
                view_stage(&s, Some(&lod), &settings, &light, &view, &mut pass, &mut out);
                times[i].push(t.elapsed().as_secs_f64());
                kept[i] = out.splats.len();
            }
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (off_t, on_t) = (median(&mut times[0]), median(&mut times[1]));
        println!(
            "{w}×{h}: view pass {off_t:.3} s off, {on_t:.3} s on: culling {:.3} s = {:.3} µs a voxel, {} of {} splats kept ({:.1}%)",
            on_t - off_t,
            1e6 * (on_t - off_t) / kept[0] as f64,
            kept[1],
            kept[0],
            100.0 * kept[1] as f64 / kept[0] as f64
        );
        assert!(kept[1] < kept[0], "a 10k cloud always hides some of itself");
    }
}
