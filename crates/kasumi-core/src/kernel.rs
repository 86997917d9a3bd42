//! The splat reconstruction kernel: tent³, and its exact line integral.
//!
//! A voxel's kernel is `K(p) = Π_i max(0, 1 − |p_i|)` in kernel coordinates (the cell's own
//! frame, one cell = 1 unit, centred on the cell centre). Summed over the cells of a grid with
//! the cell values as weights it reproduces the trilinear field exactly, zero padding
//! included. A ray through the voxel therefore sees the optical depth
//! `σ · ∫ K(p + q·t) dt`, which this module integrates exactly: along a line each factor is
//! piecewise linear with at most one kink, so the product is a cubic between at most five
//! breakpoints and Simpson's rule is exact on every piece. `∫∫ F dA` over the image plane is
//! the cell volume in every direction, so splats conserve mass at any view angle.

use glam::{BVec3A, Vec3, Vec3A, Vec4};

/// `∫_{t_min}^{∞} K(p + q·t) dt`, in the units of `t` (world length when `q` is the image of a
/// unit world direction).
#[inline]
#[must_use]
pub fn tent3_line_integral(p: Vec3, q: Vec3, t_min: f32) -> f32 {
    ParallelLines::new(q).integral(p, t_min)
}

/// Lines of one direction `q` through the kernel, with what depends on `q` alone (its
/// reciprocals) computed once: a light pass integrates a directional light's parallel texel
/// rays through every cell of a volume. The three axes are evaluated together in SIMD lanes,
/// and a line that misses the support returns after its bounds; [`tent3_line_integral4`]
/// instead takes four lines of their own directions, one to a lane.
#[derive(Clone, Copy, Debug)]
pub struct ParallelLines {
    /// `q`, with the axes the lines run parallel to zeroed (their factor is then constant).
    q: Vec3A,
    /// `1/q_i` (0 on parallel axes).
    inv: Vec3A,
    parallel: BVec3A,
}

impl ParallelLines {
    /// Lines along `q` (kernel coordinates).
    #[inline]
    #[must_use]
    pub fn new(q: Vec3) -> Self {
        let q = Vec3A::from(q);
        let parallel = q.abs().cmplt(Vec3A::splat(1e-12));
        Self {
            q: Vec3A::select(parallel, Vec3A::ZERO, q),
            inv: Vec3A::select(parallel, Vec3A::ZERO, q.recip()),
            parallel,
        }
    }

    /// [`tent3_line_integral`]`(p, q, t_min)` for this direction `q`.
    // Always inlined: in the light pass's innermost loop the compiler otherwise keeps a call,
    // which reloads the direction's constants for every texel.
    #[inline(always)]
    #[must_use]
    pub fn integral(&self, p: Vec3, t_min: f32) -> f32 {
        let p = Vec3A::from(p);
        // A parallel axis contributes the constant factor `1 − |p_i|` and is then left out of
        // `f` by zeroing its `p` (with `q_i = 0`, a factor of 1).
        let mut constant = 1.0;
        if self.parallel.any() {
            let w = Vec3A::select(self.parallel, Vec3A::ONE - p.abs(), Vec3A::ONE);
            if w.min_element() <= 0.0 {
                return 0.0;
            }
            constant = w.element_product();
        }
        let p = Vec3A::select(self.parallel, Vec3A::ZERO, p);
        // The support along the line, [lo, hi]: where every factor is positive.
        let a = (Vec3A::NEG_ONE - p) * self.inv;
        let b = (Vec3A::ONE - p) * self.inv;
        let lo = Vec3A::select(self.parallel, Vec3A::NEG_INFINITY, a.min(b)).max_element().max(t_min);
        let hi = Vec3A::select(self.parallel, Vec3A::INFINITY, a.max(b)).min_element();
        if lo.is_nan() || hi.is_nan() || lo >= hi || hi == f32::INFINITY {
            return 0.0;
        }
        let q = self.q;
        let f = |t: f32| (Vec3A::ONE - (p + q * t).abs()).max(Vec3A::ZERO).element_product();
        // The kinks in order (a three-element sorting network); Simpson's rule on each piece of
        // [lo, hi] between them, exact for the cubic there.
        let kinks = Vec3A::select(self.parallel, Vec3A::INFINITY, -p * self.inv);
        let (mut k0, mut k1, mut k2) = (kinks.x, kinks.y, kinks.z);
        if k0 > k1 {
            (k0, k1) = (k1, k0);
        }
        if k1 > k2 {
            (k1, k2) = (k2, k1);
        }
        if k0 > k1 {
            (k0, k1) = (k1, k0);
        }
        let (mut a, mut fa) = (lo, f(lo));
        let mut sum = 0.0;
        for b in [k0, k1, k2, hi] {
            if b > a && b <= hi {
                let fb = f(b);
                sum += (b - a) * (fa + 4.0 * f(0.5 * (a + b)) + fb);
                (a, fa) = (b, fb);
            }
        }
        constant * sum / 6.0
    }
}

