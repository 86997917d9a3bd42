//! The view pass: every non-empty voxel of every volume, shaded for the current view and
//! sorted back to front into a [`SplatStream`].
//!
//! Per voxel it evaluates `J` with `crate::shading::source` for the current `ωv` (towards the eye,
//! or `−forward` for an orthographic camera), with `Li·Ti` from the lights' unshadowed
//! `Li` at the voxel and the light pass's `Ti` ([`LitScene`]); so a camera move or zoom
//! needs this pass only, never the light pass. Absorbing voxels carry `σ = γ·ρ` and `J`;
//! non-absorbing emissive voxels carry `σ = 0` and `γ·ρ·Ie`, in the same stream.
//!
//! **Sort.** Keys are the view depth `z = (x − eye)·forward` of the cell centre, mapped to
//! `u32` so that unsigned order is *descending* depth, and sorted with a stable LSD radix sort
//! (4 passes of 8 bits). Ties (equal `f32` depth) keep the generation order: volumes in scene
//! order, cells in linear order (`x` fastest). Splats whose whole kernel support lies behind a
//! perspective camera are left out (they add nothing: integration starts at the eye), and so
//! are whole instances whose support lies outside the view frustum ([`crate::lod::outside_view`]).
//!
//! **Levels of the light pass.** [`ViewPass::run_with_light`] draws the volumes of one scene
//! (each instance at its view level, [`crate::lod::Lod::apply`]) with the `Ti` of a light pass
//! run on another (the same instances at their light levels, [`crate::lod::Lod::apply_light`]).
//! Where an instance has the same grid in both, the voxel reads its own record, exactly as
//! [`ViewPass::run`]. Where the light level is coarser, `Ti` is sampled by position,
//! trilinearly in the instance's unit cube over the coarse records
//! (`LitScene::sample_transmittances`, the convention of [`crate::scene::Grid`] sampling).
//! Where it is finer, the voxel takes the density-weighted mean of the records of the fine
//! cells it is made of (`LitScene::average_transmittances`: the mip chain's children
//! `2^k·c ..< 2^k·(c + 1)`), which is what the coarse cell's mass receives.
//!
//! [`ViewPass`] keeps its scratch buffers and writes into a caller's `&mut SplatStream`, so a
//! viewer calling it every frame allocates nothing once the buffers have grown. When the
//! stream has no buffer yet (a one-shot render), the shaded splats are permuted into sorted
//! order in place and become the stream, so only one scene-sized splat buffer exists at a
//! time (docs/lod.md §4); when it has one, the sorted splats are gathered into it in parallel.
//!
//! **Occlusion culling** ([`ViewPass::set_occlusion`], [`crate::occlusion`]) works twice.
//! Before shading, whole bricks of cells ([`crate::occlusion::Bricks`]) hidden behind bricks
//! wholly in front of them are left out, so a dense medium seen from outside shades and sorts
//! little more than its visible layer; then the sorted voxels are walked front to back and
//! those behind layers already opaque from the eye are left out.
//!
//! **Source slope.** A splat carries one `J`, but `Ti` falls along each light at the local
//! extinction's rate and a point light's `Li` as `1/r²`, so across a cell of a few tenths of an
//! optical depth the source changes by tens of percent, and a lit face seen at a grazing angle
//! shows the bright outer half of its cells. Across the light's rays `Ti` changes wherever the
//! medium in front thins sideways: on the rim of every dense blob. Each splat also carries the
//! slope of `ln J` across its kernel ([`Splat::slope`]): along each light's direction from the
//! local extinction ([`source_slope`], [`lit_half_extinction`]), across its rays from the
//! neighbouring cells' `Ti` ([`across_light_slope`], for cells of at least
//! [`ACROSS_MIN_FOOTPRINT_PX`]), weighted by the lights' parts of `J`. The compositors scale `J`
//! by `exp(slope·k)` at the ray's point `k` nearest the cell centre and integrate the slope's
//! part along the ray over the splat's chord ([`crate::splat::sloped_emission`]; docs/method.md
//! §3 has the derivation and what it buys).
//!
//! **Parts of the source** ([`ViewPass::set_part`]): `J` is linear in the emission, the
//! ambient radiance and each light's `Li·Ti`, and compositing is linear in `J` for fixed
//! opacities. A run that keeps only one [`SourcePart`] gives a stream whose splats, order and
//! opacities are the full run's (the sort and occlusion culling read positions and `σ`, never
//! `J`), and so are its slopes, so the images of the parts add up to the full image: what
//! layered EXR output writes.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use rayon::prelude::*;

use crate::image::luminance;
use crate::lit::{LitScene, Occupancy, cell_coords};
use crate::occlusion::{Bricks, Occlusion, OcclusionSettings};
use crate::scene::{Grid, Scene, Transform, View, volume::cell_centre};
use crate::shading::{LightSample, emission_at, source};
use crate::splat::{CellBasis, Splat, SplatStream, pack_slope};

/// Voxels shaded per parallel task.
const BLOCK: usize = 4096;

