// Phong lighting of section 4 with the multiplicative detail texture of
// section 3 (GL_MODULATE), evaluated per pixel.
//
// The colour written is shade * detail * exposure, where exposure = 2^-n
// and n doubling passes follow (section 5): nothing is clamped before the
// passes combine, so multipliers and light intensities up to 2^n survive.

const MAX_LIGHTS: u32 = 8u;
// Below this r.v is treated as 0; keeps log2 finite for any shininess.
const MIN_COSINE: f32 = 1e-30;

struct Light {
    // xyz: world position (w = 1) or direction towards the light (w = 0).
    position: vec4<f32>,
    ambient: vec4<f32>,
    diffuse: vec4<f32>,
    specular: vec4<f32>,
}

struct Frame {
    clip_from_world: mat4x4<f32>,
    camera_centre_in_world: vec4<f32>,
    material_ambient: vec4<f32>,
    material_diffuse: vec4<f32>,
    // w: shininess s.
    material_specular: vec4<f32>,
    scene_ambient: vec4<f32>,
    // x: exposure 2^-n; y: 1 when a detail texture modulates the colour.
    params: vec4<f32>,
    // x: number of lights.
    counts: vec4<u32>,
    lights: array<Light, MAX_LIGHTS>,
}

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var detail_texture: texture_2d<f32>;
@group(0) @binding(2) var detail_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) position_in_world: vec3<f32>,
    @location(1) normal_in_world: vec3<f32>,
    @location(2) uv: vec2<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = frame.clip_from_world * vec4<f32>(v.position, 1.0);
    out.position_in_world = v.position;
    out.normal_in_world = v.normal;
    out.uv = v.uv;
    return out;
}

// (r.v)^s with 0^0 = 1 and no NaN or infinity for s in [0, 1e6+].
fn specular_power(r_dot_v: f32, shininess: f32) -> f32 {
    return exp2(shininess * log2(max(r_dot_v, MIN_COSINE)));
}

fn phong(p: vec3<f32>, normal: vec3<f32>) -> vec3<f32> {
    let n = normalize(normal);
    let v = normalize(frame.camera_centre_in_world.xyz - p);
    let shininess = frame.material_specular.w;
    var colour = frame.scene_ambient.rgb * frame.material_ambient.rgb;
    for (var i = 0u; i < min(frame.counts.x, MAX_LIGHTS); i = i + 1u) {
        let light = frame.lights[i];
        var l = normalize(light.position.xyz);
        if (light.position.w > 0.5) {
            l = normalize(light.position.xyz - p);
        }
        colour += light.ambient.rgb * frame.material_ambient.rgb;
        let n_dot_l = dot(n, l);
        if (n_dot_l > 0.0) {
            let r = 2.0 * n_dot_l * n - l;
            colour += light.diffuse.rgb * frame.material_diffuse.rgb * n_dot_l;
            colour += light.specular.rgb * frame.material_specular.rgb
                * specular_power(dot(r, v), shininess);
        }
    }
    return colour;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    var detail = vec3<f32>(1.0);
    if (frame.params.y > 0.5) {
        detail = textureSample(detail_texture, detail_sampler, in.uv).rgb;
    }
    let colour = phong(in.position_in_world, in.normal_in_world) * detail * frame.params.x;
    return vec4<f32>(colour, 1.0);
}
