//! What a frame is asked to do, apart from the scene: the target and detail
//! formats, the lighting schedule and the per-frame options, with every
//! check of a frame option in [`FrameOptions::validate`].

use crate::error::InputError;

use super::caster;

/// The most doubling passes a frame may run: multipliers up to 2^8.
pub const MAX_DOUBLING_PASSES: u32 = 8;

/// The widest percentage-closer filter, in shadow-map texels each side of
/// the lookup (a (2r + 1)² kernel).
pub const MAX_PCF_RADIUS: u32 = 4;

/// Default shadow-map size, texels per side.
pub const DEFAULT_SHADOW_MAP_SIZE: u32 = 1024;

/// The colour target of the lighting passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetFormat {
    /// 8-bit fixed point, as the paper's hardware: each doubling pass costs a bit.
    Rgba8,
    /// Half float: the same image without the loss.
    Rgba16Float,
}

impl TargetFormat {
    pub fn parse(s: &str) -> Result<Self, InputError> {
        match s {
            "rgba8" => Ok(Self::Rgba8),
            "rgba16f" | "float" => Ok(Self::Rgba16Float),
            other => Err(InputError::new(
                "target",
                format!("expected \"rgba8\" or \"rgba16f\", got {other:?}"),
            )),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Rgba8 => "rgba8",
            Self::Rgba16Float => "rgba16f",
        }
    }
    pub(crate) fn wgpu(self) -> wgpu::TextureFormat {
        match self {
            Self::Rgba8 => wgpu::TextureFormat::Rgba8Unorm,
            Self::Rgba16Float => wgpu::TextureFormat::Rgba16Float,
        }
    }
    pub(crate) fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Rgba8 => 4,
            Self::Rgba16Float => 8,
        }
    }
}

/// How a detail texture's multipliers are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DetailFormat {
    /// Half floats: 11 significant bits at any value (8 bytes a texel).
    #[default]
    Rgba16Float,
    /// 8 bits a channel, as the paper's engine stored it (section 5): of
    /// m / 2^k, with 2^k the smallest power of two at or above the largest
    /// multiplier, so nothing clamps. Stored as the square root of m / 2^k
    /// and squared after filtering: steps of 2 sqrt(m 2^k) / 255, finer
    /// than the paper's 2^k / 255 wherever m < 2^k / 4 (most skin). Half
    /// the bytes, and the format a software rasterizer filters fastest.
    Rgba8,
}

impl DetailFormat {
    pub fn parse(s: &str) -> Result<Self, InputError> {
        match s {
            "rgba16f" => Ok(DetailFormat::Rgba16Float),
            "rgba8" => Ok(DetailFormat::Rgba8),
            other => Err(InputError::new(
                "detail_format",
                format!("expected \"rgba16f\" or \"rgba8\", got {other:?}"),
            )),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DetailFormat::Rgba16Float => "rgba16f",
            DetailFormat::Rgba8 => "rgba8",
        }
    }

    /// The power of two the stored values are divided by.
    pub fn scale_for(self, max_value: f32) -> f32 {
        match self {
            DetailFormat::Rgba16Float => 1.0,
            DetailFormat::Rgba8 => {
                let k = max_value.max(f32::MIN_POSITIVE).log2().ceil().max(0.0);
                let mut scale = k.exp2();
                // log2 can round below an exact power of two's neighbour.
                while scale < max_value {
                    scale *= 2.0;
                }
                scale
            }
        }
    }
}

/// Where lighting is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lighting {
    /// Per pixel (interpolated normals).
    #[default]
    PerPixel,
    /// Per vertex, as the fixed-function GL_LIGHTING the paper used.
    PerVertex,
    /// The planner picks: per vertex where the mesh is so dense on screen
    /// that its vertices sample the surface more finely than the pixels
    /// (see [`super::plan::PER_VERTEX_PIXELS_PER_TRIANGLE`]), else per pixel.
    Auto,
}

/// How per-pixel lighting is scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Shading {
    /// The planner picks (see [`super::plan::deferred_pays`]).
    #[default]
    Auto,
    /// Lit as the mesh is rasterized: no extra pass, but a software
    /// rasterizer shades small triangles' pixels several times over.
    Forward,
    /// Normal and uv per pixel first, then every covered pixel lit once.
    Deferred,
}

