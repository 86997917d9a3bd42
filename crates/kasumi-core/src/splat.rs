//! The shaded, view-sorted voxel stream that both compositors (CPU here, wgpu in
//! `kasumi-gpu`) consume, and the per-pixel evaluation of one splat that both must match.
//!
//! Every splat lays down optical depth `σ·F` and colour with premultiplied alpha, where `F` is
//! the exact line integral of the voxel's tent³ kernel along the pixel's ray
//! (`crate::kernel`): `α = 1 − exp(−σF)`, `rgb = J·exp(g·k)·E(σF, c)`, where `g` is the splat's
//! source slope ([`Splat::slope`]: how `ln J` changes per kernel unit, set by the view pass), `k`
//! the kernel-space point of the ray nearest the cell centre, and [`sloped_emission`] `E` the
//! emission of a chord of depth `σF` along which the source changes by `exp(2c)`, `c` the slope
//! along the ray over half the chord (`E = α` for `c = 0`). A non-absorbing emissive voxel has
//! `σ = 0` and adds `F·ε` with `α = 0`: one blend state (ONE, ONE_MINUS_SRC_ALPHA), one sorted
//! stream. Integration starts at the eye (`t ≥ 0`), which clips splats exactly at the camera
//! and keeps a camera inside a volume free of holes.
//!
//! Splats whose cells project narrower than [`MIN_FOOTPRINT_PX`] are box-filtered instead
//! ([`PixelArea`]): a pixel receives the kernel's integral over its square, as the reference's
//! pixel value is the mean radiance over the square. Point-sampling such a kernel at pixel
//! centres would alias its mass away (or onto one pixel); the box filter keeps the mass and
//! spreads it no wider than the pixel itself does. An absorbing one covers the share `f/F_e` of
//! the pixel at its own depth `σ·F_e` ([`CORE_CHORD`]), not the whole pixel at the mean depth
//! `σ·f`, which would make a thick sub-pixel cell opaquer than its pixel.

use bytemuck::{Pod, Zeroable};
use glam::{Mat3, Vec2, Vec2Swizzles, Vec3, Vec4};

use crate::kernel::tent3_line_integral;
use crate::scene::View;

/// Smallest on-screen cell size, in pixels, that is point-sampled at pixel centres; narrower
/// cells are box-filtered ([`PixelArea`]).
pub const MIN_FOOTPRINT_PX: f32 = 1.0;

/// One shaded voxel. 36 bytes, laid out for a GPU storage buffer.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Splat {
    /// World position of the cell centre.
    pub centre: [f32; 3],
    /// Index into [`SplatStream::bases`].
    pub basis: u32,
    /// Extinction at the kernel's peak, `γ·ρ` (world⁻¹); 0 for non-absorbing emission.
    pub sigma: f32,
    /// Absorbing: `J`, radiance per unit extinction. Non-absorbing: emission per unit length
    /// at the kernel's peak, `γ·ρ·Ie`.
    pub colour: [f32; 3],
    /// How `ln J` changes across the kernel, per kernel unit along each cell axis
    /// ([`pack_slope`]); 0 for a constant source.
    pub slope: u32,
}

/// Largest slope of `ln J` per kernel unit that [`pack_slope`] holds.
pub const SLOPE_RANGE: f32 = 4.0;

/// Three slopes in `[−SLOPE_RANGE, SLOPE_RANGE]` (clamped) as 10-bit signed fixed point, `x` in
/// the low bits: a resolution of 0.008 per kernel unit, below a tenth of a percent of `J`
/// across a cell.
#[must_use]
pub fn pack_slope(g: Vec3) -> u32 {
    let q = |v: f32| ((v.clamp(-SLOPE_RANGE, SLOPE_RANGE) / SLOPE_RANGE * 511.0).round() as i32 as u32) & 0x3ff;
    q(g.x) | q(g.y) << 10 | q(g.z) << 20
}

/// The slopes [`pack_slope`] stored.
#[must_use]
pub fn unpack_slope(bits: u32) -> Vec3 {
    let q = |shift: u32| ((bits << (22 - shift)) as i32 >> 22) as f32 * (SLOPE_RANGE / 511.0);
    Vec3::new(q(0), q(10), q(20))
}

/// The cell basis shared by all splats of one volume instance at one level.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CellBasis {
    /// Rows of the world → kernel-coordinate linear map (`w` unused).
    pub to_kernel: [[f32; 4]; 3],
    /// World edge vectors of one cell (columns of the inverse map; `w` = edge length).
    pub axes: [[f32; 4]; 3],
}

impl CellBasis {
    /// The basis of cells whose world edge vectors are the columns of `cell`.
    #[must_use]
    pub fn from_cell_axes(cell: Mat3) -> Self {
        let inv = cell.inverse();
        let row = |i: usize| {
            let r = inv.row(i);
            [r.x, r.y, r.z, 0.0]
        };
        let col = |i: usize| {
            let c = cell.col(i);
            [c.x, c.y, c.z, c.length()]
        };
        Self { to_kernel: [row(0), row(1), row(2)], axes: [col(0), col(1), col(2)] }
    }

    /// World → kernel linear map.
    #[must_use]
    pub fn to_kernel_mat(&self) -> Mat3 {
        let r = |i: usize| Vec3::new(self.to_kernel[i][0], self.to_kernel[i][1], self.to_kernel[i][2]);
        Mat3::from_cols(r(0), r(1), r(2)).transpose()
    }

    /// A world gradient `g` as its change along each cell edge, `g·aᵢ`: per kernel unit, as
    /// [`Splat::slope`] holds it.
    #[must_use]
    pub fn along_edges(&self, g: Vec3) -> Vec3 {
        Vec3::from_array(self.axes.map(|a| g.dot(Vec3::new(a[0], a[1], a[2]))))
    }

    /// Shortest cell edge, world units.
    #[must_use]
    pub fn min_edge(&self) -> f32 {
        self.axes[0][3].min(self.axes[1][3]).min(self.axes[2][3])
    }

    /// Half-extent of the kernel's support (a cell on every side) along the view's right, up
    /// and forward axes: a box in camera space that holds the support.
    #[must_use]
    pub(crate) fn view_half_extent(&self, view: &View) -> Vec3 {
        let a = |i: usize| Vec3::new(self.axes[i][0], self.axes[i][1], self.axes[i][2]);
        let along = |u: Vec3| (0..3).map(|i| a(i).dot(u).abs()).sum::<f32>();
        Vec3::new(along(view.right), along(view.up), along(view.forward))
    }

