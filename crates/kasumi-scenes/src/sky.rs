//! Environment light: a sky of radiance `L(ω)` over the whole sphere, drawn as `N` directional
//! lights with shadow buffers. The radiance is a gradient (zenith, horizon, ground) or a
//! lat-long (equirectangular) EXR image.
//!
//! First-order scattering of a sky is `J = albedo · ∫ L(ω)·T(x, ω)·p(−ω·ωv) dω`. kasumi's
//! splat method and reference both shade directional lights, each with its own shadow
//! buffer or shadow rays, so a [`Sky`] becomes `N` of them ([`LoadedSky::lights`]): the
//! directions of a spherical Fibonacci lattice (`N` points of equal area, `4π/N` steradians
//! each), each carrying the irradiance of its cell: `L(ωi)·4π/N` for a gradient, and for an
//! image the sum of `L·dω` over the texels nearest that direction, so the lights' total is the
//! image's integral exactly. The sum is a quadrature of the integral
//! above that converges as `N` grows; it is exact for a uniform unshadowed sky with an
//! isotropic phase function, and its error grows with the phase function's peak and with the
//! sky's gradients. `N` is chosen by an error budget ([`LoadedSky::directions_for`]): the smallest
//! power of two whose quadrature of the unshadowed term `∫ L·p dω`, for every phase function
//! of the scene and 64 view directions, is within `tolerance` of a 4096-direction quadrature
//! (of the texels themselves, for an image; relative to the brightest view). Shadows vary more across the sky than that term and are
//! not in the budget: a thick medium under a low sun-less sky may want more directions than it
//! picks, which `directions` sets by hand. Each direction costs a light pass.
//!
//! Sources: Á. González, "Measurement of areas on a sphere using Fibonacci and latitude–longitude
//! lattices" (Math. Geosci. 42, 2010) for the lattice; the many-lights approximation of an
//! environment is the one of "Lightcuts" (Walter et al. 2005) without its clustering.

use std::path::{Path, PathBuf};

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

/// Largest lat-long image a sky reads: texels a side, and in all (8K × 4K, 512 MiB of RGBA).
const MAX_IMAGE_SIDE: usize = 8192;
const MAX_IMAGE_TEXELS: usize = 8192 * 4096;

/// Texels across the copy of an image that the lights and the error budget bin onto the
/// lattice (several texels a direction even at 4096 directions).
const BINNED_WIDTH: usize = 512;
const BUDGET_WIDTH: usize = 256;

/// A sky light as a scene file writes it: `Sky(zenith: …, horizon: …, ground: …)` or
/// `Sky(image: "sky.exr")`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sky {
    /// Radiance straight up, linear RGB.
    #[serde(default)]
    pub zenith: Vec3,
    /// Radiance at the horizon; the sky blends linearly in `sin(elevation)` to the zenith.
    #[serde(default)]
    pub horizon: Vec3,
    /// Radiance from below the horizon (the ground's light); defaults to black.
    #[serde(default)]
    pub ground: Vec3,
    /// A lat-long EXR of radiance instead of the three colours, relative to the scene file:
    /// row 0 looks straight up, the last row straight down, column 0 towards −z, a quarter of
    /// the way across towards +x, half way towards +z ([`LatLong`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<PathBuf>,
    /// Multiplies the radiance (of the colours or the image).
    #[serde(default = "one")]
    pub strength: f32,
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

fn one() -> f32 {
    1.0
}

impl Sky {
    /// A uniform sky of radiance `l` from every direction.
    #[must_use]
    pub fn uniform(l: Vec3) -> Self {
        Self {
            zenith: l,
            horizon: l,
            ground: l,
            image: None,
            strength: 1.0,
            directions: None,
            tolerance: default_tolerance(),
        }
    }

