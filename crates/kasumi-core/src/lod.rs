//! Level of detail: mip chains of the template grids, the level each instance is drawn at,
//! and view-frustum culling.
//!
//! ## Mip chains that keep the optical depth
//!
//! Level `L + 1` of a grid of `n` cells per axis has `⌈n/2⌉` cells per axis and covers the same
//! unit cube, cell-centred and zero-padded like every grid ([`crate::scene::Grid`]); each coarse
//! cell gathers the (up to) 2×2×2 fine cells `2c .. 2c + 1`. Two filters are offered
//! ([`MipFilter`]):
//!
//! - **Density averaging** (the default). The coarse value is the sum of its children times
//!   `V_fine / V_coarse` (`1/8` for even sizes). The tent³ kernel of a cell integrates to its
//!   volume, so the *mass* `Σ ρ·V` — the integral of the trilinear field, i.e. of σ — is
//!   kept exactly for any size, odd ones included (the coarse cells are then a little larger
//!   than two fine cells, and the factor accounts for it). Line integrals of σ, which are
//!   what the light pass deposits and the splats lay down, are kept to first order: the mean
//!   over a coarse cell's footprint of the optical depth of the rays through it is the same;
//!   what is lost is its variation inside the footprint.
//! - **Transmittance averaging** (the alternative). Per axis, the four columns of two children
//!   give `T = exp(−k·Σρ)` (`k` the optical depth per unit density across one fine cell); the
//!   coarse cell keeps `−ln(mean T) / 2k`, averaged over the three axes. It keeps the mean
//!   *transmittance* of a coarse footprint instead of its mean optical depth (by Jensen it is
//!   always below the density average), but it depends on `k`, i.e. on the instance's
//!   density scale and size, so one chain per template no longer serves every instance, and it
//!   loses mass.
//!
//! `tests/lod.rs` measures both (the optical depth and transmittance of bundles of rays
//! through the trilinear fields, and images of the splat pipeline): see docs/PERFORMANCE.md
//! §"Level of detail". Temperature and emission are density-weighted averages (they are
//! emitted per unit density); stored normals are density-weighted sums, renormalised.
//!
//! ## Choosing a level
//!
//! - **View** ([`view_level`]): the coarsest level whose cell is still no larger than
//!   `bias` pixels at the instance's nearest depth, `floor(log2(bias · pixel / cell))`,
//!   clamped: no cell much smaller than a pixel is drawn, and none larger than `bias` pixels.
//! - **Light** ([`light_level`]): the same from the light-space footprint (shadow-buffer
//!   texel over cell, with `light_bias`, 1 texel by default), and never so coarse that the
//!   optical depth across one cell exceeds `max_tau` (docs/model.md §3.6: the half-step self-shadow
//!   is first-order only; keep τ ≲ 0.5).
//!
//! With [`LightLevels::Separate`] (the default) the light pass draws each instance at its
//! light level for the finest cell's texel ([`Lod::apply_light`], from
//! [`crate::light_pass::texels_at_volumes`]), which does not depend on the camera. With
//! [`LightLevels::FollowView`] the automatic shadow texel is no finer than the finest cell the
//! view draws ([`Lod::light_octaves`]) and each instance is lit at the coarser of that texel's
//! light level and its view level, so a render lights no finer than it draws. Either way the
//! view pass draws it at `min(view level, τ level)` ([`Lod::apply`]), reading `Ti` by
//! position across the two levels ([`crate::view_pass::ViewPass::run_with_light`]): with
//! `Separate` a camera move never reruns the light pass. [`LightLevels::SameAsView`] keeps one
//! level per instance in both passes (the light
//! pass's records are then exactly the cells the view pass draws). Instances whose support
//! lies wholly outside the view frustum ([`outside_view`]) are dropped from the view pass by
//! the view pass itself; they still cast shadows. docs/lod.md has the measurements.
//!
//! Sources: Williams 1983, "Pyramidal parametrics" (mip maps); Ota et al. 2002 §6 (3D textures
//! make level of detail easy).

use std::sync::Arc;

use glam::{UVec3, Vec3};

use crate::error::ModelError;
use crate::scene::volume::Aabb;
use crate::scene::{Grid, Scene, View};

/// How a coarser level is computed from a finer one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MipFilter {
    /// Average density (keeps the mass and, to first order, the optical depth of every ray).
    Density,
    /// Average transmittance of the columns through each coarse cell; `tau_per_cell` is the
    /// optical depth per unit density across one cell of the finer grid.
    Transmittance {
        /// Optical depth per unit density across one fine cell (`γ · scale · h`).
        tau_per_cell: f32,
    },
}

