//! The CPU splat compositor: the reference for the wgpu compositor and the renderer when no
//! GPU adapter exists.
//!
//! The image is cut into square tiles. Splats are binned per tile *in stream order* (the
//! stream is split into chunks binned in parallel; a tile then walks the chunks in order), and
//! each row of tiles is composited by one task. Every pixel evaluates each splat exactly as
//! [`crate::splat::splat_fragment`] does at its centre (set up once per splat and tile,
//! [`crate::splat::SplatRaster`], from its basis set up once a frame) — the projected tent³
//! kernel from the eye, box-filtered over the pixel for sub-pixel cells
//! ([`crate::splat::PixelArea`]) — and blends in fp32:
//!
//! - [`Compositing::Physical`]: premultiplied over, `C ← c + (1 − α)·C` and `A ← α + (1 − α)·A`
//!   (blend factors ONE, ONE_MINUS_SRC_ALPHA); emissive splats have `α = 0` and add.
//! - [`Compositing::Paper`]: the same blend equation (Eq. 11 with `c = α·J`; Eq. 12 for
//!   emissive splats) with every channel clamped to `[0, 1]` after each blend, as on the
//!   paper's 8-bit framebuffer.

use std::sync::atomic::{AtomicU64, Ordering};

use glam::{Vec2, Vec3, Vec4};
use rayon::prelude::*;

use crate::image::Image;
use crate::progress::{NoProgress, Progress};
use crate::scene::View;
use crate::splat::{Compositing, Splat, SplatStream, ViewBasis};

/// Default tile edge in pixels.
pub const DEFAULT_TILE: u32 = 16;

/// Splats binned per parallel task.
const BIN_CHUNK: usize = 1 << 15;

/// Reusable state of the CPU compositor (bins keep their capacity between frames).
#[derive(Clone, Debug)]
pub struct CpuCompositor {
    tile: u32,
    /// The stream's bases set up for the view.
    bases: Vec<ViewBasis>,
    /// Pixel bounds of every splat (`None` off screen).
    bounds: Vec<Option<[u32; 4]>>,
    /// Per stream chunk, per tile: splat indices in stream order.
    bins: Vec<Vec<Vec<u32>>>,
}

impl Default for CpuCompositor {
    fn default() -> Self {
        Self::new(DEFAULT_TILE)
    }
}

impl CpuCompositor {
    /// A compositor with `tile`-pixel square tiles (at least 1).
    #[must_use]
    pub fn new(tile: u32) -> Self {
        Self { tile: tile.max(1), bases: Vec::new(), bounds: Vec::new(), bins: Vec::new() }
    }

    /// Bins the splats of `stream` by tile (in stream order), returning the tiles across, the
    /// tiles down and the stream chunks binned.
    fn bin(&mut self, view: &View, stream: &SplatStream) -> (usize, usize, usize) {
        let (w, h) = (view.width, view.height);
        let ts = self.tile;
        let (tx, ty) = (w.div_ceil(ts) as usize, h.div_ceil(ts) as usize);
        self.bases.clear();
        self.bases.extend(stream.bases.iter().map(|b| b.in_view(view)));
        let bases = &self.bases;
        self.bounds.clear();
        self.bounds.par_extend(stream.splats.par_iter().map(|s| bases[s.basis as usize].pixel_bounds(view, s)));
        let chunks = stream.splats.len().div_ceil(BIN_CHUNK);
        self.bins.resize_with(chunks, Vec::new);
        let bounds = &self.bounds;
        // Pixel → tile index: a shift for the usual power-of-two tiles rather than an integer
        // division per splat corner.
        let shift = ts.is_power_of_two().then(|| ts.trailing_zeros());
        let tile_of = |p: u32| match shift {
            Some(s) => p >> s,
            None => p / ts,
        };
        self.bins.par_iter_mut().enumerate().for_each(|(c, bins)| {
            bins.resize_with(tx * ty, Vec::new);
            bins.iter_mut().for_each(Vec::clear);
            let start = c * BIN_CHUNK;
            for (k, b) in bounds[start..(start + BIN_CHUNK).min(bounds.len())].iter().enumerate() {
                // Bounds are never empty: `x1 > x0`, `y1 > y0`.
                let Some([x0, y0, x1, y1]) = *b else { continue };
                for j in tile_of(y0)..=tile_of(y1 - 1) {
                    for i in tile_of(x0)..=tile_of(x1 - 1) {
                        bins[j as usize * tx + i as usize].push((start + k) as u32);
                    }
                }
            }
        });
        (tx, ty, chunks)
    }

