//! Explosion: an expanding, rising, cooling fireball of particles carrying temperature.
//!
//! The seed paper (Ota et al. 2002, §3, Table 1) renders an explosion of 13,896 particles from
//! a simulation and notes that additive blending is not enough for fire: the flame must absorb
//! as well as emit, with colour and density from the temperature through a per-fuel map. Here:
//!
//! - **Simulation** (a small, stable particle model, not a fluid solver). Particles are released
//!   from a ball on the ground over [`Params::burn_time`], thrown outwards and upwards, slowed by
//!   linear drag, lifted by buoyancy `buoyancy · g · (1 − T_ambient / T)` (the density deficit
//!   of hot gas), and cooled by Newton's law `dT/dt = −k (T − T_ambient)`, which is integrated
//!   exactly. Velocity uses semi-implicit Euler (`v ← (v + a·dt) / (1 + drag·dt)`), stable for
//!   any step; the ground is a floor. The state at [`Params::time`] is what is rendered: the
//!   youngest particles form a hot core, the oldest a cooler, sootier, risen cap. Particles
//!   grow as they age (turbulent mixing).
//! - **Temperature.** Instances share grids, so a particle cannot carry its own temperature
//!   field. Instead there are [`Params::temperature_levels`] templates, one per core temperature
//!   spaced evenly from ambient to just above the flame temperature, each a noisy sphere whose
//!   temperature channel falls from the core value towards the edge. A particle takes one of
//!   the two levels around its temperature at random, with the probability that makes the
//!   expected level equal to its temperature (stochastic rounding): no banding, no bias in T.
//! - **Colour and soot.** The material is [`MaterialKind::Temperature`] with a
//!   [`TemperatureMap`] from the fuel (a blackbody colour with Stefan–Boltzmann brightness above
//!   the ignition temperature): absorbing, emitting, over-blended. A particle's density scale —
//!   its soot — goes from the fuel's `flame_density` when at flame temperature to its `soot`
//!   when cooled to ambient, linearly in temperature, so burning gas is thin and bright and
//!   burnt-out gas thick and dark.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use kasumi_core::scene::{Grid, Material, MaterialKind, TemperatureMap, Transform, Volume, check_coordinate};
use kasumi_core::{ModelError, Scene};
use serde::{Deserialize, Serialize};

use crate::noise::{self, Rng, noisy_sphere};

/// Acceleration of gravity, m/s².
const GRAVITY: f32 = 9.81;

/// Parameters of the fireball; `Default` is the paper's scene (13,896 particles). World units
/// are metres and times seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Seed of every random choice.
    pub seed: u64,
    /// Number of particles.
    pub particles: u32,
    /// Ground point under the blast.
    pub centre: Vec3,
    /// Time after ignition that is rendered, s.
    pub time: f32,
    /// Particles are released evenly over `[0, min(burn_time, time)]`, s.
    pub burn_time: f32,
    /// Radius of the ball (a half ball on the ground) particles are released from, m.
    pub source_radius: f32,
    /// Largest initial speed, m/s.
    pub speed: f32,
    /// Linear drag rate, 1/s.
    pub drag: f32,
    /// Multiplies the buoyant acceleration `g (1 − T_ambient / T)`.
    pub buoyancy: f32,
    /// Temperature of the surrounding air, K.
    pub ambient_kelvin: f32,
    /// Particle radius at release, m.
    pub radius: f32,
    /// Growth of the particle radius, m/s of age.
    pub growth: f32,
    /// Simulation step, s.
    pub step: f32,
    /// Number of temperature-level templates.
    pub temperature_levels: u32,
    /// Cells along each axis of a template grid.
    pub template_resolution: u32,
    /// Extinction per unit density `γ`, 1/m.
    pub gamma: f32,
    /// The fuel: a preset or custom parameters.
    pub fuel: Fuel,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            seed: 3,
            particles: 13_896,
            centre: Vec3::ZERO,
            time: 1.6,
            burn_time: 1.0,
            source_radius: 1.5,
            speed: 14.0,
            drag: 2.0,
            buoyancy: 1.0,
            ambient_kelvin: 300.0,
            radius: 0.8,
            growth: 1.0,
            step: 1.0 / 120.0,
            temperature_levels: 16,
            template_resolution: 16,
            gamma: 1.2,
            fuel: Fuel::Gasoline,
        }
    }
}

/// A fuel: a named preset or its parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Fuel {
    /// Gasoline vapour: an orange, very sooty fireball.
    Gasoline,
    /// Propane: hotter and cleaner.
    Propane,
    /// Hydrogen: the hottest, almost no soot.
    Hydrogen,
    /// Explicit parameters.
    Custom(FuelParams),
}

