//! The mesh as drawn into shadow maps: positions only, and simplified as far
//! as the shadow map cannot tell.
//!
//! On a software rasterizer a shadow map's cost is mostly per triangle (each
//! one is set up, binned and shaded per 4×4 block it touches), not per
//! texel. A caster that departs from the mesh by less than a shadow-map
//! texel casts the same shadows to the map's precision, and the lighting
//! pass already offsets receivers along their normal by
//! [`plan::NORMAL_OFFSET_TEXELS`] (1.5 texels), so it adds no acne either. meshoptimizer's edge collapse (open border locked,
//! so silhouettes at the scan's edge stay) removes what lies within that
//! bound.

use wgpu::util::DeviceExt;

use crate::error::{Error, InputError};
use crate::mesh::Bounds;

use super::plan;

/// Default bound of the caster's departure from the mesh, in shadow-map
/// texels. At one texel the ray-cast test of the sample face finds the same
/// shadows as with the full mesh; at two some lit points start to shadow
/// themselves (see `tests/test_engine.py`). It must stay below
/// [`plan::NORMAL_OFFSET_TEXELS`].
pub const DEFAULT_CASTER_ERROR_TEXELS: f32 = 1.0;

/// A mesh's shadow caster on the GPU.
pub struct ShadowCaster {
    pub(crate) vertex_buf: wgpu::Buffer,
    pub(crate) index_buf: wgpu::Buffer,
    pub(crate) index_count: u32,
    /// Triangles drawn into each shadow map.
    pub triangles: usize,
    /// The caster's triangles (indices into the mesh's positions), kept so
    /// that its departure from the mesh can be measured.
    pub indices: Vec<u32>,
    /// meshoptimizer's estimate of the caster's largest departure from the
    /// mesh, in the mesh's (world) units (0 when it is the mesh itself).
    pub error_world: f32,
}

/// Checks a caster bound in texels: finite and not negative.
pub fn check_error_texels(texels: f32) -> Result<(), InputError> {
    if texels.is_finite() && texels >= 0.0 {
        Ok(())
    } else {
        Err(InputError::new(
            "shadow_caster_error",
            format!("expected a finite number of texels >= 0 (0: the full mesh), got {texels}"),
        ))
    }
}

/// Builds the caster of a mesh of `positions` and `indices` whose shadow
/// maps have `map_size`² texels over its bounding sphere, departing from it
/// by at most `error_texels` texels (0: the mesh as it is).
pub(crate) fn build(
    device: &wgpu::Device,
    positions: &[[f32; 3]],
    indices: &[u32],
    bounds: Bounds,
    map_size: u32,
    error_texels: f32,
) -> Result<ShadowCaster, Error> {
    check_error_texels(error_texels)?;
    let bound = error_texels * plan::shadow_texel_world(bounds.radius(), map_size);
    let (kept, error_world) = if bound > 0.0 && !indices.is_empty() {
        let adapter = meshopt::VertexDataAdapter::new(
            bytemuck::cast_slice(positions),
            std::mem::size_of::<[f32; 3]>(),
            0,
        )
        .map_err(|e| InputError::new("positions", format!("not usable by the simplifier: {e}")))?;
        // meshoptimizer's errors are relative to this scale.
        let scale = meshopt::simplify_scale(&adapter);
        let mut relative = 0.0;
        let simplified = meshopt::simplify(
            indices,
            &adapter,
            0,
            bound / scale.max(f32::MIN_POSITIVE),
            meshopt::SimplifyOptions::LockBorder,
            Some(&mut relative),
        );
        (
            meshopt::optimize_vertex_cache(&simplified, positions.len()),
            relative * scale,
        )
    } else {
        (indices.to_vec(), 0.0)
    };
    let index_count = u32::try_from(kept.len())
        .map_err(|_| InputError::new("indices", "too many triangles for one draw"))?;
    let vertex_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("ShadowCaster::vertex_buf"),
        contents: bytemuck::cast_slice(positions),
        usage: wgpu::BufferUsages::VERTEX,
    });
    let index_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("ShadowCaster::index_buf"),
        contents: bytemuck::cast_slice(&kept),
        usage: wgpu::BufferUsages::INDEX,
    });
    Ok(ShadowCaster {
        vertex_buf,
        index_buf,
        index_count,
        triangles: kept.len() / 3,
        indices: kept,
        error_world,
    })
}
