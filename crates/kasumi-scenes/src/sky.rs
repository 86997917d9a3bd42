//! Environment light: a sky of radiance `L(ω)` over the whole sphere, drawn as `N` directional
//! lights with shadow buffers.
//!
//! First-order scattering of a sky is `J = albedo · ∫ L(ω)·T(x, ω)·p(−ω·ωv) dω`. kasumi's
//! splat method and reference both shade directional lights, each with its own shadow
//! buffer or shadow rays, so a [`Sky`] becomes `N` of them ([`Sky::lights`]): the directions
//! of a spherical Fibonacci lattice (`N` points of equal area, `4π/N` steradians each), each
//! carrying the irradiance `L(ωi)·4π/N` of its cell. The sum is a quadrature of the integral
//! above that converges as `N` grows; it is exact for a uniform unshadowed sky with an
//! isotropic phase function, and its error grows with the phase function's peak and with the
//! sky's gradients. `N` is chosen by an error budget ([`Sky::directions_for`]): the smallest
//! power of two whose quadrature of the unshadowed term `∫ L·p dω`, for every phase function
//! of the scene and 64 view directions, is within `tolerance` of a 4096-direction quadrature
//! (relative to the brightest view). Shadows vary more across the sky than that term and are
//! not in the budget: a thick medium under a low sun-less sky may want more directions than it
//! picks, which `directions` sets by hand. Each direction costs a light pass.
//!
//! Sources: Á. González, "Measurement of areas on a sphere using Fibonacci and latitude–longitude
//! lattices" (Math. Geosci. 42, 2010) for the lattice; the many-lights approximation of an
//! environment is the one of "Lightcuts" (Walter et al. 2005) without its clustering.

use glam::Vec3;
use kasumi_core::ModelError;
use kasumi_core::scene::{Light, Phase};
use serde::{Deserialize, Serialize};

/// Fewest and most directions [`Sky::directions_for`] picks; a file may ask for 1..=1024.
const MIN_DIRECTIONS: u32 = 8;
const MAX_CHOSEN: u32 = 256;
const MAX_DIRECTIONS: u32 = 1024;

/// Directions of the quadrature that stands for the exact integral in the budget.
const REFERENCE_DIRECTIONS: u32 = 4096;

/// A sky light as a scene file writes it: `Sky(zenith: …, horizon: …, ground: …)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sky {
    /// Radiance straight up, linear RGB.
    pub zenith: Vec3,
    /// Radiance at the horizon; the sky blends linearly in `sin(elevation)` to the zenith.
    pub horizon: Vec3,
    /// Radiance from below the horizon (the ground's light); defaults to black.
    #[serde(default)]
    pub ground: Vec3,
    /// Directions to draw it with; `None` picks them by `tolerance`.
    #[serde(default)]
    pub directions: Option<u32>,
    /// Largest relative error of the unshadowed sky term that the picked directions allow.
    #[serde(default = "default_tolerance")]
    pub tolerance: f32,
}

fn default_tolerance() -> f32 {
    0.01
}

impl Sky {
    /// A uniform sky of radiance `l` from every direction.
    #[must_use]
    pub fn uniform(l: Vec3) -> Self {
        Self { zenith: l, horizon: l, ground: l, directions: None, tolerance: default_tolerance() }
    }

    /// Radiance arriving from direction `omega` (unit, towards the sky).
    #[must_use]
    pub fn radiance(&self, omega: Vec3) -> Vec3 {
        if omega.y < 0.0 { self.ground } else { self.horizon.lerp(self.zenith, omega.y) }
    }

    /// Checks the values; `path` names the light in errors.
    pub fn validate(&self, path: &str) -> Result<(), ModelError> {
        for (name, v) in [("zenith", self.zenith), ("horizon", self.horizon), ("ground", self.ground)] {
            if !v.is_finite() || v.min_element() < 0.0 {
                return Err(ModelError::new(format!("{path}.{name}"), "must be finite and ≥ 0 in every channel"));
            }
        }
        if let Some(n) = self.directions
            && !(1..=MAX_DIRECTIONS).contains(&n)
        {
            return Err(ModelError::new(
                format!("{path}.directions"),
                format!("{n} must be in 1..={MAX_DIRECTIONS} (each direction is one light pass)"),
            ));
        }
        if !(self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(ModelError::new(format!("{path}.tolerance"), "must be in (0, 1), e.g. 0.01 for 1%"));
        }
        Ok(())
    }

    /// The directions to draw the sky with for materials of `phases`: `directions` when set,
    /// else the smallest power of two from 8 to 256 that meets `tolerance` (module docs).
    #[must_use]
    pub fn directions_for(&self, phases: &[Phase]) -> u32 {
        if let Some(n) = self.directions {
            return n;
        }
        let phases = if phases.is_empty() { &[Phase::Isotropic][..] } else { phases };
        let views = fibonacci(64);
        let reference = |phase: &Phase| {
            let sky = self.samples(REFERENCE_DIRECTIONS);
            views.iter().map(|v| scattered(&sky, phase, *v)).collect::<Vec<_>>()
        };
        let references: Vec<Vec<f32>> = phases.iter().map(reference).collect();
        let mut n = MIN_DIRECTIONS;
        while n < MAX_CHOSEN {
            let sky = self.samples(n);
            let within = phases.iter().zip(&references).all(|(phase, exact)| {
                let peak = exact.iter().copied().fold(0.0, f32::max);
                views.iter().zip(exact).all(|(v, e)| (scattered(&sky, phase, *v) - e).abs() <= self.tolerance * peak)
            });
            if within {
                break;
            }
            n *= 2;
        }
        n
    }

