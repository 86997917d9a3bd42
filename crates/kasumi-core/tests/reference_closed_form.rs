//! The reference against closed forms of the physical model (derivations in
//! docs/reference.md): single scattering of a homogeneous cube under a directional light seen
//! orthographically (isotropic and Henyey–Greenstein), Beer–Lambert absorption, absorbing and
//! non-absorbing emission, and a point light.
//!
//! The cube is `[−½, ½]³` with density 1 on a grid of 4 × 64 × 64 cells (x × y × z), the
//! camera orthographic along −z with an image height of 1.25; only pixels well inside the
//! box's x and y extent are compared, where the half-cell fade of the zero-padded grid changes
//! the closed forms only at O(h²) (see the docs).

use glam::{UVec3, Vec3};
use kasumi_core::NoProgress;
use kasumi_core::reference::{ReferenceSettings, render_tiles};
use kasumi_core::scene::{Light, Material, MaterialKind, Phase, Scene};
use kasumi_core::test_scenes::HomogeneousCube;

const SIZE: u32 = 64;
const HALF_HEIGHT: f64 = 0.625;

/// Columns 30..34 and rows 8..56: |x| < 0.04, |y| < 0.47, inside the plateau of the grid.
const TILE: [u32; 4] = [30, 8, 34, 56];

fn cube(gamma: f32, albedo: f32, phase: Phase, light_direction: Vec3) -> HomogeneousCube {
    HomogeneousCube {
        dims: UVec3::new(4, 64, 64),
        gamma,
        albedo: Vec3::splat(albedo),
        phase,
        light_direction,
        irradiance: Vec3::new(1.0, 0.7, 0.4),
    }
}

fn render_tile(scene: &Scene, tile: [u32; 4]) -> kasumi_core::Image {
    render_tiles(scene, &ReferenceSettings::default(), &[tile], &NoProgress).expect("valid scene")
}

/// World y of the top edge of pixel row `j`.
fn row_top(j: f64) -> f64 {
    (1.0 - 2.0 * j / f64::from(SIZE)) * HALF_HEIGHT
}

/// Gauss–Legendre, 8 points, of `f` over `[a, b]`.
fn gauss8(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    const X: [f64; 4] =
        [0.183_434_642_495_649_8, 0.525_532_409_916_329, 0.796_666_477_413_626_7, 0.960_289_856_497_536_3];
    const W: [f64; 4] =
        [0.362_683_783_378_362, 0.313_706_645_877_887_3, 0.222_381_034_453_374_5, 0.101_228_536_290_376_3];
    let (m, r) = (0.5 * (a + b), 0.5 * (b - a));
    r * X.iter().zip(W).map(|(&x, w)| w * (f(m - r * x) + f(m + r * x))).sum::<f64>()
}

/// `σ ∫₀¹ e^{−σ·d(s)} e^{−σ·s} ds` for a view ray entering the cube's front face and the light
/// arriving along `ωl = (0, a, −b)` (from above, from behind): a point at depth `s` below a
/// top face at height `c` above it receives light over `d(s) = min(c/a, (1 − s)/b)`.
fn single_scatter_depth_integral(sigma: f64, a: f64, b: f64, c: f64) -> f64 {
    let s1 = if b > 0.0 { (1.0 - b * c / a).clamp(0.0, 1.0) } else { 1.0 };
    // Light through the top face: d = c/a, constant in s.
    let top = (-sigma * c / a).exp() * (1.0 - (-sigma * s1).exp());
    if b == 0.0 {
        return top;
    }
    // Light through the back face: d = (1 − s)/b, so the integrand is σ·e^{−σ/b}·e^{k·s}.
    let k = sigma * (1.0 / b - 1.0);
    let back = if k.abs() < 1e-9 {
        sigma * (-sigma / b).exp() * (1.0 - s1)
    } else {
        sigma * ((-sigma).exp() - (-sigma / b + k * s1).exp()) / k
    };
    top + back
}

