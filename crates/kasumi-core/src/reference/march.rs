//! The per-ray integrator of the reference (see the module docs of [`super`] for the
//! quadrature).

use glam::{Vec2, Vec3, Vec4};

use super::ReferenceSettings;
use super::bvh::{Bvh, safe_recip};
use crate::scene::{Aabb, Grid, Material, MaterialKind, Ray, Scene, Transform, View};
use crate::shading::{self, LightSample};

/// Shadow optical depth beyond which the transmittance counts as zero (e^−16.2 ≈ 9·10⁻⁸: the
/// light it drops is below 10⁻⁷ of the light's radiance, far under the eye march's own
/// `min_transmittance` cut of 10⁻⁵).
const OPAQUE_DEPTH: f32 = 16.2;

/// What the marcher needs of one volume, resolved once per render.
struct VolumeInfo<'a> {
    grid: &'a Grid,
    material: &'a Material,
    transform: Transform,
    density_scale: f32,
    /// The support in unit-cube coordinates is `[−pad, 1 + pad]³`.
    pad: Vec3,
    dims: Vec3,
    absorbs: bool,
    lit: bool,
    phong: bool,
}

/// A ray's passage through one volume's support: `t ∈ [t0, t1]`, unit-cube position
/// `o_u + t·d_u`, and `h`, the ray length over which it crosses one cell along the grid axis
/// it crosses fastest (the "cell size along the ray").
#[derive(Clone, Copy, Debug)]
struct Hit {
    t0: f32,
    t1: f32,
    volume: u32,
    o_u: Vec3,
    d_u: Vec3,
    h: f32,
}

/// An interval endpoint: `hit` enters (or leaves) the active set at `t`.
#[derive(Clone, Copy, Debug)]
struct Event {
    t: f32,
    hit: u32,
    enter: bool,
}

/// Reusable buffers for one ray's intervals.
#[derive(Default)]
struct RayScratch {
    hits: Vec<Hit>,
    events: Vec<Event>,
    active: Vec<u32>,
}

/// The crossings of a ray with the planes through the cell centres of one grid axis, where
/// the trilinear field has kinks: grid coordinate `g0 + t·k`, next plane `m`, then `m + dm`.
#[derive(Clone, Copy, Debug)]
struct Crosser {
    g0: f32,
    inv_k: f32,
    m: f32,
    dm: f32,
}

impl Crosser {
    fn t(&self) -> f32 {
        (self.m - self.g0) * self.inv_k
    }
}

/// Gauss–Legendre 2-point nodes on `[−1, 1]`: exact for cubics, and the trilinear field is a
/// cubic in `t` between two cell-centre planes.
const GAUSS2: f32 = 0.577_350_26;

/// An absorbing volume's density at one eye-ray sample.
#[derive(Clone, Copy, Debug)]
struct Sample {
    volume: u32,
    u: Vec3,
    sigma: f32,
}

/// Per-thread buffers, reused across pixels so the inner loops never allocate.
#[derive(Default)]
pub(crate) struct Scratch {
    eye: RayScratch,
    shadow: RayScratch,
    samples: Vec<Sample>,
    lights: Vec<LightSample>,
}

/// A scene prepared for ray marching: per-volume data and the BVH over their supports.
pub(crate) struct Marcher<'a> {
    scene: &'a Scene,
    settings: &'a ReferenceSettings,
    view: View,
    volumes: Vec<VolumeInfo<'a>>,
    bvh: Bvh,
}

impl<'a> Marcher<'a> {
    /// Prepares `scene` (which must be valid) for rendering with `settings`.
    pub(crate) fn new(scene: &'a Scene, settings: &'a ReferenceSettings) -> Self {
        let volumes: Vec<VolumeInfo<'a>> = scene
            .volumes
            .iter()
            .map(|v| {
                let grid = scene.grid_of(v);
                let material = scene.material_of(v);
                VolumeInfo {
                    grid,
                    material,
                    transform: v.transform,
                    density_scale: v.density_scale,
                    pad: crate::scene::Volume::support_pad(grid),
                    dims: grid.dims().as_vec3(),
                    absorbs: material.absorbs(),
                    lit: shading::is_lit(material),
                    phong: matches!(material.kind, MaterialKind::Phong { .. }),
                }
            })
            .collect();
        // Volumes that can contribute nothing (zero density or γ) stay out of the hierarchy.
        let bounds: Vec<Aabb> = (0..volumes.len())
            .map(|i| {
                let v = &volumes[i];
                let inert = v.density_scale * v.material.gamma * v.grid.max_density() <= 0.0;
                if inert { Aabb::EMPTY } else { scene.volume_bounds(i) }
            })
            .collect();
        Self { scene, settings, view: scene.view(), volumes, bvh: Bvh::build(&bounds) }
    }