/// One coarser level of `grid` (`⌈n/2⌉` cells per axis), filtered with `filter`.
pub fn downsample(grid: &Grid, filter: MipFilter) -> Result<Grid, ModelError> {
    let fine = grid.dims();
    let coarse = (fine + 1) / 2;
    // Mass kept exactly: Σ ρc·Vc = Σ ρf·Vf.
    let volume_ratio = coarse.as_vec3().element_product() / fine.as_vec3().element_product();
    let n = coarse.x as usize * coarse.y as usize * coarse.z as usize;
    let (mut density, mut temperature, mut emission, mut normal) =
        (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    let children = |c: UVec3| {
        (0..8u32)
            .map(move |k| 2 * c + UVec3::new(k & 1, (k >> 1) & 1, (k >> 2) & 1))
            .filter(move |f| f.cmplt(fine).all())
            .map(|f| grid.index(f))
    };
    for z in 0..coarse.z {
        for y in 0..coarse.y {
            for x in 0..coarse.x {
                let c = UVec3::new(x, y, z);
                let sum: f32 = children(c).map(|i| grid.density()[i]).sum();
                density.push(match filter {
                    MipFilter::Density => sum * volume_ratio,
                    MipFilter::Transmittance { tau_per_cell } => transmittance_average(grid, c, tau_per_cell),
                });
                // Density-weighted averages; where the cell is empty, the plain average.
                let weight = |i: usize| if sum > 0.0 { grid.density()[i] / sum } else { 1.0 / 8.0 };
                if let Some(t) = grid.temperature() {
                    temperature.push(children(c).map(|i| weight(i) * t[i]).sum());
                }
                if let Some(e) = grid.emission() {
                    emission.push(children(c).map(|i| weight(i) * e[i]).sum());
                }
                if let Some(nm) = grid.normals() {
                    normal.push(children(c).map(|i| weight(i) * nm[i]).sum::<Vec3>().normalize_or_zero());
                }
            }
        }
    }
    let mut out = Grid::try_new(coarse, density)?;
    if grid.temperature().is_some() {
        out = out.with_temperature(temperature)?;
    }
    if grid.emission().is_some() {
        out = out.with_emission(emission)?;
    }
    if grid.normals().is_some() {
        out = out.with_normals(normal)?;
    }
    Ok(out)
}

/// The transmittance-averaged density of coarse cell `c` (see [`MipFilter::Transmittance`]).
fn transmittance_average(grid: &Grid, c: UVec3, tau_per_cell: f32) -> f32 {
    let fine = grid.dims();
    let at = |f: UVec3| if f.cmplt(fine).all() { grid.density()[grid.index(f)] } else { 0.0 };
    let mut tau = 0.0;
    for axis in 0..3 {
        let mut mean_t = 0.0;
        for col in 0..4u32 {
            let mut offset = [0u32; 3];
            offset[(axis + 1) % 3] = col & 1;
            offset[(axis + 2) % 3] = col >> 1;
            let base = 2 * c + UVec3::from_array(offset);
            let mut step = [0u32; 3];
            step[axis] = 1;
            let column = at(base) + at(base + UVec3::from_array(step));
            mean_t += 0.25 * (-tau_per_cell * column).exp();
        }
        tau += -mean_t.ln() / 3.0;
    }
    if tau_per_cell > 0.0 { tau / (2.0 * tau_per_cell) } else { 0.0 }
}

/// The levels of one template grid, finest first (level 0 is the grid itself).
#[derive(Clone, Debug, PartialEq)]
pub struct MipChain {
    levels: Vec<Arc<Grid>>,
}

impl MipChain {
    /// Level 0 and up to `max_level` density-averaged levels, stopping at one cell per axis.
    pub fn build(grid: Arc<Grid>, max_level: u32) -> Result<Self, ModelError> {
        let mut levels = vec![grid.clone()];
        let mut current = grid;
        while levels.len() <= max_level as usize && current.dims().max_element() > 1 {
            current = Arc::new(downsample(&current, MipFilter::Density)?);
            levels.push(current.clone());
        }
        Ok(Self { levels })
    }

    /// The levels, finest first.
    #[must_use]
    pub fn levels(&self) -> &[Arc<Grid>] {
        &self.levels
    }

    /// Total cells over all levels.
    #[must_use]
    pub fn voxel_count(&self) -> usize {
        self.levels.iter().map(|g| g.len()).sum()
    }
}

/// Which level the light pass draws each instance at.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum LightLevels {
    /// From the light-space footprint ([`light_level`]) at the finest cell, independent of
    /// the camera; the view pass reads `Ti` by position from that level (the default: a
    /// camera move never reruns the light pass).
    #[default]
    Separate,
    /// The coarser of the level the light-space footprint allows ([`light_level`]) for a
    /// shadow texel as coarse as the finest cell the view draws ([`Lod::light_octaves`]), and
    /// the instance's view level: the light pass models no more than the view shows (a camera
    /// move that changes a view level re-runs the light pass).
    FollowView,
    /// The view level in both passes (the single-level pipeline: a camera move that changes a
    /// level invalidates the light pass).
    SameAsView,
}