    /// This basis set up for `view` ([`ViewBasis`]).
    #[must_use]
    pub fn in_view(&self, view: &View) -> ViewBasis {
        let to_kernel = self.to_kernel_mat();
        let (right, up) = (to_kernel * view.right, to_kernel * view.up);
        ViewBasis {
            to_kernel,
            right,
            up,
            forward: to_kernel * view.forward,
            right_up: right.cross(up),
            half: self.view_half_extent(view),
            min_edge: self.min_edge(),
        }
    }
}

/// A cell basis set up for one view: what [`PixelArea`], [`SplatRaster`] and the pixel bounds
/// of every splat of the basis share there (the camera's axes in kernel coordinates, the
/// support's camera-space half-extents), made once a frame rather than once a splat: a merged
/// grid's millions of splats share one basis.
#[derive(Clone, Copy, Debug)]
pub struct ViewBasis {
    /// World → kernel linear map.
    to_kernel: Mat3,
    /// The view's right, up and forward axes in kernel coordinates.
    right: Vec3,
    up: Vec3,
    forward: Vec3,
    /// `right × up`: a pixel-area Jacobian's determinant is its dot with the ray's direction.
    right_up: Vec3,
    /// [`CellBasis::view_half_extent`].
    half: Vec3,
    /// [`CellBasis::min_edge`].
    min_edge: f32,
}

impl ViewBasis {
    /// Sets up `splat` of this basis for `view` ([`SplatRaster`]).
    #[must_use]
    pub fn raster(&self, view: &View, splat: &Splat) -> SplatRaster {
        SplatRaster::in_view(view, self, splat)
    }

    /// The box filter of a splat of this basis at `centre` ([`PixelArea::new`]).
    #[must_use]
    pub fn pixel_area(&self, view: &View, centre: Vec3) -> Option<PixelArea> {
        PixelArea::in_view(view, self, centre, self.to_kernel * (centre - view.position))
    }

    /// [`splat_pixel_bounds`] of `splat`, of this basis.
    #[must_use]
    pub fn pixel_bounds(&self, view: &View, splat: &Splat) -> Option<[u32; 4]> {
        let centre = Vec3::from(splat.centre);
        match self.pixel_area(view, centre) {
            Some(area) => {
                let (lo, hi) = area.support();
                pixel_rect(view, lo, hi)
            }
            None => box_pixel_bounds(view, centre, self.half, self.min_edge),
        }
    }
}

/// Shaded splats in back-to-front order plus their bases.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SplatStream {
    /// Per-instance cell bases.
    pub bases: Vec<CellBasis>,
    /// Splats, farthest first.
    pub splats: Vec<Splat>,
}

/// What one splat contributes to the pixel whose centre is `pixel`: premultiplied colour and
/// alpha (`rgb`, `α`), before blending.
#[must_use]
pub fn splat_fragment(view: &View, basis: &CellBasis, splat: &Splat, pixel: Vec2) -> (Vec3, f32) {
    SplatRaster::new(view, basis, splat).fragment(pixel)
}

/// One splat set up for its pixels: [`splat_fragment`] with everything that does not depend on
/// the pixel computed once, so that a pixel costs a few multiply-adds and one line integral.
///
/// The pixel's ray in kernel coordinates is affine in the image-plane coordinates `(sx, sy)`
/// (and those in the pixel position, where the slope of a box-filtered splat is read): for a
/// perspective camera the origin
/// is fixed and the direction `f + sx·r + sy·u` varies, for an orthographic one the reverse.
/// The perspective direction is left unnormalised: the line integral along `D` is the one
/// along `D/|D|` divided by `|D|`, and `|D|² = 1 + sx² + sy²` (the camera's axes are
/// orthonormal), so one square root replaces a normalisation and a matrix product.
#[derive(Clone, Copy, Debug)]
pub struct SplatRaster {
    /// `sx = sx_px · x + sx_0` and `sy = sy_px · y + sy_0` for the pixel position `(x, y)`.
    sx: [f32; 2],
    sy: [f32; 2],
    /// Kernel-space origin at `(sx, sy) = 0` and its change per unit of `sx` and `sy`.
    origin: [Vec3; 3],
    /// Kernel-space direction at `(sx, sy) = 0` and its change per unit of `sx` and `sy`.
    dir: [Vec3; 3],
    perspective: bool,
    /// The box filter of a sub-pixel splat; `None` for one point-sampled at pixel centres.
    area: Option<PixelArea>,
    sigma: f32,
    colour: Vec3,
    slope: Vec3,
    /// A box-filtered splat's optical chord `F_e` ([`CORE_CHORD`] times its profile's peak,
    /// world length) and the change of `ln J` over half the peak chord along the ray through
    /// its centre ([`sloped_emission`]), the same in every pixel it reaches.
    area_chord: f32,
    area_half_change: f32,
}

impl SplatRaster {
    /// Sets up `splat` (of cell basis `basis`) for `view`.
    #[must_use]
    pub fn new(view: &View, basis: &CellBasis, splat: &Splat) -> Self {
        Self::in_view(view, &basis.in_view(view), splat)
    }

    /// [`SplatRaster::new`] with the basis set up for the view.
    fn in_view(view: &View, basis: &ViewBasis, splat: &Splat) -> Self {
        let centre = Vec3::from(splat.centre);
        // The eye in kernel coordinates about the centre.
        let o = basis.to_kernel * (view.position - centre);
        let area = PixelArea::in_view(view, basis, centre, -o);
        let (c, s) = area.map_or((Vec2::ZERO, Vec2::ONE), |a| (a.centre, a.slope_scale()));
        // `View::ray`: sx = (2x/w − 1)·hx and sy = (1 − 2y/h)·hy at the position c + (p − c)·s
        // (the pixel centre itself unless box-filtered).
        let hx = view.half_extent * view.aspect();
        let hy = view.half_extent;
        let (kx, ky) = (2.0 * hx / view.width as f32, -2.0 * hy / view.height as f32);
        let sx = [kx * s.x, kx * (1.0 - s.x) * c.x - hx];
        let sy = [ky * s.y, ky * (1.0 - s.y) * c.y + hy];
        let (r, u, f) = (basis.right, basis.up, basis.forward);
        let (origin, dir) = if view.orthographic {
            ([o, r, u], [f, Vec3::ZERO, Vec3::ZERO])
        } else {
            ([o, Vec3::ZERO, Vec3::ZERO], [f, r, u])
        };
        let slope = unpack_slope(splat.slope);
        let (area_chord, area_half_change) = match area {
            Some(a) => {
                // The profile's peak chord, world length; the ray through the centre per unit of
                // world length in kernel coordinates.
                let peak = a.mass * a.inv_half_width.x * a.inv_half_width.y;
                let along = if view.orthographic { f } else { -o / (centre - view.position).length() };
                (CORE_CHORD * peak, 0.5 * slope.dot(along) * peak)
            }
            None => (0.0, 0.0),
        };
        Self {
            sx,
            sy,
            origin,
            dir,
            perspective: !view.orthographic,
            area,
            sigma: splat.sigma,
            colour: Vec3::from(splat.colour),
            slope,
            area_chord,
            area_half_change,
        }
    }

