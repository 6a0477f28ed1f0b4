//! HDR environment maps and their lights: an equirectangular map read from
//! OpenEXR or Radiance HDR (by content), split by median cut (Debevec 2005) on a
//! summed-area table into a few directional lights, and what the lights do
//! not carry projected onto a 9-coefficient spherical-harmonic irradiance
//! (Ramamoorthi & Hanrahan 2001).
//!
//! **Orientation** (the world frame of the captures): +y up; the column u
//! (0 … W−1) is the azimuth φ = 2π (u + 0.5) / W − π, measured from +z
//! (towards the camera) to +x; the row v (0 … H−1) is the elevation
//! θ = π/2 − π (v + 0.5) / H; the direction of (u, v) is
//! (cos θ sin φ, sin θ, cos θ cos φ). A yaw rotation by ρ degrees turns the
//! environment about +y from +z towards +x (φ becomes φ + ρ).
//!
//! **Units: flash units.** A radiance of 1/π over the whole sphere gives
//! every surface irradiance 1, the acquisition flash's. A light's colour is
//! the irradiance it gives a surface facing it, so the engine's Lambert
//! term `D_m (n·l) D_l` is the map's irradiance times `D_m` (no 1/π).
//!
//! **What the lights carry.** Only the radiance above the map's mean (per
//! pixel, `L · max(1 − Ȳ/Y, 0)` with Y the luminance): the constant part
//! is exactly representable by the spherical harmonics and casts no
//! directional shadow. Median cut splits that excess into
//! [`MEDIAN_CUT_REGIONS`] regions of about equal power; regions are
//! gathered, most powerful first, into clusters that stay within a cone of
//! [`CLUSTER_HALF_ANGLE_DEG`]; the `max_lights` most powerful clusters are
//! the lights. A light's direction is its cluster's vector irradiance
//! `V = ∫ L l dω` normalised, its colour `V_c · l` per channel, so its
//! Lambert term equals the cluster's wherever the whole cluster is above
//! the surface's horizon (the first two spherical-harmonic bands of the
//! cluster exactly). The harmonics hold the whole map minus the lights
//! (as deltas): lights and harmonics carry the map's total power.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, InputError, IoError};

/// The largest environment read (width × height).
pub const MAX_ENV_WIDTH: u32 = 8192;
pub const MAX_ENV_HEIGHT: u32 = 4096;
/// The median cut runs on a table at most about this wide (see `extract`).
const SAT_WIDTH: usize = 1024;
/// Regions of the median cut.
pub const MEDIAN_CUT_REGIONS: usize = 64;
/// A light gathers regions while its cluster fits a cone of this half-angle
/// (the spread of its power: mean resultant length ≥ (1 + cos α) / 2).
pub const CLUSTER_HALF_ANGLE_DEG: f64 = 30.0;

/// Rec. 709 luminance weights.
const LUMA: [f64; 3] = [0.2126, 0.7152, 0.0722];

/// The real spherical harmonics of bands 0–2, in the order
/// (0,0), (1,−1), (1,0), (1,1), (2,−2), (2,−1), (2,0), (2,1), (2,2), at the
/// unit vector (x, y, z) of the world frame: 0.282095; 0.488603 (y, z, x);
/// 1.092548 (xy, yz), 0.315392 (3z² − 1), 1.092548 xz, 0.546274 (x² − y²).
pub fn sh_basis(d: [f64; 3]) -> [f64; 9] {
    let [x, y, z] = d;
    [
        0.282_094_792,
        0.488_602_512 * y,
        0.488_602_512 * z,
        0.488_602_512 * x,
        1.092_548_431 * x * y,
        1.092_548_431 * y * z,
        0.315_391_565 * (3.0 * z * z - 1.0),
        1.092_548_431 * x * z,
        0.546_274_215 * (x * x - y * y),
    ]
}

/// The largest |Y_i| over the sphere, per coefficient of [`sh_basis`].
pub const SH_BASIS_MAX: [f32; 9] = [
    0.282_094_8,
    0.488_602_5,
    0.488_602_5,
    0.488_602_5,
    0.546_274_2,
    0.546_274_2,
    0.630_783_1,
    0.546_274_2,
    0.546_274_2,
];

