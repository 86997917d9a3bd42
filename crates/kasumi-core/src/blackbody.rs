//! Blackbody colour: Planck's law integrated against the CIE 1931 colour-matching functions
//! (Wyman, Sloan and Shirley 2013 multi-lobe fits), to linear Rec.709 RGB.

use glam::Vec3;

fn cie_xyz(lambda_nm: f32) -> Vec3 {
    let g = |x: f32, mu: f32, s1: f32, s2: f32| {
        let t = (x - mu) / if x < mu { s1 } else { s2 };
        (-0.5 * t * t).exp()
    };
    let l = lambda_nm;
    Vec3::new(
        1.056 * g(l, 599.8, 37.9, 31.0) + 0.362 * g(l, 442.0, 16.0, 26.7) - 0.065 * g(l, 501.1, 20.4, 26.2),
        0.821 * g(l, 568.8, 46.9, 40.5) + 0.286 * g(l, 530.9, 16.3, 31.1),
        1.217 * g(l, 437.0, 11.8, 36.0) + 0.681 * g(l, 459.0, 26.0, 13.8),
    )
}

fn planck(lambda_nm: f32, kelvin: f32) -> f32 {
    const C2: f32 = 1.438_777e7; // h·c/k in nm·K
    let l = lambda_nm;
    1.0 / (l.powi(5) * ((C2 / (l * kelvin)).exp() - 1.0))
}

/// Table range and step of [`chromaticity_rgb`], kelvin.
const TABLE_MIN: f32 = 400.0;
const TABLE_MAX: f32 = 40_000.0;
const TABLE_STEP: f32 = 25.0;

/// Linear Rec.709 colour of a blackbody at `kelvin`, scaled to unit luminance (Y = 1).
///
/// Interpolated linearly in a table of [`chromaticity_rgb_exact`] built on first use (the
/// renderers call this per sample; the spectral integral costs ~80 exponentials). The
/// chromaticity varies slowly: the table stays within 10⁻³ of the largest channel (a test).
/// Temperatures outside 400–40,000 K take the colour at the nearer end.
#[must_use]
pub fn chromaticity_rgb(kelvin: f32) -> Vec3 {
    static TABLE: std::sync::OnceLock<Vec<Vec3>> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let n = ((TABLE_MAX - TABLE_MIN) / TABLE_STEP) as usize + 1;
        (0..n).map(|i| chromaticity_rgb_exact(TABLE_MIN + i as f32 * TABLE_STEP)).collect()
    });
    let x = ((kelvin.clamp(TABLE_MIN, TABLE_MAX) - TABLE_MIN) / TABLE_STEP).min((table.len() - 1) as f32);
    let i = (x as usize).min(table.len() - 2);
    let f = x - i as f32;
    table[i].lerp(table[i + 1], f)
}

/// [`chromaticity_rgb`] by the spectral integral itself (380–780 nm in 5 nm steps).
#[must_use]
pub fn chromaticity_rgb_exact(kelvin: f32) -> Vec3 {
    let kelvin = kelvin.max(100.0);
    let mut xyz = Vec3::ZERO;
    let mut l = 380.0;
    while l <= 780.0 {
        xyz += cie_xyz(l) * planck(l, kelvin);
        l += 5.0;
    }
    let xyz = xyz / xyz.y.max(f32::MIN_POSITIVE);
    let rgb = Vec3::new(
        3.240_97 * xyz.x - 1.537_383 * xyz.y - 0.498_611 * xyz.z,
        -0.969_244 * xyz.x + 1.875_968 * xyz.y + 0.041_555 * xyz.z,
        0.055_63 * xyz.x - 0.203_977 * xyz.y + 1.056_972 * xyz.z,
    );
    // Out-of-gamut reds at low temperature: clip negatives, keep luminance 1.
    let rgb = rgb.max(Vec3::ZERO);
    rgb / crate::image::luminance(rgb).max(f32::MIN_POSITIVE)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn low_temperatures_are_red_high_are_blue() {
        let warm = chromaticity_rgb(1500.0);
        let cool = chromaticity_rgb(12000.0);
        assert!(warm.x > warm.z * 5.0, "{warm}");
        assert!(cool.z > cool.x, "{cool}");
        let d65ish = chromaticity_rgb(6504.0);
        assert!((d65ish.x / d65ish.z - 1.0).abs() < 0.15, "{d65ish}");
    }

    #[test]
    fn table_matches_the_integral() {
        for k in [500.0, 812.3, 1000.0, 1234.5, 1800.0, 2500.0, 6504.0, 15000.0] {
            let (t, e) = (chromaticity_rgb(k), chromaticity_rgb_exact(k));
            assert!((t - e).abs().max_element() < 1e-3 * e.max_element().max(1.0), "{k} K: {t} vs {e}");
        }
    }
}
