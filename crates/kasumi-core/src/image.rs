//! The core's image type and the documented view transforms.
//!
//! An [`Image`] holds premultiplied linear radiance without the background and
//! `alpha = 1 − T`, the transmittance of the whole ray: what EXR files and engine targets get.
//! 8-bit output ([`ToneMap`]) composites the background under it, scales by `2^exposure` and
//! applies a [`ViewTransform`]:
//!
//! - [`ViewTransform::Standard`] clamps to `[0, 1]` and applies the sRGB transfer function
//!   (IEC 61966-2-1). Radiance above 1 clips to white in each channel on its own, so bright
//!   fire turns flat yellow-white.
//! - [`ViewTransform::Agx`] is Troy Sobotka's AgX (the default view of Blender 4): an inset
//!   matrix pulls each colour towards the achromatic axis, a log2 encoding maps
//!   `[0.18·2^−10, 0.18·2^6.5]` (16.5 stops around middle grey) onto `[0, 1]`, a sigmoid
//!   (the exact two-sided curve of Sobotka's default look, not a polynomial fit) gives the
//!   display-encoded value, and the outset matrix (the inset's inverse) restores the hue. Bright
//!   colours desaturate towards white as film does instead of clipping, so fire keeps its
//!   gradient from red to yellow; middle grey `0.18` displays as `0.5`.
//!
//! The viewer's `tonemap.wgsl` implements both, pixel for pixel the same, so PNGs, the viewer
//! and FLIP all see one tone map. FLIP always uses [`ViewTransform::Standard`] so errors are
//! comparable between scenes whatever view they choose.
//!
//! Sources: T. Sobotka, *AgX* (github.com/sobotka/AgX, 2023); the inset and outset matrices as
//! Blender ships them; the closed form of the sigmoid from its parametric definition.

use glam::{Mat3, Vec3, Vec4};

/// Premultiplied linear RGBA, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    width: u32,
    height: u32,
    pixels: Vec<Vec4>,
}

impl Image {
    /// A transparent black image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, pixels: vec![Vec4::ZERO; width as usize * height as usize] }
    }

    /// An image from row-major pixels; `None` when the length does not match.
    #[must_use]
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<Vec4>) -> Option<Self> {
        (pixels.len() == width as usize * height as usize).then_some(Self { width, height, pixels })
    }

    /// Width in pixels.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Row-major pixels.
    #[must_use]
    pub fn pixels(&self) -> &[Vec4] {
        &self.pixels
    }

    /// Row-major pixels, mutable.
    pub fn pixels_mut(&mut self) -> &mut [Vec4] {
        &mut self.pixels
    }

    /// Pixel `(x, y)`.
    #[must_use]
    pub fn get(&self, x: u32, y: u32) -> Vec4 {
        self.pixels[(y * self.width + x) as usize]
    }

    /// Sets pixel `(x, y)`.
    pub fn set(&mut self, x: u32, y: u32, v: Vec4) {
        self.pixels[(y * self.width + x) as usize] = v;
    }

    /// Radiance over `background`: `rgb + (1 − α)·background`.
    #[must_use]
    pub fn over(&self, background: Vec3) -> Vec<Vec3> {
        self.pixels.iter().map(|p| p.truncate() + (1.0 - p.w) * background).collect()
    }

    /// 8-bit display-encoded RGB bytes of the image through `tone`.
    #[must_use]
    pub fn to_display8(&self, tone: ToneMap) -> Vec<u8> {
        self.over(tone.background).into_iter().flat_map(|c| tone_map(c, tone.exposure, tone.view)).collect()
    }
}

/// How radiance becomes a display value, after the exposure (see the module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ViewTransform {
    /// Clamp to `[0, 1]` and the sRGB transfer function.
    #[default]
    Standard,
    /// AgX: a log encoding and a sigmoid that desaturate highlights instead of clipping them.
    Agx,
}

