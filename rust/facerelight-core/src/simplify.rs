//! Mesh simplification for the coarse "simple" face model.
//!
//! Section 6 of the paper renders two versions of the same face: the scanner
//! mesh (24,060 triangles) and a "simple" one reduced to 1,143 triangles, and
//! notes (Fig. 13) that with 20 times fewer triangles the face "looks almost
//! the same": the acquired textures carry the detail the mesh loses. Two
//! things follow for the reduction:
//!
//! * texture coordinates must stay meaningful, since they index the detail
//!   texture: the simplifier only keeps a subset of the original vertices
//!   (each with its own UV and normal), weighs UV change in its error, and
//!   keeps UV seams (a seam vertex only moves along its seam);
//! * a face scan is an open surface whose border is the silhouette seen in
//!   most views: border vertices are locked by default so it does not shrink.
//!
//! The reduction is meshoptimizer's quadric edge collapse with attributes.
//! When that stalls well above the target (topology or locks leave no legal
//! collapse), the vertex-clustering ("sloppy") simplifier is tried instead,
//! which reaches lower counts at the cost of topology; its result is taken
//! only if it does reach the target, and the report says which one produced
//! the mesh.

use std::collections::HashMap;

use glam::Vec3;
use meshopt::{SimplifyOptions as Flags, VertexDataAdapter};

use crate::error::InputError;
use crate::mesh::Mesh;

/// The report's `method` when the edge-collapse simplifier produced the mesh.
pub const METHOD_EDGE_COLLAPSE: &str = "edge-collapse";
/// The report's `method` when the edge collapse stalled and vertex clustering
/// (meshoptimizer's sloppy simplifier) produced the mesh.
pub const METHOD_SLOPPY: &str = "sloppy";
/// The report's `method` when the mesh already had at most the target count
/// and was returned as it was.
pub const METHOD_UNCHANGED: &str = "unchanged";

/// Default weight of texture-coordinate change against position error.
/// meshoptimizer measures position error relative to the mesh extent, and a
/// face's UVs span [0, 1] over the same extent, so a weight of one makes a
/// UV shift across the whole texture cost as much as a shift of the whole
/// face: both errors are of the same scale.
pub const DEFAULT_UV_WEIGHT: f32 = 1.0;

/// How far above the target the edge collapse may stop before the sloppy
/// simplifier is tried. meshoptimizer removes about two triangles per
/// collapse and stops within a few triangles of a reachable target, so a
/// larger gap means it ran out of legal collapses.
pub const STALL_TOLERANCE: f32 = 0.05;

/// Error bound given to the edge collapse when the caller sets none: the
/// reduction is then driven by the triangle count alone.
const UNBOUNDED_COLLAPSE_ERROR: f32 = f32::MAX;

/// The sloppy simplifier takes its bound in [0, 1] relative to the mesh
/// extent, so one is "no bound" there.
const UNBOUNDED_SLOPPY_ERROR: f32 = 1.0;

/// A triangle whose doubled area is at most this fraction of its longest
/// edge squared (about the sine of its smallest angle) is counted as
/// degenerate in the report. The quadric error does not see such triangles
/// on flat parts: where locked border vertices are collinear, for one, the
/// edge collapse can leave a sliver of three of them along the border. The
/// value sits in a wide gap: such slivers measured below 2e-6 on a flat
/// grid, the thinnest triangle of the reduced sample face 6e-3.
pub const DEGENERATE_SINE: f32 = 1e-4;

/// Number of texture-coordinate channels handed to the simplifier (u, v).
const UV_CHANNELS: usize = 2;

