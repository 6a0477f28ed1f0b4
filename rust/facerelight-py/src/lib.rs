//! `facerelight._core`: the Python binding of facerelight-core.
//!
//! Conversions and error mapping only; the logic lives in the core. Arrays
//! arrive C-contiguous with the dtypes the Python side has already checked;
//! long calls release the GIL.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::ndarray::{Array2, Array3};
use numpy::{
    IntoPyArray, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use facerelight_core as core;
use facerelight_core::error::{Error, GpuError, InputError, IoError};
use facerelight_core::sphere;

/// Raises the package's own exception class `name` from `facerelight.errors`.
fn package_error(py: Python<'_>, name: &str, message: String) -> PyErr {
    match py
        .import("facerelight.errors")
        .and_then(|m| m.getattr(name))
    {
        Ok(class) => PyErr::from_type(
            class
                .cast_into()
                .unwrap_or_else(|e| e.into_inner().get_type()),
            message,
        ),
        Err(e) => e,
    }
}

fn to_py(err: Error) -> PyErr {
    Python::attach(|py| match err {
        Error::Input(e) => package_error(py, "InputError", e.to_string()),
        Error::Gpu(GpuError::NoAdapter(_)) => package_error(py, "AdapterError", err.to_string()),
        Error::Gpu(e) => package_error(py, "DeviceError", e.to_string()),
        Error::Io(IoError::NotFound { path }) => {
            PyFileNotFoundError::new_err(format!("{path}: no such file"))
        }
        Error::Io(e @ IoError::Format { .. }) => package_error(py, "InputError", e.to_string()),
        Error::Io(e @ IoError::Io { .. }) => PyOSError::new_err(e.to_string()),
        Error::Sphere(e) => package_error(py, "InputError", e.to_string()),
    })
}

fn input(arg: &str, message: impl Into<String>) -> PyErr {
    to_py(InputError::new(arg, message).into())
}

fn rows3(a: &PyReadonlyArray2<'_, f32>, arg: &str) -> PyResult<Vec<[f32; 3]>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(input(
            arg,
            format!("expected shape (N, 3), got {:?}", v.shape()),
        ));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

fn mat3(a: &PyReadonlyArray2<'_, f64>, arg: &str) -> PyResult<[[f64; 3]; 3]> {
    let v = a.as_array();
    if v.shape() != [3, 3] {
        return Err(input(
            arg,
            format!("expected shape (3, 3), got {:?}", v.shape()),
        ));
    }
    Ok([0, 1, 2].map(|i| [v[[i, 0]], v[[i, 1]], v[[i, 2]]]))
}

fn camera(
    k: &PyReadonlyArray2<'_, f64>,
    r: &PyReadonlyArray2<'_, f64>,
    t: &PyReadonlyArray1<'_, f64>,
    width: u32,
    height: u32,
) -> PyResult<core::Camera> {
    let t = t.as_array();
    if t.len() != 3 {
        return Err(input(
            "camera.t",
            format!("expected 3 values, got {}", t.len()),
        ));
    }
    let cam = core::Camera {
        k: mat3(k, "camera.K")?,
        r: mat3(r, "camera.R")?,
        t: [t[0], t[1], t[2]],
        width,
        height,
    };
    cam.validate().map_err(|e| to_py(e.into()))?;
    Ok(cam)
}

fn mesh_from_arrays(
    positions: &PyReadonlyArray2<'_, f32>,
    normals: Option<&PyReadonlyArray2<'_, f32>>,
    uvs: Option<&PyReadonlyArray2<'_, f32>>,
    indices: &PyReadonlyArray2<'_, u32>,
) -> PyResult<core::Mesh> {
    let p = rows3(positions, "positions")?;
    let n = normals.map(|a| rows3(a, "normals")).transpose()?;
    let uv = match uvs {
        Some(a) => {
            let v = a.as_array();
            if v.ncols() != 2 {
                return Err(input(
                    "uvs",
                    format!("expected shape (N, 2), got {:?}", v.shape()),
                ));
            }
            Some(v.rows().into_iter().map(|r| [r[0], r[1]]).collect())
        }
        None => None,
    };
    let iv = indices.as_array();
    if iv.ncols() != 3 {
        return Err(input(
            "indices",
            format!("expected shape (M, 3), got {:?}", iv.shape()),
        ));
    }
    let idx = iv.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    core::Mesh::new(p, n, uv, idx).map_err(|e| to_py(e.into()))
}