    /// What the splat contributes to the pixel whose centre is `pixel`: premultiplied colour
    /// and alpha, before blending.
    #[inline]
    #[must_use]
    pub fn fragment(&self, pixel: Vec2) -> (Vec3, f32) {
        let sx = self.sx[0] * pixel.x + self.sx[1];
        let sy = self.sy[0] * pixel.y + self.sy[1];
        let o = self.origin[0] + sx * self.origin[1] + sy * self.origin[2];
        let d = self.dir[0] + sx * self.dir[1] + sy * self.dir[2];
        // `line`: the integral along `o + t·d` per unit of `t`; `F` is per unit of length.
        let (f, line) = match &self.area {
            Some(area) => (area.weight(pixel), 0.0),
            None => {
                let length = if self.perspective { (1.0 + sx * sx + sy * sy).sqrt() } else { 1.0 };
                let line = tent3_line_integral(o, d, 0.0);
                (line * length, line)
            }
        };
        if f <= 0.0 {
            // Outside the support (most of a small splat's bounding rectangle).
            return (Vec3::ZERO, 0.0);
        }
        if self.sigma > 0.0 {
            // A box-filtered splat covers the share `f/F_e` of the pixel at its own optical
            // depth `σ·F_e` (`coverage_opacity`); a point-sampled one all of it at `σ·F`.
            let (coverage, tau) = match self.area {
                Some(_) if f < self.area_chord => (f / self.area_chord, self.sigma * self.area_chord),
                _ => (1.0, self.sigma * f),
            };
            let a = coverage * (1.0 - (-tau).exp());
            if self.slope == Vec3::ZERO {
                return (a * self.colour, a);
            }
            // The ray's point nearest the centre (kernel units), from the eye on.
            let t = (-o.dot(d) / d.length_squared()).max(0.0);
            let half_change = if self.area.is_some() { self.area_half_change } else { 0.5 * self.slope.dot(d) * line };
            let weight = self.slope.dot(o + d * t).exp() * coverage * sloped_emission(tau, half_change);
            (weight * self.colour, a)
        } else {
            (f * self.colour, 0.0)
        }
    }
}

/// `F_e` over the peak of a box-filtered splat's profile ([`PixelArea`]: its mass `M` times two
/// unit-mass tents of half-widths `w_o`, `w_i`, peak `M/(w_o·w_i)`): `F_e = ∫∫F² / ∫∫F`, the
/// footprint-weighted mean chord, is `M·(∫tent_o²)(∫tent_i²) = (2/3)²·M/(w_o·w_i)`, as for the
/// kernel of a cell seen along an axis. A sub-pixel splat laid down as the mean depth over the
/// pixel would be opaquer than its pixel is (the mean of `exp(−τ)` over the pixel exceeds
/// `exp` of the mean `τ`); as the share `f/F_e` of the pixel at depth `σ·F_e` its opacity
/// matches the pixel's mean to second order in `σ` and keeps its mass to first order.
pub const CORE_CHORD: f32 = 4.0 / 9.0;

/// The premultiplied radiance, per unit of `J`, of a splat of optical depth `tau` along the
/// pixel's ray whose source changes by `exp(2c)` from the front of its chord to the back:
/// `∫₀¹ τ·e^{c(2x−1)}·e^{−τx} dx = e^{−c}·τ·(e^{2c−τ} − 1)/(2c − τ)`, `1 − e^{−τ}` for `c = 0`.
///
/// The chord is the splat's share of the ray's optical depth taken as a uniform segment (the
/// length `F` over which `σ·F` is laid down) with the source exponential along it, as the view
/// pass's slope says. That is exact in a homogeneous medium under a light along the ray, where
/// the splats along a ray composite like disjoint cells, and it keeps what a thick cell shows:
/// the front of its chord, brighter than the centre when lit from the eye's side, darker when
/// lit from behind.
#[inline]
#[must_use]
pub fn sloped_emission(tau: f32, c: f32) -> f32 {
    let x = 2.0 * c - tau;
    // (eˣ − 1)/x, by its series where the quotient loses digits.
    let ratio = if x.abs() < 0.01 { 1.0 + x * (0.5 + x * (1.0 / 6.0 + x / 24.0)) } else { ((x).exp() - 1.0) / x };
    (-c).exp() * tau * ratio
}

