//! The doubling pass of section 5: `dst·1 + src·dst` with src = (1, 1, 1).

use super::shader;

pub struct DoublingPass {
    pub pipeline: wgpu::RenderPipeline,
}

/// `glBlendFunc(GL_DST_COLOR, GL_ONE)` on colour; alpha is left as it is.
pub const DOUBLING_BLEND: wgpu::BlendState = wgpu::BlendState {
    color: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::Dst,
        dst_factor: wgpu::BlendFactor::One,
        operation: wgpu::BlendOperation::Add,
    },
    alpha: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::Zero,
        dst_factor: wgpu::BlendFactor::One,
        operation: wgpu::BlendOperation::Add,
    },
};

impl DoublingPass {
    pub fn new(device: &wgpu::Device, target: wgpu::TextureFormat) -> Self {
        let module = shader(
            device,
            "DoublingPass::shader",
            include_str!("../../../shaders/doubling.wgsl"),
        );
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("DoublingPass::pipeline_layout"),
            bind_group_layouts: &[],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("DoublingPass::pipeline"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            // Drawn inside the lighting pass, so it names that pass's depth
            // format; it neither tests nor writes depth.
            depth_stencil: Some(super::depth_state(
                false,
                wgpu::CompareFunction::Always,
                Default::default(),
            )),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: target,
                    blend: Some(DOUBLING_BLEND),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        DoublingPass { pipeline }
    }
}

impl DoublingPass {
    /// Records `n` doubling passes into the lighting pass `pass`: they
    /// blend onto what it drew, in the same render pass, so they cost no
    /// extra load and store of the target.
    pub fn record(&self, pass: &mut wgpu::RenderPass<'_>, n: u32) {
        if n > 0 {
            pass.set_pipeline(&self.pipeline);
            for _ in 0..n {
                pass.draw(0..3, 0..1);
            }
        }
    }
}