/// Lights as rows of 15 floats: kind (0 point, 1 directional), xyz, ambient
/// rgb, diffuse rgb, specular rgb, casts_shadow (0 or 1), attenuation
/// distance (0: none). The material as 14 floats: ambient rgb, diffuse rgb,
/// specular rgb, shininess, specular model (0 Phong, 1 GGX), diffuse model
/// (0 Lambert, 1 Burley), roughness, f0; 10 floats (the first ten) mean
/// Phong and Lambert.
fn scene_from_arrays(
    lights: &PyReadonlyArray2<'_, f32>,
    ambient: &PyReadonlyArray1<'_, f32>,
    material: &PyReadonlyArray1<'_, f32>,
) -> PyResult<core::Scene> {
    let l = lights.as_array();
    if l.nrows() > 0 && l.ncols() != 15 {
        return Err(input(
            "lights",
            format!("expected shape (L, 15), got {:?}", l.shape()),
        ));
    }
    let lights = l
        .rows()
        .into_iter()
        .map(|r| {
            let xyz = [r[1], r[2], r[3]];
            core::Light {
                kind: if r[0] > 0.5 {
                    core::LightKind::Directional { direction: xyz }
                } else {
                    core::LightKind::Point { position: xyz }
                },
                ambient: [r[4], r[5], r[6]],
                diffuse: [r[7], r[8], r[9]],
                specular: [r[10], r[11], r[12]],
                casts_shadow: r[13] > 0.5,
                attenuation_distance: r[14],
            }
        })
        .collect();
    let a = ambient.as_array();
    let m = material.as_array();
    if a.len() != 3 {
        return Err(input(
            "ambient",
            format!("expected 3 values, got {}", a.len()),
        ));
    }
    if m.len() != 10 && m.len() != 14 {
        return Err(input(
            "material",
            format!("expected 10 or 14 values, got {}", m.len()),
        ));
    }
    let defaults = core::Material::default();
    let (specular_model, diffuse_model, roughness, f0) = if m.len() == 14 {
        let specular_model = match m[10] {
            0.0 => core::SpecularModel::Phong,
            1.0 => core::SpecularModel::Ggx,
            v => {
                return Err(input(
                    "material.specular_model",
                    format!("expected 0 (Phong) or 1 (GGX), got {v}"),
                ))
            }
        };
        let diffuse_model = match m[11] {
            0.0 => core::DiffuseModel::Lambert,
            1.0 => core::DiffuseModel::Burley,
            v => {
                return Err(input(
                    "material.diffuse_model",
                    format!("expected 0 (Lambert) or 1 (Burley), got {v}"),
                ))
            }
        };
        (specular_model, diffuse_model, m[12], m[13])
    } else {
        (
            defaults.specular_model,
            defaults.diffuse_model,
            defaults.roughness,
            defaults.f0,
        )
    };
    let scene = core::Scene {
        lights,
        ambient: [a[0], a[1], a[2]],
        material: core::Material {
            ambient: [m[0], m[1], m[2]],
            diffuse: [m[3], m[4], m[5]],
            specular: [m[6], m[7], m[8]],
            shininess: m[9],
            specular_model,
            diffuse_model,
            roughness,
            f0,
        },
    };
    scene.validate().map_err(|e| to_py(e.into()))?;
    Ok(scene)
}

/// A frame's image (when read back) and its plan.
type RenderResult<'py> = (Option<Bound<'py, PyAny>>, Bound<'py, PyDict>);

/// A frame read back from the target, converted or not.
enum Frame {
    Float(core::Image),
    Native(core::NativeImage),
}

impl Frame {
    /// The queued frame `take` says (or the last one drawn), in the
    /// target's own values when `native`.
    fn read(
        inner: &mut core::Renderer,
        native: bool,
        take: core::render::Take,
    ) -> Result<Self, Error> {
        Ok(if native {
            Frame::Native(inner.read_back_native_taking(take)?)
        } else {
            Frame::Float(inner.read_back_taking(take)?)
        })
    }