/// The box filter of a splat whose cell projects narrower than [`MIN_FOOTPRINT_PX`] (its
/// shortest edge, at the centre's depth) and whose support lies in front of the eye.
///
/// With `J` the kernel-space derivatives of the pixel's ray point along pixel x, pixel y and
/// the ray's length at the centre (for a perspective view, the ray through the centre: a
/// linearisation over a sub-pixel support), the kernel's `(x, y, t)` has covariance
/// `J⁻¹·J⁻ᵀ/6` (a tent's variance is 1/6 of its half-width squared) and its image-plane mass
/// is `M = ∫∫F dx dy = 1/|det J|`. The splat is modelled in the image plane as `M` times a
/// sheared product of unit-mass tents with that 2×2 covariance: along the axis of larger
/// variance ("outer", `a`) a tent of the marginal's variance, and along the other (`b`) a
/// tent of the conditional variance about `b = ρ·a` (`ρ` the regression of `b` on `a`). A
/// pixel's value is that profile's integral over the pixel's square: the outer tent's mass over
/// four equal parts of its overlap with the pixel's width, each times the inner tent's mass over
/// the pixel's height at the part's midpoint (the tents' distribution functions are quadratic
/// on each side). Cubes, whose projected covariance is isotropic, need no shear, and the
/// integral is then exact for the tents; the mass is exact whatever the shape.
///
/// A varying source ([`Splat::slope`]) is read at the kernel point of the pixel position
/// `c + (p − c)·w/(w + ½)` per axis ([`PixelArea::slope_scale`], `w` the marginal tents'
/// half-widths): the box-filtered reach, `w + ½` about the centre, mapped onto the kernel's, so
/// that a splat far smaller than the pixel reads its centre's source in every pixel it reaches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelArea {
    /// The projected centre, pixels.
    pub centre: Vec2,
    /// Reciprocal half-widths of the outer tent and of the inner (conditional) one, pixels⁻¹.
    pub inv_half_width: Vec2,
    /// `ρ`: the inner tent's centre moves by `ρ` pixels a pixel along the outer axis.
    pub shear: f32,
    /// True when the outer axis is pixel y.
    pub outer_y: bool,
    /// `∫∫F dx dy` over the image: pixels² × world length; 0 for a cell without volume.
    pub mass: f32,
}

impl PixelArea {
    /// The box filter of the splat at `centre` (of cell basis `basis`) for `view`; `None` when
    /// it is point-sampled: a cell at least [`MIN_FOOTPRINT_PX`] wide at its centre's depth, or
    /// a support that reaches the eye plane of a perspective view.
    #[must_use]
    pub fn new(view: &View, basis: &CellBasis, centre: Vec3) -> Option<Self> {
        basis.in_view(view).pixel_area(view, centre)
    }

    /// [`PixelArea::new`] with the basis set up for the view and `to_centre`, the vector from
    /// the eye to the centre in kernel coordinates.
    fn in_view(view: &View, basis: &ViewBasis, centre: Vec3, to_centre: Vec3) -> Option<Self> {
        let d = centre - view.position;
        let z = d.dot(view.forward);
        // The cheap test first: most splats are a pixel or wider (and every splat's bounds and
        // raster ask).
        if basis.min_edge >= MIN_FOOTPRINT_PX * view.pixel_world_size(z) || (!view.orthographic && z <= basis.half.z) {
            return None;
        }
        let (c, _) = view.project(centre)?;
        // Kernel-space derivatives of the ray's point along a pixel step in the image plane at
        // the centre's depth (pixel y runs down) and along the ray: the columns of J.
        let (depth, along) = if view.orthographic { (1.0, basis.forward) } else { (z, to_centre / d.length()) };
        let kx = 2.0 * view.half_extent * view.aspect() / view.width as f32 * depth;
        let ky = -2.0 * view.half_extent / view.height as f32 * depth;
        // det J = (kx·r)·((ky·u) × a) = kx·ky·a·(r × u); the rows of J⁻¹ for x and y are the
        // other two columns' cross products over it.
        let det = (kx * ky * along.dot(basis.right_up)).abs();
        if !(det.is_finite() && det > 0.0) {
            return Some(Self { centre: c, inv_half_width: Vec2::ONE, shear: 0.0, outer_y: false, mass: 0.0 });
        }
        let (bx, by) = (basis.up.cross(along) * (ky / det), along.cross(basis.right) * (kx / det));
        // Six times the covariance: squared tent half-widths.
        let (sxx, syy, sxy) = (bx.length_squared(), by.length_squared(), bx.dot(by));
        let outer_y = syy > sxx;
        let (so, si) = if outer_y { (syy, sxx) } else { (sxx, syy) };
        let conditional = (si - sxy * sxy / so).max(0.0);
        // Half-widths below 10⁻⁴ px change nothing a pixel sees, and keep 0 · ∞ out.
        let w = Vec2::new(so.sqrt(), conditional.sqrt()).max(Vec2::splat(1e-4));
        Some(Self { centre: c, inv_half_width: w.recip(), shear: sxy / so, outer_y, mass: det.recip() })
    }

    /// The marginal tents' half-widths along pixel x and y.
    #[must_use]
    pub fn half_width(&self) -> Vec2 {
        let [wo, wi] = self.inv_half_width.recip().to_array();
        let marginal = Vec2::new(wo, (wi * wi + self.shear * self.shear * wo * wo).sqrt());
        if self.outer_y { marginal.yx() } else { marginal }
    }

    /// The line integral `F` box-filtered over the pixel whose centre is `pixel`.
    #[inline]
    #[must_use]
    pub fn weight(&self, pixel: Vec2) -> f32 {
        let u = pixel - self.centre;
        let (a, b) = if self.outer_y { (u.y, u.x) } else { (u.x, u.y) };
        let [inv_o, inv_i] = self.inv_half_width.to_array();
        let wo = inv_o.recip();
        let (lo, hi) = ((a - 0.5).max(-wo), (a + 0.5).min(wo));
        if lo >= hi {
            return 0.0;
        }
        // The outer tent's mass over four parts of [lo, hi], the inner one's at their midpoints.
        let h = 0.25 * (hi - lo);
        let ends = Vec4::new(lo + h, lo + 2.0 * h, lo + 3.0 * h, hi);
        let outer = tent_cdf(ends, inv_o) - tent_cdf(ends - h, inv_o);
        let centres = b - self.shear * (ends - 0.5 * h);
        let inner = tent_cdf(centres + 0.5, inv_i) - tent_cdf(centres - 0.5, inv_i);
        self.mass * outer.dot(inner)
    }

    /// The scale `w/(w + ½)` about the centre that maps a pixel position of the box-filtered
    /// reach onto the kernel's, where the source's slope is read.
    #[must_use]
    pub fn slope_scale(&self) -> Vec2 {
        let w = self.half_width();
        w / (w + 0.5)
    }

    /// The pixel rectangle `[lo, hi]` outside which [`PixelArea::weight`] is zero: the outer
    /// tent's reach, and the inner one's moved by the shear over it, each half a pixel wider.
    #[must_use]
    pub fn support(&self) -> (Vec2, Vec2) {
        let [wo, wi] = self.inv_half_width.recip().to_array();
        let r = Vec2::new(wo, wi + self.shear.abs() * wo) + 0.5;
        let r = if self.outer_y { r.yx() } else { r };
        (self.centre - r, self.centre + r)
    }
}

