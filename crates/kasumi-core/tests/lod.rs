//! Mip levels against level 0: the optical depth and transmittance of bundles of rays through
//! the trilinear fields, and splat images, for density- and transmittance-averaged levels. The
//! tables of docs/PERFORMANCE.md §"Level of detail":
//! `cargo test --release -p kasumi-core --test lod -- --nocapture`.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use kasumi_core::lod::{MipChain, MipFilter, downsample};
use kasumi_core::merge::MergeSettings;
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::scene::{Grid, Light};
use kasumi_core::{Scene, procedural, test_scenes};

/// Optical depth per unit density along the ray `o + t·d` (unit-cube units, `|d| = 1`)
/// through the trilinear field of `g`, midpoint rule with `steps` steps over `[0, len]`.
fn line_integral(g: &Grid, o: Vec3, d: Vec3, len: f32, steps: u32) -> f32 {
    let h = len / steps as f32;
    (0..steps).map(|i| g.sample_density(o + d * (h * (i as f32 + 0.5)))).sum::<f32>() * h
}

/// Errors of `coarse` against `fine` over parallel rays along `d` crossing the whole support,
/// gathered into footprints one coarse cell wide (4×4 rays each), with `k` the optical depth
/// per unit length and unit density (unit-cube units): (relative error of the total `∫τ dA`,
/// mean |ΔT̄| over footprints with T̄ the footprint's mean transmittance, max |ΔT̄|).
fn bundle_errors(fine: &Grid, coarse: &Grid, d: Vec3, k: f32) -> (f64, f64, f64) {
    let d = d.normalize();
    let a = d.any_orthonormal_vector();
    let b = d.cross(a);
    let centre = Vec3::splat(0.5);
    let footprints = coarse.dims().max_element() * 2;
    let width = 1.8 / footprints as f32; // the support's shadow is inside 1.8 × 1.8
    let (mut tf, mut tc, mut sum_dt, mut max_dt) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let steps = fine.dims().max_element() * 8;
    for fy in 0..footprints {
        for fx in 0..footprints {
            let (mut mf, mut mc) = (0.0f64, 0.0f64);
            for s in 0..16 {
                let p = Vec3::new((s % 4) as f32 + 0.5, (s / 4) as f32 + 0.5, 0.0) / 4.0;
                let (x, y) = ((fx as f32 + p.x) * width - 0.9, (fy as f32 + p.y) * width - 0.9);
                let o = centre + a * x + b * y - d * 1.0;
                let (f, c) = (line_integral(fine, o, d, 2.0, steps), line_integral(coarse, o, d, 2.0, steps));
                tf += f64::from(f);
                tc += f64::from(c);
                mf += f64::from((-k * f).exp()) / 16.0;
                mc += f64::from((-k * c).exp()) / 16.0;
            }
            sum_dt += (mf - mc).abs();
            max_dt = max_dt.max((mf - mc).abs());
        }
    }
    ((tc - tf) / tf, sum_dt / f64::from(footprints * footprints), max_dt)
}

#[test]
fn density_levels_keep_the_optical_depth_of_every_bundle() {
    let fine = procedural::asymmetric_field(UVec3::splat(32), 1.0).unwrap();
    let chain = MipChain::build(Arc::new(fine.clone()), 2).unwrap();
    let oblique = Vec3::new(0.5, -0.8, -0.3);
    println!("| filter | level | τ per fine cell | ∫τ dA rel. error | mean abs ΔT̄ | max abs ΔT̄ |");
    println!("|---|---|---|---|---|---|");
    for tau_cell in [0.05f32, 0.25, 1.0] {
        let k = tau_cell * 32.0; // per unit-cube length at unit density
        for level in 1..=2usize {
            let density = &chain.levels()[level];
            let transmittance = (0..level).try_fold(fine.clone(), |g, l| {
                downsample(&g, MipFilter::Transmittance { tau_per_cell: tau_cell * (1u32 << l) as f32 })
            });
            let transmittance = transmittance.unwrap();
            for (name, coarse) in [("density", density.as_ref()), ("transmittance", &transmittance)] {
                let (e_tau, mean_dt, max_dt) = bundle_errors(&fine, coarse, oblique, k);
                println!("| {name} | {level} | {tau_cell} | {:.3}% | {mean_dt:.4} | {max_dt:.4} |", 100.0 * e_tau);
                if name == "density" {
                    // Mass is kept exactly, so the total optical depth of all parallel rays is too
                    // (up to the midpoint rule and the bundle sampling).
                    assert!(e_tau.abs() < 0.005, "level {level}, τ {tau_cell}: ∫τ dA off by {e_tau}");
                }
                // First order: at τ ≤ 0.25 per fine cell the footprint transmittance moves little.
                if tau_cell <= 0.25 {
                    assert!(max_dt < 0.05 * level as f64, "{name} level {level} τ {tau_cell}: max ΔT̄ {max_dt}");
                }
            }
        }
    }
}

