//! Refinement below level 0: instances whose cells are too coarse for the splat drawn and lit
//! as a grid of half the cell, resampled so that the model's field is *exactly* the same.
//!
//! ## Why
//!
//! A splat carries one colour over its whole kernel, `J` at the cell centre. Where `J` changes
//! steeply across a cell the splat cannot follow, and two regimes do that (docs/method.md §5):
//!
//! - **hard edges**: at the face of a dense box the density falls to zero over one cell, so a
//!   light grazing the face crosses the whole medium on one side of the edge cell and nothing on
//!   the other. `Ti` jumps across the kernel by the optical depth *through the volume* along
//!   the light, whatever the cell's own optical depth (`homogeneous_cube`, `hg_medium`: 4.7–4.8%
//!   relL2 at τ 0.06 per cell);
//! - **thick cells**: optical depth `γ·ρ·cell` above about 0.5, where the splat's first-order
//!   self-shadow and its constant source over a strongly attenuated cell break down
//!   (`point_light`'s slab: 11%).
//!
//! Both errors shrink with the cell. Part of each is detail the image shows only where cells are
//! wider than a pixel, and part is in the cell's power (its self-shadow, the shadow's change
//! across it, the mean of a point light's `1/r²` over it), which a pixel's box filter does not
//! average away. So [`choose`] refines such an instance a first level while its half cells stay
//! [`RefineSettings::first_footprint_px`] (½) pixels wide at its nearest depth, or
//! [`RefineSettings::light_footprint_px`] (¼) next to a point light, and further levels while
//! they stay [`RefineSettings::min_footprint_px`] (1) wide: box-filtered splats stacked finer
//! than that occlude less than the medium (a cube two optical depths a cell, 128² pixels: 15.7%
//! relL2 with one level, 17.4% with a second of half-pixel cells).
//!
//! ## The refinement is exact
//!
//! The field of a grid of `n` cells per axis is the trilinear interpolation of its cell values,
//! zero-padded ([`crate::scene::Grid`]). Sampled at its own nodes *and* the midpoints between
//! them — `2n + 1` points per axis, from the box's lower face to its upper face, the faces
//! being midpoints between the first cell and the zero padding — it is trilinear on the finer
//! lattice too, so the grid of those `2n + 1` samples, placed so that its cell centres are those
//! points (its box half a fine cell larger on every side), has the same field, zero padding
//! included. Each sample is the mean of 1, 2, 4 or 8 coarse values; it is computed axis by
//! axis. Emission is resampled as `ρ·Ie` and divided by the refined `ρ`, which keeps
//! `trilinear(ρ·Ie) / trilinear(ρ)` ([`crate::shading::emission_at`]) exact; stored normals are
//! resampled density-weighted and renormalised. Temperature grids are never refined: the
//! temperature map is nonlinear and the cells' emission is evaluated per cell.
//!
//! Both passes then see the refined instance: the light pass lays down and reads `Ti` on half
//! cells and the view pass draws eight times the splats, so refinement costs about 8× per level
//! on the instances it touches, and occlusion culling keeps what is drawn to the visible
//! surface. A scene-wide budget ([`RefineSettings::max_voxels`]) caps what it may add.

use std::collections::HashMap;
use std::sync::Arc;

use glam::{UVec3, Vec3};

use crate::error::ModelError;
use crate::scene::{Grid, Scene, View};

