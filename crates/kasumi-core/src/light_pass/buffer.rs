//! The 2D shadow buffer of one light face, holding optical depth.
//!
//! Two layers: `depth`, the optical depth `B` of every slab already processed, and `slab`, the
//! current slab's own deposit `S`. A slab's voxels first all deposit into `S`, then all read
//! `B + S/2` (the light reaching a voxel has crossed everything in front of it and, to first
//! order, half of its own layer), then `S` is added to `B` over the rectangle it covers.
//! Optical depth rather than transmittance keeps sums exact and bilinear reads unbiased in `τ`.
//!
//! Deposits run in parallel over bands of rows: each band visits the voxels whose footprints
//! cross it and adds their values on its own rows, so no thread writes another's texels and no
//! deposit is stored on the way.
//!
//! A [`Plane`] can also be a window of a larger one (the paper's local buffer): a texel-aligned
//! rectangle copied out of the global buffer and written back after a box is processed, so no
//! resampling error is introduced by the copies.

use std::ops::Range;

use glam::{IVec2, Vec2};
use rayon::prelude::*;

/// Texels below which a slab's deposits are made, and the slab ended, on one thread:
/// splitting smaller work costs more than it saves.
const PARALLEL_TEXELS: usize = 1 << 14;

/// One voxel's footprint on one face: the voxel (its index in the slab) and its texel
/// rectangle `[x0, y0, x1, y1)` (face coordinates, inside the plane).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Footprint {
    pub voxel: u32,
    pub face: u8,
    pub rect: [i32; 4],
}

/// Some rows of a plane's current slab, where the deposits of one band land.
pub(crate) struct Band<'a> {
    /// Face coordinates of the band's first texel.
    origin: IVec2,
    width: usize,
    data: &'a mut [f32],
}

impl<'a> Band<'a> {
    /// Rows of `width` texels starting at face texel `origin`.
    pub fn new(origin: IVec2, width: usize, data: &'a mut [f32]) -> Self {
        Self { origin, width, data }
    }

    /// The `n` texels from `(x, y)` on (face coordinates, inside the band).
    pub fn row(&mut self, x: i32, y: i32, n: usize) -> &mut [f32] {
        &mut self.data[(y - self.origin.y) as usize * self.width + (x - self.origin.x) as usize..][..n]
    }
}

/// A rectangle of a face's texel grid with its two layers.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Plane {
    /// Texel coordinates of this plane's texel (0, 0) in the face.
    origin: IVec2,
    size: IVec2,
    depth: Vec<f32>,
    slab: Vec<f32>,
    /// Rectangle (face coordinates) where `slab` may be non-zero.
    dirty: Option<[i32; 4]>,
}

impl Plane {
    /// A cleared buffer of `size` texels (no shadow).
    #[must_use]
    pub fn new(size: IVec2) -> Self {
        Self::window_of(IVec2::ZERO, size, vec![0.0; (size.x * size.y) as usize])
    }

    fn window_of(origin: IVec2, size: IVec2, depth: Vec<f32>) -> Self {
        let n = depth.len();
        Self { origin, size, depth, slab: vec![0.0; n], dirty: None }
    }

    /// A copy of the texels in `rect` (`[x0, y0, x1, y1)`, face coordinates, inside this plane).
    #[must_use]
    pub fn window(&self, rect: [i32; 4]) -> Self {
        let size = IVec2::new(rect[2] - rect[0], rect[3] - rect[1]);
        let mut depth = Vec::with_capacity((size.x * size.y) as usize);
        for y in rect[1]..rect[3] {
            let row = self.index(IVec2::new(rect[0], y));
            depth.extend_from_slice(&self.depth[row..row + size.x as usize]);
        }
        Self::window_of(IVec2::new(rect[0], rect[1]), size, depth)
    }

    /// Writes a window made by [`Plane::window`] back into this plane.
    pub fn write_back(&mut self, w: &Self) {
        for y in 0..w.size.y {
            let row = self.index(w.origin + IVec2::new(0, y));
            let src = (y * w.size.x) as usize;
            self.depth[row..row + w.size.x as usize].copy_from_slice(&w.depth[src..src + w.size.x as usize]);
        }
    }

    fn index(&self, t: IVec2) -> usize {
        let l = t - self.origin;
        (l.y * self.size.x + l.x) as usize
    }

    /// The part of face rectangle `rect` inside this plane.
    #[must_use]
    pub fn clip(&self, rect: [i32; 4]) -> Option<[i32; 4]> {
        let end = self.origin + self.size;
        let r = [rect[0].max(self.origin.x), rect[1].max(self.origin.y), rect[2].min(end.x), rect[3].min(end.y)];
        (r[0] < r[2] && r[1] < r[3]).then_some(r)
    }