    /// Bytes held by the acceleration structure.
    pub(crate) fn bvh_memory_bytes(&self) -> usize {
        self.bvh.memory_bytes()
    }

    /// The box-filtered value of pixel `(px, py)`: the mean over `spp × spp` stratum centres.
    pub(crate) fn pixel(&self, px: u32, py: u32, scratch: &mut Scratch) -> Vec4 {
        let n = self.settings.spp;
        let mut acc = Vec4::ZERO;
        for sy in 0..n {
            for sx in 0..n {
                let p = Vec2::new(px as f32 + (sx as f32 + 0.5) / n as f32, py as f32 + (sy as f32 + 0.5) / n as f32);
                let (radiance, transmittance) = self.radiance(self.view.ray(p), scratch);
                acc += radiance.extend(1.0 - transmittance);
            }
        }
        acc / (n * n) as f32
    }

    /// Radiance (without background) and transmittance along the eye ray, `t ∈ [0, ∞)`.
    fn radiance(&self, ray: Ray, scratch: &mut Scratch) -> (Vec3, f32) {
        let Scratch { eye, shadow, samples, lights } = scratch;
        self.collect(ray.origin, ray.dir, 0.0, f32::INFINITY, false, eye);
        let omega_v = -ray.dir;
        let mut radiance = Vec3::ZERO;
        let mut transmittance = 1.0f32;
        let step = self.settings.step;
        let min_transmittance = self.settings.min_transmittance;
        for_each_segment(eye, |a, b, hits, active| {
            let (n, dt) = steps(a, b, step, hits, active);
            for j in 0..n {
                let t = a + (j as f32 + 0.5) * dt;
                let x = ray.origin + t * ray.dir;
                samples.clear();
                let mut sigma = 0.0f32;
                let mut emitted = Vec3::ZERO;
                let mut needs_lights = false;
                for &i in active {
                    let hit = hits[i as usize];
                    let v = &self.volumes[hit.volume as usize];
                    let u = hit.o_u + t * hit.d_u;
                    let rho = v.density_scale * density_at(v.grid, u);
                    if rho <= 0.0 {
                        continue;
                    }
                    let g = v.material.gamma * rho;
                    if v.absorbs {
                        sigma += g;
                        needs_lights |= v.lit;
                        samples.push(Sample { volume: hit.volume, u, sigma: g });
                    } else {
                        emitted += g * shading::emission_at(v.material, v.grid, u);
                    }
                }
                if sigma <= 0.0 && emitted == Vec3::ZERO {
                    continue;
                }
                lights.clear();
                if needs_lights {
                    for light in &self.scene.lights {
                        let (towards, distance) = light.towards(x);
                        let shadow_t = self.transmittance(x, towards, distance, shadow);
                        lights.push(LightSample { towards, radiance: light.incident(x) * shadow_t });
                    }
                }
                let mut source = emitted;
                for s in samples.iter() {
                    let v = &self.volumes[s.volume as usize];
                    let ie = shading::emission_at(v.material, v.grid, s.u);
                    let normal =
                        if v.phong { v.transform.normal_to_world(v.grid.normal_local(s.u)) } else { Vec3::ZERO };
                    let lit: &[LightSample] = if v.lit { lights } else { &[] };
                    source += s.sigma * shading::source(v.material, self.scene.ambient, ie, normal, omega_v, lit);
                }
                let tau = sigma * dt;
                radiance += transmittance * dt * one_minus_exp_over(tau) * source;
                transmittance *= (-tau).exp();
                if transmittance < min_transmittance {
                    return false;
                }
            }
            true
        });
        (radiance, transmittance)
    }

    /// Shadow transmittance from `x` towards a light in direction `dir` at `distance`
    /// (∞ for a directional light), through the attenuation-mapped densities of the
    /// absorbing volumes.
    fn transmittance(&self, x: Vec3, dir: Vec3, distance: f32, rs: &mut RayScratch) -> f32 {
        let depth = match self.settings.shadow_step {
            None => self.exact_depth(x, dir, distance),
            Some(step) => self.stepped_depth(x, dir, distance, step, rs),
        };
        if depth < OPAQUE_DEPTH { (-depth).exp() } else { 0.0 }
    }

