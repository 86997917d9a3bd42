//! The splat method against the reference ray marcher: convergence with resolution, the
//! per-box failure on interpenetrating boxes, a camera inside a volume. The per-scene table of
//! docs/method.md is `table` (ignored, ~3 minutes):
//! `cargo test --release -p kasumi-core --test splat_reference -- --ignored --nocapture`.

use std::time::Instant;

use glam::{UVec3, Vec3};
use kasumi_core::NoProgress;
use kasumi_core::metrics::{rel_l2, rel_l2_blocks};
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::procedural;
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::scene::{Camera, Light, Projection};
use kasumi_core::variation::Param;
use kasumi_core::{Image, Scene, test_scenes};

/// The reference at `spp × spp` rays per pixel (default steps): 2 in the regular tests to
/// keep them fast, the default 4 in `table`.
fn reference_spp(s: &Scene, spp: u32) -> (Image, f64) {
    let t = Instant::now();
    let img = reference::render(s, &ReferenceSettings { spp, ..ReferenceSettings::default() }, &NoProgress).unwrap();
    (img, t.elapsed().as_secs_f64())
}

fn reference(s: &Scene) -> (Image, f64) {
    reference_spp(s, 2)
}

/// The image's power: its RGB summed over the pixels.
fn power(image: &Image) -> f64 {
    image.pixels().iter().map(|p| f64::from(p.x + p.y + p.z)).sum()
}

fn splat(s: &Scene, settings: &SplatSettings) -> (Image, f64) {
    let (img, t) = render_splat(s, settings).unwrap();
    (img, t.total())
}

/// The analytic [`procedural::asymmetric`] field sampled at `n³` in a rotated box: HG medium,
/// one oblique light, perspective camera framing it at `size²` pixels.
fn analytic(n: u32, size: u32) -> Scene {
    test_scenes::field_in_rotated_box(procedural::asymmetric_field(UVec3::splat(n), 1.0).unwrap(), size)
}

/// The convergence table: the splat images of 16³, 32³, 64³ samplings against the reference
/// of the 64³ one at `size²` pixels.
fn convergence(size: u32, spp: u32) -> Vec<f64> {
    let (r, rt) = reference_spp(&analytic(64, size), spp);
    println!("reference (64³): {rt:.2} s");
    println!("| grid | relL2 | relL2 (4×4 blocks) | splat time |");
    println!("|---|---|---|---|");
    let mut errors = Vec::new();
    for n in [16, 32, 64] {
        let (img, t) = splat(&analytic(n, size), &SplatSettings::default());
        let (e, eb) = (rel_l2(&img, &r).unwrap(), rel_l2_blocks(&img, &r, 4).unwrap());
        println!("| {n}³ | {:.2}% | {:.2}% | {t:.3} s |", 100.0 * e, 100.0 * eb);
        errors.push(e);
    }
    errors
}

#[test]
fn converges_as_the_grid_is_refined() {
    let errors = convergence(64, 2);
    assert!(errors.windows(2).all(|w| w[1] < 0.75 * w[0]), "error must fall with resolution: {errors:?}");
    assert!(errors[2] < 0.03, "64³ error {:.2}% above 3%", 100.0 * errors[2]);
}

#[test]
fn interpenetrating_boxes_default_and_paper_mode() {
    let s = test_scenes::overlapping_spheres(64, 64);
    let (r, rt) = reference(&s);
    let (d, dt) = splat(&s, &SplatSettings::default());
    let paper_light = SplatSettings { light: SplatSettings::paper().light, ..SplatSettings::default() };
    let (p, _) = splat(&s, &paper_light);
    let (ed, ep) = (rel_l2(&d, &r).unwrap(), rel_l2(&p, &r).unwrap());
    println!(
        "overlapping spheres: default {:.2}% ({dt:.3} s), paper mode {:.2}%, reference {rt:.2} s",
        100.0 * ed,
        100.0 * ep
    );
    assert!(ed < 0.03, "default mode {:.2}%", 100.0 * ed);
    // 1.48% against 1.22% (2026-12-23): the per-box buffers' missing shadows, on top of the
    // discretisation error both share.
    assert!(ep > 1.15 * ed, "paper mode should be visibly worse: {ep} vs {ed}");
}

