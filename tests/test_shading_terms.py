"""Per-vertex lighting and the eye highlights, value by value against the
numpy reference (tests/reference.py).

Per-vertex lighting is Gouraud shading: section 4's Phong equation, its
specular term included, evaluated at the vertices and interpolated across
each triangle. The eye highlights (section 5) are a specular hemisphere of
the cornea's radius, shininess EYE_SHININESS and specular 1, added on top of
the frame: the eye term S_l (r.v)^s of the Phong equation.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion

import facerelight as fr
from facerelight.rendering.renderer import CORNEA_RADIUS_MM, EYE_SHININESS
from reference import phong, pixel_rays, raycast, uv_sphere


def _barycentrics(mesh: fr.Mesh, triangle: np.ndarray, position: np.ndarray) -> np.ndarray:
    """(H, W, 3) barycentric coordinates of each hit position in its triangle."""
    p = mesh.positions.astype(np.float64)[mesh.indices.astype(np.int64)[triangle]]
    e1, e2, q = p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 0, :], position - p[..., 0, :]
    d11, d12, d22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    q1, q2 = (q * e1).sum(-1), (q * e2).sum(-1)
    den = d11 * d22 - d12 * d12
    with np.errstate(divide="ignore", invalid="ignore"):  # pixels that hit nothing
        u = (d22 * q1 - d12 * q2) / den
        v = (d11 * q2 - d12 * q1) / den
    return np.stack([1 - u - v, u, v], axis=-1)


def test_per_vertex_lighting_is_phong_at_the_vertices_interpolated():
    """A coarse sphere with a specular highlight: the per-vertex image is the
    reference's Phong at the vertices, interpolated with the ray caster's
    barycentrics, to half-float rounding; and it is not the per-pixel image
    (the highlight falls between vertices), which per-pixel lighting gives."""
    sphere = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=16, segments=32)
    cam = fr.Camera.look_at(eye=(0, 0, 300), target=(0, 0, 0), fov_y_deg=22, size=(128, 128))
    mat = fr.Material(
        ambient=(0.1, 0.1, 0.1), diffuse=(0.5, 0.4, 0.3), specular=(0.5, 0.5, 0.5), shininess=10.0
    )
    lights = [fr.Light(position=(150.0, 100.0, 300.0))]
    ambient = (0.2, 0.2, 0.2)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    vertex = r.render(sphere, cam, lights, mat, ambient=ambient, lighting="vertex", shadows=False)[
        ..., :3
    ]
    pixel = r.render(sphere, cam, lights, mat, ambient=ambient, lighting="pixel", shadows=False)[
        ..., :3
    ]

    rc = raycast(sphere, cam)
    hit = rc["hit"]
    at_vertices = phong(
        sphere.positions.astype(np.float64),
        sphere.normals.astype(np.float64),
        cam.centre,
        lights,
        mat,
        ambient,
    )
    tri = np.where(hit, rc["triangle"], 0)
    bary = _barycentrics(sphere, tri, rc["position"])
    gouraud = np.einsum("hwk,hwkc->hwc", bary, at_vertices[sphere.indices.astype(np.int64)[tri]])
    per_pixel = phong(rc["position"], rc["normal"], cam.centre, lights, mat, ambient)

    inner = binary_erosion(hit, iterations=2)
    assert inner.sum() > 5000
    assert np.abs(vertex - gouraud)[inner].max() < 2e-3
    assert np.abs(pixel - per_pixel)[inner].max() < 2e-3
    # The two references differ where the check has power: the highlight.
    assert np.abs(gouraud - per_pixel)[inner].max() > 0.1
    assert np.abs(vertex - per_pixel)[inner].max() > 0.1


def _cornea_reference(cam: fr.Camera, centre: np.ndarray, lights: list[fr.Light]) -> np.ndarray:
    """The eye term on an exact hemisphere (facing +z) by ray-sphere intersection."""
    origin, d = pixel_rays(cam)
    oc = origin - centre
    b = d @ oc
    disc = b * b - (oc @ oc - CORNEA_RADIUS_MM**2)
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    p = origin + d * t[..., None]
    n = (p - centre) / CORNEA_RADIUS_MM
    front = (disc > 0) & (n[..., 2] > 0)
    eye = fr.Material(
        ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=EYE_SHININESS
    )
    ref = phong(p, np.where(front[..., None], n, 0.0), origin, lights, eye)
    ref[~front] = 0.0
    return ref


def test_eye_highlight_peak_is_the_phong_eye_term():
    """A cornea seen from 40 mm at 0.02 mm a pixel, so its highlight (a few
    tenths of a mm) spans many pixels, in front of a matte card that sets the
    frame's depth range. The highlight (frame with eyes minus frame without)
    peaks on the reference's peak pixel at the reference's value — the light's
    specular intensity × (r.v)^2000 — and follows it pixel by pixel; it scales
    with the light's power."""
    centre = np.zeros(3)
    card = fr.Mesh(
        np.array([[-20, -20, -10], [20, -20, -10], [20, 20, -10], [-20, 20, -10]], np.float32),
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
    )
    cam = fr.Camera.look_at(eye=(0, 0, 40), target=(0, 0, 0), fov_y_deg=8, size=(192, 192))
    matte = fr.Material(ambient=(0, 0, 0), diffuse=(0.5, 0.5, 0.5), specular=(0, 0, 0))
    r = fr.Renderer(size=cam.size, target="rgba16f")
    eyes = r.upload_eyes(centre[None], (0.0, 0.0, 1.0), radius=CORNEA_RADIUS_MM)
    peaks = {}
    for position, power in [
        ((30.0, 20.0, 100.0), 1.0),
        ((30.0, 20.0, 100.0), 0.4),
        ((-50, 10, 80), 0.7),
    ]:
        lights = [fr.Light(position=position, power=power, color=(1.0, 0.8, 0.6))]
        with_eyes = r.render(card, cam, lights, matte, eyes=eyes, shadows=False)
        assert r.last_plan["eyes"]
        term = (with_eyes - r.render(card, cam, lights, matte, shadows=False))[..., :3]
        ref = _cornea_reference(cam, centre, lights)
        peak = np.unravel_index(np.argmax(ref[..., 0]), ref.shape[:2])
        assert np.unravel_index(np.argmax(term[..., 0]), ref.shape[:2]) == peak
        # The peak is the light's specular colour (r.v within 1e-5 of 1 at the pixel) ...
        np.testing.assert_allclose(ref[peak], power * np.array([1.0, 0.8, 0.6]), rtol=0.03)
        # ... and the engine's peak is the reference's, to half-float rounding and facets.
        np.testing.assert_allclose(term[peak], ref[peak], rtol=0.015)
        spot = ref[..., 0] > 0.05 * ref[..., 0].max()
        assert spot.sum() > 100
        assert np.abs(term - ref)[spot].max() < 0.05 * power
        assert np.abs(term)[ref[..., 0] < 1e-3 * power].max() < 0.03 * power
        assert abs(term[..., 0].sum() / ref[..., 0].sum() - 1.0) < 0.02
        peaks[position, power] = term[peak]
    np.testing.assert_allclose(
        peaks[(30.0, 20.0, 100.0), 0.4], 0.4 * peaks[(30.0, 20.0, 100.0), 1.0], rtol=0.01
    )
