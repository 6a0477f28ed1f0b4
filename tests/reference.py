"""Independent numpy references for the renderer tests: a ray caster that
finds, for every pixel centre, the triangle point it sees, the Phong
equation of section 4 evaluated there (with the point lights' inverse-square
fall-off) or the material's other reflectance models (a GGX specular lobe,
Burley's diffuse), and shadow rays towards a light."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from facerelight import Camera, Light, Material, Mesh

# The renderer's convention: a light within this cosine of the surface's
# plane (n.l <= 1e-4, 0.006 degrees from grazing) adds nothing.
GRAZING_COSINE = 1e-4
# The microfacet terms' floor on n.v (their 1 / (4 n.v)).
MIN_N_DOT_V = 1e-4


def _dot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.sum(a * b, axis=-1, keepdims=True)


def ggx_specular(
    n: NDArray[np.float64],
    v: NDArray[np.float64],
    l_vec: NDArray[np.float64],
    roughness: float,
    f0: float,
) -> NDArray[np.float64]:
    """pi D V F n.l for unit n, v, l (..., 3): the GGX distribution D of
    width alpha = ``roughness`` at the half vector h = (l + v) / |l + v|, the
    height-correlated Smith visibility V = G / (4 n.l n.v) and Schlick's F
    of v.h. Dot products are clamped at 0, n.v at MIN_N_DOT_V."""
    alpha2 = roughness**2
    with np.errstate(divide="ignore", invalid="ignore"):
        h = l_vec + v
        h = np.nan_to_num(h / np.linalg.norm(h, axis=-1, keepdims=True))
    nl = np.clip(_dot(n, l_vec), 0.0, None)
    nv = np.maximum(_dot(n, v), MIN_N_DOT_V)
    nh = np.clip(_dot(n, h), 0.0, None)
    vh = np.clip(_dot(v, h), 0.0, None)
    d = alpha2 / (np.pi * (nh**2 * (alpha2 - 1.0) + 1.0) ** 2)
    vis = 0.5 / (
        nl * np.sqrt(nv**2 * (1.0 - alpha2) + alpha2)
        + nv * np.sqrt(nl**2 * (1.0 - alpha2) + alpha2)
    )
    f = f0 + (1.0 - f0) * (1.0 - vh) ** 5
    return np.pi * d * vis * f * nl


def burley_factor(
    n: NDArray[np.float64], v: NDArray[np.float64], l_vec: NDArray[np.float64], roughness: float
) -> NDArray[np.float64]:
    """Burley's factor on Lambert's n.l: (1 + (F_D90 - 1)(1 - n.l)^5)
    (1 + (F_D90 - 1)(1 - n.v)^5), F_D90 = 0.5 + 2 sqrt(roughness) (v.h)^2
    (``roughness`` is the GGX width alpha)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        h = l_vec + v
        h = np.nan_to_num(h / np.linalg.norm(h, axis=-1, keepdims=True))
    nl = np.clip(_dot(n, l_vec), 0.0, None)
    nv = np.maximum(_dot(n, v), MIN_N_DOT_V)
    vh = np.clip(_dot(v, h), 0.0, None)
    fd90 = 0.5 + 2.0 * np.sqrt(roughness) * vh**2
    return (1.0 + (fd90 - 1.0) * (1.0 - nl) ** 5) * (1.0 + (fd90 - 1.0) * (1.0 - nv) ** 5)


