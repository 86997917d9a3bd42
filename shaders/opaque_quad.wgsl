// An engine's opaque geometry, as small as it gets: one flat-coloured world-space quad that
// writes depth. Used by the engine-embedding example and the depth-buffer test.

struct Quad {
    clip_from_world: mat4x4<f32>,
    colour: vec4<f32>,
    // Corners in triangle-strip order (w unused).
    corners: array<vec4<f32>, 4>,
}

@group(0) @binding(0) var<uniform> quad: Quad;

@vertex
fn vs_main(@builtin(vertex_index) vid: u32) -> @builtin(position) vec4<f32> {
    return quad.clip_from_world * vec4<f32>(quad.corners[vid].xyz, 1.0);
}

@fragment
fn fs_main() -> @location(0) vec4<f32> {
    return quad.colour;
}
