//! The viewer's incremental stages, its GPU view and its headless benchmark, without a window.
//! The GPU test needs a wgpu adapter with `FLOAT32_BLENDABLE` (lavapipe): it fails under
//! `CI=true` without one and is skipped with a printed reason elsewhere.

use eframe::wgpu;
use glam::Vec3;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::light_pass::{self, BufferResolution};
use kasumi_core::lit::Occupancy;
use kasumi_core::lod::{LightLevels, Lod, LodSettings};
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::splat::Compositing;
use kasumi_core::{ToneMap, ViewTransform, test_scenes};
use kasumi_gpu::{AdapterRequest, GpuContext, HeadlessRenderer};
use kasumi_viewer::bench::BenchCompositor;
use kasumi_viewer::gpu_view::{GpuView, Tone};
use kasumi_viewer::stages::{Compositor, SplatStages};
use kasumi_viewer::state::FrameMode;
use kasumi_viewer::{ViewerState, bench, scene_io};

fn state() -> ViewerState {
    ViewerState::new(test_scenes::overlapping_spheres(96, 72), None).expect("valid")
}

/// The image the stages keep equals a from-scratch render of the same scene and settings
/// (`render_splat`: the core's `light_stage` then `view_stage`, levels of detail included).
fn assert_matches_direct(state: &ViewerState, stages: &mut SplatStages, settings: &SplatSettings) {
    let scene = state.scene_for_size(96, 72);
    let (direct, _) = render_splat(&scene, settings).expect("renders");
    let e = rel_l2(stages.composite().expect("composites"), &direct).expect("comparable");
    assert!(e < 1e-6, "incremental image differs from a direct render: relL2 {e}");
}

fn cpu_stages() -> SplatStages {
    SplatStages::new(Compositor::Cpu(CpuCompositor::default()))
}

/// Level-of-detail settings coarse enough that the test scene's spheres leave level 0.
fn coarse_lod() -> SplatSettings {
    let mut settings = SplatSettings::default();
    let lod = settings.lod.get_or_insert_with(LodSettings::default);
    lod.bias = 8.0;
    lod.max_tau = 4.0;
    settings
}

#[test]
fn camera_edits_skip_the_light_pass_and_light_edits_run_it() {
    let mut s = state();
    let mut stages = cpu_stages();
    let settings = SplatSettings::default();
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(ran.light_pass && ran.view, "first frame runs everything");
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(!ran.light_pass && !ran.view, "nothing changed, nothing runs");

    s.edit_orbit(|o| o.rotate(0.4, 0.1));
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(!ran.light_pass && ran.view, "a camera move re-runs only the view: {ran:?}");
    assert_matches_direct(&s, &mut stages, &settings);

    let t = s.light_towards(0).unwrap();
    s.set_light_towards(0, t + Vec3::new(0.3, 0.2, 0.0)).unwrap();
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(ran.light_pass && ran.view, "a light move re-runs the light pass");
    assert_matches_direct(&s, &mut stages, &settings);

    // Irradiance only scales Li, which the view pass applies.
    if let kasumi_core::scene::Light::Directional { irradiance, .. } = &mut s.scene.lights[0] {
        *irradiance *= 2.0;
    }
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(!ran.light_pass && ran.view, "irradiance needs no light pass: {ran:?}");
    assert_matches_direct(&s, &mut stages, &settings);

    s.add_light();
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(ran.light_pass, "a new light needs its shadows");
    assert_matches_direct(&s, &mut stages, &settings);
    s.remove_light(1);
    stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert_matches_direct(&s, &mut stages, &settings);
}

