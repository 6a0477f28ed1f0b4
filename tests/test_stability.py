"""Numerical stability: extreme inputs give finite results or a clear InputError.

Relation (3) over the whole range of zeta, renders at extreme shininess and
light placements, the precision cost of the doubling passes (section 5), the
detail texture where the shaded face goes to 0 (footnote 1), mirror balls at
the limits of the probe analysis (section 4.1), degenerate and huge meshes,
and property-based checks of the Python numerics.
"""

from __future__ import annotations

import functools
import json
import math
import resource
import warnings
from typing import Any

import colour
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

import facerelight as fr
from facerelight.acquisition.fit import phong_flash
from facerelight.acquisition.pipeline import AcquireOptions, Acquisition, acquire
from facerelight.acquisition.probe import ProbeAnalysis, ProbeWarning, analyse_probe
from facerelight.acquisition.shininess import (
    ZETA_PHYSICAL_LIMIT,
    ZETA_SQRT_LIMIT,
    inflection_residual,
    shininess_from_zeta,
)
from facerelight.colour import linear_to_luv, linear_to_srgb, srgb_to_linear
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.errors import InputError
from facerelight.io.images import read_linear, read_mask
from facerelight.rendering.relight import flash_light, relight
from facerelight.rendering.renderer import MAX_DOUBLING_PASSES
from reference import phong, raycast

CAP = sample_capture_dir()
FACE = sample_face_dir()

TARGETS = ("rgba8", "rgba16f")
SIZE = (64, 64)
ONE_CODE = 1.0 / 255.0
# Half floats carry 11 significant bits: values up to about 2 are within this.
HALF_TOLERANCE = 2e-3
_HALF_MAX = float(np.finfo(np.float16).max)


def _tolerance(target: str) -> float:
    """What two renders of the same shading may differ by on `target`."""
    return ONE_CODE + 1e-6 if target == "rgba8" else HALF_TOLERANCE


@functools.cache
def _renderer(target: str, size: tuple[int, int] = SIZE) -> fr.Renderer:
    return fr.Renderer(size=size, target=target)


# --- Relation (3) ----------------------------------------------------------------------------

# zeta from 1e-6 to 1 - 1e-6: log-spaced at the small end (s ~ 1 / (4 zeta^2)), dense
# around the series switch (1e-4), both domain limits, and the region beyond the limit of
# the square root, where its argument is negative.
_ZETAS = np.unique(
    np.concatenate(
        [
            np.geomspace(1e-6, 0.05, 160),
            np.linspace(0.05, 1.0 - 1e-6, 400),
            1e-4 * (1.0 + np.linspace(-1e-3, 1e-3, 21)),
            ZETA_PHYSICAL_LIMIT + np.array([-1e-9, -1e-12, 0.0, 1e-12, 1e-9]),
            ZETA_SQRT_LIMIT + np.array([-1e-6, -1e-9, -1e-12, 0.0, 1e-12, 1e-9, 1e-6]),
            [0.81, 0.9, 0.99, 1.0 - 1e-6],
        ]
    )
)


def _quadratic_residual(zeta: float, s: float) -> float:
    """The quadratic in s behind relation (3), relative to the size of its terms."""
    u = zeta * zeta
    terms = (
        16.0 * u * (1.0 - u) ** 2 * s * s,
        -4.0 * (1.0 - u) * (1.0 + 2.0 * u - 4.0 * u * u) * s,
        (1.0 + u) * (1.0 - 2.0 * u) ** 2,
    )
    return abs(sum(terms)) / sum(abs(t) for t in terms)


@pytest.mark.parametrize("physical", [True, False])
def test_relation_3_is_finite_and_monotone_or_refused(physical: bool) -> None:
    upper = ZETA_PHYSICAL_LIMIT if physical else ZETA_SQRT_LIMIT
    accepted: list[tuple[float, float]] = []
    for z in _ZETAS:
        zeta = float(z)
        if zeta <= upper:
            s = shininess_from_zeta(zeta, physical=physical)
            assert math.isfinite(s) and s > 0.0, (zeta, s)
            assert _quadratic_residual(zeta, s) < 1e-9, (zeta, s)
            accepted.append((zeta, s))
        else:
            with pytest.raises(InputError, match=r"zeta: expected .* found"):
                shininess_from_zeta(zeta, physical=physical)
    zetas, s = np.array(accepted).T
    assert zetas.max() == pytest.approx(upper, abs=1e-12)
    # Strictly decreasing: a wider highlight means a smaller exponent.
    assert np.all(np.diff(s) < 0.0), zetas[1:][np.diff(s) >= 0.0]
    # The ends: s ~ 1 / (4 zeta^2) at small zeta; 1 at 45 deg; ~0.337 at the sqrt limit.
    assert s[0] == pytest.approx(0.25 / 1e-12, rel=1e-9)
    assert shininess_from_zeta(ZETA_PHYSICAL_LIMIT, physical=physical) == pytest.approx(1.0)
    if not physical:
        assert s[-1] == pytest.approx(0.337, abs=1e-3)


def test_relation_3_is_an_inflection_of_relation_2() -> None:
    """Relation (3) puts the fastest change of rho(alpha) (rho'' = 0) at alpha = asin(zeta)."""
    for zeta in np.geomspace(1e-3, ZETA_PHYSICAL_LIMIT * (1.0 - 1e-9), 50):
        s = shininess_from_zeta(float(zeta))
        alpha = math.asin(float(zeta))
        # The residual is 1 - 4 s at alpha = 0: compare with that scale.
        assert abs(inflection_residual(alpha, s)) < 1e-7 * (4.0 * s + 1.0), zeta


