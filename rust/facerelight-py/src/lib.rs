//! `facerelight._core`: the Python binding of facerelight-core.
//!
//! Registration only; conversions (`conversions`), error mapping
//! (`errors`) and one file per exposed type. The logic lives in the core.
//! Arrays arrive C-contiguous with the dtypes the Python side has already
//! checked; long calls release the GIL.

use pyo3::prelude::*;

use facerelight_core as core;

mod conversions;
mod detail;
mod errors;
mod eyes;
mod functions;
mod gbuffer;
mod gpu;
mod mesh;
mod renderer;

/// An `f32` constant as the `f64` of the decimal it is written as (7.8,
/// not 7.800000190734863), so Python's arithmetic on it is unchanged.
fn as_written(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<gpu::Gpu>()?;
    m.add_class::<renderer::Renderer>()?;
    m.add_class::<mesh::GpuMesh>()?;
    m.add_class::<detail::DetailTexture>()?;
    m.add_class::<eyes::Eyes>()?;
    m.add_class::<gbuffer::GBuffer>()?;
    m.add_function(wrap_pyfunction!(functions::load_obj, m)?)?;
    m.add_function(wrap_pyfunction!(functions::vertex_normals, m)?)?;
    m.add_function(wrap_pyfunction!(functions::simplify, m)?)?;
    m.add_function(wrap_pyfunction!(functions::write_png, m)?)?;
    m.add_function(wrap_pyfunction!(functions::write_exr, m)?)?;
    m.add_function(wrap_pyfunction!(functions::read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(functions::reflectance_map, m)?)?;
    m.add_function(wrap_pyfunction!(functions::read_env, m)?)?;
    m.add_function(wrap_pyfunction!(functions::check_env_size, m)?)?;
    m.add_function(wrap_pyfunction!(functions::env_lights, m)?)?;
    m.add_function(wrap_pyfunction!(functions::bake_occlusion, m)?)?;
    m.add_function(wrap_pyfunction!(functions::sample_reflectance_map, m)?)?;
    m.add("MAX_LIGHTS", core::MAX_LIGHTS)?;
    m.add("MAX_DOUBLING_PASSES", core::render::MAX_DOUBLING_PASSES)?;
    m.add("MAX_PCF_RADIUS", core::render::MAX_PCF_RADIUS)?;
    m.add("MAX_QUEUED_READBACKS", core::render::MAX_QUEUED_READBACKS)?;
    m.add(
        "DEFAULT_SHADOW_MAP_SIZE",
        core::render::DEFAULT_SHADOW_MAP_SIZE,
    )?;
    m.add(
        "DEFAULT_CASTER_ERROR_TEXELS",
        as_written(core::render::caster::DEFAULT_CASTER_ERROR_TEXELS),
    )?;
    m.add(
        "CORNEA_RADIUS_MM",
        as_written(core::render::CORNEA_RADIUS_MM),
    )?;
    m.add("EYE_SHININESS", as_written(core::render::EYE_SHININESS))?;
    m.add("NO_TRIANGLE", core::render::NO_TRIANGLE)?;
    m.add("OCCLUSION_RAYS", core::occlusion::OCCLUSION_RAYS)?;
    m.add(
        "OCCLUSION_TEXTURE_SIZE",
        core::occlusion::OCCLUSION_TEXTURE_SIZE,
    )?;
    Ok(())
}