/// The distribution function of the unit-mass tent of half-width `1/inv_w` about 0, at `u`, per
/// lane: `½ + a − ½·a·|a|` for `a = u/w` clamped to `[−1, 1]`.
#[inline]
fn tent_cdf(u: Vec4, inv_w: f32) -> Vec4 {
    let a = (u * inv_w).clamp(Vec4::NEG_ONE, Vec4::ONE);
    0.5 + a - 0.5 * a * a.abs()
}

/// Conservative pixel rectangle `[x0, x1) × [y0, y1)` a splat can touch (box-filtered or not),
/// clipped to the image; `None` when it is off screen or wholly behind a perspective camera.
#[must_use]
pub fn splat_pixel_bounds(view: &View, basis: &CellBasis, splat: &Splat) -> Option<[u32; 4]> {
    basis.in_view(view).pixel_bounds(view, splat)
}

/// The image-plane rectangle `(lo, hi)` (`View::project`'s coordinates before pixels) of the
/// part in front of the eye of the camera-space box of half-extents `half` about `c` (camera
/// coordinates: right, up, forward). Over it `x/z` and `y/z` are monotone in each coordinate,
/// so their extremes are at the corners: four divisions instead of eight projections. A box
/// straddling the eye plane is cut there: a side that does not hold the eye's axis keeps its
/// finite bound, over the far depth `z + half.z`, and one that does runs to infinity. `None`
/// when the box lies wholly behind a perspective eye.
#[must_use]
pub fn camera_box_bounds(view: &View, c: Vec3, half: Vec3) -> Option<(Vec2, Vec2)> {
    let (lo, hi) = (c.truncate() - half.truncate(), c.truncate() + half.truncate());
    if view.orthographic {
        return Some((lo, hi));
    }
    if c.z + half.z <= 0.0 {
        return None;
    }
    let far = 1.0 / (c.z + half.z);
    if c.z - half.z > 0.0 {
        let near = 1.0 / (c.z - half.z);
        return Some(((lo * near).min(lo * far), (hi * near).max(hi * far)));
    }
    let cut = |v: f32, inf: f32| if v * inf < 0.0 { v * far } else { inf };
    Some((
        Vec2::new(cut(lo.x, f32::NEG_INFINITY), cut(lo.y, f32::NEG_INFINITY)),
        Vec2::new(cut(hi.x, f32::INFINITY), cut(hi.y, f32::INFINITY)),
    ))
}

/// A conservative [`splat_pixel_bounds`] of a splat at `centre` whose support lies in the
/// camera-space box of half-extents `half` ([`CellBasis::view_half_extent`]) and whose cell's
/// shortest edge is `min_edge`: [`camera_box_bounds`] in pixels. Where the splat may be
/// box-filtered (`min_edge` under [`MIN_FOOTPRINT_PX`] at the centre's depth) the rectangle is
/// grown by √2 about the projected centre and to at least two pixels about it: the sheared
/// tents of [`PixelArea`] reach at most √2 times the marginal half-width, which the box's
/// projection bounds, plus the half pixel of the box filter. A near cell beside the eye
/// covers the part of the image on its side instead of all of it.
#[must_use]
pub(crate) fn box_pixel_bounds(view: &View, centre: Vec3, half: Vec3, min_edge: f32) -> Option<[u32; 4]> {
    let d = centre - view.position;
    let (x, y, z) = (d.dot(view.right), d.dot(view.up), d.dot(view.forward));
    let (w, h) = (view.width as f32, view.height as f32);
    let (lo, hi) = camera_box_bounds(view, Vec3::new(x, y, z), half)?;
    // Image-plane units → pixels (y down), as `View::project`.
    let sx = 0.5 * w / (view.half_extent * view.aspect());
    let sy = 0.5 * h / view.half_extent;
    let (mut px_lo, mut px_hi) =
        (Vec2::new(0.5 * w + lo.x * sx, 0.5 * h - hi.y * sy), Vec2::new(0.5 * w + hi.x * sx, 0.5 * h - lo.y * sy));
    if (view.orthographic || z > 0.0) && min_edge < MIN_FOOTPRINT_PX * view.pixel_world_size(z) {
        let c = if view.orthographic { Vec2::new(x, y) } else { Vec2::new(x, y) / z };
        let c = Vec2::new(0.5 * w + c.x * sx, 0.5 * h - c.y * sy);
        let r = Vec2::splat(2.0 * MIN_FOOTPRINT_PX);
        px_lo = px_lo.min(c - r).min(c + (px_lo - c) * std::f32::consts::SQRT_2 - 0.5);
        px_hi = px_hi.max(c + r).max(c + (px_hi - c) * std::f32::consts::SQRT_2 + 0.5);
    }
    pixel_rect(view, px_lo, px_hi)
}

/// The pixels `[x0, x1) × [y0, y1)` whose centres can lie in the pixel-space rectangle
/// `[lo, hi]`, clipped to the image.
fn pixel_rect(view: &View, lo: Vec2, hi: Vec2) -> Option<[u32; 4]> {
    // Pixel `x` is drawn when its centre `x + 0.5` lies in `[lo, hi]` grown by a 64th of a pixel
    // against rounding: from `ceil(lo − 0.5)` to `floor(hi − 0.5)`. A splat narrower than a pixel
    // then reaches the two pixels a side its box filter touches, not four. Truncation of clamped
    // values is the floor, and `n − floor(n − v)` the ceiling, without a libm call.
    const GROW: f32 = 1.0 / 64.0;
    let (w, h) = (view.width as f32, view.height as f32);
    let ceil = |v: f32, n: f32| n as u32 - (n - v).clamp(0.0, n) as u32;
    let (x0, y0) = (ceil(lo.x - 0.5 - GROW, w), ceil(lo.y - 0.5 - GROW, h));
    let (x1, y1) = ((hi.x + 0.5 + GROW).clamp(0.0, w) as u32, (hi.y + 0.5 + GROW).clamp(0.0, h) as u32);
    (x0 < x1 && y0 < y1).then_some([x0, y0, x1, y1])
}

