//! The phenomena generators: counts, sharing of templates, determinism, validation errors and
//! the physical properties each one promises (seamless bolt, rising and cooling fireball).
//!
//! `cargo test --release -p kasumi-scenes --test phenomena_generators`

use glam::Vec3;
use kasumi_core::Scene;
use kasumi_core::scene::{Camera, Film, Light, MaterialKind, Projection};
use kasumi_scenes::{cloud, explosion, lightning};

fn empty_scene() -> Scene {
    Scene {
        grids: Vec::new(),
        materials: Vec::new(),
        volumes: Vec::new(),
        lights: vec![Light::Directional { direction: Vec3::new(0.0, -1.0, 0.0), irradiance: Vec3::ONE }],
        ambient: Vec3::ZERO,
        background: Vec3::ZERO,
        camera: Camera {
            position: Vec3::new(0.0, 8.0, 40.0),
            target: Vec3::new(0.0, 8.0, 0.0),
            up: Vec3::Y,
            projection: Projection::Perspective { fov_y_deg: 40.0 },
        },
        film: Film { width: 64, height: 48, exposure: 0.0, view: Default::default() },
    }
}

/// Field value `Σ density_scale · ρ` of all volumes of `scene` at world point `p`.
fn density_at(scene: &Scene, p: Vec3) -> f32 {
    scene.volumes.iter().map(|v| v.density_scale * scene.grid_of(v).sample_density(v.transform.to_local(p))).sum()
}

fn cloud_scene(params: &cloud::Params) -> Scene {
    let mut scene = empty_scene();
    params.append_to(&mut scene).expect("cloud generates");
    scene
}

#[test]
fn default_cloud_is_the_papers_particle_count_on_six_shared_templates() {
    let scene = cloud_scene(&cloud::Params::default());
    scene.validate().expect("the generated scene validates");
    assert_eq!(scene.volumes.len(), 75_290);
    assert_eq!(scene.grids.len(), 6);
    assert_eq!(scene.materials.len(), 1);
    let mem = cloud::Memory::of(&scene);
    println!(
        "default cloud: {} grids, {} B of grids; {} volumes, {} B of volumes; total {:.2} MB; \
         {} instanced voxels ({:.2} GB if stored per particle as f32)",
        mem.grids,
        mem.grid_bytes,
        mem.volumes,
        mem.volume_bytes,
        mem.total_bytes() as f64 / 1e6,
        mem.instanced_voxels,
        mem.instanced_voxels as f64 * 4.0 / 1e9
    );
    assert_eq!(mem.grid_bytes, 6 * 16 * 16 * 16 * 4);
    assert_eq!(mem.instanced_voxels, 75_290 * 4096);
    // Instances, not grids, dominate: well under the 1.2 GB of one grid per particle.
    assert!(mem.total_bytes() < 20_000_000, "{} bytes", mem.total_bytes());

    // Every particle sits on or above the flat base and within the envelope's reach.
    let p = cloud::Params::default();
    for v in &scene.volumes {
        let c = v.transform.to_world(Vec3::splat(0.5));
        assert!(c.y >= p.base_centre.y, "particle {} below the base at {c}", v.name);
        assert!((c - p.base_centre).abs().cmple(p.size * 1.5).all(), "particle {} far out at {c}", v.name);
    }
}

#[test]
fn cloud_is_deterministic_and_the_seed_matters() {
    let p = cloud::Params { particles: 3000, ..cloud::Params::default() };
    let (a, b) = (cloud_scene(&p), cloud_scene(&p));
    assert_eq!(a, b, "same seed, same scene");
    let c = cloud_scene(&cloud::Params { seed: 2, ..p });
    assert_ne!(a.volumes[0].transform, c.volumes[0].transform, "another seed, another cloud");
}

