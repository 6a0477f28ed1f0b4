//! The lighting pass: Phong (section 4) times the detail texture (section 3),
//! pre-scaled by 2^-n for the doubling passes that follow.

use std::collections::HashMap;
use std::mem::size_of;

use super::{
    begin_cleared_pass, depth_state, draw_mesh, shader, texture_entry, uniform_buffer,
    uniform_entry,
};
use crate::render::gpu_data::{PhongFrame, Vertex};
use crate::render::resources::GpuMesh;
use crate::render::DetailFormat;
use crate::scene::{DiffuseModel, SpecularModel};

/// Which entry points of `phong.wgsl` a pipeline runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Per-pixel lighting as the mesh is rasterized.
    Forward,
    /// Per-vertex lighting (Gouraud).
    PerVertex,
    /// Deferred lighting's first pass: normal and uv per pixel.
    Surface,
    /// Deferred lighting's second pass: one triangle over the target.
    Screen,
}

/// The format of the deferred surface target: the normal's f32 bits and
/// the uv as two 16-bit fixed-point values, stored exactly.
pub const SURFACE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Uint;

/// Inter-stage variables of the deferred lighting pass (`ScreenOut` in
/// `phong.wgsl`): the ray, the depth axis, the eye and 3 per light.
pub const SCREEN_INTER_STAGE_VARIABLES: u32 = 4 + 3 * crate::scene::MAX_LIGHTS as u32;

/// What a lighting pipeline does with the static shade (the summed light
/// of the lights kept between frames, see `plan::reuse`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Shade {
    /// The frame's colour, every light drawn.
    #[default]
    Frame,
    /// Draws the kept lights' shade (no ambient, no detail) into the
    /// static-shade texture ([`STATIC_SHADE_FORMAT`]).
    Keep,
    /// The frame's colour with the static shade added before the detail.
    Kept,
}

/// The static shade's format: sums of lights kept in f32.
pub const STATIC_SHADE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

/// What a lighting pipeline is specialised to (WGSL override constants).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PipelineKey {
    pub stage: Stage,
    pub lights: u32,
    pub shadowed: bool,
    pub pcf_radius: u32,
    /// A detail texture (of this format) modulates the colour.
    pub detail: Option<DetailFormat>,
    /// The eye-highlight variant: added on top, depth not written.
    pub additive: bool,
    /// Cull back faces: only for meshes whose winding agrees with their
    /// normals, so nothing visible is lost (and hidden surfaces are not shaded).
    pub cull_back_faces: bool,
    /// The reflectance models (SPECULAR_GGX, DIFFUSE_BURLEY).
    pub specular: SpecularModel,
    pub diffuse: DiffuseModel,
    /// A spherical-harmonic ambient is added (SH_AMBIENT).
    pub sh_ambient: bool,
    /// ... weighted by the face's occlusion texture (SH_OCCLUSION).
    pub sh_occlusion: bool,
    /// Written to or read from the static shade, or neither.
    pub shade: Shade,
    /// The specular terms are divided by the detail texture (of this
    /// format), which then multiplies the colour: the detail tints the
    /// diffuse terms only (UNTINTED_SPECULAR; `Material::untinted_specular`).
    /// Set without `detail` where the detail is applied later (the static
    /// shade).
    pub untinted: Option<DetailFormat>,
}

pub struct PhongPass {
    module: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    /// Group 0 and the deferred surface (group 1).
    screen_layout: wgpu::PipelineLayout,
    pub surface_bind_group_layout: wgpu::BindGroupLayout,
    /// Group 0 and the static shade (group 1, binding 2).
    kept_layout: wgpu::PipelineLayout,
    pub kept_bind_group_layout: wgpu::BindGroupLayout,
    /// Group 0 and the deferred surface with the static shade (group 1).
    screen_kept_layout: wgpu::PipelineLayout,
    pub surface_kept_bind_group_layout: wgpu::BindGroupLayout,
    target: wgpu::TextureFormat,
    pipelines: HashMap<PipelineKey, wgpu::RenderPipeline>,
    pub bind_group_layout: wgpu::BindGroupLayout,
    pub uniform_buf: wgpu::Buffer,
}