/// Level-of-detail settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LodSettings {
    /// Largest drawn cell edge in pixels. The default 0.5 adds 0.3% relL2 on 1,500 sub-pixel
    /// spheres for a 2.1× speed-up, 1 adds 4.7% for 10.6× (`tests/lod.rs`).
    pub bias: f32,
    /// Coarsest level used.
    pub max_level: u32,
    /// Largest optical depth across one cell allowed by coarsening (docs/model.md §3.6: ≲ 0.5).
    pub max_tau: f32,
    /// Largest cell edge of the light pass in shadow-buffer texels (with
    /// [`LightLevels::Separate`]). 1 by default: the buffer resolves nothing finer, and cells
    /// much smaller than a texel are only point-sampled by the texel rays.
    #[serde(default = "default_light_bias")]
    pub light_bias: f32,
    /// How the light pass's level is chosen.
    #[serde(default)]
    pub light_levels: LightLevels,
}

fn default_light_bias() -> f32 {
    1.0
}

impl Default for LodSettings {
    fn default() -> Self {
        Self {
            bias: 0.5,
            max_level: 4,
            max_tau: 0.5,
            light_bias: default_light_bias(),
            light_levels: LightLevels::Separate,
        }
    }
}

/// The coarsest level `L ≤ max_level` whose cell, `cell · 2^L`, is at most `bias · pixel`:
/// `floor(log2(bias · pixel / cell))`, clamped to `[0, max_level]`.
#[must_use]
pub fn view_level(pixel: f32, cell: f32, bias: f32, max_level: u32) -> u32 {
    let ratio = bias * pixel / cell;
    if !(ratio.is_finite() && ratio >= 2.0) {
        return 0;
    }
    (ratio.log2().floor() as u32).min(max_level)
}

/// The coarsest level allowed by the optical depth: the last `L` with `tau_per_cell[L] ≤
/// max_tau` in a run from level 0 (level 0 always counts, whatever its optical depth).
#[must_use]
pub fn tau_level(tau_per_cell: &[f32], max_tau: f32) -> u32 {
    let ok = tau_per_cell.iter().skip(1).take_while(|t| **t <= max_tau).count();
    ok as u32
}

/// The light pass's level from the light-space footprint: [`view_level`] with the shadow
/// texel for the pixel and `light_bias` for the bias, never coarser than [`tau_level`].
#[must_use]
pub fn light_level(texel: f32, cell: f32, tau_per_cell: &[f32], settings: &LodSettings) -> u32 {
    view_level(texel, cell, settings.light_bias, settings.max_level).min(tau_level(tau_per_cell, settings.max_tau))
}

/// True when the box `bounds` lies wholly outside the view frustum grown by `margin_px`
/// pixels on every side (or wholly behind a perspective camera): conservative, so a culled
/// instance adds nothing to the image.
#[must_use]
pub fn outside_view(view: &View, bounds: &Aabb, margin_px: f32) -> bool {
    let ay = view.half_extent * (1.0 + 2.0 * margin_px / view.height as f32);
    let ax = view.half_extent * view.aspect() * (1.0 + 2.0 * margin_px / view.width as f32);
    let corners = bounds.corners().into_iter().map(|c| {
        let d = c - view.position;
        (d.dot(view.right), d.dot(view.up), d.dot(view.forward))
    });
    // Distance from the axis allowed at depth z: constant for an orthographic camera.
    let w = |z: f32| if view.orthographic { 1.0 } else { z };
    let planes: [&dyn Fn((f32, f32, f32)) -> bool; 5] = [
        &|(x, _, z)| x > ax * w(z),
        &|(x, _, z)| x < -ax * w(z),
        &|(_, y, z)| y > ay * w(z),
        &|(_, y, z)| y < -ay * w(z),
        &|(_, _, z)| !view.orthographic && z < 0.0,
    ];
    planes.iter().any(|outside| corners.clone().all(outside))
}

