// kasumi's splat pipeline: one instanced convex polygon per voxel splat, back to front.
//
// A WGSL port of `kasumi_core::splat` so that the GPU and the CPU compositor agree pixel for
// pixel (docs/model.md §3.1–3.3):
// - the vertex stage emits the polygon of `kasumi_gpu::splat_polygon` as a 6-vertex strip: the
//   silhouette of the support of the tent³ kernel (the parallelepiped centre ± the three cell
//   axes; a hexagon or parallelogram); sub-pixel cells get the rectangle of their box filter
//   (`PixelArea::support`), supports straddling the eye plane or reaching far off the image the
//   rectangle of `box_rect`, and the rasteriser clips to the image. Outside it every fragment
//   is exactly zero, so it may be (and is) much tighter than the CPU's `splat_pixel_bounds` for
//   rotated cells;
// - the fragment stage evaluates `splat_fragment` at the pixel centre: the exact line integral
//   F of the tent³ kernel along the pixel's ray (`kernel::tent3_line_integral`), or for a
//   sub-pixel cell its integral over the pixel's square (`PixelArea::weight`), α = 1 − exp(−σF)
//   (for a sub-pixel cell its coverage F/F_e of the pixel at depth σF_e) and premultiplied
//   colour J·exp(g·k)·E, E the emission of the sloped source along the chord
//   (`sloped_emission`); emissive splats (σ = 0) give F·ε with α = 0.
// The blend state (premultiplied over by default) is chosen by the host. `fs_occluded` also
// reads an engine's depth buffer and ends each pixel's integral at the opaque surface there.
// The target may be one tile of the image (`view.tile`): every computation is in image pixels,
// only the clip position and the fragment position are moved by the tile's whole-pixel origin,
// so a tiled image equals the untiled one.

struct Splat {
    centre_x: f32,
    centre_y: f32,
    centre_z: f32,
    basis: u32,
    sigma: f32,
    colour_r: f32,
    colour_g: f32,
    colour_b: f32,
    // `ln J`'s change per kernel unit along each cell axis, 10-bit fixed point (`pack_slope`).
    slope: u32,
}

struct CellBasis {
    // Rows of the world → kernel-coordinate map.
    to_kernel: array<vec4<f32>, 3>,
    // World edge vectors of one cell; w = edge length.
    axes: array<vec4<f32>, 3>,
}

struct ViewUniform {
    position: vec3<f32>,
    half_extent: f32,
    forward: vec3<f32>,
    // 1 for orthographic.
    orthographic: u32,
    right: vec3<f32>,
    width: f32,
    up: vec3<f32>,
    height: f32,
    // The target's place in the image, in pixels: origin (xy) and the target's size (zw); the
    // whole image is (0, 0, width, height).
    tile: vec4<f32>,
    // Inverse of the engine's projection: its clip space (depth buffer) back to the world.
    world_from_clip: mat4x4<f32>,
}

@group(0) @binding(0) var<uniform> view: ViewUniform;
@group(0) @binding(1) var<storage, read> bases: array<CellBasis>;
@group(0) @binding(2) var<storage, read> splats: array<Splat>;
// Only `fs_occluded` uses it (and only its pipeline layout has group 1).
@group(1) @binding(0) var engine_depth: texture_depth_2d;

const MIN_FOOTPRINT_PX: f32 = 1.0;
// `kasumi_core::splat::SLOPE_RANGE`.
const SLOPE_RANGE: f32 = 4.0;
// `kasumi_core::splat::CORE_CHORD`.
const CORE_CHORD: f32 = 4.0 / 9.0;
// Stands in for +∞, which WGSL does not guarantee.
const BIG: f32 = 3.0e38;
const INV_SQRT_3: f32 = 0.57735026918962576;
// Relative growth of the silhouette about the projected centre, which covers the pixels that the
// rasteriser's sub-pixel snapping of the vertices (1/512 px at 8 bits) would otherwise drop.
const MARGIN: f32 = 1.0 / 128.0;
// Supports reaching farther than this many image half-sizes from the view axis draw the whole
// image: beyond, f32 clip coordinates lose sub-pixel precision.
const GUARD_IMAGES: f32 = 8.0;

