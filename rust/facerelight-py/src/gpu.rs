//! `Gpu`: one device and queue, shared by the renderers made on it.

use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use facerelight_core as core;

use crate::errors::{core_err, input, to_py};

/// One GPU device and queue.
#[pyclass(module = "facerelight._core", frozen)]
pub struct Gpu {
    pub ctx: Arc<core::GpuContext>,
}

#[pymethods]
impl Gpu {
    #[new]
    #[pyo3(signature = (adapter=None))]
    fn new(py: Python<'_>, adapter: Option<&str>) -> PyResult<Self> {
        let choice = match adapter {
            Some(s) => core::AdapterChoice::parse(s).ok_or_else(|| {
                input(
                    "adapter",
                    format!("expected \"auto\", \"hardware\" or \"software\", got {s:?}"),
                )
            })?,
            None => core::AdapterChoice::from_env().map_err(core_err)?,
        };
        let ctx = py
            .detach(|| core::GpuContext::new(choice))
            .map_err(|e| to_py(e.into()))?;
        Ok(Gpu { ctx: Arc::new(ctx) })
    }

    /// Refuses, naming `arg`, a `width` x `height` image this device cannot
    /// draw: `kind` "rgba8" or "rgba16f" (a renderer's frame) or "gbuffer".
    fn check_size(&self, arg: &str, width: u32, height: u32, kind: &str) -> PyResult<()> {
        let ctx = &self.ctx;
        let checked = match kind {
            "gbuffer" => core::render::check_gbuffer_size(ctx, arg, width, height),
            target => core::TargetFormat::parse(target)
                .and_then(|f| core::render::check_frame_size(ctx, arg, width, height, f)),
        };
        checked.map_err(core_err)
    }

    /// The device's limits that bound image sizes: max_texture_dimension_2d
    /// and max_buffer_size (bytes).
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let l = self.ctx.device.limits();
        d.set_item("max_texture_dimension_2d", l.max_texture_dimension_2d)?;
        d.set_item("max_buffer_size", l.max_buffer_size)?;
        Ok(d)
    }

    /// The adapter: name, backend, device_type, driver.
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let s = &self.ctx.summary;
        d.set_item("name", &s.name)?;
        d.set_item("backend", &s.backend)?;
        d.set_item("device_type", &s.device_type)?;
        d.set_item("driver", &s.driver)?;
        Ok(d)
    }
}
