//! The offscreen renderer: lighting pass, doubling passes, G-buffer, readback.

pub mod caster;
pub mod gpu_data;
pub mod passes;
pub mod plan;
pub mod readback;

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use glam::Vec3;

use wgpu::util::DeviceExt;

use crate::camera::Camera;
use crate::error::{Error, InputError};
use crate::gpu::GpuContext;
use crate::mesh::{Bounds, Mesh};
use crate::scene::{Light, LightKind, Material, Scene, MAX_LIGHTS};
use bytemuck::Zeroable;
use caster::ShadowCaster;
use gpu_data::{pad3, GBufferFrame, GBufferVertex, LightUniform, PhongFrame, Vertex};
use passes::doubling::DoublingPass;
use passes::gbuffer::{GBufferPass, MAX_GBUFFER_TRIANGLES, NORMAL_FORMAT, POSITION_FORMAT};
use passes::phong::{PhongPass, Stage, SCREEN_INTER_STAGE_VARIABLES, SURFACE_FORMAT};
use passes::shadow::ShadowPass;
use passes::DEPTH_FORMAT;
use plan::{FramePlan, PlannedPass, ShadowPlan};
use readback::Staging;

/// The most doubling passes a frame may run: multipliers up to 2^8.
pub const MAX_DOUBLING_PASSES: u32 = 8;

/// The widest PCF kernel, in shadow-map texels either side.
pub const MAX_PCF_RADIUS: u32 = 4;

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

/// A frame as the target stores it (see [`Renderer::read_back_native`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NativeImage {
    pub width: u32,
    pub height: u32,
    pub format: TargetFormat,
    pub bytes: Vec<u8>,
}

/// A mesh on the GPU.
pub struct GpuMesh {
    vertex_buf: wgpu::Buffer,
    index_buf: wgpu::Buffer,
    index_count: u32,
    /// Unique per upload: shadow maps are valid while it and the light stay.
    id: u64,
    /// A subset of (position, normal), to tell which lights reach the mesh.
    samples: Vec<([f32; 3], [f32; 3])>,
    pub bounds: Bounds,
    pub triangle_count: usize,
    /// Every triangle's winding agrees with its vertex normals.
    pub consistent_winding: bool,
    /// What the shadow maps draw of it.
    pub caster: ShadowCaster,
}

/// Share of triangles whose winding must agree with their normals for
/// back-face culling to be safe.
const CONSISTENT_WINDING_SHARE: f64 = 0.999;

/// True when triangles wind counter-clockwise around their vertex normals.
fn winding_agrees(mesh: &Mesh) -> bool {
    let agree = mesh
        .indices
        .iter()
        .filter(|tri| {
            let [a, b, c] = tri.map(|i| Vec3::from_array(mesh.positions[i as usize]));
            let n: Vec3 = tri
                .iter()
                .map(|&i| Vec3::from_array(mesh.normals[i as usize]))
                .sum();
            (b - a).cross(c - a).dot(n) >= 0.0
        })
        .count();
    agree as f64 >= CONSISTENT_WINDING_SHARE * mesh.indices.len() as f64
}

/// What a shadow pass draws of `mesh`, for plans.
fn caster_summary(mesh: &GpuMesh) -> String {
    let c = &mesh.caster;
    if c.triangles == mesh.triangle_count && c.error == 0.0 {
        format!("the mesh's {} triangles", c.triangles)
    } else {
        format!(
            "a caster of {} of its {} triangles (within {:.3} of the mesh)",
            c.triangles, mesh.triangle_count, c.error
        )
    }
}

static NEXT_MESH_ID: AtomicU64 = AtomicU64::new(1);

/// At most this many vertices are kept to test whether a light reaches the mesh.
const LIGHT_TEST_SAMPLES: usize = 4096;

/// The cornea's radius (section 5, 7.8 mm) and the highlights' material.
pub const CORNEA_RADIUS_MM: f32 = 7.8;
pub const EYE_SHININESS: f32 = 2000.0;
pub const EYE_SPECULAR: f32 = 1.0;
/// Vertices of each eye hemisphere (section 5: 256).
pub const EYE_VERTICES: usize = 256;

/// A detail texture on the GPU, bound for the lighting pass.
pub struct DetailTexture {
    bind_group: wgpu::BindGroup,
    pub width: u32,
    pub height: u32,
    /// The largest multiplier in the texture (for the doubling planner).
    pub max_value: f32,
    pub format: DetailFormat,
    /// The texture holds multipliers / `scale` (see [`DetailFormat`]); the
    /// lighting pass multiplies its lights by `scale` instead (a power of
    /// two: exact).
    pub scale: f32,
}

/// How a detail texture's multipliers are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DetailFormat {
    /// Half floats: 11 significant bits at any value (8 bytes a texel).
    #[default]
    Rgba16Float,
    /// 8 bits a channel, as the paper's engine stored it (section 5): of
    /// m / 2^k, with 2^k the smallest power of two at or above the largest
    /// multiplier, so nothing clamps. Stored as the square root of m / 2^k
    /// and squared after filtering: steps of 2 sqrt(m 2^k) / 255, finer
    /// than the paper's 2^k / 255 wherever m < 2^k / 4 (most skin). Half
    /// the bytes, and the format a software rasterizer filters fastest.
    Rgba8,
}

