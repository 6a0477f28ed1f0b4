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
//! a table `ring[row2][Δcol]` and the column at which each ring starts, with no
//! trigonometry per entry. A cell then gathers, row by row, either the clusters inside
//! the ring radius one by one (sparse rows) or whole ring segments from running sums
//! over the row (dense rows), whichever is fewer steps: the cost per cell grows with the
//! square of the radius in rings, not with the number of clusters.

use super::parallel::{map_indexed, worker_count};
use super::{Clusters, ReflectanceMap, SphereError, SphereGrid};

/// Rings are summed until the weight left in all farther rings is below this fraction of
/// the weight gathered so far.
pub const RING_WEIGHT_CUTOFF: f64 = 1e-6;

/// Rows of cells per thread below which another thread costs more than it saves.
const MIN_ROWS_PER_WORKER: usize = 8;

/// Rings beyond the last cell's stopping ring at which the next cell starts gathering.
const RADIUS_HINT_MARGIN: usize = 2;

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

/// One accumulator: linear RGB sum and number of clusters.
type Acc = [f64; 4];

/// The clusters of each row, both sorted by column (sparse form) and as running sums
/// over the columns (dense form).
struct RowClusters {
    n: usize,
    /// Clusters of row `r` are at `start[r]..start[r + 1]` of `col` and `value`.
    start: Vec<usize>,
    col: Vec<usize>,
    /// Cluster colour, with 1 as the count.
    value: Vec<Acc>,
    /// `prefix[r * (n + 1) + c]`: sum of the clusters of row `r` in columns `0..c`.
    prefix: Vec<Acc>,
}

impl RowClusters {
    fn new(clusters: &Clusters) -> Self {
        let grid = clusters.grid();
        let n = grid.n_lon();
        let mut start = Vec::with_capacity(grid.n_lat() + 1);
        let mut col = Vec::with_capacity(clusters.n_with_data());
        let mut value = Vec::with_capacity(clusters.n_with_data());
        let mut prefix = Vec::with_capacity(grid.n_lat() * (n + 1));
        start.push(0);
        for (counts, means) in clusters.counts().chunks(n).zip(clusters.means().chunks(n)) {
            let mut running = [0.0; 4];
            prefix.push(running);
            for (c, (&count, mean)) in counts.iter().zip(means).enumerate() {
                if count > 0 {
                    let v = [
                        f64::from(mean[0]),
                        f64::from(mean[1]),
                        f64::from(mean[2]),
                        1.0,
                    ];
                    col.push(c);
                    value.push(v);
                    add(&mut running, v);
                }
                prefix.push(running);
            }
            start.push(col.len());
        }
        Self {
            n,
            start,
            col,
            value,
            prefix,
        }
    }

    /// Sum of the clusters of `row` in columns `lo..=hi`.
    fn segment(&self, row: usize, lo: usize, hi: usize) -> Acc {
        let base = row * (self.n + 1);
        let (a, b) = (self.prefix[base + lo], self.prefix[base + hi + 1]);
        [b[0] - a[0], b[1] - a[1], b[2] - a[2], b[3] - a[3]]
    }
}

fn add(acc: &mut Acc, v: Acc) {
    acc[0] += v[0];
    acc[1] += v[1];
    acc[2] += v[2];
    acc[3] += v[3];
}

/// Ring tables from one row of cells to every row, built lazily.
struct RingTables {
    /// Row of cells the tables were built for.
    for_row: Option<usize>,
    n: usize,
    /// `ring[r2 * n + Δcol]`: ring of the cell `Δcol` columns away in row `r2`.
    ring: Vec<u16>,
    /// `ring_start[r2 * (max_ring + 2) + d]`: first `Δcol` in row `r2` whose ring is at
    /// least `d` (`n` when none is).
    ring_start: Vec<u16>,
    stride: usize,
    ready: Vec<bool>,
}

impl RingTables {
    fn new(geo: &Geometry) -> Self {
        let stride = geo.max_ring + 2;
        Self {
            for_row: None,
            n: geo.n,
            ring: vec![0; geo.n * geo.n],
            ring_start: vec![0; geo.n * stride],
            stride,
            ready: vec![false; geo.n],
        }
    }

    /// Makes the tables from row `r1` to row `r2` available.
    fn prepare(&mut self, geo: &Geometry, r1: usize, r2: usize) {
        if self.for_row != Some(r1) {
            self.ready.fill(false);
            self.for_row = Some(r1);
        }
        if self.ready[r2] {
            return;
        }
        let n = self.n;
        let ring_row = &mut self.ring[r2 * n..(r2 + 1) * n];
        let start_row = &mut self.ring_start[r2 * self.stride..(r2 + 1) * self.stride];
        let hav_dlat = hav(geo.lat[r1] - geo.lat[r2]);
        let cos_cos = geo.cos_lat[r1] * geo.cos_lat[r2];
        // Haversine formula; the angle grows with Δcol, so the ring only ever moves
        // forward along the row and both tables come out sorted. All values fit in u16:
        // n and max_ring are at most 180 / MIN_RES_DEG.
        let mut ring = 0;
        let mut next_start = 0;
        for (dc, (entry, &hav_dlon)) in ring_row.iter_mut().zip(&geo.hav_dlon).enumerate() {
            let h = hav_dlat + cos_cos * hav_dlon;
            while ring < geo.max_ring && h >= geo.ring_limit_hav[ring] {
                ring += 1;
            }
            while next_start <= ring {
                start_row[next_start] = dc as u16;
                next_start += 1;
            }
            *entry = ring as u16;
        }
        start_row[next_start..].fill(n as u16);
        self.ready[r2] = true;
    }

    fn ring_row(&self, r2: usize) -> &[u16] {
        &self.ring[r2 * self.n..(r2 + 1) * self.n]
    }

