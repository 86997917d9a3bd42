//! Materials: what a unit of density does to light (docs/model.md §2.2).

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::ModelError;

/// How a volume's density interacts with light.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Name for messages and the viewer.
    pub name: String,
    /// Extinction per unit density, `σt = γ·ρ` (world units⁻¹); for [`MaterialKind::Emissive`]
    /// the emission per unit length is `γ·ρ·Ie` instead.
    pub gamma: f32,
    /// The source term.
    pub kind: MaterialKind,
    /// `Ie`, linear RGB: emitted radiance per unit extinction (per unit length for
    /// [`MaterialKind::Emissive`]). Multiplied by the grid's emission channel where present,
    /// and by the temperature map for [`MaterialKind::Temperature`].
    #[serde(default)]
    pub emission: Vec3,
    /// Monotone density→density map applied to what the volume writes into shadows.
    #[serde(default)]
    pub attenuation: Option<AttenuationCurve>,
}

/// The source per unit extinction `J` of a material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum MaterialKind {
    /// A scattering medium (clouds, smoke): `f = Λ·p(cos θ)`, ambient `Λ·Ia`.
    Phase {
        /// Single-scattering albedo Λ, each channel in `[0, 1]`.
        albedo: Vec3,
        /// Phase function.
        phase: Phase,
    },
    /// The paper's voxels with normals: `f = σ·Kd + τ·Ks`, σ = max(n·ωl, 0),
    /// τ = max(n·h, 0)^shininess, h = normalize(ωv + ωl); not normalised per steradian.
    /// Ambient `Kd·Ia`.
    Phong {
        /// Diffuse reflectance.
        kd: Vec3,
        /// Specular reflectance.
        ks: Vec3,
        /// Phong exponent (≥ 0).
        shininess: f32,
    },
    /// Absorbing and emitting, no scattering: `J = Ie`.
    AbsorbingEmissive,
    /// Emits `γ·ρ·Ie` per unit length and absorbs nothing: casts no shadow, takes nothing out
    /// of a ray (lightning).
    Emissive,
    /// Fire: absorbing, `J = Ie ⊙ map(T)` with `T` the grid's temperature channel.
    Temperature {
        /// Temperature → emitted colour.
        map: TemperatureMap,
    },
}

impl Material {
    /// True when the material is part of the extinction `σt` (everything but
    /// [`MaterialKind::Emissive`]).
    #[must_use]
    pub fn absorbs(&self) -> bool {
        !matches!(self.kind, MaterialKind::Emissive)
    }

    /// The attenuation curve `c(ρ)` (identity without one).
    #[must_use]
    pub fn attenuate(&self, rho: f32) -> f32 {
        self.attenuation.as_ref().map_or(rho, |c| c.eval(rho))
    }

    /// Checks parameter ranges; `path` prefixes the field named in the error.
    pub fn validate(&self, path: &str) -> Result<(), ModelError> {
        let at = |f: &str| format!("{path}.{f}");
        finite_nonneg(&at("gamma"), self.gamma)?;
        finite_nonneg_rgb(&at("emission"), self.emission)?;
        match &self.kind {
            MaterialKind::Phase { albedo, phase } => {
                finite_nonneg_rgb(&at("albedo"), *albedo)?;
                if albedo.max_element() > 1.0 {
                    return Err(ModelError::new(
                        at("albedo"),
                        format!("{albedo} has a channel above 1; albedo is in [0, 1]"),
                    ));
                }
                phase.validate(&at("phase"))?;
            }
            MaterialKind::Phong { kd, ks, shininess } => {
                finite_nonneg_rgb(&at("kd"), *kd)?;
                finite_nonneg_rgb(&at("ks"), *ks)?;
                finite_nonneg(&at("shininess"), *shininess)?;
            }
            MaterialKind::Temperature { map } => map.validate(&at("map"))?,
            MaterialKind::AbsorbingEmissive | MaterialKind::Emissive => {}
        }
        if let Some(c) = &self.attenuation {
            c.validate(&at("attenuation"))?;
        }
        Ok(())
    }
}

/// Phase functions, normalised over the sphere; `cos θ = −ωl·ωv`, θ = 0 forward.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Phase {
    /// `1 / 4π`.
    Isotropic,
    /// `3 / 16π · (1 + cos²θ)` (angular shape only, no λ⁻⁴ colour).
    Rayleigh,
    /// Henyey–Greenstein, `|g| < 1`, g > 0 forward.
    HenyeyGreenstein {
        /// Asymmetry.
        g: f32,
    },
    /// The cloud blend `w·Rayleigh + (1 − w)·HG(g)`.
    RayleighHg {
        /// Rayleigh weight w in `[0, 1]`.
        rayleigh_weight: f32,
        /// HG asymmetry.
        g: f32,
    },
}

