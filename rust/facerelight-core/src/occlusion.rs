//! What of the sky each point of a mesh sees: ambient occlusion and the
//! bent normal, baked into a texture in the mesh's uv space.
//!
//! An environment's low frequencies reach a frame as a spherical-harmonic
//! irradiance `E(n)` (see [`crate::env`]), which ignores the face's own
//! relief: the sides of the nose, the eye sockets and the neck under the
//! chin see less of the sky than their normals say. The classic cheap fix
//! (Landis 2002) weights `E` by the point's ambient occlusion and looks it
//! up along the *bent normal* instead of the normal:
//!
//! - the occlusion `A = (1/π) ∫ V(ω) (n·ω) dω`, the cosine-weighted share
//!   of the hemisphere above n that the mesh does not hide (1 on a convex
//!   surface);
//! - the bent normal `b̂ = ∫ V(ω) (n·ω) ω dω / |…|`, the mean open direction.
//!
//! The frame's ambient becomes `A · E(b̂)`. Both are estimated per vertex by
//! [`OCCLUSION_RAYS`] rays on a cosine-weighted spiral (no noise from one
//! vertex to the next), traced against the mesh through a bounding volume
//! hierarchy, and written as `(A b̂, A)` into a texture by rasterizing the
//! triangles in uv space, charts dilated so filtering at their edges reads
//! no empty texel. Rays leave from the vertex a little along its normal, so
//! the triangles around it do not hide it.

use glam::Vec3;

use crate::error::InputError;
use crate::mesh::Mesh;

/// Rays per vertex. The estimate's error falls as 1/√N for a random set; the
/// spiral's is lower. 128 rays resolve the occlusion to about 1 %.
pub const OCCLUSION_RAYS: u32 = 128;
/// The side of the baked texture (the occlusion is smooth: it varies over
/// the relief's scale, not the skin's).
pub const OCCLUSION_TEXTURE_SIZE: u32 = 512;
/// Texels an uv chart is grown by.
const DILATE_TEXELS: usize = 4;
/// Rays start this share of the mesh's bounding radius off the surface.
const RAY_OFFSET: f32 = 1e-3;

/// A baked occlusion texture: `width` × `height` texels of `(A b̂, A)`.
#[derive(Debug, Clone, PartialEq)]
pub struct OcclusionMap {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[f32; 4]>,
}

/// Per-vertex occlusion of `mesh`: `(A b̂, A)` for each vertex (see the
/// module's notes), from `rays` rays each.
pub fn vertex_occlusion(mesh: &Mesh, rays: u32) -> Result<Vec<[f32; 4]>, InputError> {
    if rays == 0 || rays > 4096 {
        return Err(InputError::new(
            "rays",
            format!("expected 1 to 4096 rays per vertex, got {rays}"),
        ));
    }
    mesh.validate()?;
    let bvh = Bvh::new(mesh);
    let offset = RAY_OFFSET * mesh.bounds().radius().max(f32::MIN_POSITIVE);
    let spiral = cosine_spiral(rays);
    let n = mesh.positions.len();
    let threads = std::thread::available_parallelism()
        .map_or(1, |t| t.get())
        .min(8)
        .min(n.max(1));
    let per = n.div_ceil(threads.max(1));
    let mut out = vec![[0.0_f32; 4]; n];
    std::thread::scope(|scope| {
        for (t, chunk) in out.chunks_mut(per.max(1)).enumerate() {
            let (bvh, spiral) = (&bvh, &spiral);
            scope.spawn(move || {
                for (k, o) in chunk.iter_mut().enumerate() {
                    let i = t * per + k;
                    let p = Vec3::from_array(mesh.positions[i]);
                    let normal = Vec3::from_array(mesh.normals[i]).normalize_or(Vec3::Z);
                    *o = occlusion_at(bvh, p + normal * offset, normal, spiral);
                }
            });
        }
    });
    Ok(out)
}

