//! The planner's rules, each a pure function: how bright a scene can make
//! a pixel, how many doubling passes cover it, when deferred lighting pays,
//! and the shadow maps' geometry.

use glam::{Mat4, Vec3};

use crate::camera::Camera;
use crate::scene::{DiffuseModel, Light, LightKind, Material, Scene, SpecularModel};

fn max3(v: &[f32; 3]) -> f32 {
    v[0].max(v[1]).max(v[2])
}

/// The largest factor the diffuse model puts on `D_l D_m`: Lambert's
/// n·l ≤ 1; Burley's n·l (1 + (F_D90 − 1)(1 − n·l)^5)(1 + (F_D90 − 1)(1 − n·v)^5)
/// ≤ max(1, F_D90)² with F_D90 = 0.5 + 2 √α (v·h)² ≤ 0.5 + 2 √α (each factor
/// lies between F_D90 and 1).
pub fn diffuse_peak(m: &Material) -> f32 {
    match m.diffuse_model {
        DiffuseModel::Lambert => 1.0,
        DiffuseModel::Burley => (0.5 + 2.0 * m.roughness.sqrt()).max(1.0).powi(2),
    }
}

/// The largest factor the specular model puts on `S_l S_m`: Phong's
/// (r·v)^s ≤ 1; GGX's π D V F n·l ≤ 1 / (2 α³), since D ≤ 1 / (π α²) (at
/// n·h = 1), F ≤ 1 and V n·l = 0.5 n·l / (n·l √(n·v² (1 − α²) + α²) +
/// n·v √(n·l² (1 − α²) + α²)) ≤ 0.5 / √(n·v² (1 − α²) + α²) ≤ 0.5 / α
/// (α = `roughness`). Reached within a small factor at grazing view and light.
pub fn specular_peak(m: &Material) -> f32 {
    match m.specular_model {
        SpecularModel::Phong => 1.0,
        SpecularModel::Ggx => {
            let alpha = m.roughness;
            0.5 / (alpha * alpha * alpha)
        }
    }
}

/// The brightest value a light can give the material (n·l ≤ 1, (r·v)^s ≤ 1,
/// and the models' peaks: [`diffuse_peak`], [`specular_peak`]).
pub fn light_bound(light: &Light, m: &Material) -> f32 {
    max3(&light.ambient) * max3(&m.ambient)
        + max3(&light.diffuse) * max3(&m.diffuse) * diffuse_peak(m)
        + max3(&light.specular) * max3(&m.specular) * specular_peak(m)
}

/// The brightest the whole scene can make a pixel before the detail texture
/// (a spherical-harmonic ambient bounded by [`crate::env::sh_bound`]).
pub fn scene_bound(scene: &Scene, lights: &[usize]) -> f32 {
    let sh = scene.sh_ambient.as_ref().map_or(0.0, crate::env::sh_bound);
    (max3(&scene.ambient) + sh) * max3(&scene.material.ambient)
        + lights
            .iter()
            .map(|&i| light_bound(&scene.lights[i], &scene.material))
            .sum::<f32>()
}

/// The diffuse and specular factors on `D_l D_m` and `S_l S_m` of the
/// microfacet models (see `shaders/phong.wgsl`'s `reflectance`) for unit
/// `n`, `v` (towards the eye) and `l` (towards the light), with the
/// shader's clamps; Lambert's and Phong's factors are bounded by 1 instead.
fn microfacet_factors(n: Vec3, v: Vec3, l: Vec3, m: &Material) -> (f32, f32) {
    let nl = n.dot(l);
    if nl <= 1e-4 {
        return (0.0, 0.0);
    }
    let nv = n.dot(v).max(1e-4);
    let h = (l + v).normalize_or_zero();
    let vh = v.dot(h).max(0.0);
    let diffuse = match m.diffuse_model {
        DiffuseModel::Lambert => nl,
        DiffuseModel::Burley => {
            let f90_less_1 = 2.0 * m.roughness.sqrt() * vh * vh - 0.5;
            nl * (1.0 + f90_less_1 * (1.0 - nl).powi(5)) * (1.0 + f90_less_1 * (1.0 - nv).powi(5))
        }
    };
    let specular = match m.specular_model {
        SpecularModel::Phong => 1.0,
        SpecularModel::Ggx => {
            let nh = n.dot(h).max(0.0);
            let a2 = m.roughness * m.roughness;
            let t = nh * nh * (a2 - 1.0) + 1.0;
            let lam_v = (nv * nv * (1.0 - a2) + a2).sqrt();
            let lam_l = (nl * nl * (1.0 - a2) + a2).sqrt();
            let f = m.f0 + (1.0 - m.f0) * (1.0 - vh).powi(5);
            a2 / (t * t) * (0.5 / (nl * lam_v + nv * lam_l)) * f * nl
        }
    };
    (diffuse, specular)
}

