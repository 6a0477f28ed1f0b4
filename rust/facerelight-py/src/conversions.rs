//! Conversions between Python objects and the core's types.
//!
//! The Python value types (`facerelight.Light`, `Material`, `Camera`,
//! `FrameOptions`) are read by attribute: their fields are the wire format,
//! checked on the Python side before they get here.

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use facerelight_core as core;
use facerelight_core::render::{Lighting, Shading};

use crate::errors::{core_err, input, internal};

/// `facerelight.Light`: a point light where `position` is set, else directional.
#[derive(FromPyObject)]
pub struct LightArg {
    position: Option<[f64; 3]>,
    direction: Option<[f64; 3]>,
    color: [f64; 3],
    power: f64,
    ambient: [f64; 3],
    casts_shadow: bool,
    attenuation_distance: f64,
    size_deg: f64,
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

impl LightArg {
    fn to_core(&self) -> core::Light {
        // The intensity `color * power` in double precision, then float32.
        let intensity = f32x3([0, 1, 2].map(|i| self.color[i] * self.power));
        let (kind, attenuation_distance) = match (self.position, self.direction) {
            (Some(p), _) => (
                core::LightKind::Point { position: f32x3(p) },
                self.attenuation_distance as f32,
            ),
            (None, d) => (
                core::LightKind::Directional {
                    direction: f32x3(d.unwrap_or_default()),
                },
                0.0,
            ),
        };
        core::Light {
            kind,
            ambient: f32x3(self.ambient),
            diffuse: intensity,
            specular: intensity,
            casts_shadow: self.casts_shadow,
            attenuation_distance,
            angular_radius: self.size_deg.to_radians() as f32,
        }
    }
}

/// `facerelight.Material`: the skin's material (section 4) and its
/// reflectance models.
#[derive(FromPyObject)]
pub struct MaterialArg {
    ambient: [f64; 3],
    diffuse: [f64; 3],
    specular: [f64; 3],
    shininess: f64,
    specular_model: String,
    diffuse_model: String,
    roughness: f64,
    f0: f64,
    untinted_specular: bool,
    untinted_knee: f64,
}

impl MaterialArg {
    fn to_core(&self) -> PyResult<core::Material> {
        let specular_model = match self.specular_model.as_str() {
            "phong" => core::SpecularModel::Phong,
            "ggx" => core::SpecularModel::Ggx,
            other => {
                return Err(input(
                    "material.specular_model",
                    format!("expected \"phong\" or \"ggx\", got {other:?}"),
                ))
            }
        };
        let diffuse_model = match self.diffuse_model.as_str() {
            "lambert" => core::DiffuseModel::Lambert,
            "burley" => core::DiffuseModel::Burley,
            other => {
                return Err(input(
                    "material.diffuse_model",
                    format!("expected \"lambert\" or \"burley\", got {other:?}"),
                ))
            }
        };
        Ok(core::Material {
            ambient: f32x3(self.ambient),
            diffuse: f32x3(self.diffuse),
            specular: f32x3(self.specular),
            shininess: self.shininess as f32,
            specular_model,
            diffuse_model,
            roughness: self.roughness as f32,
            f0: self.f0 as f32,
            untinted_specular: self.untinted_specular,
            untinted_knee: self.untinted_knee as f32,
        })
    }
}

/// The scene of a frame: lights, the scene's ambient, the optional
/// spherical-harmonic ambient (9 × RGB irradiance) and the material.
pub fn scene(
    lights: &[LightArg],
    ambient: [f32; 3],
    sh: Option<[[f32; 3]; 9]>,
    material: &MaterialArg,
) -> PyResult<core::Scene> {
    let scene = core::Scene {
        lights: lights.iter().map(LightArg::to_core).collect(),
        ambient,
        sh_ambient: sh,
        material: material.to_core()?,
    };
    scene.validate().map_err(core_err)?;
    Ok(scene)
}

/// `facerelight.Camera`: K, R, t (OpenCV convention) and the image size.
#[derive(FromPyObject)]
pub struct CameraArg {
    #[pyo3(attribute("K"))]
    k: [[f64; 3]; 3],
    #[pyo3(attribute("R"))]
    r: [[f64; 3]; 3],
    t: [f64; 3],
    width: u32,
    height: u32,
}

impl CameraArg {
    pub fn to_core(&self) -> PyResult<core::Camera> {
        let cam = core::Camera {
            k: self.k,
            r: self.r,
            t: self.t,
            width: self.width,
            height: self.height,
        };
        cam.validate().map_err(core_err)?;
        Ok(cam)
    }
}

/// How a frame is read back: `FrameOptions.readback`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Readback {
    /// Read now, converted to float32 RGBA.
    Float32,
    /// Read now, in the target's own values.
    Native,
    /// Copied in the frame's submission and queued for `read_back`.
    Queue,
    /// Not read: the call waits for the frame.
    None,
}