#[test]
fn cloud_keeps_optical_depth_when_particles_are_fewer_and_per_voxel_depth_is_small() {
    // Mean extinction over the central column, for the paper's count and for a tenth of it:
    // the radius follows the particle count so the cloud stays as thick.
    let column = |scene: &Scene| {
        let base = cloud::Params::default().base_centre;
        (0..40).map(|k| density_at(scene, base + Vec3::new(0.0, 0.1 + 0.1 * k as f32, 0.0))).sum::<f32>() / 40.0
    };
    let full = cloud_scene(&cloud::Params::default());
    let tenth = cloud_scene(&cloud::Params { particles: 7_529, ..cloud::Params::default() });
    let (d_full, d_tenth) = (column(&full), column(&tenth));
    println!("mean density on the central column: {d_full:.3} (75,290 particles), {d_tenth:.3} (7,529)");
    assert!(d_full > 0.5, "the cloud's core is nearly empty: {d_full}");
    assert!((d_tenth / d_full - 1.0).abs() < 0.35, "{d_tenth} vs {d_full}");

    // docs/model.md §3.6: keep the optical depth of one voxel of one volume ≲ 0.5.
    let gamma = cloud::Params::default().gamma;
    let worst = full
        .volumes
        .iter()
        .map(|v| {
            let g = full.grid_of(v);
            let cell = v.transform.scale.max_element() / g.dims().x as f32;
            gamma * v.density_scale * g.max_density() * cell
        })
        .fold(0.0, f32::max);
    println!("largest optical depth of one voxel: {worst:.3}");
    assert!(worst <= 0.5, "a voxel has optical depth {worst}");
}

#[test]
fn cloud_errors_name_the_field() {
    let err = |p: cloud::Params| cloud_scene_err(&p);
    assert_eq!(err(cloud::Params { particles: 0, ..Default::default() }), "cloud.particles");
    assert_eq!(err(cloud::Params { hg_g: 1.0, ..Default::default() }), "cloud.hg_g");
    assert_eq!(err(cloud::Params { size: Vec3::new(1.0, -1.0, 1.0), ..Default::default() }), "cloud.size.y");
    assert_eq!(err(cloud::Params { albedo: Vec3::splat(1.5), ..Default::default() }), "cloud.albedo");
    assert_eq!(err(cloud::Params { gamma: f32::NAN, ..Default::default() }), "cloud.gamma");
}

fn cloud_scene_err(p: &cloud::Params) -> String {
    let mut scene = empty_scene();
    let e = p.append_to(&mut scene).expect_err("invalid parameters are refused");
    assert!(scene.volumes.is_empty(), "nothing is appended on error");
    e.path
}

#[test]
fn lightning_has_exactly_the_papers_segments_connected_from_cloud_to_ground() {
    let p = lightning::Params::default();
    let segments = p.channel().expect("channel grows");
    assert_eq!(segments.len(), 287);
    assert_eq!(segments[0].a, p.start);
    let main: Vec<_> = segments.iter().filter(|s| s.order == 0).collect();
    assert!((main.last().unwrap().b.y - p.ground_y).abs() < 1e-4, "the main channel ends on the ground");
    assert!(main.len() < segments.len(), "there are branches");
    let orders = segments.iter().map(|s| s.order).max().unwrap();
    println!(
        "main channel {} segments, {} branch segments, deepest order {orders}",
        main.len(),
        segments.len() - main.len()
    );
    for (i, s) in segments.iter().enumerate().skip(1) {
        assert!(segments[..i].iter().any(|t| t.b == s.a), "segment {i} starts nowhere on the channel");
        assert!(s.b.y >= p.ground_y - 1e-4 && s.a.y >= p.ground_y - 1e-4, "segment {i} under the ground");
    }
    assert_eq!(p.channel().unwrap(), segments, "deterministic");

    let mut scene = empty_scene();
    let lights_before = scene.lights.len();
    lightning::Params { point_lights: 4, ..p.clone() }.append_to(&mut scene).unwrap();
    scene.validate().expect("validates");
    assert_eq!(scene.volumes.len(), 287);
    assert_eq!(scene.grids.len(), 1, "one cylinder template shared by all segments");
    assert!(matches!(scene.materials[0].kind, MaterialKind::Emissive));
    assert!(!scene.materials[0].absorbs(), "lightning casts no shadow");
    let lights = &scene.lights[lights_before..];
    assert_eq!(lights.len(), 4);
    let total: Vec3 =
        lights.iter().map(|l| if let Light::Point { intensity, .. } = l { *intensity } else { Vec3::ZERO }).sum();
    assert!((total - p.light_intensity).abs().max_element() < 1e-3, "the lights share the intensity");
    for l in lights {
        let Light::Point { position, .. } = l else { panic!("a point light") };
        let near = main.iter().any(|s| s.a.distance(*position) <= p.step_length);
        assert!(near, "light at {position} is off the main channel");
    }
}

