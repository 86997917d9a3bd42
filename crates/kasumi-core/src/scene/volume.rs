//! Voxel grids and their placement in the world.
//!
//! A grid holds values at cell centres `((i + 0.5) / nx, …)` of the unit cube `[0, 1]³`. The
//! continuous field is the trilinear interpolation of the grid padded with one cell of zeros on
//! every side, so it fades to zero over the half cell around the box: its support is the unit
//! cube grown by half a cell on each side. That is exactly what a sum of tent³ kernels centred on
//! the cells reproduces, which is why the splat compositor and the reference agree in the limit.

use glam::{Mat3, Quat, UVec3, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::ModelError;

/// A 3D texture: density plus optional per-voxel channels, `x` fastest, then `y`, then `z`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    dims: UVec3,
    density: Vec<f32>,
    normal: Option<Vec<Vec3>>,
    temperature: Option<Vec<f32>>,
    emission: Option<Vec<Vec3>>,
}

impl Grid {
    /// A density grid of `dims` cells; `density[((z * ny + y) * nx + x)]`.
    ///
    /// Fails when a dimension is zero, the length does not match, or a value is negative or
    /// not finite.
    pub fn try_new(dims: UVec3, density: Vec<f32>) -> Result<Self, ModelError> {
        if dims.min_element() == 0 {
            return Err(ModelError::new("dims", format!("every dimension must be ≥ 1, got {dims}")));
        }
        let n = dims.x as usize * dims.y as usize * dims.z as usize;
        if density.len() != n {
            return Err(ModelError::new(
                "density",
                format!("{} values for {}×{}×{} = {n} cells", density.len(), dims.x, dims.y, dims.z),
            ));
        }
        if let Some(i) = density.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(ModelError::new(format!("density[{i}]"), format!("{} is not a finite value ≥ 0", density[i])));
        }
        Ok(Self { dims, density, normal: None, temperature: None, emission: None })
    }

    /// A grid filled by evaluating `f` at every cell centre of the unit cube.
    pub fn from_fn(dims: UVec3, mut f: impl FnMut(Vec3) -> f32) -> Result<Self, ModelError> {
        let mut density = Vec::with_capacity(dims.x as usize * dims.y as usize * dims.z as usize);
        for z in 0..dims.z {
            for y in 0..dims.y {
                for x in 0..dims.x {
                    density.push(f(cell_centre(dims, UVec3::new(x, y, z))));
                }
            }
        }
        Self::try_new(dims, density)
    }

    /// Adds a per-voxel temperature channel in kelvin.
    pub fn with_temperature(mut self, kelvin: Vec<f32>) -> Result<Self, ModelError> {
        self.check_channel_len("temperature", kelvin.len())?;
        if let Some(i) = kelvin.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(ModelError::new(format!("temperature[{i}]"), "must be a finite kelvin value ≥ 0"));
        }
        self.temperature = Some(kelvin);
        Ok(self)
    }

    /// Adds a per-voxel emission colour (linear RGB, multiplies the material's `emission`).
    pub fn with_emission(mut self, rgb: Vec<Vec3>) -> Result<Self, ModelError> {
        self.check_channel_len("emission", rgb.len())?;
        if let Some(i) = rgb.iter().position(|v| !(v.is_finite() && v.min_element() >= 0.0)) {
            return Err(ModelError::new(format!("emission[{i}]"), "must be finite and ≥ 0"));
        }
        self.emission = Some(rgb);
        Ok(self)
    }

    /// Adds stored outward normals (otherwise Phong materials use `−∇ρ / |∇ρ|`).
    pub fn with_normals(mut self, normals: Vec<Vec3>) -> Result<Self, ModelError> {
        self.check_channel_len("normal", normals.len())?;
        if let Some(i) = normals.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::new(format!("normal[{i}]"), "must be finite"));
        }
        self.normal = Some(normals);
        Ok(self)
    }

    fn check_channel_len(&self, name: &str, len: usize) -> Result<(), ModelError> {
        if len == self.density.len() {
            Ok(())
        } else {
            Err(ModelError::new(name, format!("{len} values for {} cells", self.density.len())))
        }
    }

    /// Cells along x, y, z.
    #[must_use]
    pub fn dims(&self) -> UVec3 {
        self.dims
    }

    /// Bytes of the grid's channels: density, and normals, temperature and emission where
    /// present (4 bytes a value); the one measure of a grid's size for memory estimates.
    #[must_use]
    pub fn channel_bytes(&self) -> u64 {
        let values = 1
            + 3 * u64::from(self.normals().is_some())
            + u64::from(self.temperature().is_some())
            + 3 * u64::from(self.emission().is_some());
        self.len() as u64 * 4 * values
    }

    /// Number of cells.
    #[must_use]
    pub fn len(&self) -> usize {
        self.density.len()
    }

    /// Always false: a grid has at least one cell.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.density.is_empty()
    }

    /// Linear index of cell `(x, y, z)`.
    #[must_use]
    pub fn index(&self, c: UVec3) -> usize {
        ((c.z * self.dims.y + c.y) * self.dims.x + c.x) as usize
    }

    /// The density values, `x` fastest.
    #[must_use]
    pub fn density(&self) -> &[f32] {
        &self.density
    }

    /// Stored normals, if any.
    #[must_use]
    pub fn normals(&self) -> Option<&[Vec3]> {
        self.normal.as_deref()
    }

    /// Temperatures in kelvin, if any.
    #[must_use]
    pub fn temperature(&self) -> Option<&[f32]> {
        self.temperature.as_deref()
    }

    /// Emission colours, if any.
    #[must_use]
    pub fn emission(&self) -> Option<&[Vec3]> {
        self.emission.as_deref()
    }

    /// Largest density value.
    #[must_use]
    pub fn max_density(&self) -> f32 {
        self.density.iter().copied().fold(0.0, f32::max)
    }

    /// Trilinear density at `u` in the grid's unit cube (zero-padded outside).
    #[must_use]
    pub fn sample_density(&self, u: Vec3) -> f32 {
        trilinear(self.dims, u, |i| self.density[i])
    }

    /// Trilinear interpolation of `map(density)` (the attenuation curve's field ρ').
    #[must_use]
    pub fn sample_mapped_density(&self, u: Vec3, map: impl Fn(f32) -> f32) -> f32 {
        trilinear(self.dims, u, |i| map(self.density[i]))
    }

    /// Trilinear temperature at `u` (0 K outside or without the channel).
    #[must_use]
    pub fn sample_temperature(&self, u: Vec3) -> f32 {
        self.temperature.as_ref().map_or(0.0, |t| trilinear(self.dims, u, |i| t[i]))
    }

    /// Trilinear emission colour at `u` (1 without the channel).
    #[must_use]
    pub fn sample_emission(&self, u: Vec3) -> Vec3 {
        self.emission.as_ref().map_or(Vec3::ONE, |e| trilinear(self.dims, u, |i| e[i]))
    }

    /// Density gradient in unit-cube coordinates, by central differences of the trilinear field
    /// over one cell.
    #[must_use]
    pub fn gradient(&self, u: Vec3) -> Vec3 {
        let h = self.dims.as_vec3().recip();
        Vec3::new(
            self.sample_density(u + Vec3::X * h.x) - self.sample_density(u - Vec3::X * h.x),
            self.sample_density(u + Vec3::Y * h.y) - self.sample_density(u - Vec3::Y * h.y),
            self.sample_density(u + Vec3::Z * h.z) - self.sample_density(u - Vec3::Z * h.z),
        ) / (2.0 * h)
    }

    /// Outward normal at `u` in unit-cube coordinates: the stored channel if present, else
    /// `−∇ρ / |∇ρ|`; zero where undefined.
    #[must_use]
    pub(crate) fn normal_local(&self, u: Vec3) -> Vec3 {
        match &self.normal {
            Some(n) => trilinear(self.dims, u, |i| n[i]).normalize_or_zero(),
            None => (-self.gradient(u)).normalize_or_zero(),
        }
    }
}

