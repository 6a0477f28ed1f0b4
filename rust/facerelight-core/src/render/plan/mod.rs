//! The frame planner: which passes a frame runs, and why (section 5).
//!
//! Only what the scene needs: the fewest doubling passes that cover the
//! brightest texel times the brightest the lights can make the skin; no
//! shadow pass for a light that casts none, lights nothing of the mesh or
//! already has a valid map; no eye pass without eyes or specular light;
//! dark lights dropped.
//!
//! [`plan_frame`] is a pure function of what it is given ([`PlanInputs`]
//! and the renderer's [`ShadowCache`]): no GPU is needed to plan, and
//! `Renderer::plan` and `Renderer::render` both call it, so a plan made
//! with the camera is what the frame runs.

mod reuse;
mod rules;

pub use reuse::{static_shade_bytes, ReusePlan, ShadeCache, ViewKey, STATIC_SHADE_BYTES_PER_PIXEL};
pub use rules::*;

use glam::Mat4;

use crate::camera::Camera;
use crate::error::Error;
use crate::mesh::Bounds;
use crate::scene::{DiffuseModel, Light, LightKind, Scene, SpecularModel, MAX_LIGHTS};

use super::eyes::EYE_SPECULAR;
use super::options::{
    DetailFormat, FrameOptions, Lighting, Shading, TargetFormat, MAX_DOUBLING_PASSES,
};
use super::passes::phong::SCREEN_INTER_STAGE_VARIABLES;

/// Why a pass runs or is skipped, for `plan()` and `--explain`.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPass {
    pub pass: String,
    pub runs: bool,
    pub reason: String,
}

/// One shadow map the frame reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowPlan {
    /// Index of the light in the scene.
    pub light: usize,
    /// Layer of the shadow-map array.
    pub layer: u32,
    /// False when the map from an earlier frame is still valid.
    pub redraw: bool,
    /// The depth slice the map is (or was) drawn in; 0 clears the layer.
    pub slice: u32,
    pub shadow_from_world: Mat4,
    /// Normal offset in world units ([`NORMAL_OFFSET_TEXELS`] at the mesh,
    /// times `spread`).
    pub normal_offset: f32,
    /// The PCF taps' spacing in texels (1, or wider for a broad source:
    /// [`rules::shadow_spread`]).
    pub spread: f32,
    /// False for a map drawn only because every pass was forced on: the
    /// light does not read it.
    pub used: bool,
}

/// What a frame will do.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePlan {
    pub doubling_passes: u32,
    /// Per-pixel lighting deferred: a surface pass, then each covered pixel lit once.
    pub deferred: bool,
    /// Lit per vertex (asked, or picked by [`Lighting::Auto`]).
    pub per_vertex: bool,
    /// Indices of the lights drawn (the others add nothing).
    pub lights: Vec<usize>,
    pub shadows: Vec<ShadowPlan>,
    pub eyes: bool,
    /// Lights taken from the sum kept since an earlier frame (see [`reuse`]).
    pub reuse: Option<ReusePlan>,
    pub passes: Vec<PlannedPass>,
}

