//! The eye highlights (section 5): the cornea's specular reflection, drawn
//! with the lighting shader's additive variant into the lighting pass, on
//! top of the face.

use super::phong::{PipelineKey, Stage};
use super::{draw_mesh, uniform_buffer};
use crate::render::eyes::GpuEyes;
use crate::render::gpu_data::PhongFrame;
use crate::scene::{DiffuseModel, SpecularModel};

/// The highlights' uniforms (their own material) and bind group. The
/// pipeline is a variant of the lighting pass's, cached with the others in
/// [`super::phong::PhongPass`] (see [`EyeHighlightPass::key`]).
pub struct EyeHighlightPass {
    uniform_buf: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

impl EyeHighlightPass {
    /// `bind` makes the lighting pass's bind group over a uniform buffer
    /// (no detail texture, the shadow maps).
    pub fn new(device: &wgpu::Device, bind: impl FnOnce(&wgpu::Buffer) -> wgpu::BindGroup) -> Self {
        let uniform_buf = uniform_buffer::<PhongFrame>(device, "PhongPass::eye_uniform_buf");
        let bind_group = bind(&uniform_buf);
        Self {
            uniform_buf,
            bind_group,
        }
    }

    /// The pipeline of the highlights of a face lit with `face` (its key
    /// for every light of the frame): forward, added on top, no detail
    /// texture, no culling.
    pub fn key(face: PipelineKey) -> PipelineKey {
        PipelineKey {
            additive: true,
            detail: None,
            stage: Stage::Forward,
            cull_back_faces: false,
            // The cornea's highlight stays Phong's.
            specular: SpecularModel::Phong,
            diffuse: DiffuseModel::Lambert,
            // The highlights have no ambient.
            sh_ambient: false,
            sh_occlusion: false,
            shade: super::phong::Shade::Frame,
            untinted: None,
            ..face
        }
    }

    /// Writes the highlights' uniforms.
    pub fn write(&self, queue: &wgpu::Queue, frame: &PhongFrame) {
        queue.write_buffer(&self.uniform_buf, 0, bytemuck::bytes_of(frame));
    }

    /// Records the highlights into the lighting pass `pass`.
    pub fn record(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        pipeline: &wgpu::RenderPipeline,
        eyes: &GpuEyes,
    ) {
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        draw_mesh(pass, &eyes.mesh);
    }
}
