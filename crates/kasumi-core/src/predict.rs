//! An estimate of the splat method's error from the scene alone, before rendering.
//!
//! The stability maps of docs/ACCURACY.md measure how the splat method's relL2 against the
//! converged reference grows with each quantity that breaks it. [`predict`] reads those
//! quantities off a scene and looks each up on its measured curve:
//!
//! | quantity | read from the scene | curve (`kasumi study --sweep`) |
//! |---|---|---|
//! | optical depth per cell | mass-weighted mean of `γ·ρ·cell` over absorbing cells | `core:hg_medium`, `tau=0.01..8` |
//! | point light near the medium | the nearest point light's distance outside the volumes' bounds, in finest cells (the worst light counts once) | `core:gaussian_blob`, `point_light=-4..32` |
//! | camera in the medium | the camera's distance to the bounds' centre over their half-diagonal | `core:gaussian_blob`, `camera_distance=1..0.05` |
//! | sub-pixel cells | the finest cell's footprint in pixels | `core:thin_voxels`, `footprint=0.1..30` |
//! | flat cells | the largest edge ratio of a cell (≥ 4: the plates of `core:thin_voxels`) | `core:thin_voxels` at its defaults |
//!
//! Refinement below level 0 ([`crate::refine`]) changes three of the maps, so each has two
//! curves: one measured without refinement (2026-12-16, before it existed and with one source
//! per splat: `--refine off` now errs less) and one with it (2026-12-17, the defaults; the
//! optical-depth and point-light curves 2026-12-23, with the splat's source slope; the
//! footprint and flat-cell curves 2026-12-24, with sub-pixel splats box-filtered). The camera
//! map has one. A term
//! blends its two curves by the share of the absorbing mass that [`crate::refine::choose`]
//! refines for the scene's own view: all of it on the maps' scenes, none where refinement is
//! off or the cells are sub-pixel.
//!
//! The terms add in quadrature over a base of 1% (the benign scenes of the trade-off table
//! measure 0.2–1.3%). A scene outside every failure regime predicts about the base; one inside
//! a regime predicts what the regime's map measured at the same value. The prediction is
//! conservative by construction — each curve is the worst scene measured for its quantity,
//! and a clumpy medium's mass-weighted τ over-states its thin parts — and
//! `tests/predict.rs` checks that it never under-estimates the measured error of the core
//! scenes by more than 1.5×.

use glam::Vec3;

use crate::refine::{self, RefineCache, RefineSettings};
use crate::scene::{Light, Scene};
use crate::variation::{cell_footprint_px, finest_cell};

/// The predicted relL2 and what it is made of.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Prediction {
    /// The predicted relL2 against the converged reference.
    pub rel_l2: f64,
    /// Each failure regime the scene is in, with its share of the prediction (relL2) and the
    /// quantity it was read at, largest first.
    pub terms: Vec<Term>,
}

/// One failure regime's contribution to a [`Prediction`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Term {
    /// What breaks (`optical depth per cell`, …).
    pub what: &'static str,
    /// The scene's value of the quantity.
    pub value: f64,
    /// relL2 the regime's stability map measured at that value.
    pub rel_l2: f64,
}

/// The error of benign scenes.
const BASE: f64 = 0.01;

/// Terms below this are left out of [`Prediction::terms`] (they do not change the total).
const NEGLIGIBLE: f64 = 0.005;

/// relL2 against optical depth per cell (`core:hg_medium`, `tau=0.01..8:8`).
const TAU: &[(f64, f64)] = &[
    (0.0, 0.0),
    (0.01, 0.0101),
    (0.026, 0.0212),
    (0.068, 0.0519),
    (0.175, 0.1164),
    (0.456, 0.214),
    (1.185, 0.4351),
    (3.079, 0.7836),
    (8.0, 0.9805),
];

