//! `Renderer`: an offscreen renderer of a fixed size and target format.

use std::sync::Arc;

use numpy::{PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use facerelight_core as core;
use facerelight_core::error::Error;
use facerelight_core::render::Take;

use crate::conversions::{
    image_array, mesh_from_arrays, native_array, plan_dict, rows3, scene, CameraArg,
    FrameOptionsArg, LightArg, MaterialArg, Readback,
};
use crate::detail::DetailTexture;
use crate::errors::{core_err, input, to_py};
use crate::eyes::Eyes;
use crate::gbuffer::GBuffer;
use crate::gpu::Gpu;
use crate::mesh::GpuMesh;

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
    fn read(inner: &mut core::Renderer, native: bool, take: Take) -> Result<Self, Error> {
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

/// The core's view of one face's resources, as a frame takes them.
fn face<'a>(
    mesh: &'a GpuMesh,
    detail: Option<&'a DetailTexture>,
    eyes: Option<&'a Eyes>,
) -> core::Face<'a> {
    core::Face {
        mesh: &mesh.inner,
        detail: detail.map(|d| &d.inner),
        eyes: eyes.map(|e| &e.inner),
    }
}

#[pyclass(module = "facerelight._core")]
pub struct Renderer {
    inner: core::Renderer,
    detail_format: core::DetailFormat,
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
        shadow_caster_error_texels=core::render::caster::DEFAULT_CASTER_ERROR_TEXELS,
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
        shadow_caster_error_texels: f32,
        detail_format: &str,
    ) -> PyResult<Self> {
        let format = core::TargetFormat::parse(target).map_err(core_err)?;
        let detail_format = core::DetailFormat::parse(detail_format).map_err(core_err)?;
        let ctx = Arc::clone(&gpu.ctx);
        let shadows = core::render::ShadowOptions {
            map_size: shadow_map_size,
            caster_error_texels: shadow_caster_error_texels,
        };
        let inner = py
            .detach(|| core::Renderer::with_shadows(ctx, width, height, format, shadows))
            .map_err(to_py)?;
        Ok(Renderer {
            inner,
            detail_format,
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

    /// The render target's format: "rgba8" or "rgba16f".
    #[getter]
    fn target(&self) -> &'static str {
        self.inner.format().name()
    }

    #[getter]
    fn shadow_map_size(&self) -> u32 {
        self.inner.shadow_map_size()
    }

    /// Bytes of the static shade (the kept lights' summed light): 16 a
    /// pixel once a frame kept lights, else 0.
    #[getter]
    fn static_shade_bytes(&self) -> u64 {
        self.inner.static_shade_bytes()
    }

    /// Frees the static shade (drawn again when lights stay put).
    fn release_static_shade(&mut self) {
        self.inner.release_static_shade();
    }

    /// The shadow casters' bound, in shadow-map texels.
    #[getter]
    fn shadow_caster_error_texels(&self) -> f32 {
        self.inner.shadow_caster_error_texels()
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

    #[pyo3(signature = (texture, occlusion = None))]
    fn upload_detail(
        &self,
        py: Python<'_>,
        texture: PyReadonlyArray3<'_, f32>,
        occlusion: Option<PyReadonlyArray3<'_, f32>>,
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
        let occlusion = match occlusion {
            None => None,
            Some(o) => {
                let o = o.as_array();
                let s = o.shape().to_vec();
                if s[2] != 4 {
                    return Err(input(
                        "occlusion",
                        format!("expected shape (H, W, 4), got {s:?}"),
                    ));
                }
                let texels: Vec<[f32; 4]> = o
                    .as_standard_layout()
                    .as_slice()
                    .unwrap_or(&[])
                    .chunks_exact(4)
                    .map(|c| [c[0], c[1], c[2], c[3]])
                    .collect();
                Some(core::occlusion::OcclusionMap {
                    width: s[1] as u32,
                    height: s[0] as u32,
                    texels,
                })
            }
        };
        let format = self.detail_format;
        let inner = py
            .detach(|| {
                self.inner
                    .upload_detail_with(w, h, &data, format, occlusion.as_ref())
            })
            .map_err(to_py)?;
        Ok(DetailTexture { inner })
    }

    /// Eye highlights (hemisphere centres, world forward, radius), checked
    /// now; frames given the handle draw them.
    fn upload_eyes(
        &mut self,
        centres: PyReadonlyArray2<'_, f32>,
        forward: [f32; 3],
        radius: f32,
    ) -> PyResult<Eyes> {
        let centres = rows3(&centres, "centres")?;
        let inner = self
            .inner
            .upload_eyes(&centres, forward, radius)
            .map_err(to_py)?;
        Ok(Eyes { inner, radius })
    }

    /// Draws one frame; returns (image or None, plan). `options.readback`:
    /// "float32" reads the (H, W, 4) float32 image; "native" the target's
    /// own values (uint8 on RGBA8, float16 bits as uint16 on RGBA16F);
    /// "queue" copies the frame for `read_back` (no image, no wait);
    /// "none" waits for the frame and returns no image.
    #[pyo3(signature = (mesh, detail, camera, lights, ambient, material, options, eyes=None, sh=None))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &mut self,
        py: Python<'py>,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        camera: CameraArg,
        lights: Vec<LightArg>,
        ambient: [f32; 3],
        material: MaterialArg,
        options: FrameOptionsArg,
        eyes: Option<PyRef<'py, Eyes>>,
        sh: Option<[[f32; 3]; 9]>,
    ) -> PyResult<RenderResult<'py>> {
        let cam = camera.to_core()?;
        let scene = scene(&lights, ambient, sh, &material)?;
        let (options, readback) = options.to_core()?;
        let face = face(mesh, detail, eyes.as_deref());
        let inner = &mut self.inner;
        let (image, plan) = py
            .detach(|| -> Result<_, Error> {
                let plan = inner.render(&face, &cam, &scene, &options)?;
                let image = match readback {
                    Readback::Queue => None,
                    Readback::None => {
                        inner.finish()?;
                        None
                    }
                    // This frame, the newest queued: older queued frames
                    // (a stream's) stay for their reads.
                    Readback::Float32 | Readback::Native => Some(Frame::read(
                        inner,
                        readback == Readback::Native,
                        Take::Newest,
                    )?),
                };
                Ok((image, plan))
            })
            .map_err(to_py)?;
        let image = image.map(|frame| frame.into_array(py)).transpose()?;
        Ok((image, plan_dict(py, &plan)?))
    }

    /// The oldest frame queued by a frame with readback "queue" (or the
    /// last frame drawn when none is queued): `readback` "float32", or
    /// "native" for the target's own values.
    #[pyo3(signature = (readback="float32"))]
    fn read_back<'py>(&mut self, py: Python<'py>, readback: &str) -> PyResult<Bound<'py, PyAny>> {
        let native = match readback {
            "float32" => false,
            "native" => true,
            other => {
                return Err(input(
                    "readback",
                    format!("expected \"float32\" or \"native\", got {other:?}"),
                ))
            }
        };
        let inner = &mut self.inner;
        py.detach(|| Frame::read(inner, native, Take::Oldest))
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

    /// The passes a frame would run, and why (nothing is drawn). With the
    /// frame's `camera` this is the plan `render` runs; without one the
    /// mesh is taken to fill the image.
    #[pyo3(signature = (mesh, detail, camera, lights, ambient, material, options, eyes=None, sh=None))]
    #[allow(clippy::too_many_arguments)]
    fn plan<'py>(
        &mut self,
        py: Python<'py>,
        mesh: &GpuMesh,
        detail: Option<&DetailTexture>,
        camera: Option<CameraArg>,
        lights: Vec<LightArg>,
        ambient: [f32; 3],
        material: MaterialArg,
        options: FrameOptionsArg,
        eyes: Option<PyRef<'py, Eyes>>,
        sh: Option<[[f32; 3]; 9]>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cam = camera.map(|c| c.to_core()).transpose()?;
        let scene = scene(&lights, ambient, sh, &material)?;
        let (options, _) = options.to_core()?;
        let face = face(mesh, detail, eyes.as_deref());
        let plan = self
            .inner
            .plan(&face, cam.as_ref(), &scene, &options)
            .map_err(to_py)?;
        plan_dict(py, &plan)
    }

    /// Per-pixel normal, position, depth, triangle id and coverage in the
    /// camera's pose, at the camera's size.
    fn gbuffer(
        &mut self,
        py: Python<'_>,
        positions: PyReadonlyArray2<'_, f32>,
        normals: Option<PyReadonlyArray2<'_, f32>>,
        indices: PyReadonlyArray2<'_, u32>,
        camera: CameraArg,
    ) -> PyResult<GBuffer> {
        let cam = camera.to_core()?;
        let mesh = mesh_from_arrays(&positions, normals.as_ref(), None, &indices)?;
        let inner = &mut self.inner;
        let g = py.detach(|| inner.gbuffer(&mesh, &cam)).map_err(to_py)?;
        Ok(GBuffer { inner: g })
    }
}
