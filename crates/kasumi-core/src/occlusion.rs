//! Occlusion culling: voxels behind layers that are already opaque from the eye are left out
//! of the splat stream.
//!
//! ## A conservative camera-space buffer of optical depth
//!
//! The view pass hands the sorted voxels to [`Occlusion::cull`] front to back. A coarse buffer
//! of texels `K × K` pixels ([`OcclusionSettings::texel_px`]) holds, per texel, a *lower bound*
//! of the optical depth from the eye along every pixel-centre ray through it (the compositor
//! evaluates each splat at pixel centres). A voxel whose pixel rectangle lies in texels that
//! all hold `τ ≥ −ln ε` is dropped.
//!
//! **Where the bound comes from.** Inside the dual cell between the centres of the eight cells
//! `c .. c + 1` the trilinear field is a convex combination of those eight cells, so it is at
//! least their minimum `ρmin`; the kernels of exactly those eight voxels make it up. So the
//! optical depth of a ray is at least `Σ γ·ρmin·ℓ` over the dual cells it crosses, `ℓ` the
//! chord. The chord through a convex box, as a function of the ray's image-plane position, is
//! concave on the box's projection (Brunn–Minkowski) and zero outside, so its minimum over the
//! pixel centres of a texel is the least of its values at the four corner pixel centres (taken
//! together with the centre one; exact for orthographic views, to first order in the texel's
//! angular size for perspective ones). Each dual cell adds `γ·ρmin·min ℓ` to each texel it
//! covers: a sum of per-cell minima is below the minimum of the sum, so a hole anywhere in a
//! texel keeps the texel's bound at what covers the hole.
//!
//! **Depth order.** A dual cell is added only once the voxel being tested starts (its kernel
//! support's nearest depth) behind the dual cell's farthest corner: then everything the bound
//! counts lies in front of the whole voxel, and its eight voxels are sorted before it, so the
//! compositor attenuates the voxel by at least the bound too. Cells whose splats are
//! box-filtered (narrower than [`crate::splat::MIN_FOOTPRINT_PX`]: the compositor spreads their
//! mass over the pixels their square reaches) and non-absorbing cells never occlude.
//!
//! **What culling drops.** At a pixel, let `s₀` be the front-most dropped voxel. Everything in
//! front of it is drawn as before; everything from `s₀` back is seen through `T(s₀) < ε`. So
//! the premultiplied radiance changes by at most `ε·Jmax` and alpha by at most `ε`, with
//! `Jmax` the largest source `J` (or, for emitters, `γ·ρ·Ie` integrated along the ray) behind
//! `s₀`: with `ε = 10⁻³` no pixel moves by more than 0.1% of the brightest thing hidden behind
//! it.
//!
//! **Cost and parallelism.** The pass runs on the sorted stream (sequential reads), after
//! the view pass's gather. The front-to-back dependency is per pixel only, so the buffer is cut
//! into horizontal bands, each with its own texel rows and its own queue of waiting blocks,
//! run in parallel: each band walks the whole stream, skips the voxels whose rectangle misses
//! its rows (one projection of four box corners, `crate::splat::box_pixel_bounds`), and a
//! voxel is kept when any band it touches sees it. Every argument above holds per pixel, and
//! each pixel lies in one band. A block is deposited only in the bands whose queues hold it,
//! which can only delay it (conservative). The dual blocks' minima are a dense array per
//! template and block size (`block_minima`), found from the voxel's centre. Measured against
//! what it saves in docs/lod.md §2.
//!
//! **Whole bricks, before shading.** The voxel walk needs the voxels shaded and sorted first,
//! and on an opaque medium seen from outside most of them are then dropped. So [`Occlusion::hide_bricks`] runs the same test on bricks of `2³`–`8³`
//! cells ([`Bricks`]) before the view pass shades anything. A brick's test uses the pixel
//! rectangle and the nearest depth of its voxels' kernel support; its occluder is its dual
//! block, the block of [`Bricks::edge_for`] cells starting at its first cell. Bricks are tested
//! in order of nearest depth, and a block is added once the brick being tested starts behind
//! the block's farthest corner, so everything said above holds with "voxel" read as "every
//! voxel of the brick": each voxel of a hidden brick would be dropped by the voxel test against
//! the same blocks. The bands run in parallel, each over every brick that reaches its rows; a
//! brick is hidden when no band keeps it. The voxels of visible bricks then go through the
//! voxel walk as before. Only volumes whose splats are not box-filtered and that absorb occlude,
//! so scenes of sub-pixel cells (a cloud seen whole) skip this step, and the voxel walk too: it
//! could drop nothing (the paper's merged cloud at 500×424, 8.1 M splats: 0.3 s of walk saved).
//!
//! Sources: Greene, Kass & Miller 1993, "Hierarchical Z-buffer visibility" (culling against
//! what is already drawn); Zhang et al. 1997, "Visibility culling using hierarchical occlusion
//! maps" (opacity rather than depth, and the conservative coarse buffer).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use glam::{Mat3, UVec3, Vec2, Vec3};
use rayon::prelude::*;

use crate::lit::Occupancy;
use crate::scene::{Aabb, Grid, Scene, View, Volume};
use crate::splat::{CellBasis, MIN_FOOTPRINT_PX, Splat, SplatStream, box_pixel_bounds};

/// Occlusion-culling settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionSettings {
    /// A voxel is dropped when the eye transmittance in front of it is below `epsilon` at
    /// every pixel it covers (the bound of the module docs: radiance changes by at most
    /// `epsilon` times the brightest source hidden).
    pub epsilon: f32,
    /// Edge of a buffer texel in pixels. One-pixel texels cull the most (docs/lod.md §2):
    /// a texel's bound is its thinnest pixel's.
    pub texel_px: u32,
}