impl DetailFormat {
    pub fn parse(s: &str) -> Result<Self, InputError> {
        match s {
            "rgba16f" => Ok(DetailFormat::Rgba16Float),
            "rgba8" => Ok(DetailFormat::Rgba8),
            other => Err(InputError::new(
                "detail_format",
                format!("expected \"rgba16f\" or \"rgba8\", got {other:?}"),
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DetailFormat::Rgba16Float => "rgba16f",
            DetailFormat::Rgba8 => "rgba8",
        }
    }

    /// The power of two the stored values are divided by.
    pub fn scale_for(self, max_value: f32) -> f32 {
        match self {
            DetailFormat::Rgba16Float => 1.0,
            DetailFormat::Rgba8 => {
                let k = max_value.max(f32::MIN_POSITIVE).log2().ceil().max(0.0);
                let mut scale = k.exp2();
                // log2 can round below an exact power of two's neighbour.
                while scale < max_value {
                    scale *= 2.0;
                }
                scale
            }
        }
    }
}

/// Where lighting is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lighting {
    /// Per pixel (interpolated normals).
    #[default]
    PerPixel,
    /// Per vertex, as the fixed-function GL_LIGHTING the paper used.
    PerVertex,
}

/// How per-pixel lighting is scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Shading {
    /// The planner picks (see [`plan::deferred_pays`]).
    #[default]
    Auto,
    /// Lit as the mesh is rasterized: no extra pass, but a software
    /// rasterizer shades small triangles' pixels several times over.
    Forward,
    /// Normal and uv per pixel first, then every covered pixel lit once.
    Deferred,
}

/// Per-frame settings that are not the scene.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameOptions {
    /// n: the lighting pass is scaled by 2^-n and followed by n doubling
    /// passes. `None`: the fewest that cover the brightest texel times the
    /// brightest light on 8-bit targets, none on float targets.
    pub doubling_passes: Option<u32>,
    pub lighting: Lighting,
    /// Forward or deferred per-pixel lighting (per-vertex is always forward).
    pub shading: Shading,
    /// Shadow maps for the lights that cast shadows.
    pub shadows: bool,
    /// PCF radius in texels (0: one bilinear comparison tap).
    pub pcf_radius: u32,
    /// Draw the eye highlights when eyes are set.
    pub eyes: bool,
    /// Run every pass the options allow even where the planner would skip
    /// it (to check that skipping changes nothing).
    pub force_all_passes: bool,
    /// Copy the frame to a staging buffer in the frame's own submission
    /// and queue it for [`Renderer::read_back`] (one queue submission
    /// fewer than a separate copy). Frames queue up, oldest read first, so
    /// frame n can be read back while frame n + 1 draws (see
    /// [`MAX_QUEUED_READBACKS`]).
    pub read_back: bool,
    /// Cull back faces on meshes whose winding agrees with their normals
    /// (measured 3-7 % faster on the sample face; silhouettes of scans with
    /// folds can lose a few pixels, so it is off by default).
    pub cull_back_faces: bool,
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

/// Bytes a pixel of each G-buffer readback (four f32: normal or position).
const GBUFFER_BYTES_PER_PIXEL: u32 = 16;

struct Target {
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    /// Staging buffers, made as the readback queue first needs them.
    stagings: Vec<Staging>,
    /// Frames copied for readback and not read yet, oldest first: the
    /// staging buffer and the submission that fills it.
    queued: VecDeque<(usize, wgpu::SubmissionIndex)>,
}

impl Target {
    /// A staging buffer no queued frame holds, made if there is none.
    fn free_staging(&mut self, device: &wgpu::Device, format: TargetFormat) -> usize {
        let free = (0..self.stagings.len()).find(|i| self.queued.iter().all(|(q, _)| q != i));
        free.unwrap_or_else(|| {
            let size = self.color.size();
            self.stagings.push(Staging::new(
                device,
                size.width,
                size.height,
                format.bytes_per_pixel(),
            ));
            self.stagings.len() - 1
        })
    }
}

/// How many frames [`FrameOptions::read_back`] may queue before one is read.
pub const MAX_QUEUED_READBACKS: usize = 4;

/// Which queued frame a readback takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Take {
    /// The oldest: frames come back in the order they were drawn.
    Oldest,
    /// The newest: a frame read at once while older ones stay queued.
    Newest,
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
            format!(
                "expected 1..={max} pixels on each side (this GPU's \
                 max_texture_dimension_2d), got {width}x{height}"
            ),
        ));
    }
    Ok(())
}

/// Mebibytes, for messages.
fn mib(bytes: u64) -> String {
    format!("{:.0} MiB", bytes as f64 / f64::from(1u32 << 20))
}

/// `check_size`, and the readback buffer of a `width` x `height` image of
/// `bytes_per_pixel` (`what`) within the device's largest buffer.
fn check_image_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
    bytes_per_pixel: u32,
    what: &str,
) -> Result<(), InputError> {
    check_size(ctx, arg, width, height)?;
    let max = ctx.device.limits().max_buffer_size;
    let bytes_for =
        |w: u32, h: u32| u64::from(readback::padded_row_bytes(w, bytes_per_pixel)) * u64::from(h);
    let bytes = bytes_for(width, height);
    if bytes > max {
        // The largest square image whose buffer fits, for the message.
        let mut side = ((max / u64::from(bytes_per_pixel)) as f64).sqrt() as u32;
        while side > 0 && bytes_for(side, side) > max {
            side -= 1;
        }
        return Err(InputError::new(
            arg,
            format!(
                "{width}x{height} is too large for this GPU: {what} ({bytes_per_pixel} bytes a \
                 pixel) would take {}, over the device's limit of {} per buffer \
                 (max_buffer_size = {max} bytes); at most {side}x{side}, or as many pixels in \
                 another shape",
                mib(bytes),
                mib(max),
            ),
        ));
    }
    Ok(())
}

/// Refuses, naming `arg`, a `width` x `height` frame on `format` that the
/// device cannot hold: a side over its largest texture, or a readback
/// buffer over its largest buffer. [`Renderer::new`] checks this first.
pub fn check_frame_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
    format: TargetFormat,
) -> Result<(), InputError> {
    let what = format!("an {} frame's readback buffer", format.name());
    check_image_size(ctx, arg, width, height, format.bytes_per_pixel(), &what)
}

