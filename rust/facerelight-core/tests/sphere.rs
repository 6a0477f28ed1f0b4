//! Gaussian-sphere reflectance map: grid, robust-mean clustering, ring fill, sampling.

use std::f32::consts::PI;

use facerelight_core::sphere::{
    cluster, fill, Clusters, ReflectanceMap, SphereError, SphereGrid, NO_DIRECTION_VALUE,
};
use glam::Vec3;

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// Resolutions the project uses, plus one that does not divide 180.
const RESOLUTIONS: [f32; 4] = [1.0, 2.0, 5.0, 7.0];

/// Small deterministic generator (SplitMix64), so that tests need no extra crate.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn normal_at(lat_deg: f32, lon_deg: f32) -> Vec3 {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    Vec3::new(lat.cos() * lon.sin(), -lat.sin(), -lat.cos() * lon.cos())
}

fn angle_deg(a: Vec3, b: Vec3) -> f32 {
    a.normalize()
        .dot(b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn max_abs_diff(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max)
}

/// Clusters with exactly one sample per listed cell, at the cell centre.
fn clusters_at(
    grid: &SphereGrid,
    cells: &[((usize, usize), [f32; 3])],
) -> Result<Clusters, SphereError> {
    let normals: Vec<[f32; 3]> = cells
        .iter()
        .map(|&((r, c), _)| grid.direction_of(r, c).to_array())
        .collect();
    let colors: Vec<[f32; 3]> = cells.iter().map(|&(_, v)| v).collect();
    cluster(grid, &normals, &colors)
}

// ---------------------------------------------------------------- grid

#[test]
fn grid_sizes_round_up() -> TestResult {
    for (res, n) in [
        (1.0, 180),
        (2.0, 90),
        (5.0, 36),
        (7.0, 26),
        (0.3, 600),
        (90.0, 2),
    ] {
        let grid = SphereGrid::new(res)?;
        assert_eq!((grid.n_lat(), grid.n_lon()), (n, n), "res {res}");
        assert_eq!(grid.n_cells(), n * n);
    }
    assert_eq!(SphereGrid::default(), SphereGrid::new(1.0)?);
    Ok(())
}

#[test]
fn cell_centres_at_integer_resolutions() -> TestResult {
    let grid = SphereGrid::new(1.0)?;
    assert_eq!(grid.lat_deg_of_row(0), 89.5);
    assert_eq!(grid.lat_deg_of_row(179), -89.5);
    assert_eq!(grid.lon_deg_of_col(0), -89.5);
    assert_eq!(grid.lon_deg_of_col(179), 89.5);
    let grid = SphereGrid::new(5.0)?;
    assert_eq!(grid.lat_deg_of_row(0), 87.5);
    assert_eq!(grid.row_of_lat_deg(0.1), 17);
    assert_eq!(grid.row_of_lat_deg(-0.1), 18);
    // 7° does not divide 180: 26 rows span 182°, one degree past each edge.
    let grid = SphereGrid::new(7.0)?;
    assert_eq!(grid.lat_deg_of_row(0), 87.5);
    assert_eq!(grid.lon_deg_of_col(25), 87.5);
    assert_eq!(grid.lat_deg_of_row(12) + grid.lat_deg_of_row(13), 0.0);
    Ok(())
}

#[test]
fn cell_of_direction_of_round_trip() -> TestResult {
    for res in RESOLUTIONS {
        let grid = SphereGrid::new(res)?;
        for row in 0..grid.n_lat() {
            for col in 0..grid.n_lon() {
                let d = grid.direction_of(row, col);
                assert!(
                    (d.length() - 1.0).abs() < 1e-6,
                    "res {res} cell {row},{col}"
                );
                assert!(d.z < 0.0, "cell centres face the camera, res {res}");
                assert_eq!(grid.cell_of(d), Some((row, col)), "res {res}");
                // Length does not matter.
                assert_eq!(grid.cell_of(d * 37.0), Some((row, col)), "res {res}");
            }
        }
    }
    Ok(())
}

#[test]
fn orientation_follows_the_camera_frame() -> TestResult {
    let (lat, lon) =
        SphereGrid::lat_lon_deg([0.5, 0.0, -(0.75f32).sqrt()]).ok_or("no direction")?;
    assert!(lat.abs() < 1e-4 && (lon - 30.0).abs() < 1e-4, "{lat} {lon}");
    // y is down in the camera frame, so a normal with n_y < 0 points up: lat > 0.
    let up = normal_at(20.0, 0.0);
    assert!(up.y < 0.0);
    let (lat, lon) = SphereGrid::lat_lon_deg(up).ok_or("no direction")?;
    assert!((lat - 20.0).abs() < 1e-4 && lon.abs() < 1e-4, "{lat} {lon}");

    let grid = SphereGrid::new(1.0)?;
    assert_eq!(grid.cell_of([0.0, 0.0, -1.0]), Some((90, 90)));
    assert_eq!(grid.cell_of([0.0, -1.0, -0.01]).map(|c| c.0), Some(0));
    assert_eq!(grid.cell_of([0.0, 1.0, -0.01]).map(|c| c.0), Some(179));
    assert_eq!(grid.cell_of([1.0, 0.0, -0.01]).map(|c| c.1), Some(179));
    assert_eq!(grid.cell_of([-1.0, 0.0, -0.01]).map(|c| c.1), Some(0));
    Ok(())
}

#[test]
fn back_facing_normals_clamp_to_the_silhouette() -> TestResult {
    let grid = SphereGrid::new(2.0)?;
    let (_, lon) = SphereGrid::lat_lon_deg([1.0, 0.0, 0.5]).ok_or("no direction")?;
    assert_eq!(lon, 90.0);
    let (_, lon) = SphereGrid::lat_lon_deg([-1.0, 0.2, 3.0]).ok_or("no direction")?;
    assert_eq!(lon, -90.0);
    assert_eq!(grid.cell_of([1.0, 0.0, 0.5]), Some((45, 89)));
    assert_eq!(grid.cell_of([-1.0, 0.0, 0.5]), Some((45, 0)));
    Ok(())
}

#[test]
fn cell_of_rejects_normals_without_direction() -> TestResult {
    let grid = SphereGrid::new(1.0)?;
    assert_eq!(grid.cell_of([0.0, 0.0, 0.0]), None);
    assert_eq!(grid.cell_of([f32::NAN, 0.0, -1.0]), None);
    assert_eq!(grid.cell_of([0.0, f32::INFINITY, -1.0]), None);
    Ok(())
}

// ---------------------------------------------------------------- cluster

#[test]
fn robust_mean_discards_an_outlier() -> TestResult {
    let grid = SphereGrid::new(1.0)?;
    let mut rng = Rng(7);
    let skin = [0.5f32, 0.4, 0.3];
    let cell_centre = grid.direction_of(100, 80);
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    for _ in 0..9 {
        // Spread inside the cell (less than half a degree from its centre).
        let jitter = Vec3::new(rng.unit() - 0.5, rng.unit() - 0.5, 0.0) * 0.01;
        normals.push((cell_centre + jitter).to_array());
        colors.push(skin.map(|c| c + 0.01 * (rng.unit() - 0.5)));
    }
    // A strand of hair on the skin mask, say.
    normals.push(cell_centre.to_array());
    colors.push([5.0, 5.0, 5.0]);
    assert!(normals.iter().all(|&n| grid.cell_of(n) == Some((100, 80))));

    let clusters = cluster(&grid, &normals, &colors)?;
    let cell = grid.cell_index(100, 80);
    assert_eq!(clusters.counts()[cell], 10);
    assert_eq!(clusters.kept_counts()[cell], 9);
    assert!(
        max_abs_diff(clusters.means()[cell], skin) < 0.01,
        "{:?}",
        clusters.means()[cell]
    );
    assert!(clusters.has_data(100, 80));
    assert!(!clusters.has_data(100, 81));
    assert!(!clusters.has_data(1000, 0));
    assert_eq!(clusters.n_with_data(), 1);
    assert_eq!(clusters.means()[cell + 1], [0.0; 3]);
    Ok(())
}

#[test]
fn robust_mean_keeps_samples_within_one_standard_deviation() -> TestResult {
    let grid = SphereGrid::new(5.0)?;
    let n = grid.direction_of(10, 10).to_array();
    // Mean 2, RMS distance sqrt(2): 1, 2 and 3 are kept, 0 and 4 are not.
    let colors: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 0.0, 0.0]).collect();
    let clusters = cluster(&grid, &[n; 5], &colors)?;
    let cell = grid.cell_index(10, 10);
    assert_eq!(clusters.kept_counts()[cell], 3);
    assert_eq!(clusters.means()[cell], [2.0, 0.0, 0.0]);

    // Mean 0.2, RMS distance 0.4: the four zeros are kept, the one is not.
    let colors = [
        [0.0, 0.0, 0.0],
        [0.0; 3],
        [0.0; 3],
        [0.0; 3],
        [0.0, 1.0, 0.0],
    ];
    let clusters = cluster(&grid, &[n; 5], &colors)?;
    assert_eq!(clusters.kept_counts()[cell], 4);
    assert_eq!(clusters.means()[cell], [0.0; 3]);
    Ok(())
}

