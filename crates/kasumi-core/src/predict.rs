//! An estimate of the splat method's error from the scene alone, before rendering.
//!
//! The stability maps of docs/ACCURACY.md measure how the splat method's relL2 against the
//! converged reference grows with each quantity that breaks it. [`predict`] reads those
//! quantities off a scene and looks each up on its measured curve:
//!
//! | quantity | read from the scene | curve (`kasumi study --sweep`) |
//! |---|---|---|
//! | optical depth per cell at density edges | the optical depth `γ·Δρ·cell` of the density jump `Δρ` between neighbouring cells (and the zero padding), averaged weighted by itself and the cell volume, over absorbing volumes | `core:hg_medium`, `tau=0.01..8` |
//! | power near a point light | the share of the lit media's unshadowed single-scattered power on cells within 4 of their edges of a point light | `core:gaussian_blob`, `point_light=-4..32` and `-4..2` |
//! | camera in the medium | the camera's distance to the bounds' centre over their half-diagonal | `core:gaussian_blob`, `camera_distance=1..0.05` |
//! | sub-pixel cells | the finest absorbing cell's footprint in pixels | `core:thin_voxels`, `footprint=0.1..30` |
//! | flat cells | the largest edge ratio of a cell (≥ 4: the plates of `core:thin_voxels`) | `core:thin_voxels` at its defaults |
//!
//! Refinement below level 0 ([`crate::refine`]) changes three of the maps, so each has two
//! curves: one measured without refinement (2026-12-16, before it existed and with one source
//! per splat: `--refine off` now errs less) and one with it (2026-12-17, the defaults; the
//! optical-depth curve 2026-12-23, with the splat's source slope; the point-light curve
//! 2026-12-23 and 2026-12-24, the footprint and flat-cell curves 2026-12-24, with sub-pixel
//! splats box-filtered). The camera
//! map has one. A term
//! blends its two curves by the share of the absorbing mass that [`crate::refine::choose`]
//! refines for the scene's own view: all of it on the maps' scenes, none where refinement is
//! off or the cells are sub-pixel.
//!
//! Both of the first two read what breaks the splat rather than where the bounds are: a
//! homogeneous cube's error sits at its hard faces, where the transmittance changes most within
//! one cell, and a smooth blob of the same optical depth per cell is a few times closer (its
//! edges read a fraction of its peak τ); a point light's error sits in the few cells next to it,
//! so a light deep inside the bounds but in empty space (a bolt under a cloud, a light between
//! the puffs) predicts what its nearest density receives, not the map's worst point. The
//! sub-pixel term reads the finest cell of the absorbing volumes only: emission alone adds, and
//! the box filter keeps its mass.
//!
//! The terms add in quadrature over a base of 1% (the benign scenes of the trade-off table
//! measure 0.2–1.3%). A scene outside every failure regime predicts about the base; one inside
//! a regime predicts what the regime's map measured at the same value. The prediction is
//! conservative by construction — each curve is the worst scene measured for its quantity —
//! and
//! `tests/predict.rs` checks that it never under-estimates the measured error of the core
//! scenes by more than 1.5×.

use glam::{UVec3, Vec3};
use rayon::prelude::*;

use crate::lit::cell_coords;
use crate::refine::{self, RefineCache, RefineSettings};
use crate::scene::volume::cell_centre;
use crate::scene::{Light, Scene};
use crate::shading::is_lit;
use crate::variation::footprint_px;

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

/// relL2 against the optical depth per cell at density edges ([`edge_tau`]; the homogeneous
/// cube's τ per cell: `core:hg_medium`, `tau=0.01..8:8`).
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

/// [`TAU`] at the defaults: refinement below level 0 and the splat's source slope, along and
/// across the light's rays and along the view ray (2026-12-24).
const TAU_REFINED: &[(f64, f64)] = &[
    (0.0, 0.0),
    (0.01, 0.0093),
    (0.026, 0.0179),
    (0.068, 0.0096),
    (0.175, 0.0186),
    (0.456, 0.0794),
    (1.185, 0.1547),
    (3.079, 0.1592),
    (8.0, 0.2657),
];

