//! Mip levels against level 0: the optical depth and transmittance of bundles of rays through
//! the trilinear fields, and splat images, for density- and transmittance-averaged levels. The
//! tables of docs/PERFORMANCE.md §"Level of detail":
//! `cargo test --release -p kasumi-core --test lod -- --nocapture`.

use std::sync::Arc;

use glam::{Quat, UVec3, Vec3};
use kasumi_core::lod::{MipChain, MipFilter, downsample};
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::scene::{Camera, Grid, Light, Material, MaterialKind, Phase, Projection, Transform};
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
    let mut s = test_scenes::homogeneous_cube(size, size);
    s.camera = Camera {
        position: Vec3::new(0.6, 0.5, 2.6),
        target: Vec3::ZERO,
        up: Vec3::Y,
        projection: Projection::Perspective { fov_y_deg: 30.0 },
    };
    s.grids = vec![Arc::new(grid)];
    s.materials = vec![Material {
        name: "field".into(),
        gamma: 6.0,
        kind: MaterialKind::Phase { albedo: Vec3::splat(0.9), phase: Phase::HenyeyGreenstein { g: 0.4 } },
        emission: Vec3::ZERO,
        attenuation: None,
    }];
    s.volumes[0].transform = Transform::centred(Vec3::ZERO, Vec3::splat(1.1), Quat::from_rotation_y(0.5));
    s.lights = vec![Light::Directional {
        direction: Vec3::new(0.5, -0.8, -0.3).normalize(),
        irradiance: Vec3::new(3.0, 2.8, 2.5),
    }];
    s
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
    use kasumi_core::lod::{Lod, LodSettings};
    use kasumi_core::progress::NoProgress;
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
        let lod = LodSettings { bias, ..LodSettings::default() };
        let (_, stats) = Lod::new(&s, &lod).unwrap().apply(&s, &s.view(), &lod);
        let (img, t) = render_splat(&s, &SplatSettings { lod: Some(lod), ..SplatSettings::default() }).unwrap();
        let e = rel_l2(&img, &reference).unwrap();
        println!(
            "| bias {bias} | {:?} | {:.2}% | {:.2}% | {:.3} |",
            stats.per_level,
            100.0 * e,
            100.0 * rel_l2(&img, &img_off).unwrap(),
            t.total()
        );
        assert!(stats.per_level[0] < s.volumes.len() / 2, "most spheres are sub-pixel: {:?}", stats.per_level);
        added.push(e - e_off);
    }
    assert!(added.windows(2).all(|w| w[0] <= w[1] + 1e-3), "error must grow with the bias: {added:?}");
    // The default bias (0.5) must stay close to LOD off; bias 1 is the faster, coarser choice.
    assert!(added[0] < 0.01, "bias 0.5 adds {:.2}%", 100.0 * added[0]);
    assert!(added[1] < 0.06, "bias 1 adds {:.2}%", 100.0 * added[1]);
}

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