/// Optical depth across one cell of each level of `chain` for an instance of density scale
/// `scale`, extinction `gamma` and world cell edge `cell` at level 0 (the densest cell, the
/// longest edge).
#[must_use]
pub fn tau_per_cell(chain: &MipChain, gamma: f32, scale: f32, cell: f32) -> Vec<f32> {
    chain
        .levels()
        .iter()
        .enumerate()
        .map(|(l, g)| gamma * scale * g.max_density() * cell * (1u32 << l) as f32)
        .collect()
}

/// Mip chains of every grid of a scene, and the per-instance level choice.
#[derive(Clone, Debug, PartialEq)]
pub struct Lod {
    chains: Vec<MipChain>,
}

/// What [`Lod::apply`] chose.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LodStats {
    /// Instances per level.
    pub per_level: Vec<usize>,
    /// Cells of all grids and levels held by the chains.
    pub chain_voxels: usize,
}

impl Lod {
    /// Builds the chains of every grid of `scene`, `settings.max_level` levels deep.
    pub fn new(scene: &Scene, settings: &LodSettings) -> Result<Self, ModelError> {
        let chains = scene
            .grids
            .iter()
            .enumerate()
            .map(|(i, g)| {
                MipChain::build(g.clone(), settings.max_level)
                    .map_err(|e| ModelError::new(format!("grids[{i}] (mip level) {}", e.path), e.reason))
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { chains })
    }

    /// The chain of grid `grid`.
    #[must_use]
    pub fn chain(&self, grid: usize) -> &MipChain {
        &self.chains[grid]
    }

    /// Longest world cell edge of volume `i` at level 0, and the optical depth per cell of
    /// each level of its chain.
    fn cell_and_tau(&self, scene: &Scene, i: usize) -> (f32, Vec<f32>) {
        let v = &scene.volumes[i];
        let chain = &self.chains[v.grid];
        let cell = v.transform.cell_size(chain.levels()[0].dims()).max_element();
        (cell, tau_per_cell(chain, scene.material_of(v).gamma, v.density_scale, cell))
    }

    /// The level of volume `i` of `scene` for `view`: the coarsest whose cells (their longest
    /// edge: coarsening is isotropic) are at most `bias` pixels at the nearest depth of its
    /// support and whose optical depth per cell stays within `max_tau`.
    #[must_use]
    pub fn level(&self, scene: &Scene, view: &View, settings: &LodSettings, i: usize) -> u32 {
        let bounds = scene.volume_bounds(i);
        let radius = 0.5 * (bounds.max - bounds.min).length();
        let nearest = (bounds.centre() - view.position).dot(view.forward) - radius;
        // A support reaching the camera plane gets the finest level.
        let pixel = if view.orthographic || nearest > 0.0 { view.pixel_world_size(nearest) } else { 0.0 };
        let (cell, tau) = self.cell_and_tau(scene, i);
        view_level(pixel, cell, settings.bias, settings.max_level).min(tau_level(&tau, settings.max_tau))
    }

    /// The light pass's level of volume `i` of `scene` whose shadow-buffer texel at the volume
    /// is `texel` world units ([`crate::light_pass::texels_at_volumes`]): [`light_level`].
    #[must_use]
    pub fn light_level(&self, scene: &Scene, settings: &LodSettings, texel: f32, i: usize) -> u32 {
        let (cell, tau) = self.cell_and_tau(scene, i);
        light_level(texel, cell, &tau, settings)
    }

    /// Octaves by which the light pass's automatic shadow texel may coarsen for a view that
    /// draws volume `i` at `view_levels[i]`: `floor(log2(finest drawn cell / finest cell))`
    /// over the absorbing volumes, at most `max_level`. The shadow buffer then resolves what
    /// the view draws and no finer (a view that draws every cell at level 2 needs no texel
    /// finer than a level-2 cell); one instance drawn at level 0, near the camera or too thick
    /// to coarsen, keeps the finest texel.
    #[must_use]
    pub fn light_octaves(&self, scene: &Scene, view_levels: &[u32], max_level: u32) -> u32 {
        let (mut finest, mut drawn) = (f32::INFINITY, f32::INFINITY);
        for (i, v) in scene.volumes.iter().enumerate() {
            let chain = &self.chains[v.grid];
            if !(scene.material_of(v).absorbs() && v.density_scale > 0.0 && chain.levels()[0].max_density() > 0.0) {
                continue;
            }
            let cell = v.transform.cell_size(chain.levels()[0].dims()).min_element();
            let level = self.clamp_level(scene, i, view_levels.get(i).copied().unwrap_or(0));
            finest = finest.min(cell);
            drawn = drawn.min(cell * (1u32 << level) as f32);
        }
        let ratio = drawn / finest;
        if !(ratio.is_finite() && ratio >= 2.0) {
            return 0;
        }
        (ratio.log2().floor() as u32).min(max_level)
    }

    /// `scene` with every volume's grid replaced by its chosen level (grids are the used
    /// (template, level) pairs, shared by the instances that use them), and what was chosen.
    #[must_use]
    pub fn apply(&self, scene: &Scene, view: &View, settings: &LodSettings) -> (Scene, LodStats) {
        self.apply_levels(scene, settings, |i| self.level(scene, view, settings, i))
    }

    /// [`Lod::apply`] for the light pass: every volume at [`Lod::light_level`] for the texels
    /// `texels[i]` of [`crate::light_pass::texels_at_volumes`], never finer than
    /// `view_levels[i]` when given ([`LightLevels::FollowView`]).
    #[must_use]
    pub fn apply_light(
        &self,
        scene: &Scene,
        settings: &LodSettings,
        texels: &[f32],
        view_levels: Option<&[u32]>,
    ) -> (Scene, LodStats) {
        self.apply_levels(scene, settings, |i| {
            self.light_level(scene, settings, texels[i], i).max(view_levels.map_or(0, |v| v[i]))
        })
    }

    fn apply_levels(&self, scene: &Scene, settings: &LodSettings, level: impl Fn(usize) -> u32) -> (Scene, LodStats) {
        let mut out = scene.clone();
        let levels: Vec<u32> = (0..scene.volumes.len()).map(|i| self.clamp_level(scene, i, level(i))).collect();
        let mut stats = LodStats { per_level: vec![0; settings.max_level as usize + 1], chain_voxels: 0 };
        stats.chain_voxels = self.chains.iter().map(MipChain::voxel_count).sum();
        self.write_levels(scene, &mut out, &levels, &mut stats.per_level);
        (out, stats)
    }

    /// `level` clamped to the levels the chain of volume `i`'s grid holds.
    #[must_use]
    pub(crate) fn clamp_level(&self, scene: &Scene, i: usize, level: u32) -> u32 {
        level.min(self.chains[scene.volumes[i].grid].levels().len() as u32 - 1)
    }

    /// Rewrites `out`, a copy of `scene` (the scene the chains were built from), in place so
    /// that volume `i` draws level `levels[i]` (clamped, [`Self::clamp_level`]) of its grid's
    /// chain: `out.grids` become the used (template, level) pairs in the order of first use,
    /// shared by the instances at the same pair. `per_level` (one count per level, zeroed
    /// here) receives the instances at each level.
    pub(crate) fn write_levels(&self, scene: &Scene, out: &mut Scene, levels: &[u32], per_level: &mut [usize]) {
        per_level.fill(0);
        let mut slot: Vec<Vec<Option<usize>>> = self.chains.iter().map(|c| vec![None; c.levels().len()]).collect();
        out.grids.clear();
        for (i, &level) in levels.iter().enumerate() {
            let g = scene.volumes[i].grid;
            let level = level as usize;
            if let Some(n) = per_level.get_mut(level) {
                *n += 1;
            }
            out.volumes[i].grid = *slot[g][level].get_or_insert_with(|| {
                out.grids.push(self.chains[g].levels()[level].clone());
                out.grids.len() - 1
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural;

    fn mass(g: &Grid) -> f64 {
        let cell = 1.0 / g.dims().as_dvec3().element_product();
        g.density().iter().map(|&d| f64::from(d) * cell).sum()
    }

    #[test]
    fn density_mips_keep_the_mass_for_even_and_odd_sizes() {
        for dims in [UVec3::splat(16), UVec3::new(7, 5, 3), UVec3::new(1, 2, 9)] {
            let g = procedural::asymmetric_field(dims, 1.0).unwrap();
            let chain = MipChain::build(Arc::new(g), 5).unwrap();
            let m0 = mass(&chain.levels()[0]);
            for (l, level) in chain.levels().iter().enumerate().skip(1) {
                let prev = chain.levels()[l - 1].dims();
                assert_eq!(level.dims(), (prev + 1) / 2, "level {l} of {dims}");
                let m = mass(level);
                assert!((m - m0).abs() < 1e-5 * m0, "{dims} level {l}: mass {m} vs {m0}");
            }
            assert_eq!(chain.levels().last().unwrap().dims().max_element() == 1, chain.levels().len() <= 6);
        }
    }

    #[test]
    fn transmittance_mips_lose_mass_and_approach_density_when_thin() {
        let g = procedural::asymmetric_field(UVec3::splat(8), 1.0).unwrap();
        let d = downsample(&g, MipFilter::Density).unwrap();
        let thick = downsample(&g, MipFilter::Transmittance { tau_per_cell: 2.0 }).unwrap();
        let thin = downsample(&g, MipFilter::Transmittance { tau_per_cell: 1e-4 }).unwrap();
        assert!(mass(&thick) < 0.99 * mass(&d), "{} vs {}", mass(&thick), mass(&d));
        assert!((mass(&thin) - mass(&d)).abs() < 1e-3 * mass(&d));
    }

    #[test]
    fn channels_are_density_weighted() {
        let g = Grid::try_new(UVec3::new(2, 1, 1), vec![3.0, 1.0])
            .unwrap()
            .with_temperature(vec![1000.0, 2000.0])
            .unwrap()
            .with_normals(vec![Vec3::X, Vec3::Y])
            .unwrap();
        let c = downsample(&g, MipFilter::Density).unwrap();
        assert_eq!(c.dims(), UVec3::ONE);
        assert!((c.density()[0] - 2.0).abs() < 1e-6, "{}", c.density()[0]);
        assert!((c.temperature().unwrap()[0] - 1250.0).abs() < 1e-3);
        assert!((c.normals().unwrap()[0] - Vec3::new(3.0, 1.0, 0.0).normalize()).length() < 1e-6);
    }

    #[test]
    fn view_level_keeps_cells_at_most_bias_pixels() {
        assert_eq!(view_level(1.0, 1.0, 1.0, 4), 0);
        assert_eq!(view_level(1.9, 1.0, 1.0, 4), 0);
        assert_eq!(view_level(2.0, 1.0, 1.0, 4), 1);
        assert_eq!(view_level(7.9, 1.0, 1.0, 4), 2);
        assert_eq!(view_level(1000.0, 1.0, 1.0, 4), 4);
        assert_eq!(view_level(4.0, 1.0, 0.5, 4), 1);
        assert_eq!(view_level(0.0, 1.0, 1.0, 4), 0);
        assert_eq!(view_level(1.0, 0.0, 1.0, 4), 0);
        for (pixel, cell) in [(3.0, 0.7), (0.2, 0.01), (5.0, 6.0)] {
            let l = view_level(pixel, cell, 1.0, 10);
            assert!(cell * (1u32 << l) as f32 <= pixel.max(cell), "{pixel} {cell} → {l}");
            assert!(cell * (2u32 << l) as f32 > pixel, "{pixel} {cell} → {l} is not the coarsest");
        }
    }

    #[test]
    fn optical_depth_per_cell_caps_the_level() {
        assert_eq!(tau_level(&[0.1, 0.2, 0.4, 0.8], 0.5), 2);
        assert_eq!(tau_level(&[0.9, 1.8], 0.5), 0);
        assert_eq!(tau_level(&[0.1, 0.2], 0.5), 1);
        let s = LodSettings::default();
        assert_eq!(light_level(100.0, 1.0, &[0.1, 0.2, 0.4, 0.8, 1.6], &s), 2);
        assert_eq!(light_level(1.0, 1.0, &[0.1, 0.2, 0.4], &s), 0);
    }

    #[test]
    fn frustum_culling_is_conservative() {
        let view = crate::test_scenes::many_boxes(1, 64, 48).view();
        let unit = |c: Vec3| Aabb { min: c - 0.05, max: c + 0.05 };
        let ahead = view.position + 3.0 * view.forward;
        assert!(!outside_view(&view, &unit(ahead), 2.0));
        assert!(outside_view(&view, &unit(view.position - 3.0 * view.forward), 2.0));
        assert!(outside_view(&view, &unit(ahead + 100.0 * view.right), 2.0));
        assert!(outside_view(&view, &unit(ahead - 100.0 * view.up), 2.0));
        // A box straddling the edge of the frame is kept.
        let edge = view.ray(glam::Vec2::new(64.0, 24.0));
        assert!(!outside_view(&view, &unit(edge.origin + 3.0 * edge.dir + 0.04 * view.right), 2.0));
    }
}