impl ViewTransform {
    /// Every transform with the name the scene file, `--view` and the viewer use.
    pub const ALL: [(Self, &'static str); 2] = [(Self::Standard, "standard"), (Self::Agx, "agx")];

    /// The display-encoded value in `[0, 1]` of linear radiance `c` (already exposed): what
    /// an 8-bit file stores, before rounding.
    #[must_use]
    pub fn display(self, c: Vec3) -> Vec3 {
        match self {
            Self::Standard => c.clamp(Vec3::ZERO, Vec3::ONE).to_array().map(srgb_encode).into(),
            Self::Agx => agx(c),
        }
    }

    /// True for [`Self::Standard`], the default a scene file may leave out.
    #[must_use]
    pub fn is_standard(&self) -> bool {
        *self == Self::Standard
    }

    /// The name the scene file and `--view` use.
    #[must_use]
    pub fn name(self) -> &'static str {
        Self::ALL.iter().find(|(v, _)| *v == self).map_or("standard", |(_, n)| n)
    }
}

/// How 8-bit output composites, exposes and encodes the image.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ToneMap {
    /// Linear RGB radiance behind the image.
    pub background: Vec3,
    /// Stops: radiance × `2^exposure` before the view transform.
    pub exposure: f32,
    /// The view transform.
    pub view: ViewTransform,
}

impl ToneMap {
    /// The scene's own background, film exposure and view transform.
    #[must_use]
    pub fn of(scene: &crate::Scene) -> Self {
        Self { background: scene.background, exposure: scene.film.exposure, view: scene.film.view }
    }
}

