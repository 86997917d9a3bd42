//! Building blocks shared by the generators: a seeded SplitMix64 stream, 3D gradient noise, the
//! noisy-sphere template, and the parameter checks behind every `Params::validate`.
//!
//! Everything here is a pure function of its seed, so a generator run twice with the same
//! parameters produces bit-identical scenes on every platform (only integer hashing and IEEE
//! f32 arithmetic; no platform RNG, no hash-map iteration order).
//!
//! - [`Rng`] is SplitMix64 (Steele, Lea and Flood, "Fast splittable pseudorandom number
//!   generators", OOPSLA 2014): one 64-bit add and a three-step mix per draw, good enough for
//!   placing particles and far simpler than an external crate.
//! - [`gradient_noise`] is Perlin's improved gradient noise (Perlin, "Improving noise",
//!   SIGGRAPH 2002: quintic fade, gradients to the 12 cube edges) with the permutation table
//!   replaced by an integer hash of the lattice point and a seed, so every seed is its own
//!   noise field and none has to be stored. [`fbm`] sums octaves of it.

use glam::{Quat, Vec3};
use kasumi_core::ModelError;
use kasumi_core::scene::{MAX_SIZE, MIN_SIZE};

/// SplitMix64: a small, fast, seeded pseudorandom stream.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A stream starting from `seed`.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in `[0, 1)`, 24 bits of precision.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in `0..n` (`n ≥ 1`), by the multiply-shift reduction.
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// Uniform on the unit sphere.
    pub fn unit_vector(&mut self) -> Vec3 {
        let z = self.range(-1.0, 1.0);
        let phi = self.range(0.0, core::f32::consts::TAU);
        let r = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new(r * phi.cos(), r * phi.sin(), z)
    }

    /// Uniform in the unit ball.
    pub fn in_ball(&mut self) -> Vec3 {
        self.unit_vector() * self.unit().cbrt()
    }

    /// A uniformly distributed rotation (Shoemake, "Uniform random rotations", Graphics
    /// Gems III, 1992).
    pub fn rotation(&mut self) -> Quat {
        let (u1, u2, u3) =
            (self.unit(), self.range(0.0, core::f32::consts::TAU), self.range(0.0, core::f32::consts::TAU));
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        Quat::from_xyzw(a * u2.sin(), a * u2.cos(), b * u3.sin(), b * u3.cos()).normalize()
    }

    /// An independent stream derived from this one (for a sub-task whose draw count must not
    /// shift the parent's sequence).
    pub fn fork(&mut self) -> Self {
        Self::new(self.next_u64())
    }
}

/// The SplitMix64 finaliser: a bijective 64-bit mix.
#[must_use]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hash of a lattice point and a seed.
#[must_use]
fn hash3(x: i32, y: i32, z: i32, seed: u64) -> u64 {
    let k = (x as u32 as u64) | ((y as u32 as u64) << 32);
    mix64(mix64(k ^ seed.rotate_left(17)) ^ (z as u32 as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// Dot product of the lattice gradient selected by `h` (one of the 12 cube-edge directions)
/// with the offset `d`.
#[must_use]
fn grad_dot(h: u64, d: Vec3) -> f32 {
    match h % 12 {
        0 => d.x + d.y,
        1 => -d.x + d.y,
        2 => d.x - d.y,
        3 => -d.x - d.y,
        4 => d.x + d.z,
        5 => -d.x + d.z,
        6 => d.x - d.z,
        7 => -d.x - d.z,
        8 => d.y + d.z,
        9 => -d.y + d.z,
        10 => d.y - d.z,
        _ => -d.y - d.z,
    }
}

/// Perlin's quintic fade `6t⁵ − 15t⁴ + 10t³`.
#[must_use]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Seeded 3D gradient noise at `p`, in about `[−1, 1]`, zero on the integer lattice.
#[must_use]
pub fn gradient_noise(p: Vec3, seed: u64) -> f32 {
    let b = p.floor();
    let f = p - b;
    let (ix, iy, iz) = (b.x as i32, b.y as i32, b.z as i32);
    let w = Vec3::new(fade(f.x), fade(f.y), fade(f.z));
    let corner = |dx: i32, dy: i32, dz: i32| {
        let d = f - Vec3::new(dx as f32, dy as f32, dz as f32);
        // `as i32` saturates for huge `p` (a scene may size a cloud up to f32::MAX): the
        // neighbour of the last lattice point wraps around rather than overflowing.
        grad_dot(hash3(ix.wrapping_add(dx), iy.wrapping_add(dy), iz.wrapping_add(dz), seed), d)
    };
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), w.x);
    let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), w.x);
    let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), w.x);
    let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), w.x);
    lerp(lerp(x00, x10, w.y), lerp(x01, x11, w.y), w.z)
}