/// The microfacet models' largest diffuse and specular factors over the
/// mesh's light-test `samples` seen from `eye` under `light` (each at most
/// its analytic bound, [`diffuse_peak`] and [`specular_peak`]).
///
/// The analytic bounds are reached only at grazing mirror angles, where
/// the GGX lobe rises to 1 / (2 α³) (about 70 for skin's α = 0.19): as a
/// doubling count on an 8-bit target that would cost every pixel of the
/// frame 6 bits for a sliver of silhouette. The samples are vertices, and
/// a highlight can peak between them above the count's cover 2^n; such a
/// pixel clips at 2^n ≥ 1 in the lighting pass, where the 8-bit frame
/// clips it anyway (min(1, 2^n min(1, v / 2^n)) = min(1, v)), so the
/// estimate needs no margin.
pub fn sampled_peaks(
    light: &Light,
    m: &Material,
    samples: &[([f32; 3], [f32; 3])],
    eye: Vec3,
) -> (f32, f32) {
    let (fd, fs) = samples
        .iter()
        .map(|(p, n)| {
            let p = Vec3::from_array(*p);
            let l = match light.kind {
                LightKind::Point { position } => Vec3::from_array(position) - p,
                LightKind::Directional { direction } => Vec3::from_array(direction),
            };
            microfacet_factors(
                Vec3::from_array(*n).normalize_or_zero(),
                (eye - p).normalize_or_zero(),
                l.normalize_or_zero(),
                m,
            )
        })
        .fold((0.0_f32, 0.0_f32), |(a, b), (d, s)| (a.max(d), b.max(s)));
    (fd.min(diffuse_peak(m)), fs.min(specular_peak(m)))
}

/// [`scene_bound`] with the microfacet models' peaks taken over the mesh's
/// samples seen from `eye` ([`sampled_peaks`]); the paper's Phong keeps
/// its analytic bound.
pub fn sampled_scene_bound(
    scene: &Scene,
    lights: &[usize],
    samples: &[([f32; 3], [f32; 3])],
    eye: Vec3,
) -> f32 {
    let m = &scene.material;
    let phong =
        m.specular_model == SpecularModel::Phong && m.diffuse_model == DiffuseModel::Lambert;
    if phong || samples.is_empty() {
        return scene_bound(scene, lights);
    }
    let sh = scene.sh_ambient.as_ref().map_or(0.0, crate::env::sh_bound);
    (max3(&scene.ambient) + sh) * max3(&m.ambient)
        + lights
            .iter()
            .map(|&i| {
                let light = &scene.lights[i];
                let (fd, fs) = sampled_peaks(light, m, samples, eye);
                max3(&light.ambient) * max3(&m.ambient)
                    + max3(&light.diffuse) * max3(&m.diffuse) * fd
                    + max3(&light.specular) * max3(&m.specular) * fs
            })
            .sum::<f32>()
}

/// Below this many pixels per front-facing triangle a mesh counts as dense.
pub const DENSE_PIXELS_PER_TRIANGLE: f32 = 100.0;
/// Below this many, even one light is cheaper deferred.
pub const VERY_DENSE_PIXELS_PER_TRIANGLE: f32 = 10.0;
/// From this many lights deferred lighting pays on any mesh.
pub const MANY_LIGHTS: usize = 5;