/// [`check_frame_size`] for a G-buffer ([`Renderer::gbuffer`]).
pub fn check_gbuffer_size(
    ctx: &GpuContext,
    arg: &str,
    width: u32,
    height: u32,
) -> Result<(), InputError> {
    let what = "each G-buffer readback buffer";
    check_image_size(ctx, arg, width, height, GBUFFER_BYTES_PER_PIXEL, what)
}

/// Checks that `bytes` of `what` fit in one buffer of the device.
fn check_buffer(ctx: &GpuContext, arg: &str, what: &str, bytes: u64) -> Result<(), InputError> {
    let max = ctx.device.limits().max_buffer_size;
    if bytes > max {
        return Err(InputError::new(
            arg,
            format!(
                "too large for this GPU: {what} would take {}, over the device's limit of {} \
                 per buffer (max_buffer_size = {max} bytes)",
                mib(bytes),
                mib(max),
            ),
        ));
    }
    Ok(())
}

/// A render pass onto `color`, cleared to transparent and stored, with
/// `depth` attached: `depth_ops` as given, `None` for read only.
fn begin_cleared_pass<'e>(
    encoder: &'e mut wgpu::CommandEncoder,
    label: &'static str,
    color: &wgpu::TextureView,
    depth: &wgpu::TextureView,
    depth_ops: Option<wgpu::Operations<f32>>,
) -> wgpu::RenderPass<'e> {
    encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: color,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view: depth,
            depth_ops,
            stencil_ops: None,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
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
            // Read by deferred lighting while bound read-only for its depth test.
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        Target {
            color_view: color.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            stagings: Vec::new(),
            queued: VecDeque::new(),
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
    shadow: ShadowPass,
    /// What each shadow-map layer holds: (mesh id, light, map size).
    shadow_keys: [Option<(u64, [u32; 4])>; MAX_LIGHTS],
    /// The depth slice each layer was last drawn in (see plan::depth_slice).
    shadow_slices: [u32; MAX_LIGHTS],
    /// The submissions of the last two frames, newest last.
    submissions: [Option<wgpu::SubmissionIndex>; 2],
    /// Bound of each uploaded mesh's shadow caster, in shadow-map texels.
    caster_error_texels: f32,
    sampler: wgpu::Sampler,
    no_detail: DetailTexture,
    eyes: Option<GpuMesh>,
    eye_bind_group: wgpu::BindGroup,
    /// Deferred lighting's surface target and its bind group, made on first use.
    surface: Option<(wgpu::TextureView, wgpu::BindGroup)>,
}

/// Default shadow-map size, texels per side.
pub const DEFAULT_SHADOW_MAP_SIZE: u32 = 1024;

/// How a renderer draws shadow maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowOptions {
    /// Texels per side of each map.
    pub map_size: u32,
    /// How far the caster drawn into the maps may depart from the mesh, in
    /// texels (see [`caster`]); 0 draws the full mesh.
    pub caster_error_texels: f32,
}

impl Default for ShadowOptions {
    fn default() -> Self {
        Self {
            map_size: DEFAULT_SHADOW_MAP_SIZE,
            caster_error_texels: caster::DEFAULT_CASTER_ERROR_TEXELS,
        }
    }
}

fn light_key(light: &Light) -> [u32; 4] {
    let (xyz, w) = match light.kind {
        LightKind::Point { position } => (position, 1u32),
        LightKind::Directional { direction } => (direction, 0u32),
    };
    [xyz[0].to_bits(), xyz[1].to_bits(), xyz[2].to_bits(), w]
}

