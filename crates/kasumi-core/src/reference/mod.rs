//! The reference renderer: a converged CPU ray marcher of the physical model (docs/model.md §2),
//! against which every speed and accuracy claim of the splat method is measured.
//!
//! ## Pixels
//!
//! A pixel's value is the average radiance over its square (a box filter). The reference
//! estimates it with `spp × spp` eye rays through the centres of a regular `spp × spp`
//! subdivision of the pixel (stratified sampling without jitter: the 2D midpoint rule of the
//! box filter). It is deterministic, and converges as `spp` grows (error O(spp⁻²) where the
//! image is smooth, O(spp⁻¹) on the pixels an edge crosses). Eye rays start on the camera
//! (the image plane for an orthographic camera) and run to infinity.
//!
//! ## Along a ray
//!
//! A [`bvh::Bvh`] over the world bounds of the volumes' supports (each box grown by half a
//! cell, [`Scene::volume_bounds`]) gives the volumes a ray may cross; each is then clipped
//! exactly against its oriented support box in unit-cube space. The interval endpoints split
//! the ray into segments over which the set of active volumes is constant; segments with no
//! active volume are skipped. A segment `[a, b]` is cut into `n = ⌈(b − a)/h⌉` equal steps,
//! `h = step · min_k hk`, where `hk = 1 / maxᵢ |dᵢ|·nᵢ` is the ray length over which the ray
//! crosses one cell of active volume k along its fastest-crossed grid axis (`d` the ray
//! direction in volume k's unit-cube coordinates, `nᵢ` its resolution).
//!
//! ### Quadrature
//!
//! Over each step of length Δ the extinction σ = Σk σk (absorbing volumes only), the source
//! `S = Σk σk·Jk` and the emission `ε = Σe εe` of non-absorbing volumes are taken constant at
//! their values at the step's midpoint (`σk = γk·ρk`, `Jk` from `crate::shading::source`
//! with `Ie` from `crate::shading::emission_at`). With this piecewise-constant medium the
//! transport equation is integrated exactly:
//!
//! `ΔB = T · ∫₀^Δ e^{−σs} ds · (S + ε) = T · Δ · (1 − e^{−σΔ})/(σΔ) · (S + ε)`, then
//! `T ← T · e^{−σΔ}`,
//!
//! i.e. the sources `(1 − e^{−σΔ})·S/σ` and `ε·Δ·(1 − e^{−σΔ})/(σΔ)` of the step. Unlike a
//! plain Riemann sum this stays exact for optically thick steps, so the only errors are the
//! midpoint sampling of the trilinear field (O(h²) per unit length) and of `J`. The march
//! stops when `T < min_transmittance` (the neglected radiance is at most that fraction).
//!
//! ### Shadows
//!
//! At each step with a lit absorbing volume, a shadow ray towards every light (to infinity
//! for a directional light, to the light for a point light) gathers its own intervals
//! (absorbing volumes only) and integrates `σ't = Σk γk·ρ'k`,
//! `ρ'k = trilinear(ck(density_scale · values))` ([`Grid::sample_mapped_density`] with
//! [`crate::scene::Material::attenuate`]), *exactly*: each segment is split further at every
//! crossing of the ray with a plane through cell centres of an active grid, where the
//! trilinear fields have their kinks; between two crossings each field is a cubic polynomial
//! in `t`, which two-point Gauss–Legendre integrates exactly. `Ti = e^{−∫σ't}` is therefore
//! exact up to f32 rounding and there is no shadow step to tune (a midpoint rule at one
//! sample per cell is off by up to 1.4% on [`crate::test_scenes::thin_voxels`]).
//! Because the integral of the sum is the sum of the integrals, each volume's passage is
//! integrated on its own, split only at its own planes (O(cells crossed) per volume; splitting
//! the merged ray at every active grid's planes cost O(overlap) per piece), with no sorting of
//! the intervals; the volumes come in BVH order and the ray stops once its depth passes 16.2
//! (`T < 10⁻⁷` counts as 0). With `shadow_step: Some(f)` the shadow ray is instead sampled at
//! the midpoints of equal steps of `f · min_k hk` per segment of constant active set (not
//! exact; kept for comparison). Non-absorbing emissive volumes are in neither σt nor σ't. Phong normals are
//! `Transform::normal_to_world(grid.normal_local(u))`.
//!
//! ## Parallelism and determinism
//!
//! The image is cut into square tiles rendered in parallel with rayon; each pixel is computed
//! independently with a fixed sequence of operations, so the result does not depend on the
//! number of threads or the order tiles finish. Progress is reported per finished tile, in
//! pixels; cancellation is polled before every tile row.
//!
//! [`Grid::sample_mapped_density`]: crate::scene::Grid::sample_mapped_density

