// Geometry buffer for acquisition: per pixel the interpolated world normal,
// the world position (perspective-correct, so it is the point of the
// triangle seen through the pixel centre), the camera-frame depth and the
// triangle id. Background pixels keep the clear values (0 everywhere).
// Triangle t is stored as the float t + 1 beside the normal, exact below
// 2^24 triangles: two Rgba32Float targets stay within the 32 bytes per
// sample that every adapter allows.

struct Frame {
    clip_from_world: mat4x4<f32>,
    // Third row of [R | t]: depth along the optical axis.
    depth_from_world: vec4<f32>,
}

@group(0) @binding(0) var<uniform> frame: Frame;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) triangle: u32,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) position_in_world: vec3<f32>,
    @location(1) normal_in_world: vec3<f32>,
    @location(2) @interpolate(flat) triangle: u32,
}

struct GBufferOut {
    // xyz: unit normal; w: triangle index + 1.
    @location(0) normal: vec4<f32>,
    // xyz: world position; w: camera-frame depth.
    @location(1) position: vec4<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = frame.clip_from_world * vec4<f32>(v.position, 1.0);
    out.position_in_world = v.position;
    out.normal_in_world = v.normal;
    out.triangle = v.triangle;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> GBufferOut {
    var out: GBufferOut;
    let n = in.normal_in_world;
    let len = length(n);
    out.normal = vec4<f32>(select(vec3<f32>(0.0), n / len, len > 0.0), f32(in.triangle + 1u));
    let depth = dot(frame.depth_from_world.xyz, in.position_in_world) + frame.depth_from_world.w;
    out.position = vec4<f32>(in.position_in_world, depth);
    return out;
}
