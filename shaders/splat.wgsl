// kasumi's splat pipeline: one instanced quad per voxel splat, back to front.
//
// A WGSL port of `kasumi_core::splat` so that the GPU and the CPU compositor agree pixel for
// pixel (DESIGN.md §3):
// - the vertex stage emits the quad of `kasumi_gpu::splat_quad_bounds`: the bounding rectangle
//   of the projected support of the tent³ kernel (the parallelepiped centre ± the three cell
//   axes), scaled about the centre for sub-pixel dilation (`dilate`), clipped to the image.
//   Outside it every fragment is exactly zero, so it may be (and is) tighter than the CPU's
//   `splat_pixel_bounds`;
// - the fragment stage evaluates `splat_fragment` at the pixel centre: the exact line integral
//   F of the tent³ kernel along the pixel's ray (`kernel::tent3_line_integral`), α = 1 − exp(−σF)
//   and premultiplied colour α·J; emissive splats (σ = 0) give F·ε with α = 0.
// The blend state (premultiplied over by default) is chosen by the host. `fs_occluded` also
// reads an engine's depth buffer and ends each pixel's integral at the opaque surface there.

struct Splat {
    centre_x: f32,
    centre_y: f32,
    centre_z: f32,
    frame: u32,
    sigma: f32,
    colour_r: f32,
    colour_g: f32,
    colour_b: f32,
}

struct Frame {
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
    // Inverse of the engine's projection: its clip space (depth buffer) back to the world.
    world_from_clip: mat4x4<f32>,
}

@group(0) @binding(0) var<uniform> view: ViewUniform;
@group(0) @binding(1) var<storage, read> frames: array<Frame>;
@group(0) @binding(2) var<storage, read> splats: array<Splat>;
// Only `fs_occluded` uses it (and only its pipeline layout has group 1).
@group(1) @binding(0) var engine_depth: texture_depth_2d;

const MIN_FOOTPRINT_PX: f32 = 1.0;
// Stands in for +∞, which WGSL does not guarantee.
const BIG: f32 = 3.0e38;
const F32_MIN_POSITIVE: f32 = 1.17549435e-38;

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

// One factor of the tent³ kernel along the line, `max(0, 1 − |p + q·t|)`.
fn tent(p: f32, q: f32, t: f32) -> f32 {
    return max(1.0 - abs(p + q * t), 0.0);
}

// The kernel along the line at `t`; constant factors (q ≈ 0) are folded into `c`.
fn kernel_at(p: vec3<f32>, q: vec3<f32>, c: f32, t: f32) -> f32 {
    var v = c;
    for (var i = 0u; i < 3u; i++) {
        if abs(q[i]) >= 1e-12 {
            v *= tent(p[i], q[i], t);
        }
    }
    return v;
}