pub mod bvh;
mod march;

use std::sync::atomic::{AtomicU64, Ordering};

use glam::Vec4;
use rayon::prelude::*;
use thiserror::Error;

use crate::error::ModelError;
use crate::image::Image;
use crate::progress::{Cancelled, Progress};
use crate::scene::Scene;
use march::{Marcher, Scratch};

/// Quality controls of the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSettings {
    /// Eye rays per pixel per axis: `spp × spp` stratum centres per pixel (≥ 1).
    pub spp: u32,
    /// Eye-ray step as a fraction of the finest active cell size along the ray (> 0).
    pub step: f32,
    /// Shadow quadrature: `None` (the default) integrates shadow rays exactly, split at every
    /// cell-centre plane of every active grid; `Some(f)` uses the midpoint rule at steps of
    /// `f` times the finest active cell size along the shadow ray instead — no longer exact,
    /// and since the exact integral is taken volume by volume (O(cells crossed) per volume)
    /// rarely cheaper; kept for comparison.
    pub shadow_step: Option<f32>,
    /// The eye march stops once the transmittance falls below this (in `[0, 1)`).
    pub min_transmittance: f32,
    /// Side of the square tiles rendered in parallel, pixels (≥ 1).
    pub tile_size: u32,
}

impl Default for ReferenceSettings {
    /// 4 × 4 rays per pixel and eye steps of a quarter cell (shadows are exact): halving the
    /// step and doubling `spp` changes every test scene by less than 0.5% relL2 (the
    /// convergence test; docs/reference.md lists the measured differences).
    fn default() -> Self {
        Self { spp: 4, step: 0.25, shadow_step: None, min_transmittance: 1e-5, tile_size: 16 }
    }
}

impl ReferenceSettings {
    /// The next level of refinement: half the eye step, twice the rays per pixel per axis.
    #[must_use]
    pub fn refined(&self) -> Self {
        Self { spp: 2 * self.spp, step: 0.5 * self.step, ..*self }
    }

    /// Checks the ranges; errors name the field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let positive = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ModelError::new(format!("settings.{name}"), format!("{v} must be a finite number > 0")))
            }
        };
        positive("step", self.step)?;
        if let Some(f) = self.shadow_step {
            positive("shadow_step", f)?;
        }
        if self.spp == 0 {
            return Err(ModelError::new("settings.spp", "must be ≥ 1"));
        }
        if self.tile_size == 0 {
            return Err(ModelError::new("settings.tile_size", "must be ≥ 1"));
        }
        if !(0.0..1.0).contains(&self.min_transmittance) {
            return Err(ModelError::new(
                "settings.min_transmittance",
                format!("{} must be in [0, 1)", self.min_transmittance),
            ));
        }
        Ok(())
    }
}

