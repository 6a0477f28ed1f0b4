//! The G-buffer pass used by acquisition: normal, position, depth, triangle.

use std::mem::size_of;

use super::{depth_state, shader, uniform_buffer, uniform_entry};
use crate::render::gpu_data::{GBufferFrame, GBufferVertex};

pub const NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
pub const POSITION_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
/// Triangle ids are stored as f32 (id + 1): exact below this count.
pub const MAX_GBUFFER_TRIANGLES: usize = 1 << 24;

pub struct GBufferPass {
    pub pipeline: wgpu::RenderPipeline,
    pub bind_group: wgpu::BindGroup,
    pub uniform_buf: wgpu::Buffer,
}

const ATTRIBUTES: [wgpu::VertexAttribute; 3] =
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Uint32];

impl GBufferPass {
    pub fn new(device: &wgpu::Device) -> Self {
        let module = shader(
            device,
            "GBufferPass::shader",
            include_str!("../../../shaders/gbuffer.wgsl"),
        );
        let bind_group_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("GBufferPass::bind_group_layout"),
            entries: &[uniform_entry(0, wgpu::ShaderStages::VERTEX_FRAGMENT)],
        });
        let uniform_buf = uniform_buffer::<GBufferFrame>(device, "GBufferPass::uniform_buf");
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("GBufferPass::bind_group"),
            layout: &bind_group_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform_buf.as_entire_binding(),
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("GBufferPass::pipeline_layout"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        let target = |format| {
            Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })
        };
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("GBufferPass::pipeline"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: size_of::<GBufferVertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &ATTRIBUTES,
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
                Default::default(),
            )),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[target(NORMAL_FORMAT), target(POSITION_FORMAT)],
            }),
            multiview_mask: None,
            cache: None,
        });
        GBufferPass {
            pipeline,
            bind_group,
            uniform_buf,
        }
    }
}
