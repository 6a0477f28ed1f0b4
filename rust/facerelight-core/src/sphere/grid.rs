//! The latitude/longitude grid over the front hemisphere of normals (see the module doc
//! of [`crate::sphere`] for the parameterisation).

use std::f32::consts::FRAC_PI_2;

use glam::Vec3;

use super::SphereError;

/// Grid resolution used by default: the paper asks for "a high angular resolution of
/// about 1 degree" because the specular-exponent estimate is steep (Sec. 4.2).
pub const DEFAULT_RES_DEG: f32 = 1.0;

/// Finest accepted resolution. Finer grids only cost memory and time: a 512×512 photo
/// of a face gives too few samples per cell well before this.
pub const MIN_RES_DEG: f32 = 0.25;

/// Coarsest accepted resolution: two cells across the hemisphere.
pub const MAX_RES_DEG: f32 = 90.0;

/// Normals shorter than this have no usable direction.
pub const MIN_NORMAL_LENGTH: f32 = 1e-12;

/// Slack on `180 / res_deg` before rounding it up, so that a resolution like 0.3°, which
/// is not exact in `f32`, does not gain a spurious extra row.
const CELL_COUNT_SLACK: f64 = 1e-4;

/// Extent of the hemisphere in latitude and in longitude, in degrees.
const HEMISPHERE_SPAN_DEG: f64 = 180.0;

/// A `res_deg` × `res_deg` latitude/longitude grid over the front hemisphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereGrid {
    res_deg: f32,
    /// Rows = columns = `ceil(180 / res_deg)`.
    n: usize,
}

impl Default for SphereGrid {
    /// The 1° grid of the paper.
    fn default() -> Self {
        Self {
            res_deg: DEFAULT_RES_DEG,
            n: cell_count(DEFAULT_RES_DEG),
        }
    }
}

fn cell_count(res_deg: f32) -> usize {
    // In range by construction: res_deg >= MIN_RES_DEG bounds the count to 720.
    (HEMISPHERE_SPAN_DEG / f64::from(res_deg) - CELL_COUNT_SLACK)
        .ceil()
        .max(1.0) as usize
}

impl SphereGrid {
    /// A grid of `res_deg`-degree cells; `res_deg` must be finite and in
    /// [[`MIN_RES_DEG`], [`MAX_RES_DEG`]].
    pub fn new(res_deg: f32) -> Result<Self, SphereError> {
        if !(res_deg.is_finite() && (MIN_RES_DEG..=MAX_RES_DEG).contains(&res_deg)) {
            return Err(SphereError::InvalidResolution {
                found: res_deg,
                min: MIN_RES_DEG,
                max: MAX_RES_DEG,
            });
        }
        Ok(Self {
            res_deg,
            n: cell_count(res_deg),
        })
    }

    /// Cell size in degrees.
    pub fn res_deg(&self) -> f32 {
        self.res_deg
    }

    /// Number of rows (latitudes), `ceil(180 / res_deg)`.
    pub fn n_lat(&self) -> usize {
        self.n
    }

    /// Number of columns (longitudes), `ceil(180 / res_deg)`.
    pub fn n_lon(&self) -> usize {
        self.n
    }

    /// Number of cells, `n_lat · n_lon`.
    pub fn n_cells(&self) -> usize {
        self.n * self.n
    }

    /// Row-major index of a cell; `row < n_lat`, `col < n_lon`.
    pub fn cell_index(&self, row: usize, col: usize) -> usize {
        row * self.n + col
    }

    /// Half the angular extent covered by the cells, in degrees (90 when `180 / res_deg`
    /// is an integer, a little more otherwise).
    pub(crate) fn half_span_deg(&self) -> f32 {
        self.n as f32 * self.res_deg * 0.5
    }

    /// Latitude of the centre of `row`, in degrees (rows past the end clamp to the last).
    pub fn lat_deg_of_row(&self, row: usize) -> f32 {
        let row = row.min(self.n - 1);
        self.half_span_deg() - (row as f32 + 0.5) * self.res_deg
    }

    /// Longitude of the centre of `col`, in degrees (columns past the end clamp to the last).
    pub fn lon_deg_of_col(&self, col: usize) -> f32 {
        let col = col.min(self.n - 1);
        (col as f32 + 0.5) * self.res_deg - self.half_span_deg()
    }

    /// Row holding latitude `lat_deg`, clamped to the grid.
    pub fn row_of_lat_deg(&self, lat_deg: f32) -> usize {
        // A float-to-int `as` saturates (and maps NaN to 0), so the clamp below suffices.
        let row = ((self.half_span_deg() - lat_deg) / self.res_deg).floor() as usize;
        row.min(self.n - 1)
    }

    /// Column holding longitude `lon_deg`, clamped to the grid.
    pub fn col_of_lon_deg(&self, lon_deg: f32) -> usize {
        let col = ((lon_deg + self.half_span_deg()) / self.res_deg).floor() as usize;
        col.min(self.n - 1)
    }

    /// `(lat, lon)` of a normal in degrees, or `None` when the normal is not finite or is
    /// shorter than [`MIN_NORMAL_LENGTH`]. Back-facing normals clamp to `lon = ±90`.
    pub fn lat_lon_deg(normal: impl Into<Vec3>) -> Option<(f32, f32)> {
        lat_lon_rad(normal.into()).map(|(lat, lon)| (lat.to_degrees(), lon.to_degrees()))
    }

    /// The cell `(row, col)` a normal falls in, or `None` when the normal has no direction
    /// (not finite, or shorter than [`MIN_NORMAL_LENGTH`]).
    pub fn cell_of(&self, normal: impl Into<Vec3>) -> Option<(usize, usize)> {
        let (lat, lon) = Self::lat_lon_deg(normal)?;
        Some((self.row_of_lat_deg(lat), self.col_of_lon_deg(lon)))
    }

    /// Unit normal (camera frame) through the centre of cell `(row, col)`; indices past
    /// the end clamp to the last row or column.
    pub fn direction_of(&self, row: usize, col: usize) -> Vec3 {
        let lat = f64::from(self.lat_deg_of_row(row)).to_radians();
        let lon = f64::from(self.lon_deg_of_col(col)).to_radians();
        direction_from_lat_lon_rad(lat, lon)
    }
}

/// Inverse of [`lat_lon_rad`] on the front hemisphere.
pub(crate) fn direction_from_lat_lon_rad(lat: f64, lon: f64) -> Vec3 {
    let (sin_lat, cos_lat) = lat.sin_cos();
    let (sin_lon, cos_lon) = lon.sin_cos();
    Vec3::new(
        (cos_lat * sin_lon) as f32,
        (-sin_lat) as f32,
        (-cos_lat * cos_lon) as f32,
    )
}

/// `(lat, lon)` in radians, see [`SphereGrid::lat_lon_deg`].
pub(crate) fn lat_lon_rad(normal: Vec3) -> Option<(f32, f32)> {
    if !normal.is_finite() {
        return None;
    }
    let length = normal.length();
    if length <= MIN_NORMAL_LENGTH {
        return None;
    }
    let unit = normal / length;
    let lat = (-unit.y).clamp(-1.0, 1.0).asin();
    // atan2 of a back-facing normal lies beyond ±90°; the map has no back half, so those
    // normals take the value of the silhouette.
    let lon = unit.x.atan2(-unit.z).clamp(-FRAC_PI_2, FRAC_PI_2);
    Some((lat, lon))
}