impl FramePlan {
    /// A human-readable list of the passes.
    pub fn explain(&self) -> String {
        self.passes
            .iter()
            .map(|p| {
                format!(
                    "{} {:<14} {}",
                    if p.runs { "run " } else { "skip" },
                    p.pass,
                    p.reason
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn push(&mut self, pass: String, runs: bool, reason: String) {
        self.passes.push(PlannedPass { pass, runs, reason });
    }

    /// The lights the frame's lighting pass draws: all of [`FramePlan::lights`]
    /// but those read from the static shade.
    pub fn drawn_lights(&self) -> Vec<usize> {
        match &self.reuse {
            Some(r) => self
                .lights
                .iter()
                .copied()
                .filter(|i| !r.kept.contains(i))
                .collect(),
            None => self.lights.clone(),
        }
    }

    /// The light gain of the frame's uniforms: 2^-n times the detail
    /// texture's scale (see `uniforms.rs`).
    pub fn exposure(&self, detail_scale: f32) -> f32 {
        (-(self.doubling_passes as f32)).exp2() * detail_scale
    }
}

/// [`Lighting::Auto`] lights per vertex at or below this many pixels a
/// triangle (the planner's [`pixels_per_triangle`]): every covered pixel
/// then holds five or more front-facing triangles, about two and a half
/// vertices, so the vertices sample the shading more finely than the
/// pixels do and interpolating between them loses nothing the pixel grid
/// keeps, whatever the lobe. Measured on the sample
/// (`benches/results/per_vertex.md`): per-pixel lighting comes no closer to
/// a 4x4-supersampled frame than per-vertex there (0.13 dB at most, the
/// sharpest lobe included), while above one pixel a triangle it gains
/// 0.5 to 1 dB.
pub const PER_VERTEX_PIXELS_PER_TRIANGLE: f32 = 0.2;

/// Where the frame is lit: as asked, or for [`Lighting::Auto`] per vertex
/// at or below [`PER_VERTEX_PIXELS_PER_TRIANGLE`].
pub fn frame_lighting(inputs: &PlanInputs<'_>) -> Lighting {
    match inputs.options.lighting {
        Lighting::Auto if frame_pixels_per_triangle(inputs) <= PER_VERTEX_PIXELS_PER_TRIANGLE => {
            Lighting::PerVertex
        }
        Lighting::Auto => Lighting::PerPixel,
        asked => asked,
    }
}

/// Where a pass's entry sits in [`FramePlan::passes`]: the order the frame
/// runs them.
fn pass_rank(name: &str) -> u32 {
    match name.split(' ').next().unwrap_or("") {
        "light" => 0,
        "shadow" => 1,
        "static" => 2,
        "surface" => 3,
        "lighting" => 4,
        "eyes" => 5,
        _ => 6,
    }
}

/// What the planner needs of a mesh (see `GpuMesh::facts`).
#[derive(Debug, Clone, Copy)]
pub struct MeshFacts<'a> {
    /// Unique per upload: a shadow map stays valid while it and the light stay.
    pub id: u64,
    pub bounds: Bounds,
    pub triangle_count: usize,
    /// A subset of (position, normal), to tell which lights reach the mesh
    /// (empty: every light does).
    pub samples: &'a [([f32; 3], [f32; 3])],
    /// Triangles the shadow maps draw (the shadow caster).
    pub caster_triangles: usize,
    /// The caster's largest departure from the mesh, in the mesh's units.
    pub caster_error_world: f32,
}

/// What the planner needs of a detail texture (see `DetailTexture::facts`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetailFacts {
    pub format: DetailFormat,
    /// The power of two the stored multipliers are divided by.
    pub scale: f32,
    /// The largest multiplier in the texture.
    pub max_value: f32,
    /// An occlusion texture came with it (see [`crate::occlusion`]).
    pub occlusion: bool,
    /// Unique to the upload (0: none given): the static shade of a material
    /// with `untinted_specular` holds the specular divided by this texture.
    pub id: u64,
}

/// Everything a frame's plan depends on, apart from the shadow maps
/// already drawn.
#[derive(Debug, Clone, Copy)]
pub struct PlanInputs<'a> {
    pub mesh: MeshFacts<'a>,
    pub detail: Option<DetailFacts>,
    /// The face has eye highlights to draw.
    pub has_eyes: bool,
    /// Without a camera the mesh is taken to fill the image.
    pub camera: Option<&'a Camera>,
    pub scene: &'a Scene,
    pub options: &'a FrameOptions,
    pub target: TargetFormat,
    /// The image's width and height in pixels.
    pub image_size: (u32, u32),
    /// Texels per side of each shadow map.
    pub shadow_map_size: u32,
    /// The adapter's `max_inter_stage_shader_variables`: deferred lighting
    /// needs [`SCREEN_INTER_STAGE_VARIABLES`].
    pub inter_stage_variables: u32,
}

/// What each shadow-map layer holds, so that a map still valid is not
/// drawn again: the mesh and light it was drawn for, and its depth slice.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadowCache {
    /// (mesh id, light key) per layer.
    keys: [Option<(u64, [u32; 4])>; MAX_LIGHTS],
    /// The depth slice each layer was last drawn in (see [`depth_slice`]).
    slices: [u32; MAX_LIGHTS],
}