#[test]
fn camera_inside_a_volume() {
    let mut s = test_scenes::HomogeneousCube { dims: UVec3::splat(16), ..Default::default() }.scene(48, 48);
    s.camera = Camera {
        position: Vec3::new(0.1, -0.05, 0.2),
        target: Vec3::new(-0.2, 0.0, -1.0),
        up: Vec3::Y,
        projection: Projection::Perspective { fov_y_deg: 70.0 },
    };
    s.materials[0].gamma = 1.0;
    let (r, rt) = reference(&s);
    let (img, t) = splat(&s, &SplatSettings::default());
    let e = rel_l2(&img, &r).unwrap();
    println!("camera inside the cube: relL2 {:.2}% (splat {t:.3} s, reference {rt:.2} s)", 100.0 * e);
    // No holes or streaks: every pixel looks through the medium to the far wall.
    let min_alpha = img.pixels().iter().map(|p| p.w).fold(1.0, f32::min);
    let min_ref = r.pixels().iter().map(|p| p.w).fold(1.0, f32::min);
    assert!(min_alpha > 0.9 * min_ref, "alpha {min_alpha} vs reference {min_ref}");
    assert!(e < 0.05, "relL2 {e}");
}

/// Refinement below level 0 (`kasumi_core::refine`) where the splat's constant colour over a
/// cell is the error: the hard edges of a dense cube and a dense slab lit from a few cells away,
/// both within the 3% goal once refined and markedly worse without; the smooth field next to
/// them is left alone.
#[test]
fn hard_edges_and_thick_cells_are_refined_within_the_goal() {
    let n = 96;
    for (name, s, bound) in [
        ("homogeneous_cube", test_scenes::homogeneous_cube(n, n), 0.03),
        ("point_light", test_scenes::point_light(n, n), 0.035),
    ] {
        let (r, _) = reference(&s);
        let (refined, report) = render_splat(&s, &SplatSettings::default()).unwrap();
        let (plain, _) = splat(&s, &SplatSettings { refine: None, ..SplatSettings::default() });
        let (e, e0) = (rel_l2(&refined, &r).unwrap(), rel_l2(&plain, &r).unwrap());
        println!("{name} at {n}²: refined {:.2}%, not refined {:.2}% ({:.2} s)", 100.0 * e, 100.0 * e0, report.total());
        assert!(e < bound, "{name}: refined {:.2}% above {:.1}%", 100.0 * e, 100.0 * bound);
        assert!(e < 0.6 * e0, "{name}: refinement must cut the error: {e} vs {e0}");
    }
    let s = analytic(32, n);
    let (a, _) = splat(&s, &SplatSettings::default());
    let (b, _) = splat(&s, &SplatSettings { refine: None, ..SplatSettings::default() });
    assert_eq!(a, b, "a smooth field with thin cells is not refined");
}

/// A point light in a gap of a 400-sphere cloud, 2 cells from the nearest density
/// (`test_scenes::cloud_lit_from_inside`, at a film where its spheres span 5–15 pixels): the
/// light pass's texels
/// must resolve the spheres across the cloud, not only next to the light, or their shadows
/// alias and the cloud comes out too bright: against this 2×2-ray reference 11.6% relL2 and 18%
/// too bright with texels sized at the nearest density, 8.6% and 2.7% too dark with them sized
/// at a quantile of the density's distances (2026-12-23).
#[test]
fn a_point_light_inside_a_cloud() {
    let s = test_scenes::cloud_lit_from_inside(false, 256, 192);
    let (r, _) = reference(&s);
    let (a, t) = splat(&s, &SplatSettings::default());
    let (e, brightness) = (rel_l2(&a, &r).unwrap(), power(&a) / power(&r));
    println!("cloud lit from inside: {:.2}%, {:.3}× the reference's power ({t:.2} s)", 100.0 * e, brightness);
    // 3.28% and 0.994× (2026-12-24), the spheres beside the light refined to quarter-pixel
    // cells; 5.86% and 0.983× unrefined; 8.1–8.6% with one source per splat.
    assert!(e < 0.04 && (brightness - 1.0).abs() < 0.03, "{:.2}%, {brightness:.3}×", 100.0 * e);
}