@pytest.mark.parametrize("bad", [0.0, -1e-6, math.nan, math.inf, -math.inf, 1.0, 1.5])
def test_relation_3_refuses_values_outside_any_domain(bad: float) -> None:
    for physical in (True, False):
        with pytest.raises(InputError, match="zeta"):
            shininess_from_zeta(bad, physical=physical)


@settings(max_examples=300, deadline=None)
@given(
    a=st.floats(1e-6, 1.0 - 1e-6),
    b=st.floats(1e-6, 1.0 - 1e-6),
    physical=st.booleans(),
)
def test_relation_3_property(a: float, b: float, physical: bool) -> None:
    upper = ZETA_PHYSICAL_LIMIT if physical else ZETA_SQRT_LIMIT
    lo, hi = min(a, b), max(a, b)
    results: list[float | None] = []
    for z in (lo, hi):
        if z > upper:
            with pytest.raises(InputError):
                shininess_from_zeta(z, physical=physical)
            results.append(None)
        else:
            s = shininess_from_zeta(z, physical=physical)
            assert math.isfinite(s) and s > 0.0
            results.append(s)
    s_lo, s_hi = results
    if s_lo is not None and s_hi is not None:
        assert s_lo >= s_hi
        if hi > lo * (1.0 + 1e-9):
            assert s_lo > s_hi


# --- Renders at the edges of the lighting model ----------------------------------------------

# A 200 mm square in the plane z = 0 (normal +z) as a 3x3 vertex grid, so that it has a
# centre vertex, seen obliquely from the +x side.
_GRID = np.linspace(-100.0, 100.0, 3)
_QUAD_POSITIONS = np.stack([np.tile(_GRID, 3), np.repeat(_GRID, 3), np.zeros(9)], axis=1).astype(
    np.float64
)
_QUAD_INDICES = np.array(
    [[a, a + 1, a + 4] for a in (0, 1, 3, 4)] + [[a, a + 4, a + 3] for a in (0, 1, 3, 4)]
)
_EYE = (250.0, 40.0, 250.0)
# Towards the light: on the camera's side, low over the plane, so that the mirror
# direction r = 2 (n.l) n - l points away from the viewer everywhere (r.v < 0).
_AWAY_FROM_VIEWER = (0.95, 0.05, 0.1)
SHININESS = (0.0, 1e-3, 1.0, 1e3, 1e6)


@functools.cache
def _quad() -> fr.Mesh:
    return fr.Mesh(_QUAD_POSITIONS.astype(np.float32), _QUAD_INDICES)


@functools.cache
def _quad_camera() -> fr.Camera:
    return fr.Camera.look_at(eye=_EYE, target=(0.0, 0.0, 0.0), fov_y_deg=35.0, size=SIZE)


def _light_cases() -> dict[str, list[fr.Light]]:
    att = 100.0
    cases = {
        # n.l = 0 exactly: light perpendicular to the normal.
        "grazing": [fr.Light(direction=(1.0, 0.0, 0.0))],
        "grazing_point": [fr.Light(position=(1e4, 0.0, 0.0))],
        # 1e-6 either side of it.
        "grazing_above_1e-6": [fr.Light(direction=(1.0, 0.0, 1e-6))],
        "grazing_below_1e-6": [fr.Light(direction=(1.0, 0.0, -1e-6))],
        "grazing_point_above_1e-6": [fr.Light(position=(1e4, 0.0, 1e-6 * 1e4))],
        "behind_surface": [fr.Light(direction=(0.0, 0.0, -1.0))],
        "behind_reflection": [fr.Light(direction=_AWAY_FROM_VIEWER)],
        # The light exactly on a vertex: the vector to it is 0 there.
        "at_centre_vertex": [fr.Light(position=(0.0, 0.0, 0.0))],
        "at_centre_vertex_falloff": [fr.Light(position=(0.0, 0.0, 0.0), attenuation_distance=att)],
        "at_corner_vertex_falloff": [
            fr.Light(position=(-100.0, -100.0, 0.0), attenuation_distance=att)
        ],
        "1e-6_above_vertex_falloff": [
            fr.Light(position=(0.0, 0.0, 1e-6), attenuation_distance=att)
        ],
        "zero_power": [
            fr.Light(position=(50.0, 50.0, 100.0), power=0.0),
            fr.Light(direction=(0.0, 0.0, 1.0), power=0.0),
            fr.Light(position=(0.0, 0.0, 0.0), power=0.0, attenuation_distance=att),
        ],
    }
    every = [light for lights in cases.values() for light in lights]
    cases["eight_at_once"] = every[: fr.MAX_LIGHTS]
    # Lit, and at the edges: 1.15 degrees above grazing (n.l = 0.02, light
    # of 10 so that it shows), directional and from a distant point light;
    # a near point light whose fall-off (d0 / d)^2 runs from 1.8 to 0.35
    # over the square, with its highlight on it.
    cases["near_grazing_lit"] = [fr.Light(direction=(1.0, 0.0, 0.02), power=10.0)]
    cases["near_grazing_point_lit"] = [
        fr.Light(position=(1e4, 0.0, 200.0), power=10.0, attenuation_distance=1e4)
    ]
    cases["near_point_falloff"] = [
        fr.Light(position=(80.0, 40.0, 200.0), attenuation_distance=200.0)
    ]
    return cases


# Where neither the diffuse nor the specular term may add anything to the ambient.
_UNLIT = ("grazing", "grazing_point", "grazing_below_1e-6", "behind_surface", "zero_power")
_MATERIAL_AMBIENT = 0.2
_SCENE_AMBIENT = (0.1, 0.1, 0.1)


def _material(shininess: float, specular: float = 1.0) -> fr.Material:
    return fr.Material(
        ambient=(_MATERIAL_AMBIENT,) * 3,
        diffuse=(0.5, 0.5, 0.5),
        specular=(specular,) * 3,
        shininess=shininess,
    )