    /// The sky ready to be drawn: its image read (relative to `base`, the scene file's folder)
    /// and checked, or its gradient. `path` names the light in errors.
    pub fn load(&self, base: &Path, path: &str) -> Result<LoadedSky, ModelError> {
        self.validate(path)?;
        let radiance = match &self.image {
            None => Radiance::Gradient { zenith: self.zenith, horizon: self.horizon, ground: self.ground },
            Some(image) => Radiance::Image(LatLong::read(&base.join(image), &format!("{path}.image"))?),
        };
        Ok(LoadedSky { radiance, strength: self.strength, directions: self.directions, tolerance: self.tolerance })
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
        if !(self.strength.is_finite() && self.strength >= 0.0) {
            return Err(ModelError::new(format!("{path}.strength"), "must be finite and ≥ 0"));
        }
        if self.image.is_some() && [self.zenith, self.horizon, self.ground].iter().any(|c| *c != Vec3::ZERO) {
            return Err(ModelError::new(
                format!("{path}.image"),
                "an image sky takes its radiance from the image: leave out zenith, horizon and ground (scale it with strength)",
            ));
        }
        Ok(())
    }
}

/// Where a sky's radiance comes from.
#[derive(Clone, Debug, PartialEq)]
enum Radiance {
    Gradient { zenith: Vec3, horizon: Vec3, ground: Vec3 },
    Image(LatLong),
}

/// A [`Sky`] with its image read: what [`SceneFile::core_lights`](crate::file::SceneFile::core_lights) draws.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedSky {
    radiance: Radiance,
    strength: f32,
    directions: Option<u32>,
    tolerance: f32,
}

impl LoadedSky {
    /// Radiance arriving from direction `omega` (unit, towards the sky).
    #[must_use]
    pub fn radiance(&self, omega: Vec3) -> Vec3 {
        self.strength
            * match &self.radiance {
                Radiance::Gradient { zenith, horizon, ground } => {
                    if omega.y < 0.0 {
                        *ground
                    } else {
                        horizon.lerp(*zenith, omega.y)
                    }
                }
                Radiance::Image(map) => map.at(omega),
            }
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
        // An image is binned onto the lattice like its lights (a copy of fixed size); a gradient
        // is sampled at the lattice directions. Either is compared with a 4096-direction lattice.
        let budget_map = match &self.radiance {
            Radiance::Image(map) => Some(map.resized(BUDGET_WIDTH)),
            Radiance::Gradient { .. } => None,
        };
        let samples = |n: u32| match &budget_map {
            Some(map) => map.binned(n, self.strength),
            None => self.point_samples(n),
        };
        let exact = samples(REFERENCE_DIRECTIONS);
        let references: Vec<Vec<f32>> =
            phases.iter().map(|phase| views.iter().map(|v| scattered(&exact, phase, *v)).collect()).collect();
        let mut n = MIN_DIRECTIONS;
        while n < MAX_CHOSEN {
            let sky = samples(n);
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
        let samples = match &self.radiance {
            Radiance::Image(map) => map.resized(BINNED_WIDTH).binned(n, self.strength),
            Radiance::Gradient { .. } => self.point_samples(n),
        };
        samples
            .into_iter()
            .filter(|(_, e)| e.max_element() > 0.0)
            .map(|(omega, irradiance)| Light::Directional { direction: -omega, irradiance })
            .collect()
    }

    /// `(ωi, L(ωi)·4π/n)` for the `n` lattice directions.
    fn point_samples(&self, n: u32) -> Vec<(Vec3, Vec3)> {
        let weight = 4.0 * std::f32::consts::PI / n as f32;
        fibonacci(n).into_iter().map(|omega| (omega, self.radiance(omega) * weight)).collect()
    }
}

/// A lat-long (equirectangular) radiance map: texel `(x, y)` of a `w × h` image looks along
/// polar angle `θ = π(y + ½)/h` from +y and azimuth `φ = 2π(x + ½)/w` from −z towards +x,
/// `ω = (sin θ sin φ, cos θ, −sin θ cos φ)`, and covers `dω = (2π/w)(π/h) sin θ`.
#[derive(Clone, Debug, PartialEq)]
pub struct LatLong {
    width: usize,
    height: usize,
    texels: Vec<Vec3>,
}

impl LatLong {
    /// A map of `width × height` texels, row 0 at the top (straight up).
    ///
    /// # Panics
    /// When `texels` does not hold `width × height` values.
    #[must_use]
    pub fn new(width: usize, height: usize, texels: Vec<Vec3>) -> Self {
        assert_eq!(texels.len(), width * height, "a lat-long map of {width}×{height} texels");
        Self { width, height, texels }
    }