/// [`TAU`] at the defaults: refinement below level 0 and the splat's source slope
/// (2026-12-23).
const TAU_REFINED: &[(f64, f64)] = &[
    (0.0, 0.0),
    (0.01, 0.0101),
    (0.026, 0.0212),
    (0.068, 0.0207),
    (0.175, 0.0642),
    (0.456, 0.1301),
    (1.185, 0.1618),
    (3.079, 0.1786),
    (8.0, 0.4466),
];

/// relL2 against a point light's distance outside the bounds in finest cells (negative
/// inside; `core:gaussian_blob`, `point_light=-4..32:7`).
const POINT_LIGHT: &[(f64, f64)] =
    &[(-4.0, 0.4611), (2.0, 0.0328), (8.0, 0.0107), (14.0, 0.0071), (20.0, 0.006), (26.0, 0.0053), (32.0, 0.005)];

/// [`POINT_LIGHT`] at the defaults: refinement below level 0, the light's texels at a tenth of
/// the density's distances, `Li` averaged over the kernels near the light, the splat's source
/// slope (2026-12-23).
const POINT_LIGHT_REFINED: &[(f64, f64)] =
    &[(-4.0, 0.3307), (2.0, 0.0051), (8.0, 0.0013), (14.0, 0.0033), (20.0, 0.0031), (26.0, 0.0029), (32.0, 0.0028)];

/// relL2 against the camera's distance to the bounds' centre over their half-diagonal
/// (`core:gaussian_blob`, `camera_distance=1..0.05:6`, whose camera starts 3.89 half-diagonals
/// from the centre).
const CAMERA: &[(f64, f64)] =
    &[(0.195, 0.1041), (0.354, 0.063), (0.646, 0.0107), (1.17, 0.0072), (2.14, 0.0076), (3.89, 0.0074)];

/// The extra relL2 of sub-pixel cells over the same scene's floor, against the finest cell's
/// footprint in pixels (`core:thin_voxels`, `footprint=0.1..30:7`, minus its 17.6% floor).
const FOOTPRINT: &[(f64, f64)] = &[(0.1, 0.204), (0.259, 0.092), (0.669, 0.0)];

/// [`FOOTPRINT`] with refinement below level 0 and sub-pixel splats box-filtered, over its
/// 5.07% floor (2026-12-24).
const FOOTPRINT_REFINED: &[(f64, f64)] = &[(0.1, 0.2203), (0.259, 0.0972), (0.669, 0.0128), (1.732, 0.0)];

/// The floor of flat cells, from a largest-to-smallest edge ratio of 4 up (`core:thin_voxels`:
/// 17.6–18.2% at every footprint above 0.67 px).
const FLAT_CELLS: f64 = 0.176;

/// [`FLAT_CELLS`] with refinement below level 0 (5.06–5.15% from 1.73 px up, 2026-12-24; the
/// half cells are under a pixel across the plates and box-filtered).
const FLAT_CELLS_REFINED: f64 = 0.0507;

/// Cells whose largest edge is this many times their smallest count as flat.
const FLAT_RATIO: f32 = 4.0;

/// `curve` (x ascending) at `x`, linear between points, clamped to its ends.
fn lookup(curve: &[(f64, f64)], x: f64) -> f64 {
    let (first, last) = (curve[0], curve[curve.len() - 1]);
    if x <= first.0 {
        return first.1;
    }
    if x >= last.0 {
        return last.1;
    }
    curve
        .windows(2)
        .find(|w| x <= w[1].0)
        .map_or(last.1, |w| w[0].1 + (w[1].1 - w[0].1) * (x - w[0].0) / (w[1].0 - w[0].0))
}

/// Per grid, `[Σρ, Σρ²]` over its cells: read once per grid, however many instances share it.
fn moments(scene: &Scene) -> Vec<[f64; 2]> {
    scene
        .grids
        .iter()
        .map(|g| {
            g.density().iter().fold([0.0, 0.0], |[s, s2], &r| [s + f64::from(r), s2 + f64::from(r) * f64::from(r)])
        })
        .collect()
}

