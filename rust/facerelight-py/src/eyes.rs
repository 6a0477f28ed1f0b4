//! `Eyes`: one face's eye highlights on the GPU, passed to each frame that
//! draws them (the renderer keeps no eyes of its own).

use pyo3::prelude::*;

use facerelight_core as core;

/// The eye highlights of one face (section 5): the cornea hemispheres,
/// uploaded by `Renderer.upload_eyes`.
#[pyclass(module = "facerelight._core", frozen)]
pub struct Eyes {
    pub inner: core::GpuEyes,
    pub radius: f32,
}

#[pymethods]
impl Eyes {
    /// How many eyes (hemispheres) the handle holds.
    #[getter]
    fn count(&self) -> usize {
        self.inner.count()
    }

    #[getter]
    fn radius(&self) -> f32 {
        self.radius
    }
}