/// How splats are blended into the image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Compositing {
    /// The physical model: premultiplied over `(ONE, ONE_MINUS_SRC_ALPHA)` in fp32, emissive
    /// splats as `α = 0` in the same stream.
    #[default]
    Physical,
    /// The paper's look on an 8-bit framebuffer: straight-alpha over (Eq. 11,
    /// `F = α·J + (1 − α)·Cd`) for absorbing splats, additive (Eq. 12, `F = F·ε + Cd`) for
    /// emissive ones, every channel clamped to `[0, 1]` after each blend. Outside the accuracy
    /// goals.
    Paper,
}

#[cfg(test)]
mod tests {
    use glam::{EulerRot, Quat};

    use super::*;
    use crate::scene::{Camera, Projection};

    /// A camera at `position` looking at the origin, y up.
    fn camera(position: Vec3, projection: Projection) -> Camera {
        Camera { position, target: Vec3::ZERO, up: Vec3::Y, projection }
    }

    /// Every pixel a splat contributes to lies in its bounds: rotated, sheared, stretched,
    /// sub-pixel (box-filtered) and eye-straddling cells, perspective and orthographic views. The
    /// CPU compositor draws only inside them and culling trusts them to be conservative.
    #[test]
    fn pixel_bounds_hold_every_pixel_the_splat_touches() {
        let (w, h) = (48, 36);
        let views =
            [Projection::Perspective { fov_y_deg: 50.0 }, Projection::Orthographic { height: 3.0 }].map(|projection| {
                Camera { position: Vec3::new(0.3, 0.2, 4.0), target: Vec3::ZERO, up: Vec3::Y, projection }.view(w, h)
            });
        let mut checked = 0;
        for view in &views {
            for (i, euler) in
                [(0.0, 0.0, 0.0), (0.7, 0.3, 1.1), (2.0, -0.9, 0.4), (-1.3, 1.4, 2.8)].into_iter().enumerate()
            {
                let rotation = Mat3::from_quat(Quat::from_euler(EulerRot::XYZ, euler.0, euler.1, euler.2));
                for (size, shear) in [(0.02, 0.0), (0.3, 0.0), (0.4, 0.5), (0.9, -0.3)] {
                    let cell = rotation
                        * Mat3::from_cols(
                            Vec3::new(size, 0.0, 0.0),
                            Vec3::new(shear * size, 0.7 * size, 0.0),
                            Vec3::new(0.0, 0.0, 1.3 * size),
                        );
                    let basis = CellBasis::from_cell_axes(cell);
                    // The last three straddle a perspective eye plane beside the eye.
                    let beside =
                        |r: f32, u: f32, f: f32| view.position + r * view.right + u * view.up + f * view.forward;
                    for centre in [
                        Vec3::ZERO,
                        Vec3::new(1.1, -0.6, 0.5),
                        Vec3::new(-0.2, 0.1, 3.7 - i as f32 * 0.1),
                        beside(0.5, 0.0, 0.05),
                        beside(0.0, -0.4, -0.1),
                        beside(0.3, 0.3, 0.0),
                    ] {
                        let splat =
                            Splat { centre: centre.to_array(), basis: 0, sigma: 1.0, colour: [1.0; 3], slope: 0 };
                        let bounds = splat_pixel_bounds(view, &basis, &splat);
                        for y in 0..h {
                            for x in 0..w {
                                let (_, a) =
                                    splat_fragment(view, &basis, &splat, Vec2::new(x as f32 + 0.5, y as f32 + 0.5));
                                if a > 0.0 {
                                    let [x0, y0, x1, y1] = bounds.expect("a splat that touches a pixel has bounds");
                                    assert!(
                                        (x0..x1).contains(&x) && (y0..y1).contains(&y),
                                        "pixel ({x}, {y}) outside {bounds:?}: centre {centre}, size {size}, shear {shear}, ortho {}",
                                        view.orthographic
                                    );
                                    checked += 1;
                                }
                            }
                        }
                    }
                }
            }
        }
        assert!(checked > 1000, "the cases must touch pixels: {checked}");
    }

    /// Slopes survive packing to within half a step, clamped to the range, signs and zero
    /// included; a sloped source is `J·exp(slope·k)` at the kernel point `k` nearest the centre
    /// on the pixel's ray, so a ray through the centre sees `J` itself.
    #[test]
    fn slopes_pack_and_scale_the_source_across_the_kernel() {
        let step = SLOPE_RANGE / 511.0;
        for g in [Vec3::ZERO, Vec3::new(0.3, -1.7, 3.99), Vec3::new(-4.0, 4.0, 0.004), Vec3::new(9.0, -9.0, -0.01)] {
            let back = unpack_slope(pack_slope(g));
            let want = g.clamp(Vec3::splat(-SLOPE_RANGE), Vec3::splat(SLOPE_RANGE));
            assert!((back - want).abs().max_element() <= 0.5 * step + 1e-6, "{g} -> {back}");
        }
        assert_eq!(pack_slope(Vec3::ZERO), 0);

        let view = camera(Vec3::new(0.0, 0.0, 4.0), Projection::Orthographic { height: 1.0 }).view(64, 64);
        let basis = CellBasis::from_cell_axes(Mat3::from_diagonal(Vec3::splat(0.25)));
        let flat = Splat { centre: [0.0; 3], basis: 0, sigma: 2.0, colour: [0.5; 3], slope: 0 };
        let sloped = Splat { slope: pack_slope(Vec3::new(1.0, 0.0, 0.0)), ..flat };
        let gx = unpack_slope(sloped.slope).x;
        // Rays at x = 0 and ±1/8 world (half a kernel unit) through the splat's middle row.
        for (px, k) in [(24.0, -0.5f32), (32.0, 0.0), (40.0, 0.5)] {
            let pixel = Vec2::new(px, 32.0);
            let (c0, a0) = splat_fragment(&view, &basis, &flat, pixel);
            let (c1, a1) = splat_fragment(&view, &basis, &sloped, pixel);
            assert_eq!(a0, a1, "the slope changes no opacity");
            // The slope lies across the ray, so only its nearest point's `k_x` counts.
            let want = c0.x * (gx * k).exp();
            assert!((c1.x - want).abs() <= 1e-4 * want, "k = {k}: {} vs {want}", c1.x);
        }
    }