/// Choices for [`simplify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimplifyOptions {
    /// Keep every vertex of the open border where it is, so that the face's
    /// silhouette does not shrink. Default `true`. The cost is vertex budget:
    /// a scan's border is jagged, and on the sample face its 547 border
    /// vertices are 58 % of the 938 kept at 1,150 triangles. Unlocked, border
    /// vertices may still only slide along the border, which smooths the
    /// outline's jags (its length drops by about a fifth there).
    pub lock_border: bool,
    /// Weight of texture-coordinate change against relative position error
    /// (see [`DEFAULT_UV_WEIGHT`]); zero ignores UVs except at seams, which
    /// are always kept. Must be finite and not negative.
    pub uv_weight: f32,
    /// Largest tolerated error, relative to the mesh extent (0.01 = 1 %);
    /// `None` lets the triangle count alone decide. Must be finite and
    /// positive; the sloppy fallback clamps it to 1.
    pub max_relative_error: Option<f32>,
    /// Fall back to the sloppy simplifier when the edge collapse stalls more
    /// than [`STALL_TOLERANCE`] above the target. Default `true`.
    pub allow_sloppy: bool,
    /// Recompute area-weighted vertex normals on the reduced mesh instead of
    /// carrying the original normals of the kept vertices. Default `false`:
    /// the scan's normals are the finer ones.
    pub recompute_normals: bool,
}

impl Default for SimplifyOptions {
    fn default() -> Self {
        Self {
            lock_border: true,
            uv_weight: DEFAULT_UV_WEIGHT,
            max_relative_error: None,
            allow_sloppy: true,
            recompute_normals: false,
        }
    }
}

/// What [`simplify`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SimplifyReport {
    /// The reduced mesh, with unused vertices removed and the rest ordered by
    /// first use in the index buffer.
    pub mesh: Mesh,
    pub triangles_before: usize,
    pub triangles_after: usize,
    pub vertices_after: usize,
    /// meshoptimizer's own error estimate for the produced mesh, relative to
    /// the mesh extent (0.01 = 1 % of the largest bounding-box side); it
    /// includes the weighted UV error for the edge collapse. Zero when the
    /// mesh was returned unchanged.
    pub relative_error: f32,
    /// [`METHOD_EDGE_COLLAPSE`], [`METHOD_SLOPPY`] or [`METHOD_UNCHANGED`].
    pub method: &'static str,
    /// Triangle count where the edge collapse stopped, when that is more
    /// than [`STALL_TOLERANCE`] above the target (the sloppy simplifier was
    /// then tried if allowed, whether or not its result was taken); `None`
    /// otherwise.
    pub edge_collapse_stalled_at: Option<usize>,
    /// Triangles of (near) zero area in the result, see [`DEGENERATE_SINE`].
    /// They are kept: inside the surface such a sliver seals a T-junction
    /// that dropping it would open into a crack.
    pub degenerate_triangles: usize,
}

/// Reduces `mesh` to about `target_triangles` triangles.
///
/// The output keeps a subset of the input vertices with their positions, UVs
/// and (unless [`SimplifyOptions::recompute_normals`]) normals unchanged.
///
/// A target of zero is an error. A target at or above the current count is
/// not: the mesh is returned as it is (method [`METHOD_UNCHANGED`], normals
/// recomputed only if asked), so that callers can ask for "at most N
/// triangles" without checking first.
pub fn simplify(
    mesh: &Mesh,
    target_triangles: usize,
    options: &SimplifyOptions,
) -> Result<SimplifyReport, InputError> {
    // The indices go to C code: they must be in range.
    mesh.validate()?;
    check_options(options)?;
    let before = mesh.triangle_count();
    if target_triangles == 0 {
        return Err(InputError::new(
            "target_triangles",
            format!("expected at least 1 triangle, got 0 (the mesh has {before})"),
        ));
    }
    if target_triangles >= before {
        let mut unchanged = mesh.clone();
        if options.recompute_normals {
            unchanged.normals = unchanged.vertex_normals();
        }
        return Ok(SimplifyReport {
            vertices_after: unchanged.positions.len(),
            triangles_before: before,
            triangles_after: before,
            relative_error: 0.0,
            method: METHOD_UNCHANGED,
            edge_collapse_stalled_at: None,
            degenerate_triangles: count_degenerate(&unchanged),
            mesh: unchanged,
        });
    }

    let indices: Vec<u32> = mesh.indices.iter().flatten().copied().collect();
    let positions = VertexDataAdapter::new(
        bytemuck::cast_slice(&mesh.positions),
        std::mem::size_of::<[f32; 3]>(),
        0,
    )
    .map_err(|e| InputError::new("positions", format!("not usable by the simplifier: {e}")))?;
    let collapse_bound = options
        .max_relative_error
        .unwrap_or(UNBOUNDED_COLLAPSE_ERROR);
    let reducer = Reducer {
        indices: &indices,
        positions: &positions,
        uvs: mesh.uvs.iter().flatten().copied().collect(),
        border_locks: if options.lock_border {
            border_vertices(mesh)
        } else {
            vec![false; mesh.positions.len()]
        },
        options,
        collapse_bound,
        sloppy_bound: collapse_bound.min(UNBOUNDED_SLOPPY_ERROR),
    };

    let attempt = reducer.run(target_triangles);
    let mut reduced = compact(mesh, &attempt.kept)?;
    if options.recompute_normals {
        reduced.normals = reduced.vertex_normals();
    }
    Ok(SimplifyReport {
        triangles_before: before,
        triangles_after: reduced.indices.len(),
        vertices_after: reduced.positions.len(),
        relative_error: attempt.relative_error,
        method: attempt.method,
        edge_collapse_stalled_at: attempt.stalled_at,
        degenerate_triangles: count_degenerate(&reduced),
        mesh: reduced,
    })
}