impl Default for ShadowCache {
    fn default() -> Self {
        Self {
            keys: [None; MAX_LIGHTS],
            // The first draw of each layer takes slice 0, which clears it.
            slices: [SHADOW_DEPTH_SLICES - 1; MAX_LIGHTS],
        }
    }
}

impl ShadowCache {
    /// Empty: every layer is drawn (and cleared) on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records the maps `plan` drew or kept for the mesh `mesh_id` in
    /// `scene`, once the frame is submitted.
    pub fn record(&mut self, mesh_id: u64, scene: &Scene, plan: &FramePlan) {
        for s in &plan.shadows {
            self.keys[s.layer as usize] = Some((mesh_id, light_key(&scene.lights[s.light])));
            self.slices[s.layer as usize] = s.slice;
        }
    }

    /// Whether `layer` holds the map of `light` on the mesh `mesh_id`.
    fn holds(&self, layer: u32, mesh_id: u64, light: &Light) -> bool {
        self.keys[layer as usize] == Some((mesh_id, light_key(light)))
    }
}

fn light_key(light: &Light) -> [u32; 4] {
    let (xyz, w) = match light.kind {
        LightKind::Point { position } => (position, 1u32),
        LightKind::Directional { direction } => (direction, 0u32),
    };
    [xyz[0].to_bits(), xyz[1].to_bits(), xyz[2].to_bits(), w]
}

/// What a shadow pass draws of the mesh, for reasons.
fn caster_summary(mesh: &MeshFacts<'_>) -> String {
    if mesh.caster_triangles == mesh.triangle_count && mesh.caster_error_world == 0.0 {
        format!("the mesh's {} triangles", mesh.caster_triangles)
    } else {
        format!(
            "a caster of {} of its {} triangles (within {:.3} of the mesh)",
            mesh.caster_triangles, mesh.triangle_count, mesh.caster_error_world
        )
    }
}

/// Which passes a frame runs, and why. Checks the scene and the options.
/// Nothing is taken from an earlier frame's lights (see [`plan_frame_reusing`]).
pub fn plan_frame(inputs: &PlanInputs<'_>, cache: &ShadowCache) -> Result<FramePlan, Error> {
    plan_frame_reusing(inputs, cache, &ShadeCache::new())
}

/// [`plan_frame`] given what the renderer kept of earlier frames: the
/// shadow maps and the static shade (see [`reuse`]).
pub fn plan_frame_reusing(
    inputs: &PlanInputs<'_>,
    cache: &ShadowCache,
    shade: &ShadeCache,
) -> Result<FramePlan, Error> {
    let (scene, options) = (inputs.scene, inputs.options);
    scene.validate()?;
    options.validate()?;
    let force = options.force_all_passes;
    let mut plan = FramePlan {
        doubling_passes: 0,
        deferred: false,
        per_vertex: frame_lighting(inputs) == Lighting::PerVertex,
        lights: Vec::new(),
        shadows: Vec::new(),
        eyes: false,
        reuse: None,
        passes: Vec::new(),
    };
    for (i, light) in scene.lights.iter().enumerate() {
        if light.is_dark() && !force {
            plan.push(format!("light {i}"), false, "zero power: dropped".into());
        } else {
            plan.lights.push(i);
        }
    }
    plan_eyes(inputs, &mut plan);
    plan_doubling(inputs, &mut plan);
    let decision = reuse::plan_reuse(inputs, shade, &plan, |kept| {
        let shadowed = options.shadows && kept.iter().any(|&i| scene.lights[i].casts_shadow);
        lit_deferred(inputs, kept.len(), shadowed)
    });
    plan.reuse = decision.reuse;
    let runs = plan.reuse.as_ref().is_some_and(|r| r.rebuild);
    plan.push("static shade".into(), runs, decision.reason);
    if options.shadows {
        plan_shadows(inputs, cache, &mut plan);
    }
    plan_shading(inputs, &mut plan);
    plan.passes.sort_by_key(|p| pass_rank(&p.pass));
    Ok(plan)
}

