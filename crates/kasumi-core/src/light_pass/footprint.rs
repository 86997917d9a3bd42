//! Deposit footprints: what a voxel adds to the texels of a shadow buffer.
//!
//! A texel's deposit is `σ` times the line integral of the voxel's kernel along the texel's ray
//! (`crate::kernel`). Under a point light every texel's ray has its own direction, so a row's
//! rays are integrated four at a time, one per SIMD lane ([`crate::kernel::tent3_line_integral4`]);
//! parallel rays share one direction's reciprocals ([`crate::kernel::ParallelLines`]), and a
//! line that misses the kernel costs only its bounds.
//!
//! Under a directional light every voxel of one cell shape (a volume's three cell edge
//! vectors) lays the same footprint into the shadow buffer, up to where its centre falls
//! between texel centres: the deposit at a texel is `σ·G(s)`, `G(s) = ∫ K(A⁻¹(s + w·t)) dt`
//! for the plane offset `s` of the texel centre from the voxel centre (`A` the cell edges, `w`
//! the light's direction, `K` the tent³ kernel of `crate::kernel`). The pass tabulates `G` once
//! per shape with a whole number of entries per texel edge. The texel centres of one voxel then
//! lie a whole number of entries apart and share one set of bilinear weights, so a deposit costs four
//! reads a texel instead of an exact line integral.
//!
//! `G` is continuous and piecewise cubic, with kinks about as far apart as the cell's
//! projection is narrow, so the table holds [`SUB`] entries per texel or per narrowest
//! half-width of the projection, whichever is finer. Bilinear interpolation then errs by at
//! most about 1% of a footprint's peak at one texel and 0.6% of its mass
//! (`tabulated_footprints_match_the_exact_integrals`); errors of both signs fall on the kinks
//! and average out over a slab, and the light pass's mean transmittance error against the model
//! in `tests/splat_light_pass.rs` is unchanged to four digits.

use std::ops::Range;

use glam::{IVec2, Mat3, Vec2, Vec3, Vec4};
use rayon::prelude::*;

use super::buffer::{Band, floor};
use super::frame::Face;
use crate::kernel::{ParallelLines, tent3_line_integral4};

/// Table entries per texel edge, or per half-width of the cell's projection where that is
/// narrower than a texel.
const SUB: usize = 16;

/// Largest table, in entries (16 MiB): a shape whose footprint spans more texels keeps the
/// exact integrals.
const MAX_ENTRIES: usize = 1 << 22;

/// Adds `sigma·G` at the centres of the texels of `rect` on face rows `rows` into `band`, for a
/// voxel centred at `x`, each an exact line integral (`to_kernel` maps world offsets to the
/// voxel's kernel).
pub(crate) fn add_integrals(
    face: &Face,
    to_kernel: Mat3,
    x: Vec3,
    rect: [i32; 4],
    rows: Range<i32>,
    sigma: f32,
    band: &mut Band<'_>,
) {
    // Parallel texel rays: one direction, and an origin that moves by a fixed kernel-space step
    // per texel (as `Face::texel_ray`).
    let lines = ParallelLines::new(to_kernel * face.w);
    let (o, _, t_min) = face.texel_ray(IVec2::new(rect[0], rect[1]), x);
    let start = to_kernel * (o - x);
    let (du, dv) = (to_kernel * (face.texel * face.u), to_kernel * (face.texel * face.v));
    let w = (rect[2] - rect[0]) as usize;
    for ty in rows {
        let row = start + (ty - rect[1]) as f32 * dv;
        for (k, d) in band.row(rect[0], ty, w).iter_mut().enumerate() {
            *d += sigma * lines.integral(row + k as f32 * du, t_min);
        }
    }
}

/// Adds the exact deposit of a voxel centred at `x` on perspective face `face` (a point light
/// at `position`): rays from the light through each texel centre `p`, direction
/// `(w + p.x·u + p.y·v)` over its length `√(1 + |p|²)` (as [`Face::texel_ray`]), mapped to the
/// kernel once.
#[allow(clippy::too_many_arguments)]
pub(crate) fn add_perspective(
    face: &Face,
    position: Vec3,
    to_kernel: Mat3,
    x: Vec3,
    rect: [i32; 4],
    rows: Range<i32>,
    sigma: f32,
    band: &mut Band<'_>,
) {
    let origin = to_kernel * (position - x);
    let origin = [Vec4::splat(origin.x), Vec4::splat(origin.y), Vec4::splat(origin.z)];
    let (ku, kv, kw) = (to_kernel * face.u, to_kernel * face.v, to_kernel * face.w);
    let w = (rect[2] - rect[0]) as usize;
    for ty in rows {
        let py = face.origin.y + (ty as f32 + 0.5) * face.texel;
        for (c, chunk) in band.row(rect[0], ty, w).chunks_mut(4).enumerate() {
            let tx = Vec4::new(0.0, 1.0, 2.0, 3.0) + (rect[0] as usize + 4 * c) as f32;
            let px = face.origin.x + (tx + 0.5) * face.texel;
            let norm = (1.0 + px * px + py * py).sqrt().recip();
            let dir = [
                (kw.x + px * ku.x + py * kv.x) * norm,
                (kw.y + px * ku.y + py * kv.y) * norm,
                (kw.z + px * ku.z + py * kv.z) * norm,
            ];
            let g = (sigma * tent3_line_integral4(origin, dir, 0.0)).to_array();
            for (d, g) in chunk.iter_mut().zip(g) {
                *d += g;
            }
        }
    }
}