    fn into_array(self, py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
        match self {
            Frame::Float(img) => Ok(image_array(py, img)?.into_any()),
            Frame::Native(img) => native_array(py, img),
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn frame_options(
    doubling_passes: Option<u32>,
    lighting: &str,
    shading: &str,
    shadows: bool,
    pcf_radius: u32,
    eyes: bool,
    force_all_passes: bool,
) -> PyResult<core::FrameOptions> {
    let lighting = match lighting {
        "pixel" => core::render::Lighting::PerPixel,
        "vertex" => core::render::Lighting::PerVertex,
        other => {
            return Err(input(
                "lighting",
                format!("expected \"pixel\" or \"vertex\", got {other:?}"),
            ))
        }
    };
    let shading = match shading {
        "auto" => core::render::Shading::Auto,
        "forward" => core::render::Shading::Forward,
        "deferred" => core::render::Shading::Deferred,
        other => {
            return Err(input(
                "shading",
                format!("expected \"auto\", \"forward\" or \"deferred\", got {other:?}"),
            ))
        }
    };
    const MAX_PCF_RADIUS: u32 = core::render::MAX_PCF_RADIUS;
    if pcf_radius > MAX_PCF_RADIUS {
        return Err(input(
            "pcf_radius",
            format!("expected 0..={MAX_PCF_RADIUS}, got {pcf_radius}"),
        ));
    }
    Ok(core::FrameOptions {
        doubling_passes,
        lighting,
        shading,
        shadows,
        pcf_radius,
        eyes,
        force_all_passes,
        cull_back_faces: false,
        read_back: false,
    })
}

fn plan_dict<'py>(
    py: Python<'py>,
    plan: &core::render::plan::FramePlan,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("doubling_passes", plan.doubling_passes)?;
    d.set_item("deferred", plan.deferred)?;
    d.set_item("lights", plan.lights.clone())?;
    d.set_item(
        "shadow_layers",
        plan.shadows
            .iter()
            .map(|s| (s.light, s.layer, s.redraw))
            .collect::<Vec<_>>(),
    )?;
    d.set_item("eyes", plan.eyes)?;
    let passes: Vec<(String, bool, String)> = plan
        .passes
        .iter()
        .map(|p| (p.pass.clone(), p.runs, p.reason.clone()))
        .collect();
    d.set_item("passes", passes)?;
    d.set_item("explain", plan.explain())?;
    Ok(d)
}

fn image_array<'py>(py: Python<'py>, img: core::Image) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let shape = (
        img.height as usize,
        img.width as usize,
        img.channels as usize,
    );
    let a = Array3::from_shape_vec(shape, img.data)
        .map_err(|e| input("image", format!("internal shape mismatch: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A native frame as (H, W, 4): uint8 for RGBA8, the float16 bits as
/// uint16 for RGBA16F (viewed as float16 on the Python side).
fn native_array<'py>(py: Python<'py>, img: core::NativeImage) -> PyResult<Bound<'py, PyAny>> {
    let shape = (img.height as usize, img.width as usize, 4);
    let bad =
        |e: numpy::ndarray::ShapeError| input("image", format!("internal shape mismatch: {e}"));
    Ok(match img.format {
        core::TargetFormat::Rgba8 => Array3::from_shape_vec(shape, img.bytes)
            .map_err(bad)?
            .into_pyarray(py)
            .into_any(),
        core::TargetFormat::Rgba16Float => {
            let bits: Vec<u16> = img
                .bytes
                .chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect();
            Array3::from_shape_vec(shape, bits)
                .map_err(bad)?
                .into_pyarray(py)
                .into_any()
        }
    })
}

/// One GPU device and queue.
#[pyclass(module = "facerelight._core", frozen)]
struct Gpu {
    ctx: Arc<core::GpuContext>,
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
            None => core::AdapterChoice::from_env().map_err(|e| to_py(e.into()))?,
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
        checked.map_err(|e| to_py(e.into()))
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

#[pyclass(module = "facerelight._core", frozen)]
struct GpuMesh {
    inner: core::render::GpuMesh,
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

    /// The shadow caster's largest departure from the mesh (mesh units).
    #[getter]
    fn caster_error(&self) -> f32 {
        self.inner.caster.error_world
    }

    /// The shadow caster's triangles, (T, 3) uint32 indices into the mesh's
    /// positions (the caster keeps the mesh's vertices).
    #[getter]
    fn caster_indices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<u32>>> {
        let indices = &self.inner.caster.indices;
        Ok(
            Array2::from_shape_vec((indices.len() / 3, 3), indices.clone())
                .map_err(|e| input("caster_indices", e.to_string()))?
                .into_pyarray(py),
        )
    }
}

#[pyclass(module = "facerelight._core", frozen)]
struct DetailTexture {
    inner: core::render::DetailTexture,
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

/// An offscreen renderer of a fixed size and target format.
#[pyclass(module = "facerelight._core")]
struct Renderer {
    inner: core::Renderer,
    detail_format: core::DetailFormat,
    /// The eyes `set_eyes` placed, drawn with every face.
    eyes: Option<core::GpuEyes>,
}

#[pymethods]
impl Renderer {
    #[new]
    #[pyo3(signature = (
        gpu,
        width,
        height,
        target,
        shadow_map_size=core::render::DEFAULT_SHADOW_MAP_SIZE,
        shadow_caster_error=core::render::caster::DEFAULT_CASTER_ERROR_TEXELS,
        detail_format="rgba16f",
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        gpu: &Gpu,
        width: u32,
        height: u32,
        target: &str,
        shadow_map_size: u32,
        shadow_caster_error: f32,
        detail_format: &str,
    ) -> PyResult<Self> {
        let format = core::TargetFormat::parse(target).map_err(|e| to_py(e.into()))?;
        let detail_format =
            core::DetailFormat::parse(detail_format).map_err(|e| to_py(e.into()))?;
        let ctx = Arc::clone(&gpu.ctx);
        let shadows = core::render::ShadowOptions {
            map_size: shadow_map_size,
            caster_error_texels: shadow_caster_error,
        };
        let inner = py
            .detach(|| core::Renderer::with_shadows(ctx, width, height, format, shadows))
            .map_err(to_py)?;
        Ok(Renderer {
            inner,
            detail_format,
            eyes: None,
        })
    }

    #[getter]
    fn size(&self) -> (u32, u32) {
        self.inner.size()
    }

    /// How uploaded detail textures are stored: "rgba16f" or "rgba8".
    #[getter]
    fn detail_format(&self) -> &'static str {
        self.detail_format.name()
    }

    #[getter]
    fn target(&self) -> &'static str {
        self.inner.format().name()
    }

    #[pyo3(signature = (positions, normals, uvs, indices))]
    fn upload_mesh(
        &self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f32>,
        normals: Option<PyReadonlyArray2<'_, f32>>,
        uvs: Option<PyReadonlyArray2<'_, f32>>,
        indices: PyReadonlyArray2<'_, u32>,
    ) -> PyResult<GpuMesh> {
        let mesh = mesh_from_arrays(&positions, normals.as_ref(), uvs.as_ref(), &indices)?;
        let inner = py.detach(|| self.inner.upload_mesh(&mesh)).map_err(to_py)?;
        Ok(GpuMesh { inner })
    }

    fn upload_detail(
        &self,
        py: Python<'_>,
        texture: PyReadonlyArray3<'_, f32>,
    ) -> PyResult<DetailTexture> {
        let v = texture.as_array();
        let shape = v.shape().to_vec();
        if shape[2] != 3 {
            return Err(input(
                "detail",
                format!("expected shape (H, W, 3), got {shape:?}"),
            ));
        }
        let data: Vec<f32> = v.iter().copied().collect();
        let (h, w) = (shape[0] as u32, shape[1] as u32);
        let inner = py
            .detach(|| self.inner.upload_detail_as(w, h, &data, self.detail_format))
            .map_err(to_py)?;
        Ok(DetailTexture { inner })
    }

    /// Draws one frame; returns (image or None, plan). The image is
    /// (H, W, 4) float32 when `readback`; with `native` too, the target's
    /// own values: uint8 on RGBA8, float16 bits as uint16 on RGBA16F.
    /// With `queue` the frame is copied and queued for `read_back` instead
    /// (no image, no wait).
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (mesh, detail, k, r, t, lights, ambient, material, doubling_passes=None, lighting="pixel", shadows=false, pcf_radius=0, eyes=false, force_all_passes=false, readback=true, cull=false, shading="auto", native=false, queue=false))]
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        k: PyReadonlyArray2<'py, f64>,
        r: PyReadonlyArray2<'py, f64>,
        t: PyReadonlyArray1<'py, f64>,
        lights: PyReadonlyArray2<'py, f32>,
        ambient: PyReadonlyArray1<'py, f32>,
        material: PyReadonlyArray1<'py, f32>,
        doubling_passes: Option<u32>,
        lighting: &str,
        shadows: bool,
        pcf_radius: u32,
        eyes: bool,
        force_all_passes: bool,
        readback: bool,
        cull: bool,
        shading: &str,
        native: bool,
        queue: bool,
    ) -> PyResult<RenderResult<'py>> {
        let (w, h) = self.inner.size();
        let cam = camera(&k, &r, &t, w, h)?;
        let scene = scene_from_arrays(&lights, &ambient, &material)?;
        let mut options = frame_options(
            doubling_passes,
            lighting,
            shading,
            shadows,
            pcf_radius,
            eyes,
            force_all_passes,
        )?;
        options.cull_back_faces = cull;
        options.read_back = readback || queue;
        let inner = &mut self.inner;
        let face = core::Face {
            mesh: &mesh.inner,
            detail: detail.map(|d| &d.inner),
            eyes: self.eyes.as_ref(),
        };
        let (image, plan) = py
            .detach(|| -> Result<_, Error> {
                let plan = inner.render(&face, &cam, &scene, &options)?;
                let image = match (queue, readback) {
                    (true, _) => None,
                    (false, false) => {
                        inner.finish()?;
                        None
                    }
                    // This frame, the newest queued: older queued frames
                    // (a stream's) stay for their reads.
                    (false, true) => Some(Frame::read(inner, native, core::render::Take::Newest)?),
                };
                Ok((image, plan))
            })
            .map_err(to_py)?;
        let image = image.map(|frame| frame.into_array(py)).transpose()?;
        Ok((image, plan_dict(py, &plan)?))
    }

    /// The oldest frame queued by `render(queue=True)` (or the last frame
    /// drawn when none is queued): float32, or the target's own values
    /// with `native`.
    #[pyo3(signature = (native=false))]
    fn read_back<'py>(&mut self, py: Python<'py>, native: bool) -> PyResult<Bound<'py, PyAny>> {
        let inner = &mut self.inner;
        py.detach(|| Frame::read(inner, native, core::render::Take::Oldest))
            .map_err(to_py)?
            .into_array(py)
    }

    /// Frames queued for `read_back` and not read yet.
    #[getter]
    fn queued_readbacks(&self) -> usize {
        self.inner.queued_readbacks()
    }

    /// Forgets the queued frames.
    fn drop_queued_readbacks(&mut self) {
        self.inner.drop_queued_readbacks();
    }

    /// The passes a frame would run, and why (nothing is drawn).
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (mesh, detail, lights, ambient, material, doubling_passes=None, lighting="pixel", shadows=false, pcf_radius=0, eyes=false, force_all_passes=false, shading="auto"))]
    fn plan<'py>(
        &self,
        py: Python<'py>,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        lights: PyReadonlyArray2<'py, f32>,
        ambient: PyReadonlyArray1<'py, f32>,
        material: PyReadonlyArray1<'py, f32>,
        doubling_passes: Option<u32>,
        lighting: &str,
        shadows: bool,
        pcf_radius: u32,
        eyes: bool,
        force_all_passes: bool,
        shading: &str,
    ) -> PyResult<Bound<'py, PyDict>> {
        let scene = scene_from_arrays(&lights, &ambient, &material)?;
        let options = frame_options(
            doubling_passes,
            lighting,
            shading,
            shadows,
            pcf_radius,
            eyes,
            force_all_passes,
        )?;
        let face = core::Face {
            mesh: &mesh.inner,
            detail: detail.map(|d| &d.inner),
            eyes: self.eyes.as_ref(),
        };
        let plan = self
            .inner
            .plan(&face, None, &scene, &options)
            .map_err(to_py)?;
        plan_dict(py, &plan)
    }

    /// Places the eye highlights (hemisphere centres, world forward, radius).
    fn set_eyes(
        &mut self,
        centres: PyReadonlyArray2<'_, f32>,
        forward: [f32; 3],
        radius: f32,
    ) -> PyResult<()> {
        let c = rows3(&centres, "eyes")?;
        // An empty list removes them.
        self.eyes = if c.is_empty() {
            None
        } else {
            Some(self.inner.upload_eyes(&c, forward, radius).map_err(to_py)?)
        };
        Ok(())
    }

    #[getter]
    fn shadow_map_size(&self) -> u32 {
        self.inner.shadow_map_size()
    }

    #[getter]
    fn shadow_caster_error(&self) -> f32 {
        self.inner.shadow_caster_error_texels()
    }

    /// Per-pixel normal, position, depth, triangle id and coverage in the
    /// camera's pose, at the camera's size.
    #[allow(clippy::too_many_arguments)]
    fn gbuffer<'py>(
        &mut self,
        py: Python<'py>,
        positions: PyReadonlyArray2<'py, f32>,
        normals: Option<PyReadonlyArray2<'py, f32>>,
        indices: PyReadonlyArray2<'py, u32>,
        k: PyReadonlyArray2<'py, f64>,
        r: PyReadonlyArray2<'py, f64>,
        t: PyReadonlyArray1<'py, f64>,
        width: u32,
        height: u32,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cam = camera(&k, &r, &t, width, height)?;
        let mesh = mesh_from_arrays(&positions, normals.as_ref(), None, &indices)?;
        let inner = &mut self.inner;
        let g = py.detach(|| inner.gbuffer(&mesh, &cam)).map_err(to_py)?;
        let (h, w) = (g.height as usize, g.width as usize);
        let vec4 = |v: &[[f32; 4]], lo: usize, hi: usize| -> Vec<f32> {
            v.iter().flat_map(|p| p[lo..hi].to_vec()).collect()
        };
        let shape_err = |e: numpy::ndarray::ShapeError| input("gbuffer", e.to_string());
        let d = PyDict::new(py);
        d.set_item(
            "normal",
            Array3::from_shape_vec((h, w, 3), vec4(&g.normal, 0, 3))
                .map_err(shape_err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "position",
            Array3::from_shape_vec((h, w, 3), vec4(&g.position, 0, 3))
                .map_err(shape_err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "depth",
            Array2::from_shape_vec((h, w), vec4(&g.position, 3, 4))
                .map_err(shape_err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "coverage",
            Array2::from_shape_vec((h, w), vec4(&g.normal, 3, 4))
                .map_err(shape_err)?
                .into_pyarray(py),
        )?;
        d.set_item(
            "triangle",
            Array2::from_shape_vec((h, w), g.triangle)
                .map_err(shape_err)?
                .into_pyarray(py),
        )?;
        Ok(d)
    }
}

/// A mesh as a dict of arrays: positions (N,3) f32, normals (N,3) f32,
/// uvs (N,2) f32 in the image convention, indices (M,3) u32.
fn mesh_dict<'py>(py: Python<'py>, mesh: &core::Mesh) -> PyResult<Bound<'py, PyDict>> {
    let (n, m) = (mesh.positions.len(), mesh.indices.len());
    let shape_err = |e: numpy::ndarray::ShapeError| input("mesh", e.to_string());
    let flat = |v: &[[f32; 3]]| -> Vec<f32> { v.iter().flatten().copied().collect() };
    let uv: Vec<f32> = mesh.uvs.iter().flatten().copied().collect();
    let idx: Vec<u32> = mesh.indices.iter().flatten().copied().collect();
    let d = PyDict::new(py);
    let positions = Array2::from_shape_vec((n, 3), flat(&mesh.positions)).map_err(shape_err)?;
    let normals = Array2::from_shape_vec((n, 3), flat(&mesh.normals)).map_err(shape_err)?;
    d.set_item("positions", positions.into_pyarray(py))?;
    d.set_item("normals", normals.into_pyarray(py))?;
    d.set_item(
        "uvs",
        Array2::from_shape_vec((n, 2), uv)
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    d.set_item(
        "indices",
        Array2::from_shape_vec((m, 3), idx)
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    Ok(d)
}

/// Loads an OBJ: dict of positions (N,3) f32, normals (N,3) f32, uvs (N,2)
/// f32 in the image convention, indices (M,3) u32.
#[pyfunction]
fn load_obj<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let mesh = py.detach(|| core::Mesh::load_obj(&path)).map_err(to_py)?;
    mesh_dict(py, &mesh)
}

