//! The light pass: for every light, the shadow transmittance `Ti` at every non-empty voxel of
//! every lit volume, through 2D shadow buffers (Ota et al. 2002, §2.1–2.3), made to converge
//! to the model's `Ti = exp(−∫ σ't)` (docs/model.md §3.5–3.6).
//!
//! ## Default mode: light-space slabs over all boxes
//!
//! All non-empty voxels of all volumes that absorb or are lit are sorted along the light (by
//! depth along its travel direction, or by distance from a point light) and processed in slabs
//! one cell thick ([`LightPassSettings::slab_cells`]). One global buffer per light face holds
//! the optical depth of everything in front. For each slab:
//!
//! 1. every absorbing voxel computes its deposit `γ·ρ'·F`, where `ρ' = c(ρ)` is its density
//!    after the material's attenuation curve and `F` is the exact line integral of its tent³
//!    kernel along the light through each texel centre of its footprint (`crate::kernel`) —
//!    the same kernel the splats use, so the buffer holds the trilinear field's optical depth;
//! 2. every lit voxel reads `τ = B + S/2` bilinearly at its centre's projection, `B` the depth
//!    of all earlier slabs and `S` the current slab's own deposit, and stores `T = exp(−τ)`;
//! 3. `S` is added to `B`.
//!
//! Deposits are computed and added in parallel over bands of buffer rows, each band adding the
//! rows of the footprints that cross it (`buffer.rs`); under a directional light each cell
//! shape's footprint is tabulated once, and a point light's texel rays are integrated four at a
//! time (`footprint.rs`); cell centres and extinctions are computed once, into the records the
//! voxels are sorted by, made in parallel runs of a volume's voxels and shared by all the lights
//! (each further light re-keys and re-sorts them).
//!
//! **Self-shadow (the `S/2` choice).** Reading before one's own layer misses all of its own
//! extinction, reading after counts all of it; the model needs the part in front of the centre.
//! For a grid aligned with a parallel light, the tent kernels of a layer are symmetric about it,
//! so `B + S/2` is *exact* at the cell centres. For other orientations and within a slab it is
//! right to first order: its error is of the order of the optical depth of a voxel times the
//! slab thickness in cells, `O(τvoxel)` in `ln T`, and it falls as the grid is refined (the
//! convergence table in `docs/method.md`). Unlike multiplying by `exp(−τ/2)` for the voxel's
//! own `τ` only, `S/2` also counts the half of the neighbours in the same slab whose kernels
//! overlap the ray.
//!
//! ## Paper mode: per-box local buffers
//!
//! [`LightPassMode::PaperBoxes`] keeps the paper's scheme: boxes sorted along the light by
//! their centres; for each box a local buffer, a texel-aligned window of the global buffer
//! covering the box's footprint, is copied out, the box's voxels are processed (slabs as
//! above, so that only the box ordering differs), and the window is written back. On
//! interpenetrating boxes the box processed first is not shadowed by the other box's voxels in
//! front of it, at any resolution: the failure that `slabs_fix_what_per_box_buffers_get_wrong`
//! (`tests/splat_light_pass.rs`, transmittance) and `interpenetrating_boxes_default_and_paper_mode`
//! (`tests/splat_reference.rs`, images) measure.
//!
//! ## Buffers
//!
//! Directional lights: one orthographic buffer covering exactly the light-space footprint of
//! the volumes' supports. Point lights: one perspective buffer when the scene lies within 60°
//! of the axis towards it, else a cube of six faces; `Li = I/r²` is applied by the view pass.
//! The texel is the smallest cell edge divided by [`BufferResolution::Auto`]'s
//! `texels_per_cell` (for point lights, whose texels widen with the distance, at the distance
//! within which `POINT_TEXEL_QUANTILE` of the non-empty cells lie, and at least
//! `POINT_NEAR_CELLS` cells), or a fixed count per side; at most `max_side` texels per side,
//! growing the texel beyond.
//!
//! Materials whose `J` does not depend on lights (emissive, absorbing-emissive, temperature)
//! are not shaded here but, if absorbing, still cast shadows; non-absorbing emissive volumes
//! cast none.

