//! Mesh simplification to the paper's coarse "simple" model (section 6, Fig. 13).

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;

use facerelight_core::simplify::{
    simplify, SimplifyOptions, SimplifyReport, DEGENERATE_SINE, METHOD_EDGE_COLLAPSE,
    METHOD_SLOPPY, METHOD_UNCHANGED,
};
use facerelight_core::Mesh;
use glam::Vec3;

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// Triangle count of the paper's "simple" mesh (1,143) rounded, the target
/// the sample face is reduced to.
const FACE_TARGET: usize = 1_150;
/// Triangles in the bundled sample face.
const FACE_TRIANGLES: usize = 12_228;
/// Largest accepted gap between the reached and the asked count.
const COUNT_TOLERANCE: f64 = 0.10;
/// Largest accepted change of each bounding-box side, as a fraction of it.
const BOUNDS_TOLERANCE: f32 = 0.02;
/// Largest accepted median UV shift, in texture widths (2 texels of a
/// 1024-texel texture).
const UV_TOLERANCE: f32 = 2.0 / 1024.0;
/// Quads per side of the synthetic grid.
const GRID_QUADS: usize = 200;
const GRID_TARGET: usize = 1_000;

fn sample_face() -> Result<Mesh, Box<dyn std::error::Error>> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../python/facerelight/data/james/james.obj");
    Ok(Mesh::load_obj(&path)?)
}

/// A `quads` x `quads` grid of unit squares on the tilted plane
/// z = 0.3 x + 0.2 y, each split in two counter-clockwise triangles, UVs
/// spanning [0, 1].
fn grid(quads: usize) -> Result<Mesh, Box<dyn std::error::Error>> {
    let side = quads + 1;
    let mut positions = Vec::with_capacity(side * side);
    let mut uvs = Vec::with_capacity(side * side);
    for j in 0..side {
        for i in 0..side {
            let (x, y) = (i as f32, j as f32);
            positions.push([x, y, 0.3 * x + 0.2 * y]);
            uvs.push([x / quads as f32, y / quads as f32]);
        }
    }
    let at = |i: usize, j: usize| (j * side + i) as u32;
    let mut indices = Vec::with_capacity(2 * quads * quads);
    for j in 0..quads {
        for i in 0..quads {
            indices.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            indices.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    Ok(Mesh::new(positions, None, Some(uvs), indices)?)
}

fn within_count_tolerance(report: &SimplifyReport, target: usize) -> bool {
    (report.triangles_after as f64 - target as f64).abs() <= COUNT_TOLERANCE * target as f64
}

fn check_indices(mesh: &Mesh) {
    let n = mesh.positions.len() as u32;
    let mut used = vec![false; mesh.positions.len()];
    for tri in &mesh.indices {
        assert!(
            tri.iter().all(|&i| i < n),
            "triangle {tri:?} past vertex {}",
            n - 1
        );
        assert!(
            tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2],
            "degenerate triangle {tri:?}"
        );
        for &i in tri {
            used[i as usize] = true;
        }
    }
    assert!(
        used.iter().all(|&u| u),
        "the reduced mesh keeps unused vertices"
    );
    assert_eq!(mesh.normals.len(), mesh.positions.len());
    assert_eq!(mesh.uvs.len(), mesh.positions.len());
}

/// Maps each output vertex back to the input vertex it came from (the
/// simplifier keeps a subset of vertices, so position, UV and normal match).
fn origin_of(original: &Mesh, reduced: &Mesh) -> Vec<usize> {
    let mut by_attributes: HashMap<[u32; 8], usize> = HashMap::new();
    for (i, ((p, uv), n)) in original
        .positions
        .iter()
        .zip(&original.uvs)
        .zip(&original.normals)
        .enumerate()
    {
        let key = [p[0], p[1], p[2], uv[0], uv[1], n[0], n[1], n[2]].map(f32::to_bits);
        by_attributes.entry(key).or_insert(i);
    }
    reduced
        .positions
        .iter()
        .zip(&reduced.uvs)
        .zip(&reduced.normals)
        .map(|((p, uv), n)| {
            let key = [p[0], p[1], p[2], uv[0], uv[1], n[0], n[1], n[2]].map(f32::to_bits);
            *by_attributes
                .get(&key)
                .expect("every output vertex is an input vertex with its own UV and normal")
        })
        .collect()
}

/// Barycentric weights of the point of triangle `abc` closest to `p`
/// (closest-point regions after Ericson, "Real-Time Collision Detection",
/// 5.1.5).
fn closest_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return Vec3::X;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return Vec3::Y;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return Vec3::new(1.0 - v, v, 0.0);
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return Vec3::Z;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return Vec3::new(1.0 - w, 0.0, w);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return Vec3::new(0.0, 1.0 - w, w);
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    Vec3::new(1.0 - v - w, v, w)
}

