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
    /// The source's angular radius seen from the face, radians (0: a
    /// point): the shadow filter widens to its penumbra (see
    /// `plan::rules::shadow_spread`).
    pub angular_radius: f32,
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
            angular_radius: 0.0,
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
            angular_radius: 0.0,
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

/// The specular term of the reflectance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum SpecularModel {
    /// The paper's `S_l S_m (r·v)^s`.
    #[default]
    Phong,
    /// A microfacet lobe: `S_l S_m D G F / (4 n·v)` with the GGX
    /// distribution D (α = roughness²), separable Smith–GGX shadowing G and
    /// Schlick's Fresnel F from `f0`.
    Ggx,
}

/// The diffuse term of the reflectance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DiffuseModel {
    /// `D_l D_m (n·l)`.
    #[default]
    Lambert,
    /// Lambert times Burley's retro-reflection factor
    /// `(1 + (F_D90 − 1)(1 − n·l)^5)(1 + (F_D90 − 1)(1 − n·v)^5)`,
    /// `F_D90 = 0.5 + 2 roughness (v·h)²`.
    Burley,
}

/// Skin's normal-incidence reflectance: refractive index 1.4 gives
/// ((1.4 − 1) / (1.4 + 1))² = 0.0278.
pub const SKIN_F0: f32 = 0.028;

/// The material: RGB ambient, diffuse and specular, the Phong shininess s,
/// and the reflectance models with their roughness and f0 (the defaults
/// are the paper's Phong with Lambert diffuse).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    pub ambient: [f32; 3],
    pub diffuse: [f32; 3],
    pub specular: [f32; 3],
    pub shininess: f32,
    pub specular_model: SpecularModel,
    pub diffuse_model: DiffuseModel,
    /// The GGX width α in (0, 1] (the perceptual roughness squared): GGX
    /// and Burley only (Burley's retro-reflection uses √α).
    pub roughness: f32,
    /// Fresnel reflectance at normal incidence, in [0, 1]: GGX only.
    pub f0: f32,
    /// The detail texture modulates the ambient and diffuse terms only: the
    /// specular reflection, off the skin's surface, takes no colour from the
    /// pigment below it (a detail made by dividing the photo, less the
    /// model's specular, by the model's diffuse). False: the detail
    /// modulates the whole colour, as the paper's GL_MODULATE.
    pub untinted_specular: bool,
    /// With `untinted_specular`: below this detail multiplier the texel is
    /// darker than the face's skin (hair, brows) and its highlight fades
    /// linearly to the tinted one at 0; at and above it, untinted. 0:
    /// untinted everywhere.
    pub untinted_knee: f32,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            ambient: [0.8; 3],
            diffuse: [0.8; 3],
            specular: [0.0; 3],
            shininess: 1.0,
            specular_model: SpecularModel::Phong,
            diffuse_model: DiffuseModel::Lambert,
            roughness: 0.5,
            f0: SKIN_F0,
            untinted_specular: false,
            untinted_knee: 0.0,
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
    /// A normal-dependent ambient: 9 spherical-harmonic coefficients (RGB)
    /// of irradiance, `E(n) = Σ c_i Y_i(n)` in the order of
    /// [`crate::env::sh_basis`] (an environment's remainder, see
    /// [`crate::env`]). The ambient term is then `A_m (ambient + max(E(n), 0))`.
    pub sh_ambient: Option<[[f32; 3]; 9]>,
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
        if let Some(sh) = &self.sh_ambient {
            if let Some(x) = sh.iter().flatten().find(|x| !x.is_finite()) {
                return Err(InputError::new(
                    "sh_ambient",
                    format!("expected finite coefficients, found {x}"),
                ));
            }
        }
        let m = &self.material;
        finite_nonneg("material.ambient", &m.ambient)?;
        finite_nonneg("material.diffuse", &m.diffuse)?;
        finite_nonneg("material.specular", &m.specular)?;
        finite_nonneg("material.shininess", &[m.shininess])?;
        if !(m.roughness > 0.0 && m.roughness <= 1.0) {
            return Err(InputError::new(
                "material.roughness",
                format!("expected a value in (0, 1], got {}", m.roughness),
            ));
        }
        if !(0.0..=1.0).contains(&m.f0) {
            return Err(InputError::new(
                "material.f0",
                format!("expected a value in [0, 1], got {}", m.f0),
            ));
        }
        Ok(())
    }
}
