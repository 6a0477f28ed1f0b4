//! `DetailTexture`: a detail texture uploaded to the GPU.

use pyo3::prelude::*;

use facerelight_core as core;

#[pyclass(module = "facerelight._core", frozen)]
pub struct DetailTexture {
    pub inner: core::render::DetailTexture,
}

#[pymethods]
impl DetailTexture {
    #[getter]
    fn size(&self) -> (u32, u32) {
        (self.inner.width, self.inner.height)
    }

    /// "rgba16f" or "rgba8" (the root of multipliers / scale in 8 bits).
    #[getter]
    fn format(&self) -> &'static str {
        self.inner.format.name()
    }

    /// The power of two the stored values are divided by (1 on rgba16f).
    #[getter]
    fn scale(&self) -> f32 {
        self.inner.scale
    }
}
