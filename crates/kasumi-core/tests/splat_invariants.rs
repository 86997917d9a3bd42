//! Properties of the splat method that need no reference renderer: mass conservation at any
//! view angle, linearity in the lights, order independence of emission, thin splats, albedo 0,
//! and the exactness of splitting a box into eight.

use std::sync::Arc;

use glam::{Quat, UVec3, Vec2, Vec3};
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::lit::LitScene;
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat, splat_stream};
use kasumi_core::procedural;
use kasumi_core::refine::RefineSettings;
use kasumi_core::scene::{Camera, Material, MaterialKind, Projection, Scene, Transform, Volume};
use kasumi_core::splat::{Compositing, Splat, SplatStream, splat_fragment};
use kasumi_core::test_scenes;
use kasumi_core::view_pass::{ViewPass, cell_basis};
use kasumi_core::{Image, light_pass};

fn render(scene: &Scene) -> Image {
    render_splat(scene, &SplatSettings::default()).expect("valid scene").0
}

fn emissive_material(gamma: f32, emission: Vec3) -> Material {
    Material { name: "glow".into(), gamma, kind: MaterialKind::Emissive, emission, attenuation: None }
}

/// A non-absorbing emissive box of the asymmetric field, rotated by `rotation`, seen by an
/// orthographic camera along −z that frames it fully.
fn emissive_box(rotation: Quat) -> Scene {
    let mut s = test_scenes::homogeneous_cube(160, 160);
    s.lights.clear();
    s.camera.projection = Projection::Orthographic { height: 2.2 };
    s.grids = vec![Arc::new(procedural::asymmetric_field(UVec3::new(12, 10, 8), 1.0).unwrap())];
    s.materials = vec![emissive_material(2.0, Vec3::new(1.0, 0.5, 0.25))];
    s.volumes[0].transform = Transform::centred(Vec3::ZERO, Vec3::new(1.0, 0.9, 0.8), rotation);
    s
}

#[test]
fn emissive_mass_is_conserved_at_every_angle() {
    let diagonal = Quat::from_rotation_arc(Vec3::new(1.0, 1.0, 1.0).normalize(), Vec3::Z);
    for (name, q) in [
        ("0°", Quat::IDENTITY),
        ("45° about y", Quat::from_rotation_y(45f32.to_radians())),
        ("body diagonal", diagonal),
    ] {
        let s = emissive_box(q);
        let grid = &s.grids[0];
        let t = &s.volumes[0].transform;
        let cell_volume = t.scale.element_product() / grid.len() as f32;
        let mass: f64 =
            grid.density().iter().map(|&d| f64::from(d)).sum::<f64>() * f64::from(cell_volume * s.materials[0].gamma);
        let img = render(&s);
        let view = s.view();
        let area = f64::from(view.pixel_world_size(1.0)).powi(2);
        let sum: f64 = img.pixels().iter().map(|p| f64::from(p.x)).sum::<f64>() * area;
        let err = (sum / mass - 1.0).abs();
        println!("{name}: Σ pixel·area = {sum:.5}, ∫ε dV = {mass:.5}, error {:.3}%", 100.0 * err);
        assert!(err < 0.01, "{name}: image mass {sum} vs {mass}");
        assert!(img.pixels().iter().all(|p| p.w == 0.0), "{name}: emission must not add alpha");
    }
}

/// relL2 of `render` of the two-light scene `both` against the sum of its one-light renders
/// (alpha from the first), and of the first light's render against that sum.
fn two_lights_against_their_sum(both: &Scene, render: impl Fn(&Scene) -> Image) -> (f64, f64) {
    let one = |k: usize| {
        let mut s = both.clone();
        s.lights = vec![both.lights[k]];
        render(&s)
    };
    let (a, b, ab) = (one(0), one(1), render(both));
    let sum = Image::from_pixels(
        a.width(),
        a.height(),
        a.pixels().iter().zip(b.pixels()).map(|(x, y)| (x.truncate() + y.truncate()).extend(x.w)).collect(),
    )
    .unwrap();
    (rel_l2(&ab, &sum).unwrap(), rel_l2(&a, &sum).unwrap())
}

/// How far a two-light render may be from the sum of its one-light renders: the lights share
/// each splat's source slope, weighted by their parts of `J`, so a light rendered alone slopes
/// its splats differently. With one slope per light the sum would be exact (1e-5 holds then).
const LIGHTS_SUM_BOUND: f64 = 1e-3;