mod buffer;
mod footprint;
mod frame;

use std::collections::HashMap;
use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use glam::{IVec2, Mat3, Vec2, Vec3};
use rayon::prelude::*;

use crate::error::ModelError;
use crate::lit::{LitScene, cell_coords};
use crate::progress::{NoProgress, Progress};
use crate::scene::{Light, Scene, Volume, volume::cell_centre};
use crate::shading::is_lit;
use buffer::{Band, Footprint, Plane};
use footprint::Table;
use frame::{LightFrame, Projection};

/// How voxels are ordered along the light.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum LightPassMode {
    /// All voxels of all boxes in light-space slabs, one global buffer (converges).
    #[default]
    Slabs,
    /// The paper's per-box scheme: boxes sorted by centre, local buffers as windows of the
    /// global one (fails on interpenetrating boxes).
    PaperBoxes,
}

/// Shadow buffer resolution.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum BufferResolution {
    /// Texel = smallest cell edge / `texels_per_cell` (for point lights, at the distance within
    /// which a tenth of the non-empty cells lie).
    Auto {
        /// Texels per cell edge (1 by default).
        texels_per_cell: f32,
    },
    /// Texels along the longer side of the buffer (of each cube face for point lights).
    Texels(u32),
}

impl Default for BufferResolution {
    fn default() -> Self {
        Self::Auto { texels_per_cell: 1.0 }
    }
}

/// Settings of the light pass.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LightPassSettings {
    /// Ordering scheme.
    pub mode: LightPassMode,
    /// Buffer resolution.
    pub resolution: BufferResolution,
    /// Largest buffer side in texels; the texel grows beyond it.
    pub max_side: u32,
    /// Slab thickness in units of the smallest cell edge.
    pub slab_cells: f32,
}

impl Default for LightPassSettings {
    fn default() -> Self {
        Self { mode: LightPassMode::Slabs, resolution: BufferResolution::default(), max_side: 4096, slab_cells: 1.0 }
    }
}

impl LightPassSettings {
    /// Checks ranges; errors name the field under `light_pass`.
    pub fn validate(&self) -> Result<(), ModelError> {
        match self.resolution {
            BufferResolution::Auto { texels_per_cell } if !(texels_per_cell.is_finite() && texels_per_cell > 0.0) => {
                return Err(ModelError::new(
                    "light_pass.resolution.texels_per_cell",
                    format!("{texels_per_cell} must be a finite number > 0"),
                ));
            }
            BufferResolution::Texels(n) if !(1..=16384).contains(&n) => {
                return Err(ModelError::new("light_pass.resolution", format!("{n} texels must be in 1..=16384")));
            }
            _ => {}
        }
        if !(1..=16384).contains(&self.max_side) {
            return Err(ModelError::new("light_pass.max_side", format!("{} must be in 1..=16384", self.max_side)));
        }
        if !(self.slab_cells.is_finite() && self.slab_cells > 0.0) {
            return Err(ModelError::new(
                "light_pass.slab_cells",
                format!("{} must be a finite number > 0", self.slab_cells),
            ));
        }
        Ok(())
    }
}

/// One voxel in light order. It carries what the pass reads of it (its centre and extinction),
/// so that visiting voxels in light order, which jumps across the grids, reads no grid memory:
/// on a grid of millions of cells those reads missed the cache on almost every voxel.
#[derive(Clone, Copy, Debug)]
struct Item {
    /// The depth along the light in the high half (as order-preserving bits), the voxel's index
    /// in generation order (volume, then rank) in the low half: one integer to sort by, with
    /// every key distinct.
    key: u64,
    /// World centre of the voxel's cell.
    x: Vec3,
    /// `γ·c(ρ)`, the extinction the voxel deposits (0 for volumes that cast no shadow).
    sigma: f32,
    volume: u32,
    rank: u32,
}

impl Item {
    fn depth(&self) -> f32 {
        from_ordered_bits((self.key >> 32) as u32)
    }
}