/// [`vertex_occlusion`] baked into a `size` × `size` texture in the mesh's
/// uv space ((0, 0) the top-left corner, v down). Texels no triangle
/// covers, beyond the charts' dilated edges, hold `(0, 0, 0, 1)`.
pub fn bake_occlusion(mesh: &Mesh, size: u32, rays: u32) -> Result<OcclusionMap, InputError> {
    if !(4..=4096).contains(&size) {
        return Err(InputError::new(
            "size",
            format!("expected a texture side of 4 to 4096 texels, got {size}"),
        ));
    }
    let per_vertex = vertex_occlusion(mesh, rays)?;
    let s = size as usize;
    let mut texels = vec![[0.0_f32; 4]; s * s];
    let mut covered = vec![false; s * s];
    for tri in &mesh.indices {
        let [a, b, c] = tri.map(|i| mesh.uvs[i as usize]);
        let [va, vb, vc] = tri.map(|i| per_vertex[i as usize]);
        let px = |uv: [f32; 2]| (uv[0] * size as f32, uv[1] * size as f32);
        let (p0, p1, p2) = (px(a), px(b), px(c));
        let area = (p1.0 - p0.0) * (p2.1 - p0.1) - (p2.0 - p0.0) * (p1.1 - p0.1);
        if area.abs() < 1e-12 {
            continue;
        }
        let lo = |a: f32, b: f32, c: f32| (a.min(b).min(c).floor().max(0.0)) as usize;
        let hi = |a: f32, b: f32, c: f32| (a.max(b).max(c).ceil().min(size as f32)) as usize;
        let (x0, x1) = (lo(p0.0, p1.0, p2.0), hi(p0.0, p1.0, p2.0));
        let (y0, y1) = (lo(p0.1, p1.1, p2.1), hi(p0.1, p1.1, p2.1));
        for y in y0..y1 {
            for x in x0..x1 {
                let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
                let w1 = ((cx - p0.0) * (p2.1 - p0.1) - (p2.0 - p0.0) * (cy - p0.1)) / area;
                let w2 = ((p1.0 - p0.0) * (cy - p0.1) - (cx - p0.0) * (p1.1 - p0.1)) / area;
                let w0 = 1.0 - w1 - w2;
                const EDGE: f32 = -1e-4;
                if w0 < EDGE || w1 < EDGE || w2 < EDGE {
                    continue;
                }
                let t = &mut texels[y * s + x];
                for k in 0..4 {
                    t[k] = w0 * va[k] + w1 * vb[k] + w2 * vc[k];
                }
                // Rounding of the weights could leave A a hair outside [0, 1].
                t[3] = t[3].clamp(0.0, 1.0);
                covered[y * s + x] = true;
            }
        }
    }
    dilate(&mut texels, &mut covered, s);
    for (t, c) in texels.iter_mut().zip(&covered) {
        if !c {
            *t = [0.0, 0.0, 0.0, 1.0];
        }
    }
    Ok(OcclusionMap {
        width: size,
        height: size,
        texels,
    })
}

/// Grows the covered texels into their empty 4-neighbours (their mean),
/// [`DILATE_TEXELS`] times.
fn dilate(texels: &mut [[f32; 4]], covered: &mut [bool], s: usize) {
    for _ in 0..DILATE_TEXELS {
        let mut grown = Vec::new();
        for y in 0..s {
            for x in 0..s {
                if covered[y * s + x] {
                    continue;
                }
                let mut sum = [0.0_f32; 4];
                let mut count = 0.0;
                let neighbours = [
                    (x > 0).then(|| y * s + x - 1),
                    (x + 1 < s).then(|| y * s + x + 1),
                    (y > 0).then(|| (y - 1) * s + x),
                    (y + 1 < s).then(|| (y + 1) * s + x),
                ];
                for j in neighbours.into_iter().flatten() {
                    if covered[j] {
                        for k in 0..4 {
                            sum[k] += texels[j][k];
                        }
                        count += 1.0;
                    }
                }
                if count > 0.0 {
                    grown.push((y * s + x, sum.map(|v| v / count)));
                }
            }
        }
        if grown.is_empty() {
            return;
        }
        for (i, t) in grown {
            texels[i] = t;
            covered[i] = true;
        }
    }
}

