//! facerelight core: the wgpu renderer of the lightweight face-relighting
//! method (Paris, Sillion & Quan 2003) and its Gaussian-sphere reflectance
//! maps. No Python here; `facerelight-py` binds it.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod camera;
pub mod env;
pub mod error;
pub mod gpu;
pub mod image_io;
pub mod mesh;
pub mod occlusion;
pub mod render;
pub mod scene;
pub mod simplify;
pub mod sphere;

pub use camera::Camera;
pub use env::{extract_lights, read_env, EnvLight, EnvLighting, EnvMap};
pub use error::{Error, GpuError, InputError, IoError, Result};
pub use gpu::{AdapterChoice, GpuContext};
pub use mesh::Mesh;
pub use render::{
    DetailFormat, Face, FrameOptions, GBuffer, GBufferRenderer, GpuEyes, Image, NativeImage,
    Renderer, TargetFormat,
};
pub use scene::{
    DiffuseModel, Light, LightKind, Material, Scene, SpecularModel, MAX_LIGHTS, SKIN_F0,
};