    /// The exact shadow optical depth `Σk ∫ σ'k dt`. The integral of the sum is the sum of the
    /// integrals, so each volume is integrated on its own, split only at its own cell-centre
    /// planes: O(cells crossed) per volume, where splitting the merged ray at the kinks of
    /// every active volume costs O(overlap) per piece, O(overlap²) per cell. No interval
    /// sort is needed either, and the volumes come in BVH order: the depth only grows, so the
    /// ray stops as soon as it reaches [`OPAQUE_DEPTH`], whichever volumes got it there.
    fn exact_depth(&self, x: Vec3, dir: Vec3, distance: f32) -> f32 {
        let mut depth = 0.0f32;
        self.bvh.try_for_each_hit(x, dir, 0.0, distance, |i| {
            if let Some(hit) = self.passage(i, x, dir, 0.0, distance, true) {
                let dims = self.volumes[hit.volume as usize].dims;
                for_each_piece(&hit, dims, |p, q| {
                    let (mid, half) = (0.5 * (p + q), 0.5 * (q - p));
                    depth += half
                        * (self.shadow_sigma(&hit, mid - GAUSS2 * half) + self.shadow_sigma(&hit, mid + GAUSS2 * half));
                });
            }
            depth < OPAQUE_DEPTH
        });
        depth
    }

    /// The shadow optical depth by the midpoint rule at steps of `step` times the finest
    /// active cell along the ray, per segment of constant active set (`shadow_step: Some`).
    fn stepped_depth(&self, x: Vec3, dir: Vec3, distance: f32, step: f32, rs: &mut RayScratch) -> f32 {
        self.collect(x, dir, 0.0, distance, true, rs);
        let mut depth = 0.0f32;
        for_each_segment(rs, |a, b, hits, active| {
            let (n, dt) = steps(a, b, step, hits, active);
            let sigma = |t: f32| active.iter().map(|&i| self.shadow_sigma(&hits[i as usize], t)).sum::<f32>();
            depth += (0..n).map(|j| sigma(a + (j as f32 + 0.5) * dt)).sum::<f32>() * dt;
            depth < OPAQUE_DEPTH
        });
        depth
    }

    /// The attenuation-mapped extinction `γ·ρ'` of one passage's volume at `t`.
    fn shadow_sigma(&self, hit: &Hit, t: f32) -> f32 {
        let v = &self.volumes[hit.volume as usize];
        let u = hit.o_u + t * hit.d_u;
        let m = v.material;
        let rho = if m.attenuation.is_some() {
            v.grid.sample_mapped_density(u, |rho| m.attenuate(v.density_scale * rho))
        } else {
            v.density_scale * density_at(v.grid, u)
        };
        m.gamma * rho
    }

    /// The passage of the ray `o + t·d`, `t ∈ [t_min, t_max]`, through volume `i`'s support,
    /// if it crosses it (and, with `absorbing_only`, the volume absorbs).
    fn passage(&self, i: u32, o: Vec3, d: Vec3, t_min: f32, t_max: f32, absorbing_only: bool) -> Option<Hit> {
        let v = &self.volumes[i as usize];
        if absorbing_only && !v.absorbs {
            return None;
        }
        // The placement is affine, so the ray's parameter is the same in unit-cube space.
        let o_u = v.transform.to_local(o);
        let d_u = v.transform.dir_to_local(d);
        let support = Aabb { min: -v.pad, max: Vec3::ONE + v.pad };
        let (t0, t1) = support.intersect(o_u, safe_recip(d_u), t_min, t_max)?;
        let h = 1.0 / (d_u.abs() * v.dims).max_element();
        (t1 > t0).then_some(Hit { t0, t1, volume: i, o_u, d_u, h })
    }

    /// Gathers the passages of the ray `o + t·d`, `t ∈ [t_min, t_max]`, through the volumes'
    /// supports (only absorbing ones when `absorbing_only`) and their sorted endpoints.
    fn collect(&self, o: Vec3, d: Vec3, t_min: f32, t_max: f32, absorbing_only: bool, rs: &mut RayScratch) {
        rs.hits.clear();
        rs.events.clear();
        rs.active.clear();
        self.bvh.for_each_hit(o, d, t_min, t_max, |i| {
            rs.hits.extend(self.passage(i, o, d, t_min, t_max, absorbing_only));
        });
        for (k, hit) in rs.hits.iter().enumerate() {
            rs.events.push(Event { t: hit.t0, hit: k as u32, enter: true });
            rs.events.push(Event { t: hit.t1, hit: k as u32, enter: false });
        }
        rs.events.sort_unstable_by(|a, b| a.t.total_cmp(&b.t).then(a.hit.cmp(&b.hit)).then(a.enter.cmp(&b.enter)));
    }
}