_MODES = (("pixel", False), ("vertex", False), ("pixel", True))


def test_behind_reflection_case_has_negative_r_dot_v() -> None:
    """The r.v < 0 scene is what it says: negative at every vertex, hence everywhere."""
    l_dir = np.asarray(_AWAY_FROM_VIEWER) / np.linalg.norm(_AWAY_FROM_VIEWER)
    r = 2.0 * l_dir[2] * np.array([0.0, 0.0, 1.0]) - l_dir
    v = _quad_camera().centre - _QUAD_POSITIONS
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    assert np.all(v @ r < -0.05)
    assert l_dir[2] > 0.0  # but the light is above the surface: n.l > 0


@functools.cache
def _quad_rays() -> dict[str, NDArray]:
    return raycast(_quad(), _quad_camera())


def _reference_render(lights: list[fr.Light], material: fr.Material, lighting: str) -> NDArray:
    """The numpy reference of a render of the square: Phong per pixel centre,
    or per vertex interpolated over the triangles (Gouraud)."""
    ref, eye = _quad_rays(), _quad_camera().centre
    if lighting == "pixel":
        return phong(ref["position"], ref["normal"], eye, lights, material, _SCENE_AMBIENT)
    mesh = _quad()
    at_vertices = phong(
        mesh.positions.astype(np.float64),
        np.asarray(mesh.normals, dtype=np.float64),
        eye,
        lights,
        material,
        _SCENE_AMBIENT,
    )
    corners = mesh.indices.astype(np.int64)[np.maximum(ref["triangle"], 0)]
    return np.einsum("hwk,hwkc->hwc", ref["barycentric"], at_vertices[corners])


@pytest.mark.parametrize("shininess", SHININESS)
@pytest.mark.parametrize("target", TARGETS)
def test_extreme_lights_render_finite_images(target: str, shininess: float) -> None:
    """Every case, lit or not, in every mode, gives the reference's image
    (no occluder: shadows change nothing), and where no light reaches, the
    ambient image."""
    from scipy.ndimage import binary_erosion

    r = _renderer(target)
    mesh, cam = _quad(), _quad_camera()
    material = _material(shininess)
    ambient_only = r.render(mesh, cam, [], material, ambient=_SCENE_AMBIENT, shadows=False)
    covered = ambient_only[..., 3] > 0.5
    assert covered.sum() > 0.3 * covered.size
    # Away from the square's edges, where the ray caster and the rasterizer
    # may disagree on coverage.
    inside = binary_erosion(covered & _quad_rays()["hit"], iterations=1)
    tol = _tolerance(target)
    lit_cases = 0
    for name, lights in _light_cases().items():
        for lighting, shadows in _MODES:
            img = r.render(
                mesh,
                cam,
                lights,
                material,
                ambient=_SCENE_AMBIENT,
                lighting=lighting,
                shadows=shadows,
                pcf_radius=0,
            )
            where = f"{name}, {lighting} lighting, shadows={shadows}"
            assert np.all(np.isfinite(img)), f"NaN or Inf with {where}"
            assert img.min() >= 0.0, where
            if target == "rgba8":
                assert img.max() <= 1.0, where
            np.testing.assert_array_equal(img[..., 3] > 0.5, covered, err_msg=where)
            if name in _UNLIT:
                err = float(np.abs(img - ambient_only)[covered].max())
                assert err <= tol, f"{where}: light added {err} where none reaches"
            want = _reference_render(lights, material, lighting)[inside]
            got = img[..., :3][inside]
            if target == "rgba8":
                n = r.last_plan["doubling_passes"]
                want = np.minimum(want, 1.0)
                bound = 0.5 * 2.0**n * ONE_CODE + 1e-4 + 1e-4 * want
            else:
                # A light on a vertex lights it past the half floats' range.
                want = np.minimum(want, _HALF_MAX)
                with np.errstate(over="ignore"):  # the spacing past the largest is inf
                    spacing = np.spacing(want.astype(np.float16)).astype(np.float64)
                bound = spacing + 1e-4 + 1e-4 * want
            err = np.abs(got - want) - bound
            assert err.max() <= 0.0, f"{where}: {float(err.max())} off the reference"
            lit_cases += bool(np.abs(want - ambient_only[..., :3][inside]).max() > 0.05)
    # The lit cases do light the square.
    assert lit_cases >= 3 * len(_MODES), lit_cases


@pytest.mark.parametrize(
    "shininess",
    [
        1e-3,
        1.0,
        1e3,
        1e6,
    ],
)
@pytest.mark.parametrize("target", TARGETS)
def test_no_specular_where_the_reflection_points_away(target: str, shininess: float) -> None:
    """max(r.v, 0)^s is 0 for r.v < 0 and any s > 0 (fit.phong_flash agrees)."""
    r = _renderer(target)
    mesh, cam = _quad(), _quad_camera()
    tol = _tolerance(target)
    for name in ("behind_reflection", "grazing_above_1e-6"):
        lights = _light_cases()[name]
        for lighting, shadows in _MODES:
            kw: dict[str, Any] = dict(
                ambient=_SCENE_AMBIENT, lighting=lighting, shadows=shadows, pcf_radius=0
            )
            shiny = r.render(mesh, cam, lights, _material(shininess), **kw)
            matte = r.render(mesh, cam, lights, _material(shininess, specular=0.0), **kw)
            err = float(np.abs(shiny - matte).max())
            assert err <= tol, f"{name}, {lighting}: specular {err} behind the reflection"