#[test]
fn level_of_detail_matches_a_direct_render_and_holds_through_a_drag() {
    let mut s = state();
    let mut stages = cpu_stages();
    let settings = coarse_lod();
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(ran.light_pass && ran.view);
    let per_level = stages.instances_per_level().to_vec();
    assert_eq!(per_level.iter().sum::<usize>(), s.scene.volumes.len(), "{per_level:?}");
    assert!(per_level[0] < s.scene.volumes.len(), "some instance should be coarser than level 0: {per_level:?}");
    assert_matches_direct(&s, &mut stages, &settings);
    let fine = {
        let mut fine = cpu_stages();
        fine.update(&s.scene, [96, 72], &SplatSettings { lod: None, ..settings }, false).unwrap();
        fine.splat_count()
    };
    assert!(stages.splat_count() < fine, "coarser levels draw fewer splats: {} vs {fine}", stages.splat_count());

    // Zooming out makes cells smaller on screen: unheld, the view levels follow, and the light
    // pass, whose levels come from the shadow buffer, does not run.
    s.edit_orbit(|o| o.zoom(2.5));
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert_ne!(stages.instances_per_level(), per_level.as_slice(), "zooming out should coarsen");
    assert!(!ran.light_pass && ran.view, "new view levels need no new shadows: {ran:?}");
    assert_matches_direct(&s, &mut stages, &settings);

    // Held (a drag), zooming back in keeps the levels.
    let held = stages.instances_per_level().to_vec();
    s.edit_orbit(|o| o.zoom(1.0 / 2.5));
    let ran = stages.update(&s.scene, [96, 72], &settings, true).unwrap();
    assert!(!ran.light_pass && ran.view, "held levels skip the light pass: {ran:?}");
    assert_eq!(stages.instances_per_level(), held.as_slice());
    // Released: the levels are chosen again and the image is the direct render's.
    let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
    assert!(!ran.light_pass && ran.view, "released, only the view levels change back: {ran:?}");
    assert_eq!(stages.instances_per_level(), per_level.as_slice());
    assert_matches_direct(&s, &mut stages, &settings);

    // A different size is a different frame: held levels of another size are not reused.
    let ran = stages.update(&s.scene, [48, 36], &settings, true).unwrap();
    assert!(ran.view);
}

/// Level of detail with coarse shadow texels (half a texel per cell: the light levels are
/// coarser than level 0 and differ from the view levels), through camera moves that change
/// the view levels, a light move and a γ edit: every incremental image equals a from-scratch
/// render, camera moves never run the light pass, and with [`LightLevels::SameAsView`] (one
/// level for both passes) a view-level change runs it.
#[test]
fn separate_light_levels_follow_the_light_and_never_the_camera() {
    for light_levels in [LightLevels::Separate, LightLevels::SameAsView] {
        let mut s = state();
        let mut stages = cpu_stages();
        let mut settings = coarse_lod();
        settings.light.resolution = BufferResolution::Auto { texels_per_cell: 0.5 };
        settings.lod.as_mut().expect("lod").light_levels = light_levels;
        let separate = light_levels == LightLevels::Separate;
        stages.update(&s.scene, [96, 72], &settings, false).unwrap();
        assert_matches_direct(&s, &mut stages, &settings);
        let light_levels_at_start = stages.instances_per_light_level().to_vec();
        if separate {
            assert!(light_levels_at_start[0] < s.scene.volumes.len(), "half a texel per cell coarsens light levels");
        }
        let mut level_changes = 0;
        for zoom in [2.5, 1.3, 0.4, 1.0 / 1.3] {
            let before = stages.instances_per_level().to_vec();
            s.edit_orbit(|o| {
                o.zoom(zoom);
                o.rotate(0.3, 0.05);
            });
            let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
            let changed = stages.instances_per_level() != before.as_slice();
            level_changes += usize::from(changed);
            assert!(ran.view, "{light_levels:?} zoom {zoom}");
            if separate {
                assert_eq!(stages.instances_per_light_level(), light_levels_at_start.as_slice());
                assert!(!ran.light_pass, "{light_levels:?} zoom {zoom}: a camera move ran the light pass");
            } else if changed {
                assert!(ran.light_pass, "{light_levels:?} zoom {zoom}: new levels need new shadows");
            }
            assert_matches_direct(&s, &mut stages, &settings);
        }
        assert!(level_changes >= 2, "{light_levels:?}: the zooms should change the view levels");

        let t = s.light_towards(0).unwrap();
        s.set_light_towards(0, t + Vec3::new(-0.4, 0.1, 0.3)).unwrap();
        let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
        assert!(ran.light_pass && ran.view, "{light_levels:?}: a light move re-runs the light pass");
        assert_matches_direct(&s, &mut stages, &settings);

        s.scene.materials[0].gamma *= 1.5;
        let ran = stages.update(&s.scene, [96, 72], &settings, false).unwrap();
        assert!(ran.light_pass, "{light_levels:?}: γ changes the shadows");
        assert_matches_direct(&s, &mut stages, &settings);
    }
}

