//! The core's image type and the documented tone map.
//!
//! An [`Image`] holds premultiplied linear radiance without the background and
//! `alpha = 1 − T`, the transmittance of the whole ray: what EXR files and engine targets get.
//! 8-bit output composites the background under it, scales by `2^exposure`, clamps to
//! `[0, 1]` and applies the sRGB transfer function ([`tone_map`]): the one tone map that
//! PNGs, FLIP and the viewer use.

use glam::{Vec3, Vec4};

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

    /// 8-bit sRGB RGB bytes of the image over `background` at `exposure` stops.
    #[must_use]
    pub fn to_srgb8(&self, background: Vec3, exposure: f32) -> Vec<u8> {
        self.over(background).into_iter().flat_map(|c| tone_map(c, exposure)).collect()
    }
}

/// The documented tone map: `c · 2^exposure`, clamped to `[0, 1]`, sRGB-encoded, rounded.
#[must_use]
pub fn tone_map(c: Vec3, exposure: f32) -> [u8; 3] {
    let s = c * exposure.exp2();
    let enc = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        let e = if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
        (e * 255.0 + 0.5) as u8
    };
    [enc(s.x), enc(s.y), enc(s.z)]
}