def test_phong_flash_has_no_specular_behind_the_reflection() -> None:
    """The numpy model of the fit: the same scene as above gives exactly no specular."""
    l_dir = np.asarray(_AWAY_FROM_VIEWER) / np.linalg.norm(_AWAY_FROM_VIEWER)
    normals = np.tile([0.0, 0.0, 1.0], (len(_QUAD_POSITIONS), 1))
    args = (normals, _QUAD_POSITIONS, _quad_camera().centre, 1e6 * l_dir, (1.0,) * 3)
    for s in SHININESS[1:]:
        shiny = phong_flash(*args, (0.0,) * 3, (0.5,) * 3, 1.0, s)
        matte = phong_flash(*args, (0.0,) * 3, (0.5,) * 3, 0.0, s)
        np.testing.assert_allclose(shiny, matte, atol=1e-12)


# --- Doubling passes: the bits lost on an 8-bit target (section 5) -----------------------------

_DOUBLING_SIZE = (64, 64)
# Final values span [0, 1.25]: the part above 1 clamps on both targets.
_DETAIL_TOP = 1.25


@functools.cache
def _facing_quad() -> tuple[fr.Mesh, fr.Camera]:
    """A square filling the view, facing the camera, uvs over the whole texture."""
    p = np.array([[-60, -60, 0], [60, -60, 0], [60, 60, 0], [-60, 60, 0]], dtype=np.float32)
    uvs = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], dtype=np.float32)
    mesh = fr.Mesh(p, np.array([[0, 1, 2], [0, 2, 3]]), uvs=uvs)
    cam = fr.Camera.look_at(
        eye=(0.0, 0.0, 100.0), target=(0.0, 0.0, 0.0), fov_y_deg=50.0, size=_DOUBLING_SIZE
    )
    return mesh, cam


def _ramp_detail(scale: float) -> NDArray[np.float32]:
    h, w = 32, 32
    x = (np.arange(w) + 0.5) / w
    y = (np.arange(h) + 0.5) / h
    d = np.empty((h, w, 3), dtype=np.float64)
    d[..., 0] = _DETAIL_TOP * x[None, :]
    d[..., 1] = _DETAIL_TOP * y[:, None]
    d[..., 2] = _DETAIL_TOP * (1.0 - x[None, :]) * y[:, None]
    return (d * scale).astype(np.float32)


def _doubling_pair(
    n: int | None, light_power: float, detail_scale: float
) -> tuple[NDArray[np.float32], NDArray[np.float32], int]:
    """(8-bit image with n passes, float image clamped to [0, 1], passes used)."""
    mesh, cam = _facing_quad()
    lights = [fr.Light(direction=(0.0, 0.0, 1.0), power=light_power)]
    material = fr.Material(ambient=(0.0,) * 3, diffuse=(1.0,) * 3, specular=(0.0,) * 3)
    detail = _ramp_detail(detail_scale)
    r8 = _renderer("rgba8", _DOUBLING_SIZE)
    r16 = _renderer("rgba16f", _DOUBLING_SIZE)
    img8 = r8.render(mesh, cam, lights, material, detail=detail, doubling_passes=n, shadows=False)
    used = int(r8.last_plan["doubling_passes"])
    exact = r16.render(mesh, cam, lights, material, detail=detail, doubling_passes=0, shadows=False)
    assert np.all(np.isfinite(img8)) and np.all(np.isfinite(exact))
    assert np.all(exact[..., 3] > 0.5)
    return img8[..., :3], np.clip(exact[..., :3], 0.0, 1.0), used


def test_doubling_passes_cost_one_bit_each() -> None:
    """Multipliers up to 2^n (in the light or in the detail texture) with n passes: the
    8-bit image equals the float one within half a step of 2^n / 255."""
    max_err: list[float] = []
    for n in range(MAX_DOUBLING_PASSES + 1):
        step = 2.0**n * ONE_CODE
        worst = 0.0
        # The large factor in the light (2^n), then in the detail texture (2^n).
        for power, scale in ((2.0**n, 2.0**-n), (2.0**-n, 2.0**n)):
            got, exact, used = _doubling_pair(n, power, scale)
            assert used == n
            err = np.abs(got - exact)
            bound = half_step_bound(exact, step)
            assert np.all(err <= bound), f"n = {n}: {float((err - bound).max())} over the bound"
            # Truncating instead of rounding would not pass.
            truncated = np.floor(exact / step + 1e-6) * step
            assert np.any(np.abs(truncated - exact) > bound), n
            worst = max(worst, float(err.max()))
            # Below the final clamp every value is a whole number of steps.
            below = got < 1.0
            steps = got[below] / step
            assert np.abs(steps - np.round(steps)).max() < 1e-3
        max_err.append(worst)
    print("doubling passes n, max |8-bit - float|, half a step 2^n/255/2:")
    for n, e in enumerate(max_err):
        print(f"  n={n}: {e:.5f}  (half a step {0.5 * 2**n * ONE_CODE:.5f})")
    # Each pass loses a bit: at every n the error reaches nearly half a step
    # of 2^n / 255 (measured 0.4995 to 0.60 of a step), so it grows as 2^n.
    for n in range(MAX_DOUBLING_PASSES + 1):
        assert max_err[n] >= 0.45 * 2**n * ONE_CODE, (n, max_err[n])


def half_step_bound(exact: NDArray[np.floating], step: float) -> NDArray[np.float64]:
    """Half a step of the 8-bit image, plus the float image's own rounding: one
    half-float spacing at its value (lavapipe's half-float writes are within
    a spacing, not always half of one)."""
    e = np.asarray(exact, dtype=np.float64)
    return 0.5 * step + np.spacing(np.abs(e).astype(np.float16)).astype(np.float64) + 1e-7