#[test]
fn interactive_frames_are_coarser_and_smaller() {
    let s = state();
    let (refined, size) = s.frame_settings(FrameMode::Refined, [800, 600]);
    assert_eq!((refined, size), (s.settings, [800, 600]));
    let (interactive, size) = s.frame_settings(FrameMode::Interactive, [801, 600]);
    let d = s.interaction.downscale;
    assert_eq!(size, [801u32.div_ceil(d), 600u32.div_ceil(d)]);
    let lod = interactive.lod.expect("interactive frames use level of detail");
    assert!(lod.bias >= s.interaction.lod_bias && lod.max_tau >= s.interaction.lod_max_tau);
    assert!(lod.light_bias >= s.interaction.lod_bias, "a light drag coarsens the light pass too");
    let mut off = s.clone();
    off.interaction.enabled = false;
    assert_eq!(off.frame_settings(FrameMode::Interactive, [800, 600]), (off.settings, [800, 600]));
}

#[test]
fn bench_reports_both_scripts() {
    for mode in [FrameMode::Refined, FrameMode::Interactive] {
        let report = bench::run(state(), [64, 48], &BenchCompositor::Cpu, mode).expect("bench runs");
        assert_eq!(report.size, [64, 48]);
        assert!(report.splats > 0);
        for t in [report.orbit, report.light_sweep] {
            assert!(t.median > 0.0 && t.min <= t.median && t.median <= t.max, "{t:?}");
        }
        assert_eq!(report.light_sweep.light_passes, bench::FRAMES, "the sweep runs the light pass every frame");
        assert!(report.light_sweep.stages[0] > 0.0);
        assert_eq!(report.orbit.light_passes, 0, "{mode:?}: an orbit never runs the light pass");
        if mode == FrameMode::Interactive {
            assert!(report.internal[0] < 64, "{:?}", report.internal);
        }
        let text = report.to_string();
        assert!(text.contains("orbit") && text.contains("light sweep"), "{text}");
    }
}

/// Without an adapter: a failure under `CI=true`, a printed skip elsewhere.
fn gpu_or_skip(test: &str) -> Option<GpuContext> {
    kasumi_testkit::gpu_context(test)
}

