//! Binning of colour samples into grid cells and the robust mean of each cell
//! (paper, Sec. 3: "we only consider the samples whose distance to the classical mean is
//! less than the standard deviation").

use glam::Vec3;

use super::grid::{lat_lon_rad, MIN_NORMAL_LENGTH};
use super::{SphereError, SphereGrid};

/// Relative slack on the inlier test `distance² <= variance`, so that samples lying
/// exactly at one standard deviation (e.g. symmetric configurations) are not dropped by
/// rounding. The standard deviation is the RMS distance to the mean, so at least the
/// sample closest to the mean always passes.
const INLIER_SLACK: f64 = 1e-9;

/// Per-cell clusters of colour samples on a [`SphereGrid`].
///
/// All per-cell arrays are row-major, `n_lat × n_lon`. A cell has data when at least one
/// sample fell in it; the mean of an empty cell is `[0, 0, 0]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Clusters {
    grid: SphereGrid,
    counts: Vec<u32>,
    kept: Vec<u32>,
    means: Vec<[f32; 3]>,
    n_with_data: usize,
}

impl Clusters {
    /// The grid the clusters live on.
    pub fn grid(&self) -> &SphereGrid {
        &self.grid
    }

    /// Number of samples binned into each cell.
    pub fn counts(&self) -> &[u32] {
        &self.counts
    }

    /// Number of samples of each cell kept by the robust mean (the inliers).
    pub fn kept_counts(&self) -> &[u32] {
        &self.kept
    }

    /// Robust mean colour of each cell (`[0, 0, 0]` for empty cells).
    pub fn means(&self) -> &[[f32; 3]] {
        &self.means
    }

    /// Whether cell `(row, col)` holds at least one sample (false outside the grid).
    pub fn has_data(&self, row: usize, col: usize) -> bool {
        row < self.grid.n_lat()
            && col < self.grid.n_lon()
            && self.counts[self.grid.cell_index(row, col)] > 0
    }

    /// Number of cells holding at least one sample.
    pub fn n_with_data(&self) -> usize {
        self.n_with_data
    }
}

/// Per-cell running sums, in `f64` so that many samples of similar colour do not lose
/// the small differences the standard deviation is made of.
#[derive(Clone, Copy, Default)]
struct Accumulator {
    sum: [f64; 3],
    sum_sq_dist: f64,
}

fn to_f64(c: [f32; 3]) -> [f64; 3] {
    [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])]
}

fn add3(sum: &mut [f64; 3], c: [f64; 3]) {
    sum[0] += c[0];
    sum[1] += c[1];
    sum[2] += c[2];
}

fn dist_sq(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

fn scaled(sum: [f64; 3], count: u32) -> [f64; 3] {
    let inv = 1.0 / f64::from(count);
    [sum[0] * inv, sum[1] * inv, sum[2] * inv]
}

/// Cell index of every sample, checking the inputs on the way.
fn cell_indices(
    grid: &SphereGrid,
    normals: &[[f32; 3]],
    colors: &[[f32; 3]],
) -> Result<Vec<u32>, SphereError> {
    if normals.len() != colors.len() {
        return Err(SphereError::LengthMismatch {
            normals: normals.len(),
            colors: colors.len(),
        });
    }
    let max_samples = u32::MAX as usize;
    if normals.len() > max_samples {
        return Err(SphereError::TooManySamples {
            found: normals.len(),
            max: max_samples,
        });
    }
    let mut cells = Vec::with_capacity(normals.len());
    for (index, (&normal, &color)) in normals.iter().zip(colors).enumerate() {
        let v = Vec3::from(normal);
        if !v.is_finite() {
            return Err(SphereError::NonFiniteNormal {
                index,
                found: normal,
            });
        }
        if !color.iter().all(|c| c.is_finite()) {
            return Err(SphereError::NonFiniteColor {
                index,
                found: color,
            });
        }
        let Some((lat, lon)) = lat_lon_rad(v) else {
            return Err(SphereError::ZeroNormal {
                index,
                found: normal,
                length: v.length(),
                min_length: MIN_NORMAL_LENGTH,
            });
        };
        let row = grid.row_of_lat_deg(lat.to_degrees());
        let col = grid.col_of_lon_deg(lon.to_degrees());
        // Fits: the grid has at most 720 × 720 cells.
        cells.push(grid.cell_index(row, col) as u32);
    }
    Ok(cells)
}

/// Bins colour samples into the cells of `grid` and takes the robust mean of each cell.
///
/// `normals[i]` (camera frame, any non-zero length) carries the linear-RGB colour
/// `colors[i]`. Per cell: the mean `m` and the standard deviation `σ` (RMS Euclidean RGB
/// distance to `m`) of its samples; the cluster value is the mean of the samples within
/// `σ` of `m` (all samples when they are identical).
///
/// Errors when the lengths differ, or a normal or colour is not finite, or a normal is
/// shorter than [`MIN_NORMAL_LENGTH`]; the error names the first bad index.
pub fn cluster(
    grid: &SphereGrid,
    normals: &[[f32; 3]],
    colors: &[[f32; 3]],
) -> Result<Clusters, SphereError> {
    let cells = cell_indices(grid, normals, colors)?;
    let n_cells = grid.n_cells();

    let mut counts = vec![0u32; n_cells];
    let mut acc = vec![Accumulator::default(); n_cells];
    for (&cell, &color) in cells.iter().zip(colors) {
        let cell = cell as usize;
        counts[cell] += 1;
        let c = to_f64(color);
        add3(&mut acc[cell].sum, c);
    }
    let classical: Vec<[f64; 3]> = acc
        .iter()
        .zip(&counts)
        .map(|(a, &n)| if n > 0 { scaled(a.sum, n) } else { [0.0; 3] })
        .collect();

    for (&cell, &color) in cells.iter().zip(colors) {
        let cell = cell as usize;
        acc[cell].sum_sq_dist += dist_sq(to_f64(color), classical[cell]);
    }
    let inlier_limit_sq: Vec<f64> = acc
        .iter()
        .zip(&counts)
        .map(|(a, &n)| {
            if n > 0 {
                a.sum_sq_dist / f64::from(n) * (1.0 + INLIER_SLACK)
            } else {
                0.0
            }
        })
        .collect();

    let mut kept = vec![0u32; n_cells];
    let mut inlier_sum = vec![[0.0f64; 3]; n_cells];
    for (&cell, &color) in cells.iter().zip(colors) {
        let cell = cell as usize;
        let c = to_f64(color);
        if dist_sq(c, classical[cell]) <= inlier_limit_sq[cell] {
            kept[cell] += 1;
            add3(&mut inlier_sum[cell], c);
        }
    }

    let means = inlier_sum
        .iter()
        .zip(&kept)
        .map(|(&s, &n)| {
            if n > 0 {
                let m = scaled(s, n);
                [m[0] as f32, m[1] as f32, m[2] as f32]
            } else {
                [0.0; 3]
            }
        })
        .collect();
    let n_with_data = counts.iter().filter(|&&n| n > 0).count();

    Ok(Clusters {
        grid: *grid,
        counts,
        kept,
        means,
        n_with_data,
    })
}
