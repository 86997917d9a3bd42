//! Cumulus cloud: tens of thousands of noisy-sphere particles instanced from a few templates.
//!
//! The seed paper (Ota et al. 2002, §3, Table 1) renders a cumulus of 75,290 particles, each a
//! small 3D texture. Storing one grid per particle would take 75,290 × 16³ × 4 B = 1.2 GB
//! (docs/model.md §3.9), so the particles here share [`Params::templates`] noisy-sphere
//! grids and differ only by their [`Volume`] instance: a transform (position, size and a
//! uniformly random rotation, which plays the role of a per-particle noise offset, since it
//! turns the template's lumps to a new place) and a density scale. The default cloud holds six
//! 16³ templates (98 KB) and 75,290 instances.
//!
//! The shape follows the usual cumulus recipe of particle-based cloud modelling (e.g. Dobashi
//! et al., "A simple, efficient method for realistic animation of clouds", SIGGRAPH 2000: a
//! cloud as a union of metaballs):
//!
//! 1. An *envelope*: a union of `Params::lobes` spheres on a flat base, taller towards the
//!    middle (the cauliflower towers of a cumulus), its surface made lumpy by fBm noise.
//! 2. *Particles* drawn uniformly inside the envelope by rejection sampling, so their number is
//!    exact. Their radius follows from the envelope's volume and the wanted
//!    [`Params::overlap`] (how many particles cover a point on average), so a cloud with fewer
//!    particles keeps its size and optical depth and only loses detail.
//! 3. A *density scale* per particle that rises from 0 at the envelope's surface to
//!    [`Params::density`] a little inside it (wispy edges, a dense core), with some jitter.
//!
//! The material is a scattering medium with the paper's phase function, a blend of Rayleigh
//! and a Mie-like Henyey–Greenstein lobe, and optionally the paper's attenuation curve on what
//! the cloud writes into shadows.

use std::sync::Arc;

use glam::{UVec3, Vec3};
use kasumi_core::scene::{AttenuationCurve, Grid, Material, MaterialKind, Phase, Transform, Volume, check_coordinate};
use kasumi_core::{ModelError, Scene};
use serde::{Deserialize, Serialize};

use crate::noise::{self, Rng, fbm, noisy_sphere, smoothstep};

/// Parameters of the cumulus; `Default` is the paper's scene (75,290 particles).
///
/// World units are hectometres (100 m): the default cloud is 1.4 km wide with its base at 1 km.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Seed of every random choice: the same seed gives the same cloud.
    pub seed: u64,
    /// Number of particles (instances).
    pub particles: u32,
    /// Centre of the cloud's flat base, world units.
    pub base_centre: Vec3,
    /// Extent of the envelope along x, y (height) and z, world units.
    pub size: Vec3,
    /// Number of spheres whose union is the envelope.
    pub lobes: u32,
    /// Mean number of particles covering a point inside the envelope; sets the particle radius.
    pub overlap: f32,
    /// Amplitude of the fBm noise that makes the envelope's surface lumpy, in units of a lobe's
    /// radius.
    pub edge_noise: f32,
    /// Number of distinct noisy-sphere templates the particles share.
    pub templates: u32,
    /// Cells along each axis of a template grid.
    pub template_resolution: u32,
    /// Density scale of a particle deep inside the envelope.
    pub density: f32,
    /// Extinction per unit density `γ`, world units⁻¹.
    pub gamma: f32,
    /// Single-scattering albedo, each channel in `[0, 1]`.
    pub albedo: Vec3,
    /// Weight of the Rayleigh lobe in the phase blend, `[0, 1]`.
    pub rayleigh_weight: f32,
    /// Asymmetry of the Henyey–Greenstein (Mie-like) lobe, `|g| < 1`.
    pub hg_g: f32,
    /// The paper's attenuation curve applied to what the cloud writes into shadows (none: the
    /// physical shadow).
    pub attenuation: Option<AttenuationCurve>,
}

/// The paper's particle count.
pub const PAPER_PARTICLES: u32 = 75_290;