/// Simplifies a mesh to about `target_triangles` (meshopt, border locked,
/// UVs kept): dict of positions, normals, uvs, indices and the report.
#[pyfunction]
fn simplify<'py>(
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
        .map_err(|e| to_py(e.into()))?;
    let d = mesh_dict(py, &report.mesh)?;
    d.set_item("triangles_before", report.triangles_before)?;
    d.set_item("triangles_after", report.triangles_after)?;
    d.set_item("relative_error", report.relative_error)?;
    d.set_item("method", report.method)?;
    Ok(d)
}

/// Area-weighted vertex normals of a triangle mesh.
#[pyfunction]
fn vertex_normals<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    indices: PyReadonlyArray2<'py, u32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let mesh = mesh_from_arrays(&positions, None, None, &indices)?;
    let n = mesh.normals.len();
    let flat: Vec<f32> = mesh.normals.iter().flatten().copied().collect();
    Ok(Array2::from_shape_vec((n, 3), flat)
        .map_err(|e| input("normals", e.to_string()))?
        .into_pyarray(py))
}

fn image_arg(a: &PyReadonlyArray3<'_, f32>) -> PyResult<(u32, u32, u32, Vec<f32>)> {
    let v = a.as_array();
    let s = v.shape();
    Ok((
        s[1] as u32,
        s[0] as u32,
        s[2] as u32,
        v.iter().copied().collect(),
    ))
}

