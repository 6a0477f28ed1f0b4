// Phong lighting of section 4 with the multiplicative detail texture of
// section 3 (GL_MODULATE), per pixel or per vertex, with optional shadow
// maps (section 5).
//
// The colour written is shade * detail * exposure, where exposure = 2^-n
// and n doubling passes follow (section 5): nothing is clamped before the
// passes combine, so multipliers and light intensities up to 2^n survive.

const MAX_LIGHTS: u32 = 8u;

// Pipeline constants: each frame's pipeline is specialised to its light
// count, whether any light is shadowed and the PCF radius, so a software
// rasterizer runs no code for what the frame does not use.
override LIGHT_COUNT: u32 = MAX_LIGHTS;
override SHADOWED: bool = true;
override PCF_RADIUS: i32 = 0;
// Below this r.v is treated as 0; keeps log2 finite for any shininess.
const MIN_COSINE: f32 = 1e-30;

struct Light {
    // xyz: world position (w = 1) or direction towards the light (w = 0).
    position: vec4<f32>,
    // w: point lights' attenuation distance d0, intensity x (d0/d)^2; 0: none.
    // (rgb unused: the lights' ambient is summed into scene_ambient.)
    ambient: vec4<f32>,
    // The light's diffuse and specular times the material's (D_l D_m, S_l S_m).
    diffuse: vec4<f32>,
    specular: vec4<f32>,
    shadow_from_world: mat4x4<f32>,
    // x: shadow-map layer, or -1 for an unshadowed light; y: normal offset
    // in world units; z: PCF radius in texels (0 = one filtered tap);
    // w: one texel in shadow-map uv. The PCF radius used is the pipeline's.
    shadow: vec4<f32>,
}

struct Frame {
    clip_from_world: mat4x4<f32>,
    camera_centre_in_world: vec4<f32>,
    material_ambient: vec4<f32>,
    material_diffuse: vec4<f32>,
    // w: shininess s.
    material_specular: vec4<f32>,
    // A_m times the scene's ambient plus every light's A_l.
    scene_ambient: vec4<f32>,
    // x: exposure 2^-n; y: 1 when a detail texture modulates the colour.
    params: vec4<f32>,
    // x: number of lights (the pipeline's LIGHT_COUNT).
    counts: vec4<u32>,
    lights: array<Light, MAX_LIGHTS>,
}

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var detail_texture: texture_2d<f32>;
@group(0) @binding(2) var detail_sampler: sampler;
@group(0) @binding(3) var shadow_maps: texture_depth_2d_array;
@group(0) @binding(4) var shadow_sampler: sampler_comparison;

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
    // Per-vertex lighting only: the shade computed at the vertex.
    @location(3) shade: vec3<f32>,
}

// (r.v)^s for r.v clamped at 0, with 0^0 = 1 and no NaN or infinity for
// s in [0, 1e6+]; exactly 0 where the reflection points away and s > 0.
fn specular_power(r_dot_v: f32, shininess: f32) -> f32 {
    if (r_dot_v <= 0.0) {
        return select(0.0, 1.0, shininess == 0.0);
    }
    return exp2(shininess * log2(max(r_dot_v, MIN_COSINE)));
}

// 1 where the light reaches p, 0 in its shadow; fractional on PCF edges.
fn visibility(light: Light, p: vec3<f32>, n: vec3<f32>) -> f32 {
    if (!SHADOWED || light.shadow.x < 0.0) {
        return 1.0;
    }
    // Offsetting along the normal keeps lit surfaces off their own
    // shadow-map texels (no acne) without detaching shadows from casters.
    let q = light.shadow_from_world * vec4<f32>(p + n * light.shadow.y, 1.0);
    let ndc = q.xyz / q.w;
    let uv = vec2<f32>(ndc.x * 0.5 + 0.5, 0.5 - ndc.y * 0.5);
    if (q.w <= 0.0 || any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0)) || ndc.z > 1.0) {
        return 1.0;
    }
    let layer = i32(light.shadow.x);
    let radius = PCF_RADIUS;
    if (radius <= 0) {
        return textureSampleCompareLevel(shadow_maps, shadow_sampler, uv, layer, ndc.z);
    }
    var lit = 0.0;
    var taps = 0.0;
    for (var dy = -radius; dy <= radius; dy = dy + 1) {
        for (var dx = -radius; dx <= radius; dx = dx + 1) {
            let o = vec2<f32>(f32(dx), f32(dy)) * light.shadow.w;
            lit += textureSampleCompareLevel(shadow_maps, shadow_sampler, uv + o, layer, ndc.z);
            taps += 1.0;
        }
    }
    return lit / taps;
}

