// Phong lighting of section 4 with the multiplicative detail texture of
// section 3 (GL_MODULATE), per pixel or per vertex, with optional shadow
// maps (section 5).
//
// Per-pixel lighting runs forward (vs_main/fs_main: lit as the mesh is
// rasterized) or deferred: vs_surface/fs_surface store each pixel's normal
// and uv, then vs_screen/fs_screen light every covered pixel exactly once.
// A software rasterizer shades in 4x4 blocks, so a mesh of small triangles
// shades each pixel several times over when lit forward.
//
// The colour written is shade * detail * 2^-n, n doubling passes following
// (section 5): nothing is clamped before the passes combine, so multipliers
// and light intensities up to 2^n survive. The exposure 2^-n is folded into
// the ambient and the lights' colours on the CPU.

const MAX_LIGHTS: u32 = 8u;

// Pipeline constants: each frame's pipeline is specialised to its light
// count, whether any light is shadowed, the PCF radius and whether a detail
// texture modulates, so a software rasterizer runs no code for what the
// frame does not use.
override LIGHT_COUNT: u32 = MAX_LIGHTS;
override SHADOWED: bool = true;
override PCF_RADIUS: i32 = 0;
override DETAIL: bool = true;
// The detail texture holds square roots (8-bit storage): square after filtering.
override DETAIL_SQUARED: bool = false;
// The reflectance models (see reflectance()): the GGX microfacet lobe with
// Smith shadowing and Schlick's Fresnel instead of Phong's specular term,
// Burley's diffuse instead of Lambert's. Both off: the paper's Phong.
override SPECULAR_GGX: bool = false;
override DIFFUSE_BURLEY: bool = false;
// A normal-dependent ambient: the irradiance of 9 spherical-harmonic
// coefficients (Frame.sh) added to the constant ambient.
override SH_AMBIENT: bool = false;
// The SH ambient weighted by the face's occlusion texture (binding 5, in the
// detail's uv space: the bent normal times the occlusion A, and A): the
// ambient becomes A E(bent normal) (see facerelight-core/src/occlusion.rs).
override SH_OCCLUSION: bool = false;
// The detail texture tints the diffuse terms only: the specular terms are
// divided by it (see untint()) before modulate() multiplies the colour by
// it, so the specular reflection, off the skin's surface, keeps the light's
// colour. Read whether or not DETAIL modulates (the static shade is
// modulated when it is added to a frame).
override UNTINTED_SPECULAR: bool = false;
// Below this r.v is treated as 0; keeps log2 finite for any shininess.
const MIN_COSINE: f32 = 1e-30;
// Below this n.l a light grazes the surface and adds nothing: a point
// rebuilt from the depth buffer can sit a rounding error off the surface,
// on the lit side of a light in its plane (0.006 degrees from grazing).
const GRAZING_COSINE: f32 = 1e-4;
// The microfacet terms take n.v at least this (their 1 / (4 n.v)).
const MIN_N_DOT_V: f32 = 1e-4;
// UNTINTED_SPECULAR's 1 / d takes d at least this (a knee of 0: no texel
// is below it).
const MIN_DETAIL: f32 = 1.0 / 64.0;

struct Light {
    // xyz: world position (w = 1) or direction towards the light (w = 0).
    position: vec4<f32>,
    // rgb: the light's diffuse times the material's (D_l D_m), times the
    // exposure. w: point lights' fall-off x (d0/d)^2 + specular.w, with
    // x = d0^2 for an attenuation distance d0 (then specular.w = 0), else
    // x = 0 and specular.w = 1. (The lights' ambient is in scene_ambient.)
    diffuse: vec4<f32>,
    // rgb: S_l S_m times the exposure; w: see diffuse.
    specular: vec4<f32>,
    // x: shadow-map layer, or -1 for an unshadowed light; y: normal offset
    // in world units; z: PCF radius in texels (0 = one filtered tap);
    // w: the PCF taps' spacing in shadow-map uv (a texel, or more for a broad
    // source: plan::rules::shadow_spread). The PCF radius used is the pipeline's.
    shadow: vec4<f32>,
    shadow_from_world: mat4x4<f32>,
}

