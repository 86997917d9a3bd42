//! Procedural grids: analytic density fields sampled at cell centres.
//!
//! Every builder samples its field at the cell centres `((i + 0.5) / n, …)` of the unit cube
//! (the grid convention of docs/model.md §2.1), so a grid built here at several resolutions
//! converges to the same continuous field as `n` grows: the property the splat method's
//! convergence test needs ([`sample_unit`] with [`asymmetric`] at 16³, 32³, 64³).

use glam::{UVec3, Vec3};

use crate::error::ModelError;
use crate::scene::{Grid, Transform};

/// A grid of constant `density` everywhere (a homogeneous box).
pub fn constant_box(dims: UVec3, density: f32) -> Result<Grid, ModelError> {
    check_nonneg("density", density)?;
    sample_unit(dims, |_| density)
}

/// A sphere of `density` centred in the unit cube: constant out to radius `radius − falloff`,
/// then a smoothstep down to zero at `radius` (radii in unit-cube units, `0 ≤ falloff ≤
/// radius ≤ 0.5` keeps it inside the box).
pub fn smooth_sphere(dims: UVec3, radius: f32, falloff: f32, density: f32) -> Result<Grid, ModelError> {
    check_nonneg("density", density)?;
    if !(radius.is_finite() && radius > 0.0) {
        return Err(ModelError::new("radius", format!("{radius} must be a finite number > 0")));
    }
    if !(falloff.is_finite() && (0.0..=radius).contains(&falloff)) {
        return Err(ModelError::new("falloff", format!("{falloff} must be in [0, radius = {radius}]")));
    }
    let inner = radius - falloff;
    sample_unit(dims, |u| {
        let r = (u - Vec3::splat(0.5)).length();
        if r <= inner {
            density
        } else if r >= radius {
            0.0
        } else {
            let s = (radius - r) / falloff;
            density * s * s * (3.0 - 2.0 * s)
        }
    })
}

/// An isotropic Gaussian `peak · exp(−|u − ½|² / 2s²)` centred in the unit cube, `s = sigma`
/// in unit-cube units.
pub fn gaussian_blob(dims: UVec3, sigma: f32, peak: f32) -> Result<Grid, ModelError> {
    check_nonneg("peak", peak)?;
    if !(sigma.is_finite() && sigma > 0.0) {
        return Err(ModelError::new("sigma", format!("{sigma} must be a finite number > 0")));
    }
    let k = 0.5 / (sigma * sigma);
    sample_unit(dims, |u| peak * (-k * (u - Vec3::splat(0.5)).length_squared()).exp())
}

/// A smooth analytic field with no mirror symmetry on any axis, in `[0, 1]`, vanishing with
/// zero slope on the faces of the unit cube (so the zero-padded fade changes nothing as the
/// resolution grows): a window `(sin πx · sin πy · sin πz)²` times a linear ramp in x and y,
/// plus an off-centre lobe at `(0.68, 0.32, 0.6)`. A mirrored or transposed axis in any
/// renderer shows up as a visibly different image.
#[must_use]
pub fn asymmetric(u: Vec3) -> f32 {
    use core::f32::consts::PI;
    let s = (PI * u).to_array().map(f32::sin);
    let window = (s[0] * s[1] * s[2]).powi(2);
    let ramp = (0.25 + 0.55 * u.x) * (0.6 + 0.4 * u.y) * (1.1 - 0.2 * u.z);
    let lobe = (-(u - Vec3::new(0.68, 0.32, 0.6)).length_squared() / 0.02).exp();
    (window * (ramp + 0.6 * lobe)).clamp(0.0, 1.0)
}

/// [`asymmetric`] sampled at `dims` and scaled by `density`.
pub fn asymmetric_field(dims: UVec3, density: f32) -> Result<Grid, ModelError> {
    check_nonneg("density", density)?;
    sample_unit(dims, |u| density * asymmetric(u))
}

/// Samples `f(u)` at the cell centres `u` of the unit cube.
pub fn sample_unit(dims: UVec3, f: impl Fn(Vec3) -> f32) -> Result<Grid, ModelError> {
    Grid::from_fn(dims, f)
}

/// Samples a world-space field `f(x)` at the world positions of the cell centres of a grid
/// placed by `transform`.
pub fn sample_world(dims: UVec3, transform: &Transform, f: impl Fn(Vec3) -> f32) -> Result<Grid, ModelError> {
    Grid::from_fn(dims, |u| f(transform.to_world(u)))
}

fn check_nonneg(name: &str, v: f32) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::new(name, format!("{v} must be a finite number ≥ 0")))
    }
}