/// relL2 against the share of the power near a point light ([`near_light_share`]) without
/// refinement, from `core:gaussian_blob`, `point_light=-4..32:7` (2026-12-16): the light 4 cells
/// inside the box (share 0.294), 2 cells outside (0.0092), and at share 0 the map interpolated
/// between 2 and 8 cells outside to 4 cells, where the share reaches 0.
const POINT_LIGHT: &[(f64, f64)] = &[(0.0, 0.0254), (0.0092, 0.0328), (0.2944, 0.4611)];

/// [`POINT_LIGHT`] at the defaults: refinement below level 0, the light's texels at a tenth of
/// the density's distances, `Li` averaged over the kernels near the light, the splat's source
/// slope, from `point_light=-4..2:7` (2026-12-24; the light 2, 1, 0 cells outside the box and
/// 1–4 inside), and at share 0 the largest error measured with the light 8–32 cells outside
/// (`point_light=-4..32:7`, 2026-12-23).
const POINT_LIGHT_REFINED: &[(f64, f64)] = &[
    (0.0, 0.0033),
    (0.0092, 0.0052),
    (0.0280, 0.0093),
    (0.0637, 0.0641),
    (0.1228, 0.1065),
    (0.1842, 0.2630),
    (0.2343, 0.3123),
    (0.2944, 0.3307),
];

/// relL2 against the camera's distance to the bounds' centre over their half-diagonal
/// (`core:gaussian_blob`, `camera_distance=1..0.05:6`, whose camera starts 3.89 half-diagonals
/// from the centre).
const CAMERA: &[(f64, f64)] =
    &[(0.195, 0.1041), (0.354, 0.063), (0.646, 0.0107), (1.17, 0.0072), (2.14, 0.0076), (3.89, 0.0074)];

/// The extra relL2 of sub-pixel cells over the same scene's floor, against the finest
/// absorbing cell's footprint in pixels (`core:thin_voxels`, `footprint=0.1..30:7`, minus its
/// 17.6% floor).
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

/// Per grid, `Σρ` over its cells: read once per grid, however many instances share it.
fn masses(scene: &Scene) -> Vec<f64> {
    scene.grids.par_iter().map(|g| g.density().iter().map(|&r| f64::from(r)).sum()).collect()
}

/// Per grid used by an absorbing volume, `[Σ|Δρ|, Σ|Δρ|²]` over every pair of face-adjacent
/// cells and every boundary cell with the zero padding beyond it (0 for the other grids).
fn jumps(scene: &Scene) -> Vec<[f64; 2]> {
    let mut used = vec![false; scene.grids.len()];
    for (i, _) in absorbing(scene) {
        used[scene.volumes[i].grid] = true;
    }
    scene
        .grids
        .iter()
        .zip(used)
        .map(|(g, used)| if used { grid_jumps(g.dims(), g.density()) } else { [0.0; 2] })
        .collect()
}

fn grid_jumps(dims: UVec3, rho: &[f32]) -> [f64; 2] {
    let (nx, ny, nz) = (dims.x as usize, dims.y as usize, dims.z as usize);
    let slice = nx * ny;
    (0..nz)
        .into_par_iter()
        .map(|z| {
            let mut s = [0.0f64; 2];
            let mut add = |a: f32, b: f32| {
                let j = f64::from((a - b).abs());
                s[0] += j;
                s[1] += j * j;
            };
            for y in 0..ny {
                for x in 0..nx {
                    let i = x + nx * y + slice * z;
                    let r = rho[i];
                    // The pair with the next cell along each axis (the padding past the last),
                    // and the padding before the first.
                    add(r, if x + 1 < nx { rho[i + 1] } else { 0.0 });
                    add(r, if y + 1 < ny { rho[i + nx] } else { 0.0 });
                    add(r, if z + 1 < nz { rho[i + slice] } else { 0.0 });
                    for first in [x == 0, y == 0, z == 0] {
                        if first {
                            add(r, 0.0);
                        }
                    }
                }
            }
            s
        })
        .reduce(|| [0.0; 2], |a, b| [a[0] + b[0], a[1] + b[1]])
}