/// [`procedural::asymmetric_field`] at `n³` in a rotated box, HG medium, one oblique light,
/// perspective camera at `size²` pixels (the convergence scene of `splat_reference`).
fn analytic(grid: Grid, size: u32) -> Scene {
    test_scenes::field_in_rotated_box(grid, size)
}

#[test]
fn splat_images_of_coarser_levels() {
    // 64³ cells are ~0.8 px at 48×48: level 1 is ~1.6 px, level 2 ~3.2 px.
    let size = 48;
    let fine = procedural::asymmetric_field(UVec3::splat(64), 1.0).unwrap();
    let (base, _) = render_splat(&analytic(fine.clone(), size), &SplatSettings::default()).unwrap();
    let tau_cell = 6.0 * 1.1 / 64.0; // γ · box / n, optical depth per unit density per cell
    println!("| filter | level | relL2 vs level 0 | splat time (s) |");
    println!("|---|---|---|---|");
    let mut errors = Vec::new();
    for filter in ["density", "transmittance"] {
        let mut g = fine.clone();
        for level in 1..=2u32 {
            let f = if filter == "density" {
                MipFilter::Density
            } else {
                MipFilter::Transmittance { tau_per_cell: tau_cell * (1u32 << (level - 1)) as f32 }
            };
            g = downsample(&g, f).unwrap();
            let (img, t) = render_splat(&analytic(g.clone(), size), &SplatSettings::default()).unwrap();
            let e = rel_l2(&img, &base).unwrap();
            println!("| {filter} | {level} | {:.2}% | {:.3} |", 100.0 * e, t.total());
            errors.push(e);
        }
    }
    // Level 1 (cells ≈ 1.6 px) stays close; both filters are first order.
    assert!(errors[0] < 0.05, "density level 1: {}", errors[0]);
    assert!(errors[0] < errors[1], "level 2 must be further than level 1: {errors:?}");
}

