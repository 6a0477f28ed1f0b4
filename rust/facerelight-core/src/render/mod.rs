//! The offscreen renderer: shadow maps, lighting, eye highlights and
//! doubling passes of a face, planned by [`plan::plan_frame`].
//!
//! One place per idea: the frame options and their checks in [`options`],
//! the planner in [`plan`], a face's GPU resources in [`resources`] and
//! [`eyes`], the per-frame uniforms in [`uniforms`], the target and its
//! readback queue in [`target`], each pass's pipeline and recording in
//! [`passes`], and acquisition's G-buffer in [`gbuffer`]. The renderer's
//! upload methods sit beside what they upload (`resources.rs`, `eyes.rs`)
//! and its readback methods beside the queue they read (`target.rs`).

pub mod caster;
pub mod eyes;
pub mod gbuffer;
pub mod gpu_data;
mod limits;
pub mod options;
pub mod passes;
pub mod plan;
pub mod readback;
pub mod resources;
pub mod target;
mod uniforms;

use std::sync::Arc;

use crate::camera::Camera;
use crate::error::{Error, InputError};
use crate::gpu::GpuContext;
use crate::mesh::Mesh;
use crate::scene::Scene;
use passes::doubling::DoublingPass;
use passes::eye_highlight::EyeHighlightPass;
use passes::phong::{PhongPass, PipelineKey, Shade, Stage};
use passes::shadow::ShadowPass;
use passes::static_shade::StaticShade;
use passes::surface::SurfacePass;
use passes::{texture_2d, uniform_buffer};
use plan::{plan_frame_reusing, FramePlan, PlanInputs, ShadeCache, ShadowCache};
use target::Target;
use uniforms::FrameUniforms;

pub use eyes::{GpuEyes, CORNEA_RADIUS_MM, EYE_SHININESS, EYE_SPECULAR, EYE_VERTICES};
pub use gbuffer::{check_gbuffer_size, GBuffer, GBufferRenderer, NO_TRIANGLE};
pub use limits::check_frame_size;
pub use options::{
    DetailFormat, FrameOptions, Lighting, Shading, ShadowOptions, TargetFormat,
    DEFAULT_SHADOW_MAP_SIZE, MAX_DOUBLING_PASSES, MAX_PCF_RADIUS,
};
pub use plan::{NORMAL_OFFSET_TEXELS, STATIC_SHADE_BYTES_PER_PIXEL};
pub use resources::{DetailTexture, GpuMesh};
pub use target::{Image, NativeImage, Take, MAX_QUEUED_READBACKS};

/// What a frame draws of one face: its mesh and, when it has them, its
/// detail texture and eye highlights. All three belong to the face, not
/// to the renderer: a renderer draws any face it is handed.
#[derive(Clone, Copy)]
pub struct Face<'a> {
    pub mesh: &'a GpuMesh,
    pub detail: Option<&'a DetailTexture>,
    pub eyes: Option<&'a GpuEyes>,
}

impl<'a> Face<'a> {
    /// A face of `mesh` alone.
    pub fn new(mesh: &'a GpuMesh) -> Self {
        Face {
            mesh,
            detail: None,
            eyes: None,
        }
    }
}

/// Renders meshes offscreen at a fixed size and format.
pub struct Renderer {
    ctx: Arc<GpuContext>,
    target: Target,
    phong: PhongPass,
    surface: SurfacePass,
    eye_highlight: EyeHighlightPass,
    doubling: DoublingPass,
    shadow: ShadowPass,
    /// What each shadow-map layer holds.
    shadow_cache: ShadowCache,
    /// What the static shade holds and what the last frame drew.
    shade_cache: ShadeCache,
    static_shade: StaticShade,
    /// The uniforms (and group 0) of the pass that draws the static shade.
    kept_uniform_buf: wgpu::Buffer,
    gbuffer: Option<GBufferRenderer>,
    /// The submissions of the last two frames, newest last.
    submissions: [Option<wgpu::SubmissionIndex>; 2],
    /// Bound of each uploaded mesh's shadow caster, in shadow-map texels.
    caster_error_texels: f32,
    sampler: wgpu::Sampler,
    no_detail: DetailTexture,
    /// A 1x1 texture bound where a face has no detail or occlusion texture.
    blank_view: wgpu::TextureView,
}

impl Renderer {
    pub fn new(
        ctx: Arc<GpuContext>,
        width: u32,
        height: u32,
        format: TargetFormat,
    ) -> Result<Self, Error> {
        Self::with_shadows(ctx, width, height, format, ShadowOptions::default())
    }

