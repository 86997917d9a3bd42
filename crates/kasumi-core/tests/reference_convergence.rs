//! Convergence of the reference: halving the eye and shadow steps and doubling the rays per
//! pixel per axis ([`ReferenceSettings::refined`]) changes each test scene by less than 0.5%
//! relL2, so the default settings are converged to that level.

use std::time::Instant;

use kasumi_core::NoProgress;
use kasumi_core::Scene;
use kasumi_core::metrics::rel_l2;
use kasumi_core::reference::{ReferenceSettings, render};
use kasumi_core::test_scenes;

/// Image side for most scenes: small, so a refined render (8× the work) stays a few seconds.
const SIZE: u32 = 32;

fn check(name: &str, scene: &Scene) {
    let settings = ReferenceSettings::default();
    let start = Instant::now();
    let coarse = render(scene, &settings, &NoProgress).expect("valid scene");
    let coarse_s = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let fine = render(scene, &settings.refined(), &NoProgress).expect("valid scene");
    let fine_s = start.elapsed().as_secs_f64();
    let err = rel_l2(&coarse, &fine).expect("the refined image is not black");
    println!("{name}: relL2(default, refined) = {:.4}%, default {coarse_s:.2} s, refined {fine_s:.2} s", 100.0 * err);
    assert!(err < 0.005, "{name}: default settings differ from refined ones by {:.3}% relL2", 100.0 * err);
}

#[test]
fn homogeneous_cube() {
    check("homogeneous_cube", &test_scenes::homogeneous_cube(SIZE, SIZE));
}

#[test]
fn hg_medium() {
    check("hg_medium", &test_scenes::hg_medium(SIZE, SIZE));
}

#[test]
fn overlapping_spheres() {
    check("overlapping_spheres", &test_scenes::overlapping_spheres(SIZE, SIZE));
}

#[test]
fn emissive_in_scattering() {
    check("emissive_in_scattering", &test_scenes::emissive_in_scattering(SIZE, SIZE));
}

#[test]
fn point_light() {
    check("point_light", &test_scenes::point_light(SIZE, SIZE));
}

#[test]
fn phong_sphere() {
    check("phong_sphere", &test_scenes::phong_sphere(SIZE, SIZE));
}

#[test]
fn thin_voxels() {
    // The plates' many sharp edges make the stratified pixel estimate the slowest to settle
    // (O(1/spp) on edge pixels); at 48 × 48 a smaller share of the pixels lies on an edge.
    check("thin_voxels", &test_scenes::thin_voxels(48, 48));
}

#[test]
fn asymmetric_two_lights() {
    check("asymmetric_two_lights", &test_scenes::asymmetric_two_lights(SIZE, SIZE));
}