    /// Reads the RGB of an EXR (PNG is refused: 8-bit values are not radiance); `field` names
    /// the scene's entry in errors.
    fn read(path: &Path, field: &str) -> Result<Self, ModelError> {
        let fail = |why: String| ModelError::new(field, format!("{}: {why}", path.display()));
        if path.extension().is_none_or(|e| !e.eq_ignore_ascii_case("exr")) {
            return Err(fail("a sky image must be a lat-long .exr of linear radiance".into()));
        }
        let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| fail(e.to_string()))?;
        let size = meta.headers.first().map(|h| h.layer_size).ok_or_else(|| fail("holds no image".into()))?;
        if size.0 > MAX_IMAGE_SIDE || size.1 > MAX_IMAGE_SIDE || size.0 * size.1 > MAX_IMAGE_TEXELS || size.0 < 2 {
            return Err(fail(format!(
                "{}×{} texels; a sky image has 2..={MAX_IMAGE_SIDE} a side and at most 8192×4096 in all",
                size.0, size.1
            )));
        }
        let image = kasumi_core::io::image_io::read_image(path).map_err(|e| fail(e.to_string()))?;
        let texels: Vec<Vec3> = image.pixels().iter().map(|p| p.truncate()).collect();
        if texels.iter().any(|t| !t.is_finite() || t.min_element() < 0.0) {
            return Err(fail("holds a negative or non-finite radiance".into()));
        }
        Ok(Self::new(image.width() as usize, image.height() as usize, texels))
    }

    /// The direction of texel `(x, y)` and its solid angle.
    fn texel(&self, x: usize, y: usize) -> (Vec3, f32) {
        use std::f32::consts::PI;
        let theta = PI * (y as f32 + 0.5) / self.height as f32;
        let phi = 2.0 * PI * (x as f32 + 0.5) / self.width as f32;
        let omega = Vec3::new(theta.sin() * phi.sin(), theta.cos(), -theta.sin() * phi.cos());
        (omega, 2.0 * PI * PI / (self.width * self.height) as f32 * theta.sin())
    }

    /// Radiance of the texel that `omega` falls in.
    fn at(&self, omega: Vec3) -> Vec3 {
        use std::f32::consts::PI;
        let theta = omega.y.clamp(-1.0, 1.0).acos();
        let phi = omega.x.atan2(-omega.z).rem_euclid(2.0 * PI);
        let x = ((phi / (2.0 * PI) * self.width as f32) as usize).min(self.width - 1);
        let y = ((theta / PI * self.height as f32) as usize).min(self.height - 1);
        self.texels[y * self.width + x]
    }

    /// A copy about `width` texels across: a smaller map repeats each texel `k × k` times, a
    /// larger one averages `k × k` blocks weighted by solid angle, which keeps the integral (to
    /// the difference between a coarse texel's solid angle and its fine texels' sum, a fraction
    /// of a percent).
    fn resized(&self, width: usize) -> Self {
        if self.width < width {
            let k = width.div_ceil(self.width);
            let (w, h) = (self.width * k, self.height * k);
            let texels = (0..h).flat_map(|y| (0..w).map(move |x| self.texels[(y / k) * self.width + x / k])).collect();
            return Self::new(w, h, texels);
        }
        let k = self.width.div_ceil(width.max(1)).max(1);
        if k == 1 {
            return self.clone();
        }
        let (w, h) = (self.width.div_ceil(k), self.height.div_ceil(k));
        let mut sum = vec![(Vec3::ZERO, 0.0f32); w * h];
        for y in 0..self.height {
            let (_, d) = self.texel(0, y);
            for x in 0..self.width {
                let cell = &mut sum[(y / k) * w + x / k];
                cell.0 += self.texels[y * self.width + x] * d;
                cell.1 += d;
            }
        }
        let texels = sum.into_iter().map(|(l, d)| if d > 0.0 { l / d } else { Vec3::ZERO }).collect();
        Self::new(w, h, texels)
    }

