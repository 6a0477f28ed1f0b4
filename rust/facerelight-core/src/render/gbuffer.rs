//! Acquisition's G-buffer: the mesh rasterized in a camera's pose, read
//! back as normal, position, depth and triangle id per pixel. It needs a
//! GPU context only, not a [`super::Renderer`].

use std::mem::size_of;
use std::sync::Arc;

use wgpu::util::DeviceExt;

use super::gpu_data::{GBufferFrame, GBufferVertex};
use super::limits::{check_buffer, check_image_size};
use super::passes::{depth_state, shader, texture_2d, uniform_buffer, uniform_entry, DEPTH_FORMAT};
use super::readback::Staging;
use crate::camera::Camera;
use crate::error::{Error, InputError};
use crate::gpu::GpuContext;
use crate::mesh::Mesh;

const NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
const POSITION_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
/// Triangle ids are stored as f32 (id + 1): exact below this count.
pub const MAX_GBUFFER_TRIANGLES: usize = 1 << 24;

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

/// Bytes a pixel of each G-buffer readback (four f32: normal or position).
const GBUFFER_BYTES_PER_PIXEL: u32 = 16;

/// [`super::check_frame_size`] for a G-buffer.
pub fn check_gbuffer_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
) -> Result<(), InputError> {
    let what = "each G-buffer readback buffer";
    check_image_size(ctx, arg, width, height, GBUFFER_BYTES_PER_PIXEL, what)
}

/// The G-buffer pass's pipeline and uniforms.
struct GBufferPass {
    pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
    uniform_buf: wgpu::Buffer,
}

const ATTRIBUTES: [wgpu::VertexAttribute; 3] =
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Uint32];

impl GBufferPass {
    fn new(device: &wgpu::Device) -> Self {
        let module = shader(
            device,
            "GBufferPass::shader",
            include_str!("../../shaders/gbuffer.wgsl"),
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

/// Rasterizes meshes into G-buffers on a GPU context.
pub struct GBufferRenderer {
    ctx: Arc<GpuContext>,
    pass: GBufferPass,
}

impl GBufferRenderer {
    pub fn new(ctx: Arc<GpuContext>) -> Self {
        let pass = GBufferPass::new(&ctx.device);
        Self { ctx, pass }
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Rasterizes `mesh` in `camera`'s pose (at the camera's image size)
    /// and reads back normal, position, depth and triangle id per pixel.
    pub fn render(&self, mesh: &Mesh, camera: &Camera) -> Result<GBuffer, Error> {
        camera.validate()?;
        mesh.validate()?;
        check_gbuffer_size(&self.ctx, "camera", camera.width, camera.height)?;
        if mesh.triangle_count() >= MAX_GBUFFER_TRIANGLES {
            return Err(InputError::new(
                "indices",
                format!("the G-buffer takes fewer than {MAX_GBUFFER_TRIANGLES} triangles"),
            )
            .into());
        }
        check_buffer(
            &self.ctx,
            "indices",
            &format!("the G-buffer's {} triangles", mesh.triangle_count()),
            (mesh.triangle_count() * 3 * std::mem::size_of::<GBufferVertex>()) as u64,
        )?;
        let ctx = Arc::clone(&self.ctx);
        let device = &ctx.device;
        let pass = &self.pass;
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
        let (w, h) = (camera.width, camera.height);
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let (vertex_buf, normal, position, depth_tex, stagings) =
            ctx.scoped("G-buffer creation", || {
                (
                    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some("GBufferPass::vertex_buf"),
                        contents: bytemuck::cast_slice(&vertices),
                        usage: wgpu::BufferUsages::VERTEX,
                    }),
                    texture_2d(device, "GBuffer::normal", w, h, NORMAL_FORMAT, usage),
                    texture_2d(device, "GBuffer::position", w, h, POSITION_FORMAT, usage),
                    texture_2d(
                        device,
                        "GBuffer::depth",
                        w,
                        h,
                        DEPTH_FORMAT,
                        wgpu::TextureUsages::RENDER_ATTACHMENT,
                    ),
                    [
                        Staging::new(device, w, h, GBUFFER_BYTES_PER_PIXEL),
                        Staging::new(device, w, h, GBUFFER_BYTES_PER_PIXEL),
                    ],
                )
            })?;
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
        let submission = ctx.queue.submit([encoder.finish()]);
        let as_vec4 = |bytes: Vec<u8>| -> Vec<[f32; 4]> {
            bytes
                .chunks_exact(16)
                .map(bytemuck::pod_read_unaligned::<[f32; 4]>)
                .collect()
        };
        let mut normal = as_vec4(stagings[0].read(&ctx, submission.clone())?);
        let position = as_vec4(stagings[1].read(&ctx, submission)?);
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