#[test]
fn identical_samples_are_all_kept() -> TestResult {
    let grid = SphereGrid::new(2.0)?;
    let n = grid.direction_of(30, 50).to_array();
    let c = [0.1f32, 0.7, 0.3];
    let clusters = cluster(&grid, &[n; 6], &[c; 6])?;
    let cell = grid.cell_index(30, 50);
    assert_eq!(clusters.counts()[cell], 6);
    assert_eq!(clusters.kept_counts()[cell], 6);
    assert_eq!(clusters.means()[cell], c);
    Ok(())
}

#[test]
fn samples_of_different_cells_do_not_mix() -> TestResult {
    let grid = SphereGrid::new(1.0)?;
    let a = grid.direction_of(90, 90).to_array();
    let b = grid.direction_of(90, 91).to_array();
    let clusters = cluster(
        &grid,
        &[a, b, a, b],
        &[
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
    )?;
    assert_eq!(clusters.means()[grid.cell_index(90, 90)], [1.0, 0.0, 0.0]);
    assert_eq!(clusters.means()[grid.cell_index(90, 91)], [0.0, 1.0, 0.0]);
    assert_eq!(clusters.n_with_data(), 2);
    Ok(())
}

#[test]
fn cluster_errors_name_the_bad_input() -> TestResult {
    let grid = SphereGrid::new(1.0)?;
    let good = [[0.0, 0.0, -1.0]; 4];
    let colors = [[0.5; 3]; 4];

    let err = cluster(&grid, &good, &colors[..3])
        .err()
        .ok_or("accepted a length mismatch")?;
    assert_eq!(
        err,
        SphereError::LengthMismatch {
            normals: 4,
            colors: 3
        }
    );
    assert!(err.to_string().contains("4 normals and 3 colors"), "{err}");

    let mut normals = good;
    normals[2] = [0.0, f32::NAN, -1.0];
    let err = cluster(&grid, &normals, &colors)
        .err()
        .ok_or("accepted a NaN normal")?;
    assert!(
        matches!(err, SphereError::NonFiniteNormal { index: 2, .. }),
        "{err:?}"
    );
    assert!(err.to_string().starts_with("normals[2]"), "{err}");

    let mut normals = good;
    normals[3] = [0.0, 0.0, 0.0];
    let err = cluster(&grid, &normals, &colors)
        .err()
        .ok_or("accepted a zero normal")?;
    assert!(
        matches!(err, SphereError::ZeroNormal { index: 3, .. }),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("normals[3]") && err.to_string().contains("length"),
        "{err}"
    );

    let mut bad_colors = colors;
    bad_colors[1] = [0.5, f32::INFINITY, 0.5];
    let err = cluster(&grid, &good, &bad_colors)
        .err()
        .ok_or("accepted an infinite colour")?;
    assert!(
        matches!(err, SphereError::NonFiniteColor { index: 1, .. }),
        "{err:?}"
    );
    assert!(
        err.to_string().starts_with("colors[1]") && err.to_string().contains("inf"),
        "{err}"
    );
    Ok(())
}

#[test]
fn invalid_resolutions_are_rejected() {
    for res in [0.0, -1.0, 0.1, 91.0, f32::NAN, f32::INFINITY] {
        let err = SphereGrid::new(res);
        assert!(
            matches!(err, Err(SphereError::InvalidResolution { .. })),
            "res {res}: {err:?}"
        );
    }
    let msg = SphereGrid::new(0.0)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(msg.contains("res_deg") && msg.contains("found 0"), "{msg}");
}

#[test]
fn empty_input_gives_no_clusters_and_fill_refuses_it() -> TestResult {
    let grid = SphereGrid::new(5.0)?;
    let clusters = cluster(&grid, &[], &[])?;
    assert_eq!(clusters.n_with_data(), 0);
    let err = fill(&grid, &clusters).err().ok_or("filled from nothing")?;
    assert_eq!(err, SphereError::NoClusters);
    assert!(err.to_string().starts_with("clusters:"), "{err}");
    Ok(())
}

#[test]
fn fill_refuses_clusters_of_another_grid() -> TestResult {
    let coarse = SphereGrid::new(5.0)?;
    let clusters = clusters_at(&coarse, &[((3, 3), [1.0; 3])])?;
    let err = fill(&SphereGrid::new(1.0)?, &clusters)
        .err()
        .ok_or("mixed grids")?;
    assert!(matches!(err, SphereError::GridMismatch { .. }), "{err:?}");
    Ok(())
}

// ---------------------------------------------------------------- fill

#[test]
fn one_cluster_extrapolates_to_the_whole_hemisphere() -> TestResult {
    for res in RESOLUTIONS {
        let grid = SphereGrid::new(res)?;
        let value = [0.2, 0.4, 0.6];
        // A corner cell: the opposite corner is as far as cells get.
        let map = fill(&grid, &clusters_at(&grid, &[((0, 0), value)])?)?;
        for &v in map.rgb() {
            assert!(max_abs_diff(v, value) < 1e-6, "res {res}: {v:?}");
        }
    }
    Ok(())
}

#[test]
fn ring_weights_follow_exp_minus_distance() -> TestResult {
    // Clusters in one row near the equator; column steps there are one ring each.
    let grid = SphereGrid::new(1.0)?;
    let (r, c) = (90, 60);
    let a = [1.0, 0.0, 0.0];
    let b = [0.0, 1.0, 0.0];
    let map = fill(&grid, &clusters_at(&grid, &[((r, c), a), ((r, c + 3), b)])?)?;
    let e = |d: f32| (-d).exp();
    let blend = |wa: f32, wb: f32| [wa / (wa + wb), wb / (wa + wb), 0.0];
    assert!(max_abs_diff(map.at(r, c), blend(1.0, e(3.0))) < 1e-6);
    assert!(max_abs_diff(map.at(r, c + 1), blend(e(1.0), e(2.0))) < 1e-6);
    assert!(max_abs_diff(map.at(r, c + 2), blend(e(2.0), e(1.0))) < 1e-6);
    assert!(max_abs_diff(map.at(r, c + 3), blend(e(3.0), 1.0)) < 1e-6);

    // The clusters of one ring are averaged with equal weight, whatever their sample
    // counts: three samples on one side, one on the other.
    let cc = [0.0, 0.0, 1.0];
    let side = |col: usize| grid.direction_of(r, col).to_array();
    let normals = [side(c), side(c + 3), side(c + 3), side(c + 3), side(c - 3)];
    let colors = [a, b, b, b, cc];
    let map = fill(&grid, &cluster(&grid, &normals, &colors)?)?;
    let w = e(3.0);
    let expected = [1.0 / (1.0 + w), 0.5 * w / (1.0 + w), 0.5 * w / (1.0 + w)];
    assert!(
        max_abs_diff(map.at(r, c), expected) < 1e-6,
        "{:?}",
        map.at(r, c)
    );
    Ok(())
}

/// Lambertian shading of a pale skin colour under a light up and to the right of the
/// camera, with a little ambient.
fn lambert(n: Vec3) -> [f32; 3] {
    let light = Vec3::new(0.25, -0.35, -1.0).normalize();
    let albedo = [0.9, 0.6, 0.5];
    let shade = 0.05 + n.normalize().dot(light).max(0.0);
    albedo.map(|a| a * shade)
}

/// Tolerances of the Lambertian reconstruction, per resolution: the values are
/// `lambert` (range about 0.05–0.95) on a random 40 % of the cells within 75° of the
/// camera axis, minus a hole of 8° radius. The ring scheme smooths, and where the few
/// clusters of the nearest rings sit on one side of a cell its value shifts by about a
/// cell of the shading gradient (about 0.015 per degree here), hence tolerances that
/// grow with the cell size. Inside the hole the value comes mostly from its nearer edge.
/// Measured over 8 seeds: max interior error 0.016–0.021 (1°), 0.029–0.043 (2°),
/// 0.055–0.071 (5°); mean interior error 0.0019, 0.0042, 0.013; max hole error
/// 0.054–0.059, 0.045–0.054, 0.036–0.077.
struct LambertTolerance {
    res_deg: f32,
    interior_max: f32,
    interior_mean: f32,
    hole_max: f32,
}

const LAMBERT_TOLERANCES: [LambertTolerance; 3] = [
    LambertTolerance {
        res_deg: 1.0,
        interior_max: 0.03,
        interior_mean: 0.003,
        hole_max: 0.08,
    },
    LambertTolerance {
        res_deg: 2.0,
        interior_max: 0.055,
        interior_mean: 0.006,
        hole_max: 0.08,
    },
    LambertTolerance {
        res_deg: 5.0,
        interior_max: 0.09,
        interior_mean: 0.018,
        hole_max: 0.1,
    },
];

#[test]
fn fill_reproduces_a_lambertian_map_and_fills_holes() -> TestResult {
    let front = Vec3::new(0.0, 0.0, -1.0);
    let hole_centre = normal_at(10.0, -20.0);
    for tol in LAMBERT_TOLERANCES {
        let res = tol.res_deg;
        let grid = SphereGrid::new(res)?;
        let mut rng = Rng(u64::from(res.to_bits()));
        let mut cells = Vec::new();
        for row in 0..grid.n_lat() {
            for col in 0..grid.n_lon() {
                let d = grid.direction_of(row, col);
                let in_cap = angle_deg(d, front) <= 75.0;
                let in_hole = angle_deg(d, hole_centre) <= 8.0;
                if in_cap && !in_hole && rng.unit() < 0.4 {
                    cells.push(((row, col), lambert(d)));
                }
            }
        }
        let clusters = clusters_at(&grid, &cells)?;
        assert_eq!(clusters.n_with_data(), cells.len());
        let (lo, hi) = cells
            .iter()
            .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), &(_, v)| {
                (
                    [lo[0].min(v[0]), lo[1].min(v[1]), lo[2].min(v[2])],
                    [hi[0].max(v[0]), hi[1].max(v[1]), hi[2].max(v[2])],
                )
            });

        let map = fill(&grid, &clusters)?;
        assert_eq!(map.rgb().len(), grid.n_cells());
        let (mut interior_max, mut interior_sum, mut interior_cells) = (0.0f32, 0.0f32, 0usize);
        let (mut hole_max, mut hole_cells) = (0.0f32, 0usize);
        for row in 0..grid.n_lat() {
            for col in 0..grid.n_lon() {
                let d = grid.direction_of(row, col);
                let v = map.at(row, col);
                // A convex combination of cluster values, also where extrapolated
                // (past 75°, up to the silhouette).
                for k in 0..3 {
                    assert!(
                        v[k] >= lo[k] - 1e-6 && v[k] <= hi[k] + 1e-6,
                        "res {res}: {v:?}"
                    );
                }
                let err = max_abs_diff(v, lambert(d));
                if angle_deg(d, hole_centre) <= 8.0 {
                    hole_max = hole_max.max(err);
                    hole_cells += 1;
                } else if angle_deg(d, front) <= 60.0 {
                    interior_max = interior_max.max(err);
                    interior_sum += err;
                    interior_cells += 1;
                }
            }
        }
        assert!(hole_cells > 0 && interior_cells > 0);
        let interior_mean = interior_sum / interior_cells as f32;
        assert!(
            interior_max < tol.interior_max,
            "res {res}: interior max error {interior_max}"
        );
        assert!(
            interior_mean < tol.interior_mean,
            "res {res}: interior mean error {interior_mean}"
        );
        assert!(
            hole_max < tol.hole_max,
            "res {res}: hole max error {hole_max}"
        );
    }
    Ok(())
}