/// Everything the two simplifiers need, prepared once.
struct Reducer<'a> {
    indices: &'a [u32],
    positions: &'a VertexDataAdapter<'a>,
    /// u, v per vertex, flat.
    uvs: Vec<f32>,
    /// Open-border vertices when borders are locked, else all `false`.
    border_locks: Vec<bool>,
    options: &'a SimplifyOptions,
    collapse_bound: f32,
    sloppy_bound: f32,
}

/// One simplifier run: the kept index buffer (into the input's vertices).
struct Attempt {
    kept: Vec<u32>,
    relative_error: f32,
    method: &'static str,
    stalled_at: Option<usize>,
}

impl Reducer<'_> {
    fn run(&self, target_triangles: usize) -> Attempt {
        let target_indices = target_triangles * 3;
        let flags = if self.options.lock_border {
            Flags::LockBorder
        } else {
            Flags::None
        };
        // LockBorder does the locking for the edge collapse. meshoptimizer
        // reads a lock array whenever it is given one, so it gets a
        // full-length one with nothing locked.
        let no_locks = vec![false; self.border_locks.len()];
        let mut collapse_error = 0.0_f32;
        let collapsed = meshopt::simplify_with_attributes_and_locks(
            self.indices,
            self.positions,
            &self.uvs,
            &[self.options.uv_weight; UV_CHANNELS],
            std::mem::size_of::<[f32; UV_CHANNELS]>(),
            &no_locks,
            target_indices,
            self.collapse_bound,
            flags,
            Some(&mut collapse_error),
        );
        let collapsed_triangles = collapsed.len() / 3;
        let stall_limit = target_triangles as f32 * (1.0 + STALL_TOLERANCE);
        let stalled = collapsed_triangles as f32 > stall_limit;
        let edge_collapse = |kept| Attempt {
            kept,
            relative_error: collapse_error,
            method: METHOD_EDGE_COLLAPSE,
            stalled_at: stalled.then_some(collapsed_triangles),
        };
        if !(stalled && self.options.allow_sloppy) {
            return edge_collapse(collapsed);
        }
        let mut sloppy_error = 0.0_f32;
        let sloppy = meshopt::simplify_sloppy_with_locks(
            self.indices,
            self.positions,
            &self.border_locks,
            target_indices,
            self.sloppy_bound,
            Some(&mut sloppy_error),
        );
        // Clustering loses UV seams and topology, so its result is taken only
        // when it does reach the target; otherwise the better-shaped
        // edge-collapse result stays, and the report still says it stalled.
        let sloppy_triangles = sloppy.len() / 3;
        if sloppy_triangles > 0 && sloppy_triangles as f32 <= stall_limit {
            Attempt {
                kept: sloppy,
                relative_error: sloppy_error,
                method: METHOD_SLOPPY,
                stalled_at: Some(collapsed_triangles),
            }
        } else {
            edge_collapse(collapsed)
        }
    }
}