/// One shadow map per light that casts a shadow onto the mesh, drawn
/// again only where the cached one is not valid.
fn plan_shadows(inputs: &PlanInputs<'_>, cache: &ShadowCache, plan: &mut FramePlan) {
    let mesh = &inputs.mesh;
    let force = inputs.options.force_all_passes;
    let map_size = inputs.shadow_map_size;
    let (centre, radius) = (mesh.bounds.centre(), mesh.bounds.radius());
    let mut layer = 0u32;
    // Lights read from the static shade: their maps are not read this frame.
    let kept: Vec<usize> = match &plan.reuse {
        Some(r) if !r.rebuild => r.kept.clone(),
        _ => Vec::new(),
    };
    for i in plan.lights.clone() {
        let light = &inputs.scene.lights[i];
        let name = format!("shadow {i}");
        let used = light.casts_shadow;
        if !light.casts_shadow && !force {
            plan.push(name, false, "the light casts no shadow".into());
            continue;
        }
        let reaches = mesh.samples.is_empty() || lights_mesh(light, mesh.samples);
        if !reaches && !force {
            plan.push(name, false, "the light faces away from the mesh".into());
            continue;
        }
        let Some(m) = shadow_from_world(light, centre, radius) else {
            plan.push(name, false, "the light is inside the mesh's bounds".into());
            continue;
        };
        if kept.contains(&i) {
            // The layer stays the light's, so its map is still there when
            // the light moves again.
            plan.push(
                name,
                false,
                format!("layer {layer} not read: the light's shade is kept"),
            );
            layer += 1;
            continue;
        }
        // Without reuse a frame depends on its inputs alone: its maps are
        // drawn into a cleared layer (slice 0), the map a fresh renderer
        // draws, and a kept map counts only if it was drawn so.
        let reuse = inputs.options.reuse_lights;
        let drawn = cache.slices[layer as usize];
        let redraw = force || !cache.holds(layer, mesh.id, light) || (!reuse && drawn != 0);
        let slice = match (redraw, reuse) {
            (false, _) => drawn,
            (true, true) => (drawn + 1) % SHADOW_DEPTH_SLICES,
            (true, false) => 0,
        };
        let pcf_radius = inputs.options.pcf_radius;
        let spread = if inputs.options.soft_shadows {
            rules::shadow_spread(light.angular_radius, radius, map_size, pcf_radius)
        } else {
            1.0
        };
        let soft = if spread > 1.0 {
            format!(
                "; filter taps {spread:.1} texels apart for a source {:.1}° across",
                2.0 * light.angular_radius.to_degrees()
            )
        } else {
            String::new()
        };
        let reason = if redraw {
            format!(
                "depth from the light into layer {layer} ({map_size}² texels, depth slice \
                 {slice} of {SHADOW_DEPTH_SLICES}{}) of {}{soft}",
                if slice == 0 { ", cleared" } else { "" },
                caster_summary(mesh)
            )
        } else {
            format!("layer {layer} still valid: mesh and light unchanged{soft}")
        };
        plan.push(name, redraw, reason);
        plan.shadows.push(ShadowPlan {
            light: i,
            layer,
            redraw,
            slice,
            shadow_from_world: depth_slice(slice) * m,
            normal_offset: NORMAL_OFFSET_TEXELS * shadow_texel_world(radius, map_size) * spread,
            spread,
            used,
        });
        layer += 1;
    }
}