/// Bits of `d` whose unsigned order is `f32::total_cmp`'s.
fn ordered_bits(d: f32) -> u32 {
    let b = d.to_bits();
    if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
}

fn from_ordered_bits(o: u32) -> f32 {
    f32::from_bits(if o >> 31 == 1 { o & 0x7fff_ffff } else { !o })
}

/// Per-volume constants of a light pass.
struct Source {
    /// `γ` for absorbing volumes, 0 for those that cast no shadow.
    gamma: f32,
    lit: bool,
    /// World edge vectors of one cell (the kernel's support is ± one of each).
    cell: [Vec3; 3],
    /// Radius of a ball holding the kernel's support.
    radius: f32,
    to_kernel: Mat3,
}

/// Shared read-only state of one light's pass.
struct Pass<'a> {
    scene: &'a Scene,
    lit: &'a LitScene,
    sources: &'a [Source],
    frame: LightFrame,
    /// Per volume, its cell shape's tabulated footprint on the frame's one orthographic face,
    /// where one pays.
    tables: Vec<Option<Arc<Table>>>,
    slab: f32,
    report: &'a Report<'a>,
}

/// Where a pass reports the voxels it has done.
struct Report<'a> {
    progress: &'a dyn Progress,
    done: &'a AtomicU64,
    total: u64,
}

/// The volumes a pass visits (lit, or absorbing and so casting shadows, and not empty), or
/// none when nothing is lit.
fn active(scene: &Scene, sources: &[Source], occupied: impl Fn(usize) -> bool) -> Vec<usize> {
    let active: Vec<usize> =
        (0..scene.volumes.len()).filter(|&i| (sources[i].lit || sources[i].gamma > 0.0) && occupied(i)).collect();
    // Only lit volumes need a pass; shadows of absorbing ones matter only if something is lit.
    if active.iter().any(|&i| sources[i].lit) { active } else { Vec::new() }
}

/// Smallest world cell edge of the volumes `active`.
fn min_cell(sources: &[Source], active: &[usize]) -> f32 {
    active.iter().flat_map(|&i| sources[i].cell.map(Vec3::length)).fold(f32::INFINITY, f32::min)
}

/// A point light's texels are `texel` wide at the distance within which this share of the
/// non-empty cells lie. A perspective texel widens with the distance, so sized at the nearest
/// density it undersamples everything farther: from inside a cloud the cloud's middle is seen
/// through texels tens of cells wide and its shadows alias into errors of both signs. On the
/// 400-sphere cloud of `test_scenes::cloud_lit_from_inside` at 256×192, 2 cells from its density
/// (2026-12-23): sized at the nearest density, `Ti` weighted by `Li` 9.8% above the model and
/// 11.0% relL2; at this quantile 0.3% and 7.6%, the directional light's error on the same
/// cloud (5.1%) plus what lies near the light. The 2% quantile gives the same, the median too
/// at 1.6× this one's splat time.
const POINT_TEXEL_QUANTILE: f32 = 0.1;

/// The least distance, in the finest cells, at which a point light's texels are `texel` wide:
/// nearer, at the light itself, they would subtend a radian (a cube of 6×6 texels a face).
const POINT_NEAR_CELLS: f32 = 4.0;

/// The most voxels one parallel task takes (a run of one volume's): a single grid of millions
/// of cells spreads over the threads as well as many small ones.
const CHUNK: usize = 1 << 14;

/// Cells sampled for [`distance_quantile`]: enough for a quantile to within a fraction of a
/// percent, and a bounded cost for hundreds of millions of instanced voxels.
const QUANTILE_SAMPLES: usize = 1 << 20;