/// The documented tone map of one pixel already over its background: `c · 2^exposure` through
/// `view`, rounded to 8 bits.
#[must_use]
pub fn tone_map(c: Vec3, exposure: f32, view: ViewTransform) -> [u8; 3] {
    view.display(c * exposure.exp2()).to_array().map(|e| (e.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
}

/// Rec. 709 (sRGB primaries) luminance of linear RGB.
#[must_use]
pub(crate) fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// The sRGB transfer function (IEC 61966-2-1) of a value in `[0, 1]`.
#[must_use]
pub fn srgb_encode(v: f32) -> f32 {
    if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 }
}

/// AgX's log2 range around middle grey: `log2(0.18) − 10` and `log2(0.18) + 6.5` stops.
const AGX_MIN_EV: f32 = -12.473_931;
const AGX_MAX_EV: f32 = 4.026_069;

/// The inset matrix, as Blender's AgX base ships it.
const AGX_INSET: Mat3 = Mat3::from_cols(
    Vec3::new(0.842_401_1, 0.042_401_07, 0.042_401_07),
    Vec3::new(0.078_436_5, 0.878_436_5, 0.078_436_5),
    Vec3::new(0.079_162_43, 0.079_162_43, 0.879_162_4),
);

/// The outset matrix: the inverse of [`AGX_INSET`].
const AGX_OUTSET: Mat3 = Mat3::from_cols(
    Vec3::new(1.196_998_7, -0.053_001_34, -0.053_001_34),
    Vec3::new(-0.098_045_63, 1.151_954_4, -0.098_045_63),
    Vec3::new(-0.098_953_03, -0.098_953_03, 1.151_047),
);

/// AgX of exposed linear Rec. 709 radiance, display-encoded.
fn agx(c: Vec3) -> Vec3 {
    let inset = AGX_INSET * c.max(Vec3::ZERO);
    // log2(0) is −∞, which the clamp maps to the curve's black end.
    let encoded = inset.to_array().map(|v| ((v.log2() - AGX_MIN_EV) / (AGX_MAX_EV - AGX_MIN_EV)).clamp(0.0, 1.0));
    (AGX_OUTSET * Vec3::from_array(encoded.map(agx_sigmoid))).clamp(Vec3::ZERO, Vec3::ONE)
}

/// AgX's default-look sigmoid on the log-encoded value `x ∈ [0, 1]`, in closed form: a curve of
/// slope 2 through `(20/33, 1/2)` (middle grey), `2(x − p) / (1 + a|x − p|^b)^(1/b) + 1/2`, with
/// the toe's and the shoulder's powers and scales chosen so it meets `(0, 0)` and `(1, 1)`.
#[must_use]
pub fn agx_sigmoid(x: f32) -> f32 {
    const PIVOT: f32 = 20.0 / 33.0;
    // (power, scale): the toe below the pivot, the shoulder above.
    let (b, a) = if x < PIVOT { (3.0, 59.507_874) } else { (3.25, 69.862_79) };
    let d = x - PIVOT;
    0.5 + 2.0 * d * (1.0 + a * d.abs().powf(b)).powf(-1.0 / b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// B. Wrensch's published 6th-order fit of AgX's default-look curve ("Minimal AgX
    /// implementation", iolite engine, 2023), fitted to the LUT Blender ships with a mean
    /// squared error of 3.7e-6.
    fn published_fit(x: f32) -> f32 {
        let x = f64::from(x);
        (15.5 * x.powi(6) - 40.14 * x.powi(5) + 31.96 * x.powi(4) - 6.868 * x.powi(3) + 0.4298 * x * x + 0.1191 * x
            - 0.00232) as f32
    }

    #[test]
    fn the_agx_curve_matches_the_published_fit() {
        let (mut worst, mut squares) = (0.0f32, 0.0f64);
        for i in 0..=1000 {
            let x = i as f32 / 1000.0;
            let d = agx_sigmoid(x) - published_fit(x);
            worst = worst.max(d.abs());
            squares += f64::from(d * d);
        }
        // The fit's own residual against the LUT is of this order; a wrong constant is not.
        assert!(worst < 0.0065, "largest difference {worst}");
        assert!(squares / 1001.0 < 1e-5, "mean squared difference {}", squares / 1001.0);
        // Black, middle grey (log-encoded at 10 of 16.5 stops) and white are exact.
        assert!(agx_sigmoid(0.0).abs() < 1e-4 && (agx_sigmoid(1.0) - 1.0).abs() < 1e-4);
        assert!((agx_sigmoid(20.0 / 33.0) - 0.5).abs() < 1e-6);
        let mut last = agx_sigmoid(0.0);
        for i in 1..=100 {
            let y = agx_sigmoid(i as f32 / 100.0);
            assert!(y > last, "monotone at {i}");
            last = y;
        }
    }

    #[test]
    fn agx_outset_inverts_the_inset() {
        let product = AGX_OUTSET * AGX_INSET;
        assert!(product.abs_diff_eq(Mat3::IDENTITY, 2e-6), "{product}");
        // Rows summing to one keep greys grey.
        let grey = AGX_INSET * Vec3::splat(0.5);
        assert!((grey - Vec3::splat(0.5)).abs().max_element() < 1e-6, "{grey}");
    }

    #[test]
    fn agx_shows_middle_grey_at_half_and_rolls_highlights_off_to_white() {
        assert_eq!(tone_map(Vec3::splat(0.18), 0.0, ViewTransform::Agx), [128; 3]);
        assert_eq!(tone_map(Vec3::ZERO, 0.0, ViewTransform::Agx), [0; 3]);
        // Standard clips a bright orange to saturated yellow; AgX keeps it below white, ordered
        // like the radiance, and lifts the blue channel (desaturation, as film does).
        let fire = Vec3::new(4.0, 1.2, 0.1);
        assert_eq!(tone_map(fire, 0.0, ViewTransform::Standard)[..2], [255, 255]);
        let [r, g, b] = tone_map(fire, 0.0, ViewTransform::Agx);
        assert!(r > g && g > b && b > 0 && r < 255, "{r} {g} {b}");
        // One stop more is brighter in every channel until white.
        let brighter = tone_map(fire, 1.0, ViewTransform::Agx);
        assert!(brighter.iter().zip([r, g, b]).all(|(x, y)| *x >= y) && brighter != [r, g, b]);
        assert_eq!(tone_map(Vec3::splat(1e6), 0.0, ViewTransform::Agx), [255; 3]);
    }

    #[test]
    fn the_standard_view_is_the_clamped_srgb_curve() {
        assert_eq!(tone_map(Vec3::new(0.0, 0.5, 2.0), 0.0, ViewTransform::Standard), [0, 188, 255]);
        assert_eq!(tone_map(Vec3::splat(0.25), 1.0, ViewTransform::Standard), [188; 3]);
        for (view, name) in ViewTransform::ALL {
            assert_eq!(view.name(), name);
        }
    }
}
