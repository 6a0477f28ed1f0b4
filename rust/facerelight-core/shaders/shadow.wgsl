// Depth-only pass from a light's point of view (shadow maps, section 5).

struct ShadowFrame {
    clip_from_world: mat4x4<f32>,
}

@group(0) @binding(0) var<uniform> frame: ShadowFrame;

@vertex
fn vs_main(@location(0) position: vec3<f32>) -> @builtin(position) vec4<f32> {
    return frame.clip_from_world * vec4<f32>(position, 1.0);
}