/// The ring scheme written out directly: every cluster, its ring by the haversine
/// formula, all rings (no cutoff).
fn reference_fill_value(
    grid: &SphereGrid,
    cells: &[((usize, usize), [f32; 3])],
    row: usize,
    col: usize,
) -> [f64; 3] {
    let res = f64::from(grid.res_deg()).to_radians();
    let lat = |r: usize| f64::from(grid.lat_deg_of_row(r)).to_radians();
    let lon = |c: usize| f64::from(grid.lon_deg_of_col(c)).to_radians();
    let max_ring = (std::f64::consts::PI / res).round() as usize;
    let mut sums = vec![[0.0f64; 4]; max_ring + 2];
    for &((r, c), v) in cells {
        let h = ((lat(r) - lat(row)) / 2.0).sin().powi(2)
            + lat(r).cos() * lat(row).cos() * ((lon(c) - lon(col)) / 2.0).sin().powi(2);
        let theta = 2.0 * h.sqrt().min(1.0).asin();
        let ring = (theta / res).round() as usize;
        let s = &mut sums[ring];
        for k in 0..3 {
            s[k] += f64::from(v[k]);
        }
        s[3] += 1.0;
    }
    let (mut value, mut weight) = ([0.0; 3], 0.0);
    for (ring, s) in sums.iter().enumerate() {
        if s[3] > 0.0 {
            let w = (-(ring as f64)).exp();
            weight += w;
            for k in 0..3 {
                value[k] += w * s[k] / s[3];
            }
        }
    }
    value.map(|v| v / weight)
}

