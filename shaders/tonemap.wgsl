// kasumi's display tone map: the viewer's Rgba32Float splat accumulation drawn into egui's
// 8-bit render pass, pixel for pixel the same as `kasumi_core::image::tone_map` (PNG output):
//
//   c = (rgb + (1 − α)·background) · 2^exposure,  then the view transform:
//   standard: clamped to [0, 1], sRGB-encoded;
//   agx:      inset matrix, log2 over 16.5 stops around 0.18, sigmoid, outset matrix (the
//             module documentation of `kasumi_core::image` derives it).
//
// The accumulation holds premultiplied radiance without the background (alpha = 1 − T). One
// fullscreen triangle covers the callback's viewport; each fragment reads the texel under it
// (nearest: the accumulation may be smaller than the view while the user drags, and Rgba32Float
// is not filterable without an extra feature). When the target format is an sRGB one the
// hardware encodes on write, so the shader writes linear values; otherwise it encodes itself.

struct Tone {
    // Premultiplied radiance is composited over this colour (linear).
    background: vec3<f32>,
    // 2^exposure.
    scale: f32,
    // Top-left pixel of the view in the framebuffer.
    origin: vec2<f32>,
    // Size of the view in framebuffer pixels.
    view_size: vec2<f32>,
    // 1 when the shader must sRGB-encode (non-sRGB target), 0 when the target does.
    encode: u32,
    // 0: standard, 1: AgX.
    view: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> tone: Tone;
@group(0) @binding(1) var accumulation: texture_2d<f32>;

@vertex
fn vs_main(@builtin(vertex_index) vid: u32) -> @builtin(position) vec4<f32> {
    // (-1, -1), (3, -1), (-1, 3): one triangle over the whole viewport.
    let x = f32(i32(vid & 1u) * 4 - 1);
    let y = f32(i32(vid & 2u) * 2 - 1);
    return vec4<f32>(x, y, 0.0, 1.0);
}

// The sRGB transfer function (IEC 61966-2-1), as `tone_map` applies it.
fn srgb_encode(v: f32) -> f32 {
    if v <= 0.0031308 {
        return 12.92 * v;
    }
    return 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}

// The inverse of `srgb_encode`, for AgX's display values on an sRGB target.
fn srgb_decode(e: f32) -> f32 {
    if e <= 0.04045 {
        return e / 12.92;
    }
    return pow((e + 0.055) / 1.055, 2.4);
}

// AgX's default-look sigmoid in closed form (`kasumi_core::image::agx_sigmoid`).
fn agx_sigmoid(x: f32) -> f32 {
    let pivot = 20.0 / 33.0;
    var b = 3.25;
    var a = 69.86279;
    if x < pivot {
        b = 3.0;
        a = 59.507874;
    }
    let d = x - pivot;
    return 0.5 + 2.0 * d * pow(1.0 + a * pow(abs(d), b), -1.0 / b);
}

// AgX of exposed linear radiance, display-encoded (`kasumi_core::image::ViewTransform::Agx`).
fn agx(c: vec3<f32>) -> vec3<f32> {
    let inset = mat3x3<f32>(
        vec3<f32>(0.84240107, 0.04240107, 0.04240107),
        vec3<f32>(0.0784365, 0.8784365, 0.0784365),
        vec3<f32>(0.07916243, 0.07916243, 0.87916243),
    );
    let outset = mat3x3<f32>(
        vec3<f32>(1.1969987, -0.05300134, -0.05300134),
        vec3<f32>(-0.09804563, 1.1519544, -0.09804563),
        vec3<f32>(-0.09895303, -0.09895303, 1.151047),
    );
    let min_ev = -12.473931;
    let max_ev = 4.026069;
    // max() keeps log2 finite: a zero channel lands on the curve's black end like −∞ would.
    let v = max(inset * max(c, vec3<f32>(0.0)), vec3<f32>(1e-30));
    let x = clamp((log2(v) - min_ev) / (max_ev - min_ev), vec3<f32>(0.0), vec3<f32>(1.0));
    let s = vec3<f32>(agx_sigmoid(x.r), agx_sigmoid(x.g), agx_sigmoid(x.b));
    return clamp(outset * s, vec3<f32>(0.0), vec3<f32>(1.0));
}

@fragment
fn fs_main(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<f32>(textureDimensions(accumulation));
    // Pixel of the view under this fragment, scaled to the accumulation's resolution.
    let p = (frag.xy - tone.origin) * size / tone.view_size;
    let texel = clamp(vec2<i32>(floor(p)), vec2<i32>(0), vec2<i32>(size) - vec2<i32>(1));
    let s = textureLoad(accumulation, texel, 0);
    let exposed = (s.rgb + (1.0 - s.a) * tone.background) * tone.scale;
    if tone.view == 1u {
        let e = agx(exposed);
        if tone.encode == 1u {
            return vec4<f32>(e, 1.0);
        }
        return vec4<f32>(srgb_decode(e.r), srgb_decode(e.g), srgb_decode(e.b), 1.0);
    }
    let c = clamp(exposed, vec3<f32>(0.0), vec3<f32>(1.0));
    if tone.encode == 1u {
        return vec4<f32>(srgb_encode(c.r), srgb_encode(c.g), srgb_encode(c.b), 1.0);
    }
    return vec4<f32>(c, 1.0);
}
