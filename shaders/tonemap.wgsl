// kasumi's display tone map: the viewer's Rgba32Float splat accumulation drawn into egui's
// 8-bit render pass, pixel for pixel the same as `kasumi_core::image::tone_map` (PNG output):
//
//   c = (rgb + (1 − α)·background) · 2^exposure,  clamped to [0, 1],  sRGB-encoded.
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
    _pad0: u32,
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

@fragment
fn fs_main(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<f32>(textureDimensions(accumulation));
    // Pixel of the view under this fragment, scaled to the accumulation's resolution.
    let p = (frag.xy - tone.origin) * size / tone.view_size;
    let texel = clamp(vec2<i32>(floor(p)), vec2<i32>(0), vec2<i32>(size) - vec2<i32>(1));
    let s = textureLoad(accumulation, texel, 0);
    let c = clamp((s.rgb + (1.0 - s.a) * tone.background) * tone.scale, vec3<f32>(0.0), vec3<f32>(1.0));
    if tone.encode == 1u {
        return vec4<f32>(srgb_encode(c.r), srgb_encode(c.g), srgb_encode(c.b), 1.0);
    }
    return vec4<f32>(c, 1.0);
}
