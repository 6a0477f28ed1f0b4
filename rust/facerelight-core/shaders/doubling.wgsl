// One doubling pass of section 5: a full-screen (1, 1, 1) drawn with the
// blend dst * 1 + src * dst (glBlendFunc(GL_DST_COLOR, GL_ONE)), which
// doubles every pixel, clamping on fixed-point targets.

@vertex
fn vs_main(@builtin(vertex_index) index: u32) -> @builtin(position) vec4<f32> {
    // One triangle that covers the whole target.
    let x = f32((index << 1u) & 2u) * 2.0 - 1.0;
    let y = f32(index & 2u) * 2.0 - 1.0;
    return vec4<f32>(x, y, 0.0, 1.0);
}

@fragment
fn fs_main() -> @location(0) vec4<f32> {
    return vec4<f32>(1.0);
}