/// The frame of every light of `scene` covering the volumes `active`.
fn frames(scene: &Scene, settings: &LightPassSettings, sources: &[Source], active: &[usize]) -> Vec<LightFrame> {
    let min_cell = min_cell(sources, active);
    let (texel, fixed) = match settings.resolution {
        BufferResolution::Auto { texels_per_cell } => (min_cell / texels_per_cell, None),
        BufferResolution::Texels(n) => (min_cell, Some(n)),
    };
    let boxes: Vec<(Vec3, [Vec3; 3])> = active.iter().map(|&i| support_box(scene, i)).collect();
    scene
        .lights
        .iter()
        .map(|light| match *light {
            Light::Directional { direction, .. } => {
                LightFrame::directional(direction, &boxes, texel, fixed, settings.max_side)
            }
            Light::Point { position, .. } => {
                let near =
                    distance_quantile(scene, active, position, POINT_TEXEL_QUANTILE).max(POINT_NEAR_CELLS * min_cell);
                LightFrame::point(position, &boxes, near, texel, fixed, settings.max_side)
            }
        })
        .collect()
}

/// The `q` quantile of the distances from `p` to the centres of the non-empty cells of the
/// volumes `active`, from at most about [`QUANTILE_SAMPLES`] cells: every `stride`-th of the
/// volumes' cells in turn, `stride` odd so that instances of one power-of-two template are
/// sampled at different cells.
fn distance_quantile(scene: &Scene, active: &[usize], p: Vec3, q: f32) -> f32 {
    let cells = |i: usize| scene.grid_of(&scene.volumes[i]).density().len();
    let stride = active.iter().map(|&i| cells(i)).sum::<usize>().div_ceil(QUANTILE_SAMPLES) | 1;
    // Runs of at most `CHUNK` samples of one volume, as in `Pass::items`.
    let mut chunks = Vec::new();
    let mut offset = 0;
    for &i in active {
        let first = (stride - offset % stride) % stride;
        let samples = cells(i).saturating_sub(first).div_ceil(stride);
        chunks.extend((0..samples).step_by(CHUNK).map(|k| (i, first + k * stride, (samples - k).min(CHUNK))));
        offset += cells(i);
    }
    let mut d: Vec<f32> = chunks
        .into_par_iter()
        .flat_map_iter(|(i, start, count)| {
            let v = &scene.volumes[i];
            let grid = scene.grid_of(v);
            let (dims, density) = (grid.dims(), grid.density());
            (start..density.len())
                .step_by(stride)
                .take(count)
                .filter(|&j| density[j] > 0.0)
                .map(move |j| (v.transform.to_world(cell_centre(dims, cell_coords(dims, j as u32))) - p).length())
        })
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let k = ((d.len() - 1) as f32 * q) as usize;
    *d.select_nth_unstable_by(k, f32::total_cmp).1
}

impl LightPassSettings {
    /// These settings with the automatic texel `2^octaves` times larger ([`BufferResolution::Auto`]
    /// only: a fixed resolution stays), for a view that draws no cell finer than that
    /// ([`crate::lod::Lod::light_octaves`]).
    #[must_use]
    pub fn coarsened(&self, octaves: u32) -> Self {
        match self.resolution {
            BufferResolution::Auto { texels_per_cell } if octaves > 0 => Self {
                resolution: BufferResolution::Auto { texels_per_cell: texels_per_cell / (1u32 << octaves) as f32 },
                ..*self
            },
            _ => *self,
        }
    }

    /// These settings for `coarse`, a copy of `fine` with some volumes at coarser levels
    /// ([`crate::lod::Lod::apply_light`]): with [`BufferResolution::Auto`] the texel stays the
    /// one `fine` gets, so coarser cells never coarsen the shadow buffer as well.
    #[must_use]
    pub(crate) fn for_coarser(&self, fine: &Scene, coarse: &Scene) -> Self {
        let BufferResolution::Auto { texels_per_cell } = self.resolution else { return *self };
        let cells = |s: &Scene| {
            let sources: Vec<Source> = s.volumes.iter().map(|v| source(s, v)).collect();
            let active = active(s, &sources, |i| s.grid_of(&s.volumes[i]).max_density() > 0.0);
            min_cell(&sources, &active)
        };
        let ratio = cells(coarse) / cells(fine);
        if !(ratio.is_finite() && ratio > 0.0) {
            return *self;
        }
        Self { resolution: BufferResolution::Auto { texels_per_cell: texels_per_cell * ratio }, ..*self }
    }
}