/// [`tent3_line_integral`] for four lines at once, one in each SIMD lane: `p[i]` and `q[i]` hold
/// axis `i` of the four points and directions. A point light's texel rays come four to a row of
/// a footprint, each with its own direction; the scalar form spends its lanes on the three axes
/// (one idle), inverts each direction and branches on every kink, this one integrates the same
/// pieces branch-free, with the kinks clamped to the support (a kink outside it makes a piece of
/// zero width), each from the three factors at its two ends (15 factor evaluations where
/// Simpson's rule takes 27: about 6% less time on a point light's pass). Where lines share a
/// direction and most miss the support (parallel light, a splat's pixels) the scalar form is
/// faster: it stops after the bounds.
#[inline]
#[must_use]
pub fn tent3_line_integral4(p: [Vec4; 3], q: [Vec4; 3], t_min: f32) -> Vec4 {
    let (inf, ninf) = (Vec4::splat(f32::INFINITY), Vec4::splat(f32::NEG_INFINITY));
    let (mut lo, mut hi) = (Vec4::splat(t_min), inf);
    let mut kinks = [inf; 3];
    let mut q0 = q;
    for i in 0..3 {
        // An axis the line runs parallel to has the constant factor `1 − |p_i|` (which `f` below
        // evaluates as such with `q_i = 0`), no kink and no bound on the support along the line.
        let parallel = q[i].abs().cmplt(Vec4::splat(1e-12));
        let inv = Vec4::select(parallel, Vec4::ZERO, q[i].recip());
        q0[i] = Vec4::select(parallel, Vec4::ZERO, q[i]);
        let a = (Vec4::NEG_ONE - p[i]) * inv;
        let b = (Vec4::ONE - p[i]) * inv;
        lo = lo.max(Vec4::select(parallel, ninf, a.min(b)));
        hi = hi.min(Vec4::select(parallel, inf, a.max(b)));
        kinks[i] = Vec4::select(parallel, inf, -p[i] * inv);
    }
    // Lanes whose line misses the support (or has no direction at all) integrate to zero; their
    // sums may hold infinities or NaN. Four misses (the corners of a footprint's rectangle) cost
    // only the bounds.
    let crosses = lo.cmplt(hi) & hi.cmplt(inf);
    if !crosses.any() {
        return Vec4::ZERO;
    }
    // The three factors at a point of the line.
    let factors =
        |t: Vec4| -> [Vec4; 3] { core::array::from_fn(|i| (Vec4::ONE - (p[i] + q0[i] * t).abs()).max(Vec4::ZERO)) };
    // The kinks in order (a sorting network of min/max), clamped to [lo, hi].
    let [k0, k1, k2] = kinks;
    let (k0, k1) = (k0.min(k1), k0.max(k1));
    let (k1, k2) = (k1.min(k2), k1.max(k2));
    let (k0, k1) = (k0.min(k1), k0.max(k1));
    let clamp = |k: Vec4| k.max(lo).min(hi);
    let points = [lo, clamp(k0), clamp(k1), clamp(k2), hi];
    // Between breakpoints every factor is linear, so a piece's integral follows from the
    // factors at its ends: for linear f, g, h, ∫ fgh over [a, b] is (b − a)/12 times
    // 3f₀g₀h₀ + 3f₁g₁h₁ and the six mixed products, here
    // h₀(s + 2f₀g₀) + h₁(s + 2f₁g₁) with s = f₀g₀ + f₁g₁ + f₀g₁ + f₁g₀.
    let mut sum = Vec4::ZERO;
    let [mut f0, mut g0, mut h0] = factors(lo);
    let mut p0 = f0 * g0;
    for w in points.windows(2) {
        let [f1, g1, h1] = factors(w[1]);
        let p1 = f1 * g1;
        let s = p0 + p1 + f0 * g1 + f1 * g0;
        sum += (w[1] - w[0]) * (h0 * (s + 2.0 * p0) + h1 * (s + 2.0 * p1));
        (f0, g0, h0, p0) = (f1, g1, h1, p1);
    }
    Vec4::select(crosses, sum / 12.0, Vec4::ZERO)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(p: Vec3, q: Vec3, t_min: f32) -> f64 {
        let n = 200_000;
        let (a, b) = (-20.0f64, 20.0f64);
        let dt = (b - a) / n as f64;
        (0..n)
            .map(|k| {
                let t = a + (k as f64 + 0.5) * dt;
                if t < t_min as f64 {
                    return 0.0;
                }
                let x = p.as_dvec3() + q.as_dvec3() * t;
                (1.0 - x.x.abs()).max(0.0) * (1.0 - x.y.abs()).max(0.0) * (1.0 - x.z.abs()).max(0.0) * dt
            })
            .sum()
    }

    #[test]
    fn matches_brute_force() {
        let cases = [
            (Vec3::new(0.0, 0.0, -5.0), Vec3::Z),
            (Vec3::new(0.3, -0.2, -5.0), Vec3::new(0.1, 0.2, 1.0).normalize()),
            (Vec3::new(0.5, 0.5, 0.5), Vec3::new(-1.0, -1.0, -1.0).normalize()),
            (Vec3::new(0.1, 0.7, 0.0), Vec3::new(1.0, 0.0, 0.0)),
            (Vec3::new(-3.0, 0.2, 0.1), Vec3::new(2.0, 0.3, -0.1)),
        ];
        for (p, q) in cases {
            for t_min in [-100.0, 2.0, 5.0] {
                let exact = tent3_line_integral(p, q, t_min) as f64;
                let b = brute(p, q, t_min);
                assert!((exact - b).abs() < 1e-4, "p={p} q={q} t_min={t_min}: {exact} vs {b}");
            }
        }
    }

    #[test]
    fn matches_brute_force_on_random_lines() {
        // Lines through and past the support, some parallel to an axis or a face.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut unit = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut crossing = 0;
        for k in 0..300 {
            // Every other line starts near the axis and runs along it, so most cross.
            let (spread, tilt) = if k % 2 == 0 { (4.0, 2.0) } else { (1.6, 0.2) };
            let p = Vec3::new((unit() - 0.5) * spread, (unit() - 0.5) * spread, unit() - 3.5);
            let mut q = Vec3::new((unit() - 0.5) * tilt, (unit() - 0.5) * tilt, 0.3 + 0.7 * unit());
            if k % 5 == 0 {
                q[k % 3] = 0.0;
            }
            let t_min = [-100.0, 0.0, 2.5][k % 3];
            let exact = f64::from(tent3_line_integral(p, q, t_min));
            let b = brute(p, q, t_min);
            assert!((exact - b).abs() < 1e-4, "p={p} q={q} t_min={t_min}: {exact} vs {b}");
            crossing += usize::from(b > 1e-3);
        }
        assert!(crossing > 60, "only {crossing} of the lines cross the support");
    }

    #[test]
    fn projected_mass_is_one_in_every_direction() {
        for dir in [
            Vec3::Z,
            Vec3::new(1.0, 1.0, 0.0).normalize(),
            Vec3::ONE.normalize(),
            Vec3::new(0.3, -0.5, 0.8).normalize(),
        ] {
            let (u, v) = dir.any_orthonormal_pair();
            let n = 240;
            let r = 2.0;
            let da = (2.0 * r / n as f32).powi(2);
            let mut mass = 0.0f64;
            for i in 0..n {
                for j in 0..n {
                    let a = -r + (i as f32 + 0.5) * 2.0 * r / n as f32;
                    let b = -r + (j as f32 + 0.5) * 2.0 * r / n as f32;
                    let p = u * a + v * b - 10.0 * dir;
                    mass += (tent3_line_integral(p, dir, -1e9) * da) as f64;
                }
            }
            assert!((mass - 1.0).abs() < 2e-3, "{dir}: {mass}");
        }
    }

    #[test]
    fn four_lanes_match_the_scalar_integral() {
        let mut rng = crate::test_scenes::SplitMix64(0x2545_f491_4f6c_dd1d);
        let mut unit = || rng.unit();
        let mut crossing = 0;
        for k in 0..400 {
            let t_min = [f32::NEG_INFINITY, -100.0, 0.0, 2.5][k % 4];
            let lines: [(Vec3, Vec3); 4] = core::array::from_fn(|lane| {
                let p = Vec3::new((unit() - 0.5) * 3.0, (unit() - 0.5) * 3.0, unit() - 3.5);
                let mut q = Vec3::new((unit() - 0.5) * 2.0, (unit() - 0.5) * 2.0, 0.3 + 0.7 * unit());
                // Some lines parallel to one axis or two, and one with no direction.
                if (k + lane) % 5 == 0 {
                    q[(k + lane) % 3] = 0.0;
                }
                if (k + lane) % 11 == 0 {
                    q[(k + lane + 1) % 3] = 0.0;
                    q[(k + lane + 2) % 3] = 0.0;
                }
                if k == 7 && lane == 2 {
                    q = Vec3::ZERO;
                }
                (p, q)
            });
            let axis = |v: &dyn Fn(usize) -> Vec3, i: usize| Vec4::from_array(core::array::from_fn(|l| v(l)[i]));
            let (ps, qs) = (|l: usize| lines[l].0, |l: usize| lines[l].1);
            let four = tent3_line_integral4(
                core::array::from_fn(|i| axis(&ps, i)),
                core::array::from_fn(|i| axis(&qs, i)),
                t_min,
            );
            for (lane, (p, q)) in lines.iter().enumerate() {
                let one = tent3_line_integral(*p, *q, t_min);
                assert!(
                    (four[lane] - one).abs() <= 1e-5 * one.max(1.0),
                    "p={p} q={q} t_min={t_min}: {} vs {one}",
                    four[lane]
                );
                crossing += usize::from(one > 1e-3);
            }
        }
        assert!(crossing > 100, "only {crossing} of the lines cross the support");
    }
}