#[test]
fn two_lights_are_the_sum_of_one_light_renders() {
    let both = test_scenes::asymmetric_two_lights(96, 96);
    assert_eq!(both.lights.len(), 2);
    assert_eq!(both.ambient, Vec3::ZERO);
    let (e, first) = two_lights_against_their_sum(&both, render);
    println!("two lights vs sum of one-light renders: relL2 {e:.2e}");
    // Linear up to the splat's one source slope, which two lights share by their parts of `J`
    // (`view_pass::source_slope`): alone, each light slopes its splats by its own (4.7e-4 here).
    assert!(e < LIGHTS_SUM_BOUND, "relL2 {e}");
    assert!(first > 0.05, "each light must matter");
}

#[test]
fn emissive_splats_are_order_independent() {
    let s = emissive_box(Quat::from_rotation_y(0.3));
    let view = s.view();
    let mut lit = LitScene::new(&s);
    light_pass::run(&s, &Default::default(), &mut lit).unwrap();
    let mut stream = SplatStream::default();
    ViewPass::new().run(&s, &lit, &view, &mut stream);
    let mut comp = CpuCompositor::default();
    let mut sorted = Image::new(1, 1);
    comp.composite(&view, &stream, Compositing::Physical, &mut sorted);
    stream.splats.reverse();
    // A fixed interleaving on top of the reversal.
    let n = stream.splats.len();
    assert!(n % 7919 != 0, "7919 is prime: the map must be a permutation");
    stream.splats = (0..n).map(|i| stream.splats[(i * 7919) % n]).collect();
    let mut shuffled = Image::new(1, 1);
    comp.composite(&view, &stream, Compositing::Physical, &mut shuffled);
    let e = rel_l2(&shuffled, &sorted).unwrap();
    println!("{n} emissive splats, shuffled vs sorted: relL2 {e:.2e}");
    assert!(e < 1e-5, "relL2 {e}");
}

#[test]
fn albedo_zero_gives_emission_only() {
    let mut s = test_scenes::overlapping_spheres(64, 64);
    for m in &mut s.materials {
        if let MaterialKind::Phase { albedo, .. } = &mut m.kind {
            *albedo = Vec3::ZERO;
        }
        m.emission = Vec3::new(0.3, 0.2, 0.1);
    }
    let lit = render(&s);
    let mut dark = s.clone();
    dark.lights.clear();
    let emission_only = render(&dark);
    for m in &mut s.materials {
        m.kind = MaterialKind::AbsorbingEmissive;
    }
    let absorbing_emissive = render(&s);
    assert!(emission_only.pixels().iter().map(|p| p.x).sum::<f32>() > 1.0);
    assert!(rel_l2(&lit, &emission_only).unwrap() < 1e-6);
    assert!(rel_l2(&absorbing_emissive, &emission_only).unwrap() < 1e-6);
}

#[test]
fn many_thin_splats_reach_the_right_transmittance() {
    let s = test_scenes::homogeneous_cube(9, 9);
    let view = s.view();
    let basis = cell_basis(&s, 0);
    let centre = Vec3::ZERO;
    let mut splat = Splat { centre: centre.to_array(), basis: 0, sigma: 1.0, colour: [0.5, 0.25, 1.0], slope: 0 };
    let pixel = Vec2::new(4.5, 4.5);
    // σ such that the centre pixel gets α ≈ 1e-4 per splat (α is nearly linear in a small σ).
    for _ in 0..4 {
        splat.sigma *= 1e-4 / splat_fragment(&view, &basis, &splat, pixel).1;
    }
    let (_, a) = splat_fragment(&view, &basis, &splat, pixel);
    let n = 20_000;
    let stream = SplatStream { bases: vec![basis], splats: vec![splat; n] };
    let mut img = Image::new(1, 1);
    CpuCompositor::default().composite(&view, &stream, Compositing::Physical, &mut img);
    let t = 1.0 - img.get(4, 4).w;
    let expected = (1.0f64 - f64::from(a)).powi(n as i32) as f32;
    println!("{n} splats of α = {a:.3e}: T = {t:.5}, expected {expected:.5}");
    assert!((t - expected).abs() < 1e-3, "T = {t}, expected {expected}");
    // Premultiplied colour is J·(1 − T).
    let c = img.get(4, 4);
    assert!((c.x - 0.5 * c.w).abs() < 1e-4 && (c.z - c.w).abs() < 1e-4, "{c}");
}

