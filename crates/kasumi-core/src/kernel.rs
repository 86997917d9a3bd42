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
    let mut lo = t_min;
    let mut hi = f32::INFINITY;
    let mut constant = 1.0;
    let mut pts = [0.0f32; 5];
    let mut n = 0;
    let mut varying = [false; 3];
    for i in 0..3 {
        let (pi, qi) = (p[i], q[i]);
        if qi.abs() < 1e-12 {
            let w = 1.0 - pi.abs();
            if w <= 0.0 {
                return 0.0;
            }
            constant *= w;
            continue;
        }
        varying[i] = true;
        let inv = 1.0 / qi;
        let (a, b) = ((-1.0 - pi) * inv, (1.0 - pi) * inv);
        lo = lo.max(a.min(b));
        hi = hi.min(a.max(b));
        pts[2 + n] = -pi * inv;
        n += 1;
    }
    if lo.is_nan() || hi.is_nan() || lo >= hi || hi == f32::INFINITY {
        return 0.0;
    }
    pts[0] = lo;
    pts[1] = hi;
    let mut m = 2;
    for k in 2..2 + n {
        if pts[k] > lo && pts[k] < hi {
            pts[m] = pts[k];
            m += 1;
        }
    }
    let pts = &mut pts[..m];
    pts.sort_unstable_by(f32::total_cmp);
    let f = |t: f32| {
        let mut v = constant;
        for i in 0..3 {
            if varying[i] {
                v *= (1.0 - (p[i] + q[i] * t).abs()).max(0.0);
            }
        }
        v
    };
    let mut sum = 0.0;
    let mut fa = f(pts[0]);
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let fb = f(b);
        sum += (b - a) / 6.0 * (fa + 4.0 * f(0.5 * (a + b)) + fb);
        fa = fb;
    }
    sum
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
