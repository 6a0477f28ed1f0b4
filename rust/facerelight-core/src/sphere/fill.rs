//! Dense reflectance map from the clusters: interpolation and extrapolation by
//! distance rings (paper, Sec. 3).
//!
//! For a cell `P`, every cluster is put in the ring `d = round(θ / res)` where `θ` is the
//! great-circle angle between the cell centres. The clusters of one ring are averaged
//! into `v(d)` (each cluster counts once, whatever its sample count), and the value of
//! `P` is `Σ w(d) v(d) / Σ w(d)` over the rings that hold clusters, with
//! `w(d) = e^(−d)` "to guarantee that only the closest values to P have a significant
//! weight". The result is a convex combination of cluster values, so it never leaves
//! their range.
//!
//! Rings are summed outwards from `P` and the sum stops at the first ring `d` after
//! which the weight of all farther rings, `Σ_{d' > d} e^(−d')`, is below
//! [`RING_WEIGHT_CUTOFF`] times the weight gathered so far; the neglected clusters can
//! change a value by at most that fraction of the range of the cluster values. Cells far
//! from every cluster keep growing the radius until clusters are found (extrapolation).
//!
//! Speed: the distance between cells depends only on their two rows and on their column
//! difference (rotating about the polar axis only shifts longitude), and for two given
//! rows it grows with the column difference. Each row of cells therefore builds, once,
//! a table `ring[row2][Δcol]` with no trigonometry per entry, and each cell only visits
//! the clusters of each row whose column is inside the ring radius (found by binary
//! search), so empty regions cost nothing.

use super::parallel::{map_indexed, worker_count};
use super::{Clusters, ReflectanceMap, SphereError, SphereGrid};

/// Rings are summed until the weight left in all farther rings is below this fraction of
/// the weight gathered so far.
pub const RING_WEIGHT_CUTOFF: f64 = 1e-6;

/// Rows of cells per thread below which another thread costs more than it saves.
const MIN_ROWS_PER_WORKER: usize = 8;

/// Great-circle geometry of the grid shared by all cells.
struct Geometry {
    n: usize,
    /// Latitude of each row centre, radians.
    lat: Vec<f64>,
    cos_lat: Vec<f64>,
    /// `sin²(Δcol · res / 2)` for every column difference.
    hav_dlon: Vec<f64>,
    /// A pair of cells is beyond ring `d` when the haversine `sin²(θ/2)` of its angle is
    /// at least `ring_limit_hav[d] = sin²((d + ½) res / 2)` (infinite past 180°).
    ring_limit_hav: Vec<f64>,
    /// Largest ring any pair of cells can be in.
    max_ring: usize,
    /// `e^(−d)` for `d` in `0..=max_ring`.
    weight: Vec<f64>,
    /// `tail[d] = Σ_{d' >= d} e^(−d')` (so `tail[max_ring + 1] = 0`).
    tail: Vec<f64>,
    /// Rings past the first ring with clusters after which the cutoff is sure to be met.
    stop_rings: usize,
}