    /// A column of cells along the view ray, a source falling exponentially away from the eye
    /// (a light travelling with the view through a homogeneous medium): composited back to
    /// front, the splats give the exact `∫ J(s)·σ·e^{−σs} ds`, where one `J` at each cell's
    /// centre times its opacity is several percent too dark.
    #[test]
    fn a_sloped_column_composites_the_exact_source_along_the_ray() {
        let view = camera(Vec3::new(0.0, 0.0, 4.0), Projection::Orthographic { height: 1.0 }).view(64, 64);
        let cell = 0.25;
        let basis = CellBasis::from_cell_axes(Mat3::from_diagonal(Vec3::splat(cell)));
        // Per cell: optical depth 1.5, `ln J` falling by about 0.75 (the slope per kernel unit
        // towards the eye, +z, as `pack_slope` holds it).
        let (tau, n) = (1.5f32, 12);
        let beta = unpack_slope(pack_slope(Vec3::new(0.0, 0.0, 0.75))).z;
        let pixel = Vec2::new(32.0, 32.0);
        let mut sloped = (Vec3::ZERO, 0.0f32);
        let mut flat = 0.0f32;
        for i in (0..n).rev() {
            let j = (-beta * (i as f32 + 0.5)).exp();
            let splat = Splat {
                centre: [0.0, 0.0, -cell * i as f32],
                basis: 0,
                sigma: tau / cell,
                colour: [j; 3],
                slope: pack_slope(Vec3::new(0.0, 0.0, 0.75)),
            };
            let (c, a) = splat_fragment(&view, &basis, &splat, pixel);
            sloped = (c + (1.0 - a) * sloped.0, a + (1.0 - a) * sloped.1);
            flat = j * a + (1.0 - a) * flat;
        }
        let exact = tau * (1.0 - (-(beta + tau) * n as f32).exp()) / (beta + tau);
        assert!((sloped.0.x / exact - 1.0).abs() < 1e-4, "{} vs {exact}", sloped.0.x);
        assert!((sloped.1 - (1.0 - (-tau * n as f32).exp())).abs() < 1e-5, "the slope changes no opacity");
        assert!(flat / exact < 0.95, "one J a cell: {flat} vs {exact}");
    }

    /// A cell straddling the eye plane beside the eye is bounded on the side away from it: it
    /// stays in the image's half on its side of the eye's axis instead of covering all of it.
    #[test]
    fn cells_beside_the_eye_are_bounded_on_its_far_side() {
        let (w, h) = (64, 48);
        let camera = camera(Vec3::new(0.0, 0.0, 4.0), Projection::Perspective { fov_y_deg: 50.0 });
        let view = camera.view(w, h);
        let basis = CellBasis::from_cell_axes(Mat3::from_diagonal(Vec3::splat(0.05)));
        let bounds = |right: f32, forward: f32| {
            let centre = view.position + right * view.right + forward * view.forward;
            splat_pixel_bounds(
                &view,
                &basis,
                &Splat { centre: centre.to_array(), basis: 0, sigma: 1.0, colour: [1.0; 3], slope: 0 },
            )
        };
        for (right, forward) in [(0.1, 0.04), (0.06, -0.005)] {
            let [x0, y0, x1, y1] = bounds(right, forward).expect("the cell reaches into the image");
            assert!(x0 > w / 2 && [y0, x1, y1] == [0, w, h], "{right}, {forward}: {:?}", [x0, y0, x1, y1]);
        }
        assert_eq!(bounds(0.0, -0.06), None, "wholly behind the eye: nothing");
        assert_eq!(bounds(0.0, 0.0), Some([0, 0, w, h]), "around the eye: the whole image");
    }

    /// A sub-pixel splat is the box filter of its exact kernel: each pixel's value is the mean of
    /// the undilated line integral over 48×48 points of its square, for cubes and boxes at
    /// several rotations, sizes (0.25–0.9 px) and sub-pixel offsets, perspective and
    /// orthographic; the mass is exact. What differs is the tents' shape from the projected
    /// kernel's: cubes within 2.3%, stretched boxes (sheared tents) within 1.2%, 1.6% pooled over
    /// all, against 23% for a dilation to one pixel (the kernel read at `c + (p − c)·s`, its
    /// amplitude times `s²`), which keeps the mass but not the pixel's filter.
    /// A splat narrower than a pixel is bounded by the pixels its box filter reaches: a cube of
    /// 0.4 px, wherever its centre falls within a pixel, reaches at most two pixel centres a side
    /// (its filter reaches its tent's 0.4 px plus half a pixel each way), where rounding
    /// outwards made that four and the compositor visited 16 pixels for at most 4.
    #[test]
    fn sub_pixel_splats_are_bounded_by_the_pixels_they_reach() {
        let view = camera(Vec3::new(0.2, 0.3, 6.0), Projection::Perspective { fov_y_deg: 30.0 }).view(64, 64);
        let px_world = view.pixel_world_size((Vec3::ZERO - view.position).dot(view.forward));
        let basis = CellBasis::from_cell_axes(Mat3::from_diagonal(Vec3::splat(0.4 * px_world)));
        let mut widest = [0, 0];
        for k in 0..64 {
            let f = Vec2::new((k % 8) as f32, (k / 8) as f32) / 8.0;
            let centre = (f.x * view.right + f.y * view.up) * px_world;
            let splat = Splat { centre: centre.into(), basis: 0, sigma: 1.0, colour: [1.0; 3], slope: 0 };
            let [x0, y0, x1, y1] = splat_pixel_bounds(&view, &basis, &splat).expect("on screen");
            widest = [widest[0].max(x1 - x0), widest[1].max(y1 - y0)];
        }
        assert!(widest[0] <= 2 && widest[1] <= 2, "{widest:?} pixels");
        assert!(widest[0] == 2 && widest[1] == 2, "a splat across a pixel edge reaches both: {widest:?}");
    }