/// Whether deferred per-pixel lighting is cheaper than forward. Forward
/// lighting shades every 4x4 block a triangle touches, several times a
/// pixel's worth on a dense mesh, and on lavapipe every light after the
/// first (and every shadow map) costs uniform loads per block; deferred
/// adds a surface pass, then lights each covered pixel once. Measured on
/// lavapipe at 512x512 with one unshadowed light: forward is faster on the
/// 1,150-triangle face (about 450 pixels a triangle), as fast on the
/// 12,228-triangle one (about 40) and slower on the 106,111-triangle head
/// (about 3); two lights are faster deferred on the 12,228-triangle face
/// but forward on the 1,150-triangle one, which defers from five.
pub fn deferred_pays(lights: usize, shadowed: bool, pixels_per_triangle: f32) -> bool {
    shadowed
        || lights >= MANY_LIGHTS
        || (lights >= 2 && pixels_per_triangle < DENSE_PIXELS_PER_TRIANGLE)
        || (lights >= 1 && pixels_per_triangle < VERY_DENSE_PIXELS_PER_TRIANGLE)
}

/// Pixels per front-facing triangle: the bounding sphere's image, at most
/// the `image_pixels` (all of them without a camera), over half the triangles.
pub fn pixels_per_triangle(
    triangles: usize,
    centre: Vec3,
    radius: f32,
    camera: Option<&Camera>,
    image_pixels: f32,
) -> f32 {
    let covered = camera.map_or(image_pixels, |c| {
        let z = (c.camera_from_world() * centre.as_dvec3().extend(1.0)).z as f32;
        if z <= radius {
            return image_pixels; // the camera is inside the bounds
        }
        let focal = c.k[0][0].max(c.k[1][1]) as f32;
        let r_px = focal * radius / (z * z - radius * radius).sqrt();
        std::f32::consts::PI * r_px * r_px
    });
    covered.min(image_pixels) / (triangles as f32 / 2.0).max(1.0)
}

/// Fewest n with `brightest <= 2^n`, at most `max`.
pub fn doubling_passes_for(brightest: f32, max: u32) -> u32 {
    // NaN or at most 1: nothing to double.
    if brightest.is_nan() || brightest <= 1.0 {
        return 0;
    }
    (brightest.log2().ceil() as u32).min(max)
}

/// Below this n·l on every sampled vertex a light is taken to face away:
/// the margin covers the vertices between the samples.
const FACES_AWAY_COSINE: f32 = -0.2;

/// True unless the light is behind every sampled vertex by a margin.
pub fn lights_mesh(light: &Light, samples: &[([f32; 3], [f32; 3])]) -> bool {
    samples.iter().any(|(p, n)| {
        let n = Vec3::from_array(*n).normalize_or_zero();
        let l = match light.kind {
            LightKind::Point { position } => Vec3::from_array(position) - Vec3::from_array(*p),
            LightKind::Directional { direction } => Vec3::from_array(direction),
        };
        n.dot(l.normalize_or_zero()) > FACES_AWAY_COSINE
    })
}

/// The light's view of a bounding sphere, as a wgpu clip transform.
pub fn shadow_from_world(light: &Light, centre: Vec3, radius: f32) -> Option<Mat4> {
    let radius = radius.max(1e-6);
    match light.kind {
        LightKind::Point { position } => {
            let eye = Vec3::from_array(position);
            let d = (eye - centre).length();
            // A light inside the bounds sees the mesh all around: no single map.
            if d <= radius * 1.01 {
                return None;
            }
            let half = (radius / d).asin() * 1.05;
            let up = pick_up(centre - eye);
            let view = Mat4::look_at_rh(eye, centre, up);
            let near = (d - radius).max(d * 1e-3);
            Some(Mat4::perspective_rh(2.0 * half, 1.0, near, d + radius) * view)
        }
        LightKind::Directional { direction } => {
            let dir = Vec3::from_array(direction).try_normalize()?;
            let eye = centre + dir * radius * 2.0;
            let view = Mat4::look_at_rh(eye, centre, pick_up(-dir));
            Some(
                Mat4::orthographic_rh(-radius, radius, -radius, radius, radius * 0.5, radius * 3.5)
                    * view,
            )
        }
    }
}