/// Calls `f(a, b, hits, active)` for each maximal interval `[a, b]` of positive length over
/// which the set of active passages is constant and not empty, in order along the ray, until
/// `f` returns false.
fn for_each_segment(rs: &mut RayScratch, mut f: impl FnMut(f32, f32, &[Hit], &[u32]) -> bool) {
    let RayScratch { hits, events, active } = rs;
    let mut prev = f32::NEG_INFINITY;
    for e in events.iter() {
        if !active.is_empty() && e.t > prev && !f(prev, e.t, hits, active) {
            return;
        }
        prev = e.t;
        if e.enter {
            active.push(e.hit);
        } else if let Some(k) = active.iter().position(|&h| h == e.hit) {
            active.swap_remove(k);
        }
    }
}

/// The number and length of the equal steps that cut `[a, b]` into pieces of at most
/// `step` times the finest active cell size along the ray.
fn steps(a: f32, b: f32, step: f32, hits: &[Hit], active: &[u32]) -> (u32, f32) {
    let h = step * active.iter().map(|&i| hits[i as usize].h).fold(f32::INFINITY, f32::min);
    let n = ((b - a) / h).ceil().max(1.0) as u32;
    (n, (b - a) / n as f32)
}

/// Splits the passage `[hit.t0, hit.t1]` at every crossing of the ray with a plane through
/// the cell centres of its volume (`dims` cells per axis), where the trilinear field has its
/// kinks, and calls `f(p, q)` for each piece in order: between two crossings the field is a
/// cubic polynomial in `t`.
fn for_each_piece(hit: &Hit, dims: Vec3, mut f: impl FnMut(f32, f32)) {
    let (a, b) = (hit.t0, hit.t1);
    let mut crossers = [Crosser { g0: 0.0, inv_k: 0.0, m: 0.0, dm: 0.0 }; 3];
    let mut count = 0;
    for axis in 0..3 {
        let k = hit.d_u[axis] * dims[axis];
        if k.abs() < 1e-12 {
            continue;
        }
        let g0 = hit.o_u[axis] * dims[axis] - 0.5;
        let ga = g0 + a * k;
        let (m, dm) = if k > 0.0 { (ga.floor() + 1.0, 1.0) } else { (ga.ceil() - 1.0, -1.0) };
        crossers[count] = Crosser { g0, inv_k: 1.0 / k, m, dm };
        count += 1;
    }
    let crossers = &mut crossers[..count];
    let mut p = a;
    loop {
        let q = crossers.iter().map(Crosser::t).fold(b, f32::min);
        // Step every crosser past q; each then lies strictly beyond q, so q grows every turn
        // (rounding can leave a first plane at or just before a).
        for c in crossers.iter_mut() {
            while c.t() <= q {
                c.m += c.dm;
            }
        }
        if q > p {
            f(p, q);
            p = q;
        }
        if q >= b {
            return;
        }
    }
}

/// [`Grid::sample_density`] with a fast path for points whose eight neighbouring cell centres
/// are all inside the grid (no padding checks); the same trilinear weights either way.
#[must_use]
fn density_at(grid: &Grid, u: Vec3) -> f32 {
    let dims = grid.dims();
    let g = u * dims.as_vec3() - 0.5;
    let base = g.floor();
    let last = (dims - 1).as_vec3();
    if !(base.cmpge(Vec3::ZERO).all() && base.cmplt(last).all()) {
        return grid.sample_density(u);
    }
    let f = g - base;
    let (nx, ny) = (dims.x as usize, dims.y as usize);
    let i = (base.z as usize * ny + base.y as usize) * nx + base.x as usize;
    let d = &grid.density()[i..];
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let row = |k: usize| lerp(d[k], d[k + 1], f.x);
    let plane = |k: usize| lerp(row(k), row(k + nx), f.y);
    lerp(plane(0), plane(nx * ny), f.z)
}

/// `(1 − e^{−τ}) / τ`, accurate near τ = 0 (where it tends to 1).
#[must_use]
fn one_minus_exp_over(tau: f32) -> f32 {
    if tau < 1e-3 { 1.0 - 0.5 * tau + tau * tau / 6.0 } else { -(-tau).exp_m1() / tau }
}