    fn ring_start_row(&self, r2: usize) -> &[u16] {
        &self.ring_start[r2 * self.stride..(r2 + 1) * self.stride]
    }
}

/// Per-thread scratch space.
struct Scratch {
    tables: RingTables,
    /// Sum and count of the clusters of each ring around the current cell.
    rings: Vec<Acc>,
}

impl Scratch {
    fn new(geo: &Geometry) -> Self {
        Self {
            tables: RingTables::new(geo),
            rings: vec![[0.0; 4]; geo.max_ring + 1],
        }
    }
}

/// Adds the clusters of row `r2` within `radius` rings of cell `(r1, c1)` to `rings`.
fn gather_row(
    rows: &RowClusters,
    tables: &RingTables,
    rings: &mut [Acc],
    r2: usize,
    c1: usize,
    radius: usize,
) {
    let n = rows.n;
    let ring_of = tables.ring_row(r2);
    let ring_start = tables.ring_start_row(r2);
    let first_ring = usize::from(ring_of[0]);
    if first_ring > radius {
        return;
    }
    // Columns less than `reach` away are within the radius.
    let reach = usize::from(ring_start[radius + 1]);
    let lo = c1.saturating_sub(reach - 1);
    let hi = (c1 + reach - 1).min(n - 1);
    let in_window = rows.segment(r2, lo, hi)[3];
    if in_window < 0.5 {
        return;
    }
    let last_ring = usize::from(ring_of[reach - 1]);
    // Each ring segment costs two range sums, each cluster one visit.
    let segment_steps = 2.0 * (last_ring - first_ring + 1) as f64;
    if in_window <= segment_steps {
        let (row_start, row_end) = (rows.start[r2], rows.start[r2 + 1]);
        let cols = &rows.col[row_start..row_end];
        let begin = cols.partition_point(|&c| c < lo);
        let end = cols.partition_point(|&c| c <= hi);
        for (&c, &v) in cols[begin..end]
            .iter()
            .zip(&rows.value[row_start + begin..row_start + end])
        {
            add(&mut rings[usize::from(ring_of[c.abs_diff(c1)])], v);
        }
    } else {
        for ring in first_ring..=last_ring {
            let (s, e) = (
                usize::from(ring_start[ring]),
                usize::from(ring_start[ring + 1]),
            );
            if s >= e {
                continue;
            }
            // Right of the cell: columns c1 + s ..= c1 + e − 1.
            if c1 + s < n {
                let v = rows.segment(r2, c1 + s, (c1 + e - 1).min(n - 1));
                add(&mut rings[ring], v);
            }
            // Left of the cell: columns c1 − (e − 1) ..= c1 − max(s, 1).
            let near = s.max(1);
            if near <= c1 && near < e {
                let v = rows.segment(r2, c1.saturating_sub(e - 1), c1 - near);
                add(&mut rings[ring], v);
            }
        }
    }
}

/// Value of cell `(r1, c1)` from the rings up to where the cutoff is met, and the last
/// ring used. `radius_hint` is where to start looking; it changes only the work done.
fn fill_cell(
    geo: &Geometry,
    rows: &RowClusters,
    scratch: &mut Scratch,
    r1: usize,
    c1: usize,
    radius_hint: usize,
) -> ([f32; 3], usize) {
    let n = geo.n;
    let mut radius = radius_hint.clamp(1, geo.max_ring);
    loop {
        scratch.rings[..=radius].fill([0.0; 4]);
        // Latitude differences are whole multiples of the cell size, so row r2 is in
        // ring |r2 − r1| at least.
        let first = r1.saturating_sub(radius);
        let last = (r1 + radius).min(n - 1);
        for r2 in first..=last {
            if rows.start[r2] == rows.start[r2 + 1] {
                continue;
            }
            scratch.tables.prepare(geo, r1, r2);
            gather_row(rows, &scratch.tables, &mut scratch.rings, r2, c1, radius);
        }

        let mut weight_sum = 0.0;
        let mut value = [0.0f64; 3];
        let mut first_ring = None;
        for (ring, acc) in scratch.rings[..=radius].iter().enumerate() {
            // Counts are whole numbers, exact in f64 even as differences of running sums.
            if acc[3] > 0.5 {
                first_ring.get_or_insert(ring);
                let w = geo.weight[ring] / acc[3];
                weight_sum += geo.weight[ring];
                value[0] += w * acc[0];
                value[1] += w * acc[1];
                value[2] += w * acc[2];
            }
            // tail[max_ring + 1] = 0, so a scan of the whole hemisphere always ends here.
            if weight_sum > 0.0 && geo.tail[ring + 1] < RING_WEIGHT_CUTOFF * weight_sum {
                let inv = 1.0 / weight_sum;
                let rgb = [
                    (value[0] * inv) as f32,
                    (value[1] * inv) as f32,
                    (value[2] * inv) as f32,
                ];
                return (rgb, ring);
            }
        }
        if radius == geo.max_ring {
            // Only reachable without any cluster, which `fill` rules out beforehand.
            return ([0.0; 3], radius);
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
            // Neighbouring cells stop at nearly the same ring; starting from the last
            // cell's saves rescans. The hint resets per row, so results do not depend
            // on which thread took which row.
            let mut hint = geo.stop_rings + 1;
            (0..n)
                .map(|c1| {
                    let (rgb, used) = fill_cell(&geo, &rows, scratch, r1, c1, hint);
                    hint = used + RADIUS_HINT_MARGIN;
                    rgb
                })
                .collect::<Vec<_>>()
        },
    );
    let rgb = row_values.into_iter().flatten().collect();
    ReflectanceMap::from_rgb(*grid, rgb)
}
