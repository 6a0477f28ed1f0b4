//! `#[repr(C)]` uniform layouts, mirrored field by field in the WGSL files.

use bytemuck::{Pod, Zeroable};

use crate::scene::MAX_LIGHTS;

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct LightUniform {
    pub position: [f32; 4],
    /// rgb D_l D_m x exposure; w: d0² (attenuation distance d0) or 0.
    pub diffuse: [f32; 4],
    /// rgb S_l S_m x exposure; w: 0 with an attenuation distance, else 1.
    pub specular: [f32; 4],
    /// layer (or −1), normal offset (world), PCF radius (texels), texel size (uv).
    pub shadow: [f32; 4],
    pub shadow_from_world: [[f32; 4]; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct PhongFrame {
    pub clip_from_world: [[f32; 4]; 4],
    pub world_from_clip: [[f32; 4]; 4],
    /// Camera centre, shininess.
    pub eye: [f32; 4],
    /// Ambient term x exposure, 0^s.
    pub ambient: [f32; 4],
    pub lights: [LightUniform; MAX_LIGHTS],
    /// The microfacet models' α² (α = roughness²), f0, roughness, 0.
    pub reflectance: [f32; 4],
    /// The spherical-harmonic ambient's coefficients times A_m and the
    /// exposure (rgb; w unused); zero without one.
    pub sh: [[f32; 4]; 9],
    /// The same coefficients times S_m and the exposure: the environment's
    /// specular reflection (microfacet model only).
    pub sh_specular: [[f32; 4]; 9],
    /// The GGX lobe's directional albedo f0 A + B against n.v, (A, B) at
    /// n.v = i / 15 for i = 0..16, two a vec4 (see [`super::uniforms::dfg_table`]).
    pub dfg: [[f32; 4]; 8],
    /// UNTINTED_SPECULAR: the detail texture's scale, the material's
    /// `untinted_knee`, 0, 0.
    pub untint: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct ShadowFrame {
    pub clip_from_world: [[f32; 4]; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct GBufferFrame {
    pub clip_from_world: [[f32; 4]; 4],
    pub depth_from_world: [f32; 4],
}

/// Interleaved vertex of the lighting passes: position, normal, uv.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Vertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub uv: [f32; 2],
}

/// Vertex of the G-buffer pass: triangles are drawn unindexed so each
/// vertex can carry its triangle's id.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct GBufferVertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub triangle: u32,
}

pub fn pad3(v: [f32; 3], w: f32) -> [f32; 4] {
    [v[0], v[1], v[2], w]
}