@pytest.mark.parametrize("k", [0, 3, 8])
def test_planned_passes_keep_the_same_bound(k: int) -> None:
    """With the passes left to the planner, detail multipliers of 2^k still fit."""
    got, exact, used = _doubling_pair(None, 1.0, 2.0**k / _DETAIL_TOP)
    assert used <= MAX_DOUBLING_PASSES
    assert np.all(np.abs(got - exact) <= half_step_bound(exact, 2.0**used * ONE_CODE))


# --- The detail texture where the shaded face goes to 0 (footnote 1) ---------------------------


def _acquire_map(photo: Any = None) -> Acquisition:
    return acquire(
        mesh=FACE / "james.obj",
        photo=CAP / "flash.png" if photo is None else photo,
        camera=CAP / "camera.json",
        probe=CAP / "probe.png",
        mask=CAP / "skin_mask.png",
        landmarks=FACE / "james.ljson",
        options=AcquireOptions(detail_reference="map"),
    )


# The detail texture is clipped at this percentile of the face's texels, times 1.25.
_CLIP_PERCENTILE = 99.9
_CLIP_MARGIN = 1.25


def _check_detail(a: Acquisition) -> NDArray[np.float32]:
    d = a.face.detail
    assert d.dtype == np.float32 and d.shape == a.photo.shape
    assert np.all(np.isfinite(d)) and d.min() >= 0.0
    cap = _CLIP_MARGIN * float(np.percentile(d[a.coverage], _CLIP_PERCENTILE))
    assert float(d.max()) <= cap * (1.0 + 1e-6)
    return d


@pytest.fixture(scope="module")
def map_acquisition() -> Acquisition:
    return _acquire_map()


@pytest.fixture(scope="module")
def dark_acquisition() -> Acquisition:
    """The capture with the skin under the chin (normals over 35 deg down) black: there the
    reflectance map, hence the shaded face, is 0, while the neck and the hair next to it
    (not skin) keep their light."""
    cam = fr.Camera.load(CAP / "camera.json")
    mesh = fr.Mesh.load(FACE / "james.obj")
    photo = read_linear(CAP / "flash.png", "photo")
    skin = read_mask(CAP / "skin_mask.png")
    g = _renderer("rgba8", cam.size).gbuffer(mesh, cam)
    up = -(g.normal @ cam.R.T.astype(np.float32))[..., 1]
    photo[g.coverage & skin & (up < -math.sin(math.radians(35.0)))] = 0.0
    return _acquire_map(photo)


def test_map_detail_is_finite_and_clipped(map_acquisition: Acquisition) -> None:
    d = _check_detail(map_acquisition)
    assert float(d.max()) <= 2.0**MAX_DOUBLING_PASSES
    img = relight(map_acquisition.face, [flash_light(map_acquisition.face)])
    assert np.all(np.isfinite(img))


def test_map_detail_where_the_shaded_face_is_zero(dark_acquisition: Acquisition) -> None:
    a = dark_acquisition
    zero = a.coverage & (a.shaded.max(axis=2) < 1e-4)
    # The case is exercised: shaded is 0 on part of the face, and photo / 1e-4 there is
    # far above anything the clip lets through.
    assert zero.sum() > 100
    raw = a.photo / np.maximum(a.shaded, 1e-4)
    d = _check_detail(a)
    assert float(raw[a.coverage].max()) > float(d.max())
    img = relight(a.face, [flash_light(a.face)])
    assert np.all(np.isfinite(img))


def test_map_detail_stays_renderable_where_the_shaded_face_is_zero(
    dark_acquisition: Acquisition,
) -> None:
    assert float(dark_acquisition.face.detail.max()) <= 2.0**MAX_DOUBLING_PASSES


# --- Mirror balls at the limits of the probe analysis (section 4.1) ----------------------------

_FLASH = np.array([1.0, 0.9, 0.75])
_PROBE_AMBIENT = np.array([0.02, 0.025, 0.03])
_BACKGROUND = np.array([0.05, 0.045, 0.04])
_REFLECTANCE = 0.9
_PROBE_SIZE = 160
_PROBE_RADIUS = 60.0


def _towards(angle_deg: float, azimuth_deg: float) -> NDArray[np.float64]:
    """Camera-frame direction `angle_deg` away from the direction back to the camera."""
    a, b = math.radians(angle_deg), math.radians(azimuth_deg)
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), -math.cos(a)])


def _mirror_ball(
    light: NDArray[np.float64],
    cap_deg: float = 5.0,
    halo: float = 0.8,
    supersample: int = 2,
    noise_codes: float = 0.5,
    seed: int = 0,
) -> NDArray[np.float32]:
    """An orthographic mirror ball under a disc light (clipping) with an optional Gaussian
    halo, through an 8-bit sRGB file with some sensor noise."""
    centre = (_PROBE_SIZE - 1) / 2.0 + 3.3
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    vv, uu = np.mgrid[0:_PROBE_SIZE, 0:_PROBE_SIZE].astype(np.float64)
    acc = np.zeros((_PROBE_SIZE, _PROBE_SIZE, 3))
    for oy in offsets:
        for ox in offsets:
            x = (uu + ox - centre) / _PROBE_RADIUS
            y = (vv + oy - centre) / _PROBE_RADIUS
            rr = x * x + y * y
            n = np.stack([x, y, -np.sqrt(np.clip(1.0 - rr, 0.0, 1.0))], axis=-1)
            # View along +z: r = d - 2 (d.n) n with d = (0, 0, 1).
            reflected = -2.0 * n[..., 2:3] * n
            reflected[..., 2] += 1.0
            g = np.degrees(np.arccos(np.clip(reflected @ light, -1.0, 1.0)))
            lobe = 4.0 * (g < cap_deg) + halo * np.exp(-((g / 9.0) ** 2))
            radiance = _PROBE_AMBIENT + lobe[..., None] * _FLASH
            acc += np.where((rr < 1.0)[..., None], _REFLECTANCE * radiance, _BACKGROUND)
    enc = linear_to_srgb((acc / supersample**2).astype(np.float32)).astype(np.float64)
    enc += np.random.default_rng(seed).normal(0.0, noise_codes / 255.0, enc.shape)
    return srgb_to_linear(np.clip(np.round(enc * 255.0), 0.0, 255.0) / 255.0)