/// `n` directions about +z, cosine-weighted: a Fibonacci spiral on the unit
/// disc lifted onto the hemisphere (Malley's method), each point with its
/// opposite on the disc, so that the directions' mean is exactly +z.
fn cosine_spiral(n: u32) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5.0_f32.sqrt());
    let half = n.div_ceil(2);
    (0..half)
        .flat_map(|i| {
            let r = ((i as f32 + 0.5) / half as f32).sqrt();
            let phi = golden * i as f32;
            let (x, y) = (r * phi.cos(), r * phi.sin());
            let z = (1.0 - r * r).max(0.0).sqrt();
            [Vec3::new(x, y, z), Vec3::new(-x, -y, z)]
        })
        .take(n.max(1) as usize)
        .collect()
}

fn occlusion_at(bvh: &Bvh, origin: Vec3, normal: Vec3, spiral: &[Vec3]) -> [f32; 4] {
    let (t1, t2) = normal.any_orthonormal_pair();
    let mut open = 0u32;
    let mut bent = Vec3::ZERO;
    for d in spiral {
        let dir = t1 * d.x + t2 * d.y + normal * d.z;
        if !bvh.occluded(origin, dir) {
            open += 1;
            bent += dir;
        }
    }
    let a = open as f32 / spiral.len() as f32;
    let b = bent.try_normalize().unwrap_or(normal) * a;
    [b.x, b.y, b.z, a]
}

/// A bounding volume hierarchy over a mesh's triangles, for shadow rays.
struct Bvh {
    nodes: Vec<Node>,
    triangles: Vec<[Vec3; 3]>,
}

#[derive(Clone, Copy)]
struct Node {
    min: Vec3,
    max: Vec3,
    /// Leaf: the first triangle; inner node: the second child (the first
    /// follows the node).
    index: u32,
    /// Triangles of a leaf (0 for an inner node).
    count: u32,
}

const LEAF_TRIANGLES: usize = 4;

impl Bvh {
    fn new(mesh: &Mesh) -> Self {
        let mut triangles: Vec<[Vec3; 3]> = mesh
            .indices
            .iter()
            .map(|t| t.map(|i| Vec3::from_array(mesh.positions[i as usize])))
            .collect();
        let mut nodes = Vec::with_capacity(2 * triangles.len() / LEAF_TRIANGLES + 1);
        let len = triangles.len();
        build(&mut nodes, &mut triangles, 0, len);
        Bvh { nodes, triangles }
    }

    /// Whether the ray from `origin` along `dir` hits a triangle.
    fn occluded(&self, origin: Vec3, dir: Vec3) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let inv = dir.recip();
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let i = stack[top] as usize;
            let node = self.nodes[i];
            if !slab(origin, inv, node.min, node.max) {
                continue;
            }
            if node.count > 0 {
                let first = node.index as usize;
                for tri in &self.triangles[first..first + node.count as usize] {
                    if hits(origin, dir, tri) {
                        return true;
                    }
                }
            } else if top + 2 <= stack.len() {
                stack[top] = i as u32 + 1;
                stack[top + 1] = node.index;
                top += 2;
            }
        }
        false
    }
}

fn build(nodes: &mut Vec<Node>, tris: &mut [[Vec3; 3]], first: usize, len: usize) -> usize {
    let here = nodes.len();
    let part = &mut tris[first..first + len];
    let (mut min, mut max) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for t in part.iter() {
        for v in t {
            min = min.min(*v);
            max = max.max(*v);
        }
    }
    nodes.push(Node {
        min,
        max,
        index: first as u32,
        count: len as u32,
    });
    if len <= LEAF_TRIANGLES {
        return here;
    }
    let extent = max - min;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let centroid = |t: &[Vec3; 3]| (t[0][axis] + t[1][axis] + t[2][axis]) / 3.0;
    let half = len / 2;
    part.select_nth_unstable_by(half, |a, b| centroid(a).total_cmp(&centroid(b)));
    build(nodes, tris, first, half);
    let second = build(nodes, tris, first + half, len - half);
    nodes[here].index = second as u32;
    nodes[here].count = 0;
    here
}