/// When and how far instances are refined.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineSettings {
    /// Most refinement levels of one instance (each halves the cell).
    pub max_levels: u32,
    /// Most levels of an instance whose cells are still thicker than `min_cell_tau`: past
    /// `max_levels` only the optical depth refines, since it is what halves with the cell (a
    /// hard edge stays a step, and a point light's distance in cells doubles). Below
    /// `max_levels` it changes nothing.
    pub max_thick_levels: u32,
    /// Cells of an instance's second and later levels (their longest edge) must stay at least
    /// this many pixels wide at its nearest depth: box-filtered splats stacked finer than a
    /// pixel occlude less than the medium they stand for.
    pub min_footprint_px: f32,
    /// The same floor for an instance's first level, lower: the error of a thick or edge cell
    /// is in its power (its self-shadow and its shadow's change across it), which a pixel's box
    /// filter does not average away.
    pub first_footprint_px: f32,
    /// Refine where the density on the grid's faces (the field steps from it to zero within one
    /// cell), times `γ` and the instance's longest extent, reaches this optical depth: the
    /// jump of `ln Ti` across an edge cell under a light grazing the face.
    pub min_edge_tau: f32,
    /// Refine where the optical depth across the densest cell, `γ·ρ·cell`, exceeds this.
    pub min_cell_tau: f32,
    /// Refine where a point light lies within this many cells of the instance's support:
    /// `Li = I/r²` changes by about `4·cell/r` across a kernel.
    pub light_cells: f32,
    /// The floor of the first level where a point light within `light_cells` asks for it: the
    /// mean of `1/r²` over a cell exceeds its centre's value by a share that grows as the
    /// light nears, in the cell's power whatever its footprint.
    pub light_footprint_px: f32,
    /// Largest number of voxels (over all instances) the refined scene may hold.
    pub max_voxels: u64,
}

impl Default for RefineSettings {
    fn default() -> Self {
        Self {
            max_levels: 1,
            max_thick_levels: 2,
            min_footprint_px: 1.0,
            first_footprint_px: 0.5,
            min_edge_tau: 2.0,
            min_cell_tau: 0.5,
            light_cells: 8.0,
            light_footprint_px: 0.25,
            max_voxels: 16 << 20,
        }
    }
}

impl RefineSettings {
    /// Checks the settings; errors name the field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let positive = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ModelError::new(format!("refine.{name}"), format!("{v} must be a finite number > 0")))
            }
        };
        positive("min_footprint_px", self.min_footprint_px)?;
        positive("first_footprint_px", self.first_footprint_px)?;
        positive("min_edge_tau", self.min_edge_tau)?;
        positive("min_cell_tau", self.min_cell_tau)?;
        positive("light_cells", self.light_cells)?;
        positive("light_footprint_px", self.light_footprint_px)?;
        for (name, levels) in [("max_levels", self.max_levels), ("max_thick_levels", self.max_thick_levels)] {
            if levels > 4 {
                return Err(ModelError::new(format!("refine.{name}"), format!("{levels} must be at most 4")));
            }
        }
        Ok(())
    }
}

/// What [`refine`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RefineStats {
    /// Instances refined by 1, 2, … levels (`per_level[k]` for `k + 1` levels).
    pub per_level: Vec<usize>,
    /// Voxels the refined instances hold, before and after.
    pub voxels_before: u64,
    /// See `voxels_before`.
    pub voxels_after: u64,
    /// Instances that qualified but were left as they were because the budget was spent.
    pub over_budget: usize,
}

impl RefineStats {
    /// Instances refined.
    #[must_use]
    pub fn refined(&self) -> usize {
        self.per_level.iter().sum()
    }
}

/// One refinement level of `grid`: `2n + 1` cells per axis with the same trilinear field once
/// placed by [`refined_box`]; `None` for grids with a temperature channel.
pub fn refine_grid(grid: &Grid) -> Result<Option<Grid>, ModelError> {
    if grid.temperature().is_some() {
        return Ok(None);
    }
    let dims = grid.dims();
    let fine = dims * 2 + 1;
    let rho = grid.density();
    let density = upsample(dims, rho);
    let mut out = Grid::try_new(fine, density)?;
    let divide = |weighted: Vec<Vec3>, rho: &[f32]| -> Vec<Vec3> {
        weighted.iter().zip(rho).map(|(w, r)| if *r > 0.0 { *w / *r } else { Vec3::ZERO }).collect()
    };
    if let Some(e) = grid.emission() {
        let weighted: Vec<Vec3> = e.iter().zip(rho).map(|(e, r)| *e * *r).collect();
        let emission = divide(upsample(dims, &weighted), out.density());
        out = out.with_emission(emission)?;
    }
    if let Some(n) = grid.normals() {
        let weighted: Vec<Vec3> = n.iter().zip(rho).map(|(n, r)| *n * *r).collect();
        let normals = upsample(dims, &weighted).into_iter().map(Vec3::normalize_or_zero).collect();
        out = out.with_normals(normals)?;
    }
    Ok(Some(out))
}

