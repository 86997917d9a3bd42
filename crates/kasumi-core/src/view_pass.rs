//! The view pass: every non-empty voxel of every volume, shaded for the current view and
//! sorted back to front into a [`SplatStream`].
//!
//! Per voxel it evaluates `J` with [`shading::source`] for the current `ωv` (towards the eye,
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
//! [`ViewPass`] keeps its scratch buffers and writes into a caller's `&mut SplatStream`, so a
//! viewer calling it every frame allocates nothing once the buffers have grown.

use glam::{Mat3, UVec3, Vec3};
use rayon::prelude::*;

use crate::lit::{LitScene, cell_coords};
use crate::scene::{Scene, View, volume::cell_centre};
use crate::shading::{LightSample, emission_at, source};
use crate::splat::{Splat, SplatFrame, SplatStream};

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
}

/// The cell frame of volume `v`: its cell edge vectors in the world.
#[must_use]
pub fn cell_frame(scene: &Scene, volume: usize) -> SplatFrame {
    let v = &scene.volumes[volume];
    let dims = scene.grid_of(v).dims().as_vec3();
    SplatFrame::from_cell_axes(v.transform.linear() * Mat3::from_diagonal(dims.recip()))
}

/// True when volume `i` contributes anything to an image.
fn drawn(scene: &Scene, i: usize) -> bool {
    let v = &scene.volumes[i];
    let m = scene.material_of(v);
    v.density_scale > 0.0 && m.gamma > 0.0 && (m.absorbs() || m.emission != Vec3::ZERO)
}

/// Margin of the view-frustum culling in pixels: wider than the one-pixel dilation of
/// sub-pixel splats, so culling never removes a splat that touches the image.
const CULL_MARGIN_PX: f32 = 2.0;

/// Key of a splat left out of the stream: above every depth key (`depth_key` of any finite
/// depth is below it), so culled splats sort last.
const CULLED: u32 = u32::MAX;

/// True when the whole kernel support of a splat at view depth `z` lies behind a perspective
/// camera: it would add nothing (integration starts at the eye) but would cover the whole
/// image in [`crate::splat::splat_pixel_bounds`].
fn behind(view: &View, frame: &SplatFrame, z: f32) -> bool {
    let a = |i: usize| Vec3::new(frame.axes[i][0], frame.axes[i][1], frame.axes[i][2]).dot(view.forward).abs();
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

    /// Shades and sorts every drawn voxel of `scene` for `view` into `out` (its frames are the
    /// volumes' cell frames, indexed by volume; its splats farthest first).
    pub fn run(&mut self, scene: &Scene, lit: &LitScene, view: &View, out: &mut SplatStream) {
        out.frames.clear();
        out.frames.extend((0..scene.volumes.len()).map(|i| cell_frame(scene, i)));
        self.offsets.clear();
        self.offsets.push(0);
        let mut total = 0;
        for i in 0..scene.volumes.len() {
            // Instances wholly outside the frustum add nothing; they still cast shadows.
            if drawn(scene, i) && !crate::lod::outside_view(view, &scene.volume_bounds(i), CULL_MARGIN_PX) {
                total += lit.occupancy(scene.volumes[i].grid).len();
            }
            self.offsets.push(total);
        }
        self.unsorted.resize(total, Splat::default());
        self.keys.resize(total, 0);
        let offsets = &self.offsets;
        let frames = &out.frames;
        let lights = scene.lights.len();
        self.unsorted.par_chunks_mut(BLOCK).zip(self.keys.par_chunks_mut(BLOCK)).enumerate().for_each_init(
            || Vec::with_capacity(lights),
            |samples, (b, (splats, keys))| {
                let first = b * BLOCK;
                // The volume holding global voxel `first`: the last offset ≤ first, skipping empty ranges.
                let mut vi = offsets.partition_point(|&o| o <= first) - 1;
                for (k, (splat, key)) in splats.iter_mut().zip(keys.iter_mut()).enumerate() {
                    let g = first + k;
                    while offsets[vi + 1] <= g {
                        vi += 1;
                    }
                    *splat = shade(scene, lit, view, vi, g - offsets[vi], samples);
                    let z = (Vec3::from(splat.centre) - view.position).dot(view.forward);
                    *key = if behind(view, &frames[vi], z) { CULLED } else { depth_key(z) };
                }
            },
        );
        self.sort();
        // Culled splats sort last; the stream ends before them.
        let kept = self.keys.partition_point(|&k| k != CULLED);
        out.splats.clear();
        out.splats.par_extend(self.order[..kept].par_iter().map(|&i| self.unsorted[i as usize]));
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

/// The splat of the rank-`rank` cell of volume `vi`, shaded for `view`.
fn shade(scene: &Scene, lit: &LitScene, view: &View, vi: usize, rank: usize, samples: &mut Vec<LightSample>) -> Splat {
    let v = &scene.volumes[vi];
    let grid = scene.grid_of(v);
    let m = scene.material_of(v);
    let dims: UVec3 = grid.dims();
    let cell = lit.occupancy(v.grid).cells()[rank];
    let u = cell_centre(dims, cell_coords(dims, cell));
    let x = v.transform.to_world(u);
    let rho = v.density_scale * grid.density()[cell as usize];
    let ie = emission_at(m, grid, u);
    let omega_v = if view.orthographic { -view.forward } else { (view.position - x).normalize_or(-view.forward) };
    samples.clear();
    if lit.is_lit(vi) {
        samples.extend(scene.lights.iter().enumerate().map(|(l, light)| LightSample {
            towards: light.towards(x).0,
            radiance: light.incident(x) * lit.transmittance(vi, rank, l),
        }));
    }
    let normal = if matches!(m.kind, crate::scene::MaterialKind::Phong { .. }) {
        v.transform.normal_to_world(grid.normal_local(u))
    } else {
        Vec3::ZERO
    };
    let j = source(m, scene.ambient, ie, normal, omega_v, samples);
    let (sigma, colour) = if m.absorbs() { (m.gamma * rho, j) } else { (0.0, m.gamma * rho * j) };
    Splat { centre: x.to_array(), frame: vi as u32, sigma, colour: colour.to_array() }
}