/// Per-frame settings that are not the scene. The default is every option
/// off: no doubling passes, no shadows, PCF 0, no eyes, no reuse between
/// frames, the lighting and shading the planner picks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameOptions {
    /// n: the lighting pass is scaled by 2^-n and followed by n doubling
    /// passes. `None`: none, unless [`FrameOptions::paper_doubling`] (the
    /// lighting shader multiplies light and detail in float and the target
    /// clamps once, at the write: what the doubling passes rebuilt on the
    /// paper's hardware, whose lit colours clamped before the texture
    /// multiplied them). At most [`MAX_DOUBLING_PASSES`].
    pub doubling_passes: Option<u32>,
    /// With `doubling_passes` `None`: count the passes as the paper's engine
    /// (section 5), the fewest that cover the brightest texel times the
    /// brightest light, on 8-bit targets (none on float ones). Each pass
    /// costs a full-screen blend and a bit of precision.
    pub paper_doubling: bool,
    pub lighting: Lighting,
    /// Forward or deferred per-pixel lighting (per-vertex is always forward).
    pub shading: Shading,
    /// Shadow maps for the lights that cast shadows.
    pub shadows: bool,
    /// PCF radius in texels (0: one bilinear comparison tap), at most
    /// [`MAX_PCF_RADIUS`].
    pub pcf_radius: u32,
    /// Broad lights (`Light::angular_radius`) spread their PCF taps over
    /// their penumbra ([`super::plan::shadow_spread`]): soft shadows for the
    /// same taps, at the cost of lookups further apart.
    pub soft_shadows: bool,
    /// Draw the eye highlights when the face has eyes.
    pub eyes: bool,
    /// Run every pass the options allow even where the planner would skip
    /// it (to check that skipping changes nothing).
    pub force_all_passes: bool,
    /// Copy the frame to a staging buffer in the frame's own submission
    /// and queue it for [`super::Renderer::read_back`] (one queue submission
    /// fewer than a separate copy). Frames queue up, oldest read first, so
    /// frame n can be read back while frame n + 1 draws (see
    /// [`super::MAX_QUEUED_READBACKS`]).
    pub read_back: bool,
    /// Cull back faces on meshes whose winding agrees with their normals
    /// (measured 3-7 % faster on the sample face; silhouettes of scans with
    /// folds can lose a few pixels, so it is off by default).
    pub cull_back_faces: bool,
    /// Reuse work between frames, for frames that are seen rather than kept
    /// (a live view, a benchmark): keep the sum of the lights that did not
    /// change between frames in a float texture and draw only the lights
    /// that changed (see [`super::plan::ShadeCache`]; the planner falls back
    /// to the whole frame where nothing stays), and redraw shadow maps into
    /// depth slices instead of clearing them (see
    /// [`super::plan::SHADOW_DEPTH_SLICES`]). Such a frame matches the frame
    /// drawn whole to within float rounding, not bit for bit: it depends on
    /// the frames before it. Off (the default), every frame is a function
    /// of its inputs alone: drawn whole, each shadow map redrawn into a
    /// cleared layer, so the same inputs give the same bytes whatever the
    /// renderer drew before.
    pub reuse_lights: bool,
}

impl FrameOptions {
    /// Every check of a frame option, naming the option that fails.
    /// [`super::plan::plan_frame`] (so `Renderer::plan` and
    /// `Renderer::render`) calls it.
    pub fn validate(&self) -> Result<(), InputError> {
        if self.pcf_radius > MAX_PCF_RADIUS {
            return Err(InputError::new(
                "pcf_radius",
                format!("expected 0..={MAX_PCF_RADIUS}, got {}", self.pcf_radius),
            ));
        }
        if let Some(n) = self.doubling_passes {
            if n > MAX_DOUBLING_PASSES {
                return Err(InputError::new(
                    "doubling_passes",
                    format!("at most {MAX_DOUBLING_PASSES}, got {n}"),
                ));
            }
        }
        Ok(())
    }
}

/// How a renderer draws shadow maps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowOptions {
    /// Texels per side of each map.
    pub map_size: u32,
    /// How far the caster drawn into the maps may depart from the mesh, in
    /// texels (see [`caster`]); 0 draws the full mesh.
    pub caster_error_texels: f32,
}

impl Default for ShadowOptions {
    fn default() -> Self {
        Self {
            map_size: DEFAULT_SHADOW_MAP_SIZE,
            caster_error_texels: caster::DEFAULT_CASTER_ERROR_TEXELS,
        }
    }
}