#[test]
fn lod_on_many_sub_pixel_spheres() {
    use kasumi_core::NoProgress;
    use kasumi_core::lod::{LightLevels, Lod, LodSettings};
    use kasumi_core::reference::{self, ReferenceSettings};
    // 1,500 spheres of 8³ cells, each cell 0.1–0.3 px: LOD draws them 1–3 levels coarser.
    let s = test_scenes::many_boxes(1500, 96, 72);
    let settings = ReferenceSettings { spp: 2, ..ReferenceSettings::default() };
    let reference = reference::render(&s, &settings, &NoProgress).unwrap();
    let off = SplatSettings { lod: None, ..SplatSettings::default() };
    let (img_off, t_off) = render_splat(&s, &off).unwrap();
    let e_off = rel_l2(&img_off, &reference).unwrap();
    println!("| LOD | instances per level | relL2 vs reference | relL2 vs LOD off | splat time (s) |");
    println!("|---|---|---|---|---|");
    println!("| off | - | {:.2}% | - | {:.3} |", 100.0 * e_off, t_off.total());
    let mut added = Vec::new();
    for bias in [0.5, 1.0, 2.0] {
        let mut errors = Vec::new();
        for light_levels in [LightLevels::Separate, LightLevels::SameAsView] {
            let lod = LodSettings { bias, light_levels, ..LodSettings::default() };
            let (_, stats) = Lod::new(&s, &lod).unwrap().apply(&s, &s.view(), &lod);
            let (img, t) = render_splat(&s, &SplatSettings { lod: Some(lod), ..SplatSettings::default() }).unwrap();
            let e = rel_l2(&img, &reference).unwrap();
            println!(
                "| bias {bias}, light {light_levels:?} | {:?} | {:.2}% | {:.2}% | {:.3} (light {:.3}) |",
                stats.per_level,
                100.0 * e,
                100.0 * rel_l2(&img, &img_off).unwrap(),
                t.total(),
                t.light_pass
            );
            assert!(stats.per_level[0] < s.volumes.len() / 2, "most spheres are sub-pixel: {:?}", stats.per_level);
            errors.push(e);
        }
        // Reading Ti from level 0 instead of the view level adds little (here it removes some).
        assert!(errors[0] < errors[1] + 0.005, "bias {bias}: separate {errors:?}");
        added.push(errors[0] - e_off);
    }
    assert!(added.windows(2).all(|w| w[0] <= w[1] + 1e-3), "error must grow with the bias: {added:?}");
    // The default bias (0.5) must stay close to LOD off; bias 1 is the faster, coarser choice,
    // whose cells of 0.4–1.2 px lose what the box-filtered level 0 resolves (4.6% from the
    // reference: it adds 7.3%, 2026-12-24).
    assert!(added[0] < 0.01, "bias 0.5 adds {:.2}%", 100.0 * added[0]);
    assert!(added[1] < 0.08, "bias 1 adds {:.2}%", 100.0 * added[1]);

    // Merging every sphere into one grid (kasumi_core::merge): the spheres span about 80 px,
    // so 64 cells are about a pixel each.
    let mut merged = Vec::new();
    for cells in [16, 32, 64] {
        let settings = SplatSettings { merge: Some(MergeSettings::with_cells(cells)), ..SplatSettings::default() };
        let kasumi_core::pipeline::StreamReport { view: stream_view, stream, .. } =
            kasumi_core::pipeline::splat_stream(&s, &settings).unwrap();
        let (img, t) = render_splat(&s, &settings).unwrap();
        let e = rel_l2(&img, &reference).unwrap();
        println!(
            "| merged, {cells} cells | {} splats ({}×{}) | {:.2}% | {:.2}% | {:.3} |",
            stream.splats.len(),
            stream_view.width,
            stream_view.height,
            100.0 * e,
            100.0 * rel_l2(&img, &img_off).unwrap(),
            t.total()
        );
        merged.push(e);
    }
    assert!(merged.windows(2).all(|w| w[1] <= w[0] + 1e-3), "finer merged grids must not be worse: {merged:?}");
    assert!(merged[2] - e_off < MERGED_64_ADDS, "64 merged cells add {:.2}%", 100.0 * (merged[2] - e_off));
}

/// What merging the 1,500 sub-pixel spheres into 64 cells may add to their relL2: measured
/// +22.3 points over their box-filtered level 0 (docs/lod.md §5). Sparse clumps are where merging fails: a clump is more
/// transparent than its mass spread over a merged cell (the mean of `exp(−τ)` exceeds
/// `exp(−mean τ)`), so the merged spheres come out too opaque.
const MERGED_64_ADDS: f64 = 0.25;

/// At the default bias the core test scenes (cells of a pixel or more) are drawn at level 0, so
/// LOD on by default leaves their measured errors (`splat_reference`) unchanged.
#[test]
fn default_lod_keeps_the_core_scenes_at_level_0() {
    use kasumi_core::lod::{Lod, LodSettings};
    let lod = LodSettings::default();
    for (name, s) in [
        ("homogeneous_cube", test_scenes::homogeneous_cube(128, 128)),
        ("hg_medium", test_scenes::hg_medium(128, 128)),
        ("overlapping_spheres", test_scenes::overlapping_spheres(128, 128)),
        ("emissive_in_scattering", test_scenes::emissive_in_scattering(128, 128)),
        ("point_light", test_scenes::point_light(128, 128)),
        ("phong_sphere", test_scenes::phong_sphere(128, 128)),
        ("thin_voxels", test_scenes::thin_voxels(128, 128)),
        ("asymmetric_two_lights", test_scenes::asymmetric_two_lights(128, 128)),
        ("analytic 64³", analytic(procedural::asymmetric_field(UVec3::splat(64), 1.0).unwrap(), 112)),
    ] {
        let (_, stats) = Lod::new(&s, &lod).unwrap().apply(&s, &s.view(), &lod);
        assert_eq!(stats.per_level[0], s.volumes.len(), "{name}: {:?}", stats.per_level);
    }
}