/// The planner's estimate of the pixels each triangle of the mesh covers.
fn frame_pixels_per_triangle(inputs: &PlanInputs<'_>) -> f32 {
    let mesh = &inputs.mesh;
    let (width, height) = inputs.image_size;
    pixels_per_triangle(
        mesh.triangle_count,
        mesh.bounds.centre(),
        mesh.bounds.radius(),
        inputs.camera,
        (width * height) as f32,
    )
}

/// Whether per-pixel lighting of `lights` lights (`shadowed`: some with
/// shadow maps) is deferred: as asked, or where [`deferred_pays`].
fn lit_deferred(inputs: &PlanInputs<'_>, lights: usize, shadowed: bool) -> bool {
    let options = inputs.options;
    frame_lighting(inputs) == Lighting::PerPixel
        && inputs.inter_stage_variables >= SCREEN_INTER_STAGE_VARIABLES
        && match options.shading {
            Shading::Forward => false,
            Shading::Deferred => true,
            Shading::Auto => deferred_pays(lights, shadowed, frame_pixels_per_triangle(inputs)),
        }
}

/// Forward or deferred lighting: the surface pass, then the lighting pass.
fn plan_shading(inputs: &PlanInputs<'_>, plan: &mut FramePlan) {
    let options = inputs.options;
    let drawn = plan.drawn_lights();
    let lights = drawn.len();
    let shadowed = plan
        .shadows
        .iter()
        .any(|s| s.used && drawn.contains(&s.light));
    let pixels_per_triangle = frame_pixels_per_triangle(inputs);
    let varyings = inputs.inter_stage_variables;
    let deferrable = varyings >= SCREEN_INTER_STAGE_VARIABLES;
    let deferred = lit_deferred(inputs, lights, shadowed);
    plan.deferred = deferred;
    let lighting = frame_lighting(inputs);
    let surface = match (deferred, lighting, options.shading) {
        (false, Lighting::PerPixel, Shading::Deferred | Shading::Auto) if !deferrable => {
            format!(
                "forward lighting: the adapter passes {varyings} values between \
                 stages, deferred needs {SCREEN_INTER_STAGE_VARIABLES}"
            )
        }
        (true, _, Shading::Deferred) => "normal and uv per pixel: deferred as asked".into(),
        (true, _, _) if shadowed => format!(
            "normal and uv per pixel: {lights} light(s) with shadow maps, each \
             looked up once a pixel"
        ),
        (true, _, _) => format!(
            "normal and uv per pixel: {lights} light(s) on about {pixels_per_triangle:.0} \
             pixels a triangle cost more lit forward"
        ),
        (false, Lighting::PerVertex, _) => "per-vertex lighting is forward".into(),
        (_, Lighting::Auto, _) => unreachable!("frame_lighting resolves auto"),
        (false, _, Shading::Forward) => "forward lighting as asked".into(),
        (false, _, _) => format!(
            "{lights} unshadowed light(s) on about {pixels_per_triangle:.0} pixels a \
             triangle: forward lighting is cheaper"
        ),
    };
    plan.push("surface".into(), deferred, surface);
    let kept = plan.reuse.as_ref().map_or(0, |r| r.kept.len());
    let lighting = format!(
        "{}{} {}, {lights} light(s){}{}{}{}",
        if deferred { "deferred " } else { "" },
        match (lighting, options.lighting) {
            (Lighting::PerVertex, Lighting::Auto) => format!(
                "per-vertex (auto: about {pixels_per_triangle:.2} pixels a triangle <= \
                 {PER_VERTEX_PIXELS_PER_TRIANGLE}, the vertices finer than the pixels)"
            ),
            (Lighting::PerPixel, Lighting::Auto) => format!(
                "per-pixel (auto: about {pixels_per_triangle:.2} pixels a triangle > \
                 {PER_VERTEX_PIXELS_PER_TRIANGLE})"
            ),
            (Lighting::PerVertex, _) => "per-vertex".into(),
            _ => "per-pixel".into(),
        },
        match (
            inputs.scene.material.specular_model,
            inputs.scene.material.diffuse_model
        ) {
            (SpecularModel::Phong, DiffuseModel::Lambert) => "Phong",
            (SpecularModel::Ggx, DiffuseModel::Lambert) => "GGX + Lambert",
            (SpecularModel::Phong, DiffuseModel::Burley) => "Phong + Burley",
            (SpecularModel::Ggx, DiffuseModel::Burley) => "GGX + Burley",
        },
        match inputs.detail {
            Some(d) if d.format == DetailFormat::Rgba8 =>
                format!(" x detail texture (8-bit, x{})", d.scale),
            Some(_) => " x detail texture".into(),
            None => String::new(),
        },
        if plan.shadows.is_empty() {
            String::new()
        } else {
            format!(", {} shadowed", plan.shadows.len())
        },
        match (inputs.scene.sh_ambient.is_some(), inputs.detail) {
            (true, Some(d)) if d.occlusion =>
                ", SH ambient (9 coefficients) x occlusion along bent normals",
            (true, _) => ", SH ambient (9 coefficients)",
            (false, _) => "",
        },
        if kept > 0 {
            format!(" + the static shade of {kept} light(s)")
        } else {
            String::new()
        },
    );
    plan.push("lighting".into(), true, lighting);
}