struct Projected {
    pixel: vec2<f32>,
    z: f32,
    ok: bool,
}

// `View::project`.
fn project(x: vec3<f32>) -> Projected {
    let d = x - view.position;
    let z = dot(d, view.forward);
    var s = vec2<f32>(dot(d, view.right), dot(d, view.up));
    if view.orthographic == 0u {
        if z <= 0.0 {
            return Projected(vec2<f32>(0.0), z, false);
        }
        s = s / z;
    }
    let aspect = view.width / view.height;
    let nx = s.x / (view.half_extent * aspect);
    let ny = s.y / view.half_extent;
    return Projected(vec2<f32>((nx + 1.0) * 0.5 * view.width, (1.0 - ny) * 0.5 * view.height), z, true);
}

// `View::pixel_world_size`.
fn pixel_world_size(z: f32) -> f32 {
    let h = 2.0 * view.half_extent / view.height;
    if view.orthographic != 0u {
        return h;
    }
    return h * max(z, 0.0);
}

struct Ray {
    origin: vec3<f32>,
    dir: vec3<f32>,
}

// `View::ray`.
fn pixel_ray(p: vec2<f32>) -> Ray {
    let n = vec2<f32>(2.0 * p.x / view.width - 1.0, 1.0 - 2.0 * p.y / view.height);
    let sx = n.x * view.half_extent * (view.width / view.height);
    let sy = n.y * view.half_extent;
    if view.orthographic != 0u {
        return Ray(view.position + sx * view.right + sy * view.up, view.forward);
    }
    return Ray(view.position, normalize(view.forward + sx * view.right + sy * view.up));
}

// One factor of the tent³ kernel along the line, `1 − |p + q·t|`, at a `t` inside every slab
// (so it is not clamped at zero). A factor constant along the line has p = q = 0 here (its
// value is folded into the constant of the integral), so it is exactly 1 without a select.
fn tent(p: f32, q: f32, t: f32) -> f32 {
    return 1.0 - abs(p + q * t);
}

// The varying factors of the kernel along the line at `t`.
fn kernel_at(p: vec3<f32>, q: vec3<f32>, t: f32) -> f32 {
    return tent(p.x, q.x, t) * tent(p.y, q.y, t) * tent(p.z, q.z, t);
}

// Two-point Gauss–Legendre on [a, b], exact for the cubic piece, at two points inside it (where
// no factor is negative); an empty piece adds exactly zero.
fn piece(p: vec3<f32>, q: vec3<f32>, a: f32, b: f32) -> f32 {
    let h = 0.5 * (b - a);
    let m = a + h;
    let r = h * INV_SQRT_3;
    return h * (kernel_at(p, q, m - r) + kernel_at(p, q, m + r));
}

// `kernel::tent3_line_integral`, ended at `t_max`: ∫_{t_min}^{t_max} K(p + q·t) dt, exactly.
// Each factor is piecewise linear along the line with one kink, so the product is a cubic
// between the entry `lo`, the exit `hi` and up to three kinks: two-point Gauss–Legendre is exact
// on every piece, with eight kernel evaluations in all (Simpson's rule, as on the CPU, needs
// nine, and a clamp at the pieces' ends). Written without loops, dynamic indexing or branches
// after the early-out (llvmpipe runs fragments eight to a SIMD register and would spill indexed
// arrays): kinks outside (lo, hi) are set to `hi`, so their pieces are empty and add exactly
// zero, as the CPU's absent pieces.
fn tent3_line_integral(p_in: vec3<f32>, q_in: vec3<f32>, t_min: f32, t_max: f32) -> f32 {
    let v = abs(q_in) >= vec3<f32>(1e-12);
    // Factors constant along the line (the line is parallel to that slab).
    let fixed = select(max(vec3<f32>(1.0) - abs(p_in), vec3<f32>(0.0)), vec3<f32>(1.0), v);
    let c = fixed.x * fixed.y * fixed.z;
    let p = select(vec3<f32>(0.0), p_in, v);
    let q = select(vec3<f32>(0.0), q_in, v);
    let inv = 1.0 / select(vec3<f32>(1.0), q, v);
    let a = (vec3<f32>(-1.0) - p) * inv;
    let b = (vec3<f32>(1.0) - p) * inv;
    let enter = select(vec3<f32>(-BIG), min(a, b), v);
    let exit = select(vec3<f32>(BIG), max(a, b), v);
    let lo = max(t_min, max(enter.x, max(enter.y, enter.z)));
    let unbounded = min(exit.x, min(exit.y, exit.z));
    let hi = min(unbounded, t_max);
    if c <= 0.0 || unbounded >= BIG || lo >= hi {
        return 0.0;
    }
    let kink = -p * inv;
    let inside = v & (kink > vec3<f32>(lo)) & (kink < vec3<f32>(hi));
    let k = select(vec3<f32>(hi), kink, inside);
    // Sort the three kinks (lo and hi already bound them).
    let k0 = min(k.x, min(k.y, k.z));
    let k2 = max(k.x, max(k.y, k.z));
    let k1 = max(min(k.x, k.y), min(max(k.x, k.y), k.z));
    return c * (piece(p, q, lo, k0) + piece(p, q, k0, k1) + piece(p, q, k1, k2) + piece(p, q, k2, hi));
}