/// `splat_stream` with the light pass at the view level (`LightLevels::SameAsView`) is the
/// single-level pipeline, splat for splat: levels applied once, light pass and view pass on
/// the same coarse scene.
#[test]
fn same_level_in_both_passes_is_the_single_level_pipeline() {
    use kasumi_core::light_pass;
    use kasumi_core::lit::LitScene;
    use kasumi_core::lod::{LightLevels, Lod, LodSettings};
    use kasumi_core::pipeline::splat_stream;
    use kasumi_core::splat::SplatStream;
    use kasumi_core::view_pass::ViewPass;
    for (name, s) in
        [("many_boxes", test_scenes::many_boxes(300, 96, 72)), ("point_light", test_scenes::point_light(48, 48))]
    {
        let lod = LodSettings { light_levels: LightLevels::SameAsView, bias: 1.0, ..LodSettings::default() };
        // The stages below do not refine.
        let settings = SplatSettings { lod: Some(lod), refine: None, ..SplatSettings::default() };
        let kasumi_core::pipeline::StreamReport { view, stream, .. } = splat_stream(&s, &settings).unwrap();
        let (coarse, stats) = Lod::new(&s, &lod).unwrap().apply(&s, &view, &lod);
        let mut lit = LitScene::new(&coarse);
        light_pass::run(&coarse, &settings.light, &mut lit).unwrap();
        let mut old = SplatStream::default();
        ViewPass::new().run(&coarse, &lit, &view, &mut old);
        assert!(!old.splats.is_empty(), "{name}");
        assert_eq!(stream, old, "{name} (levels {:?})", stats.per_level);
    }
}

/// With separate levels the light pass does not read the camera: two views give the same
/// light stage, and a view whose levels equal the light levels draws exactly the records.
#[test]
fn separate_light_levels_do_not_depend_on_the_camera() {
    use kasumi_core::lod::{LightLevels, Lod, LodSettings};
    use kasumi_core::pipeline::light_stage;
    let s = test_scenes::many_boxes(1500, 96, 72);
    let lod = LodSettings { light_levels: LightLevels::Separate, ..LodSettings::default() };
    let settings = SplatSettings { lod: Some(lod), ..SplatSettings::default() };
    let chains = Lod::new(&s, &lod).unwrap();
    let mut far = s.clone();
    // A smaller film: every pixel covers more of the scene (the camera may be orthographic).
    (far.film.width, far.film.height) = (24, 18);
    let a = light_stage(&s, Some(&chains), &settings, &s.view()).unwrap();
    let b = light_stage(&far, Some(&chains), &settings, &far.view()).unwrap();
    assert_eq!(a.lit, b.lit);
    assert_eq!(a.scene.grids, b.scene.grids);
    // The far camera draws coarser levels than the near one; the light pass keeps its own.
    let coarse = |x: &Scene| {
        let (_, stats) = chains.apply(x, &x.view(), &lod);
        x.volumes.len() - stats.per_level[0]
    };
    assert!(coarse(&far) > coarse(&s), "the coarse view must coarsen more instances");
}