/// Reusable scratch of the view pass.
#[derive(Clone, Debug, Default)]
pub struct ViewPass {
    /// Prefix sums of drawn voxels per volume (`offsets[v]..offsets[v + 1]`).
    offsets: Vec<usize>,
    unsorted: Vec<Splat>,
    keys: Vec<u32>,
    order: Vec<u32>,
    keys_tmp: Vec<u32>,
    order_tmp: Vec<u32>,
    /// Occupancies of drawn grids that the light pass's scene does not hold.
    occupancies: Vec<(Arc<Grid>, Arc<Occupancy>)>,
    /// Per volume, where its `Ti` comes from.
    lookups: Vec<Lookup>,
    /// Occlusion culling, when on ([`Self::set_occlusion`]).
    occlusion: Option<OcclusionSettings>,
    culler: Occlusion,
    /// Bricks of the drawn grids ([`Bricks`]), kept between runs while the grid stays the same.
    bricks: Vec<(Arc<Grid>, Arc<Bricks>)>,
    /// Per volume, where its ranks lie in `listed` (start, count) when some of its bricks are
    /// hidden ([`Occlusion::hide_bricks`]); `None` when every non-empty cell is drawn.
    list: Vec<Option<(usize, usize)>>,
    listed: Vec<u32>,
    /// Volumes and voxels the latest run left out as hidden before shading.
    hidden_volumes: usize,
    hidden_voxels: usize,
    /// Which part of `J` the splats carry ([`Self::set_part`]).
    part: SourcePart,
}

/// A part of the source `J = Ie + albedo·(Amb + Σ Li·Ti·p)` (or its Phong form) that a view
/// pass can shade alone ([`ViewPass::set_part`]); the parts add up to [`SourcePart::All`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SourcePart {
    /// All of `J`: the image.
    #[default]
    All,
    /// `Ie`, the emission.
    Emission,
    /// The ambient term.
    Ambient,
    /// Light `i`'s single scattering.
    Light(usize),
}

/// Where a voxel's `Ti` comes from, relative to the grid the light pass ran on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Lookup {
    /// The same grid: the voxel's own record.
    Same,
    /// The light grid is `k` mip levels finer: the density-weighted mean of the children.
    Finer(u32),
    /// Anything else (coarser): trilinear by position.
    ByPosition,
}

/// How many halvings `⌈n/2⌉` turn `fine` into `coarse` ([`crate::lod::MipChain`] levels), if
/// any do.
fn levels_between(fine: UVec3, coarse: UVec3) -> Option<u32> {
    let mut d = fine;
    for k in 1..32 {
        if d == UVec3::ONE {
            return None;
        }
        d = (d + 1) / 2;
        if d == coarse {
            return Some(k);
        }
    }
    None
}

impl Lookup {
    fn of(view_grid: &Arc<Grid>, light_grid: &Arc<Grid>) -> Self {
        if Arc::ptr_eq(view_grid, light_grid) {
            Self::Same
        } else {
            levels_between(light_grid.dims(), view_grid.dims()).map_or(Self::ByPosition, Self::Finer)
        }
    }
}

/// The cell basis of volume `v`: its cell edge vectors in the world.
#[must_use]
pub fn cell_basis(scene: &Scene, volume: usize) -> CellBasis {
    let v = &scene.volumes[volume];
    CellBasis::from_cell_axes(v.transform.cell_axes(scene.grid_of(v).dims()))
}

/// True when volume `i` contributes anything to an image.
fn drawn(scene: &Scene, i: usize) -> bool {
    let v = &scene.volumes[i];
    let m = scene.material_of(v);
    v.density_scale > 0.0 && m.gamma > 0.0 && (m.absorbs() || m.emission != Vec3::ZERO)
}

/// Margin of the view-frustum culling in pixels: wider than the half pixel by which a
/// box-filtered splat reaches past its support, so culling never removes a splat that touches
/// the image.
const CULL_MARGIN_PX: f32 = 2.0;

/// Key of a splat left out of the stream: above every depth key (`depth_key` of any finite
/// depth is below it), so culled splats sort last.
const CULLED: u32 = u32::MAX;

/// True when the whole kernel support of a splat at view depth `z` lies behind a perspective
/// camera: it would add nothing (integration starts at the eye) but would cover the whole
/// image in [`crate::splat::splat_pixel_bounds`].
fn behind(view: &View, basis: &CellBasis, z: f32) -> bool {
    let a = |i: usize| Vec3::new(basis.axes[i][0], basis.axes[i][1], basis.axes[i][2]).dot(view.forward).abs();
    !view.orthographic && z + a(0) + a(1) + a(2) < 0.0
}

/// `f32` depth → key whose ascending order is descending depth (back to front).
fn depth_key(z: f32) -> u32 {
    let b = z.to_bits();
    // Monotone f32 → u32 (flip all bits of negatives, the sign bit of positives), then reverse.
    let ordered = if b & 0x8000_0000 != 0 { !b } else { b | 0x8000_0000 };
    !ordered
}

impl ViewPass {
    /// An empty pass; buffers grow on first use.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Shades and sorts every drawn voxel of `scene` for `view` into `out` (its bases are the
    /// volumes' cell bases, indexed by volume; its splats farthest first), with the light
    /// pass's `lit` computed on `scene` itself.
    pub fn run(&mut self, scene: &Scene, lit: &LitScene, view: &View, out: &mut SplatStream) {
        self.run_with_light(scene, scene, lit, view, out);
    }

