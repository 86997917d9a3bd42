//! The sky light drawn as N directional lights: the reference of the same N converges as N
//! grows, the splat method agrees with the reference at the same N, and the N the error
//! budget picks is close to the converged sky.

use std::path::Path;

use kasumi_core::metrics::rel_l2;
use kasumi_core::{Image, NoProgress, ReferenceSettings, Scene, SplatSettings, reference, render_splat};
use kasumi_scenes::file;

/// A lumpy ball of forward-scattering medium (optical depth about 3 across) under a blue sky
/// with a bright horizon and a dark ground.
fn scene(directions: &str) -> Scene {
    let text = format!(
        r#"(version: 1, film: (width: 24, height: 24),
            camera: (position: (0, 0.5, 4), target: (0, 0, 0), up: (0, 1, 0), projection: Perspective(fov_y_deg: 40)),
            lights: [Sky(zenith: (0.3, 0.5, 1.2), horizon: (1.0, 0.95, 0.9), ground: (0.15, 0.12, 0.1), {directions})],
            materials: [(name: "m", gamma: 2.0, kind: Phase(albedo: (0.9, 0.9, 0.9), phase: HenyeyGreenstein(g: 0.6)))],
            grids: [(name: "g", source: Gaussian(dims: (12, 12, 12), sigma: 0.22, peak: 1.5))],
            volumes: [(grid: "g", material: "m", transform: (size: (2, 2, 2)))])"#
    );
    file::parse(&text, Path::new("sky.ron")).unwrap().build(Path::new("sky.ron")).unwrap()
}

fn reference_of(scene: &Scene) -> Image {
    let settings = ReferenceSettings { spp: 1, step: 0.5, ..ReferenceSettings::default() };
    reference::render(scene, &settings, &NoProgress).unwrap()
}

#[test]
fn the_sky_converges_as_directions_grow_and_the_splats_follow() {
    let converged = reference_of(&scene("directions: Some(256)"));
    let errors: Vec<(u32, f64)> = [4u32, 16, 64]
        .iter()
        .map(|&n| (n, rel_l2(&reference_of(&scene(&format!("directions: Some({n})"))), &converged).unwrap()))
        .collect();
    println!("reference of N directions against 256: {errors:?}");
    assert!(errors.windows(2).all(|w| w[1].1 < w[0].1), "the error falls as N grows: {errors:?}");
    assert!(errors[2].1 < 0.05, "{errors:?}");

    // The budget's choices (on the unshadowed term) against the converged sky: a looser
    // budget picks fewer directions, and each stays within twice its budget of the sky.
    let mut picked = Vec::new();
    for tolerance in [0.01, 0.05, 0.2] {
        let auto = scene(&format!("tolerance: {tolerance}"));
        let error = rel_l2(&reference_of(&auto), &converged).unwrap();
        println!("tolerance {tolerance}: {} directions, {error:.4} from 256", auto.lights.len());
        assert!(error < 2.0 * tolerance, "tolerance {tolerance}: {error}");
        picked.push(auto.lights.len());
    }
    assert!(picked.windows(2).all(|w| w[1] < w[0]), "{picked:?}");

    // The splat method with the same lights against the reference with the same lights.
    let same = scene("directions: Some(64)");
    let (splat, _) = render_splat(&same, &SplatSettings::default()).unwrap();
    let splat_error = rel_l2(&splat, &reference_of(&same)).unwrap();
    println!("splat against reference, 64 directions: {splat_error:.4}");
    assert!(splat_error < 0.05, "{splat_error}");
}