// Per-splat constants for the fragment stage, in the splat's kernel coordinates (M the
// world → kernel map): the ray through image-plane offset (sx, sy) is `M·(o − centre) + t·M·d`
// with `o` the eye (perspective) or `position + sx·right + sy·up` (orthographic) and `d` the
// unit `forward + sx·right + sy·up` (perspective) or `forward`. The fragment then needs no
// storage reads and no matrix product.
struct VertexOut {
    @builtin(position) position: vec4<f32>,
    // M·(view.position − centre).
    @location(0) @interpolate(flat) p0: vec3<f32>,
    @location(1) @interpolate(flat) m_forward: vec3<f32>,
    @location(2) @interpolate(flat) m_right: vec3<f32>,
    @location(3) @interpolate(flat) m_up: vec3<f32>,
    // Colour (rgb) and σ (a).
    @location(4) @interpolate(flat) colour_sigma: vec4<f32>,
    // The box filter of a sub-pixel cell (`PixelArea`): projected centre (xy) and reciprocal
    // half-widths of the outer and the inner tent (zw), pixels.
    @location(5) @interpolate(flat) pixel_area: vec4<f32>,
    // The image-plane offset (sx, sy) of `View::ray` at the pixel position where the kernel (or
    // a box-filtered splat's slope) is read is affine in the fragment position:
    // sx = x·a + b, sy = y·c + d for (a, b, c, d).
    @location(6) @interpolate(flat) image_plane: vec4<f32>,
    // `ln J`'s slope per kernel unit (`unpack_slope`, xyz) and the box filter's mass (w; 0 for a
    // point-sampled splat).
    @location(7) @interpolate(flat) slope_mass: vec4<f32>,
    // The box filter's shear ρ (x) and 1 where its outer axis is pixel y (y).
    @location(8) @interpolate(flat) shear: vec2<f32>,
    // A box-filtered splat's optical chord F_e (`CORE_CHORD` times its profile's peak, x) and
    // the change of `ln J` over half the peak chord along the central ray (y), in every pixel.
    @location(9) @interpolate(flat) area_chord: vec2<f32>,
}

// `kasumi_core::splat::unpack_slope`: three 10-bit signed fields, x lowest.
fn unpack_slope(bits: u32) -> vec3<f32> {
    let shifted = vec3<u32>(bits << 22u, bits << 12u, bits << 2u);
    return vec3<f32>(bitcast<vec3<i32>>(shifted) >> vec3<u32>(22u)) * (SLOPE_RANGE / 511.0);
}

// M·v for the basis's world → kernel rows.
fn to_kernel(basis: CellBasis, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(basis.to_kernel[0].xyz, v), dot(basis.to_kernel[1].xyz, v), dot(basis.to_kernel[2].xyz, v));
}

fn splat_centre(s: Splat) -> vec3<f32> {
    return vec3<f32>(s.centre_x, s.centre_y, s.centre_z);
}