/// Whether the ray (origin, 1/dir) meets the box at some t >= 0.
fn slab(origin: Vec3, inv: Vec3, min: Vec3, max: Vec3) -> bool {
    let t0 = (min - origin) * inv;
    let t1 = (max - origin) * inv;
    let near = t0.min(t1).max_element();
    let far = t0.max(t1).min_element();
    // NaN (a zero direction component on the box's plane) counts as a hit.
    !(near > far || far < 0.0)
}

/// Möller–Trumbore: the ray meets the triangle at some t > 0.
fn hits(origin: Vec3, dir: Vec3, [a, b, c]: &[Vec3; 3]) -> bool {
    let e1 = *b - *a;
    let e2 = *c - *a;
    let p = dir.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-12 {
        return false;
    }
    let inv = 1.0 / det;
    let s = origin - *a;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = dir.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    e2.dot(q) * inv > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(z: f32, half: f32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        (
            vec![
                [-half, -half, z],
                [half, -half, z],
                [half, half, z],
                [-half, half, z],
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn an_open_plane_sees_the_whole_sky_along_its_normal() {
        let (p, i) = quad(0.0, 1.0);
        let mesh = Mesh::new(p, None, None, i).unwrap();
        for o in vertex_occlusion(&mesh, 64).unwrap() {
            assert!((o[3] - 1.0).abs() < 1e-6);
            assert!((Vec3::new(o[0], o[1], o[2]) - Vec3::Z).length() < 1e-3);
        }
    }

    #[test]
    fn a_ceiling_hides_the_sky() {
        // A floor under a wide ceiling (facing down): almost nothing is open.
        let (mut p, mut i) = quad(0.0, 1.0);
        let (p2, _) = quad(0.5, 100.0);
        p.extend(p2);
        i.extend([[4, 6, 5], [4, 7, 6]]);
        let mesh = Mesh::new(p, None, None, i).unwrap();
        let o = vertex_occlusion(&mesh, 256).unwrap();
        assert!(o[..4].iter().all(|o| o[3] < 0.01), "{o:?}");
    }

    #[test]
    fn a_wall_beside_a_point_hides_half_its_sky_and_bends_its_normal_away() {
        // A small floor triangle at the origin facing +z, a tall wall facing
        // +x just beside it: the cosine-weighted half towards -x is hidden,
        // and the open half's mean direction is (4 / (3 pi), 0, 2/3)
        // normalised, 32.5 degrees from the normal.
        let w = 100.0;
        let p = vec![
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.0, 0.1, 0.0],
            [-0.01, -w, -w],
            [-0.01, w, -w],
            [-0.01, w, w],
            [-0.01, -w, w],
        ];
        let i = vec![[0, 1, 2], [3, 4, 5], [3, 5, 6]];
        let mesh = Mesh::new(p, None, None, i).unwrap();
        let o = vertex_occlusion(&mesh, 1024).unwrap()[0];
        assert!((o[3] - 0.5).abs() < 0.02, "{o:?}");
        let b = Vec3::new(o[0], o[1], o[2]) / o[3];
        let angle = b.angle_between(Vec3::Z).to_degrees();
        assert!((angle - 32.48).abs() < 1.0 && b.x > 0.0, "{b:?} {angle}");
    }

    #[test]
    fn baking_fills_the_uv_charts_and_their_edges() {
        let (p, i) = quad(0.0, 1.0);
        let uv = vec![[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]];
        let mesh = Mesh::new(p, None, Some(uv), i).unwrap();
        let map = bake_occlusion(&mesh, 16, 16).unwrap();
        let at = |x: usize, y: usize| map.texels[y * 16 + x];
        // Inside the chart and just outside it (dilated): open sky along +z.
        for (x, y) in [(8, 8), (4, 4), (11, 11), (2, 8)] {
            let t = at(x, y);
            assert!(
                (t[3] - 1.0).abs() < 1e-6 && (t[2] - 1.0).abs() < 1e-3,
                "{x},{y}: {t:?}"
            );
        }
        // Far from any chart: the neutral (0, 0, 0, 1).
        assert_eq!(at(15, 0), [0.0, 0.0, 0.0, 1.0]);
        assert!(bake_occlusion(&mesh, 2, 16).is_err());
        assert!(vertex_occlusion(&mesh, 0).is_err());
    }
}
