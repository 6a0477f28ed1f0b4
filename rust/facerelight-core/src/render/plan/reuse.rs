//! Frame coherence: which lights a frame takes from the sum kept since an
//! earlier frame instead of drawing them again.
//!
//! Lighting is a sum over the lights (section 4): the shade of a pixel is
//! ambient + Σ light_i, and only then multiplied by the detail texture. So
//! the sum of the lights that did not change can be kept per pixel, in a
//! float texture (the *static shade*), while the camera, the mesh, the
//! material and those lights stay as they were; each later frame draws the
//! lights that changed and adds the texture before the detail, the
//! ambient, the eye highlights and the conversion to the target, which are
//! drawn every frame as before. The texture holds the lights' shadows
//! too, so the kept lights' shadow maps are not read either.
//!
//! The rule, [`plan_reuse`]: reuse the texture while every light it holds
//! is unchanged and the view is the same; redraw it with the lights that
//! were unchanged over the last two frames (a light dragged in the viewer,
//! the others still), which a frame pays once (a pass of those lights into
//! the texture) and every later frame gets back; otherwise draw the whole
//! frame, since a texture drawn for lights that move next frame would cost
//! a pass and save nothing.

use crate::camera::Camera;
use crate::scene::{Light, Material};

use super::super::options::{FrameOptions, Lighting};
use super::{FramePlan, PlanInputs};

/// Bytes per pixel of the static-shade texture (RGBA 32-bit float: the
/// kept sum loses nothing against a sum drawn in one pass).
pub const STATIC_SHADE_BYTES_PER_PIXEL: u32 = 16;

/// Bytes of the static-shade texture of a `width` x `height` frame.
pub fn static_shade_bytes((width, height): (u32, u32)) -> u64 {
    u64::from(width) * u64::from(height) * u64::from(STATIC_SHADE_BYTES_PER_PIXEL)
}

/// Everything but the lights that the static shade depends on: two frames
/// with equal keys light every pixel alike for equal lights.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewKey {
    mesh: u64,
    camera: Camera,
    material: Material,
    /// 2^-n times the detail texture's scale: it multiplies every light.
    exposure: f32,
    image_size: (u32, u32),
    shadow_map_size: u32,
    lighting: Lighting,
    shadows: bool,
    pcf_radius: u32,
    soft_shadows: bool,
    cull_back_faces: bool,
    /// The detail texture, where the static shade depends on it (the
    /// material's untinted specular is divided by it).
    detail: Option<u64>,
}

impl ViewKey {
    /// The key of a frame planned with `inputs` as `plan` (whose doubling
    /// passes, with the detail texture's scale, give the light gain); `None`
    /// without a camera (such a frame is only planned, not drawn).
    pub fn new(inputs: &PlanInputs<'_>, plan: &FramePlan) -> Option<Self> {
        let options: &FrameOptions = inputs.options;
        let exposure = plan.exposure(inputs.detail.map_or(1.0, |d| d.scale));
        Some(ViewKey {
            mesh: inputs.mesh.id,
            camera: inputs.camera?.clone(),
            material: inputs.scene.material,
            exposure,
            image_size: inputs.image_size,
            shadow_map_size: inputs.shadow_map_size,
            lighting: super::frame_lighting(inputs),
            shadows: options.shadows,
            pcf_radius: options.pcf_radius,
            soft_shadows: options.soft_shadows,
            cull_back_faces: options.cull_back_faces,
            detail: inputs
                .detail
                .filter(|_| inputs.scene.material.untinted_specular)
                .map(|d| d.id),
        })
    }
}

/// What a frame drew, as the next frame's planner compares it.
#[derive(Debug, Clone, PartialEq)]
struct LastFrame {
    view: ViewKey,
    /// (scene index, light) of every light drawn.
    lights: Vec<(usize, Light)>,
    /// The lights it found unchanged from the frame before it.
    unchanged: Vec<usize>,
}

/// What the static-shade texture holds and the last frame drawn: the
/// renderer's memory between frames, read by [`plan_reuse`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShadeCache {
    last: Option<LastFrame>,
    /// The view and lights whose sum the texture holds.
    held: Option<(ViewKey, Vec<(usize, Light)>)>,
}

/// Which lights a frame takes from the static shade.
#[derive(Debug, Clone, PartialEq)]
pub struct ReusePlan {
    /// Scene indices of the lights whose sum is read from the texture.
    pub kept: Vec<usize>,
    /// The texture is drawn anew with `kept` first, this frame.
    pub rebuild: bool,
    /// The rebuild's lighting is deferred (see [`super::deferred_pays`]).
    pub deferred: bool,
}

/// The decision and the sentence `--explain` gives for it.
pub(crate) struct ReuseDecision {
    pub reuse: Option<ReusePlan>,
    pub reason: String,
}