/// Centre of cell `c` in unit-cube coordinates.
#[must_use]
pub fn cell_centre(dims: UVec3, c: UVec3) -> Vec3 {
    (c.as_vec3() + 0.5) / dims.as_vec3()
}

/// Trilinear interpolation of cell-centred values over the grid padded with one zero cell.
pub fn trilinear<T>(dims: UVec3, u: Vec3, fetch: impl Fn(usize) -> T) -> T
where
    T: Copy + Default + core::ops::Mul<f32, Output = T> + core::ops::Add<Output = T>,
{
    let g = u * dims.as_vec3() - 0.5;
    let base = g.floor();
    let f = g - base;
    let (bx, by, bz) = (base.x as i64, base.y as i64, base.z as i64);
    let (nx, ny, nz) = (dims.x as i64, dims.y as i64, dims.z as i64);
    if bx < -1 || by < -1 || bz < -1 || bx >= nx || by >= ny || bz >= nz {
        return T::default();
    }
    let mut acc = T::default();
    for dz in 0..2 {
        let z = bz + dz;
        if z < 0 || z >= nz {
            continue;
        }
        let wz = if dz == 0 { 1.0 - f.z } else { f.z };
        // Zero weights are common (cell centres, faces): skip their fetches, which may be costly.
        if wz == 0.0 {
            continue;
        }
        for dy in 0..2 {
            let y = by + dy;
            if y < 0 || y >= ny {
                continue;
            }
            let wy = if dy == 0 { 1.0 - f.y } else { f.y };
            if wy == 0.0 {
                continue;
            }
            for dx in 0..2 {
                let x = bx + dx;
                if x < 0 || x >= nx {
                    continue;
                }
                let wx = if dx == 0 { 1.0 - f.x } else { f.x };
                if wx == 0.0 {
                    continue;
                }
                acc = acc + fetch(((z * ny + y) * nx + x) as usize) * (wx * wy * wz);
            }
        }
    }
    acc
}