impl Default for OcclusionSettings {
    fn default() -> Self {
        Self { epsilon: 1e-3, texel_px: 1 }
    }
}

/// A dual block waiting until the voxels being tested lie behind it.
#[derive(Clone, Copy, Debug)]
struct Pending {
    z_max: f32,
    volume: u32,
    lo: Vec3,
    size: Vec3,
    sigma: f32,
}

/// Per-volume constants of the culling pass.
#[derive(Clone, Copy, Debug)]
struct VolumeInfo {
    /// Depth extent of one cell's edge vectors along the view: `aᵢ·forward`.
    along: Vec3,
    /// Camera-space half-extents of a voxel's kernel support, and its cell's smallest edge.
    half: Vec3,
    min_edge: f32,
    /// True when the volume's splats are not box-filtered (cells of at least a pixel) and absorb.
    occludes: bool,
    /// True when they are not box-filtered ([`sharp`]).
    sharp: bool,
    /// World (relative to `translation`) to unit-cube coordinates.
    to_local: Mat3,
    translation: Vec3,
    dims: UVec3,
    /// Dual-block edge in cells ([`block_cells`]) and its minima in [`Occlusion::minima`].
    block: u32,
    minima: usize,
    /// `γ·density_scale`: block minima of density → extinction.
    sigma_scale: f32,
}

/// One horizontal band of the buffer: texel rows `rows`, their bounds, and its queue.
#[derive(Clone, Debug, Default)]
struct Band {
    rows: (u32, u32),
    tau: Vec<f32>,
    pending: VecDeque<Pending>,
}

/// The block minima of one template grid at one block edge (`block_minima`).
#[derive(Clone, Debug)]
struct BlockMinima {
    /// The template.
    grid: Arc<Grid>,
    /// Block edge in cells.
    block: u32,
    /// The minima, `x` fastest.
    minima: Arc<Vec<f32>>,
}

/// [`Probes`] once filled, read by every band.
#[derive(Clone, Copy)]
struct ProbeSlices<'a> {
    lo: &'a [u32],
    hi: &'a [u32],
    reach: &'a [u32],
}

/// What every band reads.
struct Shared<'a> {
    scene: &'a Scene,
    view: &'a View,
    k: u32,
    tw: u32,
    tau_eps: f32,
    rays: &'a [(Vec3, Vec3)],
    per_texel: usize,
    info: &'a [VolumeInfo],
    minima: &'a [BlockMinima],
}

/// Texel rectangle of a voxel that is off screen.
const OFF_SCREEN: u32 = u32::MAX;

/// Per voxel, front-to-back rank order, computed once in parallel for all bands: its texel
/// rectangle (`lo` = x0 | y0 << 16, `hi` = x1 | y1 << 16, inclusive; `lo` = [`OFF_SCREEN`]
/// when off screen) and the texel rows its rectangle or its dual block reach (`y0 | y1 << 16`).
struct Probes<'a> {
    lo: &'a mut [u32],
    hi: &'a mut [u32],
    reach: &'a mut [u32],
}

impl Probes<'_> {
    fn fill(self, view: &View, k: u32, info: &[VolumeInfo], splats: &[Splat]) {
        let n = splats.len();
        let chunk = 4096;
        self.lo
            .par_chunks_mut(chunk)
            .zip(self.hi.par_chunks_mut(chunk))
            .zip(self.reach.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(c, ((lo, hi), reach))| {
                for (j, ((lo, hi), reach)) in lo.iter_mut().zip(hi.iter_mut()).zip(reach.iter_mut()).enumerate() {
                    let s = &splats[n - 1 - (c * chunk + j)];
                    let info = &info[s.basis as usize];
                    let centre = Vec3::from(s.centre);
                    let Some(r) = box_pixel_bounds(view, centre, info.half, info.min_edge) else {
                        *lo = OFF_SCREEN;
                        continue;
                    };
                    let (x0, y0, x1, y1) = (r[0] / k, r[1] / k, (r[2] - 1) / k, (r[3] - 1) / k);
                    *lo = x0 | y0 << 16;
                    *hi = x1 | y1 << 16;
                    // A dual block reaches `block` cells past its voxel's centre.
                    let (mut ry0, mut ry1) = (y0, y1);
                    if info.occludes
                        && info.block > 1
                        && block_corner(info, centre).is_some()
                        && let Some(r) = box_pixel_bounds(
                            view,
                            centre,
                            info.half * info.block as f32,
                            info.min_edge * info.block as f32,
                        )
                    {
                        ry0 = ry0.min(r[1] / k);
                        ry1 = ry1.max((r[3] - 1) / k);
                    }
                    *reach = ry0 | ry1 << 16;
                }
            });
    }
}

/// One bit per voxel, set by whichever band sees it.
#[derive(Debug, Default)]
struct KeptBits(Vec<AtomicU64>);

impl Clone for KeptBits {
    fn clone(&self) -> Self {
        Self(self.0.iter().map(|b| AtomicU64::new(b.load(Ordering::Relaxed))).collect())
    }
}