impl Phase {
    /// Value per steradian at `cos_theta`.
    #[must_use]
    pub fn eval(&self, cos_theta: f32) -> f32 {
        use core::f32::consts::PI;
        let hg = |g: f32| {
            let d = 1.0 + g * g - 2.0 * g * cos_theta;
            (1.0 - g * g) / (4.0 * PI * d * d.sqrt())
        };
        let rayleigh = 3.0 / (16.0 * PI) * (1.0 + cos_theta * cos_theta);
        match *self {
            Self::Isotropic => 1.0 / (4.0 * PI),
            Self::Rayleigh => rayleigh,
            Self::HenyeyGreenstein { g } => hg(g),
            Self::RayleighHg { rayleigh_weight: w, g } => w * rayleigh + (1.0 - w) * hg(g),
        }
    }

    fn validate(&self, path: &str) -> Result<(), ModelError> {
        let check_g = |g: f32| {
            if g.is_finite() && g.abs() < 1.0 {
                Ok(())
            } else {
                Err(ModelError::new(format!("{path}.g"), format!("{g} must satisfy |g| < 1")))
            }
        };
        match *self {
            Self::Isotropic | Self::Rayleigh => Ok(()),
            Self::HenyeyGreenstein { g } => check_g(g),
            Self::RayleighHg { rayleigh_weight, g } => {
                if !(0.0..=1.0).contains(&rayleigh_weight) {
                    return Err(ModelError::new(
                        format!("{path}.rayleigh_weight"),
                        format!("{rayleigh_weight} must be in [0, 1]"),
                    ));
                }
                check_g(g)
            }
        }
    }
}

/// A monotone, piecewise-linear density map with `c(0) = 0` (the paper's attenuation curve).
/// Beyond the last point it continues with the last segment's slope.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AttenuationCurve {
    /// `(ρ, c(ρ))` pairs, ρ strictly increasing from 0, c non-decreasing from 0.
    pub points: Vec<(f32, f32)>,
}

impl AttenuationCurve {
    /// `c(rho)`.
    #[must_use]
    pub fn eval(&self, rho: f32) -> f32 {
        let p = &self.points;
        let k = p.partition_point(|&(x, _)| x <= rho).clamp(1, p.len() - 1);
        let ((x0, y0), (x1, y1)) = (p[k - 1], p[k]);
        (y0 + (rho - x0) * (y1 - y0) / (x1 - x0)).max(0.0)
    }

    fn validate(&self, path: &str) -> Result<(), ModelError> {
        let p = &self.points;
        if p.len() < 2 {
            return Err(ModelError::new(format!("{path}.points"), "needs at least two points, starting at (0, 0)"));
        }
        if p[0] != (0.0, 0.0) {
            return Err(ModelError::new(format!("{path}.points[0]"), format!("{:?} must be (0, 0): c(0) = 0", p[0])));
        }
        for (i, w) in p.windows(2).enumerate() {
            let ((x0, y0), (x1, y1)) = (w[0], w[1]);
            if !(x1.is_finite() && y1.is_finite()) || x1 <= x0 || y1 < y0 {
                return Err(ModelError::new(
                    format!("{path}.points[{}]", i + 1),
                    format!("({x1}, {y1}) after ({x0}, {y0}): ρ must increase and c must not decrease"),
                ));
            }
        }
        Ok(())
    }
}

/// Temperature → emitted radiance per unit extinction, from Planck's law (a per-fuel map).
///
/// `map(T) = intensity · rgb(T) · ramp(T)`: `rgb(T)` is the linear Rec.709 colour of a
/// blackbody at `T`, scaled so its luminance follows `(T / peak_kelvin)⁴` (Stefan–Boltzmann),
/// and `ramp` rises smoothly from 0 at `ignition_kelvin` to 1 at `ignition_kelvin + 300 K`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TemperatureMap {
    /// Below this the fuel does not glow.
    pub ignition_kelvin: f32,
    /// Temperature whose luminance is `intensity`.
    pub peak_kelvin: f32,
    /// Luminance at `peak_kelvin`.
    pub intensity: f32,
}

impl TemperatureMap {
    /// Emitted colour at `kelvin`.
    #[must_use]
    pub fn eval(&self, kelvin: f32) -> Vec3 {
        if kelvin <= self.ignition_kelvin {
            return Vec3::ZERO;
        }
        let s = ((kelvin - self.ignition_kelvin) / 300.0).clamp(0.0, 1.0);
        let ramp = s * s * (3.0 - 2.0 * s);
        let rgb = crate::blackbody::chromaticity_rgb(kelvin);
        self.intensity * (kelvin / self.peak_kelvin).powi(4) * ramp * rgb
    }

    fn validate(&self, path: &str) -> Result<(), ModelError> {
        finite_nonneg(&format!("{path}.ignition_kelvin"), self.ignition_kelvin)?;
        finite_nonneg(&format!("{path}.intensity"), self.intensity)?;
        if !(self.peak_kelvin.is_finite() && self.peak_kelvin > 0.0) {
            return Err(ModelError::new(format!("{path}.peak_kelvin"), "must be a finite temperature > 0 K"));
        }
        Ok(())
    }
}

pub(crate) fn finite_nonneg(path: &str, v: f32) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::new(path, format!("{v} must be a finite number ≥ 0")))
    }
}

pub(crate) fn finite_nonneg_rgb(path: &str, v: Vec3) -> Result<(), ModelError> {
    if v.is_finite() && v.min_element() >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::new(path, format!("{v} must be finite with every channel ≥ 0")))
    }
}
