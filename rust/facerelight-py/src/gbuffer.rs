//! `GBuffer`: per-pixel geometry of a mesh in a camera's pose.

use numpy::{PyArray2, PyArray3};
use pyo3::prelude::*;

use facerelight_core as core;

use crate::conversions::{array2, array3};

/// The G-buffer as drawn by the core; each getter makes a new array.
#[pyclass(module = "facerelight._core", frozen)]
pub struct GBuffer {
    pub inner: core::GBuffer,
}

impl GBuffer {
    fn shape(&self) -> (usize, usize) {
        (self.inner.height as usize, self.inner.width as usize)
    }

    /// Channels `lo..hi` of each texel of `v`.
    fn channels(v: &[[f32; 4]], lo: usize, hi: usize) -> Vec<f32> {
        v.iter().flat_map(|p| p[lo..hi].to_vec()).collect()
    }
}

#[pymethods]
impl GBuffer {
    /// (H, W, 3) unit world normals.
    #[getter]
    fn normal<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let (h, w) = self.shape();
        array3(
            py,
            "normal",
            (h, w, 3),
            Self::channels(&self.inner.normal, 0, 3),
        )
    }

    /// (H, W, 3) world positions.
    #[getter]
    fn position<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let (h, w) = self.shape();
        array3(
            py,
            "position",
            (h, w, 3),
            Self::channels(&self.inner.position, 0, 3),
        )
    }

    /// (H, W) camera-frame depth.
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        array2(
            py,
            "depth",
            self.shape(),
            Self::channels(&self.inner.position, 3, 4),
        )
    }

    /// (H, W) whether a triangle covers the pixel.
    #[getter]
    fn coverage<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        let covered = self.inner.normal.iter().map(|p| p[3] > 0.5).collect();
        array2(py, "coverage", self.shape(), covered)
    }

    /// (H, W) triangle index, `NO_TRIANGLE` where nothing is drawn.
    #[getter]
    fn triangle<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u32>>> {
        array2(py, "triangle", self.shape(), self.inner.triangle.clone())
    }
}
