//! The module's functions: mesh files and simplification, image files,
//! and the Gaussian-sphere reflectance map.

use std::path::PathBuf;

use numpy::{PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use facerelight_core as core;
use facerelight_core::error::Error;
use facerelight_core::sphere;

use crate::conversions::{array2, array3, flat3, image_array, mesh_dict, mesh_from_arrays, rows3};
use crate::errors::{core_err, to_py};

/// Loads an OBJ: dict of positions (N,3) f32, normals (N,3) f32, uvs (N,2)
/// f32 in the image convention, indices (M,3) u32.
#[pyfunction]
pub fn load_obj<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let mesh = py.detach(|| core::Mesh::load_obj(&path)).map_err(to_py)?;
    mesh_dict(py, &mesh)
}

/// Simplifies a mesh to about `target_triangles` (meshopt, border locked,
/// UVs kept): dict of positions, normals, uvs, indices and the report.
#[pyfunction]
pub fn simplify<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    normals: Option<PyReadonlyArray2<'py, f32>>,
    uvs: Option<PyReadonlyArray2<'py, f32>>,
    indices: PyReadonlyArray2<'py, u32>,
    target_triangles: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let mesh = mesh_from_arrays(&positions, normals.as_ref(), uvs.as_ref(), &indices)?;
    let report = py
        .detach(|| {
            core::simplify::simplify(
                &mesh,
                target_triangles,
                &core::simplify::SimplifyOptions::default(),
            )
        })
        .map_err(core_err)?;
    let d = mesh_dict(py, &report.mesh)?;
    d.set_item("triangles_before", report.triangles_before)?;
    d.set_item("triangles_after", report.triangles_after)?;
    d.set_item("relative_error", report.relative_error)?;
    d.set_item("method", report.method)?;
    Ok(d)
}

/// Area-weighted vertex normals of a triangle mesh.
#[pyfunction]
pub fn vertex_normals<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    indices: PyReadonlyArray2<'py, u32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let mesh = mesh_from_arrays(&positions, None, None, &indices)?;
    array2(py, "normals", (mesh.normals.len(), 3), flat3(&mesh.normals))
}

/// The mesh's ambient occlusion and bent normals baked in its uv space
/// (see facerelight-core's `occlusion`): (size, size, 4) float32 of
/// (A b, A), from `rays` rays per vertex.
#[pyfunction]
pub fn bake_occlusion<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    normals: Option<PyReadonlyArray2<'py, f32>>,
    uvs: Option<PyReadonlyArray2<'py, f32>>,
    indices: PyReadonlyArray2<'py, u32>,
    size: u32,
    rays: u32,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let mesh = mesh_from_arrays(&positions, normals.as_ref(), uvs.as_ref(), &indices)?;
    let map = py
        .detach(|| core::occlusion::bake_occlusion(&mesh, size, rays))
        .map_err(|e| core_err(Error::from(e)))?;
    let flat: Vec<f32> = map.texels.iter().flatten().copied().collect();
    array3(
        py,
        "occlusion",
        (map.height as usize, map.width as usize, 4),
        flat,
    )
}

fn image_arg(a: &PyReadonlyArray3<'_, f32>) -> (u32, u32, u32, Vec<f32>) {
    let v = a.as_array();
    let s = v.shape();
    (
        s[1] as u32,
        s[0] as u32,
        s[2] as u32,
        v.iter().copied().collect(),
    )
}

/// Writes a linear RGB(A) float image as an 8-bit sRGB PNG.
#[pyfunction]
pub fn write_png(py: Python<'_>, path: PathBuf, image: PyReadonlyArray3<'_, f32>) -> PyResult<()> {
    let (w, h, c, data) = image_arg(&image);
    py.detach(|| core::image_io::write_png(&path, w, h, c, &data))
        .map_err(to_py)
}

/// Writes a linear RGB(A) float image as a 32-bit float EXR.
#[pyfunction]
pub fn write_exr(py: Python<'_>, path: PathBuf, image: PyReadonlyArray3<'_, f32>) -> PyResult<()> {
    let (w, h, c, data) = image_arg(&image);
    py.detach(|| core::image_io::write_exr(&path, w, h, c, &data))
        .map_err(to_py)
}

/// Reads an EXR as (H, W, 4) linear float32.
#[pyfunction]
pub fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let (width, height, data) = py
        .detach(|| core::image_io::read_exr(&path))
        .map_err(to_py)?;
    image_array(
        py,
        core::Image {
            width,
            height,
            channels: 4,
            data,
        },
    )
}

/// Reads an equirectangular environment (OpenEXR or Radiance HDR, by its
/// content) as (H, W, 3) linear float32, checked (2:1, finite, >= 0, within
/// 8192 × 4096 and `max_pixels`, the size before any pixel is decoded).
#[pyfunction]
#[pyo3(signature = (path, max_pixels = None))]
pub fn read_env<'py>(
    py: Python<'py>,
    path: PathBuf,
    max_pixels: Option<u64>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let budget = max_pixels.unwrap_or(u64::MAX);
    let env = py
        .detach(|| core::env::read_env(&path, budget))
        .map_err(to_py)?;
    array3(
        py,
        "env",
        (env.height as usize, env.width as usize, 3),
        env.data,
    )
}

