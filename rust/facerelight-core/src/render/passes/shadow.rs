//! Shadow maps (section 5): one depth layer per shadow-casting light, drawn
//! from the light, read with a comparison sampler in the lighting pass.

use std::mem::size_of;

use super::{depth_state, shader, uniform_buffer, uniform_entry, DEPTH_FORMAT};
use crate::render::caster::ShadowCaster;
use crate::render::gpu_data::ShadowFrame;
use crate::render::plan::ShadowPlan;
use crate::render::uniforms::shadow_frame;
use crate::scene::MAX_LIGHTS;

/// Rasterizer depth bias of the shadow pass: a constant in depth units and
/// a slope factor for surfaces seen edge-on from the light.
const DEPTH_BIAS_CONSTANT: i32 = 2;
const DEPTH_BIAS_SLOPE: f32 = 2.0;

pub struct ShadowPass {
    pub pipeline: wgpu::RenderPipeline,
    pub texture: wgpu::Texture,
    /// All layers, for sampling.
    pub array_view: wgpu::TextureView,
    /// One view per layer, for drawing.
    pub layer_views: Vec<wgpu::TextureView>,
    pub uniform_bufs: Vec<wgpu::Buffer>,
    pub bind_groups: Vec<wgpu::BindGroup>,
    pub sampler: wgpu::Sampler,
    pub size: u32,
}

impl ShadowPass {
    pub fn new(device: &wgpu::Device, size: u32) -> Self {
        let module = shader(
            device,
            "ShadowPass::shader",
            include_str!("../../../shaders/shadow.wgsl"),
        );
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("ShadowPass::bind_group_layout"),
            entries: &[uniform_entry(0, wgpu::ShaderStages::VERTEX)],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("ShadowPass::pipeline_layout"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("ShadowPass::pipeline"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                // The caster's positions (see render::caster).
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: size_of::<[f32; 3]>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3],
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(depth_state(
                true,
                wgpu::CompareFunction::Less,
                wgpu::DepthBiasState {
                    constant: DEPTH_BIAS_CONSTANT,
                    slope_scale: DEPTH_BIAS_SLOPE,
                    clamp: 0.0,
                },
            )),
            multisample: Default::default(),
            fragment: None,
            multiview_mask: None,
            cache: None,
        });
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("ShadowPass::maps"),
            size: wgpu::Extent3d {
                width: size,
                height: size,
                depth_or_array_layers: MAX_LIGHTS as u32,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        });
        let array_view = texture.create_view(&wgpu::TextureViewDescriptor {
            label: Some("ShadowPass::array_view"),
            dimension: Some(wgpu::TextureViewDimension::D2Array),
            ..Default::default()
        });
        let layer_views = (0..MAX_LIGHTS as u32)
            .map(|layer| {
                texture.create_view(&wgpu::TextureViewDescriptor {
                    label: Some("ShadowPass::layer_view"),
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer,
                    array_layer_count: Some(1),
                    ..Default::default()
                })
            })
            .collect();
        let uniform_bufs: Vec<wgpu::Buffer> = (0..MAX_LIGHTS)
            .map(|_| uniform_buffer::<ShadowFrame>(device, "ShadowPass::uniform_buf"))
            .collect();
        let bind_groups = uniform_bufs
            .iter()
            .map(|buf| {
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("ShadowPass::bind_group"),
                    layout: &bind_group_layout,
                    entries: &[wgpu::BindGroupEntry {
                        binding: 0,
                        resource: buf.as_entire_binding(),
                    }],
                })
            })
            .collect();
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("ShadowPass::sampler"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            compare: Some(wgpu::CompareFunction::LessEqual),
            ..Default::default()
        });
        ShadowPass {
            pipeline,
            texture,
            array_view,
            layer_views,
            uniform_bufs,
            bind_groups,
            sampler,
            size,
        }
    }
}

impl ShadowPass {
    /// Writes the uniforms of the maps `shadows` redraws.
    pub fn write(&self, queue: &wgpu::Queue, shadows: &[ShadowPlan]) {
        for s in shadows.iter().filter(|s| s.redraw) {
            let frame = shadow_frame(s);
            queue.write_buffer(
                &self.uniform_bufs[s.layer as usize],
                0,
                bytemuck::bytes_of(&frame),
            );
        }
    }

    /// Records the maps `shadows` redraws: `caster` from each light, into
    /// its layer's depth slice.
    pub fn record(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        shadows: &[ShadowPlan],
        caster: &ShadowCaster,
    ) {
        for s in shadows.iter().filter(|s| s.redraw) {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("ShadowPass"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.layer_views[s.layer as usize],
                    depth_ops: Some(wgpu::Operations {
                        // Earlier slices' depths lie beyond this one's: they
                        // read as empty (see plan::depth_slice).
                        load: if s.slice == 0 {
                            wgpu::LoadOp::Clear(1.0)
                        } else {
                            wgpu::LoadOp::Load
                        },
                        store: wgpu::StoreOp::Store,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_groups[s.layer as usize], &[]);
            // A mesh of degenerate triangles simplifies to none: its map stays clear.
            if caster.index_count > 0 {
                pass.set_vertex_buffer(0, caster.vertex_buf.slice(..));
                pass.set_index_buffer(caster.index_buf.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..caster.index_count, 0, 0..1);
            }
        }
    }
}