/// Placement of a grid's unit cube in the world: scale, then rotation, then translation,
/// `world = translation + rotation · (scale ⊙ u)`.
///
/// The unit cube's corner `u = 0` maps to `translation`; [`Transform::centred`] builds one from
/// a centre instead.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Size of the box along its own axes, world units.
    pub scale: Vec3,
    /// Unit quaternion.
    pub rotation: Quat,
    /// World position of the cube's corner `u = (0, 0, 0)`.
    pub translation: Vec3,
}

impl Transform {
    /// A box of `size` centred on `centre`, rotated by `rotation` about its centre.
    #[must_use]
    pub fn centred(centre: Vec3, size: Vec3, rotation: Quat) -> Self {
        Self { scale: size, rotation, translation: centre - rotation * (0.5 * size) }
    }

    /// Unit-cube coordinates to world.
    #[must_use]
    pub fn to_world(&self, u: Vec3) -> Vec3 {
        self.translation + self.rotation * (self.scale * u)
    }

    /// World to unit-cube coordinates.
    #[must_use]
    pub fn to_local(&self, p: Vec3) -> Vec3 {
        (self.rotation.inverse() * (p - self.translation)) / self.scale
    }

    /// World-space direction to unit-cube coordinates (no translation).
    #[must_use]
    pub(crate) fn dir_to_local(&self, d: Vec3) -> Vec3 {
        (self.rotation.inverse() * d) / self.scale
    }

    /// The linear part, columns = world images of the unit cube's axes.
    #[must_use]
    pub fn linear(&self) -> Mat3 {
        Mat3::from_quat(self.rotation) * Mat3::from_diagonal(self.scale)
    }

    /// The world edge vectors of one cell of a grid of `dims` cells placed by this transform
    /// (columns: the edges along the grid's x, y and z).
    #[must_use]
    pub fn cell_axes(&self, dims: UVec3) -> Mat3 {
        self.linear() * Mat3::from_diagonal(dims.as_vec3().recip())
    }

