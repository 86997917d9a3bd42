//! kasumi against an independent renderer: Mitsuba 3.9.1 (`scalar_rgb`, `volpath`,
//! `max_depth = 2`) renders scenes exported by [`kasumi_scenes::mitsuba`].
//!
//! Needs `python3` with the `mitsuba` package; the test installs it when missing
//! (`python3 -m pip install mitsuba==3.9.1`). With `CI=true` a missing Mitsuba fails the test;
//! elsewhere the test prints why and passes. See docs/VALIDATION.md for running it by hand.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use std::sync::Arc;

use glam::{UVec3, Vec3};
use kasumi_core::NoProgress;
use kasumi_core::io::image_io::read_image;
use kasumi_core::metrics::rel_l2_blocks;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::scene::{Camera, Light, Material, MaterialKind, Phase, Projection, Transform, Volume};
use kasumi_core::{Image, Scene, procedural, test_scenes};
use kasumi_scenes::mitsuba::{self, ExportOptions};

/// The render script, from this crate's folder.
fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/mitsuba_render.py")
}

/// Whether Mitsuba can run here, checked (and installed) once per test process.
fn mitsuba_available() -> bool {
    static AVAILABLE: OnceLock<Result<(), String>> = OnceLock::new();
    let probe = || {
        Command::new("python3")
            .args(["-c", "import mitsuba; mitsuba.set_variant('scalar_rgb'); assert mitsuba.__version__ == '3.9.1', mitsuba.__version__"])
            .output()
            .map_err(|e| format!("cannot run python3: {e}"))
            .and_then(|o| if o.status.success() { Ok(()) } else { Err(String::from_utf8_lossy(&o.stderr).into_owned()) })
    };
    let status = AVAILABLE.get_or_init(|| {
        probe().or_else(|first| {
            eprintln!("mitsuba 3.9.1 not importable ({}); installing it with pip", first.trim());
            let pip = Command::new("python3").args(["-m", "pip", "install", "--quiet", "mitsuba==3.9.1"]).status();
            match pip {
                Ok(s) if s.success() => probe(),
                Ok(s) => Err(format!("`python3 -m pip install mitsuba==3.9.1` failed ({s})")),
                Err(e) => Err(format!("cannot run python3 -m pip: {e}")),
            }
        })
    });
    match status {
        Ok(()) => true,
        Err(why) => {
            kasumi_testkit::skip_or_fail(
                "the Mitsuba comparison",
                format!("Mitsuba 3.9.1 (scalar_rgb) cannot run: {why}"),
            );
            false
        }
    }
}

/// A scratch folder for one scene's files.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kasumi-mitsuba-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create a scratch folder");
    dir
}

/// Exports `scene` and renders it with Mitsuba once per seed; the images and the seconds
/// Mitsuba spent rendering.
fn render_mitsuba(scene: &Scene, name: &str, spp: u32, seeds: &[u32]) -> (Vec<Image>, f64) {
    // Mitsuba's scalar_rgb uses every core: one render at a time keeps the timings honest.
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let dir = scratch(name);
    let xml = dir.join(format!("{name}.xml"));
    let export = mitsuba::export(scene, &xml, &ExportOptions { spp, ..ExportOptions::default() }).expect("export");
    for w in &export.warnings {
        println!("{name}: export: {w}");
    }
    let mut seconds = 0.0;
    let images = seeds
        .iter()
        .map(|seed| {
            let exr = dir.join(format!("{name}_seed{seed}.exr"));
            let out = Command::new("python3")
                .arg(script())
                .arg(&xml)
                .arg(&exr)
                .args(["--spp", &spp.to_string(), "--seed", &seed.to_string()])
                .output()
                .expect("run python3");
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "mitsuba_render.py failed: {stdout}{}", String::from_utf8_lossy(&out.stderr));
            let t =
                stdout.split("\"seconds\": ").nth(1).and_then(|s| s.trim_end_matches(['}', '\n']).parse::<f64>().ok());
            seconds += t.unwrap_or(0.0);
            read_image(&exr).expect("read Mitsuba's EXR")
        })
        .collect();
    if std::env::var_os("KASUMI_KEEP_MITSUBA").is_none() {
        std::fs::remove_dir_all(&dir).expect("remove the scratch folder");
    } else {
        println!("{name}: files kept in {}", dir.display());
    }
    (images, seconds)
}

/// The mean of each row over columns `cols`, RGB.
fn row_means(img: &Image, rows: std::ops::Range<u32>, cols: std::ops::Range<u32>) -> Vec<Vec3> {
    rows.map(|y| cols.clone().map(|x| img.get(x, y).truncate()).sum::<Vec3>() / cols.len() as f32).collect()
}