/// Reusable state of the culling pass.
#[derive(Clone, Debug, Default)]
pub struct Occlusion {
    /// Per texel, its pixel-centre rays (origin, direction): the four corners, then the
    /// centre; one ray for one-pixel texels.
    rays: Vec<(Vec3, Vec3)>,
    per_texel: usize,
    bands: Vec<Band>,
    info: Vec<VolumeInfo>,
    /// Block minima per (template grid, block edge), kept between runs.
    minima: Vec<BlockMinima>,
    /// Kept bits, front-to-back rank order.
    kept: KeptBits,
    /// Voxels dropped by the latest [`Occlusion::cull`].
    pub culled: usize,
    /// [`Occlusion::hide_bricks`]' constants and block minima (a block per brick), and its
    /// answer: a flag per brick, volume `v`'s from `brick_start[v]`.
    brick_info: Vec<VolumeInfo>,
    brick_minima: Vec<BlockMinima>,
    hidden: Vec<bool>,
    brick_start: Vec<usize>,
}

/// The non-empty cells of a grid grouped by brick: what [`Occlusion::hide_bricks`] tests and
/// the view pass leaves out a brick at a time. Brick `b` holds cells `b·edge ..< (b + 1)·edge`
/// (`x` fastest over bricks), and its dual block is the culling pass's block of the same edge
/// at the same cell.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Bricks {
    edge: u32,
    /// Bricks per axis.
    count: UVec3,
    /// Per brick, its non-empty cells.
    cells: Vec<u32>,
    /// Per rank of the grid's [`Occupancy`] (the light pass's record number), its brick.
    brick: Vec<u32>,
}

impl Bricks {
    /// The bricks of `grid`, whose non-empty cells are `occupancy`: edge
    /// [`Bricks::edge_for`].
    #[must_use]
    pub fn of(grid: &Grid, occupancy: &Occupancy) -> Self {
        let dims = grid.dims();
        let edge = Self::edge_for(dims);
        let count = (dims + edge - 1) / edge;
        let shift = edge.trailing_zeros();
        let brick: Vec<u32> = occupancy
            .cells()
            .par_iter()
            .map(|&cell| {
                let b = crate::lit::cell_coords(dims, cell) >> shift;
                (b.z * count.y + b.y) * count.x + b.x
            })
            .collect();
        let mut cells = vec![0; (count.x * count.y * count.z) as usize];
        for &b in &brick {
            cells[b as usize] += 1;
        }
        Self { edge, count, cells, brick }
    }

    /// The brick edge in cells for a grid of `dims`: about an eighth of the longest axis, the
    /// power of two from 2 to 8 at or below it (a 16³ template has 512 bricks, its refined
    /// 33³ grid 729, a merged cloud of 374³ cells 47³).
    #[must_use]
    pub fn edge_for(dims: UVec3) -> u32 {
        let eighth = (dims.max_element() / 8).max(1);
        (1 << eighth.ilog2()).clamp(2, 8)
    }

    /// Number of bricks.
    #[must_use]
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True when the grid has no cells.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Per rank of the grid's occupancy, its brick.
    #[must_use]
    pub fn of_ranks(&self) -> &[u32] {
        &self.brick
    }

    /// The first cell of brick `b`.
    fn corner(&self, b: usize) -> UVec3 {
        let b = b as u32;
        UVec3::new(b % self.count.x, b / self.count.x % self.count.y, b / (self.count.x * self.count.y)) * self.edge
    }
}

/// The least chord of the rays `rays` (world origin and unit direction) through the box
/// `lo .. lo + size` of unit-cube coordinates `to_local · (x − translation)`; `origin` is the
/// rays' common origin in those coordinates (a perspective eye), if they share one.
fn min_chord(info: &VolumeInfo, origin: Option<Vec3>, rays: &[(Vec3, Vec3)], lo: Vec3, size: Vec3) -> f32 {
    let mut least = f32::INFINITY;
    for &(o, d) in rays {
        let o = origin.unwrap_or_else(|| info.to_local * (o - info.translation));
        let inv = (info.to_local * d).recip();
        let a = (lo - o) * inv;
        let b = (lo + size - o) * inv;
        let t0 = a.min(b).max_element().max(0.0);
        let t1 = a.max(b).min_element();
        least = least.min(t1 - t0);
        if least <= 0.0 {
            return 0.0;
        }
    }
    least
}

