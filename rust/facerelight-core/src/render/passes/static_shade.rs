//! The static shade: a float texture holding, per pixel, the summed light of
//! the lights kept between frames (see `plan::reuse`), and the lighting
//! pass's group 1 that reads it.

use super::phong::STATIC_SHADE_FORMAT;
use super::texture_2d;

/// The texture and its bind groups, made on first use at the frame's size.
#[derive(Default)]
pub struct StaticShade {
    target: Option<Target>,
}

struct Target {
    view: wgpu::TextureView,
    /// Forward and per-vertex lighting's group 1: the texture alone.
    forward: wgpu::BindGroup,
    /// Deferred lighting's group 1: the surface target, the depth buffer
    /// and the texture (made when a deferred frame first reads it).
    screen: Option<wgpu::BindGroup>,
}

impl StaticShade {
    /// Makes the texture of a `width` x `height` frame, once; `layout` is
    /// the lighting pass's kept bind group layout.
    pub fn ensure(
        &mut self,
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        (width, height): (u32, u32),
    ) {
        if self.target.is_none() {
            let view = texture_2d(
                device,
                "Renderer::static_shade",
                width,
                height,
                STATIC_SHADE_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            )
            .create_view(&Default::default());
            let forward = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("PhongPass::kept_bind_group"),
                layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::TextureView(&view),
                }],
            });
            self.target = Some(Target {
                view,
                forward,
                screen: None,
            });
        }
    }

    /// Makes deferred lighting's group 1 over `surface` and `depth`, once
    /// (after [`StaticShade::ensure`]).
    pub fn ensure_screen(
        &mut self,
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        surface: &wgpu::TextureView,
        depth: &wgpu::TextureView,
    ) {
        let Some(target) = &mut self.target else {
            return;
        };
        if target.screen.is_none() {
            let [surface_entry, depth_entry] = super::surface::entries(surface, depth);
            target.screen = Some(device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("PhongPass::surface_kept_bind_group"),
                layout,
                entries: &[
                    surface_entry,
                    depth_entry,
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: wgpu::BindingResource::TextureView(&target.view),
                    },
                ],
            }));
        }
    }

    /// The texture, to draw the kept lights into.
    pub fn view(&self) -> Option<&wgpu::TextureView> {
        self.target.as_ref().map(|t| &t.view)
    }

    /// The group 1 that reads the texture: deferred lighting's or forward's.
    pub fn bind_group(&self, deferred: bool) -> Option<&wgpu::BindGroup> {
        let target = self.target.as_ref()?;
        if deferred {
            target.screen.as_ref()
        } else {
            Some(&target.forward)
        }
    }

    /// Frees the texture (made again on next use).
    pub fn release(&mut self) {
        self.target = None;
    }

    /// Bytes the texture of a `size` frame holds (0 when not made).
    pub fn bytes(&self, size: (u32, u32)) -> u64 {
        match self.target {
            Some(_) => crate::render::plan::static_shade_bytes(size),
            None => 0,
        }
    }
}
