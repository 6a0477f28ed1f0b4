//! A face's resources on the GPU: its mesh (with the facts the planner
//! needs and its shadow caster) and its detail texture.

use std::sync::atomic::{AtomicU64, Ordering};

use glam::Vec3;
use wgpu::util::DeviceExt;

use crate::error::{Error, InputError};
use crate::gpu::GpuContext;
use crate::mesh::{Bounds, Mesh};
use crate::occlusion::OcclusionMap;

use super::caster::{self, ShadowCaster};
use super::gpu_data::Vertex;
use super::limits::{check_buffer, check_size};
use super::options::DetailFormat;
use super::plan::{DetailFacts, MeshFacts};
use super::Renderer;

/// A mesh on the GPU.
pub struct GpuMesh {
    pub(crate) vertex_buf: wgpu::Buffer,
    pub(crate) index_buf: wgpu::Buffer,
    pub(crate) index_count: u32,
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

impl GpuMesh {
    /// What the planner needs of the mesh.
    pub fn facts(&self) -> MeshFacts<'_> {
        MeshFacts {
            id: self.id,
            bounds: self.bounds,
            triangle_count: self.triangle_count,
            samples: &self.samples,
            caster_triangles: self.caster.triangles,
            caster_error_world: self.caster.error_world,
        }
    }

    /// Unique per upload (the key of its shadow maps).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Whether back faces may be culled: asked for, and the mesh's winding
    /// agrees with its normals.
    pub(crate) fn culls_back_faces(&self, cull_back_faces: bool) -> bool {
        self.consistent_winding && cull_back_faces
    }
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

/// Ids of uploads (meshes and detail textures), unique in the process; 0
/// is none.
static NEXT_UPLOAD_ID: AtomicU64 = AtomicU64::new(1);

/// At most this many vertices are kept to test whether a light reaches the mesh.
const LIGHT_TEST_SAMPLES: usize = 4096;

/// How uploaded meshes' shadow casters are built: the renderer's shadow
/// maps' size and the caster's bound in their texels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CasterSpec {
    pub map_size: u32,
    pub error_texels: f32,
}

/// Uploads `vertices` and `indices` (checked against the device's buffer
/// limit) with their shadow caster.
pub(crate) fn upload_vertices(
    ctx: &GpuContext,
    caster_spec: CasterSpec,
    vertices: &[Vertex],
    indices: &[[u32; 3]],
    bounds: Bounds,
    samples: Vec<([f32; 3], [f32; 3])>,
) -> Result<GpuMesh, Error> {
    check_buffer(
        ctx,
        "positions",
        &format!("{} vertices", vertices.len()),
        std::mem::size_of_val(vertices) as u64,
    )?;
    check_buffer(
        ctx,
        "indices",
        &format!("{} triangles", indices.len()),
        std::mem::size_of_val(indices) as u64,
    )?;
    let device = &ctx.device;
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
        caster_spec.map_size,
        caster_spec.error_texels,
    )?;
    Ok(GpuMesh {
        vertex_buf,
        index_buf,
        index_count,
        caster,
        id: NEXT_UPLOAD_ID.fetch_add(1, Ordering::Relaxed),
        samples,
        bounds,
        triangle_count: indices.len(),
        consistent_winding: false,
    })
}

/// Uploads a (validated) mesh.
pub(crate) fn upload_mesh(
    ctx: &GpuContext,
    caster_spec: CasterSpec,
    mesh: &Mesh,
) -> Result<GpuMesh, Error> {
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
    let mut gpu = upload_vertices(
        ctx,
        caster_spec,
        &vertices,
        &ordered,
        mesh.bounds(),
        samples,
    )?;
    gpu.consistent_winding = winding_agrees(mesh);
    Ok(gpu)
}

/// Which uniforms a bind group of a detail texture reads.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Buffers {
    /// The frame's.
    Frame,
    /// Those of the pass that draws the static shade.
    Kept,
}

/// A detail texture on the GPU, bound for the lighting pass.
pub struct DetailTexture {
    pub(crate) bind_group: wgpu::BindGroup,
    /// The same textures with the static shade's uniforms: the pass that
    /// draws it divides the specular terms by the detail (UNTINTED_SPECULAR).
    pub(crate) kept_bind_group: wgpu::BindGroup,
    pub width: u32,
    pub height: u32,
    /// The largest multiplier in the texture (for the doubling planner).
    pub max_value: f32,
    pub format: DetailFormat,
    /// The texture holds multipliers / `scale` (see [`DetailFormat`]); the
    /// lighting pass multiplies its lights by `scale` instead (a power of
    /// two: exact).
    pub scale: f32,
    /// An occlusion texture is bound with it (see [`crate::occlusion`]):
    /// frames with a spherical-harmonic ambient weight it by occlusion.
    pub occlusion: bool,
    /// Unique to this upload (see [`DetailFacts::id`]).
    pub id: u64,
}