impl Geometry {
    fn new(grid: &SphereGrid) -> Self {
        let n = grid.n_lat();
        let res = f64::from(grid.res_deg()).to_radians();
        let lat: Vec<f64> = (0..n)
            .map(|r| f64::from(grid.lat_deg_of_row(r)).to_radians())
            .collect();
        let cos_lat = lat.iter().map(|l| l.cos()).collect();
        let hav_dlon = (0..n).map(|dc| hav(dc as f64 * res)).collect();
        let max_ring = (std::f64::consts::PI / res).round() as usize;
        let ring_limit_hav = (0..max_ring)
            .map(|d| {
                let limit = (d as f64 + 0.5) * res;
                if limit < std::f64::consts::PI {
                    hav(limit)
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let weight: Vec<f64> = (0..=max_ring).map(|d| (-(d as f64)).exp()).collect();
        let mut tail = vec![0.0; max_ring + 2];
        for d in (0..=max_ring).rev() {
            tail[d] = tail[d + 1] + weight[d];
        }
        // With the first clusters in ring d0 the gathered weight is at least e^(−d0) and
        // the weight past ring d0 + k at most e^(−d0−k−1) / (1 − e^(−1)).
        let stop_rings = (1.0 / (RING_WEIGHT_CUTOFF * (1.0 - (-1.0f64).exp())))
            .ln()
            .ceil() as usize;
        Self {
            n,
            lat,
            cos_lat,
            hav_dlon,
            ring_limit_hav,
            max_ring,
            weight,
            tail,
            stop_rings,
        }
    }
}

/// `sin²(θ/2)`, which orders angles in [0, π] like θ itself.
fn hav(theta: f64) -> f64 {
    let s = (0.5 * theta).sin();
    s * s
}

/// The clusters of each row, sorted by column (compressed rows).
struct RowClusters {
    /// Clusters of row `r` are at `start[r]..start[r + 1]`.
    start: Vec<usize>,
    col: Vec<usize>,
    rgb: Vec<[f64; 3]>,
}

impl RowClusters {
    fn new(clusters: &Clusters) -> Self {
        let grid = clusters.grid();
        let n = grid.n_lon();
        let mut start = Vec::with_capacity(grid.n_lat() + 1);
        let mut col = Vec::with_capacity(clusters.n_with_data());
        let mut rgb = Vec::with_capacity(clusters.n_with_data());
        start.push(0);
        for (row, (counts, means)) in clusters
            .counts()
            .chunks(n)
            .zip(clusters.means().chunks(n))
            .enumerate()
        {
            for (c, (&count, mean)) in counts.iter().zip(means).enumerate() {
                if count > 0 {
                    col.push(c);
                    rgb.push([
                        f64::from(mean[0]),
                        f64::from(mean[1]),
                        f64::from(mean[2]),
                    ]);
                }
            }
            debug_assert_eq!(start.len(), row + 1);
            start.push(col.len());
        }
        Self { start, col, rgb }
    }
}

/// Ring tables of one row of cells, built lazily.
struct RingTables {
    /// Row of cells the tables were built for.
    for_row: Option<usize>,
    /// `table[r2 * n + Δcol]`: ring of the cell `Δcol` columns away in row `r2`.
    table: Vec<u16>,
    ready: Vec<bool>,
}

impl RingTables {
    /// The ring table from row `r1` to row `r2`, built on first use.
    fn table_to(&mut self, geo: &Geometry, r1: usize, r2: usize) -> &[u16] {
        if self.for_row != Some(r1) {
            self.ready.fill(false);
            self.for_row = Some(r1);
        }
        let n = geo.n;
        let row = &mut self.table[r2 * n..(r2 + 1) * n];
        if !self.ready[r2] {
            let hav_dlat = hav(geo.lat[r1] - geo.lat[r2]);
            let cos_cos = geo.cos_lat[r1] * geo.cos_lat[r2];
            // Haversine formula; the angle grows with Δcol, so the ring index only ever
            // moves forward along the row (and the table is sorted).
            let mut ring = 0;
            for (entry, &hav_dlon) in row.iter_mut().zip(&geo.hav_dlon) {
                let h = hav_dlat + cos_cos * hav_dlon;
                while ring < geo.max_ring && h >= geo.ring_limit_hav[ring] {
                    ring += 1;
                }
                // Fits: max_ring <= 180 / MIN_RES_DEG.
                *entry = ring as u16;
            }
            self.ready[r2] = true;
        }
        row
    }
}

/// Per-thread scratch space.
struct Scratch {
    tables: RingTables,
    ring_sum: Vec<[f64; 3]>,
    ring_count: Vec<u32>,
}

impl Scratch {
    fn new(geo: &Geometry) -> Self {
        Self {
            tables: RingTables {
                for_row: None,
                table: vec![0; geo.n * geo.n],
                ready: vec![false; geo.n],
            },
            ring_sum: vec![[0.0; 3]; geo.max_ring + 1],
            ring_count: vec![0; geo.max_ring + 1],
        }
    }
}

/// Value of cell `(r1, c1)`.
fn fill_cell(geo: &Geometry, rows: &RowClusters, scratch: &mut Scratch, r1: usize, c1: usize) -> [f32; 3] {
    let n = geo.n;
    let mut radius = (geo.stop_rings + 1).min(geo.max_ring);
    loop {
        scratch.ring_sum[..=radius].fill([0.0; 3]);
        scratch.ring_count[..=radius].fill(0);
        // Latitude differences are whole multiples of the cell size, so row r2 is in
        // ring |r2 − r1| at least.
        let first = r1.saturating_sub(radius);
        let last = (r1 + radius).min(n - 1);
        for r2 in first..=last {
            let (row_start, row_end) = (rows.start[r2], rows.start[r2 + 1]);
            if row_start == row_end {
                continue;
            }
            let table = scratch.tables.table_to(geo, r1, r2);
            // Column differences below `reach` are within the radius.
            let reach = table.partition_point(|&ring| usize::from(ring) <= radius);
            if reach == 0 {
                continue;
            }
            let lo = c1.saturating_sub(reach - 1);
            let hi = c1 + (reach - 1);
            let cols = &rows.col[row_start..row_end];
            let begin = row_start + cols.partition_point(|&c| c < lo);
            let mut i = begin;
            while i < row_end && rows.col[i] <= hi {
                let ring = usize::from(table[rows.col[i].abs_diff(c1)]);
                let sum = &mut scratch.ring_sum[ring];
                let v = rows.rgb[i];
                sum[0] += v[0];
                sum[1] += v[1];
                sum[2] += v[2];
                scratch.ring_count[ring] += 1;
                i += 1;
            }
        }

        let mut weight_sum = 0.0;
        let mut value = [0.0f64; 3];
        let mut first_ring = None;
        for ring in 0..=radius {
            let count = scratch.ring_count[ring];
            if count > 0 {
                first_ring.get_or_insert(ring);
                let w = geo.weight[ring] / f64::from(count);
                let sum = scratch.ring_sum[ring];
                weight_sum += geo.weight[ring];
                value[0] += w * sum[0];
                value[1] += w * sum[1];
                value[2] += w * sum[2];
            }
            // tail[max_ring + 1] = 0, so a scan of the whole hemisphere always ends here.
            if weight_sum > 0.0 && geo.tail[ring + 1] < RING_WEIGHT_CUTOFF * weight_sum {
                let inv = 1.0 / weight_sum;
                return [
                    (value[0] * inv) as f32,
                    (value[1] * inv) as f32,
                    (value[2] * inv) as f32,
                ];
            }
        }
        if radius == geo.max_ring {
            // Only reachable without any cluster, which `fill` rules out beforehand.
            return [0.0; 3];
        }
        let wanted = match first_ring {
            Some(d0) => d0 + geo.stop_rings,
            None => 2 * radius,
        };
        radius = wanted.max(radius + 1).min(geo.max_ring);
    }
}

/// Dense reflectance map from `clusters` by the ring scheme of Sec. 3 (see the module
/// doc): interpolates between clusters and extrapolates to the cells far from any.
///
/// Errors when `clusters` lives on another grid than `grid`, or holds no cluster.
pub fn fill(grid: &SphereGrid, clusters: &Clusters) -> Result<ReflectanceMap, SphereError> {
    if clusters.grid() != grid {
        return Err(SphereError::GridMismatch {
            expected_res_deg: grid.res_deg(),
            found_res_deg: clusters.grid().res_deg(),
        });
    }
    if clusters.n_with_data() == 0 {
        return Err(SphereError::NoClusters);
    }
    let geo = Geometry::new(grid);
    let rows = RowClusters::new(clusters);
    let n = geo.n;
    let workers = worker_count(n, MIN_ROWS_PER_WORKER);
    let row_values = map_indexed(
        n,
        workers,
        || Scratch::new(&geo),
        |scratch, r1| {
            (0..n)
                .map(|c1| fill_cell(&geo, &rows, scratch, r1, c1))
                .collect::<Vec<_>>()
        },
    );
    let rgb = row_values.into_iter().flatten().collect();
    ReflectanceMap::from_rgb(*grid, rgb)
}