/// With light levels that follow the view (`LightLevels::FollowView`) the light pass models no
/// more than the view draws: a far view gets a coarser shadow texel and lights fewer cells, no
/// instance is lit finer than it is drawn, and `Stages` re-runs the light pass for a camera
/// move that changes the view levels, its stream then equal to a one-shot render of that view
/// (and with `Separate` the same moves never re-run it).
#[test]
fn followed_light_levels_light_what_the_view_draws() {
    use kasumi_core::Stages;
    use kasumi_core::lod::{LightLevels, Lod, LodSettings};
    use kasumi_core::pipeline::{light_stage, splat_stream};
    let s = test_scenes::many_boxes(1500, 96, 72);
    let lod = LodSettings { light_levels: LightLevels::FollowView, ..LodSettings::default() };
    let settings = SplatSettings { lod: Some(lod), ..SplatSettings::default() };
    let chains = Lod::new(&s, &lod).unwrap();
    let mut far = s.clone();
    (far.film.width, far.film.height) = (24, 18);
    let view_levels =
        |x: &Scene| -> Vec<u32> { (0..x.volumes.len()).map(|i| chains.level(x, &x.view(), &lod, i)).collect() };
    let octaves = |x: &Scene| chains.light_octaves(x, &view_levels(x), lod.max_level);
    println!("light octaves: 96×72 {}, 24×18 {}", octaves(&s), octaves(&far));
    assert!(octaves(&far) > octaves(&s), "the far view must coarsen the shadow texel");
    let near_light = light_stage(&s, Some(&chains), &settings, &s.view()).unwrap();
    let far_light = light_stage(&far, Some(&chains), &settings, &far.view()).unwrap();
    assert!(
        far_light.lit.record_bytes() < near_light.lit.record_bytes(),
        "the far view lights fewer cells: {} vs {}",
        far_light.lit.record_bytes(),
        near_light.lit.record_bytes()
    );
    // No instance is lit finer than it is drawn: its light grid has at most its view grid's cells.
    let (drawn, _) = chains.apply(&far, &far.view(), &lod);
    for (i, v) in far_light.scene.volumes.iter().enumerate() {
        let lit = far_light.scene.grid_of(v).dims().element_product();
        let shown = drawn.grid_of(&drawn.volumes[i]).dims().element_product();
        assert!(lit <= shown, "volume {i}: lit at {lit} cells, drawn at {shown}");
    }

    let size = [s.film.width, s.film.height];
    let moved = |factor: f32| {
        let mut x = s.clone();
        let c = &mut x.camera;
        c.position = c.target + (c.position - c.target) * factor;
        x
    };
    let separate = SplatSettings { lod: Some(LodSettings { light_levels: LightLevels::Separate, ..lod }), ..settings };
    let (mut follow, mut fixed) = (Stages::new(), Stages::new());
    follow.update(&s, size, &settings, false).unwrap();
    fixed.update(&s, size, &separate, false).unwrap();
    for factor in [2.0, 4.0, 1.0] {
        let x = moved(factor);
        let ran = follow.update(&x, size, &settings, false).unwrap();
        assert!(ran.view && ran.light_pass, "×{factor}: the view levels changed, so the light levels did");
        assert_eq!(follow.stream().unwrap().1, &splat_stream(&x, &settings).unwrap().stream, "×{factor}");
        let ran = fixed.update(&x, size, &separate, false).unwrap();
        assert!(ran.view && !ran.light_pass, "×{factor}: separate light levels ignore the camera");
    }
}