impl Occlusion {
    /// An empty pass; buffers grow on first use.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Drops from `stream` (back to front, as the view pass writes it) the splats hidden
    /// behind optical depth `−ln ε` at every pixel they cover; keeps the order of the rest.
    /// `scratch` holds three per-voxel words (grown as needed): the view pass lends its sort
    /// buffers, dead by then, so culling adds no scene-sized memory.
    pub fn cull(
        &mut self,
        scene: &Scene,
        view: &View,
        settings: &OcclusionSettings,
        stream: &mut SplatStream,
        scratch: [&mut Vec<u32>; 3],
    ) {
        let k = settings.texel_px.max(1);
        let (tw, th) = (view.width.div_ceil(k), view.height.div_ceil(k));
        self.culled = 0;
        if tw > u32::from(u16::MAX) || th > u32::from(u16::MAX) {
            // Texel coordinates are packed in 16 bits.
            return;
        }
        // Only occluding volumes raise the bound: without one (every cell box-filtered, as the
        // paper's merged cloud seen whole) the walk would keep every splat.
        if !scene.volumes.iter().zip(&stream.bases).any(|(v, b)| occludes(scene, view, v, b)) {
            return;
        }
        self.prepare_rays(view, k, tw, th);
        Self::prepare_volumes(&mut self.info, &mut self.minima, scene, view, &stream.bases, k, |_, b| b);
        let n = stream.splats.len();
        let [rect_lo, rect_hi, reach] = scratch;
        for v in [&mut *rect_lo, &mut *rect_hi, &mut *reach] {
            v.resize(n.max(v.len()), 0);
        }
        let probes = Probes { lo: &mut rect_lo[..n], hi: &mut rect_hi[..n], reach: &mut reach[..n] };
        probes.fill(view, k, &self.info, &stream.splats);
        let probes = ProbeSlices { lo: &rect_lo[..n], hi: &rect_hi[..n], reach: &reach[..n] };
        self.kept.0.clear();
        self.kept.0.resize_with(n.div_ceil(64), || AtomicU64::new(0));
        let bands = (4 * rayon::current_num_threads()).clamp(1, th.max(1) as usize) as u32;
        let rows = th.div_ceil(bands);
        self.bands.resize_with(bands as usize, Band::default);
        for (b, band) in self.bands.iter_mut().enumerate() {
            let r0 = (b as u32 * rows).min(th);
            band.rows = (r0, (r0 + rows).min(th));
            band.tau.clear();
            band.tau.resize(((band.rows.1 - band.rows.0) * tw) as usize, 0.0);
            band.pending.clear();
        }
        let shared = Shared {
            scene,
            view,
            k,
            tw,
            tau_eps: -settings.epsilon.max(f32::MIN_POSITIVE).ln(),
            rays: &self.rays,
            per_texel: self.per_texel,
            info: &self.info,
            minima: &self.minima,
        };
        let (splats, kept) = (&stream.splats, &self.kept.0);
        self.bands.par_iter_mut().enumerate().for_each(|(b, band)| band.walk(&shared, b == 0, splats, probes, kept));
        let before = stream.splats.len();
        let mut rank = n;
        stream.splats.retain(|_| {
            rank -= 1;
            kept[rank / 64].load(Ordering::Relaxed) & (1 << (rank % 64)) != 0
        });
        self.culled = before - stream.splats.len();
    }

    /// True when some volume among `candidates` (`bases` their cell bases) can hide others,
    /// so that [`Occlusion::hide_bricks`] may find something to hide.
    #[must_use]
    pub fn can_hide(scene: &Scene, view: &View, bases: &[CellBasis], candidates: &[bool]) -> bool {
        candidates.iter().zip(&scene.volumes).zip(bases).any(|((&c, v), basis)| c && occludes(scene, view, v, basis))
    }

    /// Marks the bricks ([`Bricks`]) of the volumes among `candidates` that are hidden
    /// whole: at every pixel the kernels of a brick's voxels can cover, the dual blocks of the
    /// bricks lying wholly in front of them already hold optical depth `−ln ε`. The view
    /// pass leaves their voxels unshaded. `bases` are the volumes' cell bases, `bricks` the
    /// bricks of each grid of `scene`. Returns one flag per brick, and per volume where its
    /// flags start (module docs, "Whole bricks, before shading").
    pub fn hide_bricks(
        &mut self,
        scene: &Scene,
        view: &View,
        settings: &OcclusionSettings,
        bases: &[CellBasis],
        candidates: &[bool],
        bricks: &[Arc<Bricks>],
    ) -> (&[bool], &[usize]) {
        self.brick_start.clear();
        let mut total = 0;
        for v in &scene.volumes {
            self.brick_start.push(total);
            total += bricks[v.grid].len();
        }
        self.hidden.clear();
        self.hidden.resize(total, false);
        let k = settings.texel_px.max(1);
        let (tw, th) = (view.width.div_ceil(k), view.height.div_ceil(k));
        if candidates.iter().all(|c| !c) {
            return (&self.hidden, &self.brick_start);
        }
        self.prepare_rays(view, k, tw, th);
        let edge = |g: &Grid, _| Bricks::edge_for(g.dims());
        Self::prepare_volumes(&mut self.brick_info, &mut self.brick_minima, scene, view, bases, k, edge);
        let sh = Shared {
            scene,
            view,
            k,
            tw,
            tau_eps: -settings.epsilon.max(f32::MIN_POSITIVE).ln(),
            rays: &self.rays,
            per_texel: self.per_texel,
            info: &self.brick_info,
            minima: &self.brick_minima,
        };
        let (mut tests, mut blocks) = brick_probes(&sh, candidates, bricks, &self.brick_start);
        tests.par_sort_unstable_by(|a, b| a.front.total_cmp(&b.front));
        blocks.par_sort_unstable_by(|a, b| a.pending.z_max.total_cmp(&b.pending.z_max));
        let kept: Vec<AtomicU64> = (0..total.div_ceil(64)).map(|_| AtomicU64::new(0)).collect();
        let bands = (4 * rayon::current_num_threads()).clamp(1, th as usize) as u32;
        let rows = th.div_ceil(bands);
        (0..bands).into_par_iter().for_each(|b| {
            let r0 = (b * rows).min(th);
            let mut band = Band { rows: (r0, (r0 + rows).min(th)), ..Band::default() };
            band.tau.resize(((band.rows.1 - band.rows.0) * tw) as usize, 0.0);
            band.walk_bricks(&sh, &tests, &blocks, &kept);
        });
        for t in &tests {
            let f = t.flag as usize;
            self.hidden[f] = kept[f / 64].load(Ordering::Relaxed) & (1 << (f % 64)) == 0;
        }
        (&self.hidden, &self.brick_start)
    }