/// `dst + src`: the cornea's reflection over the rest of the eye (section 5).
const ADDITIVE_BLEND: wgpu::BlendState = wgpu::BlendState {
    color: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::One,
        dst_factor: wgpu::BlendFactor::One,
        operation: wgpu::BlendOperation::Add,
    },
    alpha: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::Zero,
        dst_factor: wgpu::BlendFactor::One,
        operation: wgpu::BlendOperation::Add,
    },
};

pub const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 3] =
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];

impl PhongPass {
    pub fn new(device: &wgpu::Device, target: wgpu::TextureFormat) -> Self {
        let module = shader(
            device,
            "PhongPass::shader",
            include_str!("../../../shaders/phong.wgsl"),
        );
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("PhongPass::bind_group_layout"),
            entries: &[
                uniform_entry(0, wgpu::ShaderStages::VERTEX_FRAGMENT),
                texture_entry(
                    1,
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    wgpu::TextureSampleType::Float { filterable: true },
                    wgpu::TextureViewDimension::D2,
                ),
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    // Per-vertex lighting reads the occlusion texture.
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
                texture_entry(
                    5,
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    wgpu::TextureSampleType::Float { filterable: true },
                    wgpu::TextureViewDimension::D2,
                ),
                texture_entry(
                    3,
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    wgpu::TextureSampleType::Depth,
                    wgpu::TextureViewDimension::D2Array,
                ),
                wgpu::BindGroupLayoutEntry {
                    binding: 4,
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Comparison),
                    count: None,
                },
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("PhongPass::pipeline_layout"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        let surface_entries = [
            texture_entry(
                0,
                wgpu::ShaderStages::FRAGMENT,
                wgpu::TextureSampleType::Uint,
                wgpu::TextureViewDimension::D2,
            ),
            texture_entry(
                1,
                wgpu::ShaderStages::FRAGMENT,
                wgpu::TextureSampleType::Depth,
                wgpu::TextureViewDimension::D2,
            ),
        ];
        let kept_entry = texture_entry(
            2,
            wgpu::ShaderStages::FRAGMENT,
            wgpu::TextureSampleType::Float { filterable: false },
            wgpu::TextureViewDimension::D2,
        );
        let group_layout = |label: &'static str, entries: &[wgpu::BindGroupLayoutEntry]| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries,
            })
        };
        let surface_bind_group_layout =
            group_layout("PhongPass::surface_bind_group_layout", &surface_entries);
        let kept_bind_group_layout =
            group_layout("PhongPass::kept_bind_group_layout", &[kept_entry]);
        let surface_kept_bind_group_layout = group_layout(
            "PhongPass::surface_kept_bind_group_layout",
            &[surface_entries[0], surface_entries[1], kept_entry],
        );
        let pipeline_layout = |label: &'static str, group1: &wgpu::BindGroupLayout| {
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &[Some(&bind_group_layout), Some(group1)],
                immediate_size: 0,
            })
        };
        let screen_layout = pipeline_layout(
            "PhongPass::screen_pipeline_layout",
            &surface_bind_group_layout,
        );
        let kept_layout =
            pipeline_layout("PhongPass::kept_pipeline_layout", &kept_bind_group_layout);
        let screen_kept_layout = pipeline_layout(
            "PhongPass::screen_kept_pipeline_layout",
            &surface_kept_bind_group_layout,
        );
        let uniform_buf = uniform_buffer::<PhongFrame>(device, "PhongPass::uniform_buf");
        PhongPass {
            module,
            layout,
            screen_layout,
            surface_bind_group_layout,
            kept_layout,
            kept_bind_group_layout,
            screen_kept_layout,
            surface_kept_bind_group_layout,
            target,
            pipelines: HashMap::new(),
            bind_group_layout,
            uniform_buf,
        }
    }

    /// The pipeline for `key`, made the first time it is asked for.
    pub fn pipeline(&mut self, device: &wgpu::Device, key: PipelineKey) -> wgpu::RenderPipeline {
        if let Some(p) = self.pipelines.get(&key) {
            return p.clone();
        }
        let constants = [
            ("LIGHT_COUNT", f64::from(key.lights)),
            ("SHADOWED", if key.shadowed { 1.0 } else { 0.0 }),
            ("PCF_RADIUS", f64::from(key.pcf_radius)),
            ("DETAIL", if key.detail.is_some() { 1.0 } else { 0.0 }),
            (
                "DETAIL_SQUARED",
                if key.detail.or(key.untinted) == Some(DetailFormat::Rgba8) {
                    1.0
                } else {
                    0.0
                },
            ),
            (
                "SPECULAR_GGX",
                if key.specular == SpecularModel::Ggx {
                    1.0
                } else {
                    0.0
                },
            ),
            (
                "DIFFUSE_BURLEY",
                if key.diffuse == DiffuseModel::Burley {
                    1.0
                } else {
                    0.0
                },
            ),
            ("SH_AMBIENT", if key.sh_ambient { 1.0 } else { 0.0 }),
            ("SH_OCCLUSION", if key.sh_occlusion { 1.0 } else { 0.0 }),
            (
                "UNTINTED_SPECULAR",
                if key.untinted.is_some() { 1.0 } else { 0.0 },
            ),
        ];
        let options = wgpu::PipelineCompilationOptions {
            constants: &constants,
            zero_initialize_workgroup_memory: false,
        };
        let kept = key.shade == Shade::Kept;
        let (vs, fs) = match (key.stage, kept) {
            (Stage::Forward, false) => ("vs_main", "fs_main"),
            (Stage::Forward, true) => ("vs_main", "fs_main_kept"),
            (Stage::PerVertex, false) => ("vs_vertex", "fs_vertex"),
            (Stage::PerVertex, true) => ("vs_vertex", "fs_vertex_kept"),
            (Stage::Surface, _) => ("vs_surface", "fs_surface"),
            (Stage::Screen, false) => ("vs_screen", "fs_screen"),
            (Stage::Screen, true) => ("vs_screen", "fs_screen_kept"),
        };
        let vertex_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &VERTEX_ATTRIBUTES,
        })];
        let (depth_write, depth_compare) = match key.stage {
            // Over the mesh's own depth: only where it is in front of the far plane.
            Stage::Screen => (false, wgpu::CompareFunction::Greater),
            _ if key.additive => (false, wgpu::CompareFunction::LessEqual),
            _ => (true, wgpu::CompareFunction::Less),
        };
        let format = match (key.stage, key.shade) {
            (Stage::Surface, _) => SURFACE_FORMAT,
            (_, Shade::Keep) => STATIC_SHADE_FORMAT,
            _ => self.target,
        };
        let layout = match (key.stage, kept) {
            (Stage::Surface, _) => &self.layout,
            (Stage::Screen, false) => &self.screen_layout,
            (Stage::Screen, true) => &self.screen_kept_layout,
            (_, true) => &self.kept_layout,
            (_, false) => &self.layout,
        };
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("PhongPass::pipeline"),
            layout: Some(layout),
            vertex: wgpu::VertexState {
                module: &self.module,
                entry_point: Some(vs),
                compilation_options: options.clone(),
                buffers: if key.stage == Stage::Screen {
                    &[]
                } else {
                    &vertex_buffers
                },
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                front_face: wgpu::FrontFace::Ccw,
                cull_mode: key.cull_back_faces.then_some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(depth_state(depth_write, depth_compare, Default::default())),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &self.module,
                entry_point: Some(fs),
                compilation_options: options,
                targets: &[Some(wgpu::ColorTargetState {
                    format,
                    blend: key.additive.then_some(ADDITIVE_BLEND),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        self.pipelines.insert(key, pipeline.clone());
        pipeline
    }

    #[allow(clippy::too_many_arguments)]
    pub fn bind_group(
        &self,
        device: &wgpu::Device,
        uniform_buf: &wgpu::Buffer,
        view: &wgpu::TextureView,
        sampler: &wgpu::Sampler,
        shadow_view: &wgpu::TextureView,
        shadow_sampler: &wgpu::Sampler,
        occlusion_view: &wgpu::TextureView,
    ) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("PhongPass::bind_group"),
            layout: &self.bind_group_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: uniform_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: wgpu::BindingResource::TextureView(shadow_view),
                },
                wgpu::BindGroupEntry {
                    binding: 4,
                    resource: wgpu::BindingResource::Sampler(shadow_sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: wgpu::BindingResource::TextureView(occlusion_view),
                },
            ],
        })
    }
}

