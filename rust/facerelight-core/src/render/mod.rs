//! The offscreen renderer: lighting pass, doubling passes, G-buffer, readback.

pub mod gpu_data;
pub mod passes;
pub mod readback;

use std::sync::Arc;


use wgpu::util::DeviceExt;

use crate::camera::Camera;
use crate::error::{Error, InputError};
use crate::gpu::GpuContext;
use crate::mesh::{Bounds, Mesh};
use crate::scene::{LightKind, Scene, MAX_LIGHTS};
use bytemuck::Zeroable;
use gpu_data::{pad3, GBufferFrame, GBufferVertex, LightUniform, PhongFrame, Vertex};
use passes::doubling::DoublingPass;
use passes::gbuffer::{GBufferPass, MAX_GBUFFER_TRIANGLES, NORMAL_FORMAT, POSITION_FORMAT};
use passes::phong::PhongPass;
use passes::DEPTH_FORMAT;
use readback::Staging;

/// The most doubling passes a frame may run: multipliers up to 2^8.
pub const MAX_DOUBLING_PASSES: u32 = 8;

/// The colour target of the lighting passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetFormat {
    /// 8-bit fixed point, as the paper's hardware: each doubling pass costs a bit.
    Rgba8,
    /// Half float: the same image without the loss.
    Rgba16Float,
}

impl TargetFormat {
    pub fn parse(s: &str) -> Result<Self, InputError> {
        match s {
            "rgba8" => Ok(Self::Rgba8),
            "rgba16f" | "float" => Ok(Self::Rgba16Float),
            other => Err(InputError::new(
                "target",
                format!("expected \"rgba8\" or \"rgba16f\", got {other:?}"),
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Rgba8 => "rgba8",
            Self::Rgba16Float => "rgba16f",
        }
    }
    fn wgpu(self) -> wgpu::TextureFormat {
        match self {
            Self::Rgba8 => wgpu::TextureFormat::Rgba8Unorm,
            Self::Rgba16Float => wgpu::TextureFormat::Rgba16Float,
        }
    }
    fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Rgba8 => 4,
            Self::Rgba16Float => 8,
        }
    }
}

/// A read-back image: `height` rows of `width` pixels of `channels` f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    pub data: Vec<f32>,
}

/// A mesh on the GPU.
pub struct GpuMesh {
    vertex_buf: wgpu::Buffer,
    index_buf: wgpu::Buffer,
    index_count: u32,
    pub bounds: Bounds,
    pub triangle_count: usize,
}

/// A detail texture on the GPU, bound for the lighting pass.
pub struct DetailTexture {
    bind_group: wgpu::BindGroup,
    pub width: u32,
    pub height: u32,
}

/// Per-frame settings that are not the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameOptions {
    /// n: the lighting pass is scaled by 2^-n and followed by n doubling passes.
    pub doubling_passes: u32,
}

/// Per-pixel geometry in a camera's pose (see `shaders/gbuffer.wgsl`).
#[derive(Debug, Clone, PartialEq)]
pub struct GBuffer {
    pub width: u32,
    pub height: u32,
    /// xyz unit world normal, w coverage (0 or 1).
    pub normal: Vec<[f32; 4]>,
    /// xyz world position, w camera-frame depth.
    pub position: Vec<[f32; 4]>,
    /// Triangle index, `u32::MAX` where nothing is drawn.
    pub triangle: Vec<u32>,
}

/// A triangle id that no mesh has: the G-buffer's background.
pub const NO_TRIANGLE: u32 = u32::MAX;

struct Target {
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    staging: Staging,
}