/// Ramamoorthi & Hanrahan's convolution of radiance with the clamped
/// cosine, per band: π, 2π/3, π/4.
pub const SH_BAND_FACTOR: [f64; 9] = [
    std::f64::consts::PI,
    2.0 * std::f64::consts::PI / 3.0,
    2.0 * std::f64::consts::PI / 3.0,
    2.0 * std::f64::consts::PI / 3.0,
    std::f64::consts::FRAC_PI_4,
    std::f64::consts::FRAC_PI_4,
    std::f64::consts::FRAC_PI_4,
    std::f64::consts::FRAC_PI_4,
    std::f64::consts::FRAC_PI_4,
];

/// The irradiance of 9 coefficients (of [`sh_basis`]) at the unit normal
/// `n`, per channel, not clamped.
pub fn sh_irradiance(sh: &[[f32; 3]; 9], n: [f64; 3]) -> [f64; 3] {
    let y = sh_basis(n);
    let mut e = [0.0; 3];
    for (c, yi) in sh.iter().zip(y) {
        for k in 0..3 {
            e[k] += f64::from(c[k]) * yi;
        }
    }
    e
}

/// A bound on the irradiance of `sh` in any direction and channel:
/// |c0| Y0 + Σ |c_i| max |Y_i|.
pub fn sh_bound(sh: &[[f32; 3]; 9]) -> f32 {
    (0..3)
        .map(|k| {
            sh.iter()
                .zip(SH_BASIS_MAX)
                .map(|(c, m)| c[k].abs() * m)
                .sum::<f32>()
        })
        .fold(0.0, f32::max)
}

/// An equirectangular environment: linear RGB, rows top (up) to bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvMap {
    pub width: u32,
    pub height: u32,
    /// width × height × 3 values.
    pub data: Vec<f32>,
}

impl EnvMap {
    /// Checks a map: 2:1, within [`MAX_ENV_WIDTH`] × [`MAX_ENV_HEIGHT`],
    /// finite and non-negative. `what` names it in errors.
    pub fn new(what: &str, width: u32, height: u32, data: Vec<f32>) -> Result<Self, InputError> {
        check_env(what, width, height, &data)?;
        Ok(EnvMap {
            width,
            height,
            data,
        })
    }
}

/// The checks of [`EnvMap::new`] on borrowed values.
pub fn check_env(what: &str, width: u32, height: u32, data: &[f32]) -> Result<(), InputError> {
    {
        check_size(what, width, height)?;
        let expected = width as usize * height as usize * 3;
        if data.len() != expected {
            return Err(InputError::new(
                what,
                format!(
                    "expected {width}x{height}x3 = {expected} values, got {}",
                    data.len()
                ),
            ));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite() || *v < 0.0) {
            let px = i / 3;
            return Err(InputError::new(
                what,
                format!(
                    "radiance must be finite and >= 0, found {} at pixel (x {}, y {})",
                    data[i],
                    px % width as usize,
                    px / width as usize
                ),
            ));
        }
        Ok(())
    }
}

fn check_size(what: &str, width: u32, height: u32) -> Result<(), InputError> {
    check_env_size(what, width, height, u64::MAX)
}

/// Checks the size a map's file declares, before any pixel is read: not
/// empty, within [`MAX_ENV_WIDTH`] × [`MAX_ENV_HEIGHT`], at most `max_pixels`
/// pixels (the caller's budget for any image), twice as wide as high.
pub fn check_env_size(
    what: &str,
    width: u32,
    height: u32,
    max_pixels: u64,
) -> Result<(), InputError> {
    if width == 0 || height == 0 {
        return Err(InputError::new(what, "the environment map is empty"));
    }
    if width > MAX_ENV_WIDTH || height > MAX_ENV_HEIGHT {
        return Err(InputError::new(
            what,
            format!("{width}x{height} is larger than the {MAX_ENV_WIDTH}x{MAX_ENV_HEIGHT} read"),
        ));
    }
    let pixels = u64::from(width) * u64::from(height);
    if pixels > max_pixels {
        return Err(InputError::new(
            what,
            format!(
                "declares {width}x{height} = {} pixels, over the limit of {}",
                grouped(pixels),
                grouped(max_pixels)
            ),
        ));
    }
    if width != 2 * height {
        return Err(InputError::new(
            what,
            format!("an equirectangular map is twice as wide as high, got {width}x{height}"),
        ));
    }
    Ok(())
}