impl Default for Params {
    fn default() -> Self {
        Self {
            seed: 1,
            particles: PAPER_PARTICLES,
            base_centre: Vec3::new(0.0, 10.0, 0.0),
            size: Vec3::new(14.0, 9.0, 9.0),
            lobes: 28,
            overlap: 6.0,
            edge_noise: 0.35,
            templates: 6,
            template_resolution: 16,
            density: 1.0,
            gamma: 6.0,
            albedo: Vec3::splat(0.95),
            rayleigh_weight: 0.2,
            hg_g: 0.6,
            attenuation: None,
        }
    }
}

/// One sphere of the envelope.
#[derive(Clone, Copy, Debug)]
struct Lobe {
    centre: Vec3,
    radius: f32,
}

impl Params {
    /// Checks every field; the error names it (`cloud.particles`) and the valid range.
    pub fn validate(&self) -> Result<(), ModelError> {
        noise::count("cloud.particles", self.particles, 1, 10_000_000)?;
        check_coordinate("cloud.base_centre", self.base_centre)?;
        for (axis, v) in ["x", "y", "z"].iter().zip(self.size.to_array()) {
            noise::length(&format!("cloud.size.{axis}"), v)?;
        }
        noise::count("cloud.lobes", self.lobes, 1, 10_000)?;
        noise::within("cloud.overlap", self.overlap, 0.1, 1000.0)?;
        noise::within("cloud.edge_noise", self.edge_noise, 0.0, 2.0)?;
        noise::count("cloud.templates", self.templates, 1, 256)?;
        noise::count("cloud.template_resolution", self.template_resolution, 2, 128)?;
        noise::non_negative("cloud.density", self.density)?;
        // The phase fields first, so that errors name this struct's fields rather than the
        // material's.
        noise::within("cloud.rayleigh_weight", self.rayleigh_weight, 0.0, 1.0)?;
        noise::within("cloud.hg_g", self.hg_g, -0.999, 0.999)?;
        self.material().validate("cloud")
    }

    /// The cloud's material.
    #[must_use]
    pub fn material(&self) -> Material {
        Material {
            name: "cloud".into(),
            gamma: self.gamma,
            kind: MaterialKind::Phase {
                albedo: self.albedo,
                phase: Phase::RayleighHg { rayleigh_weight: self.rayleigh_weight, g: self.hg_g },
            },
            emission: Vec3::ZERO,
            attenuation: self.attenuation.clone(),
        }
    }

    /// The envelope's spheres: scattered over the base, higher and larger towards the middle.
    fn lobes(&self, rng: &mut Rng) -> Vec<Lobe> {
        let half = 0.5 * self.size;
        let r_max = 0.3 * self.size.x.min(self.size.z).min(2.0 * self.size.y);
        (0..self.lobes)
            .map(|_| {
                // A triangular distribution concentrates lobes, and so the towers, in the middle.
                let x = (rng.unit() + rng.unit() - 1.0) * 0.8 * half.x;
                let z = (rng.unit() + rng.unit() - 1.0) * 0.8 * half.z;
                let hump = ((1.0 - (x / half.x).powi(2)) * (1.0 - (z / half.z).powi(2))).max(0.0);
                let radius = r_max * rng.range(0.55, 1.0) * (0.6 + 0.4 * hump);
                let lift = hump * hump.sqrt() * rng.range(0.5, 1.0) * (self.size.y - 2.0 * radius).max(0.0);
                let centre = self.base_centre + Vec3::new(x, 0.6 * radius + lift, z);
                Lobe { centre, radius }
            })
            .collect()
    }

    /// Signed "depth" of `p` in the lumpy envelope, in lobe radii: > 0 inside.
    fn depth(&self, lobes: &[Lobe], p: Vec3) -> f32 {
        if p.y < self.base_centre.y {
            return -1.0;
        }
        let core = lobes.iter().map(|l| 1.0 - p.distance(l.centre) / l.radius).fold(f32::NEG_INFINITY, f32::max);
        // Noise features about a third of the tallest tower across.
        let feature = 0.3 * self.size.y;
        core + self.edge_noise * fbm(p / feature, 4, self.seed ^ 0x5eed)
    }

