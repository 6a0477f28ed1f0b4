//! The per-frame uniforms of the lighting passes, packed from the scene
//! and the frame's plan.

use bytemuck::Zeroable;

use crate::camera::Camera;
use crate::mesh::Bounds;
use crate::scene::{LightKind, Material, Scene, SpecularModel, MAX_LIGHTS};

use super::gpu_data::{pad3, LightUniform, PhongFrame, ShadowFrame};
use super::plan::{FramePlan, ShadowPlan};

/// What the lighting uniforms are packed for: the frame's camera, scene
/// and plan, its PCF radius and the shadow maps' size.
#[derive(Clone, Copy)]
pub(crate) struct FrameUniforms<'a> {
    pub camera: &'a Camera,
    pub scene: &'a Scene,
    pub plan: &'a FramePlan,
    pub pcf_radius: u32,
    pub shadow_map_size: u32,
}

impl FrameUniforms<'_> {
    /// The lighting pass's uniforms for a mesh of `bounds` in `material`
    /// with the scene ambient `ambient`. The exposure 2^-n of the doubling
    /// passes, times `gain` (the detail texture's scale), is folded into
    /// the ambient and the lights' colours (scaling by a power of two is
    /// exact). `sh`: the spherical-harmonic ambient, times A_m too.
    /// `slots`: the lights drawn (scene indices); `ambient_of`: the lights
    /// whose ambient is added to `ambient`.
    #[allow(clippy::too_many_arguments)]
    pub fn phong(
        &self,
        bounds: Bounds,
        material: &Material,
        ambient: [f32; 3],
        sh: Option<&[[f32; 3]; 9]>,
        gain: f32,
        slots: &[usize],
        ambient_of: &[usize],
    ) -> PhongFrame {
        let (camera, scene, plan) = (self.camera, self.scene, self.plan);
        let depth = camera.depth_range_for(bounds.centre(), bounds.radius());
        let m = material;
        let exposure = plan.exposure(gain);
        let exposed = |a: [f32; 3], b: [f32; 3]| {
            [
                a[0] * b[0] * exposure,
                a[1] * b[1] * exposure,
                a[2] * b[2] * exposure,
            ]
        };
        let mut lights = [LightUniform::zeroed(); MAX_LIGHTS];
        for (slot, &i) in lights.iter_mut().zip(slots) {
            let light = &scene.lights[i];
            let position = match light.kind {
                LightKind::Point { position } => pad3(position, 1.0),
                LightKind::Directional { direction } => pad3(direction, 0.0),
            };
            let shadow = plan.shadows.iter().find(|s| s.light == i && s.used);
            // Fall-off x (d0/d)² + y: (d0², 0) with an attenuation distance, else (0, 1).
            let (x, y) = if light.attenuation_distance > 0.0 {
                (light.attenuation_distance.powi(2), 0.0)
            } else {
                (0.0, 1.0)
            };
            *slot = LightUniform {
                position,
                diffuse: pad3(exposed(light.diffuse, m.diffuse), x),
                specular: pad3(exposed(light.specular, m.specular), y),
                shadow_from_world: shadow
                    .map_or([[0.0; 4]; 4], |s| s.shadow_from_world.to_cols_array_2d()),
                shadow: match shadow {
                    Some(s) => [
                        s.layer as f32,
                        s.normal_offset,
                        self.pcf_radius as f32,
                        // The taps' spacing in shadow-map uv.
                        s.spread / self.shadow_map_size as f32,
                    ],
                    None => [-1.0, 0.0, 0.0, 0.0],
                },
            };
        }
        // A_m (scene ambient + the lights' ambient): constant over the mesh.
        let mut total_ambient = ambient;
        for &i in ambient_of {
            for (t, a) in total_ambient.iter_mut().zip(scene.lights[i].ambient) {
                *t += a;
            }
        }
        PhongFrame {
            clip_from_world: camera.clip_from_world(depth).to_cols_array_2d(),
            world_from_clip: camera.world_from_clip(depth).to_cols_array_2d(),
            eye: pad3(camera.centre().as_vec3().to_array(), m.shininess),
            // 0^s: the specular power where r.v <= 0.
            ambient: pad3(
                exposed(total_ambient, m.ambient),
                if m.shininess == 0.0 { 1.0 } else { 0.0 },
            ),
            lights,
            // GGX: α², f0; Burley: √α (see phong.wgsl's reflectance()).
            reflectance: [m.roughness * m.roughness, m.f0, m.roughness.sqrt(), 0.0],
            sh: match sh {
                Some(c) => c.map(|ci| pad3(exposed(ci, m.ambient), 0.0)),
                None => [[0.0; 4]; 9],
            },
            sh_specular: match sh {
                Some(c) => c.map(|ci| pad3(exposed(ci, m.specular), 0.0)),
                None => [[0.0; 4]; 9],
            },
            dfg: match (sh, m.specular_model) {
                (Some(_), SpecularModel::Ggx) => dfg_table(m.roughness),
                _ => [[0.0; 4]; 8],
            },
            untint: [gain, m.untinted_knee, 0.0, 0.0],
        }
    }

    /// The face's lighting uniforms: the scene's material and ambient, the
    /// lights the lighting pass draws (all but those kept in the static shade).
    pub fn face(&self, bounds: Bounds, detail_scale: f32) -> PhongFrame {
        let scene = self.scene;
        self.phong(
            bounds,
            &scene.material,
            scene.ambient,
            scene.sh_ambient.as_ref(),
            detail_scale,
            &self.plan.drawn_lights(),
            &self.plan.lights,
        )
    }

    /// The uniforms that draw the static shade: the kept lights alone, no
    /// ambient (see `plan::reuse`).
    pub fn kept(&self, bounds: Bounds, detail_scale: f32, kept: &[usize]) -> PhongFrame {
        let material = &self.scene.material;
        self.phong(bounds, material, [0.0; 3], None, detail_scale, kept, &[])
    }

    /// The eye highlights' uniforms: their own material, no ambient, and
    /// the face's clip transform (`face`), since both share one depth buffer.
    pub fn eyes(&self, bounds: Bounds, face: &PhongFrame) -> PhongFrame {
        let lights = &self.plan.lights;
        let eye_material = &super::eyes::EYE_MATERIAL;
        let eyes = self.phong(bounds, eye_material, [0.0; 3], None, 1.0, lights, lights);
        PhongFrame {
            clip_from_world: face.clip_from_world,
            ..eyes
        }
    }
}