/// `n` with its digits in groups of three, as the image readers write it.
fn grouped(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::with_capacity(digits.len() + digits.len() / 3);
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// The first bytes of an OpenEXR file.
const EXR_MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];

/// Reads an equirectangular environment, by the file's content whatever its
/// name: OpenEXR (half or float; the part [`crate::image_io::read_exr`]
/// decodes, the first with R, G and B channels) or Radiance HDR. The size of
/// what will be decoded is checked by [`check_env_size`] against
/// `max_pixels` before any memory is taken for its pixels, the pixels as
/// [`EnvMap::new`] checks them; errors name the path.
pub fn read_env(path: &Path, max_pixels: u64) -> Result<EnvMap, Error> {
    let shown = path.display().to_string();
    crate::image_io::require_file(path)?;
    let format_err = |message: String| -> Error {
        IoError::Format {
            path: shown.clone(),
            message,
        }
        .into()
    };
    let mut head = Vec::with_capacity(EXR_MAGIC.len());
    std::fs::File::open(path)
        .and_then(|f| f.take(EXR_MAGIC.len() as u64).read_to_end(&mut head))
        .map_err(|source| {
            Error::from(IoError::Io {
                path: shown.clone(),
                source,
            })
        })?;
    let (width, height, rgb) = if head == EXR_MAGIC {
        let (w, h, rgba) = crate::image_io::read_exr_checked(path, |w, h| {
            Ok(check_env_size(&shown, w, h, max_pixels)?)
        })?;
        let rgb: Vec<f32> = rgba
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        (w, h, rgb)
    } else if head.starts_with(b"#?") {
        let open = || {
            image::ImageReader::open(path)
                .map_err(|e| format_err(format!("could not open: {e}")))
                .map(|r| {
                    let mut r = r;
                    r.set_format(image::ImageFormat::Hdr);
                    r
                })
        };
        let (w, h) = open()?
            .into_dimensions()
            .map_err(|e| format_err(format!("not a readable Radiance HDR file: {e}")))?;
        check_env_size(&shown, w, h, max_pixels)?;
        let img = open()?
            .decode()
            .map_err(|e| format_err(format!("not a readable Radiance HDR file: {e}")))?
            .into_rgb32f();
        (img.width(), img.height(), img.into_raw())
    } else {
        let found = if head.starts_with(b"\x89PNG") {
            " (it is a PNG file)"
        } else if head.starts_with(&[0xff, 0xd8]) {
            " (it is a JPEG file)"
        } else {
            ""
        };
        return Err(format_err(format!(
            "not an OpenEXR or Radiance HDR file{found}"
        )));
    };
    Ok(EnvMap::new(&shown, width, height, rgb)?)
}

/// One light of an environment: the direction towards it (unit), its
/// colour (the irradiance it gives a surface facing it, flash units) and,
/// for shadow softness, the solid angle of the uniform cap that casts
/// shadows as soft as its cluster's (see [`shadow_cap_radius`]; 0 for a
/// point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvLight {
    pub direction: [f32; 3],
    pub rgb: [f32; 3],
    pub solid_angle: f32,
}

/// An environment as lights plus a spherical-harmonic irradiance:
/// `E(n) = Σ sh[i] Y_i(n)` ([`sh_basis`]), flash units.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvLighting {
    pub lights: Vec<EnvLight>,
    pub sh: [[f32; 3]; 9],
}

/// A rectangle of pixels [u0, u1) × [v0, v1).
#[derive(Debug, Clone, Copy)]
struct Region {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    power: f64,
}

/// A summed-area table of per-pixel weights, (H + 1) × (W + 1).
struct Sat {
    w: usize,
    s: Vec<f64>,
}