    /// A renderer whose shadow maps have `shadow_map_size`² texels.
    pub fn with_shadow_map_size(
        ctx: Arc<GpuContext>,
        width: u32,
        height: u32,
        format: TargetFormat,
        shadow_map_size: u32,
    ) -> Result<Self, Error> {
        let shadows = ShadowOptions {
            map_size: shadow_map_size,
            ..Default::default()
        };
        Self::with_shadows(ctx, width, height, format, shadows)
    }

    /// A renderer whose shadow maps are drawn as `shadows` says.
    pub fn with_shadows(
        ctx: Arc<GpuContext>,
        width: u32,
        height: u32,
        format: TargetFormat,
        shadows: ShadowOptions,
    ) -> Result<Self, Error> {
        let shadow_map_size = shadows.map_size;
        check_frame_size(&ctx, "size", width, height, format)?;
        limits::check_size(&ctx, "shadow_map_size", shadow_map_size, shadow_map_size)?;
        caster::check_error_texels(shadows.caster_error_texels)?;
        // Anything the checks above missed is a one-line error, not wgpu's text.
        let ctx2 = Arc::clone(&ctx);
        let renderer = ctx2.scoped("Renderer creation", move || {
            Self::create(ctx, width, height, format, shadows)
        })?;
        renderer.ctx.wait("pipeline creation")?;
        Ok(renderer)
    }