// The silhouette of the support as a 6-vertex triangle strip; see `kasumi_gpu::splat_polygon`,
// its CPU mirror, for the geometry. In kernel coordinates the support is the cube [−1, 1]³ and
// the eye is `e = M·(eye − centre)` (perspective) or at infinity against `d = M·forward`
// (orthographic). Along axis i the eye sees the face of sign `near_i` (`e_i` beyond ±1, or
// `d_i ≠ 0`) or neither face (`edge_on_i`). With three faces seen, the silhouette is the loop of
// the six corners other than the nearest `near` and the farthest `−near`, each differing from
// the next in one coordinate: flips {0}, {0,1}, {1}, {1,2}, {2}, {2,0} of `near`. A corner whose
// unflipped axes are all edge-on becomes `near` itself, which gives the six-corner silhouette
// of two seen faces and the four corners of one seen face (with repeated corners, whose
// triangles are empty). Each invocation projects only its own corner.
@vertex
fn vs_main(@builtin(vertex_index) vid: u32, @builtin(instance_index) iid: u32) -> VertexOut {
    let s = splats[iid];
    let basis = bases[s.basis];
    let centre = splat_centre(s);
    let a0 = basis.axes[0].xyz;
    let a1 = basis.axes[1].xyz;
    let a2 = basis.axes[2].xyz;

    var out: VertexOut;
    out.p0 = to_kernel(basis, view.position - centre);
    out.m_forward = to_kernel(basis, view.forward);
    out.m_right = to_kernel(basis, view.right);
    out.m_up = to_kernel(basis, view.up);
    out.colour_sigma = vec4<f32>(s.colour_r, s.colour_g, s.colour_b, s.sigma);
    var slope_mass = vec4<f32>(unpack_slope(s.slope), 0.0);

    let ortho = view.orthographic != 0u;
    let pc = project(centre);
    // The support's nearest view depth, and a bound on its lateral reach in the image plane.
    let depth_reach = abs(dot(a0, view.forward)) + abs(dot(a1, view.forward)) + abs(dot(a2, view.forward));
    let z_min = pc.z - depth_reach;
    let d = centre - view.position;
    let radius = basis.axes[0].w + basis.axes[1].w + basis.axes[2].w;
    let reach = (vec2<f32>(abs(dot(d, view.right)), abs(dot(d, view.up))) + radius) / select(z_min, 1.0, ortho);
    let half_image = vec2<f32>(view.half_extent * view.width / view.height, view.half_extent);
    // Straddling the eye plane, or reaching so far out that f32 clip coordinates would lose
    // sub-pixel precision: a rectangle (every fragment off the support is exactly zero).
    let whole = (!ortho && z_min <= 0.0) || any(reach > GUARD_IMAGES * half_image);

    let aspect_extent = view.half_extent * view.width / view.height;
    // Image-plane units per pixel along x and y.
    let k = 2.0 * vec2<f32>(aspect_extent / view.width, view.half_extent / view.height);
    // `PixelArea::new`: the box filter of a cell narrower than a pixel whose support lies in
    // front of the eye.
    var area = vec4<f32>(0.0, 0.0, 1.0, 1.0);
    var shear = vec2<f32>(0.0);
    var scale = vec2<f32>(1.0);
    let min_edge = min(basis.axes[0].w, min(basis.axes[1].w, basis.axes[2].w));
    let boxed = pc.ok && (ortho || z_min > 0.0)
        && min_edge < MIN_FOOTPRINT_PX * pixel_world_size(pc.z);
    if boxed {
        let depth = select(pc.z, 1.0, ortho);
        // Pixel y runs down.
        let c0 = out.m_right * (k.x * depth);
        let c1 = out.m_up * (-k.y * depth);
        let c2 = to_kernel(basis, select(normalize(d), view.forward, ortho));
        let det = abs(dot(c0, cross(c1, c2)));
        if !(det > 0.0 && det < BIG) {
            // A degenerate cell (no volume): a degenerate strip, which rasterises nothing.
            out.position = vec4<f32>(2.0, 2.0, 0.5, 1.0);
            return out;
        }
        let bx = cross(c1, c2) / det;
        let by = cross(c2, c0) / det;
        let sxx = dot(bx, bx);
        let syy = dot(by, by);
        let sxy = dot(bx, by);
        let outer_y = syy > sxx;
        let so = select(sxx, syy, outer_y);
        let si = select(syy, sxx, outer_y);
        let w = max(vec2<f32>(sqrt(so), sqrt(max(si - sxy * sxy / so, 0.0))), vec2<f32>(1e-4));
        area = vec4<f32>(pc.pixel, 1.0 / w);
        shear = vec2<f32>(sxy / so, select(0.0, 1.0, outer_y));
        scale = slope_scale(area, shear);
        slope_mass.w = 1.0 / det;
        // The profile's peak chord M/(w_o·w_i); c2 is the central ray per unit of world length.
        let peak = slope_mass.w * area.z * area.w;
        out.area_chord = vec2<f32>(CORE_CHORD * peak, 0.5 * dot(slope_mass.xyz, c2) * peak);
    }
    out.pixel_area = area;
    out.shear = shear;
    out.slope_mass = slope_mass;
    // `View::ray`'s sx = (2·x'/width − 1)·half_extent·aspect and sy = (1 − 2·y'/height)·half_extent
    // at x' = c + (x − c)·scale (the pixel itself unless box-filtered), one multiply-add each.
    let moved = area.xy * (1.0 - scale) * k;
    out.image_plane = vec4<f32>(scale.x * k.x, moved.x - aspect_extent, -scale.y * k.y, view.half_extent - moved.y);

    // The strip 0, 1, 5, 2, 4, 3 of the loop triangulates it as a zig-zag.
    let l = select((6u - vid / 2u) % 6u, (vid + 1u) / 2u, (vid & 1u) != 0u);
    var pixel: vec2<f32>;
    if boxed || whole {
        var rect: vec4<f32>;
        if boxed {
            // `PixelArea::support`, grown by MARGIN and clamped to the image.
            let w = 1.0 / area.zw;
            let reach = vec2<f32>(w.x, w.y + abs(shear.x) * w.x) + 0.5;
            let r = select(reach, reach.yx, shear.y > 0.5) * (1.0 + MARGIN);
            let size = vec2<f32>(view.width, view.height);
            rect = vec4<f32>(clamp(pc.pixel - r, vec2<f32>(0.0), size), clamp(pc.pixel + r, vec2<f32>(0.0), size));
        } else {
            let half = vec3<f32>(
                abs(dot(a0, view.right)) + abs(dot(a1, view.right)) + abs(dot(a2, view.right)),
                abs(dot(a0, view.up)) + abs(dot(a1, view.up)) + abs(dot(a2, view.up)),
                depth_reach,
            );
            rect = box_rect(d, half);
        }
        pixel = select(rect.xy, rect.zw, vec2<bool>(l >= 1u && l <= 3u, l >= 2u));
    } else {
        let e = select(out.p0, -out.m_forward, ortho);
        let edge_on = select(abs(e) <= vec3<f32>(1.0), e == vec3<f32>(0.0), ortho);
        let near = select(vec3<f32>(-1.0), vec3<f32>(1.0), e >= vec3<f32>(0.0));
        let flip = vec3<bool>(l <= 1u || l == 5u, l >= 1u && l <= 3u, l >= 3u);
        let k = select(near, -near, flip & vec3<bool>(!all(flip | edge_on)));
        let corner = centre + k.x * a0 + k.y * a1 + k.z * a2;
        // Grown by MARGIN about c against rasteriser snapping (it stays convex).
        pixel = pc.pixel + (project(corner).pixel - pc.pixel) * (1.0 + MARGIN);
    }
    let local = pixel - view.tile.xy;
    out.position = vec4<f32>(2.0 * local.x / view.tile.z - 1.0, 1.0 - 2.0 * local.y / view.tile.w, 0.5, 1.0);
    return out;
}