/// How far the reduced surface is from the original, measured at the
/// original vertices (brute force): distance to the nearest reduced
/// triangle, and how far the UV interpolated there is from the vertex's own.
struct Deviation {
    mean_distance: f32,
    max_distance: f32,
    median_uv_error: f32,
    p95_uv_error: f32,
}

fn deviation(original: &Mesh, reduced: &Mesh) -> Deviation {
    let mut distances = Vec::with_capacity(original.positions.len());
    let mut uv_errors = Vec::with_capacity(original.positions.len());
    for (p, uv) in original.positions.iter().zip(&original.uvs) {
        let p = Vec3::from_array(*p);
        let mut best = (f32::INFINITY, [0.0, 0.0]);
        for tri in &reduced.indices {
            let [a, b, c] = tri.map(|i| Vec3::from_array(reduced.positions[i as usize]));
            let w = closest_on_triangle(p, a, b, c);
            let d = p.distance(a * w.x + b * w.y + c * w.z);
            if d < best.0 {
                let [ua, ub, uc] = tri.map(|i| reduced.uvs[i as usize]);
                let at = |k: usize| ua[k] * w.x + ub[k] * w.y + uc[k] * w.z;
                best = (d, [at(0), at(1)]);
            }
        }
        distances.push(best.0);
        uv_errors.push(((best.1[0] - uv[0]).powi(2) + (best.1[1] - uv[1]).powi(2)).sqrt());
    }
    uv_errors.sort_by(f32::total_cmp);
    let at = |q: f32| uv_errors[((uv_errors.len() - 1) as f32 * q) as usize];
    Deviation {
        mean_distance: distances.iter().sum::<f32>() / distances.len() as f32,
        max_distance: distances.iter().copied().fold(0.0, f32::max),
        median_uv_error: at(0.5),
        p95_uv_error: at(0.95),
    }
}

/// Undirected edges used by exactly one triangle, by vertex position.
fn border_edges(mesh: &Mesh) -> HashSet<([u32; 3], [u32; 3])> {
    let mut uses: HashMap<([u32; 3], [u32; 3]), u32> = HashMap::new();
    for tri in &mesh.indices {
        for k in 0..3 {
            let a = mesh.positions[tri[k] as usize].map(f32::to_bits);
            let b = mesh.positions[tri[(k + 1) % 3] as usize].map(f32::to_bits);
            *uses.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    uses.into_iter()
        .filter(|&(_, n)| n == 1)
        .map(|(e, _)| e)
        .collect()
}

fn border_length(mesh: &Mesh) -> f32 {
    border_edges(mesh)
        .into_iter()
        .map(|(a, b)| {
            Vec3::from_array(a.map(f32::from_bits))
                .distance(Vec3::from_array(b.map(f32::from_bits)))
        })
        .sum()
}

fn border_positions(mesh: &Mesh) -> HashSet<[u32; 3]> {
    border_edges(mesh)
        .into_iter()
        .flat_map(|(a, b)| [a, b])
        .collect()
}

fn area(mesh: &Mesh) -> f32 {
    mesh.indices
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| Vec3::from_array(mesh.positions[i as usize]));
            0.5 * (b - a).cross(c - a).length()
        })
        .sum()
}