/// The absorbing volumes of `scene` with the world volume of one of their cells.
fn absorbing(scene: &Scene) -> impl Iterator<Item = (usize, f64)> + '_ {
    scene.volumes.iter().enumerate().filter(|(_, v)| scene.material_of(v).absorbs()).map(|(i, v)| {
        let cells = f64::from(scene.grid_of(v).dims().element_product());
        (i, f64::from(v.transform.scale.element_product()) / cells)
    })
}

/// The optical depth per cell at the media's density edges: the optical depth of the density
/// jump between neighbouring cells (`γ·|Δρ|·cell`), averaged over the jumps weighted by
/// themselves and by the cell volume. A homogeneous cube at τ per cell reads τ (its jumps are
/// all at its faces, each the whole density), the point of its map; a smooth blob at the same
/// τ reads the steepest part of its falloff, a fraction of τ.
fn edge_tau(scene: &Scene, jumps: &[[f64; 2]]) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (i, cell_volume) in absorbing(scene) {
        let v = &scene.volumes[i];
        let [sum, sum2] = jumps[v.grid];
        let cell = f64::from(v.transform.cell_size(scene.grid_of(v).dims()).max_element());
        let k = f64::from(scene.material_of(v).gamma * v.density_scale) * cell;
        num += cell_volume * k * k * sum2;
        den += cell_volume * k * sum;
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// Cells within this many of their own smallest edges of a point light count as near it: the
/// error of [`POINT_LIGHT`]'s map sits in a few pixels around the light, where `Li = I/r²`
/// changes by orders of magnitude across a cell.
const NEAR_CELLS: f32 = 4.0;

/// Cells sampled for the far part of [`near_light_share`]'s total.
const POWER_SAMPLES: usize = 1 << 20;

/// Unshadowed `Li` of every light at `x`, summed (a point light's `r` clamped to half `cell`).
fn incident(lights: &[Light], x: Vec3, cell: f32) -> f64 {
    lights
        .iter()
        .map(|l| match *l {
            Light::Directional { irradiance, .. } => f64::from(irradiance.element_sum() / 3.0),
            Light::Point { position, intensity } => {
                f64::from(intensity.element_sum() / 3.0 / (position - x).length_squared().max(0.25 * cell * cell))
            }
        })
        .sum()
}

/// The share of the lit media's single-scattered power, unshadowed (`γ·ρ·Li` times the cell
/// volume, summed over the lights), that falls on cells within [`NEAR_CELLS`] of a point light:
/// 0 with every point light away from the density however deep inside the bounds it is, and
/// large with one inside a dense part. The near cells are summed exactly; the rest from about
/// [`POWER_SAMPLES`] cells (every `stride`-th, `stride` odd).
fn near_light_share(scene: &Scene) -> f64 {
    let points: Vec<Vec3> = scene
        .lights
        .iter()
        .filter_map(|l| if let Light::Point { position, .. } = *l { Some(position) } else { None })
        .collect();
    if points.is_empty() {
        return 0.0;
    }
    let lit: Vec<usize> = (0..scene.volumes.len())
        .filter(|&i| {
            let v = &scene.volumes[i];
            let m = scene.material_of(v);
            is_lit(m) && m.gamma * v.density_scale > 0.0
        })
        .collect();
    let cells = |i: usize| scene.grid_of(&scene.volumes[i]).density().len();
    let stride = lit.iter().map(|&i| cells(i)).sum::<usize>().div_ceil(POWER_SAMPLES) | 1;
    let mut first = Vec::with_capacity(lit.len());
    let mut offset = 0;
    for &i in &lit {
        first.push((stride - offset % stride) % stride);
        offset += cells(i);
    }
    // Per volume: the exact power of its cells near a point light, and the sampled power of
    // the others.
    let (near_power, far_power) = lit
        .par_iter()
        .zip(first)
        .map(|(&i, first)| {
            let v = &scene.volumes[i];
            let grid = scene.grid_of(v);
            let (dims, density) = (grid.dims(), grid.density());
            let axes = v.transform.cell_axes(dims);
            let cell = v.transform.cell_size(dims).min_element();
            let k = f64::from(scene.material_of(v).gamma * v.density_scale) * f64::from(axes.determinant().abs());
            let power = |c: UVec3| {
                let x = v.transform.to_world(cell_centre(dims, c));
                k * f64::from(density[grid.index(c)]) * incident(&scene.lights, x, cell)
            };
            let r = NEAR_CELLS * cell;
            let near = |x: Vec3| points.iter().any(|&p| (x - p).length() < r);
            let inverse = axes.inverse();
            let reach = Vec3::new(inverse.row(0).length(), inverse.row(1).length(), inverse.row(2).length()) * r;
            let b = scene.volume_bounds(i);
            let mut near_sum = 0.0;
            for (l, &p) in points.iter().enumerate() {
                if (p.clamp(b.min, b.max) - p).length() >= r {
                    continue;
                }
                // The cells whose centres may lie within `r` of the light, in grid indices.
                let g = v.transform.to_local(p) * dims.as_vec3() - 0.5;
                let lo = (g - reach).ceil().max(Vec3::ZERO).as_uvec3();
                let hi = (g + reach).floor().min(dims.as_vec3() - 1.0);
                if hi.min_element() < 0.0 {
                    continue;
                }
                let hi = hi.as_uvec3();
                for z in lo.z..=hi.z {
                    for y in lo.y..=hi.y {
                        for x in lo.x..=hi.x {
                            let c = UVec3::new(x, y, z);
                            let w = v.transform.to_world(cell_centre(dims, c));
                            // A cell near two lights counts once, with the first.
                            if (w - p).length() < r && !points[..l].iter().any(|&q| (w - q).length() < r) {
                                near_sum += power(c);
                            }
                        }
                    }
                }
            }
            let far_sum: f64 = (first..density.len())
                .step_by(stride)
                .filter(|&j| density[j] > 0.0)
                .map(|j| cell_coords(dims, j as u32))
                .filter(|&c| !near(v.transform.to_world(cell_centre(dims, c))))
                .map(power)
                .sum();
            (near_sum, far_sum * stride as f64)
        })
        .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    let total = near_power + far_power;
    if total > 0.0 { near_power / total } else { 0.0 }
}

/// The share of the absorbing mass that refinement below level 0 refines for the scene's view
/// (0 without `refine`).
fn refined_share(scene: &Scene, masses: &[f64], refine: Option<&RefineSettings>) -> f64 {
    let Some(settings) = refine else { return 0.0 };
    // The refined curves hold for refined cells at least `min_footprint_px` wide; an instance
    // refined only to sub-pixel cells counts as unrefined, whose curves over-estimate it.
    let floor = settings.min_footprint_px;
    let settings = RefineSettings {
        first_footprint_px: settings.first_footprint_px.max(floor),
        light_footprint_px: settings.light_footprint_px.max(floor),
        ..*settings
    };
    let (levels, _) = refine::choose(scene, &scene.view(), &settings, &mut RefineCache::default(), |_| true);
    let (mut refined, mut total) = (0.0, 0.0);
    for (i, cell_volume) in absorbing(scene) {
        let v = &scene.volumes[i];
        let m = f64::from(v.density_scale) * cell_volume * masses[v.grid];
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
    let f = refined_share(scene, &masses(scene), refine);
    let curve =
        |unrefined: &[(f64, f64)], refined: &[(f64, f64)], x: f64| blend(lookup(unrefined, x), lookup(refined, x), f);
    let mut terms = Vec::new();
    let tau = edge_tau(scene, &jumps(scene));
    terms.push(Term {
        what: "optical depth per cell at density edges",
        value: tau,
        rel_l2: curve(TAU, TAU_REFINED, tau),
    });
    if scene.lights.iter().any(|l| matches!(l, Light::Point { .. })) {
        let share = near_light_share(scene);
        terms.push(Term {
            what: "power near a point light",
            value: share,
            rel_l2: curve(POINT_LIGHT, POINT_LIGHT_REFINED, share),
        });
    }

    let b = scene.bounds();
    let (centre, half) = (0.5 * (b.min + b.max), 0.5 * (b.max - b.min));
    let q = f64::from((scene.camera.position - centre).length() / half.length().max(f32::MIN_POSITIVE));
    terms.push(Term { what: "camera in the medium", value: q, rel_l2: lookup(CAMERA, q) });

    // Sub-pixel cells that absorb: emission alone adds, and the box filter keeps its mass.
    let finest = absorbing(scene)
        .map(|(i, _)| {
            let v = &scene.volumes[i];
            v.transform.cell_size(scene.grid_of(v).dims()).min_element()
        })
        .fold(f32::INFINITY, f32::min);
    let footprint = if finest.is_finite() { f64::from(footprint_px(scene, finest)) } else { 0.0 };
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
        assert_eq!(lookup(POINT_LIGHT, 1.0), 0.4611);
        assert_eq!(lookup(FOOTPRINT, 5.0), 0.0);
    }

    #[test]
    fn a_scene_predicts_its_maps_value() {
        // The homogeneous medium at τ 1.185 per cell is a point of its own map.
        let s = Param::Tau.apply(&test_scenes::hg_medium(64, 64), 1.185).unwrap();
        let p = predict(&s, None);
        assert_eq!(p.terms[0].what, "optical depth per cell at density edges");
        assert!((p.terms[0].value - 1.185).abs() < 1e-3 && (p.terms[0].rel_l2 - 0.4351).abs() < 1e-3, "{p:?}");
        // A point light inside the bounds dominates.
        let s = Param::PointLight.apply(&test_scenes::gaussian_blob(64, 64), -4.0).unwrap();
        assert_eq!(predict(&s, None).terms[0].what, "power near a point light");
    }

    #[test]
    fn the_quantities_read_what_breaks_the_splat() {
        // At one peak optical depth per cell, a hard-edged cube reads all of it and a smooth
        // blob a fraction.
        let cube = Param::Tau.apply(&test_scenes::hg_medium(64, 64), 0.5).unwrap();
        let blob = Param::Tau.apply(&test_scenes::gaussian_blob(64, 64), 0.5).unwrap();
        let (hard, soft) = (edge_tau(&cube, &jumps(&cube)), edge_tau(&blob, &jumps(&blob)));
        assert!((hard - 0.5).abs() < 1e-4 && soft < 0.2 * hard, "cube {hard}, blob {soft}");
        // `point_light`'s light is inside the bounds but cells away from any density; the
        // same blob's light 2 cells inside its box lights its outskirts.
        assert_eq!(near_light_share(&test_scenes::point_light(64, 64)), 0.0);
        let inside = Param::PointLight.apply(&test_scenes::gaussian_blob(64, 64), -2.0).unwrap();
        let share = near_light_share(&inside);
        assert!((0.1..0.3).contains(&share), "{share}");
        // One cell outside the box: the share its map point reads.
        let far = Param::PointLight.apply(&test_scenes::gaussian_blob(64, 64), 1.0).unwrap();
        assert!((near_light_share(&far) - 0.028).abs() < 1e-3, "{}", near_light_share(&far));
    }

    #[test]
    fn refinement_selects_the_refined_maps() {
        // On the map's own film every cell of the medium is refined; at a quarter of it the
        // refined cells would be sub-pixel, so none is.
        let refine = RefineSettings::default();
        for (film, share) in [(128, 1.0), (32, 0.0)] {
            let s = Param::Tau.apply(&test_scenes::hg_medium(film, film), 1.185).unwrap();
            assert_eq!(refined_share(&s, &masses(&s), Some(&refine)), share, "{film}²");
            let tau = predict(&s, Some(&refine)).terms[0].rel_l2;
            let expected = blend(lookup(TAU, 1.185), lookup(TAU_REFINED, 1.185), share);
            assert!((tau - expected).abs() < 1e-3, "{film}²: {tau} vs {expected}");
        }
        let s = Param::Tau.apply(&test_scenes::hg_medium(128, 128), 1.185).unwrap();
        assert_eq!(refined_share(&s, &masses(&s), None), 0.0);
    }
}