/// The asymmetric field in one 32³ box, or the same samples split into eight 16³ boxes.
fn split_scene(split: bool) -> Scene {
    let mut s = test_scenes::overlapping_spheres(96, 96);
    let mat = s.materials[2].clone();
    s.materials = vec![mat];
    s.grids.clear();
    s.volumes.clear();
    let whole = Transform::centred(Vec3::ZERO, Vec3::splat(1.2), Quat::from_rotation_y(0.4));
    let f = |x: Vec3| procedural::asymmetric(whole.to_local(x)) * 1.5;
    let parts: Vec<(UVec3, Transform)> = if split {
        (0..8)
            .map(|k| {
                let o = Vec3::new((k & 1) as f32, ((k >> 1) & 1) as f32, ((k >> 2) & 1) as f32) * 0.5;
                let t =
                    Transform { scale: whole.scale * 0.5, rotation: whole.rotation, translation: whole.to_world(o) };
                (UVec3::splat(16), t)
            })
            .collect()
    } else {
        vec![(UVec3::splat(32), whole)]
    };
    for (i, (dims, t)) in parts.into_iter().enumerate() {
        s.grids.push(Arc::new(procedural::sample_world(dims, &t, f).unwrap()));
        s.volumes.push(Volume { name: format!("part{i}"), grid: i, material: 0, transform: t, density_scale: 1.0 });
    }
    s
}

#[test]
fn one_box_equals_eight_boxes() {
    let (one, eight) = (render(&split_scene(false)), render(&split_scene(true)));
    let e = rel_l2(&eight, &one).unwrap();
    println!("eight boxes vs one: relL2 {:.3}%", 100.0 * e);
    assert!(e < 0.01, "relL2 {e}");
    let paper = |s: &Scene| render_splat(s, &SplatSettings::paper()).unwrap().0;
    let ep = rel_l2(&paper(&split_scene(true)), &paper(&split_scene(false))).unwrap();
    println!("paper mode, eight boxes vs one: relL2 {:.3}%", 100.0 * ep);
}

/// Refinement below level 0 forced on every instance keeps the invariants: one box and the
/// same field in eight boxes still agree (each box is refined to the same field, and the nodes
/// the boxes share on their faces add up to the one box's), two lights are still the sum of
/// one-light renders, and on this smooth, thin field the refined image is the unrefined one
/// to within the splat's own discretisation error.
#[test]
fn refinement_keeps_the_invariants() {
    let forced = SplatSettings {
        refine: Some(RefineSettings {
            min_edge_tau: 1e-6,
            min_footprint_px: 1e-3,
            first_footprint_px: 1e-3,
            ..RefineSettings::default()
        }),
        ..SplatSettings::default()
    };
    let refined = |s: &Scene| render_splat(s, &forced).unwrap().0;
    assert_eq!(splat_stream(&split_scene(true), &forced).unwrap().stats.refine.per_level, vec![8]);
    let (one, eight) = (refined(&split_scene(false)), refined(&split_scene(true)));
    let e = rel_l2(&eight, &one).unwrap();
    let plain = render_splat(&split_scene(false), &SplatSettings { refine: None, ..forced }).unwrap().0;
    let own = rel_l2(&one, &plain).unwrap();
    println!("refined: eight boxes vs one {:.3}%, refined vs own cells {:.3}%", 100.0 * e, 100.0 * own);
    assert!(e < 0.01, "relL2 {e}");
    assert!(own < 0.01, "refined vs own cells: relL2 {own}");

    let (e, _) = two_lights_against_their_sum(&test_scenes::asymmetric_two_lights(64, 64), refined);
    assert!(e < LIGHTS_SUM_BOUND, "two lights vs the sum, refined: relL2 {e}");
}

#[test]
fn camera_moves_reuse_the_light_pass() {
    // Re-shading for another view with the same lit records equals a full render of that view.
    let mut s = test_scenes::overlapping_spheres(48, 48);
    let mut lit = LitScene::new(&s);
    light_pass::run(&s, &Default::default(), &mut lit).unwrap();
    s.camera = Camera { position: Vec3::new(-2.0, 1.0, 2.5), ..s.camera };
    let view = s.view();
    let mut stream = SplatStream::default();
    let mut pass = ViewPass::new();
    pass.run(&s, &lit, &view, &mut stream);
    let cap = stream.splats.capacity();
    pass.run(&s, &lit, &view, &mut stream);
    assert_eq!(stream.splats.capacity(), cap, "a second frame must reuse the stream");
    let mut img = Image::new(1, 1);
    CpuCompositor::default().composite(&view, &stream, Compositing::Physical, &mut img);
    assert_eq!(img, render(&s));
    assert!(img.pixels().iter().any(|p| p.w > 0.1));
    // Depth order: farthest first.
    let z: Vec<f32> =
        stream.splats.iter().map(|sp| (Vec3::from(sp.centre) - view.position).dot(view.forward)).collect();
    assert!(z.windows(2).all(|w| w[0] >= w[1]));
}