    fn create(
        ctx: Arc<GpuContext>,
        width: u32,
        height: u32,
        format: TargetFormat,
        shadows: ShadowOptions,
    ) -> Self {
        let device = &ctx.device;
        let phong = PhongPass::new(device, format.wgpu());
        let doubling = DoublingPass::new(device, format.wgpu());
        let shadow = ShadowPass::new(device, shadows.map_size);
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("Renderer::detail_sampler"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let blank = texture_2d(
            device,
            "Renderer::no_detail",
            1,
            1,
            wgpu::TextureFormat::Rgba16Float,
            wgpu::TextureUsages::TEXTURE_BINDING,
        )
        .create_view(&Default::default());
        let bind = |buf: &wgpu::Buffer| {
            phong.bind_group(
                device,
                buf,
                &blank,
                &sampler,
                &shadow.array_view,
                &shadow.sampler,
                &blank,
            )
        };
        let kept_uniform_buf =
            uniform_buffer::<gpu_data::PhongFrame>(device, "PhongPass::kept_uniform_buf");
        let no_detail = DetailTexture {
            bind_group: bind(&phong.uniform_buf),
            kept_bind_group: bind(&kept_uniform_buf),
            width: 1,
            height: 1,
            max_value: 1.0,
            format: DetailFormat::Rgba16Float,
            scale: 1.0,
            occlusion: false,
            id: 0,
        };
        let eye_highlight = EyeHighlightPass::new(device, bind);
        let target = Target::new(&ctx, width, height, format);
        Renderer {
            no_detail,
            blank_view: blank,
            eye_highlight,
            target,
            phong,
            surface: SurfacePass::default(),
            doubling,
            gbuffer: None,
            shadow,
            shadow_cache: ShadowCache::new(),
            shade_cache: ShadeCache::new(),
            static_shade: StaticShade::default(),
            kept_uniform_buf,
            submissions: [None, None],
            caster_error_texels: shadows.caster_error_texels,
            sampler,
            ctx,
        }
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }
    pub fn format(&self) -> TargetFormat {
        self.target.format
    }
    pub fn size(&self) -> (u32, u32) {
        (self.target.width, self.target.height)
    }
    pub fn shadow_map_size(&self) -> u32 {
        self.shadow.size
    }
    pub fn shadow_caster_error_texels(&self) -> f32 {
        self.caster_error_texels
    }
    /// What each shadow-map layer holds (what [`plan::plan_frame`] is given).
    pub fn shadow_cache(&self) -> &ShadowCache {
        &self.shadow_cache
    }

    /// Bytes of the static shade (see [`plan::ShadeCache`]): one RGBA32F
    /// texture of the frame's size once a frame kept lights, else 0.
    pub fn static_shade_bytes(&self) -> u64 {
        self.static_shade.bytes(self.size())
    }

    /// Frees the static shade; the next frames draw every light until it
    /// is drawn again.
    pub fn release_static_shade(&mut self) {
        self.static_shade.release();
        self.shade_cache.forget_texture();
    }

    fn check_camera(&self, camera: &Camera) -> Result<(), InputError> {
        camera.validate()?;
        let (width, height) = self.size();
        if (camera.width, camera.height) != (width, height) {
            return Err(InputError::new(
                "camera",
                format!(
                    "camera image is {}x{} but the renderer draws {width}x{height}; resize the \
                     camera first",
                    camera.width, camera.height
                ),
            ));
        }
        Ok(())
    }

    /// What [`plan_frame`] is given for a frame of `face` on this renderer.
    pub fn plan_inputs<'a>(
        &self,
        face: &Face<'a>,
        camera: Option<&'a Camera>,
        scene: &'a Scene,
        options: &'a FrameOptions,
    ) -> PlanInputs<'a> {
        PlanInputs {
            mesh: face.mesh.facts(),
            detail: face.detail.map(DetailTexture::facts),
            has_eyes: face.eyes.is_some(),
            camera,
            scene,
            options,
            target: self.target.format,
            image_size: self.size(),
            shadow_map_size: self.shadow.size,
            inter_stage_variables: self.ctx.device.limits().max_inter_stage_shader_variables,
        }
    }

    /// Which passes a frame of `scene` on `face` runs, and why.
    /// Without a camera the mesh is taken to fill the image.
    pub fn plan(
        &self,
        face: &Face<'_>,
        camera: Option<&Camera>,
        scene: &Scene,
        options: &FrameOptions,
    ) -> Result<FramePlan, Error> {
        plan_frame_reusing(
            &self.plan_inputs(face, camera, scene, options),
            &self.shadow_cache,
            &self.shade_cache,
        )
    }

    /// Draws one frame of `face` into the target (no readback) and returns
    /// its plan. Returns once the work is submitted; [`Renderer::finish`]
    /// or [`Renderer::read_back`] wait.
    pub fn render(
        &mut self,
        face: &Face<'_>,
        camera: &Camera,
        scene: &Scene,
        options: &FrameOptions,
    ) -> Result<FramePlan, Error> {
        self.check_camera(camera)?;
        if options.read_back && self.target.queued() >= MAX_QUEUED_READBACKS {
            return Err(InputError::new(
                "read_back",
                format!(
                    "{MAX_QUEUED_READBACKS} frames are queued for readback already; \
                     read them back (or drop them) before queueing another"
                ),
            )
            .into());
        }
        let plan = self.plan(face, Some(camera), scene, options)?;
        self.ctx.check_lost()?;
        let mesh = face.mesh;
        let eyes = face.eyes.filter(|_| plan.eyes);
        let (queue, device) = (&self.ctx.queue, &self.ctx.device);
        let uniforms = FrameUniforms {
            camera,
            scene,
            plan: &plan,
            pcf_radius: options.pcf_radius,
            shadow_map_size: self.shadow.size,
        };
        let detail_scale = face.detail.map_or(1.0, |d| d.scale);
        let frame = uniforms.face(mesh.bounds, detail_scale);
        queue.write_buffer(&self.phong.uniform_buf, 0, bytemuck::bytes_of(&frame));
        if let Some(eyes) = eyes {
            let eye_frame = uniforms.eyes(eyes.mesh.bounds, &frame);
            self.eye_highlight.write(queue, &eye_frame);
        }
        self.shadow.write(queue, &plan.shadows);
        let drawn = plan.drawn_lights();
        let shadowed = |lights: &[usize]| {
            plan.shadows
                .iter()
                .any(|s| s.used && lights.contains(&s.light))
        };
        let stage = |deferred: bool| match (plan.per_vertex, deferred) {
            (true, _) => Stage::PerVertex,
            (false, false) => Stage::Forward,
            (false, true) => Stage::Screen,
        };
        let reused = plan.reuse.is_some();
        let key = PipelineKey {
            stage: stage(plan.deferred),
            lights: drawn.len() as u32,
            shadowed: shadowed(&drawn),
            pcf_radius: options.pcf_radius,
            detail: face.detail.map(|d| d.format),
            additive: false,
            cull_back_faces: mesh.culls_back_faces(options.cull_back_faces),
            specular: scene.material.specular_model,
            diffuse: scene.material.diffuse_model,
            sh_ambient: scene.sh_ambient.is_some(),
            sh_occlusion: scene.sh_ambient.is_some() && face.detail.is_some_and(|d| d.occlusion),
            shade: if reused { Shade::Kept } else { Shade::Frame },
            untinted: face
                .detail
                .filter(|_| scene.material.untinted_specular)
                .map(|d| d.format),
        };
        // The highlights are lit by every light of the frame.
        let eye_key = eyes.map(|_| {
            EyeHighlightPass::key(PipelineKey {
                lights: plan.lights.len() as u32,
                shadowed: shadowed(&plan.lights),
                ..key
            })
        });
        // The static shade drawn anew: the kept lights alone, no ambient,
        // not multiplied by the detail (an untinted specular still divided
        // by it), into the float texture.
        let rebuild = plan.reuse.as_ref().filter(|r| r.rebuild);
        let keep_pipelines = rebuild.map(|r| {
            let kept_frame = uniforms.kept(mesh.bounds, detail_scale, &r.kept);
            queue.write_buffer(&self.kept_uniform_buf, 0, bytemuck::bytes_of(&kept_frame));
            let keep_key = PipelineKey {
                stage: stage(r.deferred),
                lights: r.kept.len() as u32,
                shadowed: shadowed(&r.kept),
                detail: None,
                sh_ambient: false,
                sh_occlusion: false,
                shade: Shade::Keep,
                ..key
            };
            self.phong
                .frame_pipelines(device, keep_key, r.deferred, None)
        });
        let pipelines = self
            .phong
            .frame_pipelines(device, key, plan.deferred, eye_key);
        let size = (self.target.width, self.target.height);
        let any_deferred = plan.deferred || rebuild.is_some_and(|r| r.deferred);
        if any_deferred {
            let layout = &self.phong.surface_bind_group_layout;
            self.surface
                .ensure(device, layout, size, &self.target.depth_view);
        }
        if reused {
            let layout = &self.phong.kept_bind_group_layout;
            self.static_shade.ensure(device, layout, size);
            if plan.deferred {
                if let Some(surface) = self.surface.view() {
                    let layout = &self.phong.surface_kept_bind_group_layout;
                    self.static_shade.ensure_screen(
                        device,
                        layout,
                        surface,
                        &self.target.depth_view,
                    );
                }
            }
        }
        let detail = face.detail.unwrap_or(&self.no_detail);
        let bind_group = &detail.bind_group;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("Renderer::frame"),
        });
        self.shadow
            .record(&mut encoder, &plan.shadows, &mesh.caster);
        let depth = &self.target.depth_view;
        if let (Some(r), Some(keep), Some(view)) =
            (rebuild, &keep_pipelines, self.static_shade.view())
        {
            if let Some(surface_pipeline) = &keep.surface {
                let group = &detail.kept_bind_group;
                self.surface
                    .record(&mut encoder, surface_pipeline, group, mesh, depth);
            }
            let group1 = self.surface.bind_group().filter(|_| r.deferred);
            // Dropped at once: the pass ends before the frame's lighting.
            let _ = self.phong.record_lighting(
                &mut encoder,
                view,
                depth,
                &keep.face,
                &detail.kept_bind_group,
                mesh,
                r.deferred,
                group1,
            );
        }
        if let Some(surface_pipeline) = &pipelines.surface {
            self.surface
                .record(&mut encoder, surface_pipeline, bind_group, mesh, depth);
        }
        {
            let group1 = match (reused, plan.deferred) {
                (true, deferred) => self.static_shade.bind_group(deferred),
                (false, true) => self.surface.bind_group(),
                (false, false) => None,
            };
            let mut pass = self.phong.record_lighting(
                &mut encoder,
                &self.target.color_view,
                depth,
                &pipelines.face,
                bind_group,
                mesh,
                plan.deferred,
                group1,
            );
            if let (Some(eye_pipeline), Some(eyes)) = (&pipelines.eyes, eyes) {
                self.eye_highlight.record(&mut pass, eye_pipeline, eyes);
            }
            self.doubling.record(&mut pass, plan.doubling_passes);
        }
        let staging = options
            .read_back
            .then(|| self.target.record_copy(device, &mut encoder));
        let submission = queue.submit([encoder.finish()]);
        if let Some(i) = staging {
            self.target.queue(i, submission.clone());
        }
        self.submissions = [self.submissions[1].take(), Some(submission)];
        self.shadow_cache.record(mesh.id(), scene, &plan);
        let inputs = self.plan_inputs(face, Some(camera), scene, options);
        self.shade_cache.record(&inputs, &plan);
        Ok(plan)
    }

    /// [`GBufferRenderer::render`] on this renderer's context (the
    /// G-buffer pipeline is made on first use).
    pub fn gbuffer(&mut self, mesh: &Mesh, camera: &Camera) -> Result<GBuffer, Error> {
        let ctx = &self.ctx;
        self.gbuffer
            .get_or_insert_with(|| GBufferRenderer::new(Arc::clone(ctx)))
            .render(mesh, camera)
    }
}