/// A hemisphere of `EYE_VERTICES` vertices around `axis`, radial normals.
fn hemisphere(centre: Vec3, axis: Vec3, radius: f32) -> (Vec<Vertex>, Vec<[u32; 3]>) {
    const RINGS: usize = 15;
    const SEGMENTS: usize = (EYE_VERTICES - 1) / RINGS;
    let z = axis.normalize_or_zero();
    let x = z.any_orthonormal_vector();
    let y = z.cross(x);
    let mut vertices = vec![Vertex {
        position: (centre + z * radius).to_array(),
        normal: z.to_array(),
        uv: [0.0, 0.0],
    }];
    for ring in 1..=RINGS {
        let theta = ring as f32 / RINGS as f32 * std::f32::consts::FRAC_PI_2;
        for seg in 0..SEGMENTS {
            let phi = seg as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
            let n = z * theta.cos() + (x * phi.cos() + y * phi.sin()) * theta.sin();
            vertices.push(Vertex {
                position: (centre + n * radius).to_array(),
                normal: n.to_array(),
                uv: [0.0, 0.0],
            });
        }
    }
    let at =
        |ring: usize, seg: usize| -> u32 { (1 + (ring - 1) * SEGMENTS + seg % SEGMENTS) as u32 };
    let mut tris = Vec::new();
    for seg in 0..SEGMENTS {
        tris.push([0, at(1, seg), at(1, seg + 1)]);
    }
    for ring in 1..RINGS {
        for seg in 0..SEGMENTS {
            let (a, b) = (at(ring, seg), at(ring, seg + 1));
            let (c, d) = (at(ring + 1, seg), at(ring + 1, seg + 1));
            tris.push([a, c, b]);
            tris.push([b, c, d]);
        }
    }
    (vertices, tris)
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
        check_size(&ctx, "shadow_map_size", shadow_map_size, shadow_map_size)?;
        caster::check_error_texels(shadows.caster_error_texels)?;
        // Anything the checks above missed is a one-line error, not wgpu's text.
        let ctx2 = Arc::clone(&ctx);
        ctx2.scoped("Renderer creation", move || {
            Self::create(ctx, width, height, format, shadows)
        })??
        .ready()
    }

    fn ready(self) -> Result<Self, Error> {
        self.ctx.wait("pipeline creation")?;
        Ok(self)
    }

    fn create(
        ctx: Arc<GpuContext>,
        width: u32,
        height: u32,
        format: TargetFormat,
        shadows: ShadowOptions,
    ) -> Result<Self, Error> {
        let shadow_map_size = shadows.map_size;
        let device = &ctx.device;
        let phong = PhongPass::new(device, format.wgpu());
        let doubling = DoublingPass::new(device, format.wgpu());
        let shadow = ShadowPass::new(device, shadow_map_size);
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
            )
        };
        let no_detail = DetailTexture {
            bind_group: bind(&phong.uniform_buf),
            width: 1,
            height: 1,
            max_value: 1.0,
            format: DetailFormat::Rgba16Float,
            scale: 1.0,
        };
        let eye_bind_group = bind(&phong.eye_uniform_buf);
        let target = Target::new(&ctx, width, height, format);
        Ok(Renderer {
            no_detail,
            eye_bind_group,
            ctx,
            format,
            width,
            height,
            target,
            phong,
            doubling,
            gbuffer: None,
            shadow,
            shadow_keys: [None; MAX_LIGHTS],
            // The first draw of each layer takes slice 0, which clears it.
            shadow_slices: [plan::SHADOW_DEPTH_SLICES - 1; MAX_LIGHTS],
            submissions: [None, None],
            caster_error_texels: shadows.caster_error_texels,
            sampler,
            eyes: None,
            surface: None,
        })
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
    pub fn shadow_map_size(&self) -> u32 {
        self.shadow.size
    }
    pub fn shadow_caster_error_texels(&self) -> f32 {
        self.caster_error_texels
    }

    fn upload_vertices(
        &self,
        vertices: &[Vertex],
        indices: &[[u32; 3]],
        bounds: Bounds,
        samples: Vec<([f32; 3], [f32; 3])>,
    ) -> Result<GpuMesh, Error> {
        check_buffer(
            &self.ctx,
            "positions",
            &format!("{} vertices", vertices.len()),
            std::mem::size_of_val(vertices) as u64,
        )?;
        check_buffer(
            &self.ctx,
            "indices",
            &format!("{} triangles", indices.len()),
            std::mem::size_of_val(indices) as u64,
        )?;
        let device = &self.ctx.device;
        let vertex_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("GpuMesh::vertex_buf"),
            contents: bytemuck::cast_slice(vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let index_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("GpuMesh::index_buf"),
            contents: bytemuck::cast_slice(indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let index_count = u32::try_from(indices.len() * 3)
            .map_err(|_| InputError::new("indices", "too many triangles for one draw"))?;
        let positions: Vec<[f32; 3]> = vertices.iter().map(|v| v.position).collect();
        let caster = caster::build(
            device,
            &positions,
            bytemuck::cast_slice(indices),
            bounds,
            self.shadow.size,
            self.caster_error_texels,
        )?;
        Ok(GpuMesh {
            vertex_buf,
            index_buf,
            index_count,
            caster,
            id: NEXT_MESH_ID.fetch_add(1, Ordering::Relaxed),
            samples,
            bounds,
            triangle_count: indices.len(),
            consistent_winding: false,
        })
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
        let step = mesh.positions.len().div_ceil(LIGHT_TEST_SAMPLES).max(1);
        let samples = (0..mesh.positions.len())
            .step_by(step)
            .map(|i| (mesh.positions[i], mesh.normals[i]))
            .collect();
        // Triangles reordered for the post-transform vertex cache: every
        // pass that draws the mesh (surface, lighting, shadow maps) runs the
        // vertex stage fewer times. The G-buffer keeps the mesh's order.
        let flat: Vec<u32> = mesh.indices.iter().flatten().copied().collect();
        let ordered: Vec<[u32; 3]> = meshopt::optimize_vertex_cache(&flat, vertices.len())
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect();
        let mut gpu = self.upload_vertices(&vertices, &ordered, mesh.bounds(), samples)?;
        gpu.consistent_winding = winding_agrees(mesh);
        Ok(gpu)
    }

    /// Places the eye highlights: one hemisphere of the cornea's radius per
    /// centre, facing `forward` (world). An empty list removes them.
    pub fn set_eyes(
        &mut self,
        centres: &[[f32; 3]],
        forward: [f32; 3],
        radius: f32,
    ) -> Result<(), Error> {
        if centres.is_empty() {
            self.eyes = None;
            return Ok(());
        }
        let f = Vec3::from_array(forward);
        if !f.is_finite() || f.length() == 0.0 {
            return Err(InputError::new(
                "forward",
                format!("expected a finite non-zero direction, got {forward:?}"),
            )
            .into());
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(InputError::new(
                "radius",
                format!("expected a positive radius, got {radius}"),
            )
            .into());
        }
        let mut vertices = Vec::new();
        let mut indices = Vec::new();
        for (k, c) in centres.iter().enumerate() {
            let c = Vec3::from_array(*c);
            if !c.is_finite() {
                return Err(InputError::new("eyes", format!("centre {k} is not finite")).into());
            }
            let (v, t) = hemisphere(c, f, radius);
            let base = vertices.len() as u32;
            indices.extend(t.into_iter().map(|tri| tri.map(|i| i + base)));
            vertices.extend(v);
        }
        let mut bounds = Bounds {
            min: Vec3::splat(f32::INFINITY),
            max: Vec3::splat(f32::NEG_INFINITY),
        };
        for v in &vertices {
            bounds.min = bounds.min.min(Vec3::from_array(v.position));
            bounds.max = bounds.max.max(Vec3::from_array(v.position));
        }
        self.eyes = Some(self.upload_vertices(&vertices, &indices, bounds, Vec::new())?);
        Ok(())
    }

    pub fn has_eyes(&self) -> bool {
        self.eyes.is_some()
    }

    /// Uploads a detail texture: `rgb` holds `height` rows of `width` RGB
    /// multipliers (linear, any value >= 0), stored as half floats.
    pub fn upload_detail(
        &self,
        width: u32,
        height: u32,
        rgb: &[f32],
    ) -> Result<DetailTexture, Error> {
        self.upload_detail_as(width, height, rgb, DetailFormat::Rgba16Float)
    }

    /// [`Renderer::upload_detail`] in a given storage format.
    pub fn upload_detail_as(
        &self,
        width: u32,
        height: u32,
        rgb: &[f32],
        format: DetailFormat,
    ) -> Result<DetailTexture, Error> {
        check_size(&self.ctx, "detail", width, height)?;
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected {
            return Err(InputError::new(
                "detail",
                format!(
                    "expected {width}x{height}x3 = {expected} values, got {}",
                    rgb.len()
                ),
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
        let max_value = rgb.iter().fold(0.0_f32, |m, &v| m.max(v));
        let scale = format.scale_for(max_value);
        // Multipliers over the scale (1 on half floats: exact), alpha 1.
        let rgba = rgb
            .chunks_exact(3)
            .flat_map(|c| [c[0] / scale, c[1] / scale, c[2] / scale, 1.0]);
        let (bytes, texture_format): (Vec<u8>, _) = match format {
            DetailFormat::Rgba16Float => (
                rgba.flat_map(|v| half::f16::from_f32(v).to_le_bytes())
                    .collect(),
                wgpu::TextureFormat::Rgba16Float,
            ),
            DetailFormat::Rgba8 => (
                rgba.map(|v| (v.sqrt() * 255.0).round().min(255.0) as u8)
                    .collect(),
                wgpu::TextureFormat::Rgba8Unorm,
            ),
        };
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
                format: texture_format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            &bytes,
        );
        let view = texture.create_view(&Default::default());
        Ok(DetailTexture {
            bind_group: self.phong.bind_group(
                device,
                &self.phong.uniform_buf,
                &view,
                &self.sampler,
                &self.shadow.array_view,
                &self.shadow.sampler,
            ),
            width,
            height,
            max_value,
            format,
            scale,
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

    /// Which passes a frame of `scene` on `mesh` runs, and why.
    /// Without a camera the mesh is taken to fill the image.
    pub fn plan(
        &self,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        camera: Option<&Camera>,
        scene: &Scene,
        options: &FrameOptions,
    ) -> Result<FramePlan, Error> {
        scene.validate()?;
        let force = options.force_all_passes;
        let mut passes = Vec::new();
        let mut lights = Vec::new();
        for (i, light) in scene.lights.iter().enumerate() {
            if light.is_dark() && !force {
                passes.push(PlannedPass {
                    pass: format!("light {i}"),
                    runs: false,
                    reason: "zero power: dropped".into(),
                });
            } else {
                lights.push(i);
            }
        }
        let centre = mesh.bounds.centre();
        let radius = mesh.bounds.radius();
        let mut shadows = Vec::new();
        if options.shadows {
            let mut layer = 0u32;
            for &i in &lights {
                let light = &scene.lights[i];
                let name = format!("shadow {i}");
                let used = light.casts_shadow;
                if !light.casts_shadow && !force {
                    passes.push(PlannedPass {
                        pass: name,
                        runs: false,
                        reason: "the light casts no shadow".into(),
                    });
                    continue;
                }
                let reaches = mesh.samples.is_empty() || plan::lights_mesh(light, &mesh.samples);
                if !reaches && !force {
                    passes.push(PlannedPass {
                        pass: name,
                        runs: false,
                        reason: "the light faces away from the mesh".into(),
                    });
                    continue;
                }
                let Some(m) = plan::shadow_from_world(light, centre, radius) else {
                    passes.push(PlannedPass {
                        pass: name,
                        runs: false,
                        reason: "the light is inside the mesh's bounds".into(),
                    });
                    continue;
                };
                let key = (mesh.id, light_key(light));
                let redraw = force || self.shadow_keys[layer as usize] != Some(key);
                let drawn = self.shadow_slices[layer as usize];
                let slice = if redraw {
                    (drawn + 1) % plan::SHADOW_DEPTH_SLICES
                } else {
                    drawn
                };
                passes.push(PlannedPass {
                    pass: name,
                    runs: redraw,
                    reason: if redraw {
                        format!(
                            "depth from the light into layer {layer} ({}² texels, depth slice \
                             {slice} of {}{}) of {}",
                            self.shadow.size,
                            plan::SHADOW_DEPTH_SLICES,
                            if slice == 0 { ", cleared" } else { "" },
                            caster_summary(mesh)
                        )
                    } else {
                        format!("layer {layer} still valid: mesh and light unchanged")
                    },
                });
                shadows.push(ShadowPlan {
                    light: i,
                    layer,
                    redraw,
                    slice,
                    shadow_from_world: plan::depth_slice(slice) * m,
                    normal_offset: 1.5 * plan::shadow_texel_world(radius, self.shadow.size),
                    used,
                });
                layer += 1;
            }
        }
        let shadowed = shadows.iter().any(|s| s.used);
        let pixels_per_triangle = plan::pixels_per_triangle(
            mesh.triangle_count,
            centre,
            radius,
            camera,
            (self.width * self.height) as f32,
        );
        let varyings = self.ctx.device.limits().max_inter_stage_shader_variables;
        let deferrable = varyings >= SCREEN_INTER_STAGE_VARIABLES;
        let deferred = options.lighting == Lighting::PerPixel
            && deferrable
            && match options.shading {
                Shading::Forward => false,
                Shading::Deferred => true,
                Shading::Auto => plan::deferred_pays(lights.len(), shadowed, pixels_per_triangle),
            };
        passes.push(PlannedPass {
            pass: "surface".into(),
            runs: deferred,
            reason: match (deferred, options.lighting, options.shading) {
                (false, Lighting::PerPixel, Shading::Deferred | Shading::Auto) if !deferrable => {
                    format!(
                        "forward lighting: the adapter passes {varyings} values between \
                         stages, deferred needs {SCREEN_INTER_STAGE_VARIABLES}"
                    )
                }
                (true, _, Shading::Deferred) => "normal and uv per pixel: deferred as asked".into(),
                (true, _, _) if shadowed => format!(
                    "normal and uv per pixel: {} light(s) with shadow maps, each \
                     looked up once a pixel",
                    lights.len()
                ),
                (true, _, _) => format!(
                    "normal and uv per pixel: {} light(s) on about {pixels_per_triangle:.0} \
                     pixels a triangle cost more lit forward",
                    lights.len()
                ),
                (false, Lighting::PerVertex, _) => "per-vertex lighting is forward".into(),
                (false, _, Shading::Forward) => "forward lighting as asked".into(),
                (false, _, _) => format!(
                    "{} unshadowed light(s) on about {pixels_per_triangle:.0} pixels a \
                     triangle: forward lighting is cheaper",
                    lights.len()
                ),
            },
        });
        passes.push(PlannedPass {
            pass: "lighting".into(),
            runs: true,
            reason: format!(
                "{}{} Phong, {} light(s){}{}",
                if deferred { "deferred " } else { "" },
                match options.lighting {
                    Lighting::PerPixel => "per-pixel",
                    Lighting::PerVertex => "per-vertex",
                },
                lights.len(),
                match detail {
                    Some(d) if d.format == DetailFormat::Rgba8 =>
                        format!(" x detail texture (8-bit, x{})", d.scale),
                    Some(_) => " x detail texture".into(),
                    None => String::new(),
                },
                if shadows.is_empty() {
                    String::new()
                } else {
                    format!(", {} shadowed", shadows.len())
                },
            ),
        });
        let eye_light = lights
            .iter()
            .any(|&i| scene.lights[i].specular.iter().any(|&v| v > 0.0));
        let eyes = options.eyes && self.eyes.is_some() && (eye_light || force);
        passes.push(PlannedPass {
            pass: "eyes".into(),
            runs: eyes,
            reason: if eyes {
                "two specular hemispheres, added".into()
            } else if !options.eyes {
                "not asked for".into()
            } else if self.eyes.is_none() {
                "no eyes set".into()
            } else {
                "no light has a specular part".into()
            },
        });
        let detail_max = detail.map_or(1.0, |d| d.max_value);
        let mut brightest = detail_max * plan::scene_bound(scene, &lights);
        if eyes {
            brightest += lights
                .iter()
                .map(|&i| {
                    scene.lights[i]
                        .specular
                        .iter()
                        .fold(0.0_f32, |m, &v| m.max(v))
                        * EYE_SPECULAR
                })
                .sum::<f32>();
        }
        let doubling_passes = match options.doubling_passes {
            Some(n) => n,
            None if self.format == TargetFormat::Rgba16Float => 0,
            None => plan::doubling_passes_for(brightest, MAX_DOUBLING_PASSES),
        };
        if doubling_passes > MAX_DOUBLING_PASSES {
            return Err(InputError::new(
                "doubling_passes",
                format!("at most {MAX_DOUBLING_PASSES}, got {doubling_passes}"),
            )
            .into());
        }
        passes.push(PlannedPass {
            pass: "doubling".into(),
            runs: doubling_passes > 0,
            reason: match options.doubling_passes {
                Some(n) => format!("{n} pass(es) as asked"),
                None if self.format == TargetFormat::Rgba16Float => "float target: nothing clamps before the end".into(),
                None => format!("{doubling_passes} pass(es): brightest texel x light = {brightest:.3} <= 2^{doubling_passes}"),
            },
        });
        Ok(FramePlan {
            doubling_passes,
            deferred,
            lights,
            shadows,
            eyes,
            passes,
        })
    }

    /// The lighting pass's uniforms. The exposure 2^-n of the doubling
    /// passes, times `gain` (the detail texture's scale), is folded into the
    /// ambient and the lights' colours (scaling by a power of two is exact).
    #[allow(clippy::too_many_arguments)]
    fn phong_frame(
        &self,
        mesh: &GpuMesh,
        camera: &Camera,
        scene: &Scene,
        plan: &FramePlan,
        material: &Material,
        ambient: [f32; 3],
        pcf_radius: u32,
        gain: f32,
    ) -> PhongFrame {
        let depth = camera.depth_range_for(mesh.bounds.centre(), mesh.bounds.radius());
        let m = material;
        let exposure = (-(plan.doubling_passes as f32)).exp2() * gain;
        let exposed = |a: [f32; 3], b: [f32; 3]| {
            [
                a[0] * b[0] * exposure,
                a[1] * b[1] * exposure,
                a[2] * b[2] * exposure,
            ]
        };
        let mut lights = [LightUniform::zeroed(); MAX_LIGHTS];
        for (slot, &i) in lights.iter_mut().zip(&plan.lights) {
            let light = &scene.lights[i];
            let position = match light.kind {
                LightKind::Point { position } => pad3(position, 1.0),
                LightKind::Directional { direction } => pad3(direction, 0.0),
            };
            let shadow = plan.shadows.iter().find(|s| s.light == i && s.used);
            // Fall-off x (d0/d)² + y: (d0², 0) with an attenuation distance, else (0, 1).
            let (x, y) = if light.attenuation_distance > 0.0 {
                (light.attenuation_distance.powi(2), 0.0)
            } else {
                (0.0, 1.0)
            };
            *slot = LightUniform {
                position,
                diffuse: pad3(exposed(light.diffuse, m.diffuse), x),
                specular: pad3(exposed(light.specular, m.specular), y),
                shadow_from_world: shadow
                    .map_or([[0.0; 4]; 4], |s| s.shadow_from_world.to_cols_array_2d()),
                shadow: match shadow {
                    Some(s) => [
                        s.layer as f32,
                        s.normal_offset,
                        pcf_radius as f32,
                        1.0 / self.shadow.size as f32,
                    ],
                    None => [-1.0, 0.0, 0.0, 0.0],
                },
            };
        }
        // A_m (scene ambient + the lights' ambient): constant over the mesh.
        let mut total_ambient = ambient;
        for &i in &plan.lights {
            for (t, a) in total_ambient.iter_mut().zip(scene.lights[i].ambient) {
                *t += a;
            }
        }
        PhongFrame {
            clip_from_world: camera.clip_from_world(depth).to_cols_array_2d(),
            world_from_clip: camera.world_from_clip(depth).to_cols_array_2d(),
            eye: pad3(camera.centre().as_vec3().to_array(), m.shininess),
            // 0^s: the specular power where r.v <= 0.
            ambient: pad3(
                exposed(total_ambient, m.ambient),
                if m.shininess == 0.0 { 1.0 } else { 0.0 },
            ),
            lights,
        }
    }

    /// Draws one frame into the target (no readback) and returns its plan.
    /// Returns once the work is submitted; [`Renderer::finish`] or
    /// [`Renderer::read_back`] wait.
    pub fn render(
        &mut self,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        camera: &Camera,
        scene: &Scene,
        options: &FrameOptions,
    ) -> Result<FramePlan, Error> {
        self.check_camera(camera)?;
        if options.read_back && self.target.queued.len() >= MAX_QUEUED_READBACKS {
            return Err(InputError::new(
                "read_back",
                format!(
                    "{MAX_QUEUED_READBACKS} frames are queued for readback already; \
                     read them back (or drop them) before queueing another"
                ),
            )
            .into());
        }
        let plan = self.plan(mesh, detail, Some(camera), scene, options)?;
        self.ctx.check_lost()?;
        let frame = self.phong_frame(
            mesh,
            camera,
            scene,
            &plan,
            &scene.material,
            scene.ambient,
            options.pcf_radius,
            detail.map_or(1.0, |d| d.scale),
        );
        self.ctx
            .queue
            .write_buffer(&self.phong.uniform_buf, 0, bytemuck::bytes_of(&frame));
        if plan.eyes {
            let eye_material = Material {
                ambient: [0.0; 3],
                diffuse: [0.0; 3],
                specular: [EYE_SPECULAR; 3],
                shininess: EYE_SHININESS,
            };
            if let Some(eyes) = &self.eyes {
                let eye_frame = self.phong_frame(
                    eyes,
                    camera,
                    scene,
                    &plan,
                    &eye_material,
                    [0.0; 3],
                    options.pcf_radius,
                    1.0,
                );
                // The eyes use the face's depth range: both are in one depth buffer.
                let eye_frame = PhongFrame {
                    clip_from_world: frame.clip_from_world,
                    ..eye_frame
                };
                self.ctx.queue.write_buffer(
                    &self.phong.eye_uniform_buf,
                    0,
                    bytemuck::bytes_of(&eye_frame),
                );
            }
        }
        for s in plan.shadows.iter().filter(|s| s.redraw) {
            let sf = gpu_data::ShadowFrame {
                clip_from_world: s.shadow_from_world.to_cols_array_2d(),
            };
            self.ctx.queue.write_buffer(
                &self.shadow.uniform_bufs[s.layer as usize],
                0,
                bytemuck::bytes_of(&sf),
            );
        }
        let stage = match (options.lighting, plan.deferred) {
            (Lighting::PerVertex, _) => Stage::PerVertex,
            (Lighting::PerPixel, false) => Stage::Forward,
            (Lighting::PerPixel, true) => Stage::Screen,
        };
        let key = passes::phong::PipelineKey {
            stage,
            lights: plan.lights.len() as u32,
            shadowed: plan.shadows.iter().any(|s| s.used),
            pcf_radius: options.pcf_radius,
            detail: detail.map(|d| d.format),
            additive: false,
            cull_back: mesh.consistent_winding && options.cull_back_faces,
        };
        let device = &self.ctx.device;
        let face_pipeline = self.phong.pipeline(device, key);
        let eye_pipeline = plan.eyes.then(|| {
            let eye_key = passes::phong::PipelineKey {
                additive: true,
                detail: None,
                stage: Stage::Forward,
                cull_back: false,
                ..key
            };
            self.phong.pipeline(device, eye_key)
        });
        let surface_pipeline = plan.deferred.then(|| {
            self.phong.pipeline(
                device,
                // The surface pass does no lighting.
                passes::phong::PipelineKey {
                    stage: Stage::Surface,
                    lights: 0,
                    shadowed: false,
                    pcf_radius: 0,
                    detail: None,
                    ..key
                },
            )
        });
        if plan.deferred && self.surface.is_none() {
            let view = texture_2d(
                device,
                "Renderer::surface",
                self.width,
                self.height,
                SURFACE_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            )
            .create_view(&Default::default());
            let group = self
                .phong
                .surface_bind_group(device, &view, &self.target.depth_view);
            self.surface = Some((view, group));
        }
        let bind_group = &detail.unwrap_or(&self.no_detail).bind_group;
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("Renderer::frame"),
            });
        for s in plan.shadows.iter().filter(|s| s.redraw) {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("ShadowPass"),
                color_attachments: &[],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.shadow.layer_views[s.layer as usize],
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
            pass.set_pipeline(&self.shadow.pipeline);
            pass.set_bind_group(0, &self.shadow.bind_groups[s.layer as usize], &[]);
            let caster = &mesh.caster;
            // A mesh of degenerate triangles simplifies to none: its map stays clear.
            if caster.index_count > 0 {
                pass.set_vertex_buffer(0, caster.vertex_buf.slice(..));
                pass.set_index_buffer(caster.index_buf.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..caster.index_count, 0, 0..1);
            }
        }
        if let (Some(surface_pipeline), Some((surface_view, _))) =
            (&surface_pipeline, &self.surface)
        {
            let mut pass = begin_cleared_pass(
                &mut encoder,
                "SurfacePass",
                surface_view,
                &self.target.depth_view,
                Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
            );
            pass.set_pipeline(surface_pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.set_vertex_buffer(0, mesh.vertex_buf.slice(..));
            pass.set_index_buffer(mesh.index_buf.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..mesh.index_count, 0, 0..1);
        }
        {
            let mut pass = begin_cleared_pass(
                &mut encoder,
                "PhongPass",
                &self.target.color_view,
                &self.target.depth_view,
                // Deferred: the surface pass's depth, read only (tested
                // against and sampled at once).
                (!plan.deferred).then_some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
            );
            pass.set_pipeline(&face_pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            match &self.surface {
                Some((_, surface_group)) if plan.deferred => {
                    pass.set_bind_group(1, surface_group, &[]);
                    pass.draw(0..3, 0..1);
                }
                _ => {
                    pass.set_vertex_buffer(0, mesh.vertex_buf.slice(..));
                    pass.set_index_buffer(mesh.index_buf.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..mesh.index_count, 0, 0..1);
                }
            }
            if let (Some(eye_pipeline), Some(eyes)) = (&eye_pipeline, &self.eyes) {
                pass.set_pipeline(eye_pipeline);
                pass.set_bind_group(0, &self.eye_bind_group, &[]);
                pass.set_vertex_buffer(0, eyes.vertex_buf.slice(..));
                pass.set_index_buffer(eyes.index_buf.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..eyes.index_count, 0, 0..1);
            }
            // The doubling passes blend onto what this pass drew: in the same
            // render pass they cost no extra load and store of the target.
            if plan.doubling_passes > 0 {
                pass.set_pipeline(&self.doubling.pipeline);
                for _ in 0..plan.doubling_passes {
                    pass.draw(0..3, 0..1);
                }
            }
        }
        let staging = options.read_back.then(|| {
            let i = self.target.free_staging(&self.ctx.device, self.format);
            self.target.stagings[i].record_copy(&mut encoder, &self.target.color);
            i
        });
        let submission = self.ctx.queue.submit([encoder.finish()]);
        if let Some(i) = staging {
            self.target.queued.push_back((i, submission.clone()));
        }
        self.submissions = [self.submissions[1].take(), Some(submission)];
        for s in &plan.shadows {
            self.shadow_keys[s.layer as usize] = Some((mesh.id, light_key(&scene.lights[s.light])));
            self.shadow_slices[s.layer as usize] = s.slice;
        }
        Ok(plan)
    }

    /// Waits for the frames submitted so far.
    pub fn finish(&self) -> Result<(), Error> {
        self.ctx.wait("frame")?;
        Ok(())
    }

    /// Waits for the frames submitted before the last one, leaving the
    /// last in flight: the pacing of a pipeline one frame deep, where the
    /// CPU records frame n + 1 while frame n draws.
    pub fn finish_previous(&self) -> Result<(), Error> {
        if let Some(index) = &self.submissions[0] {
            self.ctx.wait_for("frame", Some(index.clone()))?;
        }
        Ok(())
    }

    /// Frames queued by [`FrameOptions::read_back`] and not read back yet.
    pub fn queued_readbacks(&self) -> usize {
        self.target.queued.len()
    }

    /// Forgets the queued frames without reading them.
    pub fn drop_queued_readbacks(&mut self) {
        self.target.queued.clear();
    }

    /// The staging buffer a read takes, and the submission to wait for:
    /// the oldest (or newest) queued frame, or else the last frame, copied
    /// now.
    fn next_readback(&mut self, take: Take) -> (usize, wgpu::SubmissionIndex) {
        let queued = match take {
            Take::Oldest => self.target.queued.pop_front(),
            Take::Newest => self.target.queued.pop_back(),
        };
        if let Some(queued) = queued {
            return queued;
        }
        let i = self.target.free_staging(&self.ctx.device, self.format);
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("Renderer::read_back"),
            });
        self.target.stagings[i].record_copy(&mut encoder, &self.target.color);
        (i, self.ctx.queue.submit([encoder.finish()]))
    }

    /// Copies a frame back in the target's own format, rows top to
    /// bottom, unconverted: 4 bytes a pixel on RGBA8, 4 little-endian f16
    /// on RGBA16F. The cheapest readback (no conversion, a quarter or half
    /// of the float32 image's bytes). Which frame: see [`Renderer::read_back`].
    pub fn read_back_native(&mut self) -> Result<NativeImage, Error> {
        self.read_back_native_taking(Take::Oldest)
    }

    /// Copies a frame back: RGBA f32, rows top to bottom. The frame is the
    /// oldest one queued by [`FrameOptions::read_back`], or the last frame
    /// drawn when none is queued. Waits for that frame only: later frames
    /// may still be drawing.
    pub fn read_back(&mut self) -> Result<Image, Error> {
        self.read_back_taking(Take::Oldest)
    }

    /// [`Renderer::read_back_native`] of the queued frame `take` says.
    pub fn read_back_native_taking(&mut self, take: Take) -> Result<NativeImage, Error> {
        let (i, index) = self.next_readback(take);
        Ok(NativeImage {
            width: self.width,
            height: self.height,
            format: self.format,
            bytes: self.target.stagings[i].read(&self.ctx, index)?,
        })
    }

    /// [`Renderer::read_back`] of the queued frame `take` says.
    pub fn read_back_taking(&mut self, take: Take) -> Result<Image, Error> {
        let (i, index) = self.next_readback(take);
        let staging = &self.target.stagings[i];
        let mut data: Vec<f32> = Vec::with_capacity((staging.width * staging.height * 4) as usize);
        match self.format {
            TargetFormat::Rgba8 => staging.read_rows(&self.ctx, index, |row| {
                data.extend(row.iter().map(|&b| f32::from(b) / 255.0));
            })?,
            TargetFormat::Rgba16Float => staging.read_rows(&self.ctx, index, |row| {
                data.extend(
                    row.chunks_exact(2)
                        .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()),
                );
            })?,
        }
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