    /// Per texel, the rays through its four corner pixel centres and its centre (the one
    /// pixel centre of a one-pixel texel); none for one-pixel texels of a perspective view,
    /// which compute their rays as they go.
    fn prepare_rays(&mut self, view: &View, k: u32, tw: u32, th: u32) {
        self.rays.clear();
        if k == 1 && !view.orthographic {
            self.per_texel = 1;
            return;
        }
        if k == 1 {
            self.per_texel = 1;
            for y in 0..view.height {
                for x in 0..view.width {
                    let r = view.ray(Vec2::new(x as f32 + 0.5, y as f32 + 0.5));
                    self.rays.push((r.origin, r.dir));
                }
            }
            return;
        }
        self.per_texel = 5;
        for ty in 0..th {
            for tx in 0..tw {
                let (x0, y0) = ((tx * k) as f32 + 0.5, (ty * k) as f32 + 0.5);
                let x1 = ((tx + 1) * k).min(view.width) as f32 - 0.5;
                let y1 = ((ty + 1) * k).min(view.height) as f32 - 0.5;
                for p in [(x0, y0), (x1, y0), (x0, y1), (x1, y1), (0.5 * (x0 + x1), 0.5 * (y0 + y1))] {
                    let r = view.ray(Vec2::new(p.0, p.1));
                    self.rays.push((r.origin, r.dir));
                }
            }
        }
    }

    /// Per volume its constants, a block size from its cells' size on screen at its centre
    /// (`block(grid, that size)` cells), and the block minima of its template at that size,
    /// taken from `cache` or computed; `cache` is left holding the minima in use.
    fn prepare_volumes(
        info: &mut Vec<VolumeInfo>,
        cache: &mut Vec<BlockMinima>,
        scene: &Scene,
        view: &View,
        bases: &[CellBasis],
        k: u32,
        block: impl Fn(&Grid, u32) -> u32,
    ) {
        let mut minima = Vec::new();
        info.clear();
        for (v, basis) in scene.volumes.iter().zip(bases) {
            let g = &scene.grids[v.grid];
            let dims = g.dims();
            let centre = v.transform.to_world(Vec3::splat(0.5));
            let z = (centre - view.position).dot(view.forward);
            let px = basis.min_edge() / view.pixel_world_size(z).max(f32::MIN_POSITIVE);
            let block = block(g, block_cells(px, k));
            let slot = match minima.iter().position(|m: &BlockMinima| m.block == block && Arc::ptr_eq(&m.grid, g)) {
                Some(j) => j,
                None => {
                    let found = cache.iter().find(|m| m.block == block && Arc::ptr_eq(&m.grid, g));
                    let d = found.map_or_else(|| Arc::new(block_minima(g, block)), |m| m.minima.clone());
                    minima.push(BlockMinima { grid: g.clone(), block, minima: d });
                    minima.len() - 1
                }
            };
            let m = scene.material_of(v);
            let lin = v.transform.linear();
            let cell = v.transform.cell_axes(dims);
            let axes = [cell.col(0), cell.col(1), cell.col(2)];
            let sharp = sharp(view, v, basis);
            let occludes = m.absorbs() && sharp;
            info.push(VolumeInfo {
                along: Vec3::from(axes.map(|a| a.dot(view.forward))),
                half: basis.view_half_extent(view),
                min_edge: basis.min_edge(),
                occludes,
                sharp,
                to_local: lin.inverse(),
                translation: v.transform.translation,
                dims,
                block,
                minima: slot,
                sigma_scale: m.gamma * v.density_scale,
            });
        }
        *cache = minima;
    }
}

/// A brick of [`Occlusion::hide_bricks`] to test: the nearest depth of its voxels' kernel
/// support, its flag, and the inclusive texel rectangle that support can cover.
#[derive(Clone, Copy, Debug)]
struct BrickTest {
    front: f32,
    flag: u32,
    rect: [u32; 4],
}

/// A brick's dual block with its corners' pixel bounds.
#[derive(Clone, Copy, Debug)]
struct BrickBlock {
    pending: Pending,
    lo: Vec2,
    hi: Vec2,
}

/// Per non-empty brick of the candidate volumes (in parallel), its test and, where it
/// occludes, its dual block. A brick whose support reaches behind a perspective eye or lies
/// off screen is not tested (it is drawn).
fn brick_probes(
    sh: &Shared,
    candidates: &[bool],
    bricks: &[Arc<Bricks>],
    brick_start: &[usize],
) -> (Vec<BrickTest>, Vec<BrickBlock>) {
    let view = sh.view;
    let (w, h) = (view.width as f32, view.height as f32);
    let per_volume: Vec<(Vec<BrickTest>, Vec<BrickBlock>)> = (0..candidates.len())
        .into_par_iter()
        .filter(|&i| candidates[i])
        .map(|i| {
            let v = &sh.scene.volumes[i];
            let info = &sh.info[i];
            // Pixel `x` is drawn when its centre `x + ½` can lie in the support; box-filtered
            // splats reach `2·MIN_FOOTPRINT_PX` around their centre and √2 times their
            // support's projection (`box_pixel_bounds`), here over a cell's reach at the brick's
            // nearest depth.
            let spread = (std::f32::consts::SQRT_2 - 1.0) * info.half.x.max(info.half.y);
            let b = &bricks[v.grid];
            let n = info.dims.as_vec3();
            let (mut tests, mut blocks) = (Vec::new(), Vec::new());
            for j in (0..b.len()).filter(|&j| b.cells[j] > 0) {
                let c = b.corner(j);
                let cf = c.as_vec3();
                let support = Aabb::new((cf - 0.5) / n, ((cf + b.edge as f32).min(n) + 0.5) / n);
                let (mut lo, mut hi, mut front) =
                    (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY), f32::INFINITY);
                let mut behind = false;
                for corner in support.corners() {
                    match view.project(v.transform.to_world(corner)) {
                        Some((q, z)) => (lo, hi, front) = (lo.min(q), hi.max(q), front.min(z)),
                        None => behind = true,
                    }
                }
                let grow = if info.sharp {
                    0.5
                } else {
                    0.5 + 2.0 * MIN_FOOTPRINT_PX + spread / view.pixel_world_size(front).max(f32::MIN_POSITIVE)
                };
                if behind || hi.x + grow < 0.0 || hi.y + grow < 0.0 || lo.x - grow > w || lo.y - grow > h {
                    continue;
                }
                let k = sh.k;
                let (x0, y0) = ((lo.x - grow).clamp(0.0, w - 1.0) as u32, (lo.y - grow).clamp(0.0, h - 1.0) as u32);
                let (x1, y1) = ((hi.x + grow).clamp(0.0, w - 1.0) as u32, (hi.y + grow).clamp(0.0, h - 1.0) as u32);
                let flag = (brick_start[i] + j) as u32;
                tests.push(BrickTest { front, flag, rect: [x0 / k, y0 / k, x1 / k, y1 / k] });
                if info.occludes
                    && let Some(p) = dual_block(sh, i as u32, info, c)
                    && let Some((lo, hi)) = projected(sh, &p)
                {
                    blocks.push(BrickBlock { pending: p, lo, hi });
                }
            }
            (tests, blocks)
        })
        .collect();
    let tests = per_volume.iter().flat_map(|(t, _)| t.iter().copied()).collect();
    let blocks = per_volume.iter().flat_map(|(_, b)| b.iter().copied()).collect();
    (tests, blocks)
}