fn rel_l2(a: &[Vec3], r: &[Vec3]) -> f64 {
    let d: f64 = a.iter().zip(r).map(|(a, r)| f64::from((*a - *r).length_squared())).sum();
    let n: f64 = r.iter().map(|r| f64::from(r.length_squared())).sum();
    (d / n).sqrt()
}

/// Mitsuba against a 1D integral, which needs no kasumi renderer: a homogeneous unit cube
/// (σt = 2, Λ = 0.8, isotropic, 32³ cells) lit from the top, seen orthographically along −z.
/// The zero-padded field is separable, `ρ = ρ1(x)·ρ1(y)·ρ1(z)` with `ρ1` one inside and linear
/// over the half cells at the faces. Away from the x and y faces, an eye ray at height y sees
/// `B(y) = Λ·E/(4π) · ∫ σρ1(z)·exp(−σ∫_z ρ1) · exp(−σ·ρ1(z)·(0.5 − y)) dz`: the light has
/// crossed `0.5 − y` of medium scaled by the ray's own fade. A flipped image axis, a
/// misplaced box or a wrong σt scale fails it.
#[test]
fn mitsuba_matches_a_homogeneous_cube_integrated_in_1d() {
    if !mitsuba_available() {
        return;
    }
    let (w, h) = (64, 48);
    let scene = test_scenes::homogeneous_cube(w, h);
    let (images, seconds) = render_mitsuba(&scene, "cube_1d", 1024, &[1]);
    let (sigma, albedo, e) = (2.0f64, 0.8f64, Vec3::new(1.0, 0.9, 0.8));
    let cell = 1.0 / 32.0;
    // Depth into the cube from its front face (z = 0.5), in [−cell/2, 1 + cell/2].
    let rho1 = |s: f64| ((s + 0.5 * cell) / cell).clamp(0.0, 1.0) * ((1.0 + 0.5 * cell - s) / cell).clamp(0.0, 1.0);
    let radiance = |light_depth: f64| {
        let (n, ds) = (4000, (1.0 + cell) / 4000.0);
        let (mut tau, mut sum) = (0.0, 0.0);
        for k in 0..n {
            let r = rho1(-0.5 * cell + (k as f64 + 0.5) * ds);
            sum += sigma * r * (-(tau + 0.5 * sigma * r * ds)).exp() * (-sigma * r * light_depth).exp() * ds;
            tau += sigma * r * ds;
        }
        albedo / (4.0 * core::f64::consts::PI) * sum
    };
    // Image rows span 1.25 world units; row j covers y in [0.625 − px·(j+1), 0.625 − px·j].
    let px = 1.25 / f64::from(h);
    let rows = 8..40u32; // |y| < 0.42: clear of the top and bottom fades
    let expected: Vec<Vec3> = rows
        .clone()
        .map(|j| {
            let sub = 8;
            let mean = (0..sub)
                .map(|k| radiance(0.5 - (0.625 - px * (f64::from(j) + (f64::from(k) + 0.5) / f64::from(sub)))))
                .sum::<f64>()
                / f64::from(sub);
            e * mean as f32
        })
        .collect();
    // Columns with |x| < 0.4 (the image spans 1.25·64/48 world units across).
    let got = row_means(&images[0], rows, 14..50);
    let err = rel_l2(&got, &expected);
    println!("cube 1d: relL2 of row means {err:.4} at 1024 spp, Mitsuba {seconds:.2} s");
    assert!(err < 0.01, "Mitsuba vs the 1D integral: relL2 {err}\n got {got:?}\nwant {expected:?}");
}

/// Image width of the comparison scenes.
const W: u32 = 64;
/// Image height of the comparison scenes.
const H: u32 = 48;

/// One scene of the comparison and the Mitsuba spp that brings its seed-to-seed block error
/// under 0.5% (measured: the error falls as 1/√spp; docs/VALIDATION.md has the numbers).
struct Case {
    name: &'static str,
    scene: Scene,
    spp: u32,
}

/// The mean of two images.
fn mean(a: &Image, b: &Image) -> Image {
    let px = a.pixels().iter().zip(b.pixels()).map(|(a, b)| 0.5 * (*a + *b)).collect();
    Image::from_pixels(a.width(), a.height(), px).expect("same size")
}