def pixel_rays(camera: Camera) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera centre (3,) and unit world ray directions (H, W, 3) through pixel centres."""
    h, w = camera.height, camera.width
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    d_cam = pix @ np.linalg.inv(camera.K).T
    d = d_cam @ camera.R  # R^T d for row vectors
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return camera.centre, d


def raycast(mesh: Mesh, camera: Camera) -> dict[str, NDArray]:
    """Nearest hit per pixel centre: position, interpolated normal, uv, triangle (-1 none)."""
    origin, dirs = pixel_rays(camera)
    h, w = camera.height, camera.width
    depth = np.full((h, w), np.inf)
    tri_id = np.full((h, w), -1, dtype=np.int64)
    bary = np.zeros((h, w, 3))
    P = mesh.positions.astype(np.float64)
    uv = camera.project(P)
    for t, (a, b, c) in enumerate(mesh.indices.astype(np.int64)):
        corners = uv[[a, b, c]]
        if np.isnan(corners).any():
            continue
        x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
        if x0 > x1 or y0 > y1:
            continue
        d = dirs[y0 : y1 + 1, x0 : x1 + 1]
        e1, e2 = P[b] - P[a], P[c] - P[a]
        pvec = np.cross(d, e2)
        det = pvec @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = origin - P[a]
            bu = (pvec @ s) * inv
            q = np.cross(s, e1)
            bv = (d @ q) * inv
            dist = (q @ e2) * inv
        inside = (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (dist > 0) & (np.abs(det) > 1e-12)
        closer = inside & (dist < depth[y0 : y1 + 1, x0 : x1 + 1])
        if not closer.any():
            continue
        sub = (slice(y0, y1 + 1), slice(x0, x1 + 1))
        depth[sub] = np.where(closer, dist, depth[sub])
        tri_id[sub] = np.where(closer, t, tri_id[sub])
        bw = np.stack([1 - bu - bv, bu, bv], axis=-1)
        bary[sub] = np.where(closer[..., None], bw, bary[sub])
    hit = tri_id >= 0
    idx = mesh.indices.astype(np.int64)[np.where(hit, tri_id, 0)]
    position = origin + dirs * np.where(hit, depth, 0.0)[..., None]
    assert mesh.normals is not None
    N = mesh.normals.astype(np.float64)
    normal = np.einsum("hwk,hwkc->hwc", bary, N[idx])
    out = {
        "hit": hit,
        "triangle": tri_id,
        "barycentric": bary,
        "position": position,
        "normal": normal,
    }
    if mesh.uvs is not None:
        out["uv"] = np.einsum("hwk,hwkc->hwc", bary, mesh.uvs.astype(np.float64)[idx])
    return out


def phong(
    position: NDArray[np.float64],
    normal: NDArray[np.float64],
    eye: NDArray[np.float64],
    lights: list[Light],
    material: Material,
    ambient: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> NDArray[np.float64]:
    """I = A_l A_m + sum over lights of A_l A_m + f (D_l D_m (l.n) + S_l S_m (r.v)^s).

    f is the fall-off (d0 / d)^2 of a point light with an attenuation distance
    d0 > 0 at distance d, else 1. A light adds its diffuse and specular terms
    only where n.l > GRAZING_COSINE. Zero-length normals (pixels that hit
    nothing) give the ambient term only. The material's ``specular_model``
    "ggx" replaces (r.v)^s by :func:`ggx_specular`; its ``diffuse_model``
    "burley" multiplies (l.n) by :func:`burley_factor`.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.nan_to_num(normal / np.linalg.norm(normal, axis=-1, keepdims=True))
        v = eye - position
        v = np.nan_to_num(v / np.linalg.norm(v, axis=-1, keepdims=True))
    am, dm, sm = (
        np.asarray(x, dtype=np.float64)
        for x in (material.ambient, material.diffuse, material.specular)
    )
    out = np.broadcast_to(np.asarray(ambient) * am, position.shape).copy()
    for light in lights:
        falloff: NDArray[np.float64] | float = 1.0
        if light.position is not None:
            l_vec = np.asarray(light.position) - position
        else:
            l_vec = np.broadcast_to(np.asarray(light.direction, dtype=np.float64), position.shape)
        distance = np.linalg.norm(l_vec, axis=-1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            l_vec = np.nan_to_num(l_vec / distance)
            if light.position is not None and light.attenuation_distance > 0.0:
                # At d = 0 the light is on the point: l = 0, nothing is added.
                falloff = np.where(distance > 0, (light.attenuation_distance / distance) ** 2, 0.0)
        ndl = np.sum(n * l_vec, axis=-1, keepdims=True)
        r = 2 * ndl * n - l_vec
        rdv = np.clip(np.sum(r * v, axis=-1, keepdims=True), 0.0, None)
        spec = np.where(rdv > 0, rdv, 0.0) ** material.shininess if material.shininess > 0 else 1.0
        if material.specular_model == "ggx":
            spec = ggx_specular(n, v, l_vec, material.roughness, material.f0)
        lit = ndl > GRAZING_COSINE
        if material.diffuse_model == "burley":
            ndl = ndl * burley_factor(n, v, l_vec, material.roughness)
        i = light.intensity
        out += np.asarray(light.ambient) * am
        out += np.where(lit, falloff * (i * dm * ndl + i * sm * spec), 0.0)
    return out


def segments_blocked(
    mesh: Mesh, origins: NDArray[np.float64], target: NDArray[np.float64], chunk: int = 64
) -> NDArray[np.bool_]:
    """For each origin (N, 3), whether the segment to `target` (3,), or to its
    own target (N, 3), crosses a triangle of `mesh` (Moller-Trumbore; hits
    within 1e-4 of either end are ignored, so a point does not block itself)."""
    tri = mesh.positions.astype(np.float64)[mesh.indices.astype(np.int64)]
    a = tri[:, 0]
    e1, e2 = tri[:, 1] - a, tri[:, 2] - a
    targets = np.broadcast_to(np.asarray(target, dtype=np.float64), origins.shape)
    blocked = np.zeros(len(origins), dtype=bool)
    for s in range(0, len(origins), chunk):
        o = origins[s : s + chunk]
        d = targets[s : s + chunk] - o
        p = np.cross(d[:, None, :], e2[None])
        det = np.einsum("rtk,tk->rt", p, e1)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        to_o = o[:, None, :] - a[None]
        u = np.einsum("rtk,rtk->rt", to_o, p) * inv
        q = np.cross(to_o, e1[None])
        v = np.einsum("rk,rtk->rt", d, q) * inv
        t = np.einsum("rtk,tk->rt", q, e2) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-4) & (t < 1 - 1e-4)
        blocked[s : s + chunk] = hit.any(axis=1)
    return blocked