impl Band {
    /// [`Occlusion::hide_bricks`] in this band's rows: `tests` by nearest depth, `blocks` by
    /// farthest; a block is deposited once the brick being tested starts behind it. Sets the
    /// kept bit of every brick this band does not hide.
    fn walk_bricks(&mut self, sh: &Shared, tests: &[BrickTest], blocks: &[BrickBlock], kept: &[AtomicU64]) {
        let (r0, r1) = self.rows;
        if r0 >= r1 {
            return;
        }
        let k = sh.k as f32;
        let (row_lo, row_hi) = (r0 as f32 * k - 0.5, r1 as f32 * k + 0.5);
        let mut next = 0;
        for t in tests {
            let [x0, y0, x1, y1] = t.rect;
            let (y0, y1) = (y0.max(r0), y1.min(r1 - 1));
            if y0 > y1 {
                continue;
            }
            while let Some(b) = blocks.get(next).filter(|b| b.pending.z_max < t.front) {
                if b.hi.y >= row_lo && b.lo.y <= row_hi {
                    self.deposit_projected(sh, &b.pending, b.lo, b.hi);
                }
                next += 1;
            }
            let tw = sh.tw as usize;
            let (x0, x1) = (x0 as usize, x1 as usize);
            let hidden = (y0..=y1).all(|ty| {
                let row = (ty - r0) as usize * tw;
                all_at_least(&self.tau[row + x0..=row + x1], sh.tau_eps)
            });
            if !hidden {
                let f = t.flag as usize;
                kept[f / 64].fetch_or(1 << (f % 64), Ordering::Relaxed);
            }
        }
    }
}

impl Band {
    /// Walks the whole stream front to back and sets the kept bit of every voxel that this
    /// band's rows do not hide (and, in band 0, of voxels off screen).
    fn walk(&mut self, sh: &Shared, first: bool, splats: &[Splat], probes: ProbeSlices<'_>, kept: &[AtomicU64]) {
        let (r0, r1) = self.rows;
        if r0 >= r1 {
            return;
        }
        let view = sh.view;
        let n = splats.len();
        let ProbeSlices { lo, hi, reach } = probes;
        for rank in 0..n {
            if lo[rank] == OFF_SCREEN {
                if first {
                    kept[rank / 64].fetch_or(1 << (rank % 64), Ordering::Relaxed);
                }
                continue;
            }
            if reach[rank] & 0xffff >= r1 || reach[rank] >> 16 < r0 {
                continue;
            }
            let s = &splats[n - 1 - rank];
            let info = &sh.info[s.basis as usize];
            let centre = Vec3::from(s.centre);
            let (ty0, ty1) = ((lo[rank] >> 16).max(r0), (hi[rank] >> 16).min(r1 - 1));
            if ty0 > ty1 {
                // Only its block reaches this band.
                if let Some(c) = block_corner(info, centre) {
                    self.push_block(sh, s.basis, info, c);
                }
                continue;
            }
            let front = (centre - view.position).dot(view.forward) - info.half.z;
            while let Some(&p) = self.pending.front() {
                if p.z_max >= front {
                    break;
                }
                self.pending.pop_front();
                self.deposit(sh, p);
            }
            let (tx0, tx1) = ((lo[rank] & 0xffff) as usize, (hi[rank] & 0xffff) as usize);
            let tw = sh.tw as usize;
            let hidden = (ty0..=ty1).all(|ty| {
                let row = (ty - r0) as usize * tw;
                all_at_least(&self.tau[row + tx0..=row + tx1], sh.tau_eps)
            });
            if !hidden {
                kept[rank / 64].fetch_or(1 << (rank % 64), Ordering::Relaxed);
            }
            // Hidden here or not, the voxel's block counts: a voxel dropped everywhere covers
            // only pixels already past the bound (so its block is never needed there), and
            // one kept by another band is drawn.
            if info.occludes
                && let Some(c) = block_corner(info, centre)
            {
                self.push_block(sh, s.basis, info, c);
            }
        }
    }