    /// Deposits into the current slab every footprint of `footprints` (all on this plane's
    /// face), by `add(footprint, rows, band)` adding its values on face rows `rows` (within the
    /// band).
    pub fn deposit(&mut self, footprints: &[Footprint], add: impl Fn(&Footprint, Range<i32>, &mut Band<'_>) + Sync) {
        let width = self.size.x as usize;
        let mut texels = 0;
        for f in footprints {
            let r = f.rect;
            texels += ((r[2] - r[0]) * (r[3] - r[1])) as usize;
            let d = self.dirty.get_or_insert(r);
            *d = [d[0].min(r[0]), d[1].min(r[1]), d[2].max(r[2]), d[3].max(r[3])];
        }
        let Some(dirty) = self.dirty else { return };
        let origin = self.origin;
        // A band visits the footprints that cross it: in parallel bands a scan, cheaper than
        // listing each band's on one thread first.
        let add_band = |y0: i32, data: &mut [f32]| {
            let y1 = y0 + (data.len() / width) as i32;
            let mut band = Band::new(IVec2::new(origin.x, y0), width, data);
            for f in footprints.iter().filter(|f| f.rect[1] < y1 && f.rect[3] > y0) {
                add(f, f.rect[1].max(y0)..f.rect[3].min(y1), &mut band);
            }
        };
        // Only the dirty rows can change.
        let (first, rows) = ((dirty[1] - origin.y) as usize, (dirty[3] - dirty[1]) as usize);
        let slab = &mut self.slab[first * width..(first + rows) * width];
        if texels < PARALLEL_TEXELS || rows < 2 {
            add_band(dirty[1], slab);
            return;
        }
        let band_rows = rows.div_ceil(4 * rayon::current_num_threads());
        slab.par_chunks_mut(band_rows * width)
            .enumerate()
            .for_each(|(b, band)| add_band(dirty[1] + (b * band_rows) as i32, band));
    }

    /// Optical depth `B + S/2` at continuous face texel coordinates `tc` (texel centres at
    /// `i + ½`), bilinear; texels outside the plane count as unshadowed.
    #[must_use]
    pub fn read(&self, tc: Vec2) -> f32 {
        let g = tc - 0.5;
        let b = IVec2::new(floor(g.x), floor(g.y));
        let f = g - b.as_vec2();
        let l = b - self.origin;
        if l.x >= 0 && l.y >= 0 && l.x + 1 < self.size.x && l.y + 1 < self.size.y {
            // All four taps inside: no test per tap.
            let (i, n) = (self.index(b), self.size.x as usize);
            let at = |i: usize| self.depth[i] + 0.5 * self.slab[i];
            let (top, bottom) = (at(i) + f.x * (at(i + 1) - at(i)), at(i + n) + f.x * (at(i + n + 1) - at(i + n)));
            return top + f.y * (bottom - top);
        }
        let mut acc = 0.0;
        for (d, w) in [
            (IVec2::new(0, 0), (1.0 - f.x) * (1.0 - f.y)),
            (IVec2::new(1, 0), f.x * (1.0 - f.y)),
            (IVec2::new(0, 1), (1.0 - f.x) * f.y),
            (IVec2::new(1, 1), f.x * f.y),
        ] {
            let t = b + d;
            let l = t - self.origin;
            if w > 0.0 && l.x >= 0 && l.y >= 0 && l.x < self.size.x && l.y < self.size.y {
                let i = self.index(t);
                acc += w * (self.depth[i] + 0.5 * self.slab[i]);
            }
        }
        acc
    }

    /// Ends a slab: its deposit joins the optical depth in front of the next one.
    pub(crate) fn end_slab(&mut self) {
        let Some(r) = self.dirty.take() else { return };
        let width = self.size.x as usize;
        let (x0, n) = ((r[0] - self.origin.x) as usize, (r[2] - r[0]) as usize);
        let rows = (r[1] - self.origin.y) as usize * width..(r[3] - self.origin.y) as usize * width;
        let end_row = |(b, s): (&mut [f32], &mut [f32])| {
            for (b, s) in b[x0..x0 + n].iter_mut().zip(&mut s[x0..x0 + n]) {
                *b += *s;
                *s = 0.0;
            }
        };
        let (depth, slab) = (&mut self.depth[rows.clone()], &mut self.slab[rows]);
        if n * (r[3] - r[1]) as usize >= PARALLEL_TEXELS {
            depth.par_chunks_mut(width).zip(slab.par_chunks_mut(width)).for_each(end_row);
        } else {
            depth.chunks_mut(width).zip(slab.chunks_mut(width)).for_each(end_row);
        }
    }
}

/// `⌊x⌋` as an integer, saturating far outside `i32` (where a texel is never read): `f32::floor`
/// is a library call on the baseline x86-64 target, in the pass's innermost loops.
#[inline]
#[must_use]
pub(crate) fn floor(x: f32) -> i32 {
    let i = x as i32;
    i.saturating_sub(i32::from((i as f32) > x))
}