/// What a fuel does: how hot it burns, how fast it cools, how much soot it leaves, how bright.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuelParams {
    /// Temperature of freshly released gas, K.
    pub flame_kelvin: f32,
    /// Below this the gas does not glow, K.
    pub ignition_kelvin: f32,
    /// Newtonian cooling rate `k`, 1/s.
    pub cooling_rate: f32,
    /// Density scale of gas at flame temperature.
    pub flame_density: f32,
    /// Density scale of gas cooled to ambient (burnt-out soot).
    pub soot: f32,
    /// Luminance of the emission per unit extinction at the flame temperature.
    pub intensity: f32,
}

impl Fuel {
    /// The fuel's parameters.
    #[must_use]
    pub fn params(&self) -> FuelParams {
        let preset = |flame_kelvin, cooling_rate, flame_density, soot, intensity| FuelParams {
            flame_kelvin,
            ignition_kelvin: 800.0,
            cooling_rate,
            flame_density,
            soot,
            intensity,
        };
        match *self {
            Self::Gasoline => preset(2100.0, 0.7, 0.12, 0.4, 12.0),
            Self::Propane => preset(2250.0, 0.8, 0.08, 0.2, 14.0),
            Self::Hydrogen => preset(2400.0, 1.0, 0.05, 0.02, 16.0),
            Self::Custom(p) => p,
        }
    }
}

impl FuelParams {
    fn validate(&self, path: &str, ambient_kelvin: f32) -> Result<(), ModelError> {
        if !(self.flame_kelvin.is_finite() && self.flame_kelvin > ambient_kelvin) {
            return Err(ModelError::new(
                format!("{path}.flame_kelvin"),
                format!("{} must be finite and above ambient_kelvin = {ambient_kelvin}", self.flame_kelvin),
            ));
        }
        noise::non_negative(&format!("{path}.ignition_kelvin"), self.ignition_kelvin)?;
        noise::non_negative(&format!("{path}.cooling_rate"), self.cooling_rate)?;
        noise::non_negative(&format!("{path}.flame_density"), self.flame_density)?;
        noise::non_negative(&format!("{path}.soot"), self.soot)?;
        noise::non_negative(&format!("{path}.intensity"), self.intensity)
    }
}

/// One simulated particle at the rendered time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Particle {
    /// Centre, m.
    pub position: Vec3,
    /// Radius, m.
    pub radius: f32,
    /// Core temperature, K.
    pub kelvin: f32,
}

impl Params {
    /// Checks every field; the error names it (`explosion.time`) and the valid range.
    pub fn validate(&self) -> Result<(), ModelError> {
        noise::count("explosion.particles", self.particles, 1, 10_000_000)?;
        check_coordinate("explosion.centre", self.centre)?;
        noise::within("explosion.time", self.time, 0.0, 600.0)?;
        noise::within("explosion.burn_time", self.burn_time, 0.0, 600.0)?;
        noise::length("explosion.source_radius", self.source_radius)?;
        noise::non_negative("explosion.speed", self.speed)?;
        noise::non_negative("explosion.drag", self.drag)?;
        noise::non_negative("explosion.buoyancy", self.buoyancy)?;
        noise::positive("explosion.ambient_kelvin", self.ambient_kelvin)?;
        noise::length("explosion.radius", self.radius)?;
        noise::non_negative("explosion.growth", self.growth)?;
        noise::within("explosion.step", self.step, 1e-4, 1.0)?;
        if self.time / self.step > 1e6 {
            return Err(ModelError::new(
                "explosion.step",
                format!("time / step = {} steps is too many; raise step", self.time / self.step),
            ));
        }
        noise::count("explosion.temperature_levels", self.temperature_levels, 2, 256)?;
        noise::count("explosion.template_resolution", self.template_resolution, 2, 128)?;
        noise::non_negative("explosion.gamma", self.gamma)?;
        self.fuel.params().validate("explosion.fuel", self.ambient_kelvin)
    }

    /// The fireball's material.
    #[must_use]
    pub fn material(&self) -> Material {
        let fuel = self.fuel.params();
        Material {
            name: "explosion".into(),
            gamma: self.gamma,
            kind: MaterialKind::Temperature {
                map: TemperatureMap {
                    ignition_kelvin: fuel.ignition_kelvin,
                    peak_kelvin: fuel.flame_kelvin,
                    intensity: fuel.intensity,
                },
            },
            emission: Vec3::ONE,
            attenuation: None,
        }
    }