    /// The world edge lengths of one cell of a grid of `dims` cells placed by this transform.
    #[must_use]
    pub fn cell_size(&self, dims: UVec3) -> Vec3 {
        self.scale / dims.as_vec3()
    }

    /// Local normal (unit-cube coordinates) to a world unit normal (inverse transpose).
    #[must_use]
    pub(crate) fn normal_to_world(&self, n: Vec3) -> Vec3 {
        (self.rotation * (n / self.scale)).normalize_or_zero()
    }

    /// World-space axis-aligned bounds of the box grown by `pad` (unit-cube units per axis).
    #[must_use]
    pub fn world_bounds(&self, pad: Vec3) -> Aabb {
        Aabb::new(-pad, Vec3::ONE + pad).corners().into_iter().fold(Aabb::EMPTY, |b, c| b.union_point(self.to_world(c)))
    }

    /// Rotation from Euler angles in degrees, applied about world X first, then Y, then Z
    /// (`q = Rz · Ry · Rx`): the form scene files use.
    #[must_use]
    pub fn rotation_from_euler_deg(deg: Vec3) -> Quat {
        let r = deg * (core::f32::consts::PI / 180.0);
        Quat::from_rotation_z(r.z) * Quat::from_rotation_y(r.y) * Quat::from_rotation_x(r.x)
    }
}

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box (union identity).
    pub const EMPTY: Self = Self { min: Vec3::splat(f32::INFINITY), max: Vec3::splat(f32::NEG_INFINITY) };

    /// The box from `min` to `max`.
    #[must_use]
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Self { min, max }
    }

    /// The eight corners, corner `i` taking `max` on the axes whose bit is set in `i` (bit 0 x,
    /// bit 1 y, bit 2 z).
    #[must_use]
    pub fn corners(&self) -> [Vec3; 8] {
        std::array::from_fn(|i| {
            Vec3::new(
                if i & 1 == 0 { self.min.x } else { self.max.x },
                if i & 2 == 0 { self.min.y } else { self.max.y },
                if i & 4 == 0 { self.min.z } else { self.max.z },
            )
        })
    }

    /// Smallest box holding `self` and `p`.
    #[must_use]
    pub fn union_point(self, p: Vec3) -> Self {
        Self { min: self.min.min(p), max: self.max.max(p) }
    }

    /// Smallest box holding both.
    #[must_use]
    pub fn union(self, o: Self) -> Self {
        Self { min: self.min.min(o.min), max: self.max.max(o.max) }
    }

    /// Centre point.
    #[must_use]
    pub fn centre(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }

    /// True when no point is inside.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }

    /// Parametric entry and exit of the ray `o + t·d` (`inv_d = 1/d`), `None` when it misses
    /// or the overlap with `[t_min, t_max]` is empty.
    #[must_use]
    pub fn intersect(&self, o: Vec3, inv_d: Vec3, t_min: f32, t_max: f32) -> Option<(f32, f32)> {
        let t0 = (self.min - o) * inv_d;
        let t1 = (self.max - o) * inv_d;
        let lo = t0.min(t1).max_element().max(t_min);
        let hi = t0.max(t1).min_element().min(t_max);
        (lo <= hi).then_some((lo, hi))
    }
}

/// One placed volume: an instance of a shared grid with its own transform and density scale.
#[derive(Clone, Debug, PartialEq)]
pub struct Volume {
    /// Name for messages and the viewer.
    pub name: String,
    /// Index into [`crate::scene::Scene::grids`].
    pub grid: usize,
    /// Index into [`crate::scene::Scene::materials`].
    pub material: usize,
    /// Placement of the grid's unit cube.
    pub transform: Transform,
    /// Multiplies every density value of the grid for this instance.
    pub density_scale: f32,
}

impl Volume {
    /// Half a cell of the grid in unit-cube units: how far the zero-padded field reaches
    /// outside the unit cube.
    #[must_use]
    pub(crate) fn support_pad(grid: &Grid) -> Vec3 {
        0.5 / grid.dims().as_vec3()
    }
}