/// The lighting pipelines a frame draws with.
pub struct FramePipelines {
    /// The face's lighting (forward, per-vertex, or deferred's screen pass).
    pub face: wgpu::RenderPipeline,
    /// Deferred lighting's surface pass.
    pub surface: Option<wgpu::RenderPipeline>,
    /// The eye highlights (see [`super::eye_highlight`]).
    pub eyes: Option<wgpu::RenderPipeline>,
}

impl PhongPass {
    /// The pipelines of a frame lit with `key`, the surface pass when
    /// `deferred`, and `eyes`' when given.
    pub fn frame_pipelines(
        &mut self,
        device: &wgpu::Device,
        key: PipelineKey,
        deferred: bool,
        eyes: Option<PipelineKey>,
    ) -> FramePipelines {
        let face = self.pipeline(device, key);
        let eyes = eyes.map(|eye_key| self.pipeline(device, eye_key));
        let surface = deferred.then(|| {
            self.pipeline(
                device,
                // The surface pass does no lighting.
                PipelineKey {
                    stage: Stage::Surface,
                    lights: 0,
                    shadowed: false,
                    pcf_radius: 0,
                    detail: None,
                    specular: SpecularModel::Phong,
                    diffuse: DiffuseModel::Lambert,
                    sh_ambient: false,
                    sh_occlusion: false,
                    shade: Shade::Frame,
                    untinted: None,
                    ..key
                },
            )
        });
        FramePipelines {
            face,
            surface,
            eyes,
        }
    }