/// The window's GPU path (accumulate, tone map into an 8-bit target) gives the CPU tone map
/// of the composited image, at full and at a lower internal resolution, for both compositing
/// modes and both kinds of 8-bit target. The physical blend is checked against the CPU
/// compositor; the paper's, whose every GPU blend rounds to 8 bits (kasumi-gpu's
/// `TargetDesc::for_compositing`), against kasumi-gpu's headless renderer.
#[test]
fn gpu_view_matches_the_cpu_tone_map() {
    let Some(context) = gpu_or_skip("gpu_view_matches_the_cpu_tone_map") else { return };
    let (device, queue) = (&context.device, &context.queue);
    let mut s = state();
    s.scene.film.exposure = 0.7;
    let [w, h] = [96u32, 72];
    for format in [wgpu::TextureFormat::Rgba8Unorm, wgpu::TextureFormat::Rgba8UnormSrgb] {
        let mut view = GpuView::new(device, format);
        let target = Readback::new(device, format, [w, h]);
        for (compositing, internal) in
            [(Compositing::Physical, [w, h]), (Compositing::Paper, [w, h]), (Compositing::Physical, [w / 3, h / 3])]
        {
            let mut stages = match compositing {
                Compositing::Physical => cpu_stages(),
                Compositing::Paper => {
                    let Some(headless) = gpu_or_skip("gpu_view_matches_the_cpu_tone_map") else { return };
                    SplatStages::new(Compositor::Gpu(Box::new(HeadlessRenderer::new(headless))))
                }
            };
            let settings = SplatSettings { compositing, ..SplatSettings::default() };
            stages.update(&s.scene, internal, &settings, false).unwrap();
            let (v, stream) = stages.stream().expect("a stream");
            view.upload(device, queue, v, stream, compositing).expect("uploads");
            assert_eq!(view.internal_size(), internal);
            for (transform, _) in ViewTransform::ALL {
                let tone = Tone {
                    background: s.scene.background,
                    exposure: s.scene.film.exposure,
                    view: transform,
                    origin: [0.0, 0.0],
                    view_size: [w as f32, h as f32],
                };
                view.render_offscreen(device, queue, &target.view, &tone).expect("renders");
                let gpu = target.read(device, queue);
                let cpu_tone = ToneMap { view: transform, ..ToneMap::of(&s.scene) };
                let cpu = stages.composite().unwrap().to_display8(cpu_tone);
                let mut worst = 0;
                let mut differ = 0;
                for y in 0..h {
                    for x in 0..w {
                        // The internal texel under this pixel's centre (nearest upscaling).
                        let (ix, iy) = (x * internal[0] / w, y * internal[1] / h);
                        for c in 0..3 {
                            let g = gpu[((y * w + x) * 4 + c) as usize];
                            let r = cpu[((iy * internal[0] + ix) * 3 + c) as usize];
                            let d = g.abs_diff(r);
                            worst = worst.max(d);
                            differ += usize::from(d > 1);
                        }
                    }
                }
                let bound = 2;
                let case = format!("{format:?} {compositing:?} {internal:?} {}", transform.name());
                println!("{case}: worst {worst}, {differ} channels off by > 1");
                assert!(worst <= bound, "{case}: worst channel difference {worst}");
                assert!(differ * 100 < (w * h * 3) as usize, "{case}: {differ} channels differ by more than 1");
            }
        }
    }
}

/// An 8-bit target the test can read back (the viewer itself never reads back).
struct Readback {
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    size: [u32; 2],
}

impl Readback {
    fn new(device: &wgpu::Device, format: wgpu::TextureFormat, size: [u32; 2]) -> Self {
        let (texture, view) =
            kasumi_gpu::render_target(device, "test target", size, format, wgpu::TextureUsages::COPY_SRC);
        Self { texture, view, size }
    }

    /// RGBA8 bytes, rows packed.
    fn read(&self, device: &wgpu::Device, queue: &wgpu::Queue) -> Vec<u8> {
        let [w, h] = self.size;
        let row = (w * 4).div_ceil(256) * 256;
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("test readback"),
            size: u64::from(row * h),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
        encoder.copy_texture_to_buffer(
            self.texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(h) },
            },
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        queue.submit([encoder.finish()]);
        buffer.slice(..).map_async(wgpu::MapMode::Read, |r| r.expect("maps"));
        device.poll(wgpu::PollType::wait_indefinitely()).expect("polls");
        let data = buffer.slice(..).get_mapped_range().expect("mapped");
        (0..h as usize).flat_map(|y| data[y * row as usize..][..(w * 4) as usize].to_vec()).collect()
    }
}

#[test]
fn saving_round_trips_the_edits() {
    let loaded = scene_io::load(None).expect("default scene");
    let mut s = ViewerState::new(loaded.scene, None).unwrap();
    s.set_light_towards(0, Vec3::new(0.1, 1.0, 0.2)).unwrap();
    s.edit_orbit(|o| o.rotate(1.0, 0.2));
    s.scene.ambient = Vec3::new(0.1, 0.2, 0.3);
    if let kasumi_core::scene::MaterialKind::Phase { albedo, .. } = &mut s.scene.materials[0].kind {
        *albedo = Vec3::splat(0.8);
    }
    s.scene.materials[0].gamma = 4.0;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("edited.ron");
    let origin = loaded.path.clone().unwrap_or_default();
    let lost = scene_io::save(&path, &loaded.file, &origin, &s.scene, [320, 200]).expect("saves");
    assert!(lost.is_empty(), "{lost:?}");
    let back = kasumi_scenes::file::load(&path).expect("reloads");
    assert_eq!(back.camera, s.scene.camera);
    assert_eq!(back.lights, s.scene.lights);
    assert_eq!(back.ambient, s.scene.ambient);
    assert_eq!(back.materials, s.scene.materials);
    assert_eq!((back.film.width, back.film.height), (320, 200));
    assert_eq!(back.volumes.len(), s.scene.volumes.len());
}