/// Values at the `2n + 1` nodes and midpoints per axis of the zero-padded trilinear field of
/// `values` (`n = dims`), axis by axis: node `2i + 1` is cell `i`, node `2i` the mean of cells
/// `i − 1` and `i`.
fn upsample<T>(dims: UVec3, values: &[T]) -> Vec<T>
where
    T: Copy + Default + core::ops::Add<Output = T> + core::ops::Mul<f32, Output = T>,
{
    let mut cur = values.to_vec();
    let mut d = dims;
    for axis in 0..3 {
        let n = d[axis] as usize;
        // Values along `axis` are `stride` apart; `outer` runs over the axes above it.
        let stride = (0..axis).map(|k| d[k] as usize).product::<usize>();
        let outer = (axis + 1..3).map(|k| d[k] as usize).product::<usize>();
        let mut out = vec![T::default(); stride * (2 * n + 1) * outer];
        for o in 0..outer {
            for s in 0..stride {
                let at = |i: usize| cur[(o * n + i) * stride + s];
                for k in 0..=2 * n {
                    let v = if k % 2 == 1 {
                        at(k / 2)
                    } else {
                        // Between cell k/2 − 1 and cell k/2, the padding beyond either end.
                        let left = if k > 0 { at(k / 2 - 1) } else { T::default() };
                        let right = if k / 2 < n { at(k / 2) } else { T::default() };
                        (left + right) * 0.5
                    };
                    out[(o * (2 * n + 1) + k) * stride + s] = v;
                }
            }
        }
        cur = out;
        d[axis] = 2 * d[axis] + 1;
    }
    cur
}

/// The placement of a grid refined from `dims` cells within `transform`'s box: the box grown
/// by a quarter of a coarse cell (half a fine cell) on every side, so that the fine cell centres
/// are the coarse nodes and midpoints.
#[must_use]
pub fn refined_box(transform: &crate::scene::Transform, dims: UVec3) -> crate::scene::Transform {
    let n = dims.as_vec3();
    crate::scene::Transform {
        scale: transform.scale * (2.0 * n + 1.0) / (2.0 * n),
        rotation: transform.rotation,
        translation: transform.to_world(-0.25 / n),
    }
}

/// What [`choose`] reads off a grid once: its largest density, and its largest density on its
/// faces (where the field steps down to the zero padding within one cell).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Edges {
    max_density: f32,
    max_face: f32,
}

impl Edges {
    fn of(grid: &Grid) -> Self {
        let d = grid.dims();
        let rho = grid.density();
        let (nx, ny, nz) = (d.x as usize, d.y as usize, d.z as usize);
        let mut max_face = 0.0f32;
        for z in 0..nz {
            for y in 0..ny {
                let row = &rho[(z * ny + y) * nx..][..nx];
                if z == 0 || y == 0 || z + 1 == nz || y + 1 == ny {
                    max_face = row.iter().copied().fold(max_face, f32::max);
                } else {
                    max_face = max_face.max(row[0]).max(row[nx - 1]);
                }
            }
        }
        Self { max_density: grid.max_density(), max_face }
    }
}

/// Per-grid measurements kept between frames ([`choose`] is called for every view), keyed by
/// the grid's address; the cache holds the grid, so the address is not reused while it is
/// there.
#[derive(Clone, Debug, Default)]
pub struct RefineCache {
    edges: HashMap<usize, (Arc<Grid>, Edges)>,
}

