//! Image metrics: the one definition of every error number kasumi reports (docs/model.md
//! §2.4).
//!
//! All metrics take the test image `a` and the reference `r` as [`Image`]s of premultiplied
//! linear radiance without the background, and fail with a [`MetricsError`] rather than panic
//! when the images do not fit together.
//!
//! - [`rel_l2`]: `‖a − r‖₂ / ‖r‖₂` over every pixel and the three RGB channels, in linear HDR
//!   (alpha is not included). [`rel_l2_blocks`] first averages `k×k` pixel blocks of both images
//!   (blocks cut by the right or bottom edge average the pixels they hold), which filters out
//!   Monte Carlo noise of a path-traced reference.
//! - [`psnr`]: `10·log10(peak² / MSE)` with `peak = max(r)` over all RGB values and the MSE over
//!   all pixels and RGB channels; `+∞` for identical images.
//! - [`flip_mean`]: the mean of NVIDIA's FLIP error map (Andersson et al. 2020, "FLIP: A
//!   Difference Evaluator for Alternating Images", through `nv-flip` 0.1.2, whose FLIP is the
//!   8-bit LDR variant). Both images go through the documented tone map of `crate::image`
//!   (over [`FlipSettings::background`], at [`FlipSettings::exposure`] stops, clamped,
//!   sRGB-encoded to 8 bits) and are compared at [`FlipSettings::pixels_per_degree`]
//!   (default 67: a 0.7 m wide 4K monitor seen from 0.7 m, FLIP's own default). The mean is the
//!   plain average of the per-pixel error map, in `[0, 1]`.
//!
//! Sums accumulate in f64, so the numbers do not depend on the image size through rounding.

#[cfg(feature = "flip")]
use glam::Vec3;
use glam::Vec4;
use thiserror::Error;

use crate::image::{Image, luminance};

/// Why two images cannot be compared.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum MetricsError {
    /// The images have different sizes.
    #[error("image sizes differ: {a_width}×{a_height} vs reference {r_width}×{r_height}")]
    SizeMismatch {
        /// Width of the test image.
        a_width: u32,
        /// Height of the test image.
        a_height: u32,
        /// Width of the reference.
        r_width: u32,
        /// Height of the reference.
        r_height: u32,
    },
    /// The reference is black everywhere, so a relative error is undefined.
    #[error("the reference image is black everywhere: the relative L2 error is undefined")]
    BlackReference,
    /// The images have no pixels.
    #[error("the images have no pixels")]
    Empty,
    /// A block size of zero.
    #[error("block size must be ≥ 1, got {0}")]
    BlockSize(u32),
}

/// How FLIP sees the images: the tone map's background and exposure, and the viewing distance.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg(feature = "flip")]
pub struct FlipSettings {
    /// Background composited under both images before tone mapping (linear RGB).
    pub background: Vec3,
    /// Exposure of the tone map, in stops.
    pub exposure: f32,
    /// Pixels per degree of visual angle.
    pub pixels_per_degree: f32,
}

#[cfg(feature = "flip")]
impl Default for FlipSettings {
    /// Black background, exposure 0, 67 pixels per degree.
    fn default() -> Self {
        Self { background: Vec3::ZERO, exposure: 0.0, pixels_per_degree: nv_flip::DEFAULT_PIXELS_PER_DEGREE }
    }
}

#[cfg(feature = "flip")]
impl FlipSettings {
    /// The tone map FLIP sees: always the standard view, so errors compare across scenes.
    fn tone(&self) -> crate::ToneMap {
        crate::ToneMap { background: self.background, exposure: self.exposure, view: crate::ViewTransform::Standard }
    }
}

/// The three numbers `kasumi compare` prints.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[cfg(feature = "flip")]
pub struct Comparison {
    /// [`rel_l2`].
    pub rel_l2: f64,
    /// [`psnr`] in dB.
    pub psnr_db: f64,
    /// [`flip_mean`].
    pub flip_mean: f64,
}

