//! Deferred lighting's first pass: the normal and uv of the mesh per pixel
//! (and its depth), read by the lighting pass's screen triangle.

use super::{begin_cleared_pass, draw_mesh, texture_2d};
use crate::render::resources::GpuMesh;

pub use super::phong::SURFACE_FORMAT;

/// The surface target and the lighting pass's group 1 that reads it.
#[derive(Default)]
pub struct SurfacePass {
    /// Made on first use, at the frame's size over its depth buffer.
    target: Option<(wgpu::TextureView, wgpu::BindGroup)>,
}

impl SurfacePass {
    /// Makes the surface target of a `width` x `height` frame over `depth`,
    /// once; `layout` is the lighting pass's surface bind group layout.
    pub fn ensure(
        &mut self,
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        (width, height): (u32, u32),
        depth: &wgpu::TextureView,
    ) {
        if self.target.is_none() {
            let view = texture_2d(
                device,
                "Renderer::surface",
                width,
                height,
                SURFACE_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            )
            .create_view(&Default::default());
            let group = bind_group(device, layout, &view, depth);
            self.target = Some((view, group));
        }
    }

    /// The surface target (after [`SurfacePass::ensure`]).
    pub fn view(&self) -> Option<&wgpu::TextureView> {
        self.target.as_ref().map(|(view, _)| view)
    }

    /// The lighting pass's group 1: the surface target and the depth buffer.
    pub fn bind_group(&self) -> Option<&wgpu::BindGroup> {
        self.target.as_ref().map(|(_, group)| group)
    }

    /// Records the surface pass: `mesh` with `pipeline`, its depth into
    /// `depth`. Nothing before [`SurfacePass::ensure`].
    pub fn record(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        pipeline: &wgpu::RenderPipeline,
        bind_group: &wgpu::BindGroup,
        mesh: &GpuMesh,
        depth: &wgpu::TextureView,
    ) {
        let Some((surface_view, _)) = &self.target else {
            return;
        };
        let mut pass = begin_cleared_pass(
            encoder,
            "SurfacePass",
            surface_view,
            depth,
            Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Store,
            }),
        );
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        draw_mesh(&mut pass, mesh);
    }
}

/// Group 1's entries of deferred lighting: the surface target (binding 0)
/// and the depth buffer (binding 1); the static shade's group adds its
/// texture to them (see [`super::static_shade`]).
pub(crate) fn entries<'a>(
    surface: &'a wgpu::TextureView,
    depth: &'a wgpu::TextureView,
) -> [wgpu::BindGroupEntry<'a>; 2] {
    [
        wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::TextureView(surface),
        },
        wgpu::BindGroupEntry {
            binding: 1,
            resource: wgpu::BindingResource::TextureView(depth),
        },
    ]
}

fn bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    surface: &wgpu::TextureView,
    depth: &wgpu::TextureView,
) -> wgpu::BindGroup {
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("PhongPass::surface_bind_group"),
        layout,
        entries: &entries(surface, depth),
    })
}