impl ShadeCache {
    /// Empty: the first frame is drawn whole.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a frame drawn as `plan` from `inputs` (what it drew and what
    /// it did with the texture), once the frame is submitted.
    pub fn record(&mut self, inputs: &PlanInputs<'_>, plan: &FramePlan) {
        let Some(view) = ViewKey::new(inputs, plan) else {
            self.last = None;
            return;
        };
        let (scene_lights, lights) = (&inputs.scene.lights, &plan.lights);
        let unchanged = self.unchanged(&view, scene_lights, lights);
        if let Some(r) = plan.reuse.as_ref().filter(|r| r.rebuild) {
            let held = r.kept.iter().map(|&i| (i, scene_lights[i])).collect();
            self.held = Some((view.clone(), held));
        }
        self.last = Some(LastFrame {
            view,
            lights: lights.iter().map(|&i| (i, scene_lights[i])).collect(),
            unchanged,
        });
    }

    /// Forgets the texture's contents (it was released or never drawn).
    pub fn forget_texture(&mut self) {
        self.held = None;
    }

    /// The lights of `lights` equal to the last frame's light of the same
    /// index, under the same view (none under another).
    fn unchanged(&self, view: &ViewKey, scene_lights: &[Light], lights: &[usize]) -> Vec<usize> {
        match &self.last {
            Some(last) if last.view == *view => lights
                .iter()
                .copied()
                .filter(|&i| last.lights.contains(&(i, scene_lights[i])))
                .collect(),
            _ => Vec::new(),
        }
    }

    /// The held lights, if the texture is valid for `view` and they are all
    /// drawn, unchanged, in this frame.
    fn valid_held(
        &self,
        view: &ViewKey,
        scene_lights: &[Light],
        lights: &[usize],
    ) -> Option<Vec<usize>> {
        let (held_view, held) = self.held.as_ref()?;
        let valid = held_view == view
            && held
                .iter()
                .all(|(i, l)| lights.contains(i) && scene_lights.get(*i) == Some(l));
        valid.then(|| held.iter().map(|(i, _)| *i).collect())
    }
}

fn list(lights: &[usize]) -> String {
    lights
        .iter()
        .map(|i| i.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Which lights of `plan`'s (its doubling passes decided) the frame takes
/// from the static shade, and why (see the module's rule).
/// `deferred_for(lights)`: whether a rebuild of those lights is lit deferred.
pub(crate) fn plan_reuse(
    inputs: &PlanInputs<'_>,
    cache: &ShadeCache,
    plan: &FramePlan,
    deferred_for: impl Fn(&[usize]) -> bool,
) -> ReuseDecision {
    let lights = &plan.lights;
    let options = inputs.options;
    let none = |reason: String| ReuseDecision {
        reuse: None,
        reason,
    };
    if !options.reuse_lights {
        return none("not asked for (reuse_lights off): every light drawn".into());
    }
    if options.force_all_passes {
        return none("every pass forced: every light drawn".into());
    }
    let Some(view) = ViewKey::new(inputs, plan) else {
        return none("no camera: a frame drawn whole".into());
    };
    if lights.is_empty() {
        return none("no lights to keep".into());
    }
    let scene_lights = &inputs.scene.lights;
    let unchanged = cache.unchanged(&view, scene_lights, lights);
    // Unchanged over the last two frames: still since the frame before last.
    let settled = match &cache.last {
        Some(last) if !unchanged.is_empty() => unchanged.iter().all(|i| last.unchanged.contains(i)),
        _ => false,
    };
    let (width, height) = inputs.image_size;
    let bytes = static_shade_bytes(inputs.image_size);
    let texture = format!(
        "a float texture of {width}x{height} ({STATIC_SHADE_BYTES_PER_PIXEL} B a pixel, {:.1} MiB)",
        bytes as f64 / f64::from(1u32 << 20)
    );
    let rebuild = |kept: Vec<usize>, why: &str| {
        let deferred = deferred_for(&kept);
        ReuseDecision {
            reason: format!(
                "light(s) {} {why}: their sum drawn into {texture}, kept for the next frames",
                list(&kept)
            ),
            reuse: Some(ReusePlan {
                kept,
                rebuild: true,
                deferred,
            }),
        }
    };
    if let Some(held) = cache.valid_held(&view, scene_lights, lights) {
        let more = unchanged.iter().any(|i| !held.contains(i));
        if settled && more {
            return rebuild(
                unchanged,
                "unchanged over two frames, more than the texture holds",
            );
        }
        let drawn = lights.len() - held.len();
        return ReuseDecision {
            reason: format!(
                "light(s) {} unchanged: their sum read from {texture}; {drawn} light(s) drawn",
                list(&held)
            ),
            reuse: Some(ReusePlan {
                kept: held,
                rebuild: false,
                deferred: false,
            }),
        };
    }
    if settled {
        return rebuild(unchanged, "unchanged over two frames");
    }
    let reason = match &cache.last {
        None => "the first frame: drawn whole".to_string(),
        Some(last) if last.view != view => {
            "the camera, mesh, material or exposure changed: drawn whole".to_string()
        }
        Some(_) if unchanged.is_empty() => "every light changed: drawn whole".to_string(),
        Some(_) => format!(
            "light(s) {} unchanged for one frame only: drawn whole (a sum kept for lights \
             that move next would cost a pass and save none)",
            list(&unchanged)
        ),
    };
    none(reason)
}
