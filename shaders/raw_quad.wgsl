// The benchmark's baseline: the cheapest instanced quad, one pixel rectangle per instance and a
// constant premultiplied colour, blended like kasumi's splats. kasumi's pipeline is measured
// against it on the same adapter, count and rectangles.

struct Target {
    width: f32,
    height: f32,
}

@group(0) @binding(0) var<uniform> target_size: Target;
// Pixel rectangles (x0, y0, x1, y1).
@group(0) @binding(1) var<storage, read> rects: array<vec4<f32>>;

@vertex
fn vs_main(@builtin(vertex_index) vid: u32, @builtin(instance_index) iid: u32) -> @builtin(position) vec4<f32> {
    let r = rects[iid];
    let px = select(r.x, r.z, (vid & 1u) != 0u);
    let py = select(r.y, r.w, (vid & 2u) != 0u);
    return vec4<f32>(2.0 * px / target_size.width - 1.0, 1.0 - 2.0 * py / target_size.height, 0.5, 1.0);
}

@fragment
fn fs_main() -> @location(0) vec4<f32> {
    return vec4<f32>(0.01, 0.01, 0.01, 0.01);
}
