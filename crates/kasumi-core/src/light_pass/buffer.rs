//! The 2D shadow buffer of one light face, holding optical depth.
//!
//! Two layers: `depth`, the optical depth `B` of every slab already processed, and `slab`, the
//! current slab's own deposit `S`. Voxels of a slab first all deposit into `S`, then all read
//! `B + S/2` (the light reaching a voxel has crossed everything in front of it and, to first
//! order, half of its own layer), then `S` is added to `B`. Optical depth rather than
//! transmittance keeps sums exact and bilinear reads unbiased in `τ`.
//!
//! A [`Plane`] can also be a window of a larger one (the paper's local buffer): a texel-aligned
//! rectangle copied out of the global buffer and written back after a box is processed, so no
//! resampling error is introduced by the copies.

use glam::{IVec2, Vec2};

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

    /// Adds optical depth `tau` to the current slab at face texel `t` (inside the plane).
    pub(crate) fn deposit(&mut self, t: IVec2, tau: f32) {
        let i = self.index(t);
        self.slab[i] += tau;
        let r = self.dirty.get_or_insert([t.x, t.y, t.x + 1, t.y + 1]);
        *r = [r[0].min(t.x), r[1].min(t.y), r[2].max(t.x + 1), r[3].max(t.y + 1)];
    }

    /// Optical depth `B + S/2` at continuous face texel coordinates `tc` (texel centres at
    /// `i + ½`), bilinear; texels outside the plane count as unshadowed.
    #[must_use]
    pub fn read(&self, tc: Vec2) -> f32 {
        let g = tc - 0.5;
        let base = g.floor();
        let f = g - base;
        let b = base.as_ivec2();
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
        for y in r[1]..r[3] {
            let row = self.index(IVec2::new(r[0], y));
            let n = (r[2] - r[0]) as usize;
            for (b, s) in self.depth[row..row + n].iter_mut().zip(&mut self.slab[row..row + n]) {
                *b += *s;
                *s = 0.0;
            }
        }
    }
}