impl Sat {
    /// `row(v, out)` writes row v's weights into `out`. Rows are summed on
    /// `threads` threads, then accumulated down the columns.
    fn new(w: usize, h: usize, threads: usize, row: impl Fn(usize, &mut [f64]) + Sync) -> Self {
        let stride = w + 1;
        let mut s = vec![0.0; stride * (h + 1)];
        let per = h.div_ceil(threads.max(1)).max(1);
        std::thread::scope(|scope| {
            for (chunk_index, chunk) in s[stride..].chunks_mut(per * stride).enumerate() {
                let row = &row;
                scope.spawn(move || {
                    let mut weights = vec![0.0; w];
                    for (k, out) in chunk.chunks_exact_mut(stride).enumerate() {
                        row(chunk_index * per + k, &mut weights);
                        let mut sum = 0.0;
                        for (o, x) in out[1..].iter_mut().zip(&weights) {
                            sum += x;
                            *o = sum;
                        }
                    }
                });
            }
        });
        for v in 1..h {
            let (above, below) = s.split_at_mut((v + 1) * stride);
            for (b, a) in below[..stride].iter_mut().zip(&above[v * stride..]) {
                *b += a;
            }
        }
        Sat { w, s }
    }
    fn sum(&self, u0: usize, u1: usize, v0: usize, v1: usize) -> f64 {
        let at = |u: usize, v: usize| self.s[v * (self.w + 1) + u];
        at(u1, v1) - at(u0, v1) - at(u1, v0) + at(u0, v0)
    }
}

/// Splits `r` in two of about equal power across its longer side (its
/// width measured at its mid latitude); None for a single pixel.
fn split(r: &Region, sat: &Sat, width: usize, height: usize) -> Option<(Region, Region)> {
    let du = r.u1 - r.u0;
    let dv = r.v1 - r.v0;
    let mid_v = (r.v0 + r.v1) as f64 * 0.5;
    let lat = std::f64::consts::FRAC_PI_2 - std::f64::consts::PI * mid_v / height as f64;
    let angular_w = du as f64 * 2.0 * std::f64::consts::PI / width as f64 * lat.cos();
    let angular_h = dv as f64 * std::f64::consts::PI / height as f64;
    let across_u = (angular_w >= angular_h && du > 1) || dv == 1;
    if du == 1 && dv == 1 {
        return None;
    }
    let half = r.power * 0.5;
    let (lo, hi) = if across_u { (r.u0, r.u1) } else { (r.v0, r.v1) };
    let part = |k: usize| {
        if across_u {
            sat.sum(r.u0, k, r.v0, r.v1)
        } else {
            sat.sum(r.u0, r.u1, r.v0, k)
        }
    };
    // The first cut k in (lo, hi) whose first part holds half the power.
    let (mut a, mut b) = (lo + 1, hi - 1);
    while a < b {
        let m = (a + b) / 2;
        if part(m) >= half {
            b = m;
        } else {
            a = m + 1;
        }
    }
    let k = a;
    let first_power = part(k);
    let (first, second) = if across_u {
        (Region { u1: k, ..*r }, Region { u0: k, ..*r })
    } else {
        (Region { v1: k, ..*r }, Region { v0: k, ..*r })
    };
    Some((
        Region {
            power: first_power,
            ..first
        },
        Region {
            power: r.power - first_power,
            ..second
        },
    ))
}

/// Per-cluster sums: excess power per channel and vector irradiance per channel.
#[derive(Debug, Clone, Copy, Default)]
struct Cluster {
    power: [f64; 3],
    vector: [[f64; 3]; 3],
}

impl Cluster {
    fn lum_power(&self) -> f64 {
        (0..3).map(|c| LUMA[c] * self.power[c]).sum()
    }
    fn lum_vector(&self) -> [f64; 3] {
        let mut v = [0.0; 3];
        for (c, vc) in self.vector.iter().enumerate() {
            for k in 0..3 {
                v[k] += LUMA[c] * vc[k];
            }
        }
        v
    }
    /// Mean resultant length |V| / P of the luminance (1 for a point).
    fn spread(&self) -> f64 {
        let p = self.lum_power();
        if p <= 0.0 {
            return 1.0;
        }
        norm(self.lum_vector()) / p
    }
    fn add(&self, o: &Cluster) -> Cluster {
        let mut r = *self;
        for c in 0..3 {
            r.power[c] += o.power[c];
            for k in 0..3 {
                r.vector[c][k] += o.vector[c][k];
            }
        }
        r
    }
}