/// The eye highlights: asked for, present, and lit by a specular light.
fn plan_eyes(inputs: &PlanInputs<'_>, plan: &mut FramePlan) {
    let options = inputs.options;
    let eye_light = plan
        .lights
        .iter()
        .any(|&i| inputs.scene.lights[i].specular.iter().any(|&v| v > 0.0));
    let eyes = options.eyes && inputs.has_eyes && (eye_light || options.force_all_passes);
    plan.eyes = eyes;
    let reason = if eyes {
        "two specular hemispheres, added"
    } else if !options.eyes {
        "not asked for"
    } else if !inputs.has_eyes {
        "no eyes set"
    } else {
        "no light has a specular part"
    };
    plan.push("eyes".into(), eyes, reason.into());
}

/// The fewest doubling passes that cover the brightest pixel the frame can
/// draw (none on float targets), or as many as asked.
fn plan_doubling(inputs: &PlanInputs<'_>, plan: &mut FramePlan) {
    let options = inputs.options;
    let float_target = inputs.target == TargetFormat::Rgba16Float;
    if let Some(n) = options.doubling_passes {
        plan.doubling_passes = n;
        plan.push("doubling".into(), n > 0, format!("{n} pass(es) as asked"));
        return;
    }
    if float_target {
        plan.push(
            "doubling".into(),
            false,
            "float target: nothing clamps before the end".into(),
        );
        return;
    }
    if !options.paper_doubling {
        plan.push(
            "doubling".into(),
            false,
            "none needed: light x detail is computed in float and clamps once, at the \
             8-bit write (the paper's passes rebuilt what its hardware clamped before the \
             texture)"
                .into(),
        );
        return;
    }
    let scene = inputs.scene;
    let detail_max = inputs.detail.map_or(1.0, |d| d.max_value);
    let bound = match inputs.camera {
        // The samples cost a few thousand evaluations of the models a light.
        Some(camera) => sampled_scene_bound(
            scene,
            &plan.lights,
            inputs.mesh.samples,
            camera.centre().as_vec3(),
        ),
        None => scene_bound(scene, &plan.lights),
    };
    let mut brightest = detail_max * bound;
    if plan.eyes {
        brightest += plan
            .lights
            .iter()
            .map(|&i| {
                scene.lights[i]
                    .specular
                    .iter()
                    .fold(0.0_f32, |m, &v| m.max(v))
                    * EYE_SPECULAR
            })
            .sum::<f32>();
    }
    let n = doubling_passes_for(brightest, MAX_DOUBLING_PASSES);
    plan.doubling_passes = n;
    plan.push(
        "doubling".into(),
        n > 0,
        format!(
            "{n} pass(es) as the paper's engine: brightest texel x light = {brightest:.3} <= 2^{n}"
        ),
    );
}