/// Why a reference render produced no image.
#[derive(Debug, Error)]
pub enum ReferenceError {
    /// The caller cancelled through [`Progress::is_cancelled`].
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    /// The scene failed [`Scene::validate`].
    #[error("invalid scene: {0}")]
    Scene(#[from] ModelError),
    /// A [`ReferenceSettings`] field is out of range.
    #[error("invalid reference settings: {0}")]
    Settings(ModelError),
    /// A tile passed to [`render_tiles`] is empty or leaves the image.
    #[error("tiles[{index}] = {tile:?}: {reason}")]
    Tile {
        /// Position in the list.
        index: usize,
        /// The rectangle `[x0, y0, x1, y1]`.
        tile: [u32; 4],
        /// What is wrong.
        reason: String,
    },
}

impl ReferenceError {
    /// True when the render stopped because it was cancelled.
    #[must_use]
    pub fn is_cancelled(&self) -> bool {
        matches!(self, Self::Cancelled(_))
    }
}

/// Renders the whole film of `scene`: premultiplied radiance without the background,
/// `alpha = 1 − T`.
pub fn render(scene: &Scene, settings: &ReferenceSettings, progress: &dyn Progress) -> Result<Image, ReferenceError> {
    let (w, h, s) = (scene.film.width, scene.film.height, settings.tile_size.max(1));
    let tiles: Vec<[u32; 4]> = (0..h.div_ceil(s))
        .flat_map(|ty| (0..w.div_ceil(s)).map(move |tx| [tx * s, ty * s, ((tx + 1) * s).min(w), ((ty + 1) * s).min(h)]))
        .collect();
    render_tiles(scene, settings, &tiles, progress)
}

/// Renders only the pixel rectangles `tiles`, each `[x0, y0, x1, y1]` (half-open:
/// columns `x0..x1`, rows `y0..y1`), into an image of the film's size; pixels outside every
/// tile stay transparent black. Tiles are rendered in parallel (larger tiles are not split).
pub fn render_tiles(
    scene: &Scene,
    settings: &ReferenceSettings,
    tiles: &[[u32; 4]],
    progress: &dyn Progress,
) -> Result<Image, ReferenceError> {
    settings.validate().map_err(ReferenceError::Settings)?;
    scene.validate()?;
    let (w, h) = (scene.film.width, scene.film.height);
    for (index, &tile) in tiles.iter().enumerate() {
        let [x0, y0, x1, y1] = tile;
        if x0 >= x1 || y0 >= y1 || x1 > w || y1 > h {
            return Err(ReferenceError::Tile {
                index,
                tile,
                reason: format!("needs x0 < x1 ≤ {w} and y0 < y1 ≤ {h} (the film size)"),
            });
        }
    }
    let marcher = Marcher::new(scene, settings);
    let total: u64 = tiles.iter().map(|t| u64::from(t[2] - t[0]) * u64::from(t[3] - t[1])).sum();
    let done = AtomicU64::new(0);
    let rendered: Vec<Option<Vec<Vec4>>> = tiles
        .par_iter()
        .map_init(Scratch::default, |scratch, &[x0, y0, x1, y1]| {
            let mut pixels = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
            for y in y0..y1 {
                if progress.is_cancelled() {
                    return None;
                }
                pixels.extend((x0..x1).map(|x| marcher.pixel(x, y, scratch)));
            }
            let n = u64::from(x1 - x0) * u64::from(y1 - y0);
            progress.advance(done.fetch_add(n, Ordering::Relaxed) + n, total);
            Some(pixels)
        })
        .collect();
    let mut image = Image::new(w, h);
    for (&[x0, y0, x1, _], pixels) in tiles.iter().zip(rendered) {
        let pixels = pixels.ok_or(Cancelled)?;
        for (k, p) in pixels.into_iter().enumerate() {
            let k = k as u32;
            image.set(x0 + k % (x1 - x0), y0 + k / (x1 - x0), p);
        }
    }
    Ok(image)
}

/// Bytes the reference's acceleration structure takes for `scene` (the BVH's nodes and item
/// list), for memory reports. Fails when the scene does not pass [`Scene::validate`].
pub fn acceleration_memory_bytes(scene: &Scene) -> Result<usize, ModelError> {
    scene.validate()?;
    Ok(Marcher::new(scene, &ReferenceSettings::default()).bvh_memory_bytes())
}