#[test]
fn fill_matches_the_ring_scheme_written_out() -> TestResult {
    let front = Vec3::new(0.0, 0.0, -1.0);
    // (resolution, check every `step`-th row and column)
    for (res, step) in [(5.0, 1), (7.0, 1), (2.0, 5)] {
        let grid = SphereGrid::new(res)?;
        let mut rng = Rng(u64::from(f32::to_bits(res)) + 99);
        // Every cell of a cap (dense rows are gathered by running sums), a few cells
        // beyond it (sparse rows are gathered cluster by cluster), random colours so that
        // a cluster put in the wrong ring shows.
        let mut cells = Vec::new();
        for row in 0..grid.n_lat() {
            for col in 0..grid.n_lon() {
                let angle = angle_deg(grid.direction_of(row, col), front);
                if angle <= 65.0 || rng.unit() < 0.05 {
                    cells.push(((row, col), [rng.unit(), rng.unit(), rng.unit()]));
                }
            }
        }
        let map = fill(&grid, &clusters_at(&grid, &cells)?)?;
        for row in (0..grid.n_lat()).step_by(step) {
            for col in (0..grid.n_lon()).step_by(step) {
                let expected = reference_fill_value(&grid, &cells, row, col);
                let got = map.at(row, col);
                for k in 0..3 {
                    assert!(
                        (f64::from(got[k]) - expected[k]).abs() < 1e-5,
                        "res {res} cell {row},{col}: {got:?} vs {expected:?}"
                    );
                }
            }
        }
    }
    Ok(())
}