def cone_directions(towards: NDArray[np.float64], size_deg: float, count: int) -> NDArray:
    """`count` unit directions (count, 3) spread evenly over the solid angle
    of the cone of half-angle `size_deg` about `towards`: the disc of a
    distant source of that angular radius, sampled on a sunflower spiral
    (equal solid angle per sample, so each carries the same share of a
    uniformly bright disc's light)."""
    axis = np.asarray(towards, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    k = np.arange(count, dtype=np.float64) + 0.5
    cos_t = 1.0 - k / count * (1.0 - np.cos(np.radians(size_deg)))
    sin_t = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    return (
        cos_t[:, None] * axis
        + (sin_t * np.cos(phi))[:, None] * e1
        + (sin_t * np.sin(phi))[:, None] * e2
    )


def area_light_visibility(
    mesh: Mesh,
    points: NDArray[np.float64],
    towards: NDArray[np.float64],
    size_deg: float,
    samples: int = 256,
) -> NDArray[np.float64]:
    """For each receiver point (N, 3), the share of a distant disc source's
    light that reaches it: the fraction of `samples` shadow rays towards
    points of the disc (:func:`cone_directions` about `towards`, angular
    radius `size_deg`) that no triangle of `mesh` blocks. The rays run past
    the mesh's bounding box; :func:`segments_blocked` ignores hits within
    1e-4 of their length of either end."""
    axis = np.asarray(towards, dtype=np.float64) / np.linalg.norm(towards)
    dirs = cone_directions(axis, size_deg, samples)
    positions = mesh.positions.astype(np.float64)
    reach = 4.0 * float(np.linalg.norm(np.ptp(positions, axis=0)))
    tri = positions[mesh.indices.astype(np.int64)]
    centroid = tri.mean(axis=1)
    bound = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    visible = np.ones(len(points))
    for i, p in enumerate(np.asarray(points, dtype=np.float64)):
        # Only triangles whose bounding sphere meets the cone can block its rays.
        to_c = centroid - p
        dist = np.linalg.norm(to_c, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            off_axis = np.arccos(np.clip(to_c @ axis / dist, -1.0, 1.0))
            spread = np.arcsin(np.clip(bound / dist, 0.0, 1.0))
        near = (dist <= bound) | (off_axis <= np.radians(size_deg) + spread)
        if not near.any():
            continue
        corners = tri[near].reshape(-1, 3)
        part = Mesh(
            corners.astype(np.float32),
            np.arange(len(corners), dtype=np.uint32).reshape(-1, 3),
            np.zeros_like(corners, dtype=np.float32),
        )
        blocked = segments_blocked(part, np.repeat(p[None], samples, axis=0), p + reach * dirs)
        visible[i] = 1.0 - blocked.mean()
    return visible


def surface_distance(
    points: NDArray[np.float64], positions: NDArray, indices: NDArray, candidates: int = 64
) -> NDArray[np.float64]:
    """Distance from each point (N, 3) to the surface of the triangles
    `indices` over `positions`: exact point-triangle distances to the
    `candidates` triangles whose centroids are nearest."""
    from scipy.spatial import cKDTree
    from trimesh.triangles import closest_point

    tri = np.asarray(positions, dtype=np.float64)[np.asarray(indices, dtype=np.int64)]
    k = min(candidates, len(tri))
    _, near = cKDTree(tri.mean(axis=1)).query(points, k=k)
    near = np.asarray(near).reshape(len(points), k)
    q = np.repeat(points, k, axis=0)
    closest = closest_point(tri[near.ravel()], q)
    return np.linalg.norm(closest - q, axis=1).reshape(len(points), k).min(axis=1)


def uv_sphere(radius: float, centre: tuple[float, float, float], rings: int, segments: int) -> Mesh:
    """A sphere mesh with exact radial normals."""
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    n = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], axis=-1).reshape(-1, 3)
    pos = np.asarray(centre) + radius * n
    faces = []
    for i in range(rings):
        for j in range(segments):
            a = i * segments + j
            b = i * segments + (j + 1) % segments
            c = (i + 1) * segments + j
            d = (i + 1) * segments + (j + 1) % segments
            faces += [[a, c, b], [b, c, d]]
    return Mesh(pos, np.asarray(faces, dtype=np.uint32), normals=n)


def grey_face(mesh: Mesh, camera: Camera, room_ambient: float = 0.0, detail_side: int = 4):
    """A relightable face of `mesh` (with uvs) seen by `camera`: a plain
    grey material (ambient and diffuse 0.5, no specular), a flat detail
    texture, the flash at the camera, the room's ambient `room_ambient`."""
    from facerelight.io.asset import RelightableFace

    centre = np.asarray(camera.centre, np.float64)
    return RelightableFace(
        mesh=mesh,
        detail=np.ones((detail_side, detail_side, 3), np.float32),
        material=Material(ambient=(0.5,) * 3, diffuse=(0.5,) * 3, specular=(0, 0, 0)),
        flash_position=centre,
        flash_direction=centre / np.linalg.norm(centre),
        flash_rgb=np.ones(3),
        ambient_rgb=np.full(3, room_ambient),
        camera=camera,
    )