    /// [`Self::run`] with `lit` computed on `light_scene`: the same volumes, each possibly at
    /// another level of its mip chain ([`crate::lod::Lod::apply_light`]); see the module docs
    /// for how `Ti` is carried across levels.
    pub fn run_with_light(
        &mut self,
        scene: &Scene,
        light_scene: &Scene,
        lit: &LitScene,
        view: &View,
        out: &mut SplatStream,
    ) {
        let occupancy = self.occupancies(scene, light_scene, lit);
        self.lookups.clear();
        self.lookups.extend(
            scene
                .volumes
                .iter()
                .zip(&light_scene.volumes)
                .map(|(v, lv)| Lookup::of(&scene.grids[v.grid], &light_scene.grids[lv.grid])),
        );
        out.bases.clear();
        out.bases.extend((0..scene.volumes.len()).map(|i| cell_basis(scene, i)));
        // Instances wholly outside the frustum add nothing; they still cast shadows.
        let in_view: Vec<bool> = (0..scene.volumes.len())
            .map(|i| drawn(scene, i) && !crate::lod::outside_view(view, &scene.volume_bounds(i), CULL_MARGIN_PX))
            .collect();
        self.list.clear();
        self.listed.clear();
        (self.hidden_volumes, self.hidden_voxels) = (0, 0);
        if let Some(settings) = self.occlusion
            && Occlusion::can_hide(scene, view, &out.bases, &in_view)
        {
            // Bricks hidden whole behind others are never shaded.
            let bricks = self.bricks(scene, &occupancy);
            let (hidden, starts) = self.culler.hide_bricks(scene, view, &settings, &out.bases, &in_view, &bricks);
            for (i, v) in scene.volumes.iter().enumerate() {
                let b = &bricks[v.grid];
                let first = starts[i];
                let flags = &hidden[first..first + b.len()];
                if !flags.contains(&true) {
                    self.list.push(None);
                    continue;
                }
                // Ascending ranks: the sort's ties keep the generation order.
                let start = self.listed.len();
                self.listed.extend((0..).zip(b.of_ranks()).filter(|(_, j)| !flags[**j as usize]).map(|(r, _)| r));
                let shown = self.listed.len() - start;
                self.list.push(Some((start, shown)));
                self.hidden_voxels += occupancy[v.grid].len() - shown;
                self.hidden_volumes += usize::from(shown == 0);
            }
        } else {
            self.list.resize(scene.volumes.len(), None);
        }
        self.offsets.clear();
        self.offsets.push(0);
        let mut total = 0;
        for (i, &shown) in in_view.iter().enumerate() {
            if shown {
                total += self.list[i].map_or_else(|| occupancy[scene.volumes[i].grid].len(), |(_, n)| n);
            }
            self.offsets.push(total);
        }
        self.unsorted.resize(total, Splat::default());
        self.keys.resize(total, 0);
        let offsets = &self.offsets;
        let bases = &out.bases;
        let (list, listed) = (&self.list, &self.listed);
        let lights = scene.lights.len();
        let ctx = Shading {
            scene,
            light_scene,
            lit,
            view,
            occupancy: &occupancy,
            lookups: &self.lookups,
            bases,
            part: self.part,
        };
        self.unsorted.par_chunks_mut(BLOCK).zip(self.keys.par_chunks_mut(BLOCK)).enumerate().for_each_init(
            || (Vec::with_capacity(lights), vec![1.0; 7 * lights]),
            |(samples, ti), (b, (splats, keys))| {
                let first = b * BLOCK;
                // The volume holding global voxel `first`: the last offset ≤ first, skipping empty ranges.
                let mut vi = offsets.partition_point(|&o| o <= first) - 1;
                for (k, (splat, key)) in splats.iter_mut().zip(keys.iter_mut()).enumerate() {
                    let g = first + k;
                    while offsets[vi + 1] <= g {
                        vi += 1;
                    }
                    let rank = match list[vi] {
                        None => g - offsets[vi],
                        Some((start, _)) => listed[start + g - offsets[vi]] as usize,
                    };
                    *splat = ctx.shade(vi, rank, samples, ti);
                    let z = (Vec3::from(splat.centre) - view.position).dot(view.forward);
                    *key = if behind(view, &bases[vi], z) { CULLED } else { depth_key(z) };
                }
            },
        );
        self.sort();
        // Culled splats sort last; the stream ends before them.
        let kept = self.keys.partition_point(|&k| k != CULLED);
        if out.splats.capacity() >= kept {
            // The caller's stream already holds a scene-sized buffer (a viewer's next frame):
            // gather into it in parallel.
            out.splats.clear();
            out.splats.par_extend(self.order[..kept].par_iter().map(|&i| self.unsorted[i as usize]));
        } else {
            // Never allocate a second scene-sized splat buffer: the shaded splats become the
            // stream, permuted into sorted order in place (`gather_in_place`), and the stream's old
            // buffer is kept as the next run's scratch.
            std::mem::swap(&mut self.unsorted, &mut out.splats);
            gather_in_place(&mut out.splats, &mut self.order);
            out.splats.truncate(kept);
        }
        if let Some(settings) = self.occlusion {
            // The sort's buffers are dead once the stream is gathered.
            let scratch = [&mut self.keys, &mut self.keys_tmp, &mut self.order_tmp];
            self.culler.cull(scene, view, &settings, out, scratch);
        }
    }

    /// Shades only `part` of the source in the next runs ([`SourcePart::All`] by default).
    pub fn set_part(&mut self, part: SourcePart) {
        self.part = part;
    }

    /// Turns occlusion culling ([`crate::occlusion`]) on or off for the next runs.
    pub fn set_occlusion(&mut self, settings: Option<OcclusionSettings>) {
        self.occlusion = settings;
    }

    /// Voxels the latest run left out as occluded, those of bricks hidden before shading
    /// included (0 with occlusion culling off).
    #[must_use]
    pub fn occluded(&self) -> usize {
        if self.occlusion.is_some() { self.culler.culled + self.hidden_voxels } else { 0 }
    }

    /// Volumes the latest run left out whole as occluded, before shading any of their voxels.
    #[must_use]
    pub fn occluded_volumes(&self) -> usize {
        if self.occlusion.is_some() { self.hidden_volumes } else { 0 }
    }

    /// Voxels the latest run left out as occluded before shading them, a brick at a time
    /// (part of [`Self::occluded`]).
    #[must_use]
    pub fn occluded_unshaded(&self) -> usize {
        if self.occlusion.is_some() { self.hidden_voxels } else { 0 }
    }