fn texture_2d(
    device: &wgpu::Device,
    label: &'static str,
    width: u32,
    height: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

fn check_size(ctx: &GpuContext, arg: &str, width: u32, height: u32) -> Result<(), InputError> {
    let max = ctx.device.limits().max_texture_dimension_2d;
    if width == 0 || height == 0 || width > max || height > max {
        return Err(InputError::new(
            arg,
            format!("size must be within 1..={max} on each side, got {width}x{height}"),
        ));
    }
    Ok(())
}

impl Target {
    fn new(ctx: &GpuContext, width: u32, height: u32, format: TargetFormat) -> Self {
        let color = texture_2d(
            &ctx.device,
            "Renderer::color",
            width,
            height,
            format.wgpu(),
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture_2d(
            &ctx.device,
            "Renderer::depth",
            width,
            height,
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        Target {
            color_view: color.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            staging: Staging::new(&ctx.device, width, height, format.bytes_per_pixel()),
            color,
        }
    }
}

/// Renders meshes offscreen at a fixed size and format.
pub struct Renderer {
    ctx: Arc<GpuContext>,
    format: TargetFormat,
    width: u32,
    height: u32,
    target: Target,
    phong: PhongPass,
    doubling: DoublingPass,
    gbuffer: Option<GBufferPass>,
    sampler: wgpu::Sampler,
    no_detail: DetailTexture,
}

impl Renderer {
    pub fn new(
        ctx: Arc<GpuContext>,
        width: u32,
        height: u32,
        format: TargetFormat,
    ) -> Result<Self, Error> {
        check_size(&ctx, "size", width, height)?;
        let device = &ctx.device;
        let phong = PhongPass::new(device, format.wgpu());
        let doubling = DoublingPass::new(device, format.wgpu());
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("Renderer::detail_sampler"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let target = Target::new(&ctx, width, height, format);
        let mut renderer = Renderer {
            no_detail: DetailTexture {
                bind_group: phong.bind_group(
                    device,
                    &texture_2d(
                        device,
                        "Renderer::no_detail",
                        1,
                        1,
                        wgpu::TextureFormat::Rgba16Float,
                        wgpu::TextureUsages::TEXTURE_BINDING,
                    )
                    .create_view(&Default::default()),
                    &sampler,
                ),
                width: 1,
                height: 1,
            },
            ctx,
            format,
            width,
            height,
            target,
            phong,
            doubling,
            gbuffer: None,
            sampler,
        };
        renderer.ctx.wait("pipeline creation")?;
        renderer.width = width;
        Ok(renderer)
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }
    pub fn format(&self) -> TargetFormat {
        self.format
    }
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Uploads a (validated) mesh.
    pub fn upload_mesh(&self, mesh: &Mesh) -> Result<GpuMesh, Error> {
        mesh.validate()?;
        let vertices: Vec<Vertex> = (0..mesh.positions.len())
            .map(|i| Vertex {
                position: mesh.positions[i],
                normal: mesh.normals[i],
                uv: mesh.uvs[i],
            })
            .collect();
        let device = &self.ctx.device;
        let vertex_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("GpuMesh::vertex_buf"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let index_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("GpuMesh::index_buf"),
            contents: bytemuck::cast_slice(&mesh.indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let index_count = u32::try_from(mesh.indices.len() * 3)
            .map_err(|_| InputError::new("indices", "too many triangles for one draw"))?;
        Ok(GpuMesh {
            vertex_buf,
            index_buf,
            index_count,
            bounds: mesh.bounds(),
            triangle_count: mesh.triangle_count(),
        })
    }

    /// Uploads a detail texture: `rgb` holds `height` rows of `width` RGB
    /// multipliers (linear, any value >= 0).
    pub fn upload_detail(&self, width: u32, height: u32, rgb: &[f32]) -> Result<DetailTexture, Error> {
        check_size(&self.ctx, "detail", width, height)?;
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected {
            return Err(InputError::new(
                "detail",
                format!("expected {width}x{height}x3 = {expected} values, got {}", rgb.len()),
            )
            .into());
        }
        if let Some(v) = rgb.iter().find(|v| !v.is_finite() || **v < 0.0) {
            return Err(InputError::new(
                "detail",
                format!("multipliers must be finite and >= 0, found {v}"),
            )
            .into());
        }
        let texels: Vec<u16> = rgb
            .chunks_exact(3)
            .flat_map(|c| [c[0], c[1], c[2], 1.0])
            .map(|v| half::f16::from_f32(v).to_bits())
            .collect();
        let device = &self.ctx.device;
        let texture = device.create_texture_with_data(
            &self.ctx.queue,
            &wgpu::TextureDescriptor {
                label: Some("DetailTexture::texture"),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba16Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            bytemuck::cast_slice(&texels),
        );
        let view = texture.create_view(&Default::default());
        Ok(DetailTexture {
            bind_group: self.phong.bind_group(device, &view, &self.sampler),
            width,
            height,
        })
    }

    fn check_camera(&self, camera: &Camera) -> Result<(), InputError> {
        camera.validate()?;
        if (camera.width, camera.height) != (self.width, self.height) {
            return Err(InputError::new(
                "camera",
                format!(
                    "camera image is {}x{} but the renderer draws {}x{}; resize the camera first",
                    camera.width, camera.height, self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    fn phong_frame(
        &self,
        mesh: &GpuMesh,
        camera: &Camera,
        scene: &Scene,
        options: &FrameOptions,
        has_detail: bool,
    ) -> PhongFrame {
        let depth = camera.depth_range_for(mesh.bounds.centre(), mesh.bounds.radius());
        let m = &scene.material;
        let mut lights = [LightUniform::zeroed(); MAX_LIGHTS];
        for (slot, light) in lights.iter_mut().zip(&scene.lights) {
            let position = match light.kind {
                LightKind::Point { position } => pad3(position, 1.0),
                LightKind::Directional { direction } => pad3(direction, 0.0),
            };
            *slot = LightUniform {
                position,
                ambient: pad3(light.ambient, 0.0),
                diffuse: pad3(light.diffuse, 0.0),
                specular: pad3(light.specular, 0.0),
            };
        }
        let exposure = (-(options.doubling_passes as f32)).exp2();
        PhongFrame {
            clip_from_world: camera.clip_from_world(depth).to_cols_array_2d(),
            camera_centre_in_world: pad3(camera.centre().as_vec3().to_array(), 1.0),
            material_ambient: pad3(m.ambient, 0.0),
            material_diffuse: pad3(m.diffuse, 0.0),
            material_specular: pad3(m.specular, m.shininess),
            scene_ambient: pad3(scene.ambient, 0.0),
            params: [exposure, if has_detail { 1.0 } else { 0.0 }, 0.0, 0.0],
            counts: [scene.lights.len() as u32, 0, 0, 0],
            lights,
        }
    }

    /// Draws one frame into the target (no readback). Returns once the work
    /// is submitted; [`Renderer::finish`] or [`Renderer::read_back`] wait.
    pub fn render(
        &mut self,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        camera: &Camera,
        scene: &Scene,
        options: &FrameOptions,
    ) -> Result<(), Error> {
        self.check_camera(camera)?;
        scene.validate()?;
        if options.doubling_passes > MAX_DOUBLING_PASSES {
            return Err(InputError::new(
                "doubling_passes",
                format!("at most {MAX_DOUBLING_PASSES}, got {}", options.doubling_passes),
            )
            .into());
        }
        self.ctx.check_lost()?;
        let frame = self.phong_frame(mesh, camera, scene, options, detail.is_some());
        self.ctx
            .queue
            .write_buffer(&self.phong.uniform_buf, 0, bytemuck::bytes_of(&frame));
        let bind_group = &detail.unwrap_or(&self.no_detail).bind_group;
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("Renderer::frame"),
            });
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("PhongPass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &self.target.color_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.target.depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.phong.pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.set_vertex_buffer(0, mesh.vertex_buf.slice(..));
            pass.set_index_buffer(mesh.index_buf.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..mesh.index_count, 0, 0..1);
        }
        for _ in 0..options.doubling_passes {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("DoublingPass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &self.target.color_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Load,
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.doubling.pipeline);
            pass.draw(0..3, 0..1);
        }
        self.ctx.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Waits for the frames submitted so far.
    pub fn finish(&self) -> Result<(), Error> {
        self.ctx.wait("frame")?;
        Ok(())
    }

    /// Copies the last frame back: RGBA f32, rows top to bottom.
    pub fn read_back(&self) -> Result<Image, Error> {
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("Renderer::read_back"),
            });
        self.target.staging.record_copy(&mut encoder, &self.target.color);
        self.ctx.queue.submit([encoder.finish()]);
        let bytes = self.target.staging.read(&self.ctx)?;
        let data: Vec<f32> = match self.format {
            TargetFormat::Rgba8 => bytes.iter().map(|&b| f32::from(b) / 255.0).collect(),
            TargetFormat::Rgba16Float => bytes
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
        };
        Ok(Image {
            width: self.width,
            height: self.height,
            channels: 4,
            data,
        })
    }

    /// Rasterizes `mesh` in `camera`'s pose (at the camera's image size)
    /// and reads back normal, position, depth and triangle id per pixel.
    pub fn gbuffer(&mut self, mesh: &Mesh, camera: &Camera) -> Result<GBuffer, Error> {
        camera.validate()?;
        mesh.validate()?;
        check_size(&self.ctx, "camera", camera.width, camera.height)?;
        if mesh.triangle_count() >= MAX_GBUFFER_TRIANGLES {
            return Err(InputError::new(
                "indices",
                format!("the G-buffer takes fewer than {MAX_GBUFFER_TRIANGLES} triangles"),
            )
            .into());
        }
        let ctx = Arc::clone(&self.ctx);
        let device = &ctx.device;
        let pass = self.gbuffer.get_or_insert_with(|| GBufferPass::new(device));
        let vertices: Vec<GBufferVertex> = mesh
            .indices
            .iter()
            .enumerate()
            .flat_map(|(t, tri)| {
                tri.map(|i| GBufferVertex {
                    position: mesh.positions[i as usize],
                    normal: mesh.normals[i as usize],
                    triangle: t as u32,
                })
            })
            .collect();
        let vertex_count = u32::try_from(vertices.len())
            .map_err(|_| InputError::new("indices", "too many triangles for one draw"))?;
        let vertex_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("GBufferPass::vertex_buf"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let bounds = mesh.bounds();
        let depth = camera.depth_range_for(bounds.centre(), bounds.radius());
        let r = camera.rotation();
        let frame = GBufferFrame {
            clip_from_world: camera.clip_from_world(depth).to_cols_array_2d(),
            depth_from_world: [
                r.x_axis.z as f32,
                r.y_axis.z as f32,
                r.z_axis.z as f32,
                camera.t[2] as f32,
            ],
        };
        ctx.queue
            .write_buffer(&pass.uniform_buf, 0, bytemuck::bytes_of(&frame));
        let (w, h) = (camera.width, camera.height);
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let normal = texture_2d(device, "GBuffer::normal", w, h, NORMAL_FORMAT, usage);
        let position = texture_2d(device, "GBuffer::position", w, h, POSITION_FORMAT, usage);
        let depth_tex = texture_2d(
            device,
            "GBuffer::depth",
            w,
            h,
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let views = [&normal, &position].map(|t| t.create_view(&Default::default()));
        let depth_view = depth_tex.create_view(&Default::default());
        let attachments: Vec<Option<wgpu::RenderPassColorAttachment>> = views
            .iter()
            .map(|view| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })
            })
            .collect();
        let stagings = [Staging::new(device, w, h, 16), Staging::new(device, w, h, 16)];
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("Renderer::gbuffer"),
        });
        {
            let mut rp = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("GBufferPass"),
                color_attachments: &attachments,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            rp.set_pipeline(&pass.pipeline);
            rp.set_bind_group(0, &pass.bind_group, &[]);
            rp.set_vertex_buffer(0, vertex_buf.slice(..));
            rp.draw(0..vertex_count, 0..1);
        }
        for (staging, texture) in stagings.iter().zip([&normal, &position]) {
            staging.record_copy(&mut encoder, texture);
        }
        ctx.queue.submit([encoder.finish()]);
        let as_vec4 = |bytes: Vec<u8>| -> Vec<[f32; 4]> {
            bytes
                .chunks_exact(16)
                .map(|c| bytemuck::pod_read_unaligned::<[f32; 4]>(c))
                .collect()
        };
        let mut normal = as_vec4(stagings[0].read(&ctx)?);
        let position = as_vec4(stagings[1].read(&ctx)?);
        // w held triangle + 1 (0 = background); hand out id and coverage.
        let triangle = normal
            .iter_mut()
            .map(|n| {
                let id = n[3];
                n[3] = if id > 0.0 { 1.0 } else { 0.0 };
                if id > 0.0 {
                    id as u32 - 1
                } else {
                    NO_TRIANGLE
                }
            })
            .collect();
        Ok(GBuffer {
            width: w,
            height: h,
            normal,
            position,
            triangle,
        })
    }
}

