//! `GpuMesh`: a mesh uploaded to the GPU, with its shadow caster.

use numpy::PyArray2;
use pyo3::prelude::*;

use facerelight_core as core;

use crate::conversions::array2;

#[pyclass(module = "facerelight._core", frozen)]
pub struct GpuMesh {
    pub inner: core::render::GpuMesh,
}

#[pymethods]
impl GpuMesh {
    #[getter]
    fn triangle_count(&self) -> usize {
        self.inner.triangle_count
    }

    /// Triangles its shadow maps draw (its shadow caster).
    #[getter]
    fn caster_triangles(&self) -> usize {
        self.inner.caster.triangles
    }

    /// The shadow caster's largest departure from the mesh, in mesh units
    /// (the renderer's bound is in shadow-map texels).
    #[getter]
    fn caster_error_mesh_units(&self) -> f32 {
        self.inner.caster.error_world
    }

    /// The shadow caster's triangles, (T, 3) uint32 indices into the mesh's
    /// positions (the caster keeps the mesh's vertices).
    #[getter]
    fn caster_indices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u32>>> {
        let indices = &self.inner.caster.indices;
        array2(
            py,
            "caster_indices",
            (indices.len() / 3, 3),
            indices.clone(),
        )
    }
}