    /// The occupancy of every grid of `scene`: the light pass's where `light_scene` holds the
    /// same grid, else this pass's own (kept between runs while the grid stays the same).
    fn occupancies(&mut self, scene: &Scene, light_scene: &Scene, lit: &LitScene) -> Vec<Arc<Occupancy>> {
        let mut kept = Vec::new();
        let occupancy = scene
            .grids
            .iter()
            .map(|g| {
                if let Some(j) = light_scene.grids.iter().position(|l| Arc::ptr_eq(l, g)) {
                    return lit.occupancy_shared(j).clone();
                }
                let occ = match self.occupancies.iter().find(|(k, _)| Arc::ptr_eq(k, g)) {
                    Some((_, o)) => o.clone(),
                    None => Arc::new(Occupancy::of(g)),
                };
                kept.push((g.clone(), occ.clone()));
                occ
            })
            .collect();
        self.occupancies = kept;
        occupancy
    }

    /// The bricks of every grid of `scene` (kept between runs while the grid stays the same).
    fn bricks(&mut self, scene: &Scene, occupancy: &[Arc<Occupancy>]) -> Vec<Arc<Bricks>> {
        let bricks: Vec<Arc<Bricks>> = scene
            .grids
            .iter()
            .zip(occupancy)
            .map(|(g, occ)| match self.bricks.iter().find(|(k, _)| Arc::ptr_eq(k, g)) {
                Some((_, b)) => b.clone(),
                None => Arc::new(Bricks::of(g, occ)),
            })
            .collect();
        self.bricks = scene.grids.iter().cloned().zip(bricks.iter().cloned()).collect();
        bricks
    }

    /// Stable LSD radix sort of `0..n` by `keys`, into `order`.
    fn sort(&mut self) {
        let n = self.keys.len();
        self.order.clear();
        self.order.extend(0..n as u32);
        self.keys_tmp.resize(n, 0);
        self.order_tmp.resize(n, 0);
        for pass in 0..4 {
            let shift = pass * 8;
            let mut count = [0usize; 257];
            for &k in &self.keys {
                count[((k >> shift) & 0xff) as usize + 1] += 1;
            }
            if count[1..].contains(&n) {
                continue; // every key has the same digit: the pass would not move anything
            }
            for d in 0..256 {
                count[d + 1] += count[d];
            }
            for (&k, &o) in self.keys.iter().zip(&self.order) {
                let d = ((k >> shift) & 0xff) as usize;
                self.keys_tmp[count[d]] = k;
                self.order_tmp[count[d]] = o;
                count[d] += 1;
            }
            std::mem::swap(&mut self.keys, &mut self.keys_tmp);
            std::mem::swap(&mut self.order, &mut self.order_tmp);
        }
    }
}

/// Seeds of [`gather_in_place`]: every `SEED_STRIDE`-th position.
const SEED_STRIDE: usize = 1 << 10;

/// Segments of cycles [`gather_in_place`] follows at once.
const CURSORS: usize = 16;

/// `a[j] ← a[order[j]]` for every `j`, following the permutation's cycles; `order` is used
/// up (every entry becomes `u32::MAX`).
///
/// Following one cycle is a chain of dependent loads, each a cache miss on a scene-sized
/// buffer: the paper's cloud's 8.1 M splats took 1.2 s so. Instead every [`SEED_STRIDE`]-th
/// position is a seed whose value is saved first, cutting the cycles through seeds into segments
/// that end where the next seed begins, and [`CURSORS`] segments advance in turn: their loads
/// are independent and overlap (0.3 s on the same splats). The cycles no seed lies on (short
/// ones) are followed one by one after.
fn gather_in_place<T: Copy>(a: &mut [T], order: &mut [u32]) {
    let n = a.len();
    let saved: Vec<T> = a.iter().step_by(SEED_STRIDE).copied().collect();
    let mut next_seed = 0;
    // Each cursor's hole: the position whose value comes next.
    let mut cursors: Vec<usize> = Vec::with_capacity(CURSORS);
    loop {
        while cursors.len() < CURSORS && next_seed < saved.len() {
            let j = next_seed * SEED_STRIDE;
            next_seed += 1;
            if order[j] != u32::MAX {
                cursors.push(j);
            }
        }
        if cursors.is_empty() {
            break;
        }
        let mut c = 0;
        while c < cursors.len() {
            let j = cursors[c];
            let src = order[j] as usize;
            order[j] = u32::MAX;
            if src.is_multiple_of(SEED_STRIDE) {
                // The segment ends at a seed, whose value was saved before it moved.
                a[j] = saved[src / SEED_STRIDE];
                cursors.swap_remove(c);
            } else {
                a[j] = a[src];
                cursors[c] = src;
                c += 1;
            }
        }
    }
    for start in 0..n {
        if order[start] == u32::MAX {
            continue;
        }
        let first = a[start];
        let mut j = start;
        loop {
            let src = order[j] as usize;
            order[j] = u32::MAX;
            if src == start {
                a[j] = first;
                break;
            }
            a[j] = a[src];
            j = src;
        }
    }
}

/// Point lights nearer than this many cells (the longest edge) to a cell centre are averaged
/// over the cell's kernel: beyond, `Li(x)` at the centre is within about 0.5% of the average.
const NEAR_LIGHT_CELLS: f32 = 8.0;

/// Gauss quadrature for the kernel's density `1 − |t|` along one axis, (node, weight): exact
/// for polynomials up to degree 7, no node at the centre (where a light may sit), and within
/// 0.1% of the average for a light just outside a cell's support.
const TENT_GAUSS: [(f32, f32); 4] =
    [(-0.750_925_1, 0.098_866_3), (-0.262_229_8, 0.401_133_7), (0.262_229_8, 0.401_133_7), (0.750_925_1, 0.098_866_3)];