    /// Per pixel (row-major), the view depth of the splat at which the opacity seen from the
    /// eye first reaches `threshold` (walking `stream` front to back); `+∞` where it never
    /// does. The depth of a splat is its centre's `(x − eye)·forward`; splats behind the eye
    /// are not in a stream. A depth channel for compositing ("the first 5% of opacity").
    #[must_use]
    pub fn opacity_depth(&mut self, view: &View, stream: &SplatStream, threshold: f32) -> Vec<f32> {
        let (w, h) = (view.width, view.height);
        let mut depth = vec![f32::INFINITY; w as usize * h as usize];
        let ts = self.tile;
        let (tx, _, chunks) = self.bin(view, stream);
        let (bases, bounds, bins) = (&self.bases, &self.bounds, &self.bins[..chunks]);
        let row_len = (w * ts) as usize;
        depth.par_chunks_mut(row_len).enumerate().for_each(|(j, rows)| {
            let y0 = j as u32 * ts;
            let rows_here = (rows.len() / w as usize) as u32;
            // Transmittance from the eye so far, per pixel of this row of tiles.
            let mut t = vec![1.0f32; rows.len()];
            let mut tile = Vec::new();
            for i in 0..tx {
                let x0 = i as u32 * ts;
                let x1 = (x0 + ts).min(w);
                gather_tile(&mut tile, bins.iter().rev().flat_map(|b| b[j * tx + i].iter().rev()), bounds, stream);
                for ([bx0, by0, bx1, by1], splat) in &tile {
                    if splat.sigma <= 0.0 {
                        continue;
                    }
                    let z = (Vec3::from(splat.centre) - view.position).dot(view.forward);
                    let raster = bases[splat.basis as usize].raster(view, splat);
                    for y in (*by0).max(y0)..(*by1).min(y0 + rows_here) {
                        for x in (*bx0).max(x0)..(*bx1).min(x1) {
                            let p = ((y - y0) * w + x) as usize;
                            if rows[p].is_finite() {
                                continue;
                            }
                            let (_, a) = raster.fragment(Vec2::new(x as f32 + 0.5, y as f32 + 0.5));
                            t[p] *= 1.0 - a;
                            if 1.0 - t[p] >= threshold {
                                rows[p] = z;
                            }
                        }
                    }
                }
            }
        });
        depth
    }

    /// Composites `stream` (back to front) for `view` into `image`, which is resized to the
    /// view and overwritten: premultiplied radiance, `alpha = 1 − T`, no background.
    pub fn composite(&mut self, view: &View, stream: &SplatStream, mode: Compositing, image: &mut Image) {
        self.composite_reporting(view, stream, mode, image, &NoProgress);
    }

    /// [`CpuCompositor::composite`], telling `progress` the rows of tiles done.
    pub fn composite_reporting(
        &mut self,
        view: &View,
        stream: &SplatStream,
        mode: Compositing,
        image: &mut Image,
        progress: &dyn Progress,
    ) {
        let (w, h) = (view.width, view.height);
        if image.width() != w || image.height() != h {
            *image = Image::new(w, h);
        }
        let ts = self.tile;
        let (tx, ty, chunks) = self.bin(view, stream);
        let (bases, bounds, bins) = (&self.bases, &self.bounds, &self.bins[..chunks]);
        let row_len = (w * ts) as usize;
        let done = AtomicU64::new(0);
        image.pixels_mut().par_chunks_mut(row_len).enumerate().for_each(|(j, rows)| {
            let y0 = j as u32 * ts;
            let rows_here = (rows.len() / w as usize) as u32;
            rows.fill(Vec4::ZERO);
            let mut tile = Vec::new();
            for i in 0..tx {
                let x0 = i as u32 * ts;
                let x1 = (x0 + ts).min(w);
                gather_tile(&mut tile, bins.iter().flat_map(|b| &b[j * tx + i]), bounds, stream);
                for ([bx0, by0, bx1, by1], splat) in &tile {
                    let raster = bases[splat.basis as usize].raster(view, splat);
                    for y in (*by0).max(y0)..(*by1).min(y0 + rows_here) {
                        for x in (*bx0).max(x0)..(*bx1).min(x1) {
                            let (rgb, a) = raster.fragment(Vec2::new(x as f32 + 0.5, y as f32 + 0.5));
                            if a == 0.0 && rgb == Vec3::ZERO {
                                // Blending nothing changes nothing (a clamped pixel stays clamped).
                                continue;
                            }
                            let dst = &mut rows[((y - y0) * w + x) as usize];
                            let blended = rgb.extend(a) + (1.0 - a) * *dst;
                            *dst = match mode {
                                Compositing::Physical => blended,
                                Compositing::Paper => blended.clamp(Vec4::ZERO, Vec4::ONE),
                            };
                        }
                    }
                }
            }
            progress.advance(done.fetch_add(1, Ordering::Relaxed) + 1, ty as u64);
        });
    }
}

/// Copies the bounds and splats of one tile's bin, `indices` in the order they are drawn, into
/// `tile`. A tile's splats lie far apart in a large stream, one cache miss each; gathered by a
/// loop this short the misses overlap, where the compositing loop would wait on each in turn.
fn gather_tile<'a>(
    tile: &mut Vec<([u32; 4], Splat)>,
    indices: impl Iterator<Item = &'a u32>,
    bounds: &[Option<[u32; 4]>],
    stream: &SplatStream,
) {
    tile.clear();
    tile.extend(indices.filter_map(|&s| Some((bounds[s as usize]?, stream.splats[s as usize]))));
}
