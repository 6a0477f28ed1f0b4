//! The dense reflectance map and its lookup by normal.

use glam::Vec3;

use super::grid::lat_lon_rad;
use super::parallel::{for_each_chunk, worker_count};
use super::{SphereError, SphereGrid};

/// Value returned for a normal with no direction (zero length or not finite), e.g. the
/// background pixels of a G-buffer.
pub const NO_DIRECTION_VALUE: [f32; 3] = [0.0; 3];

/// Normals per thread below which [`ReflectanceMap::sample_many`] stays on one thread.
const MIN_NORMALS_PER_WORKER: usize = 32 * 1024;

/// A dense linear-RGB reflectance map over the front hemisphere: one value per cell of
/// its [`SphereGrid`], row-major `n_lat × n_lon` (row 0 = top, column 0 = lon −90°).
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectanceMap {
    grid: SphereGrid,
    rgb: Vec<[f32; 3]>,
}

impl ReflectanceMap {
    /// A map from its cell values; `rgb` must hold `grid.n_cells()` finite values.
    pub fn from_rgb(grid: SphereGrid, rgb: Vec<[f32; 3]>) -> Result<Self, SphereError> {
        if rgb.len() != grid.n_cells() {
            return Err(SphereError::MapSize {
                expected: grid.n_cells(),
                found: rgb.len(),
                n_lat: grid.n_lat(),
                n_lon: grid.n_lon(),
                res_deg: grid.res_deg(),
            });
        }
        if let Some((index, &found)) = rgb
            .iter()
            .enumerate()
            .find(|(_, v)| !v.iter().all(|c| c.is_finite()))
        {
            return Err(SphereError::NonFiniteMapValue { index, found });
        }
        Ok(Self { grid, rgb })
    }

    /// The grid of the map.
    pub fn grid(&self) -> &SphereGrid {
        &self.grid
    }

    /// Cell values, row-major `n_lat × n_lon`.
    pub fn rgb(&self) -> &[[f32; 3]] {
        &self.rgb
    }

    /// Cell values, row-major `n_lat × n_lon`.
    pub fn into_rgb(self) -> Vec<[f32; 3]> {
        self.rgb
    }

    /// Value of cell `(row, col)`; indices past the end clamp to the last row or column.
    pub fn at(&self, row: usize, col: usize) -> [f32; 3] {
        let last = self.grid.n_lat() - 1;
        self.rgb[self.grid.cell_index(row.min(last), col.min(last))]
    }

    /// Value for a normal (camera frame, any non-zero length): bilinear in (lat, lon)
    /// between cell centres, clamped at the edges of the grid. A normal with no
    /// direction gives [`NO_DIRECTION_VALUE`].
    pub fn sample(&self, normal: impl Into<Vec3>) -> [f32; 3] {
        let Some((lat, lon)) = lat_lon_rad(normal.into()) else {
            return NO_DIRECTION_VALUE;
        };
        let grid = &self.grid;
        let last = (grid.n_lat() - 1) as f32;
        let half_span = grid.half_span_deg();
        let res = grid.res_deg();
        // Continuous cell coordinates with cell centres at whole numbers.
        let y = ((half_span - lat.to_degrees()) / res - 0.5).clamp(0.0, last);
        let x = ((lon.to_degrees() + half_span) / res - 0.5).clamp(0.0, last);
        let (y0, x0) = (y.floor(), x.floor());
        let (fy, fx) = (y - y0, x - x0);
        let (r0, c0) = (y0 as usize, x0 as usize);
        let n = grid.n_lon();
        let (r1, c1) = ((r0 + 1).min(n - 1), (c0 + 1).min(n - 1));
        let v00 = self.rgb[r0 * n + c0];
        let v01 = self.rgb[r0 * n + c1];
        let v10 = self.rgb[r1 * n + c0];
        let v11 = self.rgb[r1 * n + c1];
        let mut out = [0.0; 3];
        for k in 0..3 {
            let top = v00[k] + fx * (v01[k] - v00[k]);
            let bottom = v10[k] + fx * (v11[k] - v10[k]);
            out[k] = top + fy * (bottom - top);
        }
        out
    }

    /// [`Self::sample`] for every normal, in order (e.g. the normals of a G-buffer, to
    /// render the shaded face). Large inputs are split over threads; the result does not
    /// depend on how.
    pub fn sample_many(&self, normals: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let mut out = vec![NO_DIRECTION_VALUE; normals.len()];
        let workers = worker_count(normals.len(), MIN_NORMALS_PER_WORKER);
        for_each_chunk(normals, &mut out, workers, |input, output| {
            for (o, &n) in output.iter_mut().zip(input) {
                *o = self.sample(n);
            }
        });
        out
    }
}