#[test]
fn a_bad_scene_path_is_an_error_naming_the_file() {
    let e = scene_io::load(Some(std::path::Path::new("/nonexistent/scene.ron"))).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/scene.ron"), "{e}");
}

/// The error of a view of `assets/small-cloud.ron` (a small cloud of 1,000
/// particles) at the viewer's settings against the reference, at a reduced size (the reference
/// takes minutes): the refined frame of a 200×150 view, and the interactive frame of an
/// 800×600 view, whose internal image is 200×150. Prints both relL2; docs/viewer.md records
/// them (the paper's cloud is measured on the tiles of `kasumi table --merge`). Run: `cargo
/// test --release --workspace --test stages -- --ignored --nocapture small_cloud_view_error`.
#[test]
#[ignore = "renders the reference of the small cloud (minutes on 2 cores)"]
fn small_cloud_view_error_against_the_reference() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/small-cloud.ron");
    let loaded = scene_io::load(Some(&path)).expect("the small cloud loads");
    let state = ViewerState::new(loaded.scene, None).expect("valid");
    let scene = state.scene_for_size(200, 150);
    let t = std::time::Instant::now();
    let settings = kasumi_core::reference::ReferenceSettings::default();
    let reference = kasumi_core::reference::render(&scene, &settings, &kasumi_core::NoProgress).unwrap();
    println!("reference 200×150: {:.1} s", t.elapsed().as_secs_f64());
    for (name, mode, view) in [
        ("refined 200×150", FrameMode::Refined, [200, 150]),
        ("interactive of 800×600", FrameMode::Interactive, [800, 600]),
    ] {
        let (settings, internal) = state.frame_settings(mode, view);
        assert_eq!(internal, [200, 150], "{name}");
        let mut stages = cpu_stages();
        stages.update(&state.scene, internal, &settings, false).unwrap();
        let e = rel_l2(stages.composite().unwrap(), &reference).unwrap();
        println!(
            "{name}: {} splats, instances per level {:?}, relL2 {:.2}% against the reference",
            stages.splat_count(),
            stages.instances_per_level(),
            100.0 * e
        );
        assert!(e < 0.5, "{name}: relL2 {e}");
    }
}