impl DetailTexture {
    /// What the planner needs of the texture.
    pub fn facts(&self) -> DetailFacts {
        DetailFacts {
            format: self.format,
            scale: self.scale,
            max_value: self.max_value,
            occlusion: self.occlusion,
            id: self.id,
        }
    }
}

/// Uploads `rgb` (`height` rows of `width` RGB multipliers, linear, any
/// value >= 0) stored as `format`, and `occlusion` when given; `bind`
/// makes the lighting pass's bind groups (the frame's and the static
/// shade's) of the texture's view and the occlusion's (None: the renderer's
/// blank one).
pub(crate) fn upload_detail(
    ctx: &GpuContext,
    width: u32,
    height: u32,
    rgb: &[f32],
    format: DetailFormat,
    occlusion: Option<&OcclusionMap>,
    bind: impl Fn(&wgpu::TextureView, Option<&wgpu::TextureView>, Buffers) -> wgpu::BindGroup,
) -> Result<DetailTexture, Error> {
    check_size(ctx, "detail", width, height)?;
    let occlusion_view = occlusion
        .map(|map| upload_occlusion(ctx, map))
        .transpose()?;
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
    let (bytes, texture_format) = encode_detail(rgb, format, scale);
    let texture = ctx.device.create_texture_with_data(
        &ctx.queue,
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
        bind_group: bind(&view, occlusion_view.as_ref(), Buffers::Frame),
        kept_bind_group: bind(&view, occlusion_view.as_ref(), Buffers::Kept),
        width,
        height,
        max_value,
        format,
        scale,
        occlusion: occlusion_view.is_some(),
        id: NEXT_UPLOAD_ID.fetch_add(1, Ordering::Relaxed),
    })
}

/// An occlusion texture (`(A b, A)` per texel, see [`crate::occlusion`])
/// on the GPU as half floats.
fn upload_occlusion(ctx: &GpuContext, map: &OcclusionMap) -> Result<wgpu::TextureView, Error> {
    check_size(ctx, "occlusion", map.width, map.height)?;
    if map.texels.len() != map.width as usize * map.height as usize {
        return Err(InputError::new(
            "occlusion",
            format!(
                "expected {}x{} texels, got {}",
                map.width,
                map.height,
                map.texels.len()
            ),
        )
        .into());
    }
    if let Some(t) = map
        .texels
        .iter()
        .find(|t| t.iter().any(|v| !v.is_finite()) || !(0.0..=1.0).contains(&t[3]))
    {
        return Err(InputError::new(
            "occlusion",
            format!("texels must be finite with an occlusion in [0, 1], found {t:?}"),
        )
        .into());
    }
    let bytes: Vec<u8> = map
        .texels
        .iter()
        .flat_map(|t| t.iter().flat_map(|&v| half::f16::from_f32(v).to_le_bytes()))
        .collect();
    let texture = ctx.device.create_texture_with_data(
        &ctx.queue,
        &wgpu::TextureDescriptor {
            label: Some("DetailTexture::occlusion"),
            size: wgpu::Extent3d {
                width: map.width,
                height: map.height,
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
        &bytes,
    );
    Ok(texture.create_view(&Default::default()))
}

/// The texels of RGB multipliers over `scale` (1 on half floats: exact),
/// alpha 1, as `format` stores them: little-endian halves, or the square
/// root in 8 bits (see [`DetailFormat::Rgba8`]).
fn encode_detail(rgb: &[f32], format: DetailFormat, scale: f32) -> (Vec<u8>, wgpu::TextureFormat) {
    let rgba = rgb
        .chunks_exact(3)
        .flat_map(|c| [c[0] / scale, c[1] / scale, c[2] / scale, 1.0]);
    match format {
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
    }
}

impl Renderer {
    pub(crate) fn caster_spec(&self) -> CasterSpec {
        CasterSpec {
            map_size: self.shadow.size,
            error_texels: self.caster_error_texels,
        }
    }

    /// Uploads a (validated) mesh.
    pub fn upload_mesh(&self, mesh: &Mesh) -> Result<GpuMesh, Error> {
        upload_mesh(&self.ctx, self.caster_spec(), mesh)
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
        self.upload_detail_with(width, height, rgb, format, None)
    }

    /// [`Renderer::upload_detail_as`] with the face's occlusion texture
    /// (see [`crate::occlusion::bake_occlusion`]), in the same uv space.
    pub fn upload_detail_with(
        &self,
        width: u32,
        height: u32,
        rgb: &[f32],
        format: DetailFormat,
        occlusion: Option<&OcclusionMap>,
    ) -> Result<DetailTexture, Error> {
        upload_detail(
            &self.ctx,
            width,
            height,
            rgb,
            format,
            occlusion,
            |view, occlusion_view, buffers| {
                self.phong.bind_group(
                    &self.ctx.device,
                    match buffers {
                        Buffers::Frame => &self.phong.uniform_buf,
                        Buffers::Kept => &self.kept_uniform_buf,
                    },
                    view,
                    &self.sampler,
                    &self.shadow.array_view,
                    &self.shadow.sampler,
                    occlusion_view.unwrap_or(&self.blank_view),
                )
            },
        )
    }
}