/// Where one voxel's texel centres fall in a [`Table`]: the entry of its footprint's first
/// texel and the bilinear weights (times the voxel's extinction) they all share.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Weights {
    base: usize,
    w: [f32; 4],
}

/// `G` of one cell shape on one orthographic face.
#[derive(Debug)]
pub(crate) struct Table {
    /// Half-extent of the support's projection on the face (plane units), as
    /// [`Face::footprint`] bounds it.
    pub extent: Vec2,
    /// Plane offset from the voxel centre of entry (0, 0).
    lo: Vec2,
    /// Entries per row and rows.
    side: IVec2,
    /// Entries per texel edge.
    sub: usize,
    values: Vec<f32>,
}

impl Table {
    /// The extent of `cell`'s projection on `face`, the offset of entry (0, 0), the entries per
    /// row and rows, and the entries per texel edge.
    fn layout(face: &Face, cell: &[Vec3; 3]) -> (Vec2, Vec2, IVec2, usize) {
        let extent = face.extent(cell);
        // `G` has kinks about as far apart as the projection is narrow. Its narrowest half-width
        // is across one of the projected edges (the projection is a zonotope).
        let edges = cell.map(|a| Vec2::new(a.dot(face.u), a.dot(face.v)));
        let narrowest = edges
            .iter()
            .filter_map(|e| e.perp().try_normalize())
            .map(|n| edges.iter().map(|a| a.dot(n).abs()).sum::<f32>())
            .fold(extent.min_element(), f32::min);
        let sub = SUB * (face.texel / narrowest.max(face.texel / 64.0)).ceil().max(1.0) as usize;
        let step = face.texel / sub as f32;
        // Texel centres of a footprint lie within half a texel of the support's projection;
        // two entries more keep every bilinear neighbour inside.
        let half = extent + Vec2::splat(0.5 * face.texel + 2.0 * step);
        let side = (2.0 * half / step).ceil().as_ivec2() + 1;
        (extent, -half, side, sub)
    }

    /// Whether tabulating `cell` on `face` pays for `voxels` voxels of it: the table's
    /// integrals are at most half of those its deposits replace.
    #[must_use]
    pub fn pays(face: &Face, cell: &[Vec3; 3], voxels: usize) -> bool {
        let (extent, _, side, _) = Self::layout(face, cell);
        let entries = side.x as usize * side.y as usize;
        let texels = (2.0 * extent / face.texel + 1.0).element_product() as usize;
        entries <= MAX_ENTRIES && voxels.saturating_mul(texels) >= 2 * entries
    }

    /// `G` for cells with edges `cell` (`to_kernel` their inverse) on orthographic face `face`.
    #[must_use]
    pub fn new(face: &Face, cell: &[Vec3; 3], to_kernel: Mat3) -> Self {
        let (extent, lo, side, sub) = Self::layout(face, cell);
        let step = face.texel / sub as f32;
        let lines = ParallelLines::new(to_kernel * face.w);
        let values = (0..side.y)
            .into_par_iter()
            .flat_map_iter(|j| {
                (0..side.x).map(move |i| {
                    let s = lo + IVec2::new(i, j).as_vec2() * step;
                    lines.integral(to_kernel * (s.x * face.u + s.y * face.v), f32::NEG_INFINITY)
                })
            })
            .collect();
        Self { extent, lo, side, sub, values }
    }

    /// Where the texel centres of `rect` fall for a voxel whose centre lies at plane
    /// coordinates `c`, its deposit scaled by `sigma`; `None` if the rectangle reaches past the
    /// table.
    #[must_use]
    pub fn weights(&self, face: &Face, c: Vec2, rect: [i32; 4], sigma: f32) -> Option<Weights> {
        let first = face.origin + (IVec2::new(rect[0], rect[1]).as_vec2() + 0.5) * face.texel - c;
        let g = (first - self.lo) * (self.sub as f32 / face.texel);
        let base = IVec2::new(floor(g.x), floor(g.y));
        let span = IVec2::new(rect[2] - rect[0] - 1, rect[3] - rect[1] - 1) * self.sub as i32 + 1;
        let last = base + span;
        if base.min_element() < 0 || last.x >= self.side.x || last.y >= self.side.y {
            return None;
        }
        let f = g - base.as_vec2();
        let w = [
            sigma * (1.0 - f.x) * (1.0 - f.y),
            sigma * f.x * (1.0 - f.y),
            sigma * (1.0 - f.x) * f.y,
            sigma * f.x * f.y,
        ];
        Some(Weights { base: base.y as usize * self.side.x as usize + base.x as usize, w })
    }