impl RefineCache {
    fn edges(&mut self, grid: &Arc<Grid>) -> Edges {
        self.edges.entry(Arc::as_ptr(grid) as usize).or_insert_with(|| (grid.clone(), Edges::of(grid))).1
    }
}

/// The refinement levels of every volume of `scene` for `view` (0: as it is), and what would be
/// refined beyond the budget. An instance is refined by one more level while
///
/// - it is `eligible` (the stages leave out the grids instance merging made: the merge chose
///   their cell for the view, and refining them would not bring back the detail it averaged
///   away), its material absorbs and its grid has no temperature channel;
/// - its cells refined once more are still at least `first_footprint_px` pixels at its
///   nearest depth for the first level (`light_footprint_px` where a point light asks for it),
///   `min_footprint_px` for later ones;
/// - its grid has an edge of optical depth `min_edge_tau`, a cell thicker than `min_cell_tau`
///   at the current level, or a point light within `light_cells` cells of the current level
///   (a level halves the cell's optical depth, not the edge's: a hard edge stays one, but its
///   fade narrows with the cell), within `max_levels`; and past them, up to `max_thick_levels`,
///   a cell still thicker than `min_cell_tau`;
/// - and the scene stays within `max_voxels`, the nearest instances first.
#[must_use]
pub fn choose(
    scene: &Scene,
    view: &View,
    settings: &RefineSettings,
    cache: &mut RefineCache,
    eligible: impl Fn(usize) -> bool,
) -> (Vec<u32>, usize) {
    let mut levels = vec![0u32; scene.volumes.len()];
    // (wanted levels, nearest depth, volume)
    let mut wanted: Vec<(u32, f32, usize)> = Vec::new();
    for (i, v) in scene.volumes.iter().enumerate().filter(|(i, _)| eligible(*i)) {
        let grid = &scene.grids[v.grid];
        let m = scene.material_of(v);
        if !(m.absorbs() && v.density_scale > 0.0 && m.gamma > 0.0) || grid.temperature().is_some() {
            continue;
        }
        let bounds = scene.volume_bounds(i);
        let radius = 0.5 * (bounds.max - bounds.min).length();
        let nearest = (bounds.centre() - view.position).dot(view.forward) - radius;
        if crate::lod::outside_view(view, &bounds, 2.0) {
            continue;
        }
        // A support reaching the camera plane counts at the distance of its centre: nearer
        // cells would ask for every level.
        let depth = if view.orthographic || nearest > 0.0 { nearest } else { radius };
        let pixel = view.pixel_world_size(depth.max(f32::MIN_POSITIVE));
        let cell = v.transform.cell_size(grid.dims()).max_element();
        let edges = cache.edges(grid);
        let k = m.gamma * v.density_scale;
        let edge = k * edges.max_face * v.transform.scale.max_element();
        // The nearest point light's distance to the support (0 inside it).
        let light = scene
            .lights
            .iter()
            .filter_map(|l| match *l {
                crate::scene::Light::Point { position, .. } => {
                    Some((position.clamp(bounds.min, bounds.max) - position).length())
                }
                crate::scene::Light::Directional { .. } => None,
            })
            .fold(f32::INFINITY, f32::min);
        let mut n = 0;
        while n < settings.max_levels.max(settings.max_thick_levels) {
            let refined = cell / (1u32 << (n + 1)) as f32;
            let current = cell / (1u32 << n) as f32;
            let thick = k * edges.max_density * current > settings.min_cell_tau;
            let near = n < settings.max_levels && light < settings.light_cells * current;
            let wanted = thick || near || (n < settings.max_levels && edge >= settings.min_edge_tau);
            let floor = match n {
                0 if near => settings.light_footprint_px,
                0 => settings.first_footprint_px,
                _ => settings.min_footprint_px,
            };
            if refined < floor * pixel || !wanted {
                break;
            }
            n += 1;
        }
        if n > 0 {
            wanted.push((n, depth, i));
        }
    }
    // Within the budget, nearest first; an instance that does not fit at its level tries fewer.
    wanted.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)));
    let mut total = scene.voxel_count() as u64;
    let mut over = 0;
    for (n, _, i) in wanted {
        let dims = scene.grid_of(&scene.volumes[i]).dims().as_u64vec3();
        let base = dims.element_product();
        let fitted = (1..=n).rev().find(|&l| {
            let d = (dims + 1) * (1 << l) - 1;
            total + d.element_product() - base <= settings.max_voxels
        });
        match fitted {
            Some(l) => {
                let d = (dims + 1) * (1 << l) - 1;
                total += d.element_product() - base;
                levels[i] = l;
            }
            None => over += 1,
        }
    }
    (levels, over)
}

