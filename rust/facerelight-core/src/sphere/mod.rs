//! Gaussian-sphere reflectance map of the skin (paper, Sec. 3, "Skin reflectance map").
//!
//! Every skin pixel of the flash photograph is paired with the normal of the 3D model
//! under it, which gives colour samples on the sphere of directions. The samples are
//! grouped into the cells of a latitude/longitude grid, each cell keeps a robust mean
//! ([`cluster`]), and the cluster values are spread into a dense map by ring-weighted
//! interpolation and extrapolation ([`fill`]). The dense map is read back per normal
//! ([`ReflectanceMap::sample`], [`ReflectanceMap::sample_many`]) to render the shaded
//! face from which the detail texture is divided out.
//!
//! # Parameterisation
//!
//! The map covers the front hemisphere of normals expressed in the *photo camera frame*
//! (OpenCV: x right, y down, z forward, so a normal facing the camera has `n_z < 0`):
//!
//! * `lat = asin(-n_y)`, positive = up, in [-90°, 90°];
//! * `lon = atan2(n_x, -n_z)`, positive = image right, in [-90°, 90°].
//!
//! Back-facing normals (`n_z >= 0`) clamp to `lon = ±90°`. Normals need not be unit
//! length; they are normalised first.
//!
//! A grid of resolution `res_deg` has `n = ceil(180 / res_deg)` rows and as many columns.
//! Row 0 is the top (lat +90°), column 0 is the left edge (lon −90°). The cells are
//! exactly `res_deg` × `res_deg` in (lat, lon) and the grid is centred on the
//! hemisphere: when `180 / res_deg` is not an integer, the `n · res_deg − 180` degrees
//! of overhang are split evenly between the two edges, so the outermost rows and
//! columns are partly outside the hemisphere. The centre of row `r` is at
//! `lat = n·res/2 − (r + ½)·res` and the centre of column `c` at
//! `lon = (c + ½)·res − n·res/2`; for integer `180 / res_deg` this is simply
//! `lat = 90 − (r + ½)·res`, `lon = −90 + (c + ½)·res`. Cells near the equator cover
//! `res_deg`° × `res_deg`° of the sphere; towards the poles (straight up and straight
//! down) they shrink in longitude. [`SphereGrid::lat_deg_of_row`] and
//! [`SphereGrid::row_of_lat_deg`] give the mapping for callers that slice the map array
//! (e.g. a row near the equator for the specular exponent of Sec. 4.2).
//!
//! Maps are stored row-major, `n_lat × n_lon`, linear RGB.

mod cluster;
mod error;
mod fill;
mod grid;
mod map;
mod parallel;

pub use cluster::{cluster, Clusters};
pub use error::SphereError;
pub use fill::{fill, RING_WEIGHT_CUTOFF};
pub use grid::{SphereGrid, DEFAULT_RES_DEG, MAX_RES_DEG, MIN_NORMAL_LENGTH, MIN_RES_DEG};
pub use map::{ReflectanceMap, NO_DIRECTION_VALUE};
