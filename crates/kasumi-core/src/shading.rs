//! The source term `J(x, ωv)` of DESIGN.md §2, shared by the reference ray marcher and the
//! splat path so that both shade with the same code:
//!
//! `J = Ie + Amb + Σi Li·Ti · f(ωl,i, ωv)`
//!
//! with `f = Λ·p(−ωl·ωv)` for phase media and `σ·Kd + τ·Ks` for Phong voxels.

use glam::Vec3;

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
#[must_use]
pub fn emission_at(material: &Material, grid: &Grid, u: Vec3) -> Vec3 {
    let base = material.emission * grid.sample_emission(u);
    match &material.kind {
        MaterialKind::Temperature { map } => base * map.eval(grid.sample_temperature(u)),
        _ => base,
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