    /// Runs the simulation and returns the particles at [`Params::time`], in release order.
    pub fn simulate(&self) -> Result<Vec<Particle>, ModelError> {
        self.validate()?;
        let fuel = self.fuel.params();
        let ambient = self.ambient_kelvin;
        let mut rng = Rng::new(self.seed);
        let release_span = self.burn_time.min(self.time);
        let n = self.particles;
        let particles = (0..n)
            .map(|i| {
                let released = release_span * (i as f32 + 0.5) / n as f32;
                let age = self.time - released;
                let mut offset = self.source_radius * rng.in_ball();
                offset.y = offset.y.abs();
                let mut dir = rng.unit_vector();
                dir.y = dir.y.abs();
                let mut v = self.speed * rng.range(0.3, 1.0) * dir;
                let t0 = fuel.flame_kelvin * rng.range(0.93, 1.02);
                let kelvin_at = |t: f32| ambient + (t0 - ambient) * (-fuel.cooling_rate * t).exp();
                let mut p = self.centre + offset;
                let steps = (age / self.step).ceil() as u32;
                let dt = if steps == 0 { 0.0 } else { age / steps as f32 };
                for s in 0..steps {
                    let kelvin = kelvin_at((s as f32 + 0.5) * dt);
                    let lift = self.buoyancy * GRAVITY * (1.0 - ambient / kelvin);
                    v = (v + Vec3::Y * lift * dt) / (1.0 + self.drag * dt);
                    p += v * dt;
                    if p.y < self.centre.y {
                        p.y = self.centre.y;
                        v.y = v.y.max(0.0);
                    }
                }
                Particle { position: p, radius: self.radius + self.growth * age, kelvin: kelvin_at(age) }
            })
            .collect();
        Ok(particles)
    }

    /// Core temperature of template level `k`, evenly spaced from ambient to 5% above the flame
    /// temperature (room for the release jitter).
    fn level_kelvin(&self, k: u32) -> f32 {
        let top = 1.05 * self.fuel.params().flame_kelvin;
        self.ambient_kelvin + (top - self.ambient_kelvin) * k as f32 / (self.temperature_levels - 1) as f32
    }

    /// The level templates: noisy spheres whose temperature falls from the level's core value
    /// at the centre to 65% of the excess over ambient at the edge.
    fn templates(&self) -> Result<Vec<Grid>, ModelError> {
        let res = self.template_resolution;
        let dims = UVec3::splat(res);
        (0..self.temperature_levels)
            .map(|k| {
                let core = self.level_kelvin(k);
                let density = noisy_sphere(res, 0.45, self.seed.wrapping_mul(977).wrapping_add(u64::from(k)));
                let mut kelvin = Vec::with_capacity(density.len());
                for z in 0..res {
                    for y in 0..res {
                        for x in 0..res {
                            let u = kasumi_core::scene::volume::cell_centre(dims, UVec3::new(x, y, z));
                            let d2 = (2.0 * u - 1.0).length_squared().min(1.0);
                            kelvin.push(self.ambient_kelvin + (core - self.ambient_kelvin) * (1.0 - 0.35 * d2));
                        }
                    }
                }
                Grid::try_new(dims, density)
                    .and_then(|g| g.with_temperature(kelvin))
                    .map_err(|e| e.within(&format!("explosion.template[{k}]")))
            })
            .collect()
    }

    /// Appends the fireball to `scene`: its level templates, its material and one volume per
    /// particle.
    pub fn append_to(&self, scene: &mut Scene) -> Result<(), ModelError> {
        let particles = self.simulate()?;
        let fuel = self.fuel.params();
        let first_grid = scene.grids.len();
        scene.grids.extend(self.templates()?.into_iter().map(Arc::new));
        let material = scene.materials.len();
        scene.materials.push(self.material());
        // An independent stream for the placement draws, so that changing the simulation's
        // draws never reshuffles rotations and levels.
        let mut rng = Rng::new(self.seed ^ 0xa5a5_5a5a);
        let top = self.level_kelvin(self.temperature_levels - 1);
        let levels = (self.temperature_levels - 1) as f32;
        scene.volumes.reserve(particles.len());
        for (i, p) in particles.iter().enumerate() {
            let x = ((p.kelvin - self.ambient_kelvin) / (top - self.ambient_kelvin)).clamp(0.0, 1.0) * levels;
            let level = x.floor() as usize + usize::from(rng.unit() < x.fract());
            let heat = ((p.kelvin - self.ambient_kelvin) / (fuel.flame_kelvin - self.ambient_kelvin)).clamp(0.0, 1.0);
            scene.volumes.push(Volume {
                name: format!("explosion#{i}"),
                grid: first_grid + level.min(self.temperature_levels as usize - 1),
                material,
                transform: Transform::centred(p.position, Vec3::splat(2.0 * p.radius), rng.rotation()),
                density_scale: fuel.flame_density * heat + fuel.soot * (1.0 - heat),
            });
        }
        Ok(())
    }
}