/// Knob `name` of [`cloud_in_the_viewer`] from the environment, or its default.
fn knob<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// The viewer on a cloud of particles drawn one by one (the default scene draws the full
/// 75,290-particle cloud merged): assets/cloud.ron's scene with `Cloud(seed: 1, particles: P,
/// template_resolution: R, gamma: G, overlap: O)` and a fixed shadow buffer of `T` texels.
/// Prints the view and light levels and the splats of both frame modes at 800×600, the
/// interactive bench, and one refined frame (light pass, view pass, GPU or CPU compositing)
/// unless its splat stream would pass `KASUMI_CLOUD_MAX_SPLATS` (default 40 M: 2.5 GiB of
/// stream and scratch). Run under `/usr/bin/time -v` for the peak memory:
/// `KASUMI_CLOUD_PARTICLES=75290 KASUMI_CLOUD_RES=16 KASUMI_CLOUD_TEXELS=1024 cargo test
/// --release --workspace --test stages -- --ignored --nocapture cloud_in_the_viewer`
/// (defaults: the full cloud with those values; `KASUMI_CLOUD_GAMMA`, `KASUMI_CLOUD_OVERLAP`
/// default to the cloud's 6 and 6). docs/viewer.md has the numbers.
#[test]
#[ignore = "the full cloud: minutes and gigabytes"]
fn cloud_in_the_viewer() {
    let particles: u32 = knob("KASUMI_CLOUD_PARTICLES", 75_290);
    let res: u32 = knob("KASUMI_CLOUD_RES", 16);
    let texels: u32 = knob("KASUMI_CLOUD_TEXELS", 1024);
    let gamma: f32 = knob("KASUMI_CLOUD_GAMMA", 6.0);
    let overlap: f32 = knob("KASUMI_CLOUD_OVERLAP", 6.0);
    let max_splats: usize = knob("KASUMI_CLOUD_MAX_SPLATS", 40_000_000);
    let assets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/cloud.ron");
    let text = std::fs::read_to_string(&assets).expect("assets/cloud.ron");
    let text = text.replace(
        "Cloud(seed: 1, particles: 75290)",
        &format!(
            "Cloud(seed: 1, particles: {particles}, template_resolution: {res}, gamma: {gamma}, overlap: {overlap})"
        ),
    );
    let t = std::time::Instant::now();
    let scene = kasumi_scenes::file::parse(&text, &assets).and_then(|f| f.build(&assets)).expect("builds");
    println!(
        "cloud: {particles} particles × {res}³, γ {gamma}, overlap {overlap}, buffer {texels} texels: built in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    // Optical depth across one level-0 cell (docs/model.md §3.6: the half-step self-shadow is first
    // order only for τ ≲ 0.5).
    let mut tau: Vec<f32> = scene
        .volumes
        .iter()
        .map(|v| {
            let grid = &scene.grids[v.grid];
            let cell = (v.transform.scale / grid.dims().as_vec3()).max_element();
            scene.material_of(v).gamma * v.density_scale * grid.max_density() * cell
        })
        .collect();
    tau.sort_by(f32::total_cmp);
    let q = |f: f64| tau[((tau.len() - 1) as f64 * f) as usize];
    println!("τ per level-0 cell (densest cell): median {:.2}, 90% {:.2}, max {:.2}", q(0.5), q(0.9), q(1.0));
    let mut state = ViewerState::new(scene, None).expect("valid");
    state.settings.light.resolution = BufferResolution::Texels(texels);
    let size = [800, 600];
    let mut refined_splats = 0;
    for mode in [FrameMode::Interactive, FrameMode::Refined] {
        let (settings, internal) = state.frame_settings(mode, size);
        let scene = state.scene_for_size(internal[0], internal[1]);
        let ls = settings.lod.expect("the viewer's frames use level of detail");
        let t = std::time::Instant::now();
        let lod = Lod::new(&scene, &ls).expect("mip chains");
        let (coarse, stats) = lod.apply(&scene, &scene.view(), &ls);
        let texels = light_pass::texels_at_volumes(&scene, &settings.light).expect("texels");
        let (light, light_stats) = lod.apply_light(&scene, &ls, &texels, None);
        let occupied = |s: &kasumi_core::Scene| -> usize {
            let per_grid: Vec<usize> = s.grids.iter().map(|g| Occupancy::of(g).len()).collect();
            s.volumes.iter().map(|v| per_grid[v.grid]).sum()
        };
        let splats = occupied(&coarse);
        println!(
            "{mode:?} ({}×{} internal): {splats} splats (before culling), view levels {:?}; {} light records, light \
             levels {:?} ({:.1} s)",
            internal[0],
            internal[1],
            stats.per_level,
            occupied(&light),
            light_stats.per_level,
            t.elapsed().as_secs_f64()
        );
        if mode == FrameMode::Refined {
            refined_splats = splats;
        }
    }
    let backend = match GpuContext::new(&AdapterRequest::from_env()) {
        Ok(context) => BenchCompositor::GpuView(Box::new(context)),
        Err(e) => {
            println!("no GPU adapter ({e}): the CPU compositor");
            BenchCompositor::Cpu
        }
    };
    let t = std::time::Instant::now();
    let report = bench::run(state.clone(), size, &backend, FrameMode::Interactive).expect("bench runs");
    println!("{report}(bench {:.1} s)", t.elapsed().as_secs_f64());
    if refined_splats > max_splats {
        println!("refined frame skipped: {refined_splats} splats > KASUMI_CLOUD_MAX_SPLATS = {max_splats}");
        return;
    }
    let (compositor, why) = Compositor::auto();
    if let Some(why) = why {
        println!("no GPU compositor ({why})");
    }
    let mut stages = SplatStages::new(compositor);
    let (settings, internal) = state.frame_settings(FrameMode::Refined, size);
    let t = std::time::Instant::now();
    stages.update(&state.scene, internal, &settings, false).expect("updates");
    let image = stages.composite().expect("composites");
    assert_eq!([image.width(), image.height()], size);
    let times = stages.times();
    println!(
        "refined frame: {:.1} s ({} splats; light pass {:.1} s, view pass {:.1} s, {} {:.1} s)",
        t.elapsed().as_secs_f64(),
        stages.splat_count(),
        times.light_pass,
        times.view_pass,
        stages.compositor().describe(),
        times.composite
    );
}

/// With instance merging the stages run on the merged scene: the image equals a direct render
/// with the same merge, a camera move needs neither a new merge nor the light pass, and turning
/// merging off gives the unmerged render back.
#[test]
fn merged_stages_match_a_direct_render_and_keep_the_merge() {
    let mut s = ViewerState::new(test_scenes::many_boxes(200, 96, 72), None).expect("valid");
    assert!(s.settings.merge.is_none(), "a small scene opens unmerged");
    let merged = SplatSettings { merge: Some(kasumi_core::merge::MergeSettings::with_cells(24)), ..s.settings };
    let mut stages = cpu_stages();
    let ran = stages.update(&s.scene, [96, 72], &merged, false).unwrap();
    assert!(ran.light_pass && ran.view);
    let unmerged_splats = {
        let mut full = cpu_stages();
        full.update(&s.scene, [96, 72], &s.settings, false).unwrap();
        full.splat_count()
    };
    assert!(stages.splat_count() < unmerged_splats, "{} vs {unmerged_splats}", stages.splat_count());
    assert_matches_direct(&s, &mut stages, &merged);

    s.edit_orbit(|o| o.rotate(0.5, 0.1));
    let ran = stages.update(&s.scene, [96, 72], &merged, false).unwrap();
    assert!(!ran.light_pass && ran.view, "a camera move on the merged scene needs only the view: {ran:?}");
    assert_matches_direct(&s, &mut stages, &merged);

    let ran = stages.update(&s.scene, [96, 72], &s.settings, false).unwrap();
    assert!(ran.light_pass && ran.view, "unmerging starts over: {ran:?}");
    assert_eq!(stages.splat_count(), unmerged_splats);
    assert_matches_direct(&s, &mut stages, &s.settings);
}

/// Merged glowing particles keep their derived absorbing-emissive material through the stages'
/// edits, and an edit of the temperature map (whose colours the merged grid holds) merges anew.
#[test]
fn merged_emitters_follow_edits_of_their_temperature_map() {
    let mut s = ViewerState::new(test_scenes::glowing_boxes(200, 96, 72), None).expect("valid");
    let merged = SplatSettings { merge: Some(kasumi_core::merge::MergeSettings::with_cells(24)), ..s.settings };
    let mut stages = cpu_stages();
    stages.update(&s.scene, [96, 72], &merged, false).unwrap();
    assert_matches_direct(&s, &mut stages, &merged);
    let before = stages.composite().expect("composites").clone();
    if let kasumi_core::scene::MaterialKind::Temperature { map } = &mut s.scene.materials[0].kind {
        map.intensity *= 2.0;
    }
    let ran = stages.update(&s.scene, [96, 72], &merged, false).unwrap();
    assert!(ran.view, "{ran:?}");
    assert_matches_direct(&s, &mut stages, &merged);
    let e = rel_l2(stages.composite().expect("composites"), &before).expect("comparable");
    assert!(e > 0.1, "a brighter map brightens the merged glow: relL2 {e}");
}

/// The viewer opens on the paper's cloud, merged (its 308 M voxels would be 150 M splats).
#[test]
fn the_default_scene_is_the_papers_cloud_and_opens_merged() {
    let loaded = scene_io::load(None).expect("the default scene loads");
    assert_eq!(loaded.scene.volumes.len(), 75_290);
    let s = ViewerState::new(loaded.scene, None).expect("valid");
    assert_eq!(s.settings.merge.map(|m| m.cells), Some(kasumi_viewer::state::MERGE_CELLS));
}

/// A sequence's frames, as the viewer's Sequence panel shows them: each built from the file,
/// seen from the camera it keys, and drawn by the same stages after a reset.
#[test]
fn the_viewer_shows_each_frame_of_a_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seq.ron");
    std::fs::write(
        &path,
        r#"(version: 1, film: (width: 32, height: 24),
            camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Orthographic(height: 4)),
            lights: [Directional(direction: (0, -1, 0), irradiance: (2, 2, 2))],
            materials: [(name: "m", gamma: 1.0, kind: Phase(albedo: (0.8, 0.8, 0.8), phase: Isotropic))],
            grids: [(name: "g", source: Constant(dims: (4, 4, 4), density: 1.0))],
            volumes: [(grid: "g", material: "m", transform: (size: (1, 1, 1)))],
            animation: (frames: (1, 2), tracks: {
                "camera.position": [(1, (0.0, 0.0, 5.0)), (2, (1.0, 0.0, 5.0))],
                "camera.target": [(1, (0.0, 0.0, 0.0)), (2, (1.0, 0.0, 0.0))],
            }))"#,
    )
    .unwrap();
    let loaded = scene_io::load(Some(&path)).unwrap();
    let mut s = ViewerState::new(loaded.scene.clone(), loaded.path.clone()).unwrap();
    let mut stages = cpu_stages();
    let settings = SplatSettings::default();
    stages.update(&s.scene_for_size(32, 24), [32, 24], &settings, false).unwrap();
    let first = stages.composite().unwrap().clone();
    s.show_frame(scene_io::frame(&loaded.file, loaded.path.as_deref(), 2).unwrap()).unwrap();
    assert_eq!(s.scene.camera.position, Vec3::new(1.0, 0.0, 5.0));
    assert!((s.orbit.position() - s.scene.camera.position).length() < 1e-4, "the orbit follows");
    stages.reset();
    stages.update(&s.scene_for_size(32, 24), [32, 24], &settings, false).unwrap();
    let second = stages.composite().unwrap();
    // One unit to the right at 6 pixels a unit: the box's left edge moves 6 pixels left.
    let left = |img: &kasumi_core::Image| (0..32).find(|&x| img.get(x, 12).w > 0.01).unwrap();
    assert_eq!(left(&first) - left(second), 6);
    let e = scene_io::frame(&loaded.file, loaded.path.as_deref(), 3).unwrap_err().to_string();
    assert!(e.contains("seq.ron") && e.contains("outside the scene's frames 1..=2"), "{e}");
}