#[test]
fn sample_face_to_the_simple_model() -> TestResult {
    let face = sample_face()?;
    assert_eq!(face.triangle_count(), FACE_TRIANGLES);
    let report = simplify(&face, FACE_TARGET, &SimplifyOptions::default())?;
    let reduced = &report.mesh;
    let dev = deviation(&face, reduced);
    let (before, after) = (face.bounds(), reduced.bounds());
    let extent = before.max - before.min;
    let bounds_change = ((after.min - before.min)
        .abs()
        .max((after.max - before.max).abs()))
        / extent;
    println!(
        "face: {} -> {} triangles, {} -> {} vertices, method {}, relative error {:.5}, \
         vertex-to-surface distance mean {:.3} max {:.3} (extent {extent:?}), \
         UV error median {:.2e} p95 {:.2e}, \
         bounds change per axis {bounds_change:?}, border length {:.1} -> {:.1}",
        report.triangles_before,
        report.triangles_after,
        face.positions.len(),
        report.vertices_after,
        report.method,
        report.relative_error,
        dev.mean_distance,
        dev.max_distance,
        dev.median_uv_error,
        dev.p95_uv_error,
        border_length(&face),
        border_length(reduced),
    );

    assert_eq!(report.triangles_before, FACE_TRIANGLES);
    assert_eq!(report.triangles_after, reduced.triangle_count());
    assert_eq!(report.vertices_after, reduced.positions.len());
    assert!(
        within_count_tolerance(&report, FACE_TARGET),
        "{} triangles",
        report.triangles_after
    );
    assert_eq!(report.method, METHOD_EDGE_COLLAPSE);
    assert!(report.edge_collapse_stalled_at.is_none());
    assert_eq!(report.degenerate_triangles, 0);
    assert!(report.relative_error.is_finite() && report.relative_error >= 0.0);
    check_indices(reduced);

    for axis in 0..3 {
        assert!(
            bounds_change[axis] <= BOUNDS_TOLERANCE,
            "bounding box moved by {:.2} % of its side on axis {axis}",
            100.0 * bounds_change[axis]
        );
    }
    // Kept vertices carry their own UV and normal unchanged, so UVs stay in
    // [0, 1] wherever the scan's were.
    let origin = origin_of(&face, reduced);
    for (new, &old) in origin.iter().enumerate() {
        let (uv, was) = (reduced.uvs[new], face.uvs[old]);
        assert_eq!(uv, was);
        if was.iter().all(|c| (0.0..=1.0).contains(c)) {
            assert!(uv.iter().all(|c| (0.0..=1.0).contains(c)), "uv {uv:?}");
        }
    }
    // The locked border is the scan's own: every border position survives.
    let kept: HashSet<[u32; 3]> = reduced
        .positions
        .iter()
        .map(|p| p.map(f32::to_bits))
        .collect();
    let lost = border_positions(&face).difference(&kept).count();
    assert_eq!(lost, 0, "{lost} border vertices of the scan were removed");
    // Loose: the coarse face stays on the scan to within 1 % of its size on
    // average (Fig. 13 shows it "looks almost the same").
    let size = extent.max_element();
    assert!(
        dev.mean_distance <= 0.01 * size,
        "mean distance {}",
        dev.mean_distance
    );
    assert!(
        dev.max_distance <= 0.05 * size,
        "max distance {}",
        dev.max_distance
    );
    // The texture stays put: where the scan's vertices land on the coarse
    // surface, the interpolated UV is within UV_TOLERANCE of their own for
    // most of them (a few near seams may land on the far side).
    assert!(
        dev.median_uv_error <= UV_TOLERANCE,
        "median UV error {}",
        dev.median_uv_error
    );
    Ok(())
}

#[test]
fn recomputed_normals_are_unit_and_face_outwards_like_the_originals() -> TestResult {
    let face = sample_face()?;
    let carried = simplify(&face, FACE_TARGET, &SimplifyOptions::default())?;
    let options = SimplifyOptions {
        recompute_normals: true,
        ..SimplifyOptions::default()
    };
    let recomputed = simplify(&face, FACE_TARGET, &options)?;
    assert_eq!(carried.mesh.indices, recomputed.mesh.indices);
    assert_ne!(carried.mesh.normals, recomputed.mesh.normals);
    let mut agreeing = 0;
    for (a, b) in carried.mesh.normals.iter().zip(&recomputed.mesh.normals) {
        let (a, b) = (Vec3::from_array(*a), Vec3::from_array(*b));
        assert!((b.length() - 1.0).abs() < 1e-4);
        if a.dot(b) > 0.0 {
            agreeing += 1;
        }
    }
    let share = agreeing as f32 / carried.mesh.normals.len() as f32;
    assert!(
        share > 0.95,
        "only {:.1} % of recomputed normals agree",
        100.0 * share
    );
    Ok(())
}