/// Samples of the integral over directions (importance-sampled from the
/// lobe, a Hammersley set).
const DFG_SAMPLES: u32 = 512;

/// The GGX lobe's directional albedo, split as `f0 A + B` (Karis 2013's
/// split sum): for n.v = i / 15 (i = 0..16), `A = ∫ (1 − F_c) D V (n.l)` and
/// `B = ∫ F_c D V (n.l)` over the hemisphere, `F_c = (1 − v.h)^5`, with the
/// lighting pass's own D and height-correlated Smith V for GGX width
/// `alpha`. Packed two (A, B) pairs a vec4.
pub(crate) fn dfg_table(alpha: f32) -> [[f32; 4]; 8] {
    let a = f64::from(alpha.max(1e-3));
    let a2 = a * a;
    let mut pairs = [[0.0_f64; 2]; 16];
    for (i, pair) in pairs.iter_mut().enumerate() {
        let nv = (i as f64 / 15.0).max(1e-3);
        let v = [(1.0 - nv * nv).sqrt(), 0.0, nv];
        let (mut sum_a, mut sum_b) = (0.0, 0.0);
        for k in 0..DFG_SAMPLES {
            // Hammersley point (k / N, radical inverse of k).
            let u = (f64::from(k) + 0.5) / f64::from(DFG_SAMPLES);
            let w = f64::from(k.reverse_bits()) / 4_294_967_296.0;
            // A half vector distributed as D (n.h).
            let cos_h = ((1.0 - u) / (1.0 + (a2 - 1.0) * u)).sqrt();
            let sin_h = (1.0 - cos_h * cos_h).max(0.0).sqrt();
            let phi = 2.0 * std::f64::consts::PI * w;
            let h = [sin_h * phi.cos(), sin_h * phi.sin(), cos_h];
            let vh = v[0] * h[0] + v[2] * h[2];
            let nl = 2.0 * vh * h[2] - nv;
            if nl <= 0.0 || vh <= 0.0 {
                continue;
            }
            let vis = 0.5
                / (nl * (nv * nv * (1.0 - a2) + a2).sqrt()
                    + nv * (nl * nl * (1.0 - a2) + a2).sqrt());
            // D V (n.l) over the sample's density D (n.h) / (4 v.h).
            let g = vis * nl * 4.0 * vh / cos_h;
            let fc = (1.0 - vh).powi(5);
            sum_a += (1.0 - fc) * g;
            sum_b += fc * g;
        }
        let n = f64::from(DFG_SAMPLES);
        *pair = [sum_a / n, sum_b / n];
    }
    std::array::from_fn(|j| {
        let (p, q) = (pairs[2 * j], pairs[2 * j + 1]);
        [p[0] as f32, p[1] as f32, q[0] as f32, q[1] as f32]
    })
}

/// A shadow pass's uniforms: the light's clip transform.
pub(crate) fn shadow_frame(shadow: &ShadowPlan) -> ShadowFrame {
    ShadowFrame {
        clip_from_world: shadow.shadow_from_world.to_cols_array_2d(),
    }
}