fn pick_up(forward: Vec3) -> Vec3 {
    let f = forward.normalize_or_zero();
    if f.dot(Vec3::Y).abs() > 0.95 {
        Vec3::Z
    } else {
        Vec3::Y
    }
}

/// A shadow-map layer is cleared only every this many redraws.
///
/// Clearing a 1024² depth layer costs lavapipe about 0.9 ms, a third of
/// redrawing it. Instead each redraw writes its depths into a slice of
/// [0, 1] nearer than the one before: redraw k of a cycle maps the light's
/// depth range onto [1 - (k+1)/N, 1 - k/N]. Whatever earlier redraws left
/// in the layer then lies beyond everything this one draws, so the depth
/// test passes over it and the lookup, which compares depths of the same
/// slice, reads it as empty, as it would read a cleared texel. Slice 0
/// clears the layer and starts the next cycle. A slice keeps 2^24 / N
/// float steps over the light's depth range: with N = 64 about 1.6 µm over
/// the sample face's 0.42 m bounding sphere.
pub const SHADOW_DEPTH_SLICES: u32 = 64;

/// The clip-space map onto depth slice `slice` (see [`SHADOW_DEPTH_SLICES`]):
/// z' = lo w + (hi - lo) z, so that z/w in [0, 1] lands in [lo, hi].
pub fn depth_slice(slice: u32) -> Mat4 {
    let n = SHADOW_DEPTH_SLICES as f32;
    let hi = 1.0 - (slice % SHADOW_DEPTH_SLICES) as f32 / n;
    let lo = hi - 1.0 / n;
    Mat4::from_cols(
        glam::Vec4::X,
        glam::Vec4::Y,
        glam::Vec4::new(0.0, 0.0, hi - lo, 0.0),
        glam::Vec4::new(0.0, 0.0, lo, 1.0),
    )
}

/// The normal offset of a shadow lookup, in shadow-map texels at the mesh:
/// receivers are moved this far along their normal before the depth
/// comparison, which keeps lit surfaces from shadowing themselves (acne).
/// It is also what lets the shadow caster depart from the mesh by up to a
/// texel ([`super::super::caster::DEFAULT_CASTER_ERROR_TEXELS`]) without
/// adding acne: keep it above the caster's bound.
pub const NORMAL_OFFSET_TEXELS: f32 = 1.5;

/// How far a face's shadows fall behind their casters, as a share of the
/// mesh's bounding radius: the relief that casts them (the nose on the
/// cheek, the brow on the eye socket, the jaw on the neck) is of the order
/// of a tenth of a head's size, whatever the face, since faces are alike in
/// proportion. A source of angular radius θ draws a penumbra of half-width
/// tan θ times that distance.
pub const SHADOW_DEPTH_SHARE: f32 = 0.1;

/// The spacing of a shadow lookup's PCF taps, in texels (at least 1: the
/// filter the frame asks for), for a source of `angular_radius` radians: the
/// taps spread over the penumbra a source that broad casts across a face's
/// relief ([`SHADOW_DEPTH_SHARE`] of the bounding `radius`), so a softbox's
/// shadows are soft and the sun's sharp. The tap count stays the
/// pipeline's (`pcf_radius`); with one tap (`pcf_radius` 0) there is
/// nothing to spread. The normal offset grows with the spacing (see
/// [`NORMAL_OFFSET_TEXELS`]): a wider filter reads depths further along a
/// sloped receiver.
pub fn shadow_spread(angular_radius: f32, radius: f32, size: u32, pcf_radius: u32) -> f32 {
    // NaN or at most 0: a point.
    if pcf_radius == 0 || angular_radius.is_nan() || angular_radius <= 0.0 {
        return 1.0;
    }
    let theta = angular_radius.min(std::f32::consts::FRAC_PI_2 * 0.99);
    let half_width = theta.tan() * SHADOW_DEPTH_SHARE * radius;
    (half_width / shadow_texel_world(radius, size) / pcf_radius as f32).max(1.0)
}

/// World size of one shadow-map texel at a mesh of bounding `radius`: every
/// map spans the bounding sphere (see [`shadow_from_world`]).
pub fn shadow_texel_world(radius: f32, size: u32) -> f32 {
    2.0 * radius / size.max(1) as f32
}