// `kasumi_gpu::box_rect`: the image-pixel rectangle (x0, y0, x1, y1), clamped to the image, of
// the camera-space box of half-extents `half` about the centre at `d` from the eye, for the
// supports the polygon does not draw. A box straddling the eye plane is cut there: a side
// holding the eye's axis runs to the image's edge, the other is bounded over the far depth.
// Empty when the box lies wholly behind the eye.
fn box_rect(d: vec3<f32>, half: vec3<f32>) -> vec4<f32> {
    let c = vec3<f32>(dot(d, view.right), dot(d, view.up), dot(d, view.forward));
    let half_image = vec2<f32>(view.half_extent * view.width / view.height, view.half_extent);
    let lo = c.xy - half.xy;
    let hi = c.xy + half.xy;
    var s_lo = lo;
    var s_hi = hi;
    if view.orthographic == 0u {
        if c.z + half.z <= 0.0 {
            return vec4<f32>(0.0);
        }
        let far = 1.0 / (c.z + half.z);
        if c.z - half.z > 0.0 {
            let near = 1.0 / (c.z - half.z);
            s_lo = min(lo * near, lo * far);
            s_hi = max(hi * near, hi * far);
        } else {
            s_lo = select(-half_image, lo * far, lo > vec2<f32>(0.0));
            s_hi = select(half_image, hi * far, hi < vec2<f32>(0.0));
        }
    }
    s_lo = clamp(s_lo, -half_image, half_image);
    s_hi = clamp(s_hi, -half_image, half_image);
    let size = vec2<f32>(view.width, view.height);
    let p_lo = (vec2<f32>(s_lo.x, -s_hi.y) / half_image + 1.0) * 0.5 * size;
    let p_hi = (vec2<f32>(s_hi.x, -s_lo.y) / half_image + 1.0) * 0.5 * size;
    return vec4<f32>(max(p_lo - 0.5, vec2<f32>(0.0)), min(p_hi + 0.5, size));
}

