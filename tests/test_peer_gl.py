"""The peer renderer of the frame-rate table (benches/peer_gl.py) draws the
Phong equation of section 4 and the doubling passes of section 5 correctly,
and the table's frames of the acquired sample face (benches/frame_table.py)
are the engine's to a stated PSNR on the skin.

moderngl is a test extra and scripts/setup.sh installs Mesa's EGL and
OpenGL, so a missing module or EGL context fails these tests: they never skip.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import moderngl
import numpy as np
import pytest

SIZE = 64
FOCAL = 500.0
CAMERA_DISTANCE_MM = 1000.0
QUAD_HALF_MM = 100.0
# "Directional-like": a point light so far away that l is constant to 1e-10.
FAR_MM = 1e6
# Two 8-bit steps, the brief's tolerance on the frame buffer.
TOLERANCE = 2.0 / 255.0
CENTRE = SIZE // 2


def _load_bench(name: str) -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "benches" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _load_peer() -> ModuleType:
    return _load_bench("peer_gl")


peer = _load_peer()


@pytest.fixture(scope="module")
def renderer() -> Any:
    try:
        probe = moderngl.create_standalone_context(backend="egl", require=peer.GLSL_VERSION)
    except Exception as e:  # no EGL display, no GL 3.3, no driver...
        pytest.fail(
            f"no OpenGL {peer.GLSL_VERSION} context on EGL ({e}): scripts/setup.sh installs "
            "libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri"
        )
    probe.release()
    r = peer.PeerRenderer((SIZE, SIZE))
    yield r
    r.release()


# Camera on +z looking at the origin, image y down = world -y.
K = np.array([[FOCAL, 0.0, (SIZE - 1) / 2], [0.0, FOCAL, (SIZE - 1) / 2], [0.0, 0.0, 1.0]])
R = np.diag([1.0, -1.0, -1.0])
T = np.array([0.0, 0.0, CAMERA_DISTANCE_MM])
CAMERA_CENTRE = -R.T @ T


def quads(*squares: tuple[float, float, float, float]) -> tuple[Any, ...]:
    """Squares facing +z, each (x, y, z, half size); uv (0, 0) at the top-left."""
    pos: list[list[float]] = []
    uvs: list[list[float]] = []
    idx: list[list[int]] = []
    for x, y, z, s in squares:
        base = len(pos)
        pos += [[x - s, y + s, z], [x + s, y + s, z], [x + s, y - s, z], [x - s, y - s, z]]
        uvs += [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
        idx += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    p = np.asarray(pos, dtype=np.float32)
    n = np.tile(np.array([0.0, 0.0, 1.0], dtype=np.float32), (len(p), 1))
    return p, n, np.asarray(uvs, dtype=np.float32), np.asarray(idx, dtype=np.uint32)


def world_point(u: float, v: float, z: float = 0.0) -> np.ndarray:
    """The point of the plane at world `z` seen at image coordinates (u, v)."""
    depth = CAMERA_DISTANCE_MM - z
    x_cam = np.array([(u - K[0, 2]) / FOCAL * depth, (v - K[1, 2]) / FOCAL * depth, depth])
    return R.T @ (x_cam - T)


def phong(
    p: np.ndarray, light: dict[str, Any], material: dict[str, Any], ambient: Any
) -> np.ndarray:
    """Section 4 at point p of a +z-facing surface, in float64."""
    n = np.array([0.0, 0.0, 1.0])
    lv = np.asarray(light["position"]) - p
    lv /= np.linalg.norm(lv)
    v = CAMERA_CENTRE - p
    v /= np.linalg.norm(v)
    out = np.asarray(ambient) * np.asarray(material["ambient"])
    n_dot_l = float(n @ lv)
    if n_dot_l > 0:
        r = 2 * n_dot_l * n - lv
        spec = max(float(r @ v), 0.0) ** material["shininess"]
        intensity = np.asarray(light["color"]) * light["power"]
        out = out + intensity * (
            np.asarray(material["diffuse"]) * n_dot_l + np.asarray(material["specular"]) * spec
        )
    return out


MATERIAL = {
    "ambient": [0.2, 0.2, 0.2],
    "diffuse": [0.5, 0.5, 0.5],
    "specular": [0.3, 0.3, 0.3],
    "shininess": 20.0,
}
AMBIENT = [0.5, 0.5, 0.5]
FRONT_LIGHT = {"position": [0.0, 0.0, FAR_MM], "color": [0.8, 0.6, 0.4], "power": 1.0}


def test_centre_pixel_is_the_phong_value(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((2, 2, 3), dtype=np.float32))
    img = renderer.render(K, R, T, [FRONT_LIGHT], MATERIAL, AMBIENT, readback=True)
    assert img.shape == (SIZE, SIZE, 4) and img.dtype == np.float32
    expected = phong(world_point(CENTRE, CENTRE), FRONT_LIGHT, MATERIAL, AMBIENT)
    # Distinct channels (0.74, 0.58, 0.42): a swapped or dropped term shows.
    np.testing.assert_allclose(img[CENTRE, CENTRE, :3], expected, atol=TOLERANCE)
    assert img[CENTRE, CENTRE, 3] == 1.0


def test_readback_rows_come_top_first_and_detail_multiplies(renderer: Any) -> None:
    # A square on the upper half of the world plane (0 < y < 60 mm) is seen
    # on image rows 2..31 (2 mm a pixel, the origin at v = 31.5).
    half = 30.0
    renderer.set_mesh(*quads((0.0, half, 0.0, half)))
    # uv v = 0 is the top of the square; the top half of the texture halves the colour.
    detail = np.ones((4, 4, 3), dtype=np.float32)
    detail[:2] = 0.5
    renderer.set_detail(detail)
    img = renderer.render(K, R, T, [FRONT_LIGHT], MATERIAL, AMBIENT, readback=True)
    covered = img[..., 3] > 0
    rows = np.flatnonzero(covered.any(axis=1))
    assert rows.min() == 2 and rows.max() == CENTRE - 1
    top_v, bottom_v = 4, CENTRE - 3
    top = phong(world_point(CENTRE, top_v), FRONT_LIGHT, MATERIAL, AMBIENT)
    bottom = phong(world_point(CENTRE, bottom_v), FRONT_LIGHT, MATERIAL, AMBIENT)
    np.testing.assert_allclose(img[top_v, CENTRE, :3], 0.5 * top, atol=TOLERANCE)
    np.testing.assert_allclose(img[bottom_v, CENTRE, :3], bottom, atol=TOLERANCE)


def test_doubling_passes_double_the_8bit_value(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    # 255 * value / 2 = 70.3 and 255 * value / 4 = 35.15: the lighting pass
    # stores 70 (or 35) and the passes give 140, where one pass gives 141.
    value = 140.6 / 255.0
    material = {"ambient": [0.0] * 3, "diffuse": [value] * 3, "specular": [0.0] * 3}
    light = {"position": [0.0, 0.0, FAR_MM], "color": [1.0, 1.0, 1.0], "power": 1.0}
    for passes in (1, 2):
        img = renderer.render(K, R, T, [light], material, doubling_passes=passes, readback=True)
        stored = int(round(float(img[CENTRE, CENTRE, 0]) * 255.0))
        assert stored % (1 << passes) == 0, (passes, stored)
        assert abs(stored - 255.0 * value) <= 2.0, (passes, stored)


def test_doubling_reaches_values_above_one_before_clamping(renderer: Any) -> None:
    # Section 5 (overexposure): light of intensity 1.5 on a 0.5 surface with
    # a 1.2 detail multiplier is 0.9, representable with one doubling pass.
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.full((1, 1, 3), 1.2, dtype=np.float32))
    material = {"ambient": [0.0] * 3, "diffuse": [0.5] * 3, "specular": [0.0] * 3}
    light = {"position": [0.0, 0.0, FAR_MM], "color": [1.0, 1.0, 1.0], "power": 1.5}
    img = renderer.render(K, R, T, [light], material, doubling_passes=1, readback=True)
    np.testing.assert_allclose(img[CENTRE, CENTRE, :3], 0.9, atol=TOLERANCE)


def test_shadow_map_darkens_what_an_occluder_hides(renderer: Any) -> None:
    # A light far along (1, 0, 1): the occluder at x = 50, z = 50 shadows the
    # plane around the origin, which the camera sees at the image centre.
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM), (50.0, 0.0, 50.0, 20.0)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    light = {"position": [FAR_MM, 0.0, FAR_MM], "color": [0.8, 0.6, 0.4], "power": 1.0}
    lit = renderer.render(K, R, T, [light], MATERIAL, AMBIENT, shadows=False, readback=True)
    shadowed = renderer.render(K, R, T, [light], MATERIAL, AMBIENT, shadows=True, readback=True)
    centre = world_point(CENTRE, CENTRE)
    np.testing.assert_allclose(
        lit[CENTRE, CENTRE, :3], phong(centre, light, MATERIAL, AMBIENT), atol=TOLERANCE
    )
    ambient_only = np.asarray(AMBIENT) * np.asarray(MATERIAL["ambient"])
    np.testing.assert_allclose(shadowed[CENTRE, CENTRE, :3], ambient_only, atol=TOLERANCE)
    # Left of the shadow the plane stays lit: no acne on a 45-degree light.
    u = 10
    np.testing.assert_allclose(
        shadowed[CENTRE, u, :3],
        phong(world_point(u, CENTRE), light, MATERIAL, AMBIENT),
        atol=TOLERANCE,
    )


def test_eye_highlights_add_the_mirror_reflection_on_the_eyes(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    # The principal point on pixel (32, 32)'s centre, which then sees the
    # pole of a hemisphere at the origin; with the light at the camera r.v = 1
    # there, and the cornea adds the light's intensity, whatever its shininess.
    k_centred = K.copy()
    k_centred[0, 2] = k_centred[1, 2] = float(CENTRE)
    light = {"position": CAMERA_CENTRE.tolist(), "color": [0.5, 0.4, 0.3], "power": 1.0}
    eye = [[0.0, 0.0, 0.0]]
    face = renderer.render(k_centred, R, T, [light], MATERIAL, AMBIENT, readback=True)
    both = renderer.render(k_centred, R, T, [light], MATERIAL, AMBIENT, eyes=eye, readback=True)
    added = (both - face)[..., :3]
    np.testing.assert_allclose(added[CENTRE, CENTRE], [0.5, 0.4, 0.3], atol=TOLERANCE)
    assert added.min() >= 0.0
    eye_px = int(np.ceil(peer.CORNEA_RADIUS_MM / (CAMERA_DISTANCE_MM / FOCAL))) + 1
    far_away = np.ones((SIZE, SIZE), dtype=bool)
    far_away[CENTRE - eye_px : CENTRE + eye_px + 1, CENTRE - eye_px : CENTRE + eye_px + 1] = False
    assert added[far_away].max() == 0.0


def test_bad_inputs_name_what_was_wrong(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    with pytest.raises(ValueError, match="doubling_passes"):
        renderer.render(K, R, T, [FRONT_LIGHT], MATERIAL, doubling_passes=-1)
    with pytest.raises(ValueError, match="at most 8 lights"):
        renderer.render(K, R, T, [FRONT_LIGHT] * 9, MATERIAL)
    with pytest.raises(ValueError, match="indices"):
        renderer.set_mesh(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 2)), [[0, 1, 3]])


def test_eye_highlight_falls_off_with_the_engines_shininess(renderer: Any) -> None:
    """Near the pole the highlight is the light times (r.v)^s with the engine's
    s (facerelight's EYE_SHININESS): the two renderers draw the same eyes."""
    from facerelight.rendering.renderer import EYE_SHININESS

    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    # 0.05 mm a pixel: the first pixels off the pole have r.v just below 1,
    # where (r.v)^2000 and (r.v)^1000 are tens of 8-bit levels apart.
    focal = 20000.0
    k_zoom = np.array([[focal, 0.0, CENTRE], [0.0, focal, CENTRE], [0.0, 0.0, 1.0]])
    light = {"position": CAMERA_CENTRE.tolist(), "color": [1.0, 1.0, 1.0], "power": 0.5}
    eye = [[0.0, 0.0, 0.0]]
    face = renderer.render(k_zoom, R, T, [light], MATERIAL, AMBIENT, readback=True)
    both = renderer.render(k_zoom, R, T, [light], MATERIAL, AMBIENT, eyes=eye, readback=True)
    added = (both - face)[..., 0]
    radius = peer.CORNEA_RADIUS_MM
    for offset in (2, 3, 4):
        # The sphere point seen at (CENTRE + offset, CENTRE) and its mirror term.
        ray = np.array([offset / focal, 0.0, 1.0])
        ray /= np.linalg.norm(ray)
        to_centre = T  # the eye centre (the world origin) in the camera frame
        b = float(ray @ to_centre)
        depth = b - math.sqrt(b * b - (to_centre @ to_centre - radius**2))
        p = depth * ray
        n = (p - to_centre) / radius
        v = -ray
        r_dot_v = 2.0 * float(n @ v) ** 2 - 1.0
        want = 0.5 * r_dot_v**EYE_SHININESS
        got = float(added[CENTRE, CENTRE + offset])
        assert abs(got - want) <= TOLERANCE, (offset, got, want)


def test_point_lights_fall_off_as_the_engines(renderer: Any) -> None:
    """A light with attenuation distance d0 at distance d gives (d0 / d)^2 of
    the light without one (the engine's Light fall-off)."""
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    distance = 400.0
    near = {"position": [0.0, 0.0, distance], "color": [0.8, 0.6, 0.4], "power": 1.0}
    no_ambient = [0.0, 0.0, 0.0]
    plain = renderer.render(K, R, T, [near], MATERIAL, no_ambient, readback=True)
    d0 = 250.0
    fading = dict(near, attenuation_distance=d0)
    faded = renderer.render(K, R, T, [fading], MATERIAL, no_ambient, readback=True)
    p = world_point(CENTRE, CENTRE)
    d = float(np.linalg.norm(np.asarray(near["position"]) - p))
    want = phong(p, near, MATERIAL, no_ambient) * (d0 / d) ** 2
    np.testing.assert_allclose(faded[CENTRE, CENTRE, :3], want, atol=TOLERANCE)
    # (250 / 400)^2 = 0.39: far from the unattenuated value.
    assert float(plain[CENTRE, CENTRE, 0] - faded[CENTRE, CENTRE, 0]) > 0.3


def test_directional_light_is_the_limit_of_a_far_point_light(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    towards = np.array([0.3, -0.2, 1.0])
    sun = {"direction": towards.tolist(), "color": [0.8, 0.6, 0.4], "power": 1.0}
    far = dict(sun)
    del far["direction"]
    far["position"] = (towards / np.linalg.norm(towards) * FAR_MM).tolist()
    a = renderer.render(K, R, T, [sun], MATERIAL, AMBIENT, readback=True)
    b = renderer.render(K, R, T, [far], MATERIAL, AMBIENT, readback=True)
    assert np.abs(a - b).max() <= TOLERANCE
    # Off the normal: n.l = 0.95 of the frontal light's diffuse term shows.
    frontal = renderer.render(K, R, T, [FRONT_LIGHT], MATERIAL, AMBIENT, readback=True)
    assert float(np.abs(frontal - a)[CENTRE, CENTRE, :3].max()) > 3.0 / 255.0


def test_directional_shadow_darkens_what_an_occluder_hides(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM), (50.0, 0.0, 50.0, 20.0)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    sun = {"direction": [1.0, 0.0, 1.0], "color": [0.8, 0.6, 0.4], "power": 1.0}
    img = renderer.render(K, R, T, [sun], MATERIAL, AMBIENT, shadows=True, readback=True)
    ambient_only = np.asarray(AMBIENT) * np.asarray(MATERIAL["ambient"])
    np.testing.assert_allclose(img[CENTRE, CENTRE, :3], ambient_only, atol=TOLERANCE)
    assert float(img[CENTRE, 10, 0]) > ambient_only[0] + 0.2  # lit left of the shadow


def test_shadow_maps_are_kept_until_their_light_or_the_mesh_moves(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM), (50.0, 0.0, 50.0, 20.0)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    a = {"position": [FAR_MM, 0.0, FAR_MM], "color": [0.5, 0.5, 0.5], "power": 1.0}
    b = {"position": [-FAR_MM, 0.0, FAR_MM], "color": [0.3, 0.3, 0.3], "power": 1.0}

    def draws(lights: list[dict[str, Any]]) -> tuple[int, np.ndarray]:
        before = renderer.shadow_map_draws
        img = renderer.render(K, R, T, lights, MATERIAL, AMBIENT, shadows=True, readback=True)
        return renderer.shadow_map_draws - before, img

    assert draws([a, b])[0] == 2
    kept, img_kept = draws([a, b])
    assert kept == 0
    moved = dict(b, position=[-FAR_MM, 1.0, FAR_MM])
    assert draws([a, moved])[0] == 1
    # Kept maps still shadow: the frame equals one drawn with fresh maps.
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM), (50.0, 0.0, 50.0, 20.0)))
    fresh, img_fresh = draws([a, b])
    assert fresh == 2
    np.testing.assert_array_equal(img_kept, img_fresh)


