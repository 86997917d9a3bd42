//! # kasumi-testkit
//!
//! What kasumi's tests share, in one dev-dependency, as wgpu's and vello's test harnesses do:
//!
//! - **The rule for missing tools**: a test that needs something the machine may lack (a GPU
//!   adapter, a display, Mitsuba 3) *skips* with a printed reason on a developer's machine and
//!   *fails* under `CI=true`, where CI installs everything ([`in_ci`], [`skip_or_fail`]).
//! - **The GPU context of tests** ([`gpu_context`]), under that rule.
//! - **Image comparison** ([`assert_images_close`]): relL2 and FLIP against bounds; on failure it
//!   writes `NAME-actual.png`, `NAME-expected.png` and `NAME-difference.png` (|a − e| × 16) into
//!   [`output_dir`] and names them in the panic, so a failing image test can be looked at.

use std::fmt::Display;
use std::path::{Path, PathBuf};

use glam::Vec4;
use kasumi_core::Image;
use kasumi_core::metrics::{FlipSettings, flip_mean, rel_l2};
use kasumi_gpu::{AdapterRequest, GpuContext};

/// True under `CI=true`: missing tools fail tests instead of skipping them.
#[must_use]
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// `test` cannot run here because of `why`: under `CI=true` that is a failure (a panic);
/// elsewhere it prints the reason and the caller returns (skips).
pub fn skip_or_fail(test: &str, why: impl Display) {
    assert!(!in_ci(), "{test}: CI=true and {why}");
    eprintln!("skipping {test}: {why}");
}

/// A GPU context on the adapter `KASUMI_ADAPTER` names (any with `FLOAT32_BLENDABLE`), or
/// `None` after [`skip_or_fail`] when there is none.
#[must_use]
pub fn gpu_context(test: &str) -> Option<GpuContext> {
    match GpuContext::new(&AdapterRequest::from_env()) {
        Ok(c) => Some(c),
        Err(e) => {
            skip_or_fail(test, format!("no GPU adapter: {e}"));
            None
        }
    }
}

/// True when a display is there (`DISPLAY` or `WAYLAND_DISPLAY`); otherwise [`skip_or_fail`].
#[must_use]
pub fn display(test: &str) -> bool {
    let has = |k: &str| std::env::var_os(k).is_some_and(|v| !v.is_empty());
    if has("DISPLAY") || has("WAYLAND_DISPLAY") {
        return true;
    }
    skip_or_fail(test, "no display (DISPLAY/WAYLAND_DISPLAY unset); run under `xvfb-run -a`");
    false
}

/// Where failing image tests write their images: `target/test-images/`.
#[must_use]
pub fn output_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/test-images");
    let _ = std::fs::create_dir_all(&dir);
    dir
}

/// Writes `image` as an 8-bit sRGB PNG over black at `exposure` stops.
pub fn write_png(path: &Path, image: &Image, exposure: f32) -> Result<(), image::ImageError> {
    let bytes = image.to_display8(kasumi_core::ToneMap { exposure, ..Default::default() });
    image::save_buffer(path, &bytes, image.width(), image.height(), image::ColorType::Rgb8)
}

/// relL2 and mean FLIP of `actual` against `expected` (both premultiplied radiance without the
/// background), which must be within `max_rel_l2` and `max_flip`. On failure the three images
/// are written to [`output_dir`] as `NAME-actual.png`, `NAME-expected.png` and
/// `NAME-difference.png`, and the panic names them. Returns `(rel_l2, flip)`.
pub fn assert_images_close(name: &str, actual: &Image, expected: &Image, max_rel_l2: f64, max_flip: f64) -> (f64, f64) {
    let rel = rel_l2(actual, expected).unwrap_or_else(|e| panic!("{name}: {e}"));
    let flip = flip_mean(actual, expected, &FlipSettings::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
    eprintln!("{name}: relL2 {rel:.3e}, FLIP mean {flip:.5}");
    if !(rel <= max_rel_l2 && flip <= max_flip) {
        let dir = output_dir();
        let diff: Vec<Vec4> = actual
            .pixels()
            .iter()
            .zip(expected.pixels())
            .map(|(a, e)| ((*a - *e).abs() * 16.0).truncate().extend(1.0))
            .collect();
        let diff = Image::from_pixels(actual.width(), actual.height(), diff).unwrap_or_else(|| expected.clone());
        for (suffix, img) in [("actual", actual), ("expected", expected), ("difference", &diff)] {
            let path = dir.join(format!("{name}-{suffix}.png"));
            if let Err(e) = write_png(&path, img, 0.0) {
                eprintln!("{}: {e}", path.display());
            }
        }
        panic!(
            "{name}: relL2 {rel:.3e} (max {max_rel_l2}), FLIP mean {flip:.5} (max {max_flip}); \
             {name}-actual.png, -expected.png and -difference.png are in {}",
            dir.display()
        );
    }
    (rel, flip)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failing_comparison_writes_its_images_and_a_passing_one_does_not() {
        let e = Image::from_pixels(4, 4, vec![Vec4::new(1.0, 0.5, 0.25, 1.0); 16]).unwrap();
        let a = Image::from_pixels(4, 4, vec![Vec4::new(1.2, 0.5, 0.25, 1.0); 16]).unwrap();
        let (rel, _) = assert_images_close("testkit-pass", &e, &e, 0.0, 0.0);
        assert_eq!(rel, 0.0);
        assert!(!output_dir().join("testkit-pass-actual.png").exists());
        let failed = std::panic::catch_unwind(|| assert_images_close("testkit-fail", &a, &e, 0.01, 1.0));
        assert!(failed.is_err());
        for suffix in ["actual", "expected", "difference"] {
            let path = output_dir().join(format!("testkit-fail-{suffix}.png"));
            assert!(path.is_file(), "{}", path.display());
            std::fs::remove_file(path).unwrap();
        }
    }
}