/// Fractal sum of `octaves` of [`gradient_noise`], frequency doubling and amplitude halving
/// each octave, normalised so the result stays in about `[−1, 1]`.
#[must_use]
pub fn fbm(p: Vec3, octaves: u32, seed: u64) -> f32 {
    let (mut sum, mut amp, mut norm, mut freq) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * gradient_noise(p * freq, seed.wrapping_add(u64::from(o)));
        norm += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    if norm > 0.0 { sum / norm } else { 0.0 }
}

/// Hermite smoothstep of `x` between `e0` and `e1` (clamped).
#[must_use]
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A noisy sphere on a `res³` grid: the density template clouds and fireballs instance.
///
/// With `x = 2u − 1` the cube's centred coordinates and `d = |x|`, the density is
/// `smoothstep(0, 0.4, 1 − d + amplitude·fbm(2x + offset)) · clamp(4(1 − d), 0, 1)`: a ball
/// with a lumpy edge whose noise is frozen per template by `seed`, and which is exactly zero
/// on the cube's faces so that the zero padding of the trilinear field adds no seam. Values
/// are in `[0, 1]`.
#[must_use]
pub fn noisy_sphere(res: u32, amplitude: f32, seed: u64) -> Vec<f32> {
    let offset = Rng::new(seed).unit_vector() * 17.0;
    let n = res as usize;
    let mut out = Vec::with_capacity(n * n * n);
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                let c = (Vec3::new(x as f32, y as f32, z as f32) + 0.5) / res as f32 * 2.0 - 1.0;
                let d = c.length();
                let s = 1.0 - d + amplitude * fbm(2.0 * c + offset, 3, seed);
                out.push(smoothstep(0.0, 0.4, s) * (4.0 * (1.0 - d)).clamp(0.0, 1.0));
            }
        }
    }
    out
}

/// `Ok` when `v` is finite and `> 0`; otherwise an error naming `path`.
pub(crate) fn positive(path: &str, v: f32) -> Result<(), ModelError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ModelError::new(path, format!("{v} must be a finite number > 0")))
    }
}

/// `Ok` when `v` is finite and `≥ 0`; otherwise an error naming `path`.
pub(crate) fn non_negative(path: &str, v: f32) -> Result<(), ModelError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::new(path, format!("{v} must be a finite number ≥ 0")))
    }
}

/// `Ok` when `v` is in `[lo, hi]`; otherwise an error naming `path` and the range.
pub(crate) fn within(path: &str, v: f32, lo: f32, hi: f32) -> Result<(), ModelError> {
    if (lo..=hi).contains(&v) { Ok(()) } else { Err(ModelError::new(path, format!("{v} must be in [{lo}, {hi}]"))) }
}

/// `Ok` when the integer `v` is in `lo..=hi`; otherwise an error naming `path` and the range.
pub(crate) fn count(path: &str, v: u32, lo: u32, hi: u32) -> Result<(), ModelError> {
    if (lo..=hi).contains(&v) { Ok(()) } else { Err(ModelError::new(path, format!("{v} must be in {lo}..={hi}"))) }
}

/// `Ok` when every channel of `v` is finite and `≥ 0`; otherwise an error naming `path`.
pub(crate) fn non_negative_rgb(path: &str, v: Vec3) -> Result<(), ModelError> {
    if v.is_finite() && v.min_element() >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::new(path, format!("{v} must be finite with every component ≥ 0")))
    }
}

/// `Ok` when the length `v` is in [[`MIN_SIZE`], [`MAX_SIZE`]] world units, the range of a
/// volume's size; otherwise an error naming `path`.
pub(crate) fn length(path: &str, v: f32) -> Result<(), ModelError> {
    if (MIN_SIZE..=MAX_SIZE).contains(&v) {
        Ok(())
    } else {
        Err(ModelError::new(path, format!("{v} must be in [{MIN_SIZE:e}, {MAX_SIZE:e}] world units (f32 precision)")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_far_from_the_origin_does_not_overflow() {
        // Found by the `scene` fuzz target: a cloud of size 1e38 samples noise at ~1e38, which
        // overflowed `i32` (a panic with overflow checks, as in debug builds and fuzzing).
        for p in [Vec3::new(1e38, -1e38, 3e9), Vec3::splat(i32::MAX as f32), Vec3::splat(f32::MAX)] {
            let _ = gradient_noise(p, 7);
            let _ = fbm(p, 4, 7);
        }
        assert_eq!(gradient_noise(Vec3::new(1.0, 2.0, 3.0), 7), 0.0, "zero on the lattice");
    }
}