/// The error of separate light levels against one level in both passes on the core scenes:
/// coarser shadow texels (`texels_per_cell` < 1) coarsen the light pass's level (cells of at
/// most one texel) while the view stays at level 0, against the reference. The table of
/// docs/lod.md §1: `cargo test --release --workspace --test lod light_levels_on_the_core -- --nocapture`.
#[test]
fn light_levels_on_the_core_scenes() {
    use kasumi_core::NoProgress;
    use kasumi_core::light_pass::{BufferResolution, LightPassSettings};
    use kasumi_core::lod::{LightLevels, LodSettings};
    use kasumi_core::reference::{self, ReferenceSettings};
    println!(
        "| scene | texels per cell | relL2 same level | relL2 separate | separate vs same | light pass same / separate (s) |"
    );
    println!("|---|---|---|---|---|---|");
    let size = 64;
    for (name, s) in [
        ("hg_medium", test_scenes::hg_medium(size, size)),
        ("overlapping_spheres", test_scenes::overlapping_spheres(size, size)),
        ("point_light", test_scenes::point_light(size, size)),
        ("asymmetric_two_lights", test_scenes::asymmetric_two_lights(size, size)),
    ] {
        let reference =
            reference::render(&s, &ReferenceSettings { spp: 2, ..ReferenceSettings::default() }, &NoProgress).unwrap();
        for tpc in [1.0, 0.5, 0.25] {
            let light = LightPassSettings {
                resolution: BufferResolution::Auto { texels_per_cell: tpc },
                ..LightPassSettings::default()
            };
            let run = |light_levels| {
                let lod = LodSettings { light_levels, ..LodSettings::default() };
                // Unrefined, so that both passes start from the stored cells.
                let settings = SplatSettings { light, lod: Some(lod), refine: None, ..SplatSettings::default() };
                render_splat(&s, &settings).unwrap()
            };
            let (same, t_same) = run(LightLevels::SameAsView);
            let (separate, t_sep) = run(LightLevels::Separate);
            let (e_same, e_sep) = (rel_l2(&same, &reference).unwrap(), rel_l2(&separate, &reference).unwrap());
            let between = rel_l2(&separate, &same).unwrap();
            println!(
                "| {name} | {tpc} | {:.2}% | {:.2}% | {:.2}% | {:.3} / {:.3} |",
                100.0 * e_same,
                100.0 * e_sep,
                100.0 * between,
                t_same.light_pass,
                t_sep.light_pass
            );
            if tpc == 1.0 {
                assert_eq!(between, 0.0, "{name}: level 0 in both passes must be today's image");
            }
            assert!(e_sep < e_same + 0.03, "{name} at {tpc} texels per cell: {e_sep} vs {e_same}");
        }
    }
}

/// The quality mapping meets its budgets on a small scene (one of the sweep's): each level's
/// settings add at most its budget of relL2 against the reference over the finest settings.
#[test]
fn quality_levels_meet_their_budgets_on_the_sub_pixel_spheres() {
    use kasumi_core::NoProgress;
    use kasumi_core::pipeline::Quality;
    use kasumi_core::reference::{self, ReferenceSettings};
    let s = test_scenes::many_boxes(1500, 96, 72);
    let reference =
        reference::render(&s, &ReferenceSettings { spp: 2, ..ReferenceSettings::default() }, &NoProgress).unwrap();
    let (finest, _) = render_splat(&s, &Quality::High.settings()).unwrap();
    let e_finest = rel_l2(&finest, &reference).unwrap();
    for q in Quality::ALL {
        let (img, t) = render_splat(&s, &q.settings()).unwrap();
        let added = rel_l2(&img, &reference).unwrap() - e_finest;
        println!("{}: +{:.2}% relL2, {:.3} s", q.name(), 100.0 * added, t.total());
        assert!(added <= q.budget(), "{}: adds {:.2}% > {:.2}%", q.name(), 100.0 * added, 100.0 * q.budget());
    }
    assert_eq!(Quality::for_target(0.04, 0.0), Some(Quality::Medium));
    assert_eq!(Quality::for_target(0.015, 0.0), Some(Quality::High));
    assert_eq!(Quality::for_target(0.001, 0.0), None);
    // With the scene's predicted error: what is left of the target is the budget.
    assert_eq!(Quality::for_target(0.05, 0.01), Some(Quality::Medium));
    assert_eq!(Quality::for_target(0.05, 0.049), None);
    assert_eq!(Quality::High.settings(), SplatSettings::default());
}