/// The angular radius of the uniform cap whose shadows are as soft as a
/// cluster's, from its regions' `(direction, luminance power, own mean
/// resultant length)`, the most powerful first, about the cluster's unit
/// `centre`. A shadow's edge is as sharp as the source's power is
/// concentrated: a sun in a glow casts the sun's sharp edge when it holds
/// most of the power, though the glow widens the cluster's mean spread.
/// So the radius is that of a cap with the same power-weighted *median*
/// distance from the centre (a uniform cap of radius r has its median at
/// r / √2, for the small caps that shadows care about), and at least the
/// most powerful region's own (a cap of its mean resultant length).
fn shadow_cap_radius(centre: [f64; 3], regions: &[([f64; 3], f64, f64)]) -> f64 {
    let total: f64 = regions.iter().map(|r| r.1).sum();
    if total <= 0.0 {
        return 0.0;
    }
    let mut by_angle: Vec<(f64, f64)> = regions
        .iter()
        .map(|(d, p, _)| {
            let c = (d[0] * centre[0] + d[1] * centre[1] + d[2] * centre[2]).clamp(-1.0, 1.0);
            (c.acos(), *p)
        })
        .collect();
    by_angle.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut seen = 0.0;
    let mut median = 0.0;
    for (angle, p) in by_angle {
        seen += p;
        if seen >= 0.5 * total {
            median = angle;
            break;
        }
    }
    // A cap of mean resultant length R: (1 + cos r) / 2 = R.
    let own = (2.0 * regions[0].2 - 1.0).clamp(-1.0, 1.0).acos();
    (std::f64::consts::SQRT_2 * median).max(own)
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// What becomes a light: the median cut's regions of the radiance above
/// the map's mean gathered into cones (a frame's few lights), or the
/// regions of the whole map, each alone (up to [`MEDIAN_CUT_REGIONS`]
/// lights, every direction shadowed: a dense reference to measure the few
/// against, or an offline frame, drawn over several passes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grouping {
    Clusters,
    Regions,
}

/// Splits `env` into at most `max_lights` directional lights and a
/// spherical-harmonic irradiance (see the module's notes), the map turned
/// by `rotate_deg` about +y and scaled by `scale` (2^EV for an exposure).
pub fn extract_lights(
    env: &EnvMap,
    max_lights: usize,
    rotate_deg: f32,
    scale: f32,
) -> Result<EnvLighting, InputError> {
    extract(
        env.width,
        env.height,
        &env.data,
        max_lights,
        rotate_deg,
        scale,
        Grouping::Clusters,
    )
}

/// [`extract_lights`] of a borrowed map (width × height × 3 values, checked
/// as [`EnvMap::new`] does, `what` naming it), its regions grouped as
/// `grouping` says.
#[allow(clippy::too_many_arguments)]
pub fn extract_lights_from(
    what: &str,
    width: u32,
    height: u32,
    data: &[f32],
    max_lights: usize,
    rotate_deg: f32,
    scale: f32,
    grouping: Grouping,
) -> Result<EnvLighting, InputError> {
    check_env(what, width, height, data)?;
    extract(width, height, data, max_lights, rotate_deg, scale, grouping)
}