def _analyse(img: NDArray[np.float32]) -> tuple[ProbeAnalysis | None, list[str], str]:
    """The analysis (None on InputError), the warnings issued, the error message."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            a = analyse_probe(img)
        except InputError as e:
            assert str(e).startswith("probe"), str(e)
            return None, [], str(e)
    for w in caught:
        assert issubclass(w.category, ProbeWarning), w
    messages = [str(w.message) for w in caught]
    assert tuple(messages) == a.warnings
    _check_analysis(a, messages)
    return a, messages, ""


def _check_analysis(a: ProbeAnalysis, messages: list[str]) -> None:
    d = np.asarray(a.direction_cam)
    assert np.all(np.isfinite(d)) and abs(float(np.linalg.norm(d)) - 1.0) < 1e-9
    assert np.all(np.isfinite(a.highlight_normal_cam))
    assert math.isfinite(a.light_angle_deg) and 0.0 <= a.light_angle_deg <= 180.0
    flash = np.asarray(a.flash_rgb)
    assert np.all(np.isfinite(flash)) and flash.min() >= 0.0 and flash.max() == pytest.approx(1.0)
    ambient = np.asarray(a.ambient_rgb)
    assert np.all(np.isfinite(ambient)) and ambient.min() >= 0.0
    if a.highlight_touches_rim:
        assert any("touches the ball's rim" in m for m in messages)
    if a.hue_source != "halo":
        assert any("no halo" in m for m in messages)


def _rg(c: Any) -> NDArray[np.float64]:
    a = np.asarray(c, dtype=np.float64)
    return a[:2] / a.sum()


def _azimuth_deg(d: Any) -> float:
    return math.degrees(math.atan2(float(d[1]), float(d[0])))


@pytest.mark.parametrize("azimuth", [30.0, -100.0, 200.0])
def test_probe_highlight_at_the_rim(azimuth: float) -> None:
    """Lights from 140 to 179 deg off the view: the highlight reaches the rim, then hides
    behind it. A result comes with the rim warning and is only pulled towards the centre."""
    answered = refused = 0
    for angle in (140.0, 150.0, 155.0, 160.0, 165.0, 170.0, 175.0, 179.0):
        light = _towards(angle, azimuth)
        a, messages, error = _analyse(_mirror_ball(light))
        if a is None:
            refused += 1
            assert "highlight" in error, error
            continue
        answered += 1
        if angle >= 150.0:
            assert a.highlight_touches_rim, angle
        # The hidden part biases the angle towards the centre, never past the light,
        # and no nearer the centre than the rim's visible band: measured 149.2 to
        # 151.6 degrees for every light from 150 to 170 (140.6 to 141.1 at 140).
        assert a.light_angle_deg <= angle + 1.5, (angle, a.light_angle_deg)
        assert a.light_angle_deg >= min(angle, 150.0) - 2.0, (angle, a.light_angle_deg)
        # ...and the estimate stays on the light's side of the ball.
        delta = (_azimuth_deg(a.direction_cam) - _azimuth_deg(light) + 180.0) % 360.0 - 180.0
        assert abs(delta) < 15.0, (angle, delta)
        assert np.abs(_rg(a.flash_rgb) - _rg(_FLASH)).max() < 0.01
    assert answered >= 3 and refused >= 1


def test_probe_hard_edged_highlight_without_noise_is_refused() -> None:
    """No halo and a clean 8-bit photo: nothing around the highlight carries its hue."""
    a, _, error = _analyse(
        _mirror_ball(_towards(36.0, -40.0), halo=0.0, supersample=1, noise_codes=0.0)
    )
    assert a is None and "no halo" in error


def test_probe_hard_edged_highlight_gives_a_sensible_hue_or_an_error() -> None:
    """No halo, hard-edged highlight, a little sensor noise: for every noise pattern the
    hue is either close to the flash's (with the warning) or refused."""
    wrong = []
    for seed in range(12):
        light = _towards(36.0, -40.0)
        img = _mirror_ball(light, halo=0.0, supersample=1, seed=seed)
        a, _, error = _analyse(img)
        if a is None:
            assert "no halo" in error
            continue
        if float(np.abs(_rg(a.flash_rgb) - _rg(_FLASH)).max()) > 0.05:
            wrong.append((seed, a.hue_source, a.halo_pixels, a.flash_rgb))
    assert not wrong, wrong


@settings(max_examples=40, deadline=None)
@given(
    angle=st.floats(0.0, 179.5),
    azimuth=st.floats(-180.0, 180.0),
    cap_deg=st.floats(0.5, 12.0),
    halo=st.sampled_from([0.0, 0.05, 0.8]),
    supersample=st.sampled_from([1, 2]),
    seed=st.integers(0, 2**16),
)
def test_probe_never_crashes(
    angle: float, azimuth: float, cap_deg: float, halo: float, supersample: int, seed: int
) -> None:
    light = _towards(angle, azimuth)
    a, _, _ = _analyse(
        _mirror_ball(light, cap_deg=cap_deg, halo=halo, supersample=supersample, seed=seed)
    )
    if a is not None and not a.highlight_touches_rim and a.hue_source == "halo":
        assert float(np.degrees(np.arccos(np.clip(np.dot(a.direction_cam, light), -1, 1)))) < 3.0