fn check_sizes(a: &Image, r: &Image) -> Result<(), MetricsError> {
    if a.width() != r.width() || a.height() != r.height() {
        return Err(MetricsError::SizeMismatch {
            a_width: a.width(),
            a_height: a.height(),
            r_width: r.width(),
            r_height: r.height(),
        });
    }
    if a.pixels().is_empty() {
        return Err(MetricsError::Empty);
    }
    Ok(())
}

/// Sum of squared RGB differences and sum of squared reference RGB values.
fn squared_sums(a: impl Iterator<Item = Vec4>, r: impl Iterator<Item = Vec4>) -> (f64, f64) {
    a.zip(r).fold((0.0, 0.0), |(d2, r2), (a, r)| {
        let d = (a - r).truncate().as_dvec3();
        let r = r.truncate().as_dvec3();
        (d2 + d.length_squared(), r2 + r.length_squared())
    })
}

fn ratio(d2: f64, r2: f64) -> Result<f64, MetricsError> {
    if r2 > 0.0 { Ok((d2 / r2).sqrt()) } else { Err(MetricsError::BlackReference) }
}

/// Relative L2 error `‖a − r‖₂ / ‖r‖₂` over all pixels and RGB channels.
pub fn rel_l2(a: &Image, r: &Image) -> Result<f64, MetricsError> {
    check_sizes(a, r)?;
    let (d2, r2) = squared_sums(a.pixels().iter().copied(), r.pixels().iter().copied());
    ratio(d2, r2)
}

/// [`rel_l2`] after averaging `k×k` pixel blocks of both images (`k = 1` is [`rel_l2`]).
pub fn rel_l2_blocks(a: &Image, r: &Image, k: u32) -> Result<f64, MetricsError> {
    check_sizes(a, r)?;
    if k == 0 {
        return Err(MetricsError::BlockSize(k));
    }
    let (ab, rb) = (block_average(a, k), block_average(r, k));
    let (d2, r2) = squared_sums(ab.into_iter(), rb.into_iter());
    ratio(d2, r2)
}

/// Averages of the `k×k` blocks of `img`, row-major; edge blocks average the pixels they hold.
fn block_average(img: &Image, k: u32) -> Vec<Vec4> {
    let (w, h) = (img.width(), img.height());
    let (bw, bh) = (w.div_ceil(k), h.div_ceil(k));
    let mut sums = vec![(Vec4::ZERO, 0u32); bw as usize * bh as usize];
    for y in 0..h {
        for x in 0..w {
            let s = &mut sums[((y / k) * bw + x / k) as usize];
            s.0 += img.get(x, y);
            s.1 += 1;
        }
    }
    sums.into_iter().map(|(s, n)| s / n as f32).collect()
}

/// Peak signal-to-noise ratio in dB with `peak = max(r)` over RGB; `+∞` when the images agree.
pub fn psnr(a: &Image, r: &Image) -> Result<f64, MetricsError> {
    check_sizes(a, r)?;
    let (d2, _) = squared_sums(a.pixels().iter().copied(), r.pixels().iter().copied());
    let peak = r.pixels().iter().map(|p| p.truncate().max_element()).fold(0.0f32, f32::max) as f64;
    if peak <= 0.0 {
        return Err(MetricsError::BlackReference);
    }
    let mse = d2 / (3.0 * a.pixels().len() as f64);
    Ok(if mse == 0.0 { f64::INFINITY } else { 10.0 * (peak * peak / mse).log10() })
}

/// Mean FLIP error of `a` against `r` on the documented tone map, in `[0, 1]`.
#[cfg(feature = "flip")]
pub fn flip_mean(a: &Image, r: &Image, settings: &FlipSettings) -> Result<f64, MetricsError> {
    check_sizes(a, r)?;
    let (w, h) = (r.width(), r.height());
    let to_flip = |img: &Image| nv_flip::FlipImageRgb8::with_data(w, h, &img.to_display8(settings.tone()));
    let map = nv_flip::flip(to_flip(r), to_flip(a), settings.pixels_per_degree);
    let errors = map.to_vec();
    Ok(errors.iter().map(|&e| e as f64).sum::<f64>() / errors.len() as f64)
}

