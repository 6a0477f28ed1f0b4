//! Triangle meshes: validation, vertex normals, OBJ loading.
//!
//! Texture coordinates follow the image convention used everywhere in the
//! project: (0, 0) is the top-left corner of the texture, v grows downwards.
//! OBJ files store v upwards; [`Mesh::load_obj`] flips it.

use std::path::Path;

use glam::Vec3;

use crate::error::{Error, InputError, IoError};

/// An indexed triangle mesh with one normal and one UV per vertex.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub indices: Vec<[u32; 3]>,
}

/// Axis-aligned bounds and the bounding sphere derived from them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min: Vec3,
    pub max: Vec3,
}

impl Bounds {
    pub fn centre(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
    pub fn radius(&self) -> f32 {
        (self.max - self.min).length() * 0.5
    }
}

impl Mesh {
    /// Builds a mesh, computing normals when `normals` is `None` and using
    /// zero UVs when `uvs` is `None`; validates everything.
    pub fn new(
        positions: Vec<[f32; 3]>,
        normals: Option<Vec<[f32; 3]>>,
        uvs: Option<Vec<[f32; 2]>>,
        indices: Vec<[u32; 3]>,
    ) -> Result<Self, InputError> {
        let n = positions.len();
        let mut mesh = Mesh {
            normals: Vec::new(),
            uvs: uvs.unwrap_or_else(|| vec![[0.0, 0.0]; n]),
            positions,
            indices,
        };
        mesh.validate_topology()?;
        mesh.normals = match normals {
            Some(normals) => normals,
            None => mesh.vertex_normals(),
        };
        mesh.validate()?;
        Ok(mesh)
    }

    fn validate_topology(&self) -> Result<(), InputError> {
        let n = self.positions.len();
        if n == 0 {
            return Err(InputError::new("positions", "the mesh has no vertices"));
        }
        if self.indices.is_empty() {
            return Err(InputError::new("indices", "the mesh has no triangles"));
        }
        if u32::try_from(n).is_err() {
            return Err(InputError::new(
                "positions",
                format!("{n} vertices is more than 32-bit indices can address"),
            ));
        }
        if let Some((i, p)) = self
            .positions
            .iter()
            .enumerate()
            .find(|(_, p)| p.iter().any(|v| !v.is_finite()))
        {
            return Err(InputError::new(
                "positions",
                format!("vertex {i} is not finite: {p:?}"),
            ));
        }
        if let Some((t, tri)) = self
            .indices
            .iter()
            .enumerate()
            .find(|(_, tri)| tri.iter().any(|&i| i as usize >= n))
        {
            return Err(InputError::new(
                "indices",
                format!(
                    "triangle {t} = {tri:?} refers past the last vertex ({})",
                    n - 1
                ),
            ));
        }
        Ok(())
    }

    /// Checks sizes, finiteness and index range of every attribute.
    pub fn validate(&self) -> Result<(), InputError> {
        self.validate_topology()?;
        let n = self.positions.len();
        if self.normals.len() != n {
            return Err(InputError::new(
                "normals",
                format!(
                    "expected {n} normals (one per vertex), got {}",
                    self.normals.len()
                ),
            ));
        }
        if self.uvs.len() != n {
            return Err(InputError::new(
                "uvs",
                format!(
                    "expected {n} texture coordinates (one per vertex), got {}",
                    self.uvs.len()
                ),
            ));
        }
        if let Some(i) = self
            .normals
            .iter()
            .position(|v| v.iter().any(|c| !c.is_finite()))
        {
            return Err(InputError::new(
                "normals",
                format!("normal {i} is not finite"),
            ));
        }
        if let Some(i) = self
            .uvs
            .iter()
            .position(|v| v.iter().any(|c| !c.is_finite()))
        {
            return Err(InputError::new(
                "uvs",
                format!("texture coordinate {i} is not finite"),
            ));
        }
        Ok(())
    }