struct Frame {
    clip_from_world: mat4x4<f32>,
    // Deferred lighting: NDC (x, y, depth, 1) back to world.
    world_from_clip: mat4x4<f32>,
    // xyz: the camera centre; w: the shininess s.
    eye: vec4<f32>,
    // rgb: A_m times the scene's ambient plus every light's A_l, times the
    // exposure; w: 0^s, the specular power where r.v <= 0 (1 for s = 0).
    ambient: vec4<f32>,
    lights: array<Light, MAX_LIGHTS>,
    // The microfacet models' parameters: x: alpha^2 (alpha = roughness^2),
    // y: f0, z: roughness, w: unused.
    reflectance: vec4<f32>,
    // The spherical-harmonic ambient (SH_AMBIENT): rgb: A_m times the
    // irradiance coefficient c_i times the exposure, in the order Y00,
    // Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22 (facerelight-core's
    // env::sh_basis); w unused.
    sh: array<vec4<f32>, 9>,
    // The same coefficients times S_m (not A_m) and the exposure: the
    // environment's specular reflection under the GGX model (see phong()).
    sh_specular: array<vec4<f32>, 9>,
    // The GGX lobe's directional albedo f0 A + B against n.v: (A, B) at
    // n.v = i / 15, two a vec4 (facerelight-core's uniforms::dfg_table).
    dfg: array<vec4<f32>, 8>,
    // UNTINTED_SPECULAR: x: the detail texture's scale, y: the knee below
    // which the highlight fades to the tinted one (see untint()).
    untint: vec4<f32>,
}

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var detail_texture: texture_2d<f32>;
@group(0) @binding(2) var detail_sampler: sampler;
@group(0) @binding(3) var shadow_maps: texture_depth_2d_array;
@group(0) @binding(4) var shadow_sampler: sampler_comparison;
@group(0) @binding(5) var occlusion_texture: texture_2d<f32>;
// Deferred lighting only: what fs_surface stored, and the depth buffer.
@group(1) @binding(0) var surface: texture_2d<u32>;
@group(1) @binding(1) var surface_depth: texture_depth_2d;
// The *_kept entry points only: the static shade, the summed light of the
// lights kept from earlier frames at each pixel (facerelight-core's
// plan::reuse), drawn by these same pipelines with no ambient, only those
// lights and no multiply by the detail (an untinted specular is still
// divided by it: modulate() multiplies the sum) into an RGBA32F target.
@group(1) @binding(2) var static_shade: texture_2d<f32>;

fn kept_shade(clip: vec4<f32>) -> vec3<f32> {
    return textureLoad(static_shade, vec2<i32>(clip.xy), 0).rgb;
}

// What lighting reads of the frame. The deferred pass hands the eye and
// every light to the fragment stage as flat inputs, the forward pass the eye
// and the first light: a software rasterizer reads a flat input once per
// triangle instead of loading a uniform once per block of pixels.
struct Eye {
    // xyz: camera centre; w: shininess.
    centre: vec4<f32>,
    // rgb: ambient term; w: 0^s.
    ambient: vec4<f32>,
}

struct LightData {
    position: vec4<f32>,
    diffuse: vec4<f32>,
    specular: vec4<f32>,
}

fn uniform_eye() -> Eye {
    return Eye(frame.eye, frame.ambient);
}

fn uniform_lights() -> array<LightData, MAX_LIGHTS> {
    return array<LightData, MAX_LIGHTS>(
        LightData(frame.lights[0].position, frame.lights[0].diffuse, frame.lights[0].specular),
        LightData(frame.lights[1].position, frame.lights[1].diffuse, frame.lights[1].specular),
        LightData(frame.lights[2].position, frame.lights[2].diffuse, frame.lights[2].specular),
        LightData(frame.lights[3].position, frame.lights[3].diffuse, frame.lights[3].specular),
        LightData(frame.lights[4].position, frame.lights[4].diffuse, frame.lights[4].specular),
        LightData(frame.lights[5].position, frame.lights[5].diffuse, frame.lights[5].specular),
        LightData(frame.lights[6].position, frame.lights[6].diffuse, frame.lights[6].specular),
        LightData(frame.lights[7].position, frame.lights[7].diffuse, frame.lights[7].specular)
    );
}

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
    // The eye and the first light (see fs_main).
    @location(3) @interpolate(flat) eye_centre: vec4<f32>,
    @location(4) @interpolate(flat) eye_ambient: vec4<f32>,
    @location(5) @interpolate(flat) light0_position: vec4<f32>,
    @location(6) @interpolate(flat) light0_diffuse: vec4<f32>,
    @location(7) @interpolate(flat) light0_specular: vec4<f32>,
}