/// Renders `case` with Mitsuba (seeds 1 and 2), kasumi's reference and the splat renderer;
/// checks the reference against Mitsuba's mean image after 4×4 block averaging.
fn compare(case: &Case) {
    if !mitsuba_available() {
        return;
    }
    let name = case.name;
    let (images, mitsuba_s) = render_mitsuba(&case.scene, name, case.spp, &[1, 2]);
    let noise = rel_l2_blocks(&images[0], &images[1], 4).expect("comparable");
    println!("{name}: Mitsuba {} spp × 2 seeds in {mitsuba_s:.1} s, seed-to-seed 4×4-block relL2 {noise:.4}", case.spp);
    assert!(noise <= 0.005, "{name}: Mitsuba's seed-to-seed block error {noise} > 0.5%: raise the spp");
    let truth = mean(&images[0], &images[1]);
    let t = Instant::now();
    let reference = reference::render(&case.scene, &ReferenceSettings::default(), &NoProgress).expect("reference");
    let reference_s = t.elapsed().as_secs_f64();
    let err = rel_l2_blocks(&reference, &truth, 4).expect("comparable");
    let t = Instant::now();
    let (splat, _) = render_splat(&case.scene, &SplatSettings::default()).expect("splat");
    let splat_s = t.elapsed().as_secs_f64();
    let splat_err = rel_l2_blocks(&splat, &truth, 4).expect("comparable");
    println!(
        "{name}: {}×{}: reference (default settings, {reference_s:.1} s) vs Mitsuba {err:.4}; splat (default \
         settings, {splat_s:.2} s) vs Mitsuba {splat_err:.4}",
        case.scene.film.width, case.scene.film.height
    );
    assert!(err <= 0.02, "{name}: kasumi's reference vs Mitsuba: 4×4-block relL2 {err} > 2%");
}

/// The asymmetric field (no mirror symmetry on any axis) in a rotated, non-cubic box, HG
/// g = 0.2, lit by two directional lights (the test scene's point light becomes a second
/// directional light from the lower right front): a mirrored or transposed axis anywhere in
/// the export or either renderer shows.
#[test]
fn reference_matches_mitsuba_on_an_asymmetric_field() {
    let mut scene = test_scenes::asymmetric_two_lights(W, H);
    scene.lights[1] =
        Light::Directional { direction: Vec3::new(-0.5, 0.4, -0.75).normalize(), irradiance: Vec3::new(0.4, 0.6, 1.0) };
    compare(&Case { name: "asymmetric", scene, spp: 20480 });
}

/// A homogeneous HG (g = 0.6) cube seen at 45° from forward scattering, orthographic view.
#[test]
fn reference_matches_mitsuba_on_an_hg_cube() {
    compare(&Case { name: "hg_cube", scene: test_scenes::hg_medium(W, H), spp: 8192 });
}

/// Two overlapping smooth spheres (24³ cells each, on one rotated lattice, offset by whole
/// cells) of different materials — isotropic with a grey albedo, and the Rayleigh/HG cloud
/// blend with a blue one — baked by the exporter into one grid with gridded albedo and phase
/// weights.
#[test]
fn reference_matches_mitsuba_on_overlapping_volumes_baked() {
    let mut scene = test_scenes::hg_medium(W, H);
    scene.camera = Camera {
        position: Vec3::new(0.4, 0.5, 3.0),
        target: Vec3::new(0.1, 0.0, 0.0),
        up: Vec3::Y,
        projection: Projection::Perspective { fov_y_deg: 35.0 },
    };
    scene.grids = vec![Arc::new(procedural::smooth_sphere(UVec3::splat(24), 0.48, 0.3, 1.0).expect("valid sphere"))];
    let phase = |name: &str, gamma: f32, albedo: Vec3, phase: Phase| Material {
        name: name.into(),
        gamma,
        kind: MaterialKind::Phase { albedo, phase },
        emission: Vec3::ZERO,
        attenuation: None,
    };
    scene.materials = vec![
        phase("iso", 3.0, Vec3::splat(0.9), Phase::Isotropic),
        phase("cloud", 4.0, Vec3::new(0.7, 0.8, 0.95), Phase::RayleighHg { rayleigh_weight: 0.3, g: 0.7 }),
    ];
    let rotation = Transform::rotation_from_euler_deg(Vec3::new(10.0, 25.0, 0.0));
    let size = Vec3::splat(1.2);
    let corner = Vec3::new(-0.8, -0.6, -0.6);
    // 9 cells of 0.05 along the first axis, 3 along the second: the lattices coincide.
    let offset = rotation * Vec3::new(0.45, 0.15, 0.0);
    scene.volumes = vec![
        Volume {
            name: "iso".into(),
            grid: 0,
            material: 0,
            transform: Transform { scale: size, rotation, translation: corner },
            density_scale: 1.0,
        },
        Volume {
            name: "cloud".into(),
            grid: 0,
            material: 1,
            transform: Transform { scale: size, rotation, translation: corner + offset },
            density_scale: 1.0,
        },
    ];
    scene.lights = vec![Light::Directional {
        direction: Vec3::new(-0.4, -1.0, -0.3).normalize(),
        irradiance: Vec3::new(3.0, 2.8, 2.5),
    }];
    compare(&Case { name: "overlap_baked", scene, spp: 6144 });
}