/// `scene` with volume `i` refined by `levels[i]` levels (grids refined once per template and
/// level, shared by the instances that use them), and what was done.
pub fn refine(scene: &Scene, levels: &[u32], over_budget: usize) -> Result<(Scene, RefineStats), ModelError> {
    let mut out = scene.clone();
    let mut stats = RefineStats { over_budget, ..RefineStats::default() };
    // (template, levels) → the refined grid, `None` for grids that do not refine.
    let mut made: Vec<(usize, u32, Option<Arc<Grid>>)> = Vec::new();
    for (i, &n) in levels.iter().enumerate().filter(|(_, n)| **n > 0) {
        let v = &scene.volumes[i];
        let grid = match made.iter().find(|(g, l, _)| *g == v.grid && *l == n) {
            Some((_, _, grid)) => grid.clone(),
            None => {
                let mut grid = Some(scene.grids[v.grid].clone());
                for _ in 0..n {
                    let Some(g) = grid else { break };
                    grid = refine_grid(&g)
                        .map_err(|e| ModelError::new(format!("grids[{}] (refined) {}", v.grid, e.path), e.reason))?
                        .map(Arc::new);
                }
                made.push((v.grid, n, grid.clone()));
                grid
            }
        };
        // Temperature grids are never refined (`refine_grid`).
        let Some(grid) = grid else { continue };
        let mut dims = scene.grids[v.grid].dims();
        let mut transform = v.transform;
        for _ in 0..n {
            transform = refined_box(&transform, dims);
            dims = dims * 2 + 1;
        }
        stats.voxels_before += scene.grids[v.grid].len() as u64;
        stats.voxels_after += grid.len() as u64;
        if stats.per_level.len() < n as usize {
            stats.per_level.resize(n as usize, 0);
        }
        stats.per_level[n as usize - 1] += 1;
        // Placed after the templates for now; `out.grids` is compacted below.
        out.grids.push(grid);
        out.volumes[i].grid = out.grids.len() - 1;
        out.volumes[i].transform = transform;
    }
    // Every refined instance got its own slot above: share one per refined grid, and drop the
    // templates no instance uses any more (the later stages build mip chains and occupancies
    // of every grid).
    let mut slot: Vec<Option<usize>> = vec![None; out.grids.len()];
    let mut grids: Vec<Arc<Grid>> = Vec::new();
    for v in &mut out.volumes {
        let g = &out.grids[v.grid];
        let index = match slot[v.grid] {
            Some(k) => k,
            None => {
                let k = grids.iter().position(|h| Arc::ptr_eq(h, g)).unwrap_or_else(|| {
                    grids.push(g.clone());
                    grids.len() - 1
                });
                slot[v.grid] = Some(k);
                k
            }
        };
        v.grid = index;
    }
    out.grids = grids;
    Ok((out, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural;
    use crate::scene::Transform;
    use glam::Quat;

    /// The refined grid, placed by `refined_box`, has the coarse grid's field at any point.
    #[test]
    fn refinement_keeps_the_field() {
        let grid = procedural::asymmetric_field(UVec3::new(5, 4, 3), 1.0).unwrap();
        let t = Transform::centred(Vec3::new(0.2, -0.1, 0.3), Vec3::new(1.3, 0.9, 0.7), Quat::from_rotation_y(0.4));
        let fine = refine_grid(&grid).unwrap().unwrap();
        assert_eq!(fine.dims(), UVec3::new(11, 9, 7));
        let ft = refined_box(&t, grid.dims());
        let mut rng = crate::test_scenes::SplitMix64(7);
        let mut inside = 0;
        for _ in 0..2000 {
            // Points over the support and beyond it.
            let u = Vec3::new(rng.unit(), rng.unit(), rng.unit()) * 1.6 - 0.3;
            let x = t.to_world(u);
            let coarse = grid.sample_density(u);
            let refined = fine.sample_density(ft.to_local(x));
            assert!((coarse - refined).abs() < 1e-5, "at u = {u}: {coarse} vs {refined}");
            inside += usize::from(coarse > 0.0);
        }
        assert!(inside > 500, "the points must sample the field: {inside}");
    }

    #[test]
    fn emission_keeps_its_density_weighted_field() {
        let grid = procedural::asymmetric_field(UVec3::new(4, 3, 5), 1.0).unwrap();
        let n = grid.len();
        let emission: Vec<Vec3> = (0..n).map(|i| Vec3::new(i as f32, 1.0, (n - i) as f32)).collect();
        let grid = grid.with_emission(emission).unwrap();
        let fine = refine_grid(&grid).unwrap().unwrap();
        let t = Transform::centred(Vec3::ZERO, Vec3::ONE, Quat::IDENTITY);
        let ft = refined_box(&t, grid.dims());
        for k in 0..200 {
            let u = Vec3::new((k % 7) as f32 / 6.0, (k % 5) as f32 / 4.0, (k % 11) as f32 / 10.0) * 0.9 + 0.05;
            let weighted = |g: &Grid, u: Vec3| {
                crate::scene::volume::trilinear(g.dims(), u, |i| g.emission().unwrap()[i] * g.density()[i])
            };
            let (a, b) = (weighted(&grid, u), weighted(&fine, ft.to_local(t.to_world(u))));
            assert!((a - b).length() < 1e-4 * a.length().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn refinement_keeps_the_mass() {
        let grid = procedural::smooth_sphere(UVec3::splat(6), 0.45, 0.2, 1.0).unwrap();
        let t = Transform::centred(Vec3::ZERO, Vec3::new(1.0, 2.0, 0.5), Quat::IDENTITY);
        let fine = refine_grid(&grid).unwrap().unwrap();
        let ft = refined_box(&t, grid.dims());
        let mass = |g: &Grid, t: &Transform| {
            g.density().iter().sum::<f32>() * t.scale.element_product() / g.dims().element_product() as f32
        };
        let (a, b) = (mass(&grid, &t), mass(&fine, &ft));
        assert!((a - b).abs() < 1e-5 * a, "{a} vs {b}");
    }

    /// The dense cube is refined where its cells are wide enough on screen, not where a refined
    /// cell would be under a pixel; within the budget only.
    #[test]
    fn instances_are_refined_where_the_view_resolves_it() {
        let settings = RefineSettings::default();
        let choose_at = |size: u32, settings: &RefineSettings| {
            let s = crate::test_scenes::homogeneous_cube(size, size);
            choose(&s, &s.view(), settings, &mut RefineCache::default(), |_| true)
        };
        // 32 cells over 1/1.25 of the film: 2.6 px at 128², 1.2 px at 48², 0.6 px at 24². The
        // first level's half cells may be half a pixel wide, a point light's a quarter.
        assert_eq!(choose_at(128, &settings), (vec![1], 0));
        assert_eq!(choose_at(48, &settings), (vec![1], 0));
        assert_eq!(choose_at(24, &settings), (vec![0], 0));
        let lit_near = |size: u32| {
            let mut s = crate::test_scenes::homogeneous_cube(size, size);
            let b = s.volume_bounds(0);
            let cell = (b.max.x - b.min.x) / 32.0;
            s.lights.push(crate::scene::Light::Point {
                position: Vec3::new(b.max.x + 2.0 * cell, b.centre().y, b.centre().z),
                intensity: Vec3::ONE,
            });
            choose(&s, &s.view(), &settings, &mut RefineCache::default(), |_| true)
        };
        assert_eq!(lit_near(24), (vec![1], 0));
        assert_eq!(lit_near(12), (vec![0], 0));
        // 12.8 px at 512²: three levels would stay above a pixel, but 263³ cells are over the
        // 16 M budget, so two.
        assert_eq!(choose_at(512, &RefineSettings { max_levels: 3, ..settings }), (vec![2], 0));
        assert_eq!(choose_at(512, &RefineSettings { max_levels: 3, max_voxels: 1 << 25, ..settings }), (vec![3], 0));
        let tight = RefineSettings { max_voxels: 100_000, ..settings };
        assert_eq!(choose_at(128, &tight), (vec![0], 1), "65³ cells are over a budget of 100,000");
        // A hard edge refines once by default however wide the cells; cells 1.6 optical depths
        // across (the thin plates) twice, until they are under `min_cell_tau`.
        assert_eq!(choose_at(512, &settings), (vec![1], 0));
        let plates = crate::test_scenes::thin_voxels(128, 128);
        let view = plates.view();
        let (levels, _) = choose(&plates, &view, &settings, &mut RefineCache::default(), |_| true);
        assert!(levels.iter().all(|&l| l == 2), "{levels:?}");
        let once = RefineSettings { max_thick_levels: 1, ..settings };
        let (levels, _) = choose(&plates, &view, &once, &mut RefineCache::default(), |_| true);
        assert!(levels.iter().all(|&l| l == 1), "{levels:?}");
        // The smooth field of the convergence tests has no edge and thin cells.
        let s =
            crate::test_scenes::field_in_rotated_box(procedural::asymmetric_field(UVec3::splat(32), 1.0).unwrap(), 256);
        assert_eq!(choose(&s, &s.view(), &settings, &mut RefineCache::default(), |_| true).0, vec![0]);
    }

    /// Instances of one template refined alike share one refined grid; a template no instance
    /// draws any more is dropped, one still drawn unrefined is kept.
    #[test]
    fn refined_instances_share_their_grid() {
        let mut s = crate::test_scenes::homogeneous_cube(64, 64);
        s.grids.push(Arc::new(procedural::constant_box(UVec3::splat(4), 1.0).unwrap()));
        let mut second = s.volumes[0].clone();
        second.transform.translation.x += 2.0;
        let mut other = s.volumes[0].clone();
        other.grid = 1;
        s.volumes.extend([second, other.clone(), other]);
        let (out, stats) = refine(&s, &[1, 1, 1, 0], 0).unwrap();
        assert_eq!(stats.per_level, vec![3]);
        assert_eq!(out.grids.len(), 3, "the refined cube, the refined 4³ box and the 4³ box itself");
        assert_eq!(out.volumes[0].grid, out.volumes[1].grid);
        assert_eq!(out.grid_of(&out.volumes[0]).dims(), UVec3::splat(65));
        assert_eq!(out.grid_of(&out.volumes[2]).dims(), UVec3::splat(9));
        assert_eq!(out.grid_of(&out.volumes[3]).dims(), UVec3::splat(4));
        assert_eq!((stats.voxels_before, stats.voxels_after), (2 * 32768 + 64, 2 * 274_625 + 729));
    }

    #[test]
    fn temperature_grids_are_not_refined() {
        let grid = procedural::constant_box(UVec3::splat(3), 1.0).unwrap().with_temperature(vec![1500.0; 27]).unwrap();
        assert!(refine_grid(&grid).unwrap().is_none());
    }
}