/// Checks the size a map's file declares (`what` names it): not empty,
/// within 8192 × 4096 and `max_pixels`, twice as wide as high.
#[pyfunction]
#[pyo3(signature = (what, width, height, max_pixels = None))]
pub fn check_env_size(
    what: &str,
    width: u32,
    height: u32,
    max_pixels: Option<u64>,
) -> PyResult<()> {
    core::env::check_env_size(what, width, height, max_pixels.unwrap_or(u64::MAX)).map_err(core_err)
}

/// An environment (H, W, 3) float32 as at most `max_lights` directional
/// lights and a spherical-harmonic irradiance, turned by `rotate_deg` about
/// +y and scaled by `scale`: ([(direction, rgb, solid_angle)], sh (9, 3)).
/// With `regions`, each median-cut region is a light (up to 64: a dense
/// reference), not the regions gathered into cones (up to 8).
#[pyfunction]
#[pyo3(signature = (env, max_lights, rotate_deg, scale, regions = false))]
#[allow(clippy::type_complexity)]
pub fn env_lights<'py>(
    py: Python<'py>,
    env: PyReadonlyArray3<'py, f32>,
    max_lights: usize,
    rotate_deg: f32,
    scale: f32,
    regions: bool,
) -> PyResult<(Vec<([f32; 3], [f32; 3], f32)>, Bound<'py, PyArray2<f32>>)> {
    let view = env.as_array();
    let (h, w, c) = (view.shape()[0], view.shape()[1], view.shape()[2]);
    if c != 3 {
        return Err(crate::errors::input(
            "env",
            format!("expected (H, W, 3) radiance, got {c} channels"),
        ));
    }
    let (w, h) = (
        u32::try_from(w).unwrap_or(u32::MAX),
        u32::try_from(h).unwrap_or(u32::MAX),
    );
    // Read in place when contiguous (the Python side makes it so).
    let owned;
    let data = match view.as_slice() {
        Some(s) => s,
        None => {
            owned = view.iter().copied().collect::<Vec<f32>>();
            &owned[..]
        }
    };
    let out = py
        .detach(|| {
            let grouping = if regions {
                core::env::Grouping::Regions
            } else {
                core::env::Grouping::Clusters
            };
            core::env::extract_lights_from(
                "env", w, h, data, max_lights, rotate_deg, scale, grouping,
            )
        })
        .map_err(core_err)?;
    let lights = out
        .lights
        .iter()
        .map(|l| (l.direction, l.rgb, l.solid_angle))
        .collect();
    Ok((lights, array2(py, "sh", (9, 3), flat3(&out.sh))?))
}

/// The Gaussian-sphere reflectance map (section 3) of colour samples at
/// camera-frame normals: clusters with robust means, then the dense fill.
/// Returns a dict: map (n_lat, n_lon, 3) f32, cluster_mean (n_lat, n_lon, 3)
/// f32, count and kept (n_lat, n_lon) u32, res_deg.
#[pyfunction]
pub fn reflectance_map<'py>(
    py: Python<'py>,
    normals: PyReadonlyArray2<'py, f32>,
    colors: PyReadonlyArray2<'py, f32>,
    res_deg: f32,
) -> PyResult<Bound<'py, PyDict>> {
    let n = rows3(&normals, "normals")?;
    let c = rows3(&colors, "colors")?;
    let (clusters, map) = py
        .detach(|| -> Result<_, Error> {
            let grid = sphere::SphereGrid::new(res_deg)?;
            let clusters = sphere::cluster(&grid, &n, &c)?;
            let map = sphere::fill(&grid, &clusters)?;
            Ok((clusters, map))
        })
        .map_err(to_py)?;
    let grid = map.grid();
    let (rows, cols) = (grid.n_lat(), grid.n_lon());
    let d = PyDict::new(py);
    d.set_item("res_deg", grid.res_deg())?;
    d.set_item("map", array3(py, "map", (rows, cols, 3), flat3(map.rgb()))?)?;
    d.set_item(
        "cluster_mean",
        array3(py, "cluster_mean", (rows, cols, 3), flat3(clusters.means()))?,
    )?;
    d.set_item(
        "count",
        array2(py, "count", (rows, cols), clusters.counts().to_vec())?,
    )?;
    d.set_item(
        "kept",
        array2(py, "kept", (rows, cols), clusters.kept_counts().to_vec())?,
    )?;
    Ok(d)
}

/// Reads a dense reflectance map (n_lat, n_lon, 3) at camera-frame normals
/// (bilinear), giving (N, 3).
#[pyfunction]
pub fn sample_reflectance_map<'py>(
    py: Python<'py>,
    map: PyReadonlyArray3<'py, f32>,
    res_deg: f32,
    normals: PyReadonlyArray2<'py, f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let m = map.as_array();
    let rgb: Vec<[f32; 3]> = m
        .as_standard_layout()
        .as_slice()
        .map(|s| s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .unwrap_or_default();
    let n = rows3(&normals, "normals")?;
    let out = py
        .detach(|| -> Result<Vec<[f32; 3]>, Error> {
            let grid = sphere::SphereGrid::new(res_deg)?;
            let map = sphere::ReflectanceMap::from_rgb(grid, rgb)?;
            Ok(map.sample_many(&n))
        })
        .map_err(to_py)?;
    array2(py, "samples", (out.len(), 3), flat3(&out))
}
