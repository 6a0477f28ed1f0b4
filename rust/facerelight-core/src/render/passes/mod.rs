//! One file per pass; each owns its pipeline, layout and uniform buffer.

pub mod doubling;
pub mod gbuffer;
pub mod phong;
pub mod shadow;

/// The WGSL source of every pass, for validation without a GPU.
pub const SHADERS: &[(&str, &str)] = &[
    ("phong.wgsl", include_str!("../../../shaders/phong.wgsl")),
    (
        "doubling.wgsl",
        include_str!("../../../shaders/doubling.wgsl"),
    ),
    (
        "gbuffer.wgsl",
        include_str!("../../../shaders/gbuffer.wgsl"),
    ),
    ("shadow.wgsl", include_str!("../../../shaders/shadow.wgsl")),
];

pub(crate) fn shader(
    device: &wgpu::Device,
    label: &'static str,
    source: &'static str,
) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

pub(crate) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