    /// Queues the dual block starting at cell `c` of `volume`, unless its least density is 0.
    fn push_block(&mut self, sh: &Shared, volume: u32, info: &VolumeInfo, c: UVec3) {
        if let Some(p) = dual_block(sh, volume, info, c) {
            self.pending.push_back(p);
        }
    }

    /// Adds dual block `p`'s `σ·min chord` to every texel of this band whose pixel centres
    /// lie inside its projected bounds.
    fn deposit(&mut self, sh: &Shared, p: Pending) {
        if let Some((lo, hi)) = projected(sh, &p) {
            self.deposit_projected(sh, &p, lo, hi);
        }
    }

    /// [`Band::deposit`] of a block whose corners project into pixels `lo ..= hi`.
    fn deposit_projected(&mut self, sh: &Shared, p: &Pending, lo: Vec2, hi: Vec2) {
        let info = &sh.info[p.volume as usize];
        // Texel t's pixel centres span [t·k + ½, (t + 1)·k − ½].
        let k = sh.k as f32;
        let (r0, r1) = self.rows;
        let first = ((lo - 0.5) / k).ceil().max(Vec2::new(0.0, r0 as f32));
        let last = ((hi + 0.5) / k - 1.0).floor().min(Vec2::new(sh.tw as f32 - 1.0, r1 as f32 - 1.0));
        if first.x > last.x || first.y > last.y {
            return;
        }
        let origin = (!sh.view.orthographic).then(|| info.to_local * (sh.view.position - info.translation));
        if let (Some(o), 1) = (origin, sh.per_texel) {
            self.deposit_pixels(sh, info, o, p, (first.as_uvec2(), last.as_uvec2()));
            return;
        }
        for ty in first.y as u32..=last.y as u32 {
            for tx in first.x as u32..=last.x as u32 {
                let bound = &mut self.tau[((ty - r0) * sh.tw + tx) as usize];
                // A texel past the bound stays past it: skip its slab tests.
                if *bound < sh.tau_eps {
                    let t = (ty * sh.tw + tx) as usize;
                    let rays = &sh.rays[sh.per_texel * t..sh.per_texel * (t + 1)];
                    *bound += p.sigma * min_chord(info, origin, rays, p.lo, p.size);
                }
            }
        }
    }
}

impl Band {
    /// [`Band::deposit`] for one-pixel texels of a perspective view: the pixel-centre rays
    /// share the eye `o` (unit-cube coordinates), and their unnormalised directions
    /// `forward + sx·right + sy·up` are affine in the pixel, so a block's slab test per pixel
    /// is a few multiply-adds; `√(1 + sx² + sy²)` turns the parameter into world length.
    fn deposit_pixels(
        &mut self,
        sh: &Shared,
        info: &VolumeInfo,
        o: Vec3,
        p: &Pending,
        texels: (glam::UVec2, glam::UVec2),
    ) {
        let view = sh.view;
        let (first, last) = texels;
        let (w, h) = (view.width as f32, view.height as f32);
        let (ax, ay) = (2.0 * view.half_extent * view.aspect() / w, 2.0 * view.half_extent / h);
        let (bx, by) = (0.5 * ax - view.half_extent * view.aspect(), view.half_extent - 0.5 * ay);
        let (lf, lr, lu) = (info.to_local * view.forward, info.to_local * view.right, info.to_local * view.up);
        let (near, far) = (p.lo - o, p.lo + p.size - o);
        let r0 = self.rows.0;
        for ty in first.y..=last.y {
            let sy = by - ty as f32 * ay;
            let row_dir = lf + sy * lu;
            let row = ((ty - r0) * sh.tw) as usize;
            for tx in first.x..=last.x {
                let bound = &mut self.tau[row + tx as usize];
                // A texel past the bound stays past it: skip its slab test.
                if *bound >= sh.tau_eps {
                    continue;
                }
                let sx = bx + tx as f32 * ax;
                let inv = (row_dir + sx * lr).recip();
                let (a, b) = (near * inv, far * inv);
                let t0 = a.min(b).max_element().max(0.0);
                let t1 = a.max(b).min_element();
                if t1 > t0 {
                    *bound += p.sigma * (t1 - t0) * (1.0 + sx * sx + sy * sy).sqrt();
                }
            }
        }
    }
}

/// True when volume `v`, of cell basis `basis`, can hide what lies behind it: it absorbs and
/// its splats are [`sharp`].
fn occludes(scene: &Scene, view: &View, v: &Volume, basis: &CellBasis) -> bool {
    scene.material_of(v).absorbs() && sharp(view, v, basis)
}

/// True when volume `v` lies in front of a perspective eye and its splats are not box-filtered:
/// their cells are at least [`MIN_FOOTPRINT_PX`] even at its far side.
fn sharp(view: &View, v: &Volume, basis: &CellBasis) -> bool {
    let z = (v.transform.to_world(Vec3::splat(0.5)) - view.position).dot(view.forward);
    (view.orthographic || z > 0.0)
        && basis.min_edge() >= MIN_FOOTPRINT_PX * view.pixel_world_size(z + 0.5 * v.transform.scale.length())
}

/// The pixel bounds of block `p`'s corners; `None` when one lies behind a perspective eye.
fn projected(sh: &Shared, p: &Pending) -> Option<(Vec2, Vec2)> {
    let v = &sh.scene.volumes[p.volume as usize];
    let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
    for c in Aabb::new(p.lo, p.lo + p.size).corners() {
        let (q, _) = sh.view.project(v.transform.to_world(c))?;
        lo = lo.min(q);
        hi = hi.max(q);
    }
    Some((lo, hi))
}