/// Saving keeps the file's own lights as written, so a sky stays one `Sky` entry, until a
/// light is edited; then the edited directional lights are written one by one.
#[test]
fn saving_keeps_a_sky_unless_a_light_was_edited() {
    let text = r#"(version: 1, film: (width: 16, height: 12),
        camera: (position: (0, 0, 5), target: (0, 0, 0), up: (0, 1, 0), projection: Perspective(fov_y_deg: 40)),
        lights: [Sky(zenith: (0.3, 0.5, 1.0), horizon: (1, 1, 1), directions: Some(16))],
        materials: [(name: "m", gamma: 1.0, kind: Phase(albedo: (0.8, 0.8, 0.8), phase: Isotropic))],
        grids: [(name: "g", source: Constant(dims: (2, 2, 2), density: 1.0))],
        volumes: [(grid: "g", material: "m", transform: (size: (1, 1, 1)))])"#;
    let file = kasumi_scenes::file::parse(text, std::path::Path::new("sky.ron")).unwrap();
    let mut scene = file.build(std::path::Path::new("sky.ron")).unwrap();
    assert_eq!(scene.lights.len(), 8, "the 8 directions above the black ground");
    let origin = std::path::Path::new("sky.ron");
    let (kept, _) = scene_io::edited_file(&file, origin, &scene, [16, 12]);
    assert_eq!(kept.lights, file.lights);
    scene.lights.pop();
    let (edited, _) = scene_io::edited_file(&file, origin, &scene, [16, 12]);
    assert_eq!(edited.lights.len(), 7);
    assert!(matches!(edited.lights[0], kasumi_scenes::file::LightEntry::Directional { .. }));
}