// `kernel::tent3_line_integral`, ended at `t_max`: ∫_{t_min}^{t_max} K(p + q·t) dt, exactly.
// The product of three piecewise-linear factors is a cubic between at most five breakpoints,
// so Simpson's rule is exact on every piece. Unused breakpoints are set to `hi` and all five are sorted with a
// sorting network: empty pieces then add exactly zero, which keeps the sum equal to the CPU's.
fn tent3_line_integral(p: vec3<f32>, q: vec3<f32>, t_min: f32, t_max: f32) -> f32 {
    var lo = t_min;
    var hi = BIG;
    var c = 1.0;
    var kink = vec3<f32>(BIG);
    for (var i = 0u; i < 3u; i++) {
        let pi = p[i];
        let qi = q[i];
        if abs(qi) < 1e-12 {
            let w = 1.0 - abs(pi);
            if w <= 0.0 {
                return 0.0;
            }
            c *= w;
            continue;
        }
        let inv = 1.0 / qi;
        let a = (-1.0 - pi) * inv;
        let b = (1.0 - pi) * inv;
        lo = max(lo, min(a, b));
        hi = min(hi, max(a, b));
        kink[i] = -pi * inv;
    }
    if hi >= BIG {
        return 0.0;
    }
    hi = min(hi, t_max);
    if lo >= hi {
        return 0.0;
    }
    var t = array<f32, 5>(lo, hi, hi, hi, hi);
    for (var i = 0u; i < 3u; i++) {
        if kink[i] > lo && kink[i] < hi {
            t[i + 2u] = kink[i];
        }
    }
    // Optimal 9-comparator sorting network for five elements.
    var s0 = t[0];
    var s1 = t[1];
    var s2 = t[2];
    var s3 = t[3];
    var s4 = t[4];
    var x = 0.0;
    x = min(s0, s1); s1 = max(s0, s1); s0 = x;
    x = min(s3, s4); s4 = max(s3, s4); s3 = x;
    x = min(s2, s4); s4 = max(s2, s4); s2 = x;
    x = min(s2, s3); s3 = max(s2, s3); s2 = x;
    x = min(s0, s3); s3 = max(s0, s3); s0 = x;
    x = min(s0, s2); s2 = max(s0, s2); s0 = x;
    x = min(s1, s4); s4 = max(s1, s4); s1 = x;
    x = min(s1, s3); s3 = max(s1, s3); s1 = x;
    x = min(s1, s2); s2 = max(s1, s2); s1 = x;
    let b = array<f32, 5>(s0, s1, s2, s3, s4);
    var sum = 0.0;
    var fa = kernel_at(p, q, c, b[0]);
    for (var k = 0u; k < 4u; k++) {
        let t0 = b[k];
        let t1 = b[k + 1u];
        let fb = kernel_at(p, q, c, t1);
        if t1 > t0 {
            sum += (t1 - t0) / 6.0 * (fa + 4.0 * kernel_at(p, q, c, 0.5 * (t0 + t1)) + fb);
        }
        fa = fb;
    }
    return sum;
}

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) @interpolate(flat) centre: vec3<f32>,
    @location(1) @interpolate(flat) splat: u32,
    // Dilation: projected centre (xy) and image-plane scale s (z); s = 1 means none.
    @location(2) @interpolate(flat) dilation: vec3<f32>,
}

fn splat_centre(s: Splat) -> vec3<f32> {
    return vec3<f32>(s.centre_x, s.centre_y, s.centre_z);
}

@vertex
fn vs_main(@builtin(vertex_index) vid: u32, @builtin(instance_index) iid: u32) -> VertexOut {
    let s = splats[iid];
    let frame = frames[s.frame];
    let centre = splat_centre(s);
    let a0 = frame.axes[0].xyz;
    let a1 = frame.axes[1].xyz;
    let a2 = frame.axes[2].xyz;

    var lo = vec2<f32>(BIG);
    var hi = vec2<f32>(-BIG);
    var whole = false;
    for (var i = 0u; i < 8u; i++) {
        let corner = centre + select(-a0, a0, (i & 1u) != 0u) + select(-a1, a1, (i & 2u) != 0u)
            + select(-a2, a2, (i & 4u) != 0u);
        let pr = project(corner);
        if !pr.ok {
            whole = true;
            break;
        }
        lo = min(lo, pr.pixel);
        hi = max(hi, pr.pixel);
    }
    let pc = project(centre);
    var dilation = vec3<f32>(0.0, 0.0, 1.0);
    if pc.ok {
        // `dilate`.
        let min_edge = min(frame.axes[0].w, min(frame.axes[1].w, frame.axes[2].w));
        let px = min_edge / max(pixel_world_size(pc.z), F32_MIN_POSITIVE);
        if px < MIN_FOOTPRINT_PX {
            dilation = vec3<f32>(pc.pixel, px / MIN_FOOTPRINT_PX);
        }
    }
    if whole {
        // The support straddles the eye plane of a perspective camera: the whole image.
        lo = vec2<f32>(0.0);
        hi = vec2<f32>(view.width, view.height);
    } else if dilation.z < 1.0 {
        // The kernel seen at c + (pixel − c)·s is non-zero on the support scaled by 1/s about c.
        lo = dilation.xy + (lo - dilation.xy) / dilation.z;
        hi = dilation.xy + (hi - dilation.xy) / dilation.z;
    }
    let x0 = max(floor(lo.x), 0.0);
    let y0 = max(floor(lo.y), 0.0);
    let x1 = min(ceil(hi.x), view.width);
    let y1 = min(ceil(hi.y), view.height);

    var out: VertexOut;
    out.centre = centre;
    out.splat = iid;
    out.dilation = dilation;
    if !(x0 < x1 && y0 < y1) || dilation.z <= 0.0 {
        // Off screen, or a degenerate cell (no area): a degenerate quad, which rasterises nothing.
        out.position = vec4<f32>(2.0, 2.0, 0.5, 1.0);
        return out;
    }
    let px = select(x0, x1, (vid & 1u) != 0u);
    let py = select(y0, y1, (vid & 2u) != 0u);
    out.position = vec4<f32>(2.0 * px / view.width - 1.0, 1.0 - 2.0 * py / view.height, 0.5, 1.0);
    return out;
}