    /// A thick cell under a pixel: the pixels' opacity is the mean of `1 − e^{−σF}` over their
    /// squares (a fine film averaged down), which the cell's coverage of the pixel at its own
    /// depth ([`CORE_CHORD`]) follows and the mean depth over the pixel overshoots.
    #[test]
    fn thick_sub_pixel_splats_cover_the_pixel_at_their_own_depth() {
        let (w, k) = (16u32, 32u32);
        let camera = camera(Vec3::new(0.0, 0.0, 5.0), Projection::Orthographic { height: 1.0 });
        let (coarse, fine) = (camera.view(w, w), camera.view(w * k, w * k));
        let px = 1.0 / w as f32;
        for (euler, size) in [((0.0, 0.0, 0.0), 0.6), ((0.7, 0.3, 1.1), 0.45)] {
            let rotation = Mat3::from_quat(Quat::from_euler(EulerRot::XYZ, euler.0, euler.1, euler.2));
            let basis = CellBasis::from_cell_axes(rotation * Mat3::from_diagonal(Vec3::splat(size * px)));
            let centre = Vec3::new(0.3, 0.2, 0.0) * px;
            // 3 optical depths through the centre.
            let sigma = 3.0 / (size * px);
            let splat = |sigma: f32| Splat { centre: centre.into(), basis: 0, sigma, colour: [1.0; 3], slope: 0 };
            let (mut exact, mut covered, mut mean_depth) = (0.0f64, 0.0f64, 0.0f64);
            for y in w / 2 - 2..w / 2 + 2 {
                for x in w / 2 - 2..w / 2 + 2 {
                    let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                    covered += f64::from(splat_fragment(&coarse, &basis, &splat(sigma), p).1);
                    // The mean depth: the pixel's mean line integral, from a vanishing σ.
                    let thin = splat_fragment(&coarse, &basis, &splat(1e-3), p).1 / 1e-3;
                    mean_depth += f64::from(1.0 - (-sigma * thin).exp());
                    for j in 0..k {
                        for i in 0..k {
                            let q = Vec2::new((x * k + i) as f32 + 0.5, (y * k + j) as f32 + 0.5);
                            exact += f64::from(splat_fragment(&fine, &basis, &splat(sigma), q).1) / f64::from(k * k);
                        }
                    }
                }
            }
            let (e_cov, e_mean) = (covered / exact - 1.0, mean_depth / exact - 1.0);
            println!("size {size}: coverage {:+.1}%, mean depth {:+.1}%", 100.0 * e_cov, 100.0 * e_mean);
            assert!(e_cov.abs() < 0.1, "coverage at the cell's depth: {:+.1}%", 100.0 * e_cov);
            assert!(e_mean > 2.0 * e_cov.abs(), "the mean depth overshoots: {:+.1}%", 100.0 * e_mean);
        }
    }

    #[test]
    fn sub_pixel_splats_are_the_box_filter_of_their_kernel() {
        let (w, h) = (24, 24);
        let views = [
            camera(Vec3::new(0.2, 0.3, 6.0), Projection::Perspective { fov_y_deg: 30.0 }),
            camera(Vec3::new(2.0, 1.0, 5.0), Projection::Orthographic { height: 3.0 }),
        ]
        .map(|c| c.view(w, h));
        let n = 48;
        let (mut worst_cube, mut worst_box, mut cases) = (0.0f64, 0.0f64, 0);
        // Pooled over every splat: squared errors of the box filter and of the dilation, norm.
        let mut pooled = [0.0f64; 3];
        for view in &views {
            let px_world = view.pixel_world_size((Vec3::ZERO - view.position).dot(view.forward));
            for (k, euler) in [(0.0, 0.0, 0.0), (0.7, 0.3, 1.1), (2.0, -0.9, 0.4)].into_iter().enumerate() {
                let rotation = Mat3::from_quat(Quat::from_euler(EulerRot::XYZ, euler.0, euler.1, euler.2));
                for (px, stretch) in [(0.25, 1.0), (0.6, 1.0), (0.9, 1.0), (0.4, 2.5)] {
                    let cell = rotation * Mat3::from_diagonal(Vec3::new(1.0, 1.0, stretch) * px * px_world);
                    let basis = CellBasis::from_cell_axes(cell);
                    let m = basis.to_kernel_mat();
                    let offset = (0.17 + 0.31 * k as f32) * (view.right + 0.6 * view.up) * px_world;
                    let splat = Splat { centre: offset.into(), basis: 0, sigma: 0.0, colour: [1.0; 3], slope: 0 };
                    let area = PixelArea::new(view, &basis, offset).expect("sub-pixel cells are box-filtered");
                    // The one-pixel dilation: the kernel read at c + (p − c)·s, times s².
                    let (c, depth) = view.project(offset).unwrap();
                    let s = basis.min_edge() / view.pixel_world_size(depth);
                    let dilated = |p: Vec2| {
                        let ray = view.ray(c + (p - c) * s);
                        s * s * tent3_line_integral(m * (ray.origin - offset), m * ray.dir, 0.0)
                    };
                    let (mut err, mut err_dilated, mut norm, mut mass) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
                    for y in 8..16 {
                        for x in 8..16 {
                            let mut exact = 0.0f64;
                            for j in 0..n {
                                for i in 0..n {
                                    let p = Vec2::new(
                                        x as f32 + (i as f32 + 0.5) / n as f32,
                                        y as f32 + (j as f32 + 0.5) / n as f32,
                                    );
                                    let ray = view.ray(p);
                                    exact +=
                                        f64::from(tent3_line_integral(m * (ray.origin - offset), m * ray.dir, 0.0));
                                }
                            }
                            exact /= (n * n) as f64;
                            let centre = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                            let f = f64::from(splat_fragment(view, &basis, &splat, centre).0.x);
                            err_dilated += (f64::from(dilated(centre)) - exact).powi(2);
                            (err, norm, mass) = (err + (f - exact).powi(2), norm + exact * exact, mass + f);
                        }
                    }
                    let rel = (err / norm).sqrt();
                    pooled = [pooled[0] + err, pooled[1] + err_dilated, pooled[2] + norm];
                    if stretch == 1.0 {
                        worst_cube = worst_cube.max(rel)
                    } else {
                        worst_box = worst_box.max(rel)
                    }
                    let mass_err = (mass / f64::from(area.mass) - 1.0).abs();
                    assert!(mass_err < 1e-4, "mass {mass} vs {}", area.mass);
                    cases += 1;
                }
            }
        }
        let [box_filter, dilation] = [pooled[0] / pooled[2], pooled[1] / pooled[2]].map(f64::sqrt);
        eprintln!(
            "{cases} splats: cubes within {worst_cube:.4}, boxes within {worst_box:.4}; pooled {box_filter:.4}, the dilation {dilation:.4}"
        );
        assert!(worst_cube < 0.03 && worst_box < 0.015, "cubes {worst_cube}, boxes {worst_box}");
        assert!(dilation > 5.0 * box_filter, "the dilation it replaces: {dilation} vs {box_filter}");
    }
}