    /// Area-weighted vertex normals from the triangle winding
    /// (counter-clockwise seen from outside gives outward normals).
    /// A vertex on no triangle, or only on degenerate ones, gets +z.
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        let mut acc = vec![Vec3::ZERO; self.positions.len()];
        for tri in &self.indices {
            let [a, b, c] = tri.map(|i| Vec3::from_array(self.positions[i as usize]));
            // Unnormalised: its length is twice the triangle's area.
            let n = (b - a).cross(c - a);
            for &i in tri {
                acc[i as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| n.try_normalize().unwrap_or(Vec3::Z).to_array())
            .collect()
    }

    pub fn bounds(&self) -> Bounds {
        let mut min = Vec3::splat(f32::INFINITY);
        let mut max = Vec3::splat(f32::NEG_INFINITY);
        for p in &self.positions {
            let p = Vec3::from_array(*p);
            min = min.min(p);
            max = max.max(p);
        }
        Bounds { min, max }
    }

    pub fn triangle_count(&self) -> usize {
        self.indices.len()
    }

    /// Loads an OBJ file (all its objects merged). Normals from the file are
    /// used when every vertex has one, otherwise computed; v is flipped to
    /// the image convention.
    pub fn load_obj(path: &Path) -> Result<Self, Error> {
        let shown = path.display().to_string();
        if !path.is_file() {
            return Err(IoError::NotFound { path: shown }.into());
        }
        let opts = tobj::LoadOptions {
            single_index: true,
            triangulate: true,
            ignore_points: true,
            ignore_lines: true,
        };
        let (models, _materials) = tobj::load_obj(path, &opts).map_err(|e| IoError::Format {
            path: shown.clone(),
            message: format!("not a readable OBJ file: {e}"),
        })?;
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut uvs = Vec::new();
        let mut indices = Vec::new();
        let mut all_normals = true;
        for model in models {
            let m = model.mesh;
            let base = u32::try_from(positions.len()).map_err(|_| IoError::Format {
                path: shown.clone(),
                message: "too many vertices".into(),
            })?;
            let count = m.positions.len() / 3;
            positions.extend(m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
            if m.normals.len() == count * 3 {
                normals.extend(m.normals.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
            } else {
                all_normals = false;
            }
            if m.texcoords.len() == count * 2 {
                uvs.extend(m.texcoords.chunks_exact(2).map(|t| [t[0], 1.0 - t[1]]));
            } else {
                uvs.extend(std::iter::repeat_n([0.0, 0.0], count));
            }
            indices.extend(
                m.indices
                    .chunks_exact(3)
                    .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
            );
        }
        let normals = (all_normals && !normals.is_empty()).then_some(normals);
        Mesh::new(positions, normals, Some(uvs), indices).map_err(|e| {
            IoError::Format {
                path: shown,
                message: e.to_string(),
            }
            .into()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_meshes() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(Mesh::new(p.clone(), None, None, vec![[0, 1, 2]]).is_ok());
        let e = Mesh::new(p.clone(), None, None, vec![[0, 1, 3]]).unwrap_err();
        assert_eq!(e.arg, "indices");
        let e = Mesh::new(vec![], None, None, vec![]).unwrap_err();
        assert_eq!(e.arg, "positions");
        let mut bad = p.clone();
        bad[1][2] = f32::NAN;
        assert_eq!(
            Mesh::new(bad, None, None, vec![[0, 1, 2]]).unwrap_err().arg,
            "positions"
        );
        let e = Mesh::new(p, Some(vec![[0.0, 0.0, 1.0]]), None, vec![[0, 1, 2]]).unwrap_err();
        assert_eq!(e.arg, "normals");
    }

    #[test]
    fn ccw_triangle_faces_plus_z() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let m = Mesh::new(p, None, None, vec![[0, 1, 2]]).expect("valid");
        assert_eq!(m.normals[0], [0.0, 0.0, 1.0]);
    }
}