/// The world edge of a shadow-buffer texel at each volume of `scene` (the finest over the
/// lights; for a point light the angular texel times the distance to the volume's nearest
/// point), as the pass at `settings` would lay them out; `f32::INFINITY` for volumes no pass
/// visits. This is the light-space footprint [`crate::lod::Lod::apply_light`] chooses levels
/// from; it reads no camera (a view enters only through [`LightPassSettings::coarsened`]).
pub fn texels_at_volumes(scene: &Scene, settings: &LightPassSettings) -> Result<Vec<f32>, ModelError> {
    settings.validate()?;
    let sources: Vec<Source> = scene.volumes.iter().map(|v| source(scene, v)).collect();
    let active = active(scene, &sources, |i| scene.grid_of(&scene.volumes[i]).max_density() > 0.0);
    let mut texels = vec![f32::INFINITY; scene.volumes.len()];
    if active.is_empty() {
        return Ok(texels);
    }
    let frames = frames(scene, settings, &sources, &active);
    for &i in &active {
        let b = scene.volume_bounds(i);
        for (light, frame) in scene.lights.iter().zip(&frames) {
            let t = match *light {
                Light::Directional { .. } => frame.faces[0].texel,
                Light::Point { position, .. } => {
                    let near = (position.clamp(b.min, b.max) - position).length();
                    frame.faces[0].texel * near
                }
            };
            texels[i] = texels[i].min(t);
        }
    }
    Ok(texels)
}

/// Runs the light pass for every light and stores the transmittances in `lit` (made by
/// [`LitScene::new`] for the same scene).
pub fn run(scene: &Scene, settings: &LightPassSettings, lit: &mut LitScene) -> Result<(), ModelError> {
    run_reporting(scene, settings, lit, &NoProgress)
}

/// [`run`], telling `progress` the voxels done (summed over the lights) after every slab.
pub fn run_reporting(
    scene: &Scene,
    settings: &LightPassSettings,
    lit: &mut LitScene,
    progress: &dyn Progress,
) -> Result<(), ModelError> {
    settings.validate()?;
    if lit.light_count() != scene.lights.len() {
        return Err(ModelError::new(
            "lit",
            format!(
                "holds {} lights but the scene has {}: rebuild it with LitScene::new",
                lit.light_count(),
                scene.lights.len()
            ),
        ));
    }
    let sources: Vec<Source> = scene.volumes.iter().map(|v| source(scene, v)).collect();
    let active = active(scene, &sources, |i| !lit.occupancy(scene.volumes[i].grid).is_empty());
    if active.is_empty() {
        return Ok(());
    }
    let slab = min_cell(&sources, &active) * settings.slab_cells;
    let frames = frames(scene, settings, &sources, &active);
    let voxels: u64 = active.iter().map(|&i| lit.occupancy(scene.volumes[i].grid).len() as u64).sum();
    let done = AtomicU64::new(0);
    let report = Report { progress, done: &done, total: voxels * frames.len() as u64 };
    // The voxels in light order, made for the first light and re-sorted for each next one.
    let mut items = Vec::new();
    for (l, frame) in frames.into_iter().enumerate() {
        let tables = tables(&frame, &sources, &active, |i| lit.occupancy(scene.volumes[i].grid).len());
        let pass = Pass { scene, lit, sources: &sources, frame, tables, slab, report: &report };
        let results = match settings.mode {
            LightPassMode::Slabs => {
                pass.sort(&mut items, &active);
                pass.global(&items)
            }
            LightPassMode::PaperBoxes => pass.per_box(&active),
        };
        for (volume, rank, t) in results {
            lit.set_transmittance(volume as usize, rank as usize, l, t);
        }
    }
    Ok(())
}