// `splat_fragment` for the pixel at `position`, its kernel integral ended at `t_max` along the
// (possibly dilated) pixel ray.
fn shade(in: VertexOut, t_max: f32) -> vec4<f32> {
    let s = splats[in.splat];
    let frame = frames[s.frame];
    let ray = splat_ray(in);
    let o = ray.origin - in.centre;
    let m0 = frame.to_kernel[0].xyz;
    let m1 = frame.to_kernel[1].xyz;
    let m2 = frame.to_kernel[2].xyz;
    let p = vec3<f32>(dot(m0, o), dot(m1, o), dot(m2, o));
    let q = vec3<f32>(dot(m0, ray.dir), dot(m1, ray.dir), dot(m2, ray.dir));
    let f = tent3_line_integral(p, q, 0.0, t_max) * dilation_area(in);
    let colour = vec3<f32>(s.colour_r, s.colour_g, s.colour_b);
    if s.sigma > 0.0 {
        let a = 1.0 - exp(-s.sigma * f);
        return vec4<f32>(a * colour, a);
    }
    return vec4<f32>(f * colour, 0.0);
}

// The ray at which the kernel is evaluated: through the pixel centre, moved towards the splat's
// projected centre for dilated splats (`dilate`).
fn splat_ray(in: VertexOut) -> Ray {
    var pixel = in.position.xy;
    if in.dilation.z < 1.0 {
        pixel = in.dilation.xy + (pixel - in.dilation.xy) * in.dilation.z;
    }
    return pixel_ray(pixel);
}

// The amplitude factor of a dilated splat, which keeps its image-plane integral.
fn dilation_area(in: VertexOut) -> f32 {
    if in.dilation.z < 1.0 {
        return in.dilation.z * in.dilation.z;
    }
    return 1.0;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    return shade(in, BIG);
}

// With an engine's depth buffer: the surface point stored at this pixel, unprojected, gives the
// ray parameter where the opaque geometry starts; the volume behind it contributes nothing.
@fragment
fn fs_occluded(in: VertexOut) -> @location(0) vec4<f32> {
    let d = textureLoad(engine_depth, vec2<u32>(in.position.xy), 0);
    let ndc = vec2<f32>(2.0 * in.position.x / view.width - 1.0, 1.0 - 2.0 * in.position.y / view.height);
    let h = view.world_from_clip * vec4<f32>(ndc, d, 1.0);
    var t_max = BIG;
    // w → 0: a depth at infinity (reversed infinite projections), nothing is hidden.
    if abs(h.w) > 1e-30 {
        let ray = splat_ray(in);
        t_max = dot(h.xyz / h.w - ray.origin, ray.dir);
    }
    return shade(in, t_max);
}