# --- Degenerate and huge meshes ------------------------------------------------------------


def _tiny_meshes() -> dict[str, fr.Mesh]:
    tri = np.array([[-10.0, -10.0, 0.0], [10.0, -10.0, 0.0], [0.0, 10.0, 0.0]], np.float32)
    one = np.array([[0, 1, 2]])
    return {
        "one_triangle": fr.Mesh(tri, one),
        "collinear": fr.Mesh(np.array([[-10, 0, 0], [0, 0, 0], [10, 0, 0]], np.float32), one),
        "one_point": fr.Mesh(np.tile(np.array([1.0, 1.0, 0.0], np.float32), (3, 1)), one),
        "repeated_index": fr.Mesh(tri, np.array([[0, 1, 1]])),
        "sub_micron": fr.Mesh(tri * 1e-8, one),
        "zero_normals": fr.Mesh(tri, one, normals=np.zeros((3, 3), np.float32)),
    }


@pytest.mark.parametrize("target", TARGETS)
def test_tiny_and_degenerate_meshes_render(target: str) -> None:
    r = _renderer(target)
    facing = fr.Camera.look_at(eye=(0.0, 0.0, 100.0), target=(0.0, 0.0, 0.0), size=SIZE)
    # Looking along the triangle's plane: it is seen edge-on.
    edge_on = fr.Camera.look_at(eye=(100.0, 0.0, 0.0), target=(0.0, 0.0, 0.0), size=SIZE)
    lights = [fr.Light(position=(5.0, 5.0, 50.0)), fr.Light(direction=(0.0, 1.0, 0.0))]
    material = fr.Material(specular=(1.0, 1.0, 1.0), shininess=5.0)
    for name, mesh in _tiny_meshes().items():
        assert mesh.normals is not None and np.all(np.isfinite(mesh.normals))
        for cam_name, cam in (("facing", facing), ("edge-on", edge_on)):
            for lighting, shadows in _MODES:
                img = r.render(
                    mesh,
                    cam,
                    lights,
                    material,
                    ambient=(0.1,) * 3,
                    lighting=lighting,
                    shadows=shadows,
                    pcf_radius=0,
                )
                assert np.all(np.isfinite(img)), (name, cam_name, lighting)
                covered = int((img[..., 3] > 0.5).sum())
                if cam_name == "edge-on" or name not in ("one_triangle", "zero_normals"):
                    assert covered == 0, (name, cam_name)
                else:
                    assert covered > 0, name
            g = r.gbuffer(mesh, cam)
            for field in (g.normal, g.position, g.depth):
                assert np.all(np.isfinite(field)), (name, cam_name)


def test_a_million_triangles_render_at_128() -> None:
    """A 708 x 708 vertex height field (501,264 vertices, 999,698 triangles)."""
    n = 708
    g = np.linspace(-100.0, 100.0, n, dtype=np.float32)
    x, y = np.meshgrid(g, g)
    z = 10.0 * np.sin(x / 15.0) * np.cos(y / 20.0)
    positions = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(np.float32)
    i = np.arange(n - 1, dtype=np.uint32)
    a = (i[:, None] * n + i[None, :]).ravel()
    indices = np.concatenate(
        [np.stack([a, a + 1, a + n + 1], axis=1), np.stack([a, a + n + 1, a + n], axis=1)]
    )
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    mesh = fr.Mesh(positions, indices)
    assert mesh.triangle_count == 999_698 and mesh.vertex_count == 501_264
    assert mesh.normals is not None and np.all(np.isfinite(mesh.normals))
    cam = fr.Camera.look_at(eye=(0.0, -150.0, 300.0), target=(0.0, 0.0, 0.0), size=(128, 128))
    lights = [fr.Light(position=(100.0, -100.0, 300.0))]
    material = fr.Material(specular=(0.3,) * 3, shininess=20.0)
    for target in TARGETS:
        img = _renderer(target, (128, 128)).render(mesh, cam, lights, material, shadows=False)
        assert np.all(np.isfinite(img))
        assert (img[..., 3] > 0.5).mean() > 0.2
        assert img[..., :3].max() > 0.1
    gb = _renderer("rgba8", (128, 128)).gbuffer(mesh, cam)
    assert gb.triangle[gb.coverage].max() < mesh.triangle_count
    # ru_maxrss is in KiB on Linux: the peak grew by less than 2 GiB.
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak_before
    assert grown < 2 * 1024 * 1024, f"peak memory grew by {grown / 1024:.0f} MiB"


# --- Properties of the Python numerics -----------------------------------------------------

_rgb = st.tuples(*(st.floats(0.0, 4.0, allow_subnormal=False),) * 3)
_rgbs = st.lists(_rgb, min_size=1, max_size=32)


@settings(max_examples=200, deadline=None)
@given(rgbs=_rgbs)
def test_linear_to_luv_agrees_with_colour_science(rgbs: list[tuple[float, float, float]]) -> None:
    rgb = np.array(rgbs, dtype=np.float64)
    got = linear_to_luv(rgb)
    assert np.all(np.isfinite(got))
    xyz = colour.RGB_to_XYZ(rgb, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_decoding=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        want = np.asarray(colour.XYZ_to_Luv(xyz), dtype=np.float64)
    want = np.nan_to_num(want)  # black: colour-science leaves u, v undefined
    # colour-science's white is D65's xy, the module's is the IEC matrix's RGB (1, 1, 1):
    # they differ by 1.4e-4 in u' at L = 100, so the bound grows with L.
    bound = 2e-4 * np.maximum(got[:, :1], 1.0) + 1e-9
    assert np.all(np.abs(got - want) <= bound), np.abs(got - want).max()
    # L is that of colour-science to rounding.
    np.testing.assert_allclose(got[:, 0], want[:, 0], rtol=1e-4, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(x=st.lists(st.floats(-0.5, 1.5, allow_subnormal=False), min_size=1, max_size=64))
def test_srgb_round_trip(x: list[float]) -> None:
    lin = np.array(x, dtype=np.float32)
    back = srgb_to_linear(linear_to_srgb(lin))
    assert back.dtype == np.float32
    want = np.clip(lin, 0.0, 1.0)
    np.testing.assert_allclose(back, want, rtol=2e-6, atol=1e-7)
    enc = linear_to_srgb(want)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(enc)), enc, rtol=2e-6, atol=1e-7)