/// The 400-sphere cloud of [`test_scenes::many_boxes`] made dense, its densest cell 2 optical
/// depths across (`Param::Tau`), at a film where its spheres span 10–30 pixels and their cells
/// 1.2–4: the error sits on every sphere's rim, where the shadow changes across the light's
/// rays within a cell. Against this 2×2-ray reference (2026-12-24) 3.17% and 0.98× the power,
/// every sphere refined once, to cells down to half a pixel; 8.5% and 0.92× with only the
/// spheres whose refined cells stay a pixel wide refined; 12.9% and 0.88× with the source
/// constant across the light's rays as well.
#[test]
fn a_dense_cloud() {
    let s = Param::Tau.apply(&test_scenes::many_boxes(400, 512, 384), 2.0).unwrap();
    let (r, _) = reference(&s);
    let (a, t) = splat(&s, &SplatSettings::default());
    let (e, brightness) = (rel_l2(&a, &r).unwrap(), power(&a) / power(&r));
    println!("dense cloud: {:.2}%, {brightness:.3}× the reference's power ({t:.2} s)", 100.0 * e);
    assert!(e < 0.04 && (brightness - 1.0).abs() < 0.04, "{:.2}%, {brightness:.3}×", 100.0 * e);
}

/// [`a_dense_cloud`] under four light directions at 512×384 and at 1024×768, where all its
/// cells are wide enough to refine (ignored, ~2 minutes):
/// `cargo test --release -p kasumi-core --test splat_reference dense_cloud_lit_from_four_sides -- --ignored --nocapture`.
#[test]
#[ignore = "minutes: references at 1024×768"]
fn dense_cloud_lit_from_four_sides() {
    let sides = [
        ("above", Vec3::new(-0.3, -1.0, -0.2)),
        ("the eye's side", Vec3::new(0.0, -0.1, -1.0)),
        ("behind", Vec3::new(0.0, -0.1, 1.0)),
        ("the side", Vec3::new(1.0, -0.1, 0.0)),
    ];
    for (w, h) in [(512, 384), (1024, 768)] {
        for (name, direction) in sides {
            let mut s = Param::Tau.apply(&test_scenes::many_boxes(400, w, h), 2.0).unwrap();
            s.lights = vec![Light::Directional { direction: direction.normalize(), irradiance: Vec3::splat(3.0) }];
            let (r, _) = reference(&s);
            let (a, t) = splat(&s, &SplatSettings::default());
            println!(
                "{w}×{h}, lit from {name}: {:.2}%, {:.3}× the reference's power ({t:.2} s)",
                100.0 * rel_l2(&a, &r).unwrap(),
                power(&a) / power(&r)
            );
        }
    }
}

/// `image` averaged over `k × k` blocks (a box filter down to the film `k` times smaller).
fn box_filtered(image: &Image, k: u32) -> Image {
    let (w, h) = (image.width() / k, image.height() / k);
    let mut out = Image::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut sum = glam::Vec4::ZERO;
            for j in 0..k {
                for i in 0..k {
                    sum += image.get(x * k + i, y * k + j);
                }
            }
            out.set(x, y, sum / (k * k) as f32);
        }
    }
    out
}

/// The table of docs/method.md at 112² with the default reference (4×4 rays per pixel).
#[test]
#[ignore]
fn convergence_table() {
    convergence(112, 4);
}

#[test]
#[ignore]
fn table() {
    let n = 128;
    println!(
        "| scene | relL2 | relL2 4×4 | own cells | own cells, 4× film box-filtered | paper light pass | paper look | splat s (light/view/composite) | reference s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let own = SplatSettings { refine: None, ..SplatSettings::default() };
    let big = test_scenes::core(4 * n, 4 * n);
    for ((name, s), (_, s4)) in test_scenes::core(n, n).into_iter().zip(big) {
        let (r, rt) = reference_spp(&s, 4);
        let (img, t) = render_splat(&s, &SplatSettings::default()).unwrap();
        let paper_light = SplatSettings { light: SplatSettings::paper().light, ..SplatSettings::default() };
        let (pl, _) = splat(&s, &paper_light);
        let (pp, _) = splat(&s, &SplatSettings::paper());
        let (o, _) = splat(&s, &own);
        let (o4, _) = splat(&s4, &own);
        println!(
            "| {name} | {:.2}% | {:.2}% | {:.2}% | {:.2}% | {:.2}% | {:.2}% | {:.3} ({:.3}/{:.3}/{:.3}) | {rt:.2} |",
            100.0 * rel_l2(&img, &r).unwrap(),
            100.0 * rel_l2_blocks(&img, &r, 4).unwrap(),
            100.0 * rel_l2(&o, &r).unwrap(),
            100.0 * rel_l2(&box_filtered(&o4, 4), &r).unwrap(),
            100.0 * rel_l2(&pl, &r).unwrap(),
            100.0 * rel_l2(&pp, &r).unwrap(),
            t.total(),
            t.light_pass,
            t.view_pass,
            t.composite
        );
    }
}
