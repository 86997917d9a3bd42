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
//! compositor attenuates the voxel by at least the bound too. Cells whose splats are dilated
//! (smaller than [`crate::splat::MIN_FOOTPRINT_PX`]: the compositor spreads their mass over a
//! pixel) and non-absorbing cells never occlude.
//!
//! **What culling drops.** At a pixel, let `s₀` be the front-most dropped voxel. Everything in
//! front of it is drawn as before; everything from `s₀` back is seen through `T(s₀) < ε`. So
//! the premultiplied radiance changes by at most `ε·Jmax` and alpha by at most `ε`, with
//! `Jmax` the largest source `J` (or, for emitters, `γ·ρ·Ie` integrated along the ray) behind
//! `s₀`: with `ε = 10⁻³` no pixel moves by more than 0.1% of the brightest thing hidden behind
//! it.
//!
//! **Cost.** One pass over the kept voxels, single-threaded (it is a front-to-back
//! dependency), a pixel rectangle per voxel and five slab tests per covered texel per dual
//! cell; measured against what it saves in docs/lod.md §2.
//!
//! Sources: Greene, Kass & Miller 1993, "Hierarchical Z-buffer visibility" (culling against
//! what is already drawn); Zhang et al. 1997, "Visibility culling using hierarchical occlusion
//! maps" (opacity rather than depth, and the conservative coarse buffer).

use std::collections::VecDeque;

use glam::{Mat3, Vec2, Vec3};

use crate::scene::{Scene, View, Volume};
use crate::splat::{MIN_FOOTPRINT_PX, SplatFrame, splat_pixel_bounds};

/// Occlusion-culling settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionSettings {
    /// A voxel is dropped when the eye transmittance in front of it is below `epsilon` at
    /// every pixel it covers (the bound of the module docs: radiance changes by at most
    /// `epsilon` times the brightest source hidden).
    pub epsilon: f32,
    /// Edge of a buffer texel in pixels.
    pub texel_px: u32,
}

impl Default for OcclusionSettings {
    fn default() -> Self {
        Self { epsilon: 1e-3, texel_px: 4 }
    }
}

/// What one voxel is to the culling pass.
#[derive(Clone, Copy, Debug)]
pub struct Candidate {
    /// The voxel's volume.
    pub volume: u32,
    /// World centre.
    pub centre: Vec3,
    /// Unit-cube corner of the dual block it starts (its own centre).
    pub dual_lo: Vec3,
    /// Unit-cube size of that block (the distance to the centre of its far cell).
    pub dual_size: Vec3,
    /// `γ·ρmin` over the block's cells ([`dual_minima`]); 0 when it cannot occlude.
    pub sigma_min: f32,
}

/// A dual cell waiting until the voxels being tested lie behind it.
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
    /// Depth extent of a voxel's kernel support in front of its centre.
    support_depth: f32,
    /// True when the volume's splats are not dilated (cells of at least a pixel).
    occludes: bool,
    /// World (relative to the translation) to unit-cube coordinates.
    to_local: Mat3,
}

/// Reusable state of the culling pass.
#[derive(Clone, Debug, Default)]
pub struct Occlusion {
    tau: Vec<f32>,
    /// Per texel, its pixel-centre rays (origin, direction): the four corners, then the
    /// centre; one ray for one-pixel texels.
    rays: Vec<(Vec3, Vec3)>,
    /// Rays per texel in `rays`.
    per_texel: usize,
    /// Dual blocks in the order their voxels were kept (nearest centre first). A block leaves
    /// only when it is ready and all before it have left: a block of a deeper-reaching
    /// volume may hold back the next ones a little, which only delays their deposit
    /// (conservative), and keeps the queue O(1) per voxel.
    pending: VecDeque<Pending>,
    info: Vec<VolumeInfo>,
    /// Voxels dropped by the latest [`Occlusion::cull`].
    pub culled: usize,
}