// The fragment's pixel centre in image pixels (the tile's origin is whole pixels, so this is
// exact).
fn image_pixel(in: VertexOut) -> vec2<f32> {
    return in.position.xy + view.tile.xy;
}

// `PixelArea`'s tent distribution function per lane, `inv_w` the reciprocal half-width.
fn tent_cdf(u: vec4<f32>, inv_w: f32) -> vec4<f32> {
    let a = clamp(u * inv_w, vec4<f32>(-1.0), vec4<f32>(1.0));
    return 0.5 + a - 0.5 * a * abs(a);
}

// `PixelArea::weight` at image pixel `pixel`: the outer tent's mass over four parts of its
// overlap with the pixel, each times the inner tent's over the pixel at the part's midpoint.
fn box_weight(in: VertexOut, pixel: vec2<f32>) -> f32 {
    let u = pixel - in.pixel_area.xy;
    let outer_y = in.shear.y > 0.5;
    let a = select(u.x, u.y, outer_y);
    let b = select(u.y, u.x, outer_y);
    let inv_o = in.pixel_area.z;
    let inv_i = in.pixel_area.w;
    let wo = 1.0 / inv_o;
    let lo = max(a - 0.5, -wo);
    let hi = min(a + 0.5, wo);
    if lo >= hi {
        return 0.0;
    }
    let h = 0.25 * (hi - lo);
    let ends = vec4<f32>(lo + h, lo + 2.0 * h, lo + 3.0 * h, hi);
    let outer = tent_cdf(ends, inv_o) - tent_cdf(ends - h, inv_o);
    let centres = b - in.shear.x * (ends - 0.5 * h);
    let inner = tent_cdf(centres + 0.5, inv_i) - tent_cdf(centres - 0.5, inv_i);
    return in.slope_mass.w * dot(outer, inner);
}

// `PixelArea::slope_scale`: w/(w + ½) for the marginal half-widths w along x and y.
fn slope_scale(area: vec4<f32>, shear: vec2<f32>) -> vec2<f32> {
    let w = 1.0 / area.zw;
    let m = vec2<f32>(w.x, sqrt(w.y * w.y + shear.x * shear.x * w.x * w.x));
    let marginal = select(m, m.yx, shear.y > 0.5);
    return marginal / (marginal + 0.5);
}