    /// Adds the deposit of row `ky` of a voxel's footprint (`weights` from [`Table::weights`])
    /// to `out`, that row's texels.
    pub fn add_row(&self, weights: &Weights, ky: usize, out: &mut [f32]) {
        let n = self.side.x as usize;
        let [w00, w10, w01, w11] = weights.w;
        let row = &self.values[weights.base + ky * self.sub * n..];
        for (kx, d) in out.iter_mut().enumerate() {
            let i = kx * self.sub;
            *d += w00 * row[i] + w10 * row[i + 1] + w01 * row[i + n] + w11 * row[i + n + 1];
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::{EulerRot, Quat};

    use super::*;
    use crate::light_pass::frame::LightFrame;
    use crate::test_scenes::SplitMix64;

    /// Rotated, stretched cells under oblique lights, at texels finer than, equal to and coarser
    /// than the cell, with voxel centres anywhere between texel centres.
    #[test]
    fn tabulated_footprints_match_the_exact_integrals() {
        let mut rng = SplitMix64(0x5eed_0003);
        let (mut worst_texel, mut worst_mass) = (0.0f32, 0.0f32);
        for case in 0..12 {
            let angles = Vec3::new(rng.unit(), rng.unit(), rng.unit()) * 3.0;
            let rotation = Mat3::from_quat(Quat::from_euler(EulerRot::XYZ, angles.x, angles.y, angles.z));
            let axes = rotation * Mat3::from_diagonal(Vec3::new(rng.unit(), rng.unit(), rng.unit()) * 0.1 + 0.05);
            let cell = [axes.col(0), axes.col(1), axes.col(2)];
            let direction = Vec3::new(rng.symmetric(), rng.symmetric(), -1.0).normalize();
            let texel = 0.1 * [1.0, 0.5, 2.0][case % 3];
            let frame =
                LightFrame::directional(direction, &[(Vec3::ZERO, [Vec3::X, Vec3::Y, Vec3::Z])], texel, None, 4096);
            let face = &frame.faces[0];
            let table = Table::new(face, &cell, axes.inverse());
            // Texel values of every voxel, exact and tabulated, and the footprint masses.
            let (mut pairs, mut masses) = (Vec::new(), Vec::new());
            for _ in 0..40 {
                let x = Vec3::new(rng.symmetric(), rng.symmetric(), rng.symmetric()) * 0.5;
                let c = Vec2::new(x.dot(face.u), x.dot(face.v));
                let rect = face.rect(c - table.extent, c + table.extent).expect("inside the face");
                assert_eq!(Some(rect), face.footprint(x, cell), "the table's extent is the cell's");
                let (w, h) = ((rect[2] - rect[0]) as usize, (rect[3] - rect[1]) as usize);
                let mut exact = vec![0.0; w * h];
                let origin = IVec2::new(rect[0], rect[1]);
                add_integrals(
                    face,
                    axes.inverse(),
                    x,
                    rect,
                    rect[1]..rect[3],
                    1.0,
                    &mut Band::new(origin, w, &mut exact),
                );
                let weights = table.weights(face, c, rect, 1.0).expect("the rectangle lies in the table");
                let mut tabulated = vec![0.0; w * h];
                for (ky, row) in tabulated.chunks_mut(w).enumerate() {
                    table.add_row(&weights, ky, row);
                }
                masses.push((exact.iter().sum::<f32>(), tabulated.iter().sum::<f32>()));
                pairs.extend(exact.into_iter().zip(tabulated));
            }
            // Errors relative to the case's largest texel and footprint: a footprint smaller than
            // a texel can miss every texel centre, exactly and tabulated alike.
            let peak = pairs.iter().map(|p| p.0).fold(0.0, f32::max);
            let heaviest = masses.iter().map(|m| m.0).fold(0.0, f32::max);
            assert!(peak > 0.0, "case {case}: every footprint is empty");
            worst_texel = pairs.iter().map(|(a, b)| (a - b).abs() / peak).fold(worst_texel, f32::max);
            worst_mass = masses.iter().map(|(a, b)| (a - b).abs() / heaviest).fold(worst_mass, f32::max);
        }
        eprintln!("worst texel error {worst_texel:.2e} of the peak, mass {worst_mass:.2e}");
        assert!(worst_texel < 1.5e-2 && worst_mass < 1e-2, "{worst_texel:.2e} / {worst_mass:.2e}");
    }
}