#[test]
fn fill_is_deterministic() -> TestResult {
    let grid = SphereGrid::new(2.0)?;
    let mut rng = Rng(11);
    let cells: Vec<_> = (0..500)
        .map(|_| {
            let r = (rng.unit() * 60.0) as usize + 15;
            let c = (rng.unit() * 60.0) as usize + 15;
            ((r, c), [rng.unit(), rng.unit(), rng.unit()])
        })
        .collect();
    let clusters = clusters_at(&grid, &cells)?;
    assert_eq!(fill(&grid, &clusters)?, fill(&grid, &clusters)?);
    Ok(())
}

// ---------------------------------------------------------------- sampling

fn gradient_map(grid: SphereGrid) -> Result<ReflectanceMap, SphereError> {
    let n = grid.n_lon();
    let rgb = (0..grid.n_cells())
        .map(|i| [(i / n) as f32, (i % n) as f32, 1.0])
        .collect();
    ReflectanceMap::from_rgb(grid, rgb)
}

#[test]
fn sample_is_bilinear_between_cell_centres() -> TestResult {
    for res in RESOLUTIONS {
        let grid = SphereGrid::new(res)?;
        let map = gradient_map(grid)?;
        let (row, col) = (grid.n_lat() / 3, grid.n_lon() / 4);
        let centre = map.sample(grid.direction_of(row, col));
        assert!(
            max_abs_diff(centre, [row as f32, col as f32, 1.0]) < 1e-3,
            "res {res}: {centre:?}"
        );
        // A quarter of a cell down and to the right: the map is linear in (row, col).
        let lat = grid.lat_deg_of_row(row) - 0.25 * res;
        let lon = grid.lon_deg_of_col(col) + 0.25 * res;
        let v = map.sample(normal_at(lat, lon));
        let expected = [row as f32 + 0.25, col as f32 + 0.25, 1.0];
        assert!(max_abs_diff(v, expected) < 1e-3, "res {res}: {v:?}");
    }
    Ok(())
}