    /// Appends the cloud to `scene`: its templates, its material and one volume per particle.
    /// Lights, camera and film are the scene's business.
    pub fn append_to(&self, scene: &mut Scene) -> Result<(), ModelError> {
        self.validate()?;
        let mut rng = Rng::new(self.seed);
        let lobes = self.lobes(&mut rng);
        let (lo, hi) = lobes.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), l| {
            (
                lo.min(l.centre - l.radius * (1.0 + self.edge_noise)),
                hi.max(l.centre + l.radius * (1.0 + self.edge_noise)),
            )
        });
        let lo = lo.max(Vec3::new(f32::NEG_INFINITY, self.base_centre.y, f32::NEG_INFINITY));
        let extent = hi - lo;
        let sample = |rng: &mut Rng| lo + extent * Vec3::new(rng.unit(), rng.unit(), rng.unit());

        // Envelope volume by Monte Carlo on an independent stream, then the particle radius
        // that gives the wanted overlap: N · 4/3 π r³ = overlap · V.
        let mut probe = rng.fork();
        const PROBES: u32 = 8192;
        let inside = (0..PROBES).filter(|_| self.depth(&lobes, sample(&mut probe)) > 0.0).count();
        if inside == 0 {
            return Err(ModelError::new("cloud.edge_noise", "the envelope is empty; lower edge_noise or add lobes"));
        }
        let envelope = extent.x * extent.y * extent.z * inside as f32 / PROBES as f32;
        let radius = (self.overlap * envelope / (self.particles as f32 * 4.0 / 3.0 * core::f32::consts::PI)).cbrt();

        let first_grid = scene.grids.len();
        let res = self.template_resolution;
        for t in 0..self.templates {
            let density = noisy_sphere(res, 0.35, self.seed.wrapping_mul(31).wrapping_add(u64::from(t)));
            scene
                .grids
                .push(Arc::new(Grid::try_new(UVec3::splat(res), density).map_err(|e| e.within("cloud.template"))?));
        }
        let material = scene.materials.len();
        scene.materials.push(self.material());

        scene.volumes.reserve(self.particles as usize);
        let max_attempts = u64::from(self.particles) * 1000;
        let (mut placed, mut attempts) = (0, 0u64);
        while placed < self.particles {
            attempts += 1;
            if attempts > max_attempts {
                return Err(ModelError::new(
                    "cloud.edge_noise",
                    format!("only {placed} particles fit after {max_attempts} tries; lower edge_noise"),
                ));
            }
            let p = sample(&mut rng);
            let depth = self.depth(&lobes, p);
            if depth <= 0.0 {
                continue;
            }
            let r = radius * rng.range(0.75, 1.25);
            let density = self.density * smoothstep(0.0, 0.25, depth) * rng.range(0.7, 1.0);
            scene.volumes.push(Volume {
                name: format!("cloud#{placed}"),
                grid: first_grid + rng.below(self.templates as usize),
                material,
                transform: Transform::centred(p, Vec3::splat(2.0 * r), rng.rotation()),
                density_scale: density,
            });
            placed += 1;
        }
        Ok(())
    }
}

/// Bytes a scene's voxel data and instances occupy in memory (what `--stats` reports).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Memory {
    /// Distinct grids (templates).
    pub grids: usize,
    /// Bytes of every grid channel (density, normals, temperature, emission).
    pub grid_bytes: usize,
    /// Placed volumes (instances).
    pub volumes: usize,
    /// Bytes of the volume records, their names included.
    pub volume_bytes: usize,
    /// Voxels the instances place in the world (a grid counts once per instance): what one
    /// grid per particle would have to store.
    pub instanced_voxels: usize,
}

impl Memory {
    /// Measures `scene`.
    #[must_use]
    pub fn of(scene: &Scene) -> Self {
        let grid_bytes = scene
            .grids
            .iter()
            .map(|g| {
                let n = g.len();
                n * 4
                    + g.normals().map_or(0, |c| c.len() * 12)
                    + g.temperature().map_or(0, |c| c.len() * 4)
                    + g.emission().map_or(0, |c| c.len() * 12)
            })
            .sum();
        let volume_bytes = scene.volumes.iter().map(|v| size_of::<Volume>() + v.name.capacity()).sum::<usize>();
        Self {
            grids: scene.grids.len(),
            grid_bytes,
            volumes: scene.volumes.len(),
            volume_bytes,
            instanced_voxels: scene.voxel_count(),
        }
    }

    /// Total bytes of grids and volumes.
    #[must_use]
    pub fn total_bytes(&self) -> usize {
        self.grid_bytes + self.volume_bytes
    }
}