/// The light-space footprint: one directional texel for every instance (a cell edge at one
/// texel per cell), and for a point light a texel that grows with the distance, so far
/// instances get coarser light levels and near ones stay at level 0.
#[test]
fn light_texels_follow_the_light_space_footprint() {
    use kasumi_core::light_pass::{LightPassSettings, texels_at_volumes};
    use kasumi_core::lod::{Lod, LodSettings};
    let mut s = test_scenes::many_boxes(200, 64, 48);
    let settings = LightPassSettings::default();
    let texels = texels_at_volumes(&s, &settings).unwrap();
    let min_cell = s.volumes.iter().map(|v| v.transform.scale.min_element() / 8.0).fold(f32::INFINITY, f32::min);
    assert!(texels.iter().all(|&t| (t - texels[0]).abs() < 1e-6), "directional: one texel");
    assert!((texels[0] - min_cell).abs() < 0.02 * min_cell, "{} vs the smallest cell {min_cell}", texels[0]);
    // A point light at the cloud's edge: texels grow with the distance.
    s.lights = vec![Light::Point { position: Vec3::new(-2.0, 0.0, 0.0), intensity: Vec3::splat(5.0) }];
    let texels = texels_at_volumes(&s, &settings).unwrap();
    let dist = |i: usize| (s.volume_bounds(i).centre() - Vec3::new(-2.0, 0.0, 0.0)).length();
    let (near, far) = (0..s.volumes.len())
        .fold((0, 0), |(n, f), i| (if dist(i) < dist(n) { i } else { n }, if dist(i) > dist(f) { i } else { f }));
    assert!(texels[far] > 1.5 * texels[near], "far {} vs near {}", texels[far], texels[near]);
    let lod = LodSettings { light_bias: 4.0, ..LodSettings::default() };
    let chains = Lod::new(&s, &lod).unwrap();
    assert!(chains.light_level(&s, &lod, texels[far], far) >= chains.light_level(&s, &lod, texels[near], near));
}

/// What the optical-depth cap of the level of detail (`LodSettings::max_tau`, 0.5) holds back:
/// on sub-pixel spheres whose coarser cells grow thicker than the cap (the 1,500 spheres at
/// 48×36 with γ ×4, the 400 spheres at 64×48), letting them coarsen to τ 2 a cell draws them
/// up to 1.6 points further from the reference (20.9% against 19.3%, 20.1% against 18.8%,
/// 2026-12-24) for no time the suite can see, and where the cap does not bind (the 1,500 spheres
/// at 96×72) it changes nothing. A coarse cell that averages its children's density is more
/// opaque than they are (the mean of `e^(−τ)` exceeds `e^(−mean τ)`), the more so the thicker
/// it is; the first-order self-shadow adds to that.
#[test]
fn the_optical_depth_cap_keeps_dense_sub_pixel_spheres_fine() {
    use kasumi_core::NoProgress;
    use kasumi_core::lod::{Lod, LodSettings};
    use kasumi_core::reference::{self, ReferenceSettings};
    println!("| spheres | film | γ × | max_tau | instances per level | relL2 |\n|---|---|---|---|---|---|");
    for (count, w, h, k, binds) in [(1500, 96, 72, 1.0, false), (1500, 48, 36, 4.0, true), (400, 64, 48, 1.0, true)] {
        let mut s = test_scenes::many_boxes(count, w, h);
        for m in &mut s.materials {
            m.gamma *= k;
        }
        let reference =
            reference::render(&s, &ReferenceSettings { spp: 2, ..ReferenceSettings::default() }, &NoProgress).unwrap();
        let errors: Vec<(Vec<usize>, f64)> = [0.5, 2.0]
            .into_iter()
            .map(|max_tau| {
                let lod = LodSettings { max_tau, ..LodSettings::default() };
                let (_, stats) = Lod::new(&s, &lod).unwrap().apply(&s, &s.view(), &lod);
                let (img, _) = render_splat(&s, &SplatSettings { lod: Some(lod), ..SplatSettings::default() }).unwrap();
                let e = rel_l2(&img, &reference).unwrap();
                println!("| {count} | {w}×{h} | {k} | {max_tau} | {:?} | {:.2}% |", stats.per_level, 100.0 * e);
                (stats.per_level, e)
            })
            .collect();
        let [(capped_levels, capped), (free_levels, free)] = [errors[0].clone(), errors[1].clone()];
        assert_eq!(
            capped_levels != free_levels,
            binds,
            "{count} spheres at {w}×{h}: {capped_levels:?} {free_levels:?}"
        );
        if binds {
            assert!(free > capped + 0.01, "{count} spheres at {w}×{h}: τ 2 a cell {free} against {capped}");
        } else {
            assert!((free - capped).abs() < 1e-9, "{count} spheres at {w}×{h}: {free} against {capped}");
        }
    }
}