/// relL2, PSNR and FLIP mean of `a` against `r`.
#[cfg(feature = "flip")]
pub fn compare(a: &Image, r: &Image, flip: &FlipSettings) -> Result<Comparison, MetricsError> {
    Ok(Comparison { rel_l2: rel_l2(a, r)?, psnr_db: psnr(a, r)?, flip_mean: flip_mean(a, r, flip)? })
}

/// The indices of the points on the Pareto front of `(cost, error)` pairs, both minimised,
/// cheapest first: a point is on the front when no other point is at most as costly and at
/// most as wrong while better in one of the two. Points with a non-finite value are never on
/// it; of equal points the first is kept.
#[must_use]
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> =
        (0..points.len()).filter(|&i| points[i].0.is_finite() && points[i].1.is_finite()).collect();
    // By cost, then error, then position: the first of a run of equal costs is its least error.
    order.sort_by(|&a, &b| {
        points[a].0.total_cmp(&points[b].0).then(points[a].1.total_cmp(&points[b].1)).then(a.cmp(&b))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in order {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// What [`pixel_faults`] finds wrong in an image on its own and against its reference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PixelFaults {
    /// Pixels with a NaN or infinite channel (alpha included).
    pub non_finite: usize,
    /// Pixels with a negative RGB channel or alpha.
    pub negative: usize,
    /// "Black holes": pixels the reference lights (luminance above a tenth of its brightest
    /// pixel's) that the image leaves below a hundredth of the reference's luminance.
    pub black_holes: usize,
}

impl PixelFaults {
    /// True when nothing was found.
    #[must_use]
    pub fn is_clean(&self) -> bool {
        *self == Self::default()
    }
}

/// Counts the pixels of `a` that no renderer should produce: non-finite or negative values,
/// and black holes where the reference `r` is lit ([`PixelFaults`]).
pub fn pixel_faults(a: &Image, r: &Image) -> Result<PixelFaults, MetricsError> {
    check_sizes(a, r)?;
    let peak = r.pixels().iter().map(|&p| luminance(p.truncate())).filter(|l| l.is_finite()).fold(0.0f32, f32::max);
    let mut faults = PixelFaults::default();
    for (&p, &q) in a.pixels().iter().zip(r.pixels()) {
        if !p.is_finite() {
            faults.non_finite += 1;
        } else if p.min_element() < 0.0 {
            faults.negative += 1;
        } else {
            let lr = luminance(q.truncate());
            if peak > 0.0 && lr > 0.1 * peak && luminance(p.truncate()) < 0.01 * lr {
                faults.black_holes += 1;
            }
        }
    }
    Ok(faults)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(w: u32, h: u32, f: impl Fn(u32, u32) -> Vec4) -> Image {
        Image::from_pixels(w, h, (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect())
            .unwrap()
    }

    #[test]
    fn rel_l2_of_a_scaled_image_is_the_scale_error() {
        let r = image(8, 6, |x, y| Vec4::new(x as f32, y as f32, 1.0, 0.5));
        let a = image(8, 6, |x, y| 1.1 * r.get(x, y).truncate().extend(0.0));
        assert!((rel_l2(&a, &r).unwrap() - 0.1).abs() < 1e-6);
        assert_eq!(rel_l2(&r, &r).unwrap(), 0.0);
    }

    #[test]
    fn blocks_remove_zero_mean_noise() {
        let r = image(8, 8, |_, _| Vec4::new(1.0, 1.0, 1.0, 1.0));
        // A checkerboard of ±0.5 averages out over every 2×2 block.
        let a = image(8, 8, |x, y| Vec4::splat(if (x + y) % 2 == 0 { 1.5 } else { 0.5 }));
        assert!((rel_l2(&a, &r).unwrap() - 0.5).abs() < 1e-6);
        assert!(rel_l2_blocks(&a, &r, 2).unwrap() < 1e-7);
        assert!((rel_l2_blocks(&a, &r, 1).unwrap() - 0.5).abs() < 1e-6);
        // 3×3 blocks on an 8×8 image: edge blocks are partial but still averaged, not dropped.
        assert!(rel_l2_blocks(&a, &r, 3).unwrap() > 0.0);
        assert_eq!(rel_l2_blocks(&a, &r, 0), Err(MetricsError::BlockSize(0)));
    }

    #[test]
    fn psnr_uses_the_reference_peak() {
        let r = image(4, 4, |x, _| Vec4::new(if x == 0 { 2.0 } else { 0.0 }, 0.0, 0.0, 1.0));
        let a = image(4, 4, |x, y| r.get(x, y) + Vec4::new(0.0, 0.02, 0.0, 0.0));
        // MSE = 0.02² / 3, peak 2.
        let expected = 10.0 * (4.0 / (0.0004f64 / 3.0)).log10();
        assert!((psnr(&a, &r).unwrap() - expected).abs() < 1e-3, "{}", psnr(&a, &r).unwrap());
        assert_eq!(psnr(&r, &r).unwrap(), f64::INFINITY);
    }

    #[test]
    fn mismatches_and_black_references_are_errors() {
        let r = image(4, 4, |_, _| Vec4::ONE);
        let a = image(4, 3, |_, _| Vec4::ONE);
        let e = rel_l2(&a, &r).unwrap_err();
        assert_eq!(e.to_string(), "image sizes differ: 4×3 vs reference 4×4");
        assert!(psnr(&a, &r).is_err());
        #[cfg(feature = "flip")]
        assert!(flip_mean(&a, &r, &FlipSettings::default()).is_err());
        let black = image(4, 4, |_, _| Vec4::ZERO);
        assert_eq!(rel_l2(&r, &black), Err(MetricsError::BlackReference));
    }

    #[cfg(feature = "flip")]
    #[test]
    fn flip_is_zero_for_equal_images_and_grows_with_the_difference() {
        let r = image(32, 32, |x, y| Vec4::new(x as f32 / 32.0, y as f32 / 32.0, 0.3, 1.0));
        let s = FlipSettings::default();
        assert_eq!(flip_mean(&r, &r, &s).unwrap(), 0.0);
        let near = image(32, 32, |x, y| r.get(x, y) * 1.05);
        let far = image(32, 32, |x, y| r.get(x, y) * 0.3);
        let (fn_, ff) = (flip_mean(&near, &r, &s).unwrap(), flip_mean(&far, &r, &s).unwrap());
        assert!(0.0 < fn_ && fn_ < ff && ff <= 1.0, "{fn_} {ff}");
        let c = compare(&near, &r, &s).unwrap();
        assert_eq!(c.flip_mean, fn_);
    }

    #[test]
    fn the_pareto_front_of_a_hand_made_set() {
        // (seconds, error): 1 and 3 are dominated (by 0 and by 2), 4 ties 2's cost with more
        // error, 5 is NaN, 6 equals 0 and comes later.
        let pts =
            [(1.0, 0.5), (2.0, 0.6), (3.0, 0.1), (4.0, 0.2), (3.0, 0.3), (f64::NAN, 0.0), (1.0, 0.5), (10.0, 0.01)];
        assert_eq!(pareto_front(&pts), vec![0, 2, 7]);
        assert!(pareto_front(&[]).is_empty());
        assert_eq!(pareto_front(&[(5.0, 1.0)]), vec![0]);
    }

    #[test]
    fn pixel_faults_find_nan_negative_and_black_holes() {
        let r = image(4, 1, |_, _| Vec4::new(1.0, 1.0, 1.0, 1.0));
        let a = Image::from_pixels(
            4,
            1,
            vec![Vec4::new(f32::NAN, 0.0, 0.0, 1.0), Vec4::new(-0.1, 1.0, 1.0, 1.0), Vec4::ZERO, Vec4::splat(0.9)],
        )
        .unwrap();
        let f = pixel_faults(&a, &r).unwrap();
        assert_eq!(f, PixelFaults { non_finite: 1, negative: 1, black_holes: 1 });
        assert!(pixel_faults(&r, &r).unwrap().is_clean());
    }
}