def test_detail_over_one_is_stored_in_8_bits_over_a_power_of_two(renderer: Any) -> None:
    assert [peer.detail_scale(v) for v in (0.0, 0.5, 1.0, 1.01, 3.0, 4.0, 15.36)] == [
        1.0,
        1.0,
        1.0,
        2.0,
        4.0,
        4.0,
        16.0,
    ]
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    # 3.2 and 0.05: both within an 8-bit step after the square root's rounding.
    detail = np.full((1, 1, 3), 3.2, dtype=np.float32)
    detail[..., 2] = 0.05
    renderer.set_detail(detail)
    material = {"ambient": [0.0] * 3, "diffuse": [0.25] * 3, "specular": [0.0] * 3}
    light = {"position": [0.0, 0.0, FAR_MM], "color": [1.0, 1.0, 1.0], "power": 1.0}
    img = renderer.render(K, R, T, [light], material, doubling_passes=0, readback=True)
    np.testing.assert_allclose(img[CENTRE, CENTRE, :3], [0.8, 0.8, 0.0125], atol=TOLERANCE)


def test_no_lights_draws_the_ambient_term(renderer: Any) -> None:
    renderer.set_mesh(*quads((0.0, 0.0, 0.0, QUAD_HALF_MM)))
    renderer.set_detail(np.ones((1, 1, 3), dtype=np.float32))
    img = renderer.render(K, R, T, [], MATERIAL, AMBIENT, shadows=True, readback=True)
    ambient_only = np.asarray(AMBIENT) * np.asarray(MATERIAL["ambient"])
    np.testing.assert_allclose(img[CENTRE, CENTRE, :3], ambient_only, atol=TOLERANCE)