#[test]
fn dense_grid_stays_planar_and_keeps_its_border() -> TestResult {
    let plane = grid(GRID_QUADS)?;
    assert_eq!(plane.triangle_count(), 2 * GRID_QUADS * GRID_QUADS);
    let report = simplify(&plane, GRID_TARGET, &SimplifyOptions::default())?;
    let reduced = &report.mesh;
    println!(
        "grid: {} -> {} triangles, {} vertices, method {}, relative error {:.2e}, \
         {} degenerate triangles",
        report.triangles_before,
        report.triangles_after,
        report.vertices_after,
        report.method,
        report.relative_error,
        report.degenerate_triangles
    );
    assert!(
        within_count_tolerance(&report, GRID_TARGET),
        "{} triangles",
        report.triangles_after
    );
    check_indices(reduced);

    // Planar and not folded: every triangle with an area faces the plane's
    // normal (a zero-area sliver has no direction of its own; the report
    // counts them).
    let up = Vec3::new(-0.3, -0.2, 1.0).normalize();
    let mut slivers = 0;
    for tri in &reduced.indices {
        let [a, b, c] = tri.map(|i| Vec3::from_array(reduced.positions[i as usize]));
        let n = (b - a).cross(c - a);
        let longest = (b - a).length().max((c - b).length()).max((a - c).length());
        if n.length() <= DEGENERATE_SINE * longest * longest {
            slivers += 1;
            continue;
        }
        assert!(
            n.normalize().dot(up) > 1.0 - 1e-5,
            "triangle {tri:?} leaves the plane"
        );
    }
    assert_eq!(slivers, report.degenerate_triangles);
    assert!(slivers < GRID_TARGET / 5, "{slivers} slivers");
    for n in &reduced.normals {
        assert!(Vec3::from_array(*n).dot(up) > 1.0 - 1e-5, "normal {n:?}");
    }
    // Border kept: every border vertex survives, the outline is as long and
    // the surface covers the same area (no hole, no overlap).
    let kept: HashSet<[u32; 3]> = reduced
        .positions
        .iter()
        .map(|p| p.map(f32::to_bits))
        .collect();
    let border = border_positions(&plane);
    assert_eq!(border.len(), 4 * GRID_QUADS);
    assert!(border.is_subset(&kept), "border vertices lost");
    let side = GRID_QUADS as f32;
    let perimeter = border_length(&plane);
    // Sides along x rise 0.3 per unit, sides along y 0.2.
    let expected = 2.0 * side * (1.09_f32.sqrt() + 1.04_f32.sqrt());
    assert!((perimeter - expected).abs() <= 1e-3 * expected);
    assert!((border_length(reduced) - perimeter).abs() <= 1e-3 * perimeter);
    assert_eq!(reduced.bounds(), plane.bounds());
    assert!((area(reduced) - area(&plane)).abs() <= 1e-3 * area(&plane));
    assert!((area(&plane) - side * side / up.z).abs() <= 1e-3 * area(&plane));
    Ok(())
}

/// The same surface with every triangle on vertices of its own, each with a
/// UV of its own: every edge is a UV seam and every vertex meets several,
/// which leaves the edge collapse no legal move.
fn split_into_facets(mesh: &Mesh) -> Result<Mesh, Box<dyn std::error::Error>> {
    let mut positions = Vec::with_capacity(3 * mesh.indices.len());
    let mut uvs = Vec::with_capacity(3 * mesh.indices.len());
    let mut indices = Vec::with_capacity(mesh.indices.len());
    let facets = mesh.indices.len() as f32;
    for (t, tri) in mesh.indices.iter().enumerate() {
        let base = positions.len() as u32;
        for (k, &i) in tri.iter().enumerate() {
            positions.push(mesh.positions[i as usize]);
            uvs.push([t as f32 / facets, k as f32 / 2.0]);
        }
        indices.push([base, base + 1, base + 2]);
    }
    Ok(Mesh::new(positions, None, Some(uvs), indices)?)
}

#[test]
fn stalled_collapse_falls_back_to_sloppy_and_says_so() -> TestResult {
    let quads = 50;
    let facets = split_into_facets(&grid(quads)?)?;
    let target = 1_000;
    let report = simplify(&facets, target, &SimplifyOptions::default())?;
    println!(
        "facets: {} -> {} triangles, method {}, collapse stalled at {:?}",
        report.triangles_before,
        report.triangles_after,
        report.method,
        report.edge_collapse_stalled_at
    );
    let stalled = report
        .edge_collapse_stalled_at
        .ok_or("the collapse did not stall")?;
    assert!(stalled > 2 * target, "stalled at {stalled}");
    assert_eq!(report.method, METHOD_SLOPPY);
    assert!(
        within_count_tolerance(&report, target),
        "{} triangles",
        report.triangles_after
    );
    check_indices(&report.mesh);
    // Border locks hold for the clustering too: the outline positions stay.
    let kept: HashSet<[u32; 3]> = report
        .mesh
        .positions
        .iter()
        .map(|p| p.map(f32::to_bits))
        .collect();
    let outline = border_positions(&grid(quads)?);
    assert!(
        outline.is_subset(&kept),
        "border vertices lost by the sloppy fallback"
    );

    let no_fallback = SimplifyOptions {
        allow_sloppy: false,
        ..SimplifyOptions::default()
    };
    let report = simplify(&facets, target, &no_fallback)?;
    assert_eq!(report.method, METHOD_EDGE_COLLAPSE);
    assert_eq!(
        report.edge_collapse_stalled_at,
        Some(report.triangles_after)
    );
    assert!(report.triangles_after > 2 * target);
    Ok(())
}