/// Within this many kernel units of a cell's centre (along every axis of the cell) a point light
/// lies in or next to the support, where `I/r²` is singular or nearly so and no polynomial rule
/// averages it: there the average is taken along the light's own rays ([`radial_average`]).
const RADIAL_REACH: f32 = 1.5;

/// Directions of [`radial_average`]: the average to about 0.1%.
const RADIAL_DIRECTIONS: usize = 1024;

/// `Li` of `light` averaged over the tent³ kernel of the cell centred at `x` of a grid of `dims`
/// cells placed by `cells`, `∫ K·Li / ∫ K`: the power the cell's density receives, which the
/// centre's `Li` misses where `I/r²` changes across the cell (a point light within
/// [`NEAR_LIGHT_CELLS`]); `Li(x)` elsewhere. `near` is that distance squared (the cell's longest
/// edge times [`NEAR_LIGHT_CELLS`]): most cells are far from every light and pay one distance
/// test a light.
fn incident_over_kernel(light: &crate::scene::Light, x: Vec3, near: f32, cells: &Transform, dims: UVec3) -> Vec3 {
    let crate::scene::Light::Point { position, intensity } = *light else { return light.incident(x) };
    if (position - x).length_squared() >= near {
        return light.incident(x);
    }
    let axes = cells.cell_axes(dims);
    let to_kernel = axes.inverse();
    let k = to_kernel * (position - x);
    if k.abs().max_element() < RADIAL_REACH {
        return intensity * radial_average(k, to_kernel, RADIAL_DIRECTIONS);
    }
    let mut sum = 0.0f32;
    for (a, wa) in TENT_GAUSS {
        for (b, wb) in TENT_GAUSS {
            for (c, wc) in TENT_GAUSS {
                sum += wa * wb * wc / (position - x - axes * Vec3::new(a, b, c)).length_squared().max(1e-12);
            }
        }
    }
    intensity * sum
}

/// `∫ K/r² dV / ∫ K dV` for a light at `k` from a cell's centre in its kernel coordinates
/// (`to_kernel` maps world offsets there), in polar coordinates about the light: `r² dr dω` cancels `1/r²`, leaving `∫ dω ∫ K(L + rω) dr`,
/// the kernel's exact line integral along each of `n` of the light's rays (a Fibonacci sphere),
/// which is finite and smooth however near the light lies.
fn radial_average(k: Vec3, to_kernel: glam::Mat3, n: usize) -> f32 {
    let golden = core::f32::consts::PI * (3.0 - 5.0f32.sqrt());
    let sum: f32 = (0..n)
        .map(|i| {
            let z = 1.0 - (2 * i + 1) as f32 / n as f32;
            let (s, c) = (golden * i as f32).sin_cos();
            let w = Vec3::new(c, s, 0.0) * (1.0 - z * z).max(0.0).sqrt() + Vec3::Z * z;
            crate::kernel::tent3_line_integral(k, to_kernel * w, 0.0)
        })
        .sum();
    // `∫ K dV` is the cell's volume, `1 / |det to_kernel|`.
    4.0 * core::f32::consts::PI / n as f32 * sum * to_kernel.determinant().abs()
}

/// `∇ ln(Li·Ti)` of `light` at the voxel centre `x`, world units⁻¹, given the unit vector
/// `towards` the light and the extinction `ln Ti` falls by along it ([`lit_half_extinction`]).
/// A point light's `ln(I/r²)` falls by `2/r`. Across the light's rays [`across_light_slope`]
/// adds the change of the shadows of other cells. A point light within `near` (squared)
/// already gives the cell its kernel's mean `Li` ([`incident_over_kernel`]), so there only `Ti`
/// slopes.
fn source_slope(light: &crate::scene::Light, towards: Vec3, x: Vec3, extinction: f32, near: f32) -> Vec3 {
    let mut g = extinction * towards;
    if let crate::scene::Light::Point { position, .. } = *light {
        let r2 = (position - x).length_squared();
        if r2 >= near {
            g += 2.0 * towards / r2.sqrt();
        }
    }
    g
}

/// `∇ ln Ti` across the light's rays at a cell, world units⁻¹: the shadow other cells cast
/// changes across a lit cell wherever the medium in front of it thins sideways (the rim of a
/// dense blob, a hard edge seen side-on), and along the light [`source_slope`] already holds the
/// local rate. From `Ti` at the centre `t` and at the six face neighbours `around` (`[−x, +x,
/// −y, +y, −z, +z]`, NaN where empty): central differences of `ln Ti` per cell, one-sided
/// where a neighbour is empty, mapped to the world through the kernel map (`∂/∂k_i` is the
/// derivative along cell edge `a_i`), less the part along `towards`. Across the kernel `Ti`
/// cannot rise above 1, so the rise `Σ|g·a_i|` from the centre to the support's farthest
/// corner is capped at `−ln t`: a rim cell beside empty space otherwise extrapolates its inner
/// neighbour's difference into the thinner medium outside.
fn across_light_slope(t: f32, around: &[f32; 6], basis: &CellBasis, to_kernel: &glam::Mat3, towards: Vec3) -> Vec3 {
    let at_least = |t: f32| t.max(MIN_TRANSMITTANCE);
    let t = at_least(t);
    // One logarithm an axis, of the ratio.
    let per_cell = Vec3::from_array(std::array::from_fn(|i| match (around[2 * i], around[2 * i + 1]) {
        (lo, hi) if !lo.is_nan() && !hi.is_nan() => 0.5 * (at_least(hi) / at_least(lo)).ln(),
        (lo, _) if !lo.is_nan() => (t / at_least(lo)).ln(),
        (_, hi) if !hi.is_nan() => (at_least(hi) / t).ln(),
        _ => 0.0,
    }));
    let here = t.ln();
    let g = to_kernel.transpose() * per_cell;
    let across = g - g.dot(towards) * towards;
    let rise = basis.along_edges(across).abs().element_sum();
    if rise > -here { across * (-here / rise).max(0.0) } else { across }
}

