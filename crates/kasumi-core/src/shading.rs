//! The source term `J(x, ωv)` of docs/model.md §2.2, shared by the reference ray marcher and the
//! splat path so that both shade with the same code:
//!
//! `J = Ie + Amb + Σi Li·Ti · f(ωl,i, ωv)`
//!
//! with `f = Λ·p(−ωl·ωv)` for phase media and `σ·Kd + τ·Ks` for Phong voxels.

use glam::Vec3;

use crate::scene::volume::trilinear;
use crate::scene::{Grid, Material, MaterialKind};

/// Light arriving at a point from one light, after its shadow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightSample {
    /// Unit direction from the point towards the light (ωl).
    pub towards: Vec3,
    /// `Li·Ti`: unshadowed incident scale times shadow transmittance.
    pub radiance: Vec3,
}

/// `Ie(x)` of `material` at unit-cube position `u` of `grid` (before any density factor).
///
/// Per-voxel emission (the grid's emission channel, or the temperature map applied to the
/// temperature channel) is evaluated *at the cells* and interpolated weighted by density:
/// `Ie(x) = trilinear(ρi·Iei) / trilinear(ρi)`, so that the emitted power `γρ·Ie` is the
/// trilinear field of the cells' emitted powers. Interpolating the temperature first and
/// mapping after would let the zero-padded border (0 K) put out every particle's glow in its
/// outer half cell, and would make a splat (one voxel, one colour) unable to converge to it.
/// At a cell centre this is exactly that cell's `Iei`, which is what the view pass draws.
#[must_use]
pub fn emission_at(material: &Material, grid: &Grid, u: Vec3) -> Vec3 {
    let per_cell = grid.emission().is_some() || matches!(material.kind, MaterialKind::Temperature { .. });
    if !per_cell || material.emission == Vec3::ZERO {
        return material.emission;
    }
    let rho = grid.density();
    let weight = trilinear(grid.dims(), u, |i| rho[i]);
    if weight <= 0.0 {
        return Vec3::ZERO;
    }
    material.emission * trilinear(grid.dims(), u, |i| cell_emission(material, grid, i) * rho[i]) / weight
}

/// Cell `i`'s per-voxel emission factor, before the material's `emission`: the grid's emission
/// channel (or 1) times, for [`MaterialKind::Temperature`], the temperature map of its
/// temperature channel.
#[must_use]
pub fn cell_emission(material: &Material, grid: &Grid, i: usize) -> Vec3 {
    let e = grid.emission().map_or(Vec3::ONE, |e| e[i]);
    match &material.kind {
        MaterialKind::Temperature { map } => e * map.eval(grid.temperature().map_or(0.0, |t| t[i])),
        _ => e,
    }
}

/// The source per unit extinction `J` (for absorbing materials) given the emission `ie`,
/// the world outward unit normal (Phong only; zero where undefined), the unit direction
/// towards the eye `omega_v`, and the shadowed lights. For [`MaterialKind::Emissive`] this is
/// just `ie` (emission per unit `γρ` length).
#[must_use]
pub fn source(
    material: &Material,
    ambient: Vec3,
    ie: Vec3,
    normal: Vec3,
    omega_v: Vec3,
    lights: &[LightSample],
) -> Vec3 {
    match &material.kind {
        MaterialKind::Phase { albedo, phase } => {
            let scattered: Vec3 = lights.iter().map(|l| l.radiance * phase.eval(-l.towards.dot(omega_v))).sum();
            ie + *albedo * (ambient + scattered)
        }
        MaterialKind::Phong { kd, ks, shininess } => {
            let mut acc = ie + *kd * ambient;
            if normal != Vec3::ZERO {
                for l in lights {
                    let sigma = normal.dot(l.towards).max(0.0);
                    let h = (omega_v + l.towards).normalize_or_zero();
                    let tau = normal.dot(h).max(0.0).powf(*shininess);
                    acc += l.radiance * (sigma * *kd + tau * *ks);
                }
            }
            acc
        }
        MaterialKind::AbsorbingEmissive | MaterialKind::Emissive | MaterialKind::Temperature { .. } => ie,
    }
}

/// True when the material's `J` depends on the lights (so the light pass must visit it).
#[must_use]
pub fn is_lit(material: &Material) -> bool {
    matches!(material.kind, MaterialKind::Phase { .. } | MaterialKind::Phong { .. })
}