/// The footprint tables of a pass through `frame`: one per cell shape of the shadow-casting
/// volumes `active` (`voxels` their non-empty voxels), for a directional light's face and
/// where the voxels of that shape pay for it.
fn tables(
    frame: &LightFrame,
    sources: &[Source],
    active: &[usize],
    voxels: impl Fn(usize) -> usize,
) -> Vec<Option<Arc<Table>>> {
    let mut out = vec![None; sources.len()];
    let [face] = frame.faces.as_slice() else { return out };
    if face.projection != Projection::Orthographic {
        return out;
    }
    let shape = |i: usize| sources[i].cell.map(|a| a.to_array().map(f32::to_bits));
    let mut counts: HashMap<_, usize> = HashMap::new();
    for &i in active.iter().filter(|&&i| sources[i].gamma > 0.0) {
        *counts.entry(shape(i)).or_default() += voxels(i);
    }
    let mut built: HashMap<_, Option<Arc<Table>>> = HashMap::new();
    for &i in active.iter().filter(|&&i| sources[i].gamma > 0.0) {
        let s = &sources[i];
        out[i] = built
            .entry(shape(i))
            .or_insert_with_key(|k| {
                Table::pays(face, &s.cell, counts[k]).then(|| Arc::new(Table::new(face, &s.cell, s.to_kernel)))
            })
            .clone();
    }
    out
}

fn source(scene: &Scene, v: &Volume) -> Source {
    let m = scene.material_of(v);
    let axes = v.transform.cell_axes(scene.grid_of(v).dims());
    let cell = [axes.col(0), axes.col(1), axes.col(2)];
    let gamma = if m.absorbs() && v.density_scale > 0.0 { m.gamma } else { 0.0 };
    let radius = cell.iter().map(|a| a.length()).sum();
    Source { gamma, lit: is_lit(m), cell, radius, to_kernel: axes.inverse() }
}

/// Centre and half-edge vectors of the support of volume `i` (its box grown by half a cell).
fn support_box(scene: &Scene, i: usize) -> (Vec3, [Vec3; 3]) {
    let v = &scene.volumes[i];
    let dims = scene.grid_of(v).dims().as_vec3();
    let lin = v.transform.linear();
    let half = |k: usize| lin.col(k) * (0.5 + 0.5 / dims[k]);
    (v.transform.to_world(Vec3::splat(0.5)), [half(0), half(1), half(2)])
}