fn readback(name: &str) -> PyResult<Readback> {
    Ok(match name {
        "float32" => Readback::Float32,
        "native" => Readback::Native,
        "queue" => Readback::Queue,
        "none" => Readback::None,
        other => {
            return Err(input(
                "readback",
                format!("expected \"float32\", \"native\", \"queue\" or \"none\", got {other:?}"),
            ))
        }
    })
}

fn lighting(name: &str) -> PyResult<Lighting> {
    match name {
        "pixel" => Ok(Lighting::PerPixel),
        "vertex" => Ok(Lighting::PerVertex),
        "auto" => Ok(Lighting::Auto),
        other => Err(input(
            "lighting",
            format!("expected \"pixel\", \"vertex\" or \"auto\", got {other:?}"),
        )),
    }
}

fn shading(name: &str) -> PyResult<Shading> {
    match name {
        "auto" => Ok(Shading::Auto),
        "forward" => Ok(Shading::Forward),
        "deferred" => Ok(Shading::Deferred),
        other => Err(input(
            "shading",
            format!("expected \"auto\", \"forward\" or \"deferred\", got {other:?}"),
        )),
    }
}

/// `facerelight.FrameOptions`, read by attribute. The fields listed in the
/// macro's call below are copied as they are into the core's
/// `FrameOptions` (same name, same type); a new plain option is one more
/// entry there. `lighting`, `shading` and `readback` are named on the
/// Python side by strings and converted here.
macro_rules! frame_options {
    ($($field:ident: $ty:ty),* $(,)?) => {
        #[derive(FromPyObject)]
        pub struct FrameOptionsArg {
            $($field: $ty,)*
            lighting: String,
            shading: String,
            readback: String,
        }

        impl FrameOptionsArg {
            /// The core's options and the readback asked for.
            pub fn to_core(&self) -> PyResult<(core::FrameOptions, Readback)> {
                let readback = readback(&self.readback)?;
                let options = core::FrameOptions {
                    $($field: self.$field,)*
                    lighting: lighting(&self.lighting)?,
                    shading: shading(&self.shading)?,
                    // Copied for readback in the frame's own submission,
                    // then read at once (or later, when queued).
                    read_back: !matches!(readback, Readback::None),
                };
                Ok((options, readback))
            }
        }
    };
}

frame_options! {
    doubling_passes: Option<u32>,
    paper_doubling: bool,
    reuse_lights: bool,
    shadows: bool,
    pcf_radius: u32,
    soft_shadows: bool,
    eyes: bool,
    force_all_passes: bool,
    cull_back_faces: bool,
}

/// Rows of an (N, 3) array.
pub fn rows3(a: &PyReadonlyArray2<'_, f32>, arg: &str) -> PyResult<Vec<[f32; 3]>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(input(
            arg,
            format!("expected shape (N, 3), got {:?}", v.shape()),
        ));
    }
    Ok(v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

/// A core mesh from its arrays (checked by the core).
pub fn mesh_from_arrays(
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
    core::Mesh::new(p, n, uv, idx).map_err(core_err)
}

/// A flat vector as an array of `shape`; a mismatch is the binding's bug.
pub fn array2<'py, T: numpy::Element>(
    py: Python<'py>,
    what: &str,
    shape: (usize, usize),
    data: Vec<T>,
) -> PyResult<Bound<'py, numpy::PyArray2<T>>> {
    Ok(Array2::from_shape_vec(shape, data)
        .map_err(|e| internal(what, e))?
        .into_pyarray(py))
}

