//! Where the splat method fails, held to its measured error: one test per failure class of the
//! stability map (docs/ACCURACY.md), each at the class's worst value of its `kasumi study
//! --sweep` range, at 64×64 against the converged reference. The bounds are the errors measured
//! (`cargo test --release -p kasumi-core --test stability -- --nocapture`, which prints them)
//! plus a tenth, at least 0.1 percentage points: a change that makes a failure worse fails
//! here, and one that makes it better should lower the bound. Measured 2026-12-23, with the
//! splat's source slope:
//!
//! | class | benign end | worst end |
//! |---|---|---|
//! | dense media (`hg_medium`, τ per cell) | τ 0.05: 4.81% | τ 8: 96.1% (98.8% with one source per splat) |
//! | point light in the bounds (`gaussian_blob`) | 32 cells out: 0.37% | 2 cells inside: 13.2% |
//! | sub-pixel, edge-on plates (`thin_voxels`) | 4 px a cell: 5.06% | 0.3 px: 26.0% |
//! | back light (`gaussian_blob`) | front-lit: 0.41% | back-lit: 0.64% |
//! | lights (`asymmetric_two_lights`) | 1: 1.21% | 8: 1.21% |
//! | interpenetration (`overlapping_spheres`) | as placed: 1.21% | concentric: 2.01% |
//! | camera into the medium (`gaussian_blob`) | outside: 0.42% | 0.1 of the distance: 2.66% |

use kasumi_core::NoProgress;
use kasumi_core::metrics::rel_l2;
use kasumi_core::pipeline::{SplatSettings, render_splat};
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::variation::Param;
use kasumi_core::{Scene, test_scenes};

/// The splat's relL2 against the converged reference on `scene` with `param` at `value`.
fn error_at(scene: &Scene, param: Param, value: f32) -> f64 {
    let s = param.apply(scene, value).unwrap();
    let r = reference::render(&s, &ReferenceSettings::default(), &NoProgress).unwrap();
    let (a, _) = render_splat(&s, &SplatSettings::default()).unwrap();
    let e = rel_l2(&a, &r).unwrap();
    println!("{param} = {value}: splat relL2 {:.2}%", 100.0 * e);
    e
}

/// The error at `good`, the benign end of the range, and at `worst` stay under their measured
/// bounds.
fn holds(scene: &Scene, param: Param, good: f32, good_bound: f64, worst: f32, bound: f64) {
    let g = error_at(scene, param, good);
    assert!(g <= good_bound, "{param} = {good}: {:.2}% > {:.2}%", 100.0 * g, 100.0 * good_bound);
    let w = error_at(scene, param, worst);
    assert!(w <= bound, "{param} = {worst}: {:.2}% > the measured bound {:.2}%", 100.0 * w, 100.0 * bound);
}

#[test]
fn dense_media() {
    holds(&test_scenes::hg_medium(64, 64), Param::Tau, 0.05, 0.053, 8.0, 1.057);
}

/// 11.4% at 2 cells inside with `Li` taken at each cell's centre: its kernel average gives each
/// cell its exact power and lowers the error at 128² (29.9% → 26.3% there), but at 64² spreads
/// the light's peak over fewer, wider pixels.
#[test]
fn point_light_inside_the_bounds() {
    holds(&test_scenes::gaussian_blob(64, 64), Param::PointLight, 32.0, 0.0047, -2.0, 0.146);
}

#[test]
fn sub_pixel_and_edge_on_voxels() {
    holds(&test_scenes::thin_voxels(64, 64), Param::Footprint, 4.0, 0.0557, 0.3, 0.286);
}

#[test]
fn back_light() {
    holds(&test_scenes::gaussian_blob(64, 64), Param::LightAngle, 0.0, 0.0052, 180.0, 0.0074);
}

#[test]
fn many_lights() {
    holds(&test_scenes::asymmetric_two_lights(64, 64), Param::Lights, 1.0, 0.014, 8.0, 0.0139);
}

#[test]
fn interpenetrating_boxes() {
    holds(&test_scenes::overlapping_spheres(64, 64), Param::Overlap, 0.0, 0.0134, 1.0, 0.0225);
}

#[test]
fn camera_inside_the_medium() {
    holds(&test_scenes::gaussian_blob(64, 64), Param::CameraDistance, 1.0, 0.0052, 0.1, 0.0293);
}