fn check_single_scattering(phase: Phase, travel: Vec3) {
    let (gamma, albedo) = (2.0f32, 0.8f32);
    let spec = cube(gamma, albedo, phase, travel);
    let image = render_tile(&spec.scene(SIZE, SIZE), TILE);
    let omega_l = -travel.as_dvec3();
    let (a, b) = (omega_l.y, -omega_l.z);
    let cos_theta = b; // −ωl·ωv with ωv = +z
    let p = f64::from(phase.eval(cos_theta as f32));
    let mut worst = 0.0f64;
    for j in TILE[1]..TILE[3] {
        let f = gauss8(row_top(f64::from(j) + 1.0), row_top(f64::from(j)), |y| {
            single_scatter_depth_integral(f64::from(gamma), a, b, 0.5 - y)
        }) / (row_top(f64::from(j)) - row_top(f64::from(j) + 1.0));
        let expected = f64::from(albedo) * p * f * spec.irradiance.as_dvec3();
        for i in TILE[0]..TILE[2] {
            let got = image.get(i, j).truncate().as_dvec3();
            let err = ((got - expected) / expected).abs().max_element();
            worst = worst.max(err);
            assert!(err <= 0.005, "pixel ({i}, {j}): {got} vs closed form {expected}: {:.3}%", 100.0 * err);
        }
        let alpha = f64::from(image.get(TILE[0], j).w);
        let expected_alpha = 1.0 - (-f64::from(gamma)).exp();
        assert!((alpha - expected_alpha).abs() <= 1e-3 * expected_alpha, "row {j}: alpha {alpha} vs {expected_alpha}");
    }
    println!("{phase:?}, light travelling {travel}: worst pixel error {:.4}%", 100.0 * worst);
}

#[test]
fn single_scattering_isotropic() {
    check_single_scattering(Phase::Isotropic, Vec3::new(0.0, -0.8, 0.6));
}

#[test]
fn single_scattering_henyey_greenstein() {
    check_single_scattering(Phase::HenyeyGreenstein { g: 0.6 }, Vec3::new(0.0, -1.0, 1.0).normalize());
}

#[test]
fn single_scattering_backward_henyey_greenstein() {
    check_single_scattering(Phase::HenyeyGreenstein { g: -0.4 }, Vec3::new(0.0, -0.6, 0.8));
}

/// Three 4×4 tiles at the corners and the centre of the interior (|x| < 0.35, |y| < 0.39, where
/// the 4-cell x axis is flat).
const INTERIOR: [[u32; 4]; 3] = [[16, 12, 20, 16], [30, 30, 34, 34], [44, 48, 48, 52]];

/// The pixels of [`INTERIOR`] with the cube's material replaced by `material`.
fn cube_with(material: Material) -> Vec<((u32, u32), glam::Vec4)> {
    let mut scene = cube(1.0, 0.0, Phase::Isotropic, Vec3::NEG_Y).scene(SIZE, SIZE);
    scene.materials[0] = material;
    let image = render_tiles(&scene, &ReferenceSettings::default(), &INTERIOR, &NoProgress).expect("valid scene");
    INTERIOR
        .iter()
        .flat_map(|&[x0, y0, x1, y1]| (y0..y1).flat_map(move |j| (x0..x1).map(move |i| (i, j))))
        .map(|(i, j)| ((i, j), image.get(i, j)))
        .collect()
}

fn assert_close(what: &str, got: f64, expected: f64, tol: f64) {
    let err = if expected == 0.0 { got.abs() } else { ((got - expected) / expected).abs() };
    assert!(err <= tol, "{what}: {got} vs closed form {expected} ({:.4}%)", 100.0 * err);
}

