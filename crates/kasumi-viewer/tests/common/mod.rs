//! Shared by the window tests: the display check and the image comparison.

use std::path::Path;

use glam::Vec4;
use kasumi_core::Image;
use kasumi_core::io::image_io::srgb8_to_linear;
use kasumi_core::metrics::{FlipSettings, flip_mean};

/// FLIP mean the view region may differ from a direct render by (docs/viewer.md).
pub const FLIP_BOUND: f64 = 0.05;

/// True when a display is there. Without one the test fails under `CI=true` and is skipped
/// with a printed reason elsewhere.
pub fn display_or_skip(test: &str) -> bool {
    kasumi_testkit::display(test)
}

/// A window that could not open: a failure under `CI=true`, a printed skip elsewhere.
pub fn window_failed_or_skip(test: &str, e: &kasumi_viewer::ViewerError) {
    kasumi_testkit::skip_or_fail(test, e);
}

/// Prints where the window drew the splats; under `CI=true` (lavapipe's Vulkan adapter has
/// `FLOAT32_BLENDABLE`) it must be the paint callback on egui's device, not the image path.
pub fn check_backend(test: &str, backend: &str) {
    println!("{test}: {backend}");
    if kasumi_testkit::in_ci() {
        assert!(backend.starts_with("GPU view on egui's device"), "{test}: the window fell back: {backend}");
    }
}

/// An 8-bit sRGB PNG as an opaque linear image.
pub fn read_png(path: &Path) -> Image {
    let png = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8();
    let pixels = png
        .pixels()
        .map(|p| Vec4::new(srgb8_to_linear(p[0]), srgb8_to_linear(p[1]), srgb8_to_linear(p[2]), 1.0))
        .collect();
    Image::from_pixels(png.width(), png.height(), pixels).expect("sizes match")
}

/// `image` through the viewer's (and PNG output's) tone map, back as an opaque linear image.
pub fn tone_mapped(image: &Image, background: glam::Vec3, exposure: f32) -> Image {
    let rgb = image.to_display8(kasumi_core::ToneMap { background, exposure, ..Default::default() });
    let pixels = rgb
        .chunks_exact(3)
        .map(|c| Vec4::new(srgb8_to_linear(c[0]), srgb8_to_linear(c[1]), srgb8_to_linear(c[2]), 1.0))
        .collect();
    Image::from_pixels(image.width(), image.height(), pixels).expect("sizes match")
}

/// FLIP mean between the screenshot and the tone-mapped direct render (both opaque, so the
/// FLIP tone map's background plays no part).
pub fn flip(shot: &Image, direct: &Image) -> f64 {
    flip_mean(shot, direct, &FlipSettings::default()).expect("same size")
}

/// Fraction of pixels where the direct render has `alpha > 0.05`: guards against a test
/// passing on an empty frame.
pub fn coverage(direct: &Image) -> f64 {
    direct.pixels().iter().filter(|p| p.w > 0.05).count() as f64 / direct.pixels().len() as f64
}