/// The dual block starting at cell `c` of `volume`, unless its least density is 0.
fn dual_block(sh: &Shared, volume: u32, info: &VolumeInfo, c: UVec3) -> Option<Pending> {
    let dims = info.dims;
    let nb = (dims + info.block - 1) / info.block;
    let b = c / info.block;
    let sigma = info.sigma_scale * sh.minima[info.minima].minima[((b.z * nb.y + b.y) * nb.x + b.x) as usize];
    if sigma <= 0.0 {
        return None;
    }
    let cells = ((c + info.block).min(dims - 1) - c).as_vec3();
    let lo = crate::scene::volume::cell_centre(dims, c);
    let v = &sh.scene.volumes[volume as usize];
    let z_max = (v.transform.to_world(lo) - sh.view.position).dot(sh.view.forward)
        + (info.along * cells).max(Vec3::ZERO).element_sum();
    Some(Pending { z_max, volume, lo, size: cells / dims.as_vec3(), sigma })
}

/// True when every bound of `row` is at least `tau`: eight at a time without an early exit
/// inside a group (which vectorises), since most voxels tested behind an opaque layer pass
/// every texel.
fn all_at_least(row: &[f32], tau: f32) -> bool {
    let mut groups = row.chunks_exact(8);
    groups.by_ref().all(|g| g.iter().fold(true, |ok, &t| ok & (t >= tau)))
        && groups.remainder().iter().all(|&t| t >= tau)
}

/// The cell of the voxel at world `centre`, when it starts a dual block (its coordinates are
/// multiples of the block edge).
fn block_corner(info: &VolumeInfo, centre: Vec3) -> Option<UVec3> {
    let u = info.to_local * (centre - info.translation) * info.dims.as_vec3() - 0.5;
    let c = u.round().max(Vec3::ZERO).as_uvec3().min(info.dims - 1);
    (c % info.block == UVec3::ZERO).then_some(c)
}

/// Per block `b` of `block` cells (x fastest over `⌈dims / block⌉` blocks), the least density
/// of the cells `b·block ..= b·block + block` (clipped to the grid): a lower bound of the
/// trilinear field in the box between their centres; 0 for blocks without extent on some axis.
#[must_use]
pub(crate) fn block_minima(grid: &Grid, block: u32) -> Vec<f32> {
    let dims = grid.dims();
    let d = grid.density();
    let block = block.max(1);
    let nb = (dims + block - 1) / block;
    let mut out = vec![0.0; (nb.x * nb.y * nb.z) as usize];
    out.par_chunks_mut((nb.x * nb.y) as usize).enumerate().for_each(|(bz, slab)| {
        for (j, m) in slab.iter_mut().enumerate() {
            let c = UVec3::new(j as u32 % nb.x, j as u32 / nb.x, bz as u32) * block;
            let end = (c + block).min(dims - 1);
            if end.cmple(c).any() {
                continue;
            }
            let mut least = f32::INFINITY;
            for z in c.z..=end.z {
                for y in c.y..=end.y {
                    let row = grid.index(UVec3::new(c.x, y, z));
                    least = d[row..=row + (end.x - c.x) as usize].iter().fold(least, |a, &v| a.min(v));
                }
            }
            *m = least;
        }
    });
    out
}

/// The dual-block edge (cells, a power of two ≤ 16) for a volume whose cells are `cell_px`
/// pixels: blocks of at least two texels, so that they cover whole texels.
#[must_use]
pub(crate) fn block_cells(cell_px: f32, texel_px: u32) -> u32 {
    let want = (2.0 * texel_px as f32 / cell_px.max(1e-6)).ceil();
    if want <= 1.0 { 1 } else { (want as u32).next_power_of_two().min(16) }
}

#[cfg(test)]
mod tests {
    use glam::{UVec3, Vec3};

    use super::Bricks;
    use crate::lit::{Occupancy, cell_coords};
    use crate::scene::Grid;

    /// Every non-empty cell lies in exactly one brick, the one whose cells contain it, for
    /// grid sizes that bricks divide and sizes they do not.
    #[test]
    fn bricks_hold_every_non_empty_cell_once() {
        for dims in [UVec3::new(16, 16, 16), UVec3::new(33, 20, 7), UVec3::new(5, 64, 9)] {
            // Empty on a sphere shell and a slab, so bricks are full, partly full and empty.
            let grid = Grid::from_fn(dims, |u: Vec3| {
                let r = (u - 0.5).length();
                if (0.3..0.35).contains(&r) || u.y > 0.8 { 0.0 } else { 1.0 + u.x }
            })
            .unwrap();
            let occupancy = Occupancy::of(&grid);
            let bricks = Bricks::of(&grid, &occupancy);
            let edge = Bricks::edge_for(dims);
            assert!(edge.is_power_of_two() && (2..=8).contains(&edge));
            let mut cells = vec![0u32; bricks.len()];
            for (&cell, &b) in occupancy.cells().iter().zip(bricks.of_ranks()) {
                let (c, first) = (cell_coords(dims, cell), bricks.corner(b as usize));
                assert!(first.cmple(c).all() && c.cmplt(first + edge).all(), "{dims}: cell {c} in brick at {first}");
                cells[b as usize] += 1;
            }
            assert_eq!(cells, bricks.cells, "{dims}");
            assert_eq!(cells.iter().sum::<u32>() as usize, occupancy.len());
            let full = |b: usize| {
                let first = bricks.corner(b);
                ((first + edge).min(dims) - first).element_product()
            };
            assert!(cells.contains(&0) && (0..cells.len()).any(|b| cells[b] == full(b)), "{dims}: {cells:?}");
        }
    }
}