def _rotation(q: tuple[float, float, float, float]) -> NDArray[np.float64]:
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@st.composite
def _cameras(draw: st.DrawFn) -> fr.Camera:
    q = draw(st.tuples(*(st.floats(-1.0, 1.0),) * 4))
    assume(np.linalg.norm(q) > 0.1)
    w = draw(st.integers(1, 4096))
    h = draw(st.integers(1, 4096))
    fx, fy = draw(st.floats(10.0, 1e4)), draw(st.floats(10.0, 1e4))
    skew = draw(st.floats(-5.0, 5.0))
    cx, cy = draw(st.floats(-0.5, w)), draw(st.floats(-0.5, h))
    t = draw(st.tuples(*(st.floats(-1e3, 1e3),) * 3))
    k = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return fr.Camera(K=k, R=_rotation(q), t=np.array(t), width=w, height=h)


@settings(max_examples=200, deadline=None)
@given(
    cam=_cameras(),
    size=st.tuples(st.integers(1, 4096), st.integers(1, 4096)),
    cam_point=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(1.0, 1e4)),
)
def test_resized_camera_keeps_pixel_centres(
    cam: fr.Camera, size: tuple[int, int], cam_point: tuple[float, float, float]
) -> None:
    # A point in front of the camera, given in its frame, taken back to world.
    xc = np.array(cam_point) * np.array([cam_point[2], cam_point[2], 1.0])
    world = (cam.R.T @ (xc - cam.t))[None, :]
    p = cam.project(world)[0]
    small = cam.resized(*size)
    assert small.size == size
    q = small.project(world)[0]
    scale = np.array(size, dtype=np.float64) / np.array(cam.size, dtype=np.float64)
    want = (p + 0.5) * scale - 0.5
    np.testing.assert_allclose(q, want, rtol=1e-9, atol=1e-7 * (1.0 + np.abs(want).max()))
    back = small.resized(*cam.size)
    np.testing.assert_allclose(back.K, cam.K, rtol=1e-12, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(cam=_cameras())
def test_camera_dict_round_trip(cam: fr.Camera) -> None:
    d = cam.to_dict()
    for again in (fr.Camera.from_dict(d), fr.Camera.from_dict(json.loads(json.dumps(d)))):
        assert again.size == cam.size
        np.testing.assert_array_equal(again.K, cam.K)
        np.testing.assert_array_equal(again.R, cam.R)
        np.testing.assert_array_equal(again.t, cam.t)
        assert again.to_dict() == d


_vec = st.tuples(*(st.floats(-1e3, 1e3, allow_subnormal=False),) * 3)
_colour = st.tuples(*(st.floats(0.0, 4.0, allow_subnormal=False),) * 3)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    normals=st.lists(_vec, min_size=1, max_size=16),
    data=st.data(),
    camera_centre=_vec,
    light=_vec,
    light_rgb=_colour,
    ambient_rgb=_colour,
    skin_rgb=_colour,
    specular=st.floats(0.0, 2.0),
    shininess=st.one_of(st.sampled_from([0.0, 1e-3, 1.0, 1e3, 1e6]), st.floats(0.0, 1e6)),
    attenuation=st.one_of(st.just(0.0), st.floats(0.0, 1e4)),
)
def test_phong_flash_is_finite(
    normals: list[tuple[float, float, float]],
    data: st.DataObject,
    camera_centre: tuple[float, float, float],
    light: tuple[float, float, float],
    light_rgb: tuple[float, float, float],
    ambient_rgb: tuple[float, float, float],
    skin_rgb: tuple[float, float, float],
    specular: float,
    shininess: float,
    attenuation: float,
) -> None:
    n = len(normals)
    # Positions include the light's and the camera's own, where the vectors to them are 0.
    positions = data.draw(
        st.lists(st.one_of(_vec, st.just(light), st.just(camera_centre)), min_size=n, max_size=n)
    )
    out = phong_flash(
        np.array(normals),
        np.array(positions),
        camera_centre,
        light,
        light_rgb,
        ambient_rgb,
        skin_rgb,
        specular,
        shininess,
        attenuation,
    )
    assert out.shape == (n, 3)
    assert np.all(np.isfinite(out)) and out.min() >= 0.0
    # Never below the ambient term...
    skin, ambient, colour_in = (
        np.asarray(x, dtype=np.float64) for x in (skin_rgb, ambient_rgb, light_rgb)
    )
    floor = skin * ambient
    assert np.all(out >= floor - 1e-12)
    # ...and never above it plus the light at full strength (n.l = 1, r.v = 1)
    # in both terms, with its fall-off (d0 / d)^2 at each point (d at least
    # the model's 1e-12 guard against a point at the light).
    if attenuation > 0.0:
        d = np.linalg.norm(np.asarray(light) - np.array(positions, dtype=np.float64), axis=1)
        falloff = (attenuation / np.maximum(d, 1e-12)) ** 2
    else:
        falloff = np.ones(n)
    ceiling = floor + colour_in * (skin + specular) * falloff[:, None]
    assert np.all(out <= ceiling * (1.0 + 1e-9) + 1e-12)