#[test]
fn sample_clamps_at_the_edges() -> TestResult {
    let grid = SphereGrid::new(5.0)?;
    let map = gradient_map(grid)?;
    let last = (grid.n_lon() - 1) as f32;
    // Beyond the outer cell centres and behind the silhouette.
    let v = map.sample([1.0, 0.0, 0.3]);
    assert!((v[1] - last).abs() < 1e-4, "{v:?}");
    let v = map.sample([-1.0, 0.0, 0.0]);
    assert!(v[1].abs() < 1e-4, "{v:?}");
    let v = map.sample([0.0, -1.0, 0.0]);
    assert!(v[0].abs() < 1e-4, "{v:?}");
    let v = map.sample([0.0, 1.0, -1e-3]);
    assert!((v[0] - last).abs() < 1e-4, "{v:?}");
    assert_eq!(map.sample([0.0, 0.0, 0.0]), NO_DIRECTION_VALUE);
    assert_eq!(map.sample([f32::NAN, 0.0, -1.0]), NO_DIRECTION_VALUE);
    Ok(())
}

#[test]
fn sample_many_matches_sample() -> TestResult {
    let grid = SphereGrid::new(1.0)?;
    let mut rng = Rng(3);
    let cells: Vec<_> = (0..2000)
        .map(|_| {
            let r = (rng.unit() * 180.0) as usize;
            let c = (rng.unit() * 180.0) as usize;
            ((r, c), [rng.unit(), rng.unit(), rng.unit()])
        })
        .collect();
    let map = fill(&grid, &clusters_at(&grid, &cells)?)?;
    // Enough normals to be split over threads, with a few without direction.
    let mut normals: Vec<[f32; 3]> = (0..100_000)
        .map(|_| {
            let t = rng.unit() * 2.0 * PI;
            let z = -rng.unit();
            let s = (1.0 - z * z).sqrt();
            [s * t.cos(), s * t.sin(), z]
        })
        .collect();
    normals[17] = [0.0; 3];
    normals[99_999] = [f32::NAN; 3];
    let many = map.sample_many(&normals);
    assert_eq!(many.len(), normals.len());
    for (i, (&n, &v)) in normals.iter().zip(&many).enumerate() {
        assert_eq!(v, map.sample(n), "normal {i}");
    }
    assert_eq!(many[17], NO_DIRECTION_VALUE);
    Ok(())
}

#[test]
fn from_rgb_checks_size_and_values() -> TestResult {
    let grid = SphereGrid::new(5.0)?;
    let err = ReflectanceMap::from_rgb(grid, vec![[0.0; 3]; 10])
        .err()
        .ok_or("wrong size accepted")?;
    assert!(
        matches!(
            err,
            SphereError::MapSize {
                expected: 1296,
                found: 10,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("1296") && err.to_string().contains("found 10"),
        "{err}"
    );
    let mut rgb = vec![[0.0; 3]; 1296];
    rgb[5] = [0.0, f32::NAN, 0.0];
    let err = ReflectanceMap::from_rgb(grid, rgb)
        .err()
        .ok_or("NaN accepted")?;
    assert!(err.to_string().starts_with("rgb[5]"), "{err}");
    Ok(())
}