// One light's diffuse and specular terms at p. Branch-free where it can
// be: a software rasterizer runs both sides of every branch.
fn light_term(light: Light, p: vec3<f32>, n: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    // w = 1: a point light at xyz; w = 0: a direction towards the light.
    let to_light = light.position.xyz - p * light.position.w;
    let l = normalize(to_light);
    // (d0 / d)^2 for point lights with an attenuation distance d0, else 1.
    let d0 = light.ambient.w;
    let falloff = select(1.0, d0 * d0 / max(dot(to_light, to_light), MIN_COSINE), d0 > 0.0);
    let n_dot_l = dot(n, l);
    let r = 2.0 * n_dot_l * n - l;
    let lit = light.diffuse.rgb * n_dot_l
        + light.specular.rgb * specular_power(dot(r, v), frame.material_specular.w);
    var seen = 1.0;
    if (SHADOWED) {
        seen = visibility(light, p, n);
    }
    return select(vec3<f32>(0.0), lit * (falloff * seen), n_dot_l > 0.0);
}

fn phong(p: vec3<f32>, normal: vec3<f32>) -> vec3<f32> {
    let n = normalize(normal);
    let v = normalize(frame.camera_centre_in_world.xyz - p);
    // The ambient of the scene and of every light, times the material's.
    var colour = frame.scene_ambient.rgb;
    // Unrolled by hand with constant indices: a software rasterizer then
    // reads each light's uniforms directly instead of gathering them per
    // pixel, and LIGHT_COUNT removes the lights the frame does not have.
    if (LIGHT_COUNT > 0u) { colour += light_term(frame.lights[0], p, n, v); }
    if (LIGHT_COUNT > 1u) { colour += light_term(frame.lights[1], p, n, v); }
    if (LIGHT_COUNT > 2u) { colour += light_term(frame.lights[2], p, n, v); }
    if (LIGHT_COUNT > 3u) { colour += light_term(frame.lights[3], p, n, v); }
    if (LIGHT_COUNT > 4u) { colour += light_term(frame.lights[4], p, n, v); }
    if (LIGHT_COUNT > 5u) { colour += light_term(frame.lights[5], p, n, v); }
    if (LIGHT_COUNT > 6u) { colour += light_term(frame.lights[6], p, n, v); }
    if (LIGHT_COUNT > 7u) { colour += light_term(frame.lights[7], p, n, v); }
    return colour;
}

fn transform(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = frame.clip_from_world * vec4<f32>(v.position, 1.0);
    out.position_in_world = v.position;
    out.normal_in_world = v.normal;
    out.uv = v.uv;
    out.shade = vec3<f32>(0.0);
    return out;
}

fn modulate(shade: vec3<f32>, uv: vec2<f32>) -> vec4<f32> {
    var detail = vec3<f32>(1.0);
    if (frame.params.y > 0.5) {
        detail = textureSampleLevel(detail_texture, detail_sampler, uv, 0.0).rgb;
    }
    return vec4<f32>(shade * detail * frame.params.x, 1.0);
}

// Per-pixel lighting.
@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    return transform(v);
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    return modulate(phong(in.position_in_world, in.normal_in_world), in.uv);
}

// Per-vertex lighting (Gouraud), as fixed-function GL_LIGHTING.
@vertex
fn vs_vertex(v: VertexIn) -> VertexOut {
    var out = transform(v);
    out.shade = phong(v.position, v.normal);
    return out;
}

@fragment
fn fs_vertex(in: VertexOut) -> @location(0) vec4<f32> {
    return modulate(in.shade, in.uv);
}