/// As [`array2`], three dimensions.
pub fn array3<'py, T: numpy::Element>(
    py: Python<'py>,
    what: &str,
    shape: (usize, usize, usize),
    data: Vec<T>,
) -> PyResult<Bound<'py, PyArray3<T>>> {
    Ok(Array3::from_shape_vec(shape, data)
        .map_err(|e| internal(what, e))?
        .into_pyarray(py))
}

/// Rows of three as one flat vector.
pub fn flat3<T: Copy>(v: &[[T; 3]]) -> Vec<T> {
    v.iter().flatten().copied().collect()
}

/// A float image as (H, W, C) float32.
pub fn image_array(py: Python<'_>, img: core::Image) -> PyResult<Bound<'_, PyArray3<f32>>> {
    let shape = (
        img.height as usize,
        img.width as usize,
        img.channels as usize,
    );
    array3(py, "image", shape, img.data)
}

/// A native frame as (H, W, 4): uint8 for RGBA8, the float16 bits as
/// uint16 for RGBA16F (viewed as float16 on the Python side).
pub fn native_array(py: Python<'_>, img: core::NativeImage) -> PyResult<Bound<'_, PyAny>> {
    let shape = (img.height as usize, img.width as usize, 4);
    Ok(match img.format {
        core::TargetFormat::Rgba8 => array3(py, "image", shape, img.bytes)?.into_any(),
        core::TargetFormat::Rgba16Float => {
            let bits: Vec<u16> = img
                .bytes
                .chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect();
            array3(py, "image", shape, bits)?.into_any()
        }
    })
}

/// A mesh as a dict of arrays: positions (N,3) f32, normals (N,3) f32,
/// uvs (N,2) f32 in the image convention, indices (M,3) u32.
pub fn mesh_dict<'py>(py: Python<'py>, mesh: &core::Mesh) -> PyResult<Bound<'py, PyDict>> {
    let (n, m) = (mesh.positions.len(), mesh.indices.len());
    let uv: Vec<f32> = mesh.uvs.iter().flatten().copied().collect();
    let d = PyDict::new(py);
    d.set_item(
        "positions",
        array2(py, "positions", (n, 3), flat3(&mesh.positions))?,
    )?;
    d.set_item(
        "normals",
        array2(py, "normals", (n, 3), flat3(&mesh.normals))?,
    )?;
    d.set_item("uvs", array2(py, "uvs", (n, 2), uv)?)?;
    d.set_item(
        "indices",
        array2(py, "indices", (m, 3), flat3(&mesh.indices))?,
    )?;
    Ok(d)
}

/// A frame's plan as a dict (see `Renderer.plan` in the stubs).
pub fn plan_dict<'py>(
    py: Python<'py>,
    plan: &core::render::plan::FramePlan,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("doubling_passes", plan.doubling_passes)?;
    d.set_item("deferred", plan.deferred)?;
    d.set_item("per_vertex", plan.per_vertex)?;
    d.set_item("lights", plan.lights.clone())?;
    d.set_item(
        "shadow_layers",
        plan.shadows
            .iter()
            .map(|s| (s.light, s.layer, s.redraw))
            .collect::<Vec<_>>(),
    )?;
    d.set_item("eyes", plan.eyes)?;
    // The lights read from the static shade, and whether it was drawn anew.
    d.set_item("kept_lights", plan.reuse.as_ref().map(|r| r.kept.clone()))?;
    d.set_item(
        "static_shade_drawn",
        plan.reuse.as_ref().is_some_and(|r| r.rebuild),
    )?;
    let passes: Vec<(String, bool, String)> = plan
        .passes
        .iter()
        .map(|p| (p.pass.clone(), p.runs, p.reason.clone()))
        .collect();
    d.set_item("passes", passes)?;
    d.set_item("explain", plan.explain())?;
    Ok(d)
}