/// Smallest on-screen cell, in pixels, whose splat takes the change of `Ti` across the light's
/// rays ([`across_light_slope`]). Narrower cells stack many to a pixel, where the box filter's
/// pixel already errs bright (docs/method.md §5) and the kernel's brighter mean source measured
/// worse: the 400-sphere cloud at 64×48 (cells 0.1–0.4 px) 27.8% with a constant source across
/// the rays, 33.8% with the term.
const ACROSS_MIN_FOOTPRINT_PX: f32 = 0.5;

/// [`across_light_slope`] is skipped where every light's `Ti` is within this of 0 or 1.
const ACROSS_MIN_TRANSMITTANCE: f32 = 1.0e-4;

/// Transmittances below this count as this in `ln Ti` (unorm16 records resolve 1.5·10⁻⁵).
const MIN_TRANSMITTANCE: f32 = 1.0e-6;

/// The extinction of a cell's six face neighbours, `γ·c(ρ)` (0 outside the grid), as
/// `[−x, +x, −y, +y, −z, +z]`: what [`lit_half_extinction`] reads the field from.
fn neighbour_extinction(
    v: &crate::scene::Volume,
    grid: &Grid,
    material: &crate::scene::Material,
    c: UVec3,
) -> [f32; 6] {
    let dims = grid.dims();
    let density = grid.density();
    let at = |d: glam::IVec3| {
        let n = c.as_ivec3() + d;
        if n.min_element() < 0 || n.cmpge(dims.as_ivec3()).any() {
            return 0.0;
        }
        material.gamma * material.attenuate(v.density_scale * density[grid.index(n.as_uvec3())])
    };
    [
        at(glam::IVec3::NEG_X),
        at(glam::IVec3::X),
        at(glam::IVec3::NEG_Y),
        at(glam::IVec3::Y),
        at(glam::IVec3::NEG_Z),
        at(glam::IVec3::Z),
    ]
}

/// The extinction by which `ln Ti` falls along the light across a cell (`d ln Ti / ds = −σ'`,
/// the model's definition of `Ti`): the field halfway from the centre to the kernel's edge
/// towards the light, `k` in kernel units (`|k|∞ = ½`), to first order in `k` from the
/// centre's extinction `centre` and its face neighbours' `faces` ([`neighbour_extinction`];
/// exact along an axis). Inside a medium that is the centre's; in a cell on a lit face the
/// field falls to zero across that half, so `Ti` at the kernel's lit edge is `exp(τ/2)` times
/// the centre's, not `exp(τ)`, and the centre's value would make the face too bright where it
/// is seen edge-on.
fn lit_half_extinction(k: Vec3, centre: f32, faces: &[f32; 6]) -> f32 {
    let side = |i: usize| if k[i] < 0.0 { faces[2 * i] } else { faces[2 * i + 1] };
    (centre + (0..3).map(|i| k[i].abs() * (side(i) - centre)).sum::<f32>()).max(0.0)
}

/// What shading one voxel reads.
struct Shading<'a> {
    scene: &'a Scene,
    light_scene: &'a Scene,
    lit: &'a LitScene,
    view: &'a View,
    /// Per grid of `scene`.
    occupancy: &'a [Arc<Occupancy>],
    /// Per volume.
    lookups: &'a [Lookup],
    /// Per volume, its cells' kernel maps.
    bases: &'a [CellBasis],
    part: SourcePart,
}