# The frame-rate table's rows of the sample scan, and the skin PSNR
# (facerelight.evaluate.compare, on sRGB values) the peer's frame keeps to
# the engine's in each; measured 153, 51.9 and 47.8 dB. Why the frames
# differ at all:
# - 1L: no doubling pass, no shadow: the same equation in float32 on both,
#   rounded once to 8 bits, so only roundings differ;
# - 8L + over-exposure: the peer draws the paper's two doubling passes, its
#   lighting pass storing a quarter of each value in 8 bits, so its values
#   are multiples of 4 levels, up to 2 levels from the engine's (which
#   clamps once, at the write);
# - + shadows + eyes: the shadow maps. About half the skin pixels more than
#   2 levels apart lie within 3 pixels of a shadow's edge; nearly all the
#   others are lit skin that the peer darkens, mostly where its light strikes
#   obliquely (its polygon offset and hardware 2x2 PCF against the engine's
#   normal offset and one filtered tap). The engine's simplified shadow
#   casters count for almost none of it: with the full mesh (caster error 0)
#   the PSNR is 47.9 dB.
FACE_ROWS = [("1L", 60.0), ("8L + over-exposure", 48.0), ("8L + OE + shadows + eyes, static", 44.0)]


@pytest.fixture(scope="module")
def face_table(renderer: Any) -> Any:
    """benches/frame_table.py with its engine and a peer drawing the sample
    scan (the bundled capture acquired, saved and loaded as the table does);
    `renderer` first: it fails the module where EGL is missing."""
    table = _load_bench("frame_table")
    case = table.load_mesh_case("scanner")
    theirs = peer.PeerRenderer(table.SIZE)
    yield table, table.Pair(case, theirs, table.engine_renderer())
    theirs.release()


