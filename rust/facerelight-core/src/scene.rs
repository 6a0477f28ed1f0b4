//! Lights and material of the Phong model of section 4 of the paper:
//! `I_X = A_l·A_m + D_l·D_m·(l·n) + S_l·S_m·(r·v)^s` per light and channel.

use crate::error::InputError;

/// The most lights one frame takes (the fixed-function limit the paper used).
pub const MAX_LIGHTS: usize = 8;

/// Where a light is: a point (world position) or a direction (towards the light).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LightKind {
    Point { position: [f32; 3] },
    Directional { direction: [f32; 3] },
}

/// One light: RGB ambient, diffuse and specular intensities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    pub kind: LightKind,
    pub ambient: [f32; 3],
    pub diffuse: [f32; 3],
    pub specular: [f32; 3],
    /// Whether the light casts shadows when the frame asks for them.
    pub casts_shadow: bool,
    /// Point lights only: the distance d0 at which the intensities hold;
    /// they fall off as (d0 / d)² (GL's quadratic attenuation). 0: none.
    pub attenuation_distance: f32,
}

impl Light {
    /// A light of one colour for diffuse and specular, no ambient.
    pub fn point(position: [f32; 3], color: [f32; 3]) -> Self {
        Light {
            kind: LightKind::Point { position },
            ambient: [0.0; 3],
            diffuse: color,
            specular: color,
            casts_shadow: true,
            attenuation_distance: 0.0,
        }
    }
    pub fn directional(direction: [f32; 3], color: [f32; 3]) -> Self {
        Light {
            kind: LightKind::Directional { direction },
            ambient: [0.0; 3],
            diffuse: color,
            specular: color,
            casts_shadow: true,
            attenuation_distance: 0.0,
        }
    }
    /// True when the light adds nothing at all.
    pub fn is_dark(&self) -> bool {
        self.peak() <= 0.0
    }
    /// The largest intensity the light contributes in any channel.
    pub fn peak(&self) -> f32 {
        self.ambient
            .iter()
            .chain(&self.diffuse)
            .chain(&self.specular)
            .fold(0.0_f32, |m, &v| m.max(v))
    }
}

/// Phong material: RGB ambient, diffuse and specular, and the shininess s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub ambient: [f32; 3],
    pub diffuse: [f32; 3],
    pub specular: [f32; 3],
    pub shininess: f32,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            ambient: [0.8; 3],
            diffuse: [0.8; 3],
            specular: [0.0; 3],
            shininess: 1.0,
        }
    }
}

/// What lights the face: up to [`MAX_LIGHTS`] lights and a light-independent
/// ambient term (the room's ambient light measured at acquisition), which
/// multiplies the material's ambient colour.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    pub lights: Vec<Light>,
    pub ambient: [f32; 3],
    pub material: Material,
}

fn finite_nonneg(arg: &str, v: &[f32]) -> Result<(), InputError> {
    if let Some(x) = v.iter().find(|x| !x.is_finite() || **x < 0.0) {
        return Err(InputError::new(
            arg,
            format!("expected finite values >= 0, found {x}"),
        ));
    }
    Ok(())
}

impl Scene {
    pub fn validate(&self) -> Result<(), InputError> {
        if self.lights.len() > MAX_LIGHTS {
            return Err(InputError::new(
                "lights",
                format!("at most {MAX_LIGHTS} lights, got {}", self.lights.len()),
            ));
        }
        for (i, l) in self.lights.iter().enumerate() {
            let arg = format!("lights[{i}]");
            finite_nonneg(&arg, &l.ambient)?;
            finite_nonneg(&arg, &l.diffuse)?;
            finite_nonneg(&arg, &l.specular)?;
            match l.kind {
                LightKind::Point { position } => {
                    if position.iter().any(|v| !v.is_finite()) {
                        return Err(InputError::new(arg, "position must be finite"));
                    }
                }
                LightKind::Directional { direction } => {
                    let len2: f32 = direction.iter().map(|v| v * v).sum();
                    if !len2.is_finite() || len2 <= 0.0 {
                        return Err(InputError::new(
                            arg,
                            format!("direction must be finite and non-zero, got {direction:?}"),
                        ));
                    }
                }
            }
        }
        finite_nonneg("ambient", &self.ambient)?;
        let m = &self.material;
        finite_nonneg("material.ambient", &m.ambient)?;
        finite_nonneg("material.diffuse", &m.diffuse)?;
        finite_nonneg("material.specular", &m.specular)?;
        finite_nonneg("material.shininess", &[m.shininess])?;
        Ok(())
    }
}