/// The absorbing volumes of `scene` with the mass of a cell of density 1 in each, `ds·V/n`
/// (density scale, box volume, cell count): an instance's mass is that times its grid's `Σρ`.
fn absorbing(scene: &Scene) -> impl Iterator<Item = (usize, f64)> + '_ {
    scene.volumes.iter().enumerate().filter(|(_, v)| scene.material_of(v).absorbs()).map(|(i, v)| {
        let cells = f64::from(scene.grid_of(v).dims().element_product());
        (i, f64::from(v.density_scale) * f64::from(v.transform.scale.element_product()) / cells)
    })
}

/// The mass-weighted mean optical depth per cell over the scene's absorbing volumes.
fn mean_tau(scene: &Scene, moments: &[[f64; 2]]) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (i, unit_mass) in absorbing(scene) {
        let v = &scene.volumes[i];
        let [sum, sum2] = moments[v.grid];
        // A cell's optical depth is k·ρ and its mass unit_mass·ρ.
        let cell = f64::from(v.transform.cell_size(scene.grid_of(v).dims()).max_element());
        let k = f64::from(scene.material_of(v).gamma * v.density_scale) * cell;
        num += unit_mass * k * sum2;
        den += unit_mass * sum;
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// The share of the absorbing mass that refinement below level 0 refines for the scene's view
/// (0 without `refine`).
fn refined_share(scene: &Scene, moments: &[[f64; 2]], refine: Option<&RefineSettings>) -> f64 {
    let Some(settings) = refine else { return 0.0 };
    let (levels, _) = refine::choose(scene, &scene.view(), settings, &mut RefineCache::default(), |_| true);
    let (mut refined, mut total) = (0.0, 0.0);
    for (i, unit_mass) in absorbing(scene) {
        let m = unit_mass * moments[scene.volumes[i].grid][0];
        total += m;
        if levels[i] > 0 {
            refined += m;
        }
    }
    if total > 0.0 { refined / total } else { 0.0 }
}

/// `unrefined` and `refined` blended by the refined share `f`.
fn blend(unrefined: f64, refined: f64, f: f64) -> f64 {
    (1.0 - f) * unrefined + f * refined
}

/// The largest edge ratio of any volume's cells.
fn flattest_cell(scene: &Scene) -> f32 {
    scene
        .volumes
        .iter()
        .map(|v| {
            let cell = v.transform.cell_size(scene.grid_of(v).dims());
            cell.max_element() / cell.min_element().max(f32::MIN_POSITIVE)
        })
        .fold(1.0, f32::max)
}

/// The splat method's predicted relL2 on `scene` at its default settings with refinement below
/// level 0 at `refine` (`None`: off), from the scene's optical depths, lights, camera and
/// footprints (see the module docs).
#[must_use]
pub fn predict(scene: &Scene, refine: Option<&RefineSettings>) -> Prediction {
    let moments = moments(scene);
    let f = refined_share(scene, &moments, refine);
    let curve =
        |unrefined: &[(f64, f64)], refined: &[(f64, f64)], x: f64| blend(lookup(unrefined, x), lookup(refined, x), f);
    let mut terms = Vec::new();
    let tau = mean_tau(scene, &moments);
    terms.push(Term { what: "optical depth per cell", value: tau, rel_l2: curve(TAU, TAU_REFINED, tau) });

    let b = scene.bounds();
    let (centre, half) = (0.5 * (b.min + b.max), 0.5 * (b.max - b.min));
    let cell = f64::from(finest_cell(scene));
    // Only the worst point light counts: the map measured one light, and many lights near a
    // medium (a bolt's glow) are no worse than the nearest of them.
    let mut worst_light: Option<Term> = None;
    for l in &scene.lights {
        if let Light::Point { position, .. } = *l {
            // Distance outside the box (negative: depth inside, to the nearest face).
            let d = (position - centre).abs() - half;
            let outside = d.max(Vec3::ZERO).length();
            let dist = if outside > 0.0 { f64::from(outside) } else { f64::from(d.max_element()) };
            let cells = dist / cell.max(f64::MIN_POSITIVE);
            let rel_l2 = curve(POINT_LIGHT, POINT_LIGHT_REFINED, cells);
            let term = Term { what: "point light near the medium", value: cells, rel_l2 };
            if worst_light.as_ref().is_none_or(|w| term.rel_l2 > w.rel_l2) {
                worst_light = Some(term);
            }
        }
    }
    terms.extend(worst_light);

    let q = f64::from((scene.camera.position - centre).length() / half.length().max(f32::MIN_POSITIVE));
    terms.push(Term { what: "camera in the medium", value: q, rel_l2: lookup(CAMERA, q) });

    let footprint = f64::from(cell_footprint_px(scene));
    if footprint > 0.0 {
        let rel_l2 = curve(FOOTPRINT, FOOTPRINT_REFINED, footprint);
        terms.push(Term { what: "sub-pixel cells", value: footprint, rel_l2 });
    }
    let flat = flattest_cell(scene);
    if flat >= FLAT_RATIO {
        terms.push(Term {
            what: "flat cells",
            value: f64::from(flat),
            rel_l2: blend(FLAT_CELLS, FLAT_CELLS_REFINED, f),
        });
    }

    let rel_l2 = (BASE * BASE + terms.iter().map(|t| t.rel_l2 * t.rel_l2).sum::<f64>()).sqrt();
    terms.retain(|t| t.rel_l2 >= NEGLIGIBLE);
    terms.sort_by(|a, b| b.rel_l2.total_cmp(&a.rel_l2));
    Prediction { rel_l2, terms }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes;
    use crate::variation::Param;

    #[test]
    fn curves_interpolate_and_clamp() {
        assert_eq!(lookup(TAU, 100.0), 0.9805);
        assert!((lookup(TAU, 0.005) - 0.00505).abs() < 1e-9);
        assert_eq!(lookup(POINT_LIGHT, -10.0), 0.4611);
        assert_eq!(lookup(FOOTPRINT, 5.0), 0.0);
    }

    #[test]
    fn a_scene_predicts_its_maps_value() {
        // The homogeneous medium at τ 1.185 per cell is a point of its own map.
        let s = Param::Tau.apply(&test_scenes::hg_medium(64, 64), 1.185).unwrap();
        let p = predict(&s, None);
        assert_eq!(p.terms[0].what, "optical depth per cell");
        assert!((p.terms[0].value - 1.185).abs() < 1e-3 && (p.terms[0].rel_l2 - 0.4351).abs() < 1e-3, "{p:?}");
        // A point light inside the bounds dominates.
        let s = Param::PointLight.apply(&test_scenes::gaussian_blob(64, 64), -4.0).unwrap();
        assert_eq!(predict(&s, None).terms[0].what, "point light near the medium");
    }

    #[test]
    fn refinement_selects_the_refined_maps() {
        // On the map's own film every cell of the medium is refined; at a quarter of it the
        // refined cells would be sub-pixel, so none is.
        let refine = RefineSettings::default();
        for (film, share) in [(128, 1.0), (32, 0.0)] {
            let s = Param::Tau.apply(&test_scenes::hg_medium(film, film), 1.185).unwrap();
            assert_eq!(refined_share(&s, &moments(&s), Some(&refine)), share, "{film}²");
            let tau = predict(&s, Some(&refine)).terms[0].rel_l2;
            let expected = blend(0.4351, 0.1618, share);
            assert!((tau - expected).abs() < 1e-3, "{film}²: {tau} vs {expected}");
        }
        let s = Param::Tau.apply(&test_scenes::hg_medium(128, 128), 1.185).unwrap();
        assert_eq!(refined_share(&s, &moments(&s), None), 0.0);
    }
}