impl Shading<'_> {
    /// The splat of the rank-`rank` cell of volume `vi`, shaded for the view; `ti` is scratch
    /// for seven transmittances per light (the cell's and its six face neighbours').
    fn shade(&self, vi: usize, rank: usize, samples: &mut Vec<LightSample>, ti: &mut [f32]) -> Splat {
        let (scene, view) = (self.scene, self.view);
        let v = &scene.volumes[vi];
        let grid = scene.grid_of(v);
        let m = scene.material_of(v);
        let dims: UVec3 = grid.dims();
        let cell = self.occupancy[v.grid].cells()[rank];
        let c = cell_coords(dims, cell);
        let u = cell_centre(dims, c);
        let x = v.transform.to_world(u);
        let rho = v.density_scale * grid.density()[cell as usize];
        let ie = emission_at(m, grid, u);
        let omega_v = if view.orthographic { -view.forward } else { (view.position - x).normalize_or(-view.forward) };
        samples.clear();
        let near = (NEAR_LIGHT_CELLS * v.transform.cell_size(dims).max_element()).powi(2);
        let lights = scene.lights.len();
        let (ti, around) = ti.split_at_mut(lights);
        let basis = &self.bases[vi];
        let mut resolved = false;
        if self.lit.is_lit(vi) {
            self.transmittances(vi, rank, c, u, ti);
            // Fully lit (the rise is capped at 0) or in deep shadow (no share of `J`), the
            // shadow's change across the rays adds nothing.
            resolved = basis.min_edge()
                >= ACROSS_MIN_FOOTPRINT_PX * view.pixel_world_size((x - view.position).dot(view.forward))
                && ti.iter().any(|&t| (ACROSS_MIN_TRANSMITTANCE..1.0 - ACROSS_MIN_TRANSMITTANCE).contains(&t));
            if resolved {
                self.neighbour_transmittances(vi, rank, c, u, around);
            }
            samples.extend(scene.lights.iter().zip(ti.iter()).map(|(light, &t)| LightSample {
                towards: light.towards(x).0,
                radiance: incident_over_kernel(light, x, near, &v.transform, dims) * t,
            }));
        }
        let normal = if matches!(m.kind, crate::scene::MaterialKind::Phong { .. }) {
            v.transform.normal_to_world(grid.normal_local(u))
        } else {
            Vec3::ZERO
        };
        // `J` is linear in the ambient term, the emission and each light's sample: shaded one
        // light at a time, the lights' parts also weigh their slopes.
        let unlit = source(m, scene.ambient, ie, normal, omega_v, &[]);
        let mut j = match self.part {
            SourcePart::All => unlit,
            SourcePart::Emission => source(m, Vec3::ZERO, ie, normal, omega_v, &[]),
            SourcePart::Ambient => source(m, scene.ambient, Vec3::ZERO, normal, omega_v, &[]),
            SourcePart::Light(_) => Vec3::ZERO,
        };
        let mut total = luminance(unlit);
        let mut slope = Vec3::ZERO;
        let extinction = m.gamma * m.attenuate(rho);
        let to_kernel = basis.to_kernel_mat();
        let faces = if samples.is_empty() { [0.0; 6] } else { neighbour_extinction(v, grid, m, c) };
        for (l, (light, sample)) in scene.lights.iter().zip(samples.iter()).enumerate() {
            let jl = source(m, Vec3::ZERO, Vec3::ZERO, normal, omega_v, std::slice::from_ref(sample));
            if matches!(self.part, SourcePart::All) || self.part == SourcePart::Light(l) {
                j += jl;
            }
            let share = luminance(jl);
            total += share;
            let k = to_kernel * sample.towards;
            let reach = k.abs().max_element();
            let falls = if reach > 0.0 { lit_half_extinction(0.5 * k / reach, extinction, &faces) } else { extinction };
            slope += share * source_slope(light, sample.towards, x, falls, near);
            if resolved {
                let neighbours: [f32; 6] = std::array::from_fn(|n| around[n * lights + l]);
                slope += share * across_light_slope(ti[l], &neighbours, basis, &to_kernel, sample.towards);
            }
        }
        let (sigma, colour) = if m.absorbs() { (m.gamma * rho, j) } else { (0.0, m.gamma * rho * j) };
        // Per kernel unit along each cell edge.
        let slope = if total > 0.0 {
            let g = slope / total;
            pack_slope(basis.along_edges(g))
        } else {
            0
        };
        Splat { centre: x.to_array(), basis: vi as u32, sigma, colour: colour.to_array(), slope }
    }

    /// `Ti` of every light at the six face neighbours of the voxel of rank `rank` (coordinates
    /// `c`, unit-cube centre `u`) of volume `vi`, into `out` as `out[n·lights + l]` for neighbour
    /// `n` in the order `[−x, +x, −y, +y, −z, +z]`; NaN where the neighbour is empty or outside
    /// the grid. From the neighbours' records where the light pass ran on the drawn grid, else
    /// sampled by position at their centres.
    fn neighbour_transmittances(&self, vi: usize, rank: usize, c: UVec3, u: Vec3, out: &mut [f32]) {
        let v = &self.scene.volumes[vi];
        let grid = self.scene.grid_of(v);
        let dims = grid.dims();
        let lights = self.scene.lights.len();
        match self.lookups[vi] {
            Lookup::Same => {
                let ranks = self.occupancy[v.grid].face_neighbours(rank, c, dims);
                for (n, r) in ranks.iter().enumerate() {
                    for (l, t) in out[n * lights..(n + 1) * lights].iter_mut().enumerate() {
                        *t = r.map_or(f32::NAN, |r| self.lit.transmittance(vi, r, l));
                    }
                }
            }
            Lookup::Finer(_) | Lookup::ByPosition => {
                for n in 0..6 {
                    let step = glam::IVec3::AXES[n / 2] * if n % 2 == 0 { -1 } else { 1 };
                    let m = c.as_ivec3() + step;
                    let block = &mut out[n * lights..(n + 1) * lights];
                    if m.min_element() < 0
                        || m.cmpge(dims.as_ivec3()).any()
                        || grid.density()[grid.index(m.as_uvec3())] <= 0.0
                    {
                        block.fill(f32::NAN);
                    } else {
                        self.lit.sample_transmittances(
                            self.light_scene,
                            vi,
                            u + step.as_vec3() / dims.as_vec3(),
                            block,
                        );
                    }
                }
            }
        }
    }

    /// `Ti` of every light at the voxel of rank `rank`, coordinates `c` and unit-cube centre
    /// `u` of volume `vi`, from the light pass's level (module docs).
    fn transmittances(&self, vi: usize, rank: usize, c: UVec3, u: Vec3, ti: &mut [f32]) {
        match self.lookups[vi] {
            Lookup::Same => {
                for (l, t) in ti.iter_mut().enumerate() {
                    *t = self.lit.transmittance(vi, rank, l);
                }
            }
            Lookup::Finer(k) => {
                if !self.lit.average_transmittances(self.light_scene, vi, c << k, (c + 1) << k, ti) {
                    self.lit.sample_transmittances(self.light_scene, vi, u, ti);
                }
            }
            Lookup::ByPosition => self.lit.sample_transmittances(self.light_scene, vi, u, ti),
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::{Quat, UVec3, Vec3};

    use super::{
        NEAR_LIGHT_CELLS, RADIAL_DIRECTIONS, across_light_slope, gather_in_place, incident_over_kernel, radial_average,
    };
    use crate::scene::{Light, Transform};
    use crate::splat::CellBasis;

    /// The change of `ln Ti` across the light's rays: central differences of the neighbours
    /// (one-sided beside an empty one), less the part along the light, the rise to the
    /// support's corner capped at `−ln Ti`.
    #[test]
    fn the_shadow_across_the_rays_slopes_the_source() {
        let basis = CellBasis::from_cell_axes(glam::Mat3::from_diagonal(Vec3::splat(0.5)));
        let to_kernel = basis.to_kernel_mat();
        let up = Vec3::Y;
        let nan = f32::NAN;
        let g = across_light_slope(0.4, &[0.2, 0.8, 0.3, 0.5, nan, nan], &basis, &to_kernel, up);
        // Per cell ½·ln 4 along x, per world unit twice that; y is along the light.
        assert!((g - Vec3::new(4f32.ln(), 0.0, 0.0)).length() < 1e-5, "{g}");
        let g = across_light_slope(0.4, &[nan, 0.8, nan, nan, nan, nan], &basis, &to_kernel, up);
        assert!((g.x - 2.0 * 2f32.ln()).abs() < 1e-5, "one-sided: {g}");
        // Lit almost fully, the rise ½·|g.x| to the corner stops at −ln 0.9.
        let g = across_light_slope(0.9, &[0.2, 0.8, 0.3, 0.5, nan, nan], &basis, &to_kernel, up);
        assert!((0.5 * g.x + 0.9f32.ln()).abs() < 1e-5, "capped: {g}");
        assert_eq!(across_light_slope(1.0, &[0.2, 0.8, nan, nan, nan, nan], &basis, &to_kernel, up), Vec3::ZERO);
    }

    /// Near a point light the kernel-averaged `Li` is the tent³-weighted mean of `I/r²` (per axis
    /// a tent as the sum of two boxes, each a 24-point midpoint rule, as the reference), not the
    /// centre's value; beyond [`NEAR_LIGHT_CELLS`] it is the centre's.
    #[test]
    fn point_lights_near_a_cell_are_averaged_over_its_kernel() {
        // One cell, its edges rotated and unequal.
        let x = Vec3::new(0.3, -0.2, 0.5);
        let cells = Transform::centred(x, Vec3::new(0.1, 0.05, 0.08), Quat::from_rotation_y(0.4));
        let (dims, axes) = (UVec3::ONE, cells.cell_axes(UVec3::ONE));
        let near = (NEAR_LIGHT_CELLS * 0.1f32).powi(2);
        let n = 24;
        let box_nodes: Vec<f32> = (0..n).map(|k| (k as f32 + 0.5) / n as f32 - 0.5).collect();
        let tent: Vec<f32> = box_nodes.iter().flat_map(|a| box_nodes.iter().map(move |b| a + b)).collect();
        let midpoint = |offset: Vec3| {
            let mut sum = 0.0f64;
            for a in &tent {
                for b in &tent {
                    for c in &tent {
                        sum += 1.0 / f64::from((x + offset - (x + axes * Vec3::new(*a, *b, *c))).length_squared());
                    }
                }
            }
            sum / (tent.len() as f64).powi(3)
        };
        // Beside the support (the light's rays) and 6 cells away (the Gauss rule).
        for (offset, bound) in [(Vec3::new(0.13, 0.02, -0.05), 0.002), (Vec3::new(0.5, 0.1, 0.3), 0.001)] {
            let light = Light::Point { position: x + offset, intensity: Vec3::ONE };
            let exact = midpoint(offset);
            let averaged = f64::from(incident_over_kernel(&light, x, near, &cells, dims).x);
            let centre = f64::from(light.incident(x).x);
            println!("offset {offset}: averaged {averaged:.4}, exact {exact:.4}, centre {centre:.4}");
            assert!((averaged / exact - 1.0).abs() < bound, "{averaged} vs {exact}");
            assert!((centre / exact - 1.0).abs() > 2.0 * bound, "the centre's value would do: {centre} vs {exact}");
        }
        // Inside the support, where the midpoint rule does not hold, the light's rays converge
        // with their number.
        let inside = Vec3::new(0.02, 0.01, -0.01);
        let (k, to_kernel) = (axes.inverse() * inside, axes.inverse());
        let (coarse, fine) = (radial_average(k, to_kernel, RADIAL_DIRECTIONS), radial_average(k, to_kernel, 1 << 16));
        let centre = 1.0 / inside.length_squared();
        println!("light inside: averaged {coarse:.3} ({fine:.3} with 2^16 rays), centre {centre:.3}");
        assert!((coarse / fine - 1.0).abs() < 0.002 && (centre / fine - 1.0).abs() > 0.1, "{coarse} vs {fine}");
        let far = Light::Point { position: x + Vec3::X * 0.1 * NEAR_LIGHT_CELLS * 1.01, intensity: Vec3::ONE };
        assert_eq!(incident_over_kernel(&far, x, near, &cells, dims), far.incident(x));
    }

    #[test]
    fn gathering_in_place_applies_the_permutation() {
        let order = [3u32, 0, 4, 1, 2, 6, 5];
        let mut a: Vec<u32> = (10..17).collect();
        let mut o = order;
        gather_in_place(&mut a, &mut o);
        assert_eq!(a, order.map(|i| 10 + i));
        assert!(o.iter().all(|&i| i == u32::MAX));
        // Long cycles through many seeds, short ones through none, fixed points.
        let mut rng = crate::test_scenes::SplitMix64(0x5eed_0017);
        let n = 37 * super::SEED_STRIDE + 5;
        let mut order: Vec<u32> = (0..n as u32).collect();
        for i in (1..n).rev() {
            order.swap(i, (rng.unit() * (i + 1) as f32) as usize % (i + 1));
        }
        order[..64].sort_unstable();
        let expected: Vec<u64> = order.iter().map(|&i| u64::from(i) * 3).collect();
        let mut a: Vec<u64> = (0..n as u64).map(|i| i * 3).collect();
        let mut o = order.clone();
        gather_in_place(&mut a, &mut o);
        assert_eq!(a, expected);
        assert!(o.iter().all(|&i| i == u32::MAX));
    }
}