/// The least chord of the rays `rays` (world origin and unit direction) through the box
/// `lo .. lo + size` of unit-cube coordinates `to_local · (x − translation)`.
fn min_chord(to_local: &Mat3, translation: Vec3, rays: &[(Vec3, Vec3)], lo: Vec3, size: Vec3) -> f32 {
    let mut least = f32::INFINITY;
    for &(o, d) in rays {
        let (o, d) = (*to_local * (o - translation), *to_local * d);
        let inv = d.recip();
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

    /// Walks `candidates` front to back (nearest first) and returns, per candidate, whether it
    /// is kept. `frames` are the volumes' cell frames (as in the splat stream).
    pub fn cull(
        &mut self,
        scene: &Scene,
        view: &View,
        frames: &[SplatFrame],
        settings: &OcclusionSettings,
        candidates: impl Iterator<Item = Candidate>,
        keep: &mut Vec<bool>,
    ) {
        let k = settings.texel_px.max(1);
        let (tw, th) = (view.width.div_ceil(k), view.height.div_ceil(k));
        self.tau.clear();
        self.tau.resize((tw * th) as usize, 0.0);
        self.prepare_rays(view, k, tw, th);
        self.info.clear();
        self.info.extend(scene.volumes.iter().zip(frames).map(|(v, f)| volume_info(scene, v, f, view)));
        self.pending.clear();
        self.culled = 0;
        keep.clear();
        let tau_eps = -settings.epsilon.max(f32::MIN_POSITIVE).ln();
        for c in candidates {
            let info = self.info[c.volume as usize];
            let z = (c.centre - view.position).dot(view.forward);
            let front = z - info.support_depth;
            while let Some(&p) = self.pending.front() {
                if p.z_max >= front {
                    break;
                }
                self.pending.pop_front();
                self.deposit(scene, view, k, tw, th, p);
            }
            let splat =
                crate::splat::Splat { centre: c.centre.to_array(), frame: c.volume, sigma: 0.0, colour: [0.0; 3] };
            let hidden = splat_pixel_bounds(view, &frames[c.volume as usize], &splat).is_some_and(|r| {
                let (x0, y0, x1, y1) = (r[0] / k, r[1] / k, (r[2] - 1) / k, (r[3] - 1) / k);
                (y0..=y1).all(|ty| (x0..=x1).all(|tx| self.tau[(ty * tw + tx) as usize] >= tau_eps))
            });
            keep.push(!hidden);
            if hidden {
                self.culled += 1;
                continue;
            }
            if info.occludes && c.sigma_min > 0.0 {
                let v = &scene.volumes[c.volume as usize];
                let lo_world = v.transform.to_world(c.dual_lo);
                let cells = c.dual_size * scene.grid_of(v).dims().as_vec3();
                let z_max =
                    (lo_world - view.position).dot(view.forward) + (info.along * cells).max(Vec3::ZERO).element_sum();
                let p = Pending { z_max, volume: c.volume, lo: c.dual_lo, size: c.dual_size, sigma: c.sigma_min };
                self.pending.push_back(p);
            }
        }
    }

    /// Per texel, the rays through its four corner pixel centres and its centre (the one
    /// pixel centre of a one-pixel texel).
    fn prepare_rays(&mut self, view: &View, k: u32, tw: u32, th: u32) {
        self.rays.clear();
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

    /// Adds dual cell `p`'s `σ·min chord` to every texel whose pixel centres lie inside its
    /// projected bounds.
    fn deposit(&mut self, scene: &Scene, view: &View, k: u32, tw: u32, th: u32, p: Pending) {
        let v = &scene.volumes[p.volume as usize];
        let info = self.info[p.volume as usize];
        let size = p.size;
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        for i in 0..8 {
            let c = Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32);
            let Some((q, _)) = view.project(v.transform.to_world(p.lo + c * size)) else { return };
            lo = lo.min(q);
            hi = hi.max(q);
        }
        // Texel t's pixel centres span [t·k + ½, (t + 1)·k − ½].
        let first = ((lo - 0.5) / k as f32).ceil().max(Vec2::ZERO);
        let last = ((hi + 0.5) / k as f32 - 1.0).floor().min(Vec2::new(tw as f32 - 1.0, th as f32 - 1.0));
        if first.x > last.x || first.y > last.y {
            return;
        }
        for ty in first.y as u32..=last.y as u32 {
            for tx in first.x as u32..=last.x as u32 {
                let t = (ty * tw + tx) as usize;
                let rays = &self.rays[self.per_texel * t..self.per_texel * (t + 1)];
                self.tau[t] += p.sigma * min_chord(&info.to_local, v.transform.translation, rays, p.lo, size);
            }
        }
    }
}

fn volume_info(scene: &Scene, v: &Volume, frame: &SplatFrame, view: &View) -> VolumeInfo {
    let dims = scene.grid_of(v).dims().as_vec3();
    let lin = v.transform.linear();
    let axes = [lin.col(0) / dims.x, lin.col(1) / dims.y, lin.col(2) / dims.z];
    let along = axes.map(|a| a.dot(view.forward));
    let centre = v.transform.to_world(Vec3::splat(0.5));
    let z = (centre - view.position).dot(view.forward);
    let m = scene.material_of(v);
    let occludes = m.absorbs()
        && (view.orthographic || z > 0.0)
        && frame.min_edge() >= MIN_FOOTPRINT_PX * view.pixel_world_size(z + 0.5 * v.transform.scale.length());
    VolumeInfo {
        along: Vec3::from(along),
        support_depth: along.iter().map(|a| a.abs()).sum(),
        occludes,
        to_local: lin.inverse(),
    }
}

/// The dual blocks of `grid` for blocks of `block` cells: per non-empty cell (in `cells`
/// order) whose coordinates are multiples of `block`, the least density of the cells
/// `c ..= c + block` (clipped to the grid), a lower bound of the trilinear field in the box
/// between their centres; 0 for other cells and for blocks without extent on some axis.
#[must_use]
pub fn dual_minima(grid: &crate::scene::Grid, cells: &[u32], block: u32) -> Vec<f32> {
    let dims = grid.dims();
    let d = grid.density();
    let block = block.max(1);
    cells
        .iter()
        .map(|&i| {
            let c = crate::lit::cell_coords(dims, i);
            let end = (c + block).min(dims - 1);
            if c % block != glam::UVec3::ZERO || end.cmple(c).any() {
                return 0.0;
            }
            let mut m = f32::INFINITY;
            for z in c.z..=end.z {
                for y in c.y..=end.y {
                    let row = grid.index(glam::UVec3::new(c.x, y, z));
                    m = d[row..=row + (end.x - c.x) as usize].iter().fold(m, |m, &v| m.min(v));
                }
            }
            m
        })
        .collect()
}

/// The dual-block edge (cells, a power of two ≤ 16) for a volume whose cells are `cell_px`
/// pixels: blocks of at least two texels, so that they cover whole texels.
#[must_use]
pub fn block_cells(cell_px: f32, texel_px: u32) -> u32 {
    let want = (2.0 * texel_px as f32 / cell_px.max(1e-6)).ceil();
    if want <= 1.0 { 1 } else { (want as u32).next_power_of_two().min(16) }
}