    /// The sky as `n` directional lights: the spherical Fibonacci directions, each carrying
    /// the irradiance of its `4π/n` steradians. Directions whose radiance is black are left
    /// out (they would cost a light pass for nothing).
    #[must_use]
    pub fn lights(&self, n: u32) -> Vec<Light> {
        self.samples(n)
            .into_iter()
            .filter(|(_, e)| e.max_element() > 0.0)
            .map(|(omega, irradiance)| Light::Directional { direction: -omega, irradiance })
            .collect()
    }

    /// `(ωi, L(ωi)·4π/n)` for the `n` lattice directions.
    fn samples(&self, n: u32) -> Vec<(Vec3, Vec3)> {
        let weight = 4.0 * std::f32::consts::PI / n as f32;
        fibonacci(n).into_iter().map(|omega| (omega, self.radiance(omega) * weight)).collect()
    }
}

/// `Σ Ei·p(−ωi·ωv)` summed over RGB: the unshadowed sky term seen from `omega_v` (towards the
/// eye), for the error budget.
fn scattered(sky: &[(Vec3, Vec3)], phase: &Phase, omega_v: Vec3) -> f32 {
    sky.iter().map(|(omega, e)| e.element_sum() * phase.eval(-omega.dot(omega_v))).sum()
}

/// `n` unit vectors of the spherical Fibonacci lattice: equal-area bands in `y`, turned by the
/// golden angle.
fn fibonacci(n: u32) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - (2 * i + 1) as f32 / n as f32;
            let r = (1.0 - y * y).max(0.0).sqrt();
            let phi = golden * i as f32;
            Vec3::new(r * phi.cos(), y, r * phi.sin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lights_carry_the_sky_s_irradiance() {
        let sky = Sky {
            zenith: Vec3::new(0.2, 0.4, 1.0),
            horizon: Vec3::ONE,
            ground: Vec3::splat(0.1),
            ..Sky::uniform(Vec3::ONE)
        };
        // ∫ L dω: the ground half gives 2π·ground, the sky half 2π·(horizon + zenith)/2 (the
        // blend is linear in y, which is uniform over the upper hemisphere's area).
        let exact = 2.0 * std::f32::consts::PI * (sky.ground + 0.5 * (sky.horizon + sky.zenith));
        let total: Vec3 = sky
            .lights(512)
            .iter()
            .map(|l| if let Light::Directional { irradiance, .. } = l { *irradiance } else { Vec3::ZERO })
            .sum();
        assert!(((total - exact) / exact).abs().max_element() < 0.01, "{total} vs {exact}");
        // Light travels from the sky down: a direction from above travels downwards.
        let Light::Directional { direction, .. } = sky.lights(8)[0] else { panic!() };
        assert!(direction.y < 0.0 && (direction.length() - 1.0).abs() < 1e-5);
        // A black ground adds no lights.
        assert_eq!(Sky { ground: Vec3::ZERO, ..sky }.lights(64).len(), 32);
    }

    #[test]
    fn sharper_phase_functions_and_tighter_budgets_need_more_directions() {
        let sky = Sky { zenith: Vec3::new(0.3, 0.5, 1.0), horizon: Vec3::splat(0.9), ..Sky::uniform(Vec3::ZERO) };
        // Exact for a uniform sky seen through an isotropic medium.
        assert_eq!(Sky::uniform(Vec3::ONE).directions_for(&[Phase::Isotropic]), MIN_DIRECTIONS);
        let soft = sky.directions_for(&[Phase::HenyeyGreenstein { g: 0.2 }]);
        let sharp = sky.directions_for(&[Phase::HenyeyGreenstein { g: 0.8 }]);
        let tight = Sky { tolerance: 0.001, ..sky }.directions_for(&[Phase::HenyeyGreenstein { g: 0.2 }]);
        assert!(soft < sharp && soft < tight, "{soft} {sharp} {tight}");
        assert!(sharp <= MAX_CHOSEN);
        assert_eq!(Sky { directions: Some(5), ..sky }.directions_for(&[]), 5);
    }

    #[test]
    fn bad_skies_are_refused_by_name() {
        let e = Sky { zenith: Vec3::new(-1.0, 0.0, 0.0), ..Sky::uniform(Vec3::ONE) }.validate("lights[2]").unwrap_err();
        assert!(e.to_string().contains("lights[2].zenith"), "{e}");
        let e = Sky { directions: Some(0), ..Sky::uniform(Vec3::ONE) }.validate("lights[0]").unwrap_err();
        assert!(e.to_string().contains("1..=1024"), "{e}");
        let e = Sky { tolerance: 0.0, ..Sky::uniform(Vec3::ONE) }.validate("lights[0]").unwrap_err();
        assert!(e.to_string().contains("tolerance"), "{e}");
    }
}