#[test]
fn sloppy_result_short_of_the_target_is_not_taken() -> TestResult {
    // With its 800 border vertices locked, the grid cannot go below 798
    // triangles (a disk with V vertices, B on the border, has 2V - B - 2),
    // whichever simplifier runs: the collapse result stays, and the report
    // says the collapse stalled.
    let plane = grid(GRID_QUADS)?;
    let report = simplify(&plane, 400, &SimplifyOptions::default())?;
    let stalled = report
        .edge_collapse_stalled_at
        .ok_or("the collapse did not stall")?;
    assert!(stalled >= 4 * GRID_QUADS - 2, "stalled at {stalled}");
    assert_eq!(report.method, METHOD_EDGE_COLLAPSE);
    check_indices(&report.mesh);

    // Unlocked, the collapse reaches the same target by itself.
    let free = SimplifyOptions {
        lock_border: false,
        ..SimplifyOptions::default()
    };
    let report = simplify(&plane, 400, &free)?;
    assert!(
        within_count_tolerance(&report, 400),
        "{} triangles",
        report.triangles_after
    );
    assert_eq!(report.method, METHOD_EDGE_COLLAPSE);
    assert!(report.edge_collapse_stalled_at.is_none());
    Ok(())
}

#[test]
fn bad_targets_and_options_are_errors_naming_the_input() -> TestResult {
    let plane = grid(4)?;
    let e = simplify(&plane, 0, &SimplifyOptions::default()).expect_err("zero target");
    assert_eq!(e.arg, "target_triangles");
    for uv_weight in [-1.0, f32::NAN, f32::INFINITY] {
        let options = SimplifyOptions {
            uv_weight,
            ..SimplifyOptions::default()
        };
        assert_eq!(
            simplify(&plane, 8, &options).expect_err("bad weight").arg,
            "uv_weight"
        );
    }
    for bound in [0.0, -0.1, f32::NAN] {
        let options = SimplifyOptions {
            max_relative_error: Some(bound),
            ..SimplifyOptions::default()
        };
        let e = simplify(&plane, 8, &options).expect_err("bad bound");
        assert_eq!(e.arg, "max_relative_error");
    }
    let mut broken = plane.clone();
    broken.indices[0][0] = 10_000;
    assert_eq!(
        simplify(&broken, 8, &SimplifyOptions::default())
            .expect_err("bad index")
            .arg,
        "indices"
    );
    let mut broken = plane.clone();
    broken.uvs.pop();
    assert_eq!(
        simplify(&broken, 8, &SimplifyOptions::default())
            .expect_err("short uvs")
            .arg,
        "uvs"
    );
    Ok(())
}

#[test]
fn target_at_or_above_the_count_returns_the_mesh_unchanged() -> TestResult {
    let plane = grid(4)?;
    for target in [plane.triangle_count(), plane.triangle_count() + 100] {
        let report = simplify(&plane, target, &SimplifyOptions::default())?;
        assert_eq!(report.method, METHOD_UNCHANGED);
        assert_eq!(report.mesh, plane);
        assert_eq!(report.triangles_after, plane.triangle_count());
        assert_eq!(report.relative_error, 0.0);
    }
    Ok(())
}

#[test]
fn error_bound_stops_the_reduction_early() -> TestResult {
    // On a curved face every collapse costs some error, so a tight bound
    // keeps far more triangles than an open one.
    let face = sample_face()?;
    let tight = SimplifyOptions {
        max_relative_error: Some(1e-4),
        allow_sloppy: false,
        ..SimplifyOptions::default()
    };
    let bounded = simplify(&face, FACE_TARGET, &tight)?;
    let open = simplify(&face, FACE_TARGET, &SimplifyOptions::default())?;
    assert!(bounded.triangles_after > 2 * open.triangles_after);
    assert!(bounded.relative_error <= 1e-4);
    Ok(())
}