    /// Every texel as `(ω, strength·L·dω)`.
    fn texel_samples(&self, strength: f32) -> Vec<(Vec3, Vec3)> {
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .map(|(x, y)| {
                let (omega, d) = self.texel(x, y);
                (omega, self.texels[y * self.width + x] * d * strength)
            })
            .collect()
    }

    /// The `n` lattice directions, each with `strength·Σ L·dω` over the texels nearest it.
    fn binned(&self, n: u32, strength: f32) -> Vec<(Vec3, Vec3)> {
        let directions = fibonacci(n);
        let mut irradiance = vec![Vec3::ZERO; directions.len()];
        for (omega, e) in self.texel_samples(strength) {
            let nearest = directions
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.dot(omega).total_cmp(&b.1.dot(omega)))
                .map_or(0, |(i, _)| i);
            irradiance[nearest] += e;
        }
        directions.into_iter().zip(irradiance).collect()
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

    fn loaded(sky: &Sky) -> LoadedSky {
        sky.load(Path::new(""), "lights[0]").unwrap()
    }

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
        let sum = total(&loaded(&sky).lights(512));
        assert!(((sum - exact) / exact).abs().max_element() < 0.01, "{sum} vs {exact}");
        // Light travels from the sky down: a direction from above travels downwards.
        let Light::Directional { direction, .. } = loaded(&sky).lights(8)[0] else { panic!() };
        assert!(direction.y < 0.0 && (direction.length() - 1.0).abs() < 1e-5);
        // A black ground adds no lights.
        assert_eq!(loaded(&Sky { ground: Vec3::ZERO, ..sky.clone() }).lights(64).len(), 32);
        let twice = Sky { strength: 2.0, ..sky.clone() };
        let (one, two) = (total(&loaded(&sky).lights(64)), total(&loaded(&twice).lights(64)));
        assert!((two - 2.0 * one).abs().max_element() < 1e-4, "{one} {two}");
    }

    #[test]
    fn sharper_phase_functions_and_tighter_budgets_need_more_directions() {
        let sky = Sky { zenith: Vec3::new(0.3, 0.5, 1.0), horizon: Vec3::splat(0.9), ..Sky::uniform(Vec3::ZERO) };
        // Exact for a uniform sky seen through an isotropic medium.
        assert_eq!(loaded(&Sky::uniform(Vec3::ONE)).directions_for(&[Phase::Isotropic]), MIN_DIRECTIONS);
        let soft = loaded(&sky).directions_for(&[Phase::HenyeyGreenstein { g: 0.2 }]);
        let sharp = loaded(&sky).directions_for(&[Phase::HenyeyGreenstein { g: 0.8 }]);
        let tight =
            loaded(&Sky { tolerance: 0.001, ..sky.clone() }).directions_for(&[Phase::HenyeyGreenstein { g: 0.2 }]);
        assert!(soft < sharp && soft < tight, "{soft} {sharp} {tight}");
        assert!(sharp <= MAX_CHOSEN);
        assert_eq!(loaded(&Sky { directions: Some(5), ..sky }).directions_for(&[]), 5);
    }

    #[test]
    fn bad_skies_are_refused_by_name() {
        let e = Sky { zenith: Vec3::new(-1.0, 0.0, 0.0), ..Sky::uniform(Vec3::ONE) }.validate("lights[2]").unwrap_err();
        assert!(e.to_string().contains("lights[2].zenith"), "{e}");
        let e = Sky { directions: Some(0), ..Sky::uniform(Vec3::ONE) }.validate("lights[0]").unwrap_err();
        assert!(e.to_string().contains("1..=1024"), "{e}");
        let e = Sky { tolerance: 0.0, ..Sky::uniform(Vec3::ONE) }.validate("lights[0]").unwrap_err();
        assert!(e.to_string().contains("tolerance"), "{e}");
        let both = Sky { image: Some("sky.exr".into()), ..Sky::uniform(Vec3::ONE) };
        assert!(both.validate("lights[0]").unwrap_err().to_string().contains("leave out zenith"));
        let dir = tempfile::tempdir().unwrap();
        let png = Sky { image: Some("sky.png".into()), ..Sky::uniform(Vec3::ZERO) };
        let e = png.load(dir.path(), "lights[1]").unwrap_err().to_string();
        assert!(e.contains("lights[1].image") && e.contains("lat-long .exr"), "{e}");
        let missing = Sky { image: Some("none.exr".into()), ..Sky::uniform(Vec3::ZERO) };
        assert!(missing.load(dir.path(), "lights[0]").unwrap_err().to_string().contains("none.exr"));
    }

    fn total(lights: &[Light]) -> Vec3 {
        lights
            .iter()
            .map(|l| if let Light::Directional { irradiance, .. } = l { *irradiance } else { Vec3::ZERO })
            .sum()
    }

    /// A dark sky with one bright patch, 10° across, 30° above the horizon towards +x.
    fn patch_map() -> LatLong {
        let (w, h) = (256, 128);
        let sun = Vec3::new(60f32.to_radians().sin(), 30f32.to_radians().sin(), 0.0).normalize();
        let mut map = LatLong::new(w, h, vec![Vec3::splat(0.05); w * h]);
        for y in 0..h {
            for x in 0..w {
                let (omega, _) = map.texel(x, y);
                if omega.dot(sun) > 5f32.to_radians().cos() {
                    map.texels[y * w + x] = Vec3::new(50.0, 45.0, 40.0);
                }
            }
        }
        map
    }

    #[test]
    fn an_image_sky_keeps_its_integral_and_its_bright_directions() {
        let map = patch_map();
        let exact: Vec3 = map.texel_samples(1.0).iter().map(|(_, e)| *e).sum();
        let sky =
            LoadedSky { radiance: Radiance::Image(map.clone()), strength: 1.0, directions: None, tolerance: 0.05 };
        for n in [8, 64, 256] {
            let lights = sky.lights(n);
            assert!(
                ((total(&lights) - exact) / exact).abs().max_element() < 1e-3,
                "{n}: {} vs {exact}",
                total(&lights)
            );
        }
        // The brightest light comes from the patch: it travels away from it.
        let sun = Vec3::new(60f32.to_radians().sin(), 30f32.to_radians().sin(), 0.0).normalize();
        let brightest = sky
            .lights(64)
            .into_iter()
            .max_by(|a, b| {
                let e = |l: &Light| if let Light::Directional { irradiance, .. } = l { irradiance.x } else { 0.0 };
                e(a).total_cmp(&e(b))
            })
            .unwrap();
        let Light::Directional { direction, .. } = brightest else { panic!() };
        assert!((-direction).dot(sun) > 0.9, "{direction}");
        // Downsampling keeps the integral; the texel lookup agrees with the texel directions.
        let small: Vec3 = map.resized(64).texel_samples(1.0).iter().map(|(_, e)| *e).sum();
        // (To the solid angles' discretisation: a coarse texel's sin θ at its own centre.)
        assert!(((small - exact) / exact).abs().max_element() < 2e-3, "{small} vs {exact}");
        assert_eq!(map.at(sun), Vec3::new(50.0, 45.0, 40.0));
        let (omega, _) = map.texel(10, 20);
        assert_eq!(map.at(omega), map.texels[20 * 256 + 10]);
        // Seen through a forward-scattering medium, a sharp patch needs more directions than a
        // sky without one (through an isotropic one, any lattice gets the unshadowed term).
        let spread = LoadedSky { radiance: Radiance::Image(LatLong::new(8, 4, vec![Vec3::ONE; 32])), ..sky.clone() };
        let hg = [Phase::HenyeyGreenstein { g: 0.6 }];
        assert!(
            sky.directions_for(&hg) > spread.directions_for(&hg),
            "{} {}",
            sky.directions_for(&hg),
            spread.directions_for(&hg)
        );
        assert_eq!(sky.directions_for(&[Phase::Isotropic]), MIN_DIRECTIONS);
    }
}