fn to_clip(p: vec3<f32>) -> vec4<f32> {
    return frame.clip_from_world * vec4<f32>(p, 1.0);
}

// (r.v)^s for r.v clamped at 0, with 0^0 = 1 and no NaN or infinity for
// s in [0, 1e6+]; exactly 0 where the reflection points away and s > 0.
fn specular_power(r_dot_v: f32, s: Eye) -> f32 {
    let power = exp2(s.centre.w * log2(max(r_dot_v, MIN_COSINE)));
    return select(power, s.ambient.w, r_dot_v <= 0.0);
}

// 1 where light i reaches p, 0 in its shadow; fractional on PCF edges.
fn visibility(i: u32, p: vec3<f32>, n: vec3<f32>) -> f32 {
    let light = frame.lights[i];
    if (light.shadow.x < 0.0) {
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

// (1 - x)^5, Schlick's and Burley's grazing weight.
fn grazing5(x: f32) -> f32 {
    let a = 1.0 - x;
    let a2 = a * a;
    return a2 * a2 * a;
}

// The diffuse and specular terms with the models the pipeline selects,
// before fall-off and shadow, for n.l = n_dot_l (> the grazing cut where
// used), n.v = n_dot_v and l.v = l_dot_v. With h = (l + v) / |l + v|,
// |l + v|^2 = 2 + 2 l.v, n.h = (n.l + n.v) / |l + v| and
// v.h = (1 + l.v) / |l + v|. m is Frame.reflectance (alpha^2, f0, sqrt(alpha)),
// alpha the GGX width (Material.roughness):
//   Burley: D_l D_m (n.l) (1 + (F_D90 - 1)(1 - n.l)^5)(1 + (F_D90 - 1)(1 - n.v)^5),
//           F_D90 = 0.5 + 2 sqrt(alpha) (v.h)^2.
//   GGX:    S_l S_m pi D V F (n.l), D = a2 / (pi (n.h^2 (a2 - 1) + 1)^2),
//           V = 0.5 / (n.l sqrt(n.v^2 (1 - a2) + a2) + n.v sqrt(n.l^2 (1 - a2) + a2))
//           (the height-correlated Smith visibility, G / (4 n.l n.v)),
//           F = f0 + (1 - f0)(1 - v.h)^5. The pi of D cancels.
// facerelight/acquisition/shading.py evaluates the same terms in numpy.
// k scales the specular term (see untint()).
fn reflectance(
    light: LightData, n_dot_l: f32, n_dot_v: f32, l_dot_v: f32, s: Eye, m: vec4<f32>,
    k: vec3<f32>
) -> vec3<f32> {
    let inv_h = inverseSqrt(max(2.0 + 2.0 * l_dot_v, MIN_COSINE));
    let nl = max(n_dot_l, 0.0);
    let nv = max(n_dot_v, MIN_N_DOT_V);
    let vh = max((1.0 + l_dot_v) * inv_h, 0.0);
    var diffuse = n_dot_l;
    if (DIFFUSE_BURLEY) {
        let f90_less_1 = 2.0 * m.z * vh * vh - 0.5;
        diffuse = nl * (1.0 + f90_less_1 * grazing5(nl)) * (1.0 + f90_less_1 * grazing5(nv));
    }
    var specular = 0.0;
    if (SPECULAR_GGX) {
        let a2 = m.x;
        let nh = max((n_dot_l + n_dot_v) * inv_h, 0.0);
        let t = nh * nh * (a2 - 1.0) + 1.0;
        let f = m.y + (1.0 - m.y) * grazing5(vh);
        let vis = 0.5 / (nl * sqrt(nv * nv * (1.0 - a2) + a2) + nv * sqrt(nl * nl * (1.0 - a2) + a2));
        specular = a2 / (t * t) * vis * f * nl;
    } else {
        specular = specular_power(2.0 * n_dot_l * n_dot_v - l_dot_v, s);
    }
    return light.diffuse.rgb * diffuse + light.specular.rgb * (specular * k);
}

// Light i's diffuse and specular terms at p, for the unit normal n, the
// unit vector v towards the eye and n_dot_v = n.v. Branch-free (a software
// rasterizer runs both sides of a branch) and with one reciprocal square
// root: r.v = 2 (n.l)(n.v) - l.v with r = 2 (n.l) n - l. The branches on
// the model are on pipeline constants: only one side is compiled.
fn light_term(
    light: LightData, i: u32, p: vec3<f32>, n: vec3<f32>, v: vec3<f32>, n_dot_v: f32, s: Eye,
    m: vec4<f32>, k: vec3<f32>
) -> vec3<f32> {
    // w = 1: a point light at xyz; w = 0: a direction towards the light.
    let to_light = light.position.xyz - p * light.position.w;
    let inv_d = inverseSqrt(max(dot(to_light, to_light), MIN_COSINE));
    let l = to_light * inv_d;
    let falloff = light.diffuse.w * (inv_d * inv_d) + light.specular.w;
    let n_dot_l = dot(n, l);
    var lit: vec3<f32>;
    if (SPECULAR_GGX || DIFFUSE_BURLEY) {
        lit = reflectance(light, n_dot_l, n_dot_v, dot(l, v), s, m, k);
    } else {
        let r_dot_v = 2.0 * n_dot_l * n_dot_v - dot(l, v);
        lit = light.diffuse.rgb * n_dot_l + light.specular.rgb * (specular_power(r_dot_v, s) * k);
    }
    var seen = 1.0;
    if (SHADOWED) {
        seen = visibility(i, p, n);
    }
    return select(vec3<f32>(0.0), lit * (falloff * seen), n_dot_l > GRAZING_COSINE);
}

// max(E(n), 0), E(n) = sum c_i Y_i(n) at the unit normal n: the real
// spherical harmonics of bands 0-2 in world x, y, z.
fn sh_ambient(c: array<vec4<f32>, 9>, n: vec3<f32>) -> vec3<f32> {
    var e = c[0].rgb * 0.282094792;
    e += (c[1].rgb * n.y + c[2].rgb * n.z + c[3].rgb * n.x) * 0.488602512;
    e += (c[4].rgb * (n.x * n.y) + c[5].rgb * (n.y * n.z) + c[7].rgb * (n.x * n.z)) * 1.092548431;
    e += c[6].rgb * (0.315391565 * (3.0 * n.z * n.z - 1.0));
    e += c[8].rgb * (0.546274215 * (n.x * n.x - n.y * n.y));
    return max(e, vec3<f32>(0.0));
}

// (A, B) of the GGX lobe's directional albedo at n.v, linear in the table.
fn dfg_at(n_dot_v: f32) -> vec2<f32> {
    let x = clamp(n_dot_v, 0.0, 1.0) * 15.0;
    let i = min(u32(x), 14u);
    let t = x - f32(i);
    let lo = frame.dfg[i / 2u];
    let hi = frame.dfg[(i + 1u) / 2u];
    let a = select(lo.xy, lo.zw, (i & 1u) == 1u);
    let b = select(hi.xy, hi.zw, ((i + 1u) & 1u) == 1u);
    return mix(a, b, t);
}

// The environment's specular reflection off the GGX lobe, S_m DFG E(r): the
// split-sum approximation, the lobe's integral over the light directions
// (DFG = f0 A + B, its directional albedo with Smith shadowing and
// Schlick's Fresnel, tabulated for the frame's roughness) times the radiance
// prefiltered about the mirror direction r, the band-limited E(r) / pi for
// a lobe as wide as skin's (the engine's lights carry the pi: S_l =
// irradiance).
fn sh_specular(n: vec3<f32>, v: vec3<f32>, n_dot_v: f32, m: vec4<f32>) -> vec3<f32> {
    let nv = max(n_dot_v, MIN_N_DOT_V);
    let ab = dfg_at(nv);
    let dfg = m.y * ab.x + ab.y;
    return dfg * sh_ambient(frame.sh_specular, 2.0 * nv * n - v);
}

// The stored detail at uv, decoded (the lights carry its scale), for
// modulate() and untint(): sampled once a pixel (or vertex), and only where
// either reads it.
fn detail_at(uv: vec2<f32>) -> vec3<f32> {
    if (!(DETAIL || UNTINTED_SPECULAR)) {
        return vec3<f32>(1.0);
    }
    let d = textureSampleLevel(detail_texture, detail_sampler, uv, 0.0).rgb;
    if (DETAIL_SQUARED) {
        return d * d;
    }
    return d;
}

// What the specular terms are multiplied by: 1, or with UNTINTED_SPECULAR
// what makes modulate()'s multiply by the detail d (Frame.untint.x times the
// `stored` texel: the lights carry the exposure, which holds the detail's
// scale) leave them untinted: 1 / d at and above the knee c (Frame.untint.y);
// below it, a texel darker than the face's skin, the highlight is weighted
// w + (1 - w) d with w = d / c, down to the tinted d at 0: (1 + c - d) / c.
fn untint(stored: vec3<f32>) -> vec3<f32> {
    if (UNTINTED_SPECULAR) {
        let d = stored * frame.untint.x;
        let c = frame.untint.y;
        // Chosen only where d < c, so c > 0 there.
        let below = (1.0 + c - d) / max(c, MIN_COSINE);
        return select(1.0 / max(d, vec3<f32>(MIN_DETAIL)), below, d < vec3<f32>(c));
    }
    return vec3<f32>(1.0);
}

// `detail`: detail_at(uv), for untint().
fn phong(p: vec3<f32>, normal: vec3<f32>, uv: vec2<f32>, detail: vec3<f32>, s: Eye, lights: array<LightData, MAX_LIGHTS>) -> vec3<f32> {
    let n = normalize(normal);
    let k = untint(detail);
    let v = normalize(s.centre.xyz - p);
    let n_dot_v = dot(n, v);
    var m = vec4<f32>(0.0);
    if (SPECULAR_GGX || DIFFUSE_BURLEY) {
        m = frame.reflectance;
    }
    // The ambient of the scene and of every light, times the material's.
    var colour = s.ambient.rgb;
    if (SH_AMBIENT) {
        var occlusion = 1.0;
        var bent = n;
        if (SH_OCCLUSION) {
            // Level 0: no derivatives (per-vertex lighting reads it too).
            let o = textureSampleLevel(occlusion_texture, detail_sampler, uv, 0.0);
            let b = length(o.xyz);
            occlusion = o.w;
            bent = select(n, o.xyz / b, b > 1e-4);
        }
        colour += occlusion * sh_ambient(frame.sh, bent);
        if (SPECULAR_GGX) {
            colour += occlusion * sh_specular(n, v, n_dot_v, m) * k;
        }
    }
    // Unrolled by hand with constant indices; LIGHT_COUNT removes the
    // lights the frame does not have.
    if (LIGHT_COUNT > 0u) { colour += light_term(lights[0], 0u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 1u) { colour += light_term(lights[1], 1u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 2u) { colour += light_term(lights[2], 2u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 3u) { colour += light_term(lights[3], 3u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 4u) { colour += light_term(lights[4], 4u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 5u) { colour += light_term(lights[5], 5u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 6u) { colour += light_term(lights[6], 6u, p, n, v, n_dot_v, s, m, k); }
    if (LIGHT_COUNT > 7u) { colour += light_term(lights[7], 7u, p, n, v, n_dot_v, s, m, k); }
    return colour;
}

// `detail`: detail_at(uv).
fn modulate(shade: vec3<f32>, detail: vec3<f32>) -> vec4<f32> {
    if (DETAIL) {
        return vec4<f32>(shade * detail, 1.0);
    }
    return vec4<f32>(shade, 1.0);
}

// Per-pixel lighting, forward.
@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = to_clip(v.position);
    out.position_in_world = v.position;
    out.normal_in_world = v.normal;
    out.uv = v.uv;
    out.eye_centre = frame.eye;
    out.eye_ambient = frame.ambient;
    out.light0_position = frame.lights[0].position;
    out.light0_diffuse = frame.lights[0].diffuse;
    out.light0_specular = frame.lights[0].specular;
    return out;
}

// The eye and the first light arrive as flat inputs (see Eye), the other
// lights as uniforms: each flat input costs a software rasterizer a copy
// per triangle, which only the first light repays on every mesh.
fn forward_shade(in: VertexOut, detail: vec3<f32>) -> vec3<f32> {
    var lights = uniform_lights();
    lights[0] = LightData(in.light0_position, in.light0_diffuse, in.light0_specular);
    return phong(in.position_in_world, in.normal_in_world, in.uv, detail, Eye(in.eye_centre, in.eye_ambient), lights);
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let detail = detail_at(in.uv);
    return modulate(forward_shade(in, detail), detail);
}

@fragment
fn fs_main_kept(in: VertexOut) -> @location(0) vec4<f32> {
    let detail = detail_at(in.uv);
    return modulate(forward_shade(in, detail) + kept_shade(in.clip), detail);
}

// Per-vertex lighting (Gouraud), as fixed-function GL_LIGHTING.
struct ShadedOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) shade: vec3<f32>,
}

@vertex
fn vs_vertex(v: VertexIn) -> ShadedOut {
    var out: ShadedOut;
    out.clip = to_clip(v.position);
    out.uv = v.uv;
    out.shade = phong(v.position, v.normal, v.uv, detail_at(v.uv), uniform_eye(), uniform_lights());
    return out;
}

@fragment
fn fs_vertex(in: ShadedOut) -> @location(0) vec4<f32> {
    return modulate(in.shade, detail_at(in.uv));
}

@fragment
fn fs_vertex_kept(in: ShadedOut) -> @location(0) vec4<f32> {
    return modulate(in.shade + kept_shade(in.clip), detail_at(in.uv));
}

// Deferred lighting, first pass: the interpolated normal's bits and the uv
// (16-bit fixed point: 1/65535, a sixteenth of a texel of a 4096² texture).
// uv outside [0, 1] clamps, as the detail sampler does.
struct SurfaceOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal_in_world: vec3<f32>,
    @location(1) uv: vec2<f32>,
}

@vertex
fn vs_surface(v: VertexIn) -> SurfaceOut {
    var out: SurfaceOut;
    out.clip = to_clip(v.position);
    out.normal_in_world = v.normal;
    out.uv = v.uv;
    return out;
}

@fragment
fn fs_surface(in: SurfaceOut) -> @location(0) vec4<u32> {
    return vec4<u32>(bitcast<vec3<u32>>(in.normal_in_world), pack2x16unorm(in.uv));
}

// Deferred lighting, second pass: one triangle over the target at the far
// plane, drawn where the depth test (greater) finds the mesh in front, so
// background pixels run no lighting. world_from_clip (x, y, d, 1) is
// ray + d * depth_axis, with ray linear over the screen.
struct ScreenOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) ray: vec4<f32>,
    @location(1) @interpolate(flat) depth_axis: vec4<f32>,
    @location(2) @interpolate(flat) eye_centre: vec4<f32>,
    @location(3) @interpolate(flat) eye_ambient: vec4<f32>,
    @location(4) @interpolate(flat) light0_position: vec4<f32>,
    @location(5) @interpolate(flat) light0_diffuse: vec4<f32>,
    @location(6) @interpolate(flat) light0_specular: vec4<f32>,
    @location(7) @interpolate(flat) light1_position: vec4<f32>,
    @location(8) @interpolate(flat) light1_diffuse: vec4<f32>,
    @location(9) @interpolate(flat) light1_specular: vec4<f32>,
    @location(10) @interpolate(flat) light2_position: vec4<f32>,
    @location(11) @interpolate(flat) light2_diffuse: vec4<f32>,
    @location(12) @interpolate(flat) light2_specular: vec4<f32>,
    @location(13) @interpolate(flat) light3_position: vec4<f32>,
    @location(14) @interpolate(flat) light3_diffuse: vec4<f32>,
    @location(15) @interpolate(flat) light3_specular: vec4<f32>,
    @location(16) @interpolate(flat) light4_position: vec4<f32>,
    @location(17) @interpolate(flat) light4_diffuse: vec4<f32>,
    @location(18) @interpolate(flat) light4_specular: vec4<f32>,
    @location(19) @interpolate(flat) light5_position: vec4<f32>,
    @location(20) @interpolate(flat) light5_diffuse: vec4<f32>,
    @location(21) @interpolate(flat) light5_specular: vec4<f32>,
    @location(22) @interpolate(flat) light6_position: vec4<f32>,
    @location(23) @interpolate(flat) light6_diffuse: vec4<f32>,
    @location(24) @interpolate(flat) light6_specular: vec4<f32>,
    @location(25) @interpolate(flat) light7_position: vec4<f32>,
    @location(26) @interpolate(flat) light7_diffuse: vec4<f32>,
    @location(27) @interpolate(flat) light7_specular: vec4<f32>,
}

@vertex
fn vs_screen(@builtin(vertex_index) index: u32) -> ScreenOut {
    let x = f32((index << 1u) & 2u) * 2.0 - 1.0;
    let y = f32(index & 2u) * 2.0 - 1.0;
    var out: ScreenOut;
    out.clip = vec4<f32>(x, y, 1.0, 1.0);
    out.ray = frame.world_from_clip * vec4<f32>(x, y, 0.0, 1.0);
    out.depth_axis = frame.world_from_clip[2];
    out.eye_centre = frame.eye;
    out.eye_ambient = frame.ambient;
    out.light0_position = frame.lights[0].position;
    out.light0_diffuse = frame.lights[0].diffuse;
    out.light0_specular = frame.lights[0].specular;
    out.light1_position = frame.lights[1].position;
    out.light1_diffuse = frame.lights[1].diffuse;
    out.light1_specular = frame.lights[1].specular;
    out.light2_position = frame.lights[2].position;
    out.light2_diffuse = frame.lights[2].diffuse;
    out.light2_specular = frame.lights[2].specular;
    out.light3_position = frame.lights[3].position;
    out.light3_diffuse = frame.lights[3].diffuse;
    out.light3_specular = frame.lights[3].specular;
    out.light4_position = frame.lights[4].position;
    out.light4_diffuse = frame.lights[4].diffuse;
    out.light4_specular = frame.lights[4].specular;
    out.light5_position = frame.lights[5].position;
    out.light5_diffuse = frame.lights[5].diffuse;
    out.light5_specular = frame.lights[5].specular;
    out.light6_position = frame.lights[6].position;
    out.light6_diffuse = frame.lights[6].diffuse;
    out.light6_specular = frame.lights[6].specular;
    out.light7_position = frame.lights[7].position;
    out.light7_diffuse = frame.lights[7].diffuse;
    out.light7_specular = frame.lights[7].specular;
    return out;
}

struct Lit {
    shade: vec3<f32>,
    detail: vec3<f32>,
}

// The point, normal and uv of a pixel from the surface pass, lit.
fn screen_shade(in: ScreenOut) -> Lit {
    let texel = vec2<i32>(in.clip.xy);
    let stored = textureLoad(surface, texel, 0);
    let q = in.ray + textureLoad(surface_depth, texel, 0) * in.depth_axis;
    let lights = array<LightData, MAX_LIGHTS>(
        LightData(in.light0_position, in.light0_diffuse, in.light0_specular),
        LightData(in.light1_position, in.light1_diffuse, in.light1_specular),
        LightData(in.light2_position, in.light2_diffuse, in.light2_specular),
        LightData(in.light3_position, in.light3_diffuse, in.light3_specular),
        LightData(in.light4_position, in.light4_diffuse, in.light4_specular),
        LightData(in.light5_position, in.light5_diffuse, in.light5_specular),
        LightData(in.light6_position, in.light6_diffuse, in.light6_specular),
        LightData(in.light7_position, in.light7_diffuse, in.light7_specular)
    );
    let uv = unpack2x16unorm(stored.w);
    let detail = detail_at(uv);
    let shade = phong(q.xyz / q.w, bitcast<vec3<f32>>(stored.xyz), uv, detail, Eye(in.eye_centre, in.eye_ambient), lights);
    return Lit(shade, detail);
}

@fragment
fn fs_screen(in: ScreenOut) -> @location(0) vec4<f32> {
    let lit = screen_shade(in);
    return modulate(lit.shade, lit.detail);
}

@fragment
fn fs_screen_kept(in: ScreenOut) -> @location(0) vec4<f32> {
    let lit = screen_shade(in);
    return modulate(lit.shade + kept_shade(in.clip), lit.detail);
}