/// Writes a linear RGB(A) float image as an 8-bit sRGB PNG.
#[pyfunction]
fn write_png(py: Python<'_>, path: PathBuf, image: PyReadonlyArray3<'_, f32>) -> PyResult<()> {
    let (w, h, c, data) = image_arg(&image)?;
    py.detach(|| core::image_io::write_png(&path, w, h, c, &data))
        .map_err(to_py)
}

/// Writes a linear RGB(A) float image as a 32-bit float EXR.
#[pyfunction]
fn write_exr(py: Python<'_>, path: PathBuf, image: PyReadonlyArray3<'_, f32>) -> PyResult<()> {
    let (w, h, c, data) = image_arg(&image)?;
    py.detach(|| core::image_io::write_exr(&path, w, h, c, &data))
        .map_err(to_py)
}

/// Reads an EXR as (H, W, 4) linear float32.
#[pyfunction]
fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let (w, h, data) = py
        .detach(|| core::image_io::read_exr(&path))
        .map_err(to_py)?;
    image_array(
        py,
        core::Image {
            width: w,
            height: h,
            channels: 4,
            data,
        },
    )
}

/// The Gaussian-sphere reflectance map (section 3) of colour samples at
/// camera-frame normals: clusters with robust means, then the dense fill.
/// Returns a dict: map (n_lat, n_lon, 3) f32, cluster_mean (n_lat, n_lon, 3)
/// f32, count and kept (n_lat, n_lon) u32, res_deg.
#[pyfunction]
fn reflectance_map<'py>(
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
    let shape_err = |e: numpy::ndarray::ShapeError| input("reflectance_map", e.to_string());
    let flat = |v: &[[f32; 3]]| -> Vec<f32> { v.iter().flatten().copied().collect() };
    let d = PyDict::new(py);
    d.set_item("res_deg", grid.res_deg())?;
    d.set_item(
        "map",
        Array3::from_shape_vec((rows, cols, 3), flat(map.rgb()))
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    d.set_item(
        "cluster_mean",
        Array3::from_shape_vec((rows, cols, 3), flat(clusters.means()))
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    d.set_item(
        "count",
        Array2::from_shape_vec((rows, cols), clusters.counts().to_vec())
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    d.set_item(
        "kept",
        Array2::from_shape_vec((rows, cols), clusters.kept_counts().to_vec())
            .map_err(shape_err)?
            .into_pyarray(py),
    )?;
    Ok(d)
}

/// Reads a dense reflectance map (n_lat, n_lon, 3) at camera-frame normals
/// (bilinear), giving (N, 3).
#[pyfunction]
fn sample_reflectance_map<'py>(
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
    let len = out.len();
    Ok(
        Array2::from_shape_vec((len, 3), out.into_iter().flatten().collect())
            .map_err(|e| input("normals", e.to_string()))?
            .into_pyarray(py),
    )
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Gpu>()?;
    m.add_class::<Renderer>()?;
    m.add_class::<GpuMesh>()?;
    m.add_class::<DetailTexture>()?;
    m.add_function(wrap_pyfunction!(load_obj, m)?)?;
    m.add_function(wrap_pyfunction!(vertex_normals, m)?)?;
    m.add_function(wrap_pyfunction!(simplify, m)?)?;
    m.add_function(wrap_pyfunction!(write_png, m)?)?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(reflectance_map, m)?)?;
    m.add_function(wrap_pyfunction!(sample_reflectance_map, m)?)?;
    m.add("MAX_LIGHTS", core::MAX_LIGHTS)?;
    m.add("MAX_DOUBLING_PASSES", core::render::MAX_DOUBLING_PASSES)?;

    Ok(())
}