#[test]
fn beer_lambert_alpha() {
    for gamma in [0.3f32, 2.0, 6.0] {
        let image = cube_with(Material {
            name: "absorber".into(),
            gamma,
            kind: MaterialKind::Phase { albedo: Vec3::ZERO, phase: Phase::Isotropic },
            emission: Vec3::ZERO,
            attenuation: None,
        });
        let expected = 1.0 - (-f64::from(gamma)).exp();
        for ((i, j), p) in image {
            assert_close(&format!("γ = {gamma}, alpha at ({i}, {j})"), f64::from(p.w), expected, 1e-4);
            assert_eq!(p.truncate(), Vec3::ZERO, "a black absorber emits nothing");
        }
    }
}

#[test]
fn absorbing_emission() {
    let ie = Vec3::new(1.0, 0.5, 0.25);
    let gamma = 1.5f32;
    let image = cube_with(Material {
        name: "glow".into(),
        gamma,
        kind: MaterialKind::AbsorbingEmissive,
        emission: ie,
        attenuation: None,
    });
    // B = ∫ σ·Ie·e^{−σt} dt = Ie·(1 − e^{−σL}), L = 1.
    let expected = ie.as_dvec3() * (1.0 - (-f64::from(gamma)).exp());
    for ((i, j), p) in image {
        let got = p.truncate().as_dvec3();
        for c in 0..3 {
            assert_close(&format!("channel {c} at ({i}, {j})"), got[c], expected[c], 1e-4);
        }
        assert_close(&format!("alpha at ({i}, {j})"), f64::from(p.w), 1.0 - (-f64::from(gamma)).exp(), 1e-4);
    }
}

#[test]
fn non_absorbing_emission() {
    let ie = Vec3::new(1.0, 0.5, 0.25);
    let gamma = 2.0f32;
    let image = cube_with(Material {
        name: "lightning".into(),
        gamma,
        kind: MaterialKind::Emissive,
        emission: ie,
        attenuation: None,
    });
    // B = ∫ γ·ρ·Ie dt = γ·Ie·L, nothing absorbed: alpha = 0.
    let expected = f64::from(gamma) * ie.as_dvec3();
    for ((i, j), p) in image {
        assert_eq!(p.w, 0.0, "a non-absorbing volume has alpha 0");
        for c in 0..3 {
            assert_close(&format!("channel {c} at ({i}, {j})"), f64::from(p[c]), expected[c], 1e-4);
        }
    }
}

/// A point light on the view axis in front of the cube, at distance `d` from the front face:
/// the light reaches a point at depth `s` back along the eye ray, so its shadow depth equals
/// the eye ray's, `r = d + s` and cos θ = −1:
/// `B = Λ·p(−1)·I·σ ∫₀¹ e^{−2σs} / (d + s)² ds`.
#[test]
fn point_light_on_axis() {
    let size = 65; // odd, so the centre pixel's centre is on the axis
    let (gamma, albedo, d) = (1.5f32, 0.9f32, 0.5f64);
    let intensity = Vec3::new(0.5, 0.4, 0.3);
    let mut scene = cube(gamma, albedo, Phase::HenyeyGreenstein { g: 0.3 }, Vec3::NEG_Y).scene(size, size);
    scene.lights = vec![Light::Point { position: Vec3::new(0.0, 0.0, 0.5 + d as f32), intensity }];
    let c = size / 2;
    let image =
        render_tiles(&scene, &ReferenceSettings::default(), &[[c, c, c + 1, c + 1]], &NoProgress).expect("valid scene");
    let sigma = f64::from(gamma);
    let panels = 64;
    let integral: f64 = (0..panels)
        .map(|k| {
            let (a, b) = (f64::from(k) / f64::from(panels), f64::from(k + 1) / f64::from(panels));
            gauss8(a, b, |s| (-2.0 * sigma * s).exp() / (d + s).powi(2))
        })
        .sum();
    let p = f64::from(Phase::HenyeyGreenstein { g: 0.3 }.eval(-1.0));
    let expected = f64::from(albedo) * p * sigma * integral * intensity.as_dvec3();
    let got = image.get(c, c).truncate().as_dvec3();
    for ch in 0..3 {
        assert_close(&format!("channel {ch}"), got[ch], expected[ch], 0.005);
    }
    println!("point light: {got} vs {expected}");
}