#[test]
fn a_straight_bolt_is_seamless_at_its_joints() {
    // No turns, no branches: collinear segments whose end ramps must sum to a constant.
    let p = lightning::Params {
        segments: 10,
        start: Vec3::new(0.0, 1.0, 0.0),
        step_length: 0.1,
        tortuosity: 0.0,
        persistence: 1.0,
        branch_probability: 0.0,
        ..lightning::Params::default()
    };
    let mut scene = empty_scene();
    p.append_to(&mut scene).unwrap();
    assert_eq!(scene.volumes.len(), 10);
    let on_axis: Vec<f32> =
        (0..=200).map(|k| density_at(&scene, Vec3::new(0.0, 0.25 + 0.0025 * k as f32, 0.0))).collect();
    let (lo, hi) = on_axis.iter().fold((f32::MAX, 0.0f32), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    println!("axis density between joints: {lo:.4} … {hi:.4}");
    assert!(hi > 0.5 && (hi - lo) / hi < 0.01, "the channel's density varies {lo}…{hi} along its axis");
}

#[test]
fn lightning_errors_name_the_field() {
    let p = lightning::Params { segments: 10, ..Default::default() };
    assert_eq!(p.channel().unwrap_err().path, "lightning.segments", "too few segments to reach the ground");
    let p = lightning::Params { ground_y: 20.0, ..Default::default() };
    assert_eq!(p.channel().unwrap_err().path, "lightning.ground_y");
    let p = lightning::Params { emission: Vec3::new(1.0, -1.0, 0.0), ..Default::default() };
    assert_eq!(p.channel().unwrap_err().path, "lightning.emission");
}

#[test]
fn explosion_rises_cools_and_darkens_with_age() {
    let p = explosion::Params::default();
    let particles = p.simulate().expect("simulates");
    assert_eq!(particles.len(), 13_896);
    assert!(particles.iter().all(|q| q.position.is_finite() && q.position.y >= p.centre.y));
    // Release order: the first fifth is the oldest.
    let fifth = particles.len() / 5;
    let mean =
        |s: &[explosion::Particle], f: fn(&explosion::Particle) -> f32| s.iter().map(f).sum::<f32>() / s.len() as f32;
    let (old, young) = (&particles[..fifth], &particles[particles.len() - fifth..]);
    let (t_old, t_young) = (mean(old, |q| q.kelvin), mean(young, |q| q.kelvin));
    let (y_old, y_young) = (mean(old, |q| q.position.y), mean(young, |q| q.position.y));
    println!("oldest fifth: {t_old:.0} K at y = {y_old:.2} m; youngest fifth: {t_young:.0} K at y = {y_young:.2} m");
    assert!(t_young > t_old + 200.0, "older gas has cooled");
    assert!(y_old > y_young, "older gas has risen");
    assert!(t_young < p.fuel.params().flame_kelvin * 1.03 && t_old > p.ambient_kelvin);

    let mut scene = empty_scene();
    p.append_to(&mut scene).unwrap();
    scene.validate().expect("validates");
    assert_eq!(scene.volumes.len(), 13_896);
    assert_eq!(scene.grids.len(), 16, "one template per temperature level");
    assert!(matches!(scene.materials[0].kind, MaterialKind::Temperature { .. }));
    assert!(scene.materials[0].absorbs(), "fire is over-blended: it absorbs");

    // Stochastic rounding keeps the mean core temperature of the chosen levels unbiased.
    let core = |v: &kasumi_core::scene::Volume| scene.grid_of(v).sample_temperature(Vec3::splat(0.5));
    let levels: f32 = scene.volumes.iter().map(core).sum::<f32>() / scene.volumes.len() as f32;
    let truth: f32 = particles.iter().map(|q| q.kelvin).sum::<f32>() / particles.len() as f32;
    println!("mean particle core temperature {truth:.1} K, of the chosen levels {levels:.1} K");
    assert!((levels / truth - 1.0).abs() < 0.01, "{levels} vs {truth}");
    // Soot: cooler particles are denser.
    let first = &scene.volumes[0];
    let last = scene.volumes.last().unwrap();
    assert!(
        first.density_scale > last.density_scale,
        "old soot {} vs fresh flame {}",
        first.density_scale,
        last.density_scale
    );
}

#[test]
fn explosion_is_deterministic_stable_and_has_presets() {
    let p = explosion::Params { particles: 500, ..Default::default() };
    assert_eq!(p.simulate().unwrap(), p.simulate().unwrap());
    // A coarse step stays finite and above the ground (semi-implicit drag, exact cooling).
    let coarse = explosion::Params { step: 0.5, time: 5.0, drag: 20.0, ..p.clone() };
    assert!(coarse.simulate().unwrap().iter().all(|q| q.position.is_finite() && q.position.y >= 0.0));
    for fuel in [explosion::Fuel::Gasoline, explosion::Fuel::Propane, explosion::Fuel::Hydrogen] {
        let mut scene = empty_scene();
        explosion::Params { fuel, ..p.clone() }.append_to(&mut scene).unwrap();
        scene.validate().unwrap_or_else(|e| panic!("{fuel:?}: {e}"));
    }
    let bad = explosion::FuelParams { flame_kelvin: 200.0, ..explosion::Fuel::Propane.params() };
    let e = explosion::Params { fuel: explosion::Fuel::Custom(bad), ..p.clone() }.simulate().unwrap_err();
    assert_eq!(e.path, "explosion.fuel.flame_kelvin");
    let e = explosion::Params { temperature_levels: 1, ..p }.simulate().unwrap_err();
    assert_eq!(e.path, "explosion.temperature_levels");
}

#[test]
fn generators_compose_into_one_scene() {
    // The paper's Fig. 7: a cloud and a bolt under it, lit by the bolt's point lights.
    let mut scene = empty_scene();
    cloud::Params { particles: 2000, ..Default::default() }.append_to(&mut scene).unwrap();
    lightning::Params { point_lights: 3, ..Default::default() }.append_to(&mut scene).unwrap();
    scene.validate().expect("validates");
    assert_eq!(scene.volumes.len(), 2287);
    assert_eq!(scene.materials.len(), 2);
    assert_eq!(scene.lights.len(), 4);
    let bolt = &scene.volumes[2000];
    assert_eq!(bolt.material, 1, "indices are offset by what was already there");
    assert_eq!(bolt.grid, 6);
}

#[test]
fn the_phenomena_scene_files_load_with_the_papers_counts() {
    let assets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let load =
        |name: &str| kasumi_scenes::file::load(&assets.join(name)).unwrap_or_else(|e| panic!("assets/{name}: {e}"));
    let cloud = load("cloud.ron");
    assert_eq!(cloud.volumes.len(), 75_290);
    let fig7 = load("lightning.ron");
    assert_eq!(fig7.volumes.len(), 75_290 + 287, "cloud and bolt in one scene");
    assert_eq!(fig7.lights.len(), 6, "the bolt's point lights light the cloud");
    let fire = load("explosion.ron");
    assert_eq!(fire.volumes.len(), 13_896);
    for (name, s) in [("cloud", &cloud), ("lightning", &fig7), ("explosion", &fire)] {
        let view = s.view();
        let centre = s.bounds().centre();
        let (px, _) = view.project(centre).unwrap_or_else(|| panic!("{name}: the scene's centre is behind the camera"));
        assert!(
            px.x > 0.0 && px.y > 0.0 && px.x < s.film.width as f32 && px.y < s.film.height as f32,
            "{name}: the scene's centre projects to {px}, off the film"
        );
    }
}

/// The error predicted for the paper's scenes (`kasumi_core::predict`) is a relL2 below 1: the
/// lightning's many point lights make one term, the share of the lit power next to any of them.
#[test]
fn predictions_of_the_paper_scenes_stay_below_one() {
    for name in ["cloud", "lightning", "explosion"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../assets/{name}.ron"));
        let mut scene = kasumi_scenes::file::load(&path).unwrap();
        (scene.film.width, scene.film.height) = (500, 424);
        let p = kasumi_core::predict::predict(&scene, kasumi_core::pipeline::SplatSettings::default().refine.as_ref());
        let terms: Vec<String> =
            p.terms.iter().map(|t| format!("{} {:.3} → {:.1}%", t.what, t.value, 100.0 * t.rel_l2)).collect();
        println!("{name}: predicted {:.1}% ({})", 100.0 * p.rel_l2, terms.join("; "));
        assert!(p.rel_l2 < 1.0, "{name}: {p:?}");
        let lights = p.terms.iter().filter(|t| t.what == "power near a point light").count();
        assert!(lights <= 1, "{name}: {lights} point-light terms: {p:?}");
    }
}
