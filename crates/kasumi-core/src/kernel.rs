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

use glam::Vec3;

/// `∫_{t_min}^{∞} K(p + q·t) dt`, in the units of `t` (world length when `q` is the image of a
/// unit world direction).
#[must_use]
pub fn tent3_line_integral(p: Vec3, q: Vec3, t_min: f32) -> f32 {
    // The support along the line, [lo, hi]: where every factor is positive. An axis the line
    // runs parallel to contributes a constant factor, and is then left out of `f` by zeroing
    // its `p` and `q` (a factor of 1).
    let (mut p, mut q) = (p.to_array(), q.to_array());
    let mut lo = t_min;
    let mut hi = f32::INFINITY;
    let mut constant = 1.0;
    let mut kinks = [f32::INFINITY; 3];
    for i in 0..3 {
        if q[i].abs() < 1e-12 {
            let w = 1.0 - p[i].abs();
            if w <= 0.0 {
                return 0.0;
            }
            constant *= w;
            (p[i], q[i]) = (0.0, 0.0);
            continue;
        }
        let inv = 1.0 / q[i];
        let (a, b) = ((-1.0 - p[i]) * inv, (1.0 - p[i]) * inv);
        lo = lo.max(a.min(b));
        hi = hi.min(a.max(b));
        kinks[i] = -p[i] * inv;
    }
    if lo.is_nan() || hi.is_nan() || lo >= hi || hi == f32::INFINITY {
        return 0.0;
    }
    let f = |t: f32| {
        (1.0 - (p[0] + q[0] * t).abs()).max(0.0)
            * (1.0 - (p[1] + q[1] * t).abs()).max(0.0)
            * (1.0 - (p[2] + q[2] * t).abs()).max(0.0)
    };
    // The kinks in order (a three-element sorting network); Simpson's rule on each piece of
    // [lo, hi] between them, exact for the cubic there.
    let [mut k0, mut k1, mut k2] = kinks;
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
}