// `splat_fragment` for the pixel at `position`, its kernel integral ended at `t_max` along the
// pixel's ray (a box-filtered splat is kept whole when its centre's point on the ray of
// `splat_pixel` lies before `t_max`, else dropped).
fn shade(in: VertexOut, t_max: f32) -> vec4<f32> {
    // `View::ray` at `splat_pixel`, in kernel coordinates.
    let pixel = image_pixel(in);
    let sx = pixel.x * in.image_plane.x + in.image_plane.y;
    let sy = pixel.y * in.image_plane.z + in.image_plane.w;
    let side = sx * in.m_right + sy * in.m_up;
    var p = in.p0;
    var q = in.m_forward;
    if view.orthographic != 0u {
        p += side;
    } else {
        // |forward + sx·right + sy·up|² = 1 + sx² + sy² for the orthonormal view frame.
        q = (q + side) * inverseSqrt(1.0 + sx * sx + sy * sy);
    }
    // The ray's point nearest the centre (kernel units), from the eye on.
    let t = max(-dot(p, q) / dot(q, q), 0.0);
    var f: f32;
    if in.slope_mass.w > 0.0 {
        f = select(0.0, box_weight(in, pixel), t < t_max);
    } else {
        f = tent3_line_integral(p, q, 0.0, t_max);
    }
    let colour = in.colour_sigma.xyz;
    let sigma = in.colour_sigma.w;
    if sigma > 0.0 {
        // A box-filtered splat covers the share f/F_e of the pixel at depth σ·F_e.
        let boxed = in.slope_mass.w > 0.0 && f < in.area_chord.x;
        let coverage = select(1.0, f / in.area_chord.x, boxed);
        let tau = sigma * select(f, in.area_chord.x, boxed);
        let a = coverage * (1.0 - exp(-tau));
        if all(in.slope_mass.xyz == vec3<f32>(0.0)) {
            return vec4<f32>(a * colour, a);
        }
        // `J` at that point, and the source's change along the chord (`sloped_emission`).
        let half_change = select(0.5 * dot(in.slope_mass.xyz, q) * f, in.area_chord.y, in.slope_mass.w > 0.0);
        let weight = exp(dot(in.slope_mass.xyz, p + q * t)) * coverage * sloped_emission(tau, half_change);
        return vec4<f32>(weight * colour, a);
    }
    return vec4<f32>(f * colour, 0.0);
}

// `kasumi_core::splat::sloped_emission`: premultiplied radiance per unit of `J` of optical
// depth `tau` whose source changes by exp(2c) from the chord's front to its back.
fn sloped_emission(tau: f32, c: f32) -> f32 {
    let x = 2.0 * c - tau;
    var ratio: f32;
    if abs(x) < 0.01 {
        ratio = 1.0 + x * (0.5 + x * (1.0 / 6.0 + x / 24.0));
    } else {
        ratio = (exp(x) - 1.0) / x;
    }
    return exp(-c) * tau * ratio;
}

// The pixel position at which the kernel is read: the pixel centre, moved towards the projected
// centre by `PixelArea::slope_scale` for box-filtered splats.
fn splat_pixel(in: VertexOut) -> vec2<f32> {
    let pixel = image_pixel(in);
    if in.slope_mass.w > 0.0 {
        return in.pixel_area.xy + (pixel - in.pixel_area.xy) * slope_scale(in.pixel_area, in.shear);
    }
    return pixel;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    return shade(in, BIG);
}

// With an engine's depth buffer: the surface point stored at this pixel, unprojected, gives the
// ray parameter where the opaque geometry starts; the volume behind it contributes nothing. The
// depth texture is the target's size, so it is read at the target's pixel.
@fragment
fn fs_occluded(in: VertexOut) -> @location(0) vec4<f32> {
    let d = textureLoad(engine_depth, vec2<u32>(in.position.xy), 0);
    let pixel = image_pixel(in);
    let ndc = vec2<f32>(2.0 * pixel.x / view.width - 1.0, 1.0 - 2.0 * pixel.y / view.height);
    let h = view.world_from_clip * vec4<f32>(ndc, d, 1.0);
    var t_max = BIG;
    // w → 0: a depth at infinity (reversed infinite projections), nothing is hidden.
    if abs(h.w) > 1e-30 {
        let ray = pixel_ray(splat_pixel(in));
        t_max = dot(h.xyz / h.w - ray.origin, ray.dir);
    }
    return shade(in, t_max);
}