def _row_frames(table: Any, pair: Any, scene: Any) -> tuple[np.ndarray, np.ndarray]:
    lights = table.scene_lights(pair.case, scene)
    ours = np.asarray(pair.engine_frame(scene, lights, readback=True))
    theirs = np.asarray(pair.peer_frame(scene, table.peer_lights(lights), readback=True))
    return ours, theirs


@pytest.mark.parametrize(("scene_name", "bound_db"), FACE_ROWS, ids=["1L", "8L+OE", "shadows"])
def test_the_peer_draws_the_benchmark_face_as_the_engine(
    face_table: Any, scene_name: str, bound_db: float
) -> None:
    """The table's frame of the scan on both renderers: the same pixels
    covered, and the skin (the capture's mask: the asset's camera is the
    photo's) within `bound_db` of PSNR, so the frame rates compared are
    those of one picture."""
    from facerelight.data import sample_capture_dir
    from facerelight.evaluate import compare
    from facerelight.io.images import read_mask

    table, pair = face_table
    scene = next(s for s in table.SCENES if s.name == scene_name)
    ours, theirs = _row_frames(table, pair, scene)
    skin = read_mask(sample_capture_dir() / "skin_mask.png")
    assert pair.case.camera.size == table.SIZE == skin.shape[::-1]
    covered = ours[..., 3] > 0.5
    assert np.mean(covered != (theirs[..., 3] > 0.5)) < 1e-3
    assert skin.mean() > 0.15 and np.all(covered[skin])
    psnr = compare(ours[..., :3], theirs[..., :3], skin)["psnr"]
    assert psnr > bound_db, (scene_name, psnr)
    if scene.doubling_passes:
        # The peer's lighting pass ran at 2^-n: its 8-bit values are multiples
        # of 2^n levels below white (the passes the table says it draws).
        levels = np.round(theirs[..., :3][covered] * 255.0).astype(int)
        step = 1 << scene.doubling_passes
        off_grid = int(np.sum((levels % step != 0) & (levels != 255)))
        assert off_grid == 0, f"{off_grid} values not multiples of {step} levels"


def test_the_peer_draws_the_engines_eye_highlights_on_the_face(face_table: Any) -> None:
    """What the eyes add to the shadowed row's frame (off the skin, a few
    pixels each) is the engine's on the same pixels, to the 8-bit steps of
    the peer's two doubling passes."""
    from dataclasses import replace

    table, pair = face_table
    scene = next(s for s in table.SCENES if s.eyes)
    with_eyes = _row_frames(table, pair, scene)
    without = _row_frames(table, pair, replace(scene, eyes=False))
    ours, theirs = ((a - b)[..., :3] for a, b in zip(with_eyes, without, strict=True))
    assert ours.min() >= 0.0 and theirs.min() >= -TOLERANCE
    assert ours.sum() > 100.0 / 255.0
    assert theirs.sum() == pytest.approx(ours.sum(), rel=0.1)
    np.testing.assert_allclose(theirs, ours, atol=4.0 / 255.0)
