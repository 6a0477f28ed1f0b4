//! Errors of the Gaussian-sphere reflectance map.

use thiserror::Error;

/// A bad input to the reflectance-map functions. Each message names the argument,
/// what was expected and what was found.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SphereError {
    #[error("res_deg: expected a finite grid resolution in [{min}, {max}] degrees, found {found}")]
    InvalidResolution { found: f32, min: f32, max: f32 },

    #[error(
        "normals, colors: expected one colour per normal, found {normals} normals and \
         {colors} colors"
    )]
    LengthMismatch { normals: usize, colors: usize },

    #[error("normals[{index}]: expected finite components, found {found:?}")]
    NonFiniteNormal { index: usize, found: [f32; 3] },

    #[error(
        "normals[{index}]: expected a non-zero direction (length above {min_length:e}), \
         found {found:?} of length {length:e}"
    )]
    ZeroNormal {
        index: usize,
        found: [f32; 3],
        length: f32,
        min_length: f32,
    },

    #[error("colors[{index}]: expected finite RGB components, found {found:?}")]
    NonFiniteColor { index: usize, found: [f32; 3] },

    #[error("normals: expected at most {max} samples (cell counts are 32-bit), found {found}")]
    TooManySamples { found: usize, max: usize },

    #[error(
        "clusters: expected a cluster grid equal to the fill grid of {expected_res_deg}°, \
         found a grid of {found_res_deg}°"
    )]
    GridMismatch {
        expected_res_deg: f32,
        found_res_deg: f32,
    },

    #[error(
        "clusters: expected at least one cell with samples to fill the map from, found none \
         (no samples were clustered)"
    )]
    NoClusters,

    #[error("rgb[{index}]: expected finite RGB components, found {found:?}")]
    NonFiniteMapValue { index: usize, found: [f32; 3] },

    #[error(
        "rgb: expected {expected} values ({n_lat} × {n_lon} cells of a {res_deg}° grid), \
         found {found}"
    )]
    MapSize {
        expected: usize,
        found: usize,
        n_lat: usize,
        n_lon: usize,
        res_deg: f32,
    },
}