fn check_options(options: &SimplifyOptions) -> Result<(), InputError> {
    if !(options.uv_weight.is_finite() && options.uv_weight >= 0.0) {
        return Err(InputError::new(
            "uv_weight",
            format!("expected a finite weight >= 0, got {}", options.uv_weight),
        ));
    }
    if let Some(bound) = options.max_relative_error {
        if !(bound.is_finite() && bound > 0.0) {
            return Err(InputError::new(
                "max_relative_error",
                format!("expected a finite relative error > 0, got {bound}"),
            ));
        }
    }
    Ok(())
}

/// Marks the vertices on the open border of the surface. Vertices are welded
/// by exact position first, so that a UV seam (where the OBJ loader splits a
/// vertex in two) is not mistaken for a border; every copy of a border
/// position is marked, as the sloppy simplifier asks.
fn border_vertices(mesh: &Mesh) -> Vec<bool> {
    let mut first_at: HashMap<[u32; 3], u32> = HashMap::with_capacity(mesh.positions.len());
    let welded: Vec<u32> = mesh
        .positions
        .iter()
        .zip(0_u32..)
        .map(|(p, i)| *first_at.entry(p.map(f32::to_bits)).or_insert(i))
        .collect();
    // An edge of a closed part of the surface is used by two triangles, one
    // in each direction; a border edge by one.
    let mut edge_uses: HashMap<(u32, u32), u32> = HashMap::with_capacity(mesh.indices.len() * 3);
    for tri in &mesh.indices {
        let w = tri.map(|i| welded[i as usize]);
        for k in 0..3 {
            let (a, b) = (w[k], w[(k + 1) % 3]);
            if a != b {
                *edge_uses.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
    }
    let mut on_border_welded = vec![false; mesh.positions.len()];
    for (&(a, b), &uses) in &edge_uses {
        if uses == 1 {
            on_border_welded[a as usize] = true;
            on_border_welded[b as usize] = true;
        }
    }
    welded
        .iter()
        .map(|&w| on_border_welded[w as usize])
        .collect()
}

/// Builds the reduced mesh from the kept index buffer: vertices no triangle
/// uses are dropped, the rest renumbered in order of first use (which is
/// also the order that suits the GPU's vertex fetch).
fn compact(mesh: &Mesh, kept: &[u32]) -> Result<Mesh, InputError> {
    const UNUSED: u32 = u32::MAX;
    let mut new_index = vec![UNUSED; mesh.positions.len()];
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut uvs = Vec::new();
    let mut indices = Vec::with_capacity(kept.len() / 3);
    for tri in kept.chunks_exact(3) {
        let mut out = [0_u32; 3];
        for (slot, &old) in out.iter_mut().zip(tri) {
            let old = old as usize;
            if new_index[old] == UNUSED {
                // Fewer vertices than the input, which fits 32-bit indices.
                new_index[old] = positions.len() as u32;
                positions.push(mesh.positions[old]);
                normals.push(mesh.normals[old]);
                uvs.push(mesh.uvs[old]);
            }
            *slot = new_index[old];
        }
        indices.push(out);
    }
    if indices.is_empty() {
        return Err(InputError::new(
            "target_triangles",
            format!(
                "the simplifier removed every triangle of the {}-triangle mesh",
                mesh.triangle_count()
            ),
        ));
    }
    Mesh::new(positions, Some(normals), Some(uvs), indices)
}

/// Triangles thinner than [`DEGENERATE_SINE`].
fn count_degenerate(mesh: &Mesh) -> usize {
    mesh.indices
        .iter()
        .filter(|tri| {
            let [a, b, c] = tri.map(|i| Vec3::from_array(mesh.positions[i as usize]));
            let longest_squared = (b - a)
                .length_squared()
                .max((c - b).length_squared())
                .max((a - c).length_squared());
            (b - a).cross(c - a).length() <= DEGENERATE_SINE * longest_squared
        })
        .count()
}