    /// Begins the lighting pass onto `color` and records the face's
    /// lighting: `mesh` drawn forward, or with `deferred` one triangle over
    /// the surface pass's pixels. `group1`: the surface pass's bind group
    /// (deferred) or the static shade's (forward, [`Shade::Kept`]). The eye
    /// and doubling passes are recorded into the pass it returns.
    #[allow(clippy::too_many_arguments)]
    pub fn record_lighting<'e>(
        &self,
        encoder: &'e mut wgpu::CommandEncoder,
        color: &wgpu::TextureView,
        depth: &wgpu::TextureView,
        pipeline: &wgpu::RenderPipeline,
        bind_group: &wgpu::BindGroup,
        mesh: &GpuMesh,
        deferred: bool,
        group1: Option<&wgpu::BindGroup>,
    ) -> wgpu::RenderPass<'e> {
        let mut pass = begin_cleared_pass(
            encoder,
            "PhongPass",
            color,
            depth,
            // Deferred: the surface pass's depth, read only (tested
            // against and sampled at once).
            (!deferred).then_some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Discard,
            }),
        );
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        if let Some(group) = group1 {
            pass.set_bind_group(1, group, &[]);
        }
        if deferred {
            pass.draw(0..3, 0..1);
        } else {
            draw_mesh(&mut pass, mesh);
        }
        pass
    }
}