impl Pass<'_> {
    /// The voxels of `volumes`, sorted along the light (ties by volume, then rank).
    fn items(&self, volumes: &[usize]) -> Vec<Item> {
        // Runs of at most `CHUNK` voxels of one volume, so that one large grid spreads over the
        // threads as many small ones do.
        let mut chunks = Vec::new();
        let mut n = 0u32;
        for &vi in volumes {
            let len = self.lit.occupancy(self.scene.volumes[vi].grid).len();
            chunks.extend((0..len).step_by(CHUNK).map(|start| (vi, n, start..(start + CHUNK).min(len))));
            n += len as u32;
        }
        let mut items: Vec<Item> = Vec::with_capacity(n as usize);
        items.par_extend(chunks.into_par_iter().flat_map_iter(|(vi, first, ranks)| {
            let v = &self.scene.volumes[vi];
            let (s, m, grid) = (&self.sources[vi], self.scene.material_of(v), self.scene.grid_of(v));
            let (dims, density) = (grid.dims(), grid.density());
            let cells = &self.lit.occupancy(v.grid).cells()[ranks.clone()];
            cells.iter().zip(ranks).map(move |(&cell, r)| {
                let x = v.transform.to_world(cell_centre(dims, cell_coords(dims, cell)));
                Item {
                    key: u64::from(ordered_bits(self.frame.depth(x))) << 32 | u64::from(first + r as u32),
                    x,
                    sigma: s.gamma * m.attenuate(v.density_scale * density[cell as usize]),
                    volume: vi as u32,
                    rank: r as u32,
                }
            })
        }));
        items.par_sort_unstable_by_key(|it| it.key);
        items
    }

    fn planes(&self) -> Vec<Plane> {
        self.frame.faces.iter().map(|f| Plane::new(f.size)).collect()
    }

    /// `items` as [`Pass::items`] of `volumes` makes them: made when empty, else (the same
    /// voxels in another light's order) with their depths along this light and sorted again.
    /// The records carry no light, so a scene of many lights makes them once.
    fn sort(&self, items: &mut Vec<Item>, volumes: &[usize]) {
        if items.is_empty() {
            *items = self.items(volumes);
            return;
        }
        items.par_iter_mut().for_each(|it| {
            it.key = u64::from(ordered_bits(self.frame.depth(it.x))) << 32 | (it.key & u64::from(u32::MAX));
        });
        items.par_sort_unstable_by_key(|it| it.key);
    }

    /// Default mode: all voxels (`items`, sorted along the light) in slabs through one global
    /// buffer.
    fn global(&self, items: &[Item]) -> Vec<(u32, u32, f32)> {
        let mut planes = self.planes();
        let t = self.slabs(items, &mut planes);
        self.lit_results(items, &t)
    }

    /// `(volume, rank, T)` of the lit voxels among `items`, `t` their transmittances.
    fn lit_results(&self, items: &[Item], t: &[f32]) -> Vec<(u32, u32, f32)> {
        items
            .iter()
            .zip(t)
            .filter(|(it, _)| self.sources[it.volume as usize].lit)
            .map(|(it, &t)| (it.volume, it.rank, t))
            .collect()
    }

    /// Paper mode: boxes in order of their centres, each through a window of the global buffer.
    fn per_box(&self, volumes: &[usize]) -> Vec<(u32, u32, f32)> {
        let mut order: Vec<(f32, usize)> =
            volumes.iter().map(|&i| (self.frame.depth(support_box(self.scene, i).0), i)).collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut global = self.planes();
        let mut out = Vec::new();
        for (_, vi) in order {
            let (c, axes) = support_box(self.scene, vi);
            let mut local: Vec<Option<Plane>> = self
                .frame
                .faces
                .iter()
                .zip(&global)
                .map(|(f, g)| {
                    let r = f.footprint(c, axes)?;
                    // One texel of margin so bilinear reads at the box's edge have their taps.
                    g.clip([r[0] - 1, r[1] - 1, r[2] + 1, r[3] + 1]).map(|r| g.window(r))
                })
                .collect();
            // Faces the box misses get an empty window: nothing lands there.
            let mut windows: Vec<Plane> =
                local.iter_mut().map(|p| p.take().unwrap_or_else(|| Plane::new(IVec2::ZERO))).collect();
            let items = self.items(&[vi]);
            let t = self.slabs(&items, &mut windows);
            out.extend(self.lit_results(&items, &t));
            for (g, w) in global.iter_mut().zip(&windows) {
                g.write_back(w);
            }
        }
        out
    }

    /// Processes `items` (sorted along the light) slab by slab through `planes`, returning the
    /// transmittance of every item (1 for those not lit), in their order.
    fn slabs(&self, items: &[Item], planes: &mut [Plane]) -> Vec<f32> {
        let mut out = vec![1.0; items.len()];
        let mut footprints: Vec<Footprint> = Vec::new();
        let mut start = 0;
        while start < items.len() {
            let limit = items[start].depth() + self.slab;
            let end = start + items[start..].partition_point(|it| it.depth() < limit);
            let slab = &items[start..end];
            let add = |f: &Footprint, rows, band: &mut Band<'_>| self.add(&slab[f.voxel as usize], f, rows, band);
            if let [plane] = planes {
                footprints.clear();
                let shared = std::slice::from_ref(&*plane);
                footprints.par_extend(
                    slab.par_iter().enumerate().flat_map_iter(|(k, it)| self.footprints(k as u32, *it, shared)),
                );
                plane.deposit(&footprints, add);
            } else {
                // Each face's footprints apart, in slab order: gathered per face as they are
                // made, every thread's run joined in order.
                let (faces, shared) = (planes.len(), &*planes);
                let by_face = slab
                    .par_iter()
                    .enumerate()
                    .fold(
                        || vec![Vec::new(); faces],
                        |mut acc: Vec<Vec<Footprint>>, (k, it)| {
                            for f in self.footprints(k as u32, *it, shared) {
                                acc[f.face as usize].push(f);
                            }
                            acc
                        },
                    )
                    .reduce(
                        || vec![Vec::new(); faces],
                        |mut a, b| {
                            for (a, b) in a.iter_mut().zip(b) {
                                a.extend(b);
                            }
                            a
                        },
                    );
                for (p, f) in planes.iter_mut().zip(&by_face) {
                    p.deposit(f, add);
                }
            }
            let planes_ref = &*planes;
            out[start..end].par_iter_mut().zip(slab).for_each(|(t, it)| {
                if self.sources[it.volume as usize].lit {
                    *t = (-self.optical_depth(it, planes_ref)).exp();
                }
            });
            for p in planes.iter_mut() {
                p.end_slab();
            }
            let r = self.report;
            r.progress.advance(r.done.fetch_add(slab.len() as u64, Ordering::Relaxed) + slab.len() as u64, r.total);
            start = end;
        }
        out
    }

    /// The texel rectangles voxel `k` of a slab, `it`, deposits into, one per face it touches.
    fn footprints<'p>(&'p self, k: u32, it: Item, planes: &'p [Plane]) -> impl Iterator<Item = Footprint> + 'p {
        let (s, x) = (&self.sources[it.volume as usize], it.x);
        let table = self.tables[it.volume as usize].as_deref();
        let faces = if it.sigma > 0.0 { &self.frame.faces[..] } else { &[] };
        // The faces that can hold the voxel, one bit each. On a cube most voxels lie in one
        // face alone; the others reach at most the faces whose pyramids their ball can reach.
        let touched: u8 = match (faces.len() > 1, self.frame.faces[0].projection) {
            (true, Projection::Perspective { position }) => {
                let (owner, d) = (self.frame.face_of(x), x - position);
                if self.frame.faces[owner].holds_alone(d, s.radius) {
                    1 << owner
                } else {
                    faces.iter().enumerate().filter(|(_, f)| f.may_touch(d, s.radius)).fold(0, |m, (i, _)| m | 1 << i)
                }
            }
            _ => u8::MAX,
        };
        faces.iter().zip(planes).enumerate().filter_map(move |(fi, (face, plane))| {
            if touched & (1 << fi) == 0 {
                return None;
            }
            // A table holds its shape's extent on the (only) face, so its footprint needs no
            // projection of the cell's edges.
            let rect = match table {
                Some(t) => {
                    let c = Vec2::new(x.dot(face.u), x.dot(face.v));
                    face.rect(c - t.extent, c + t.extent)
                }
                None => face.footprint(x, s.cell),
            };
            Some(Footprint { voxel: k, face: fi as u8, rect: plane.clip(rect?)? })
        })
    }

    /// Adds what voxel `it` lays on face rows `rows` of its footprint `f` into `band`:
    /// `γ·ρ'·F` at the texels' centres.
    fn add(&self, it: &Item, f: &Footprint, rows: Range<i32>, band: &mut Band<'_>) {
        let (s, x, sigma, r) = (&self.sources[it.volume as usize], it.x, it.sigma, f.rect);
        let face = &self.frame.faces[f.face as usize];
        match face.projection {
            Projection::Orthographic => {
                if let Some(t) = &self.tables[it.volume as usize] {
                    let c = Vec2::new(x.dot(face.u), x.dot(face.v));
                    if let Some(w) = t.weights(face, c, r, sigma) {
                        let n = (r[2] - r[0]) as usize;
                        for y in rows {
                            t.add_row(&w, (y - r[1]) as usize, band.row(r[0], y, n));
                        }
                        return;
                    }
                }
                footprint::add_integrals(face, s.to_kernel, x, r, rows, sigma, band);
            }
            Projection::Perspective { position } => {
                footprint::add_perspective(face, position, s.to_kernel, x, r, rows, sigma, band);
            }
        }
    }

    /// `B + S/2` at a lit voxel's centre.
    fn optical_depth(&self, it: &Item, planes: &[Plane]) -> f32 {
        let x = it.x;
        let fi = self.frame.face_of(x);
        let face = &self.frame.faces[fi];
        face.plane(x).map_or(0.0, |p| planes[fi].read(face.texel_coords(p)))
    }
}
