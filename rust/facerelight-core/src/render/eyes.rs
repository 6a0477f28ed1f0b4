//! The eye highlights (section 5): a specular hemisphere of the cornea's
//! radius over each eye, added on top of the face. A per-face resource
//! like the mesh and its detail texture (see [`super::Face`]).

use glam::Vec3;

use crate::error::{Error, InputError};
use crate::mesh::Bounds;
use crate::scene::{DiffuseModel, Material, SpecularModel, SKIN_F0};

use super::gpu_data::Vertex;
use super::resources::{upload_vertices, GpuMesh};
use super::Renderer;

/// The cornea's radius (section 5, 7.8 mm) and the highlights' material.
pub const CORNEA_RADIUS_MM: f32 = 7.8;
pub const EYE_SHININESS: f32 = 2000.0;
pub const EYE_SPECULAR: f32 = 1.0;
/// Vertices of each eye hemisphere (section 5: 256).
pub const EYE_VERTICES: usize = 256;

/// The material of the highlights: specular only.
pub const EYE_MATERIAL: Material = Material {
    ambient: [0.0; 3],
    diffuse: [0.0; 3],
    specular: [EYE_SPECULAR; 3],
    shininess: EYE_SHININESS,
    specular_model: SpecularModel::Phong,
    diffuse_model: DiffuseModel::Lambert,
    roughness: 0.5,
    f0: SKIN_F0,
    untinted_specular: false,
    untinted_knee: 0.0,
};

/// A face's eye hemispheres on the GPU (see `Renderer::upload_eyes`).
pub struct GpuEyes {
    pub(crate) mesh: GpuMesh,
}

impl GpuEyes {
    /// How many eyes (hemispheres) there are.
    pub fn count(&self) -> usize {
        self.mesh.triangle_count / HEMISPHERE_TRIANGLES
    }
}

const RINGS: usize = 15;
const SEGMENTS: usize = (EYE_VERTICES - 1) / RINGS;
/// Triangles of one hemisphere: a fan round the pole, two per quad below.
const HEMISPHERE_TRIANGLES: usize = SEGMENTS + 2 * SEGMENTS * (RINGS - 1);

/// A hemisphere of `EYE_VERTICES` vertices around `axis`, radial normals.
fn hemisphere(centre: Vec3, axis: Vec3, radius: f32) -> (Vec<Vertex>, Vec<[u32; 3]>) {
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

/// The eyes' hemispheres, ready to upload.
pub(crate) struct EyeGeometry {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<[u32; 3]>,
    pub bounds: Bounds,
}

/// The hemispheres of `radius` round `centres`, facing `forward` (world),
/// and their bounds. Checks the arguments (at least one centre).
pub(crate) fn eye_geometry(
    centres: &[[f32; 3]],
    forward: [f32; 3],
    radius: f32,
) -> Result<EyeGeometry, Error> {
    if centres.is_empty() {
        return Err(InputError::new("eyes", "expected at least one eye centre").into());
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
    Ok(EyeGeometry {
        vertices,
        indices,
        bounds,
    })
}

impl Renderer {
    /// Uploads a face's eye highlights: one hemisphere of the cornea's
    /// radius per centre (at least one), facing `forward` (world).
    pub fn upload_eyes(
        &self,
        centres: &[[f32; 3]],
        forward: [f32; 3],
        radius: f32,
    ) -> Result<GpuEyes, Error> {
        let g = eye_geometry(centres, forward, radius)?;
        let spec = self.caster_spec();
        let mesh = upload_vertices(&self.ctx, spec, &g.vertices, &g.indices, g.bounds, vec![])?;
        Ok(GpuEyes { mesh })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hemisphere_has_the_papers_vertex_count() {
        let (v, t) = hemisphere(Vec3::ZERO, Vec3::Z, 1.0);
        assert_eq!(v.len(), 1 + RINGS * SEGMENTS);
        assert!(v.len() <= EYE_VERTICES);
        assert_eq!(t.len(), HEMISPHERE_TRIANGLES);
    }

    #[test]
    fn eye_geometry_checks_its_arguments() {
        assert!(eye_geometry(&[], [0.0, 0.0, 1.0], 1.0).is_err());
        assert!(eye_geometry(&[[0.0; 3]], [0.0; 3], 1.0).is_err());
        assert!(eye_geometry(&[[0.0; 3]], [0.0, 0.0, 1.0], 0.0).is_err());
        assert!(eye_geometry(&[[f32::NAN, 0.0, 0.0]], [0.0, 0.0, 1.0], 1.0).is_err());
        let g = eye_geometry(&[[0.0; 3], [10.0, 0.0, 0.0]], [0.0, 0.0, 1.0], 1.0).unwrap();
        assert_eq!(g.indices.len(), 2 * HEMISPHERE_TRIANGLES);
        assert_eq!(g.vertices.len(), 2 * (1 + RINGS * SEGMENTS));
        assert!(g.bounds.max.x > 10.5 && g.bounds.min.x < -0.5);
        assert!(g.bounds.max.z <= 1.0 + 1e-6 && g.bounds.min.z >= -1e-6);
    }
}