fn extract(
    width: u32,
    height: u32,
    data: &[f32],
    max_lights: usize,
    rotate_deg: f32,
    scale: f32,
    grouping: Grouping,
) -> Result<EnvLighting, InputError> {
    if !rotate_deg.is_finite() {
        return Err(InputError::new(
            "rotate_deg",
            format!("expected a finite angle, got {rotate_deg}"),
        ));
    }
    if !(scale.is_finite() && scale >= 0.0) {
        return Err(InputError::new(
            "scale",
            format!("expected a finite scale >= 0, got {scale}"),
        ));
    }
    let most = match grouping {
        Grouping::Clusters => crate::scene::MAX_LIGHTS,
        Grouping::Regions => MEDIAN_CUT_REGIONS,
    };
    if max_lights > most {
        return Err(InputError::new(
            "max_lights",
            format!("at most {most} lights, got {max_lights}"),
        ));
    }
    let (w, h) = (width as usize, height as usize);
    let pi = std::f64::consts::PI;
    let rot = f64::from(rotate_deg).to_radians();
    let d_phi = 2.0 * pi / w as f64;
    // Per column: sin φ, cos φ of the turned map; per row: the band's
    // solid angle per pixel (exact: (sin θ_top − sin θ_bottom) dφ), cos θ, sin θ.
    let (sin_phi, cos_phi): (Vec<f64>, Vec<f64>) = (0..w)
        .map(|u| {
            let phi = d_phi * (u as f64 + 0.5) - pi + rot;
            (phi.sin(), phi.cos())
        })
        .unzip();
    let sin_phi32: Vec<f32> = sin_phi.iter().map(|&x| x as f32).collect();
    let cos_phi32: Vec<f32> = cos_phi.iter().map(|&x| x as f32).collect();
    let rows: Vec<(f64, f64, f64)> = (0..h)
        .map(|v| {
            let top = pi / 2.0 - pi * v as f64 / h as f64;
            let bottom = pi / 2.0 - pi * (v + 1) as f64 / h as f64;
            let theta = pi / 2.0 - pi * (v as f64 + 0.5) / h as f64;
            ((top.sin() - bottom.sin()) * d_phi, theta.cos(), theta.sin())
        })
        .collect();
    // The whole map projected onto the harmonics, per row through the
    // azimuth sums of 1, sin φ, cos φ, sin φ cos φ, cos² φ (per channel).
    let threads = if w * h >= 1 << 18 {
        std::thread::available_parallelism().map_or(1, |n| n.get().min(8))
    } else {
        1
    };
    let per = h.div_ceil(threads);
    let project = |rows_from: usize, rows_to: usize| {
        let mut total_power = 0.0_f64;
        let mut sh = [[0.0_f64; 3]; 9];
        for (v, &(d_omega, ct, st)) in rows.iter().enumerate().take(rows_to).skip(rows_from) {
            // f32 within a row (at most 8192 terms), f64 across rows.
            let mut acc = [[0.0_f32; 5]; 3];
            let row = &data[v * w * 3..(v + 1) * w * 3];
            for ((px, &s), &c) in row.chunks_exact(3).zip(&sin_phi32).zip(&cos_phi32) {
                let f = [1.0, s, c, s * c, c * c];
                for ch in 0..3 {
                    let l = px[ch];
                    for (a, fk) in acc[ch].iter_mut().zip(f) {
                        *a += l * fk;
                    }
                }
            }
            let acc = acc.map(|a| a.map(f64::from));
            for ch in 0..3 {
                let [one, s, c, sc, cc] = acc[ch].map(|a| a * d_omega);
                let ss = one - cc;
                // x = ct s, y = st, z = ct c.
                let moments = [
                    0.282_094_792 * one,
                    0.488_602_512 * st * one,
                    0.488_602_512 * ct * c,
                    0.488_602_512 * ct * s,
                    1.092_548_431 * ct * st * s,
                    1.092_548_431 * st * ct * c,
                    0.315_391_565 * (3.0 * ct * ct * cc - one),
                    1.092_548_431 * ct * ct * sc,
                    0.546_274_215 * (ct * ct * ss - st * st * one),
                ];
                for (i, m) in moments.into_iter().enumerate() {
                    sh[i][ch] += m;
                }
                total_power += LUMA[ch] * one;
            }
        }
        (total_power, sh)
    };
    let parts: Vec<(f64, [[f64; 3]; 9])> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let project = &project;
                scope.spawn(move || project(t * per, ((t + 1) * per).min(h)))
            })
            .collect();
        handles
            .into_iter()
            .map(|j| j.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    let mut total_power = 0.0_f64;
    let mut sh = [[0.0_f64; 3]; 9];
    for (p, part) in parts {
        total_power += p;
        for (a, b) in sh.iter_mut().zip(part) {
            for ch in 0..3 {
                a[ch] += b[ch];
            }
        }
    }

    // The excess over the mean luminance, weighted by solid angle, as a
    // summed-area table.
    // Clusters: above the mean by more than float rounding (a uniform map
    // has no excess). Regions: the whole map (a dense reference shadows all
    // of it; what the lights leave to the harmonics is their truncation).
    let mean = match grouping {
        Grouping::Clusters => total_power / (4.0 * pi),
        Grouping::Regions => 0.0,
    };
    let mean32 = (mean * (1.0 + 1e-4)) as f32;
    let luma32 =
        |px: &[f32]| LUMA[0] as f32 * px[0] + LUMA[1] as f32 * px[1] + LUMA[2] as f32 * px[2];
    // Cut on blocks of f × f pixels for maps wider than SAT_WIDTH (their
    // sums: nothing is lost, a cut falls on a block's edge); the regions'
    // sums below are over their full-resolution pixels.
    let mut f = 1;
    while w / (2 * f) >= SAT_WIDTH && w % (2 * f) == 0 && h % (2 * f) == 0 {
        f *= 2;
    }
    let (cw, ch) = (w / f, h / f);
    let sat = Sat::new(cw, ch, threads, |cv, out: &mut [f64]| {
        out.fill(0.0);
        for v in cv * f..(cv + 1) * f {
            let d_omega = rows[v].0;
            let row = &data[v * w * 3..(v + 1) * w * 3];
            for (o, block) in out.iter_mut().zip(row.chunks_exact(3 * f)) {
                let sum: f32 = block
                    .chunks_exact(3)
                    .map(|px| (luma32(px) - mean32).max(0.0))
                    .sum();
                *o += f64::from(sum) * d_omega;
            }
        }
    });
    let excess = sat.sum(0, cw, 0, ch);

    // Median cut: the most powerful region split until there are enough.
    let mut regions = vec![Region {
        u0: 0,
        u1: cw,
        v0: 0,
        v1: ch,
        power: excess,
    }];
    let mut done: Vec<Region> = Vec::new();
    while regions.len() + done.len() < MEDIAN_CUT_REGIONS && !regions.is_empty() {
        let (i, _) = regions
            .iter()
            .enumerate()
            .fold((0, f64::MIN), |best, (i, r)| {
                if r.power > best.1 {
                    (i, r.power)
                } else {
                    best
                }
            });
        let r = regions.swap_remove(i);
        if r.power <= 0.0 {
            done.push(r);
            continue;
        }
        match split(&r, &sat, cw, ch) {
            Some((a, b)) => {
                regions.push(a);
                regions.push(b);
            }
            None => done.push(r),
        }
    }
    regions.extend(done);
    regions.retain(|r| r.power > 0.0);
    for r in &mut regions {
        (r.u0, r.u1, r.v0, r.v1) = (r.u0 * f, r.u1 * f, r.v0 * f, r.v1 * f);
    }

    // Each region's excess power and vector irradiance, regions dealt out
    // to the threads in turn.
    let region_stats = |r: &Region| {
        let mut cl = Cluster::default();
        for (v, &(d_omega, ct, st)) in rows.iter().enumerate().take(r.v1).skip(r.v0) {
            // Per channel, f32 within the row: Σ L k, Σ L k sin φ, Σ L k cos φ,
            // k = 1 − Ȳ/Y the pixel's share above the mean.
            let mut acc = [[0.0_f32; 3]; 3];
            let row = &data[(v * w + r.u0) * 3..(v * w + r.u1) * 3];
            let (sin_row, cos_row) = (&sin_phi32[r.u0..r.u1], &cos_phi32[r.u0..r.u1]);
            for ((px, &s), &c) in row.chunks_exact(3).zip(sin_row).zip(cos_row) {
                let y = luma32(px);
                if y <= mean32 {
                    continue;
                }
                let k = 1.0 - mean32 / y;
                for (a, &x) in acc.iter_mut().zip(px) {
                    let p = x * k;
                    a[0] += p;
                    a[1] += p * s;
                    a[2] += p * c;
                }
            }
            for ((power, vector), a) in cl.power.iter_mut().zip(&mut cl.vector).zip(acc) {
                let [p, ps, pc] = a.map(|x| f64::from(x) * d_omega);
                *power += p;
                // dir = (cos θ sin φ, sin θ, cos θ cos φ).
                vector[0] += ct * ps;
                vector[1] += st * p;
                vector[2] += ct * pc;
            }
        }
        cl
    };
    let mut stats: Vec<Cluster> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (regions, region_stats) = (&regions, &region_stats);
                scope.spawn(move || {
                    regions
                        .iter()
                        .skip(t)
                        .step_by(threads)
                        .map(region_stats)
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|j| j.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    stats.sort_by(|a, b| b.lum_power().total_cmp(&a.lum_power()));

    // Gathered into clusters that fit the cone, most powerful first.
    let min_spread = (1.0 + CLUSTER_HALF_ANGLE_DEG.to_radians().cos()) / 2.0;
    let mut clusters: Vec<Cluster> = Vec::new();
    // Each cluster's regions (indices into stats), the most powerful first.
    let mut members: Vec<Vec<usize>> = Vec::new();
    let gathered: &[Cluster] = match grouping {
        Grouping::Clusters => &stats,
        Grouping::Regions => {
            clusters.clone_from(&stats);
            members = (0..stats.len()).map(|i| vec![i]).collect();
            &[]
        }
    };
    for (k, s) in gathered.iter().enumerate() {
        let best = clusters
            .iter()
            .enumerate()
            .map(|(i, c)| (i, c.add(s).spread()))
            .filter(|&(_, spread)| spread >= min_spread)
            .fold(None, |best: Option<(usize, f64)>, x| match best {
                Some(b) if b.1 >= x.1 => Some(b),
                _ => Some(x),
            });
        match best {
            Some((i, _)) => {
                clusters[i] = clusters[i].add(s);
                members[i].push(k);
            }
            None => {
                clusters.push(*s);
                members.push(vec![k]);
            }
        }
    }
    let mut order: Vec<usize> = (0..clusters.len()).collect();
    order.sort_by(|&a, &b| clusters[b].lum_power().total_cmp(&clusters[a].lum_power()));
    let (clusters, members): (Vec<Cluster>, Vec<Vec<usize>>) = order
        .into_iter()
        .map(|i| (clusters[i], std::mem::take(&mut members[i])))
        .unzip();

    let scale64 = f64::from(scale);
    let mut lights = Vec::new();
    for (cl, member) in clusters.iter().zip(&members).take(max_lights) {
        let v = cl.lum_vector();
        let len = norm(v);
        if len <= 0.0 {
            continue;
        }
        let d = [v[0] / len, v[1] / len, v[2] / len];
        let rgb: [f64; 3] = std::array::from_fn(|ch| {
            (0..3)
                .map(|k| cl.vector[ch][k] * d[k])
                .sum::<f64>()
                .max(0.0)
        });
        // The lights leave the harmonics as deltas of their colour.
        let y = sh_basis(d);
        for (i, yi) in y.iter().enumerate() {
            for ch in 0..3 {
                sh[i][ch] -= rgb[ch] * yi;
            }
        }
        let regions: Vec<([f64; 3], f64, f64)> = member
            .iter()
            .map(|&i| {
                let r = &stats[i];
                let rv = r.lum_vector();
                let n = norm(rv).max(f64::MIN_POSITIVE);
                ([rv[0] / n, rv[1] / n, rv[2] / n], r.lum_power(), r.spread())
            })
            .collect();
        let radius = shadow_cap_radius(d, &regions);
        let solid_angle = 2.0 * pi * (1.0 - radius.cos());
        lights.push(EnvLight {
            direction: d.map(|x| x as f32),
            rgb: rgb.map(|x| (x * scale64) as f32),
            solid_angle: solid_angle as f32,
        });
    }
    let sh: [[f32; 3]; 9] =
        std::array::from_fn(|i| sh[i].map(|x| (x * SH_BAND_FACTOR[i] * scale64) as f32));
    Ok(EnvLighting { lights, sh })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(w: u32, value: f32) -> EnvMap {
        EnvMap::new("env", w, w / 2, vec![value; (w * w / 2 * 3) as usize]).unwrap()
    }

    #[test]
    fn uniform_map_is_constant_irradiance() {
        let env = uniform(256, 1.0 / std::f32::consts::PI);
        let out = extract_lights(&env, 8, 0.0, 1.0).unwrap();
        assert!(out.lights.is_empty(), "{:?}", out.lights);
        for n in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]] {
            let e = sh_irradiance(&out.sh, n);
            for v in e {
                assert!((v - 1.0).abs() < 1e-4, "{e:?}");
            }
        }
    }

    #[test]
    fn bad_maps_are_refused() {
        assert!(EnvMap::new("env", 4, 4, vec![0.0; 48]).is_err());
        assert!(EnvMap::new("env", 4, 2, vec![f32::NAN; 24]).is_err());
        assert!(EnvMap::new("env", 4, 2, vec![-1.0; 24]).is_err());
        assert!(EnvMap::new("env", 0, 0, vec![]).is_err());
        assert!(EnvMap::new("env", 16384, 8192, vec![]).is_err());
    }

    #[test]
    fn sizes_are_checked_against_the_budget() {
        assert!(check_env_size("env", 64, 32, 2048).is_ok());
        let e = check_env_size("env", 2048, 1024, 1_000_000).unwrap_err();
        assert_eq!(
            e.message,
            "declares 2048x1024 = 2,097,152 pixels, over the limit of 1,000,000"
        );
        assert_eq!(grouped(0), "0");
        assert_eq!(grouped(999), "999");
        assert_eq!(grouped(1000), "1,000");
    }
}
