"""Shadow-map resolution and PCF radius, measured on a straight shadow edge.

A plate at height H over a floor, lit by a directional light at 45°: the
plate's edge casts a straight edge on the floor at x = H (the numpy shadow
rays of reference.py agree). The camera looks down on a 31 mm strip across
that edge at 0.1 mm a pixel. Across the edge, the visibility v (the shadowed
render over the unshadowed one) rises from 0 to 1; its position is where a
step holding the same shadowed area would be, its width 1.5 ∫ 4 v (1 − v) dx
(exactly the width of a linear ramp).

The directional map spans the mesh's bounding sphere (radius: half its box
diagonal), so a texel is 2 R / size world units, 1 / cos 45° times that on
the floor across the edge. Each PCF tap is a bilinear depth comparison (a
one-texel ramp) and radius r averages (2r + 1)² of them one texel apart.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

import facerelight as fr
import reference
from reference import segments_blocked, uv_sphere

H = 20.0
TOWARDS_LIGHT = np.array([-1.0, 1.0, 0.0]) / np.sqrt(2.0)
MATTE_WHITE = fr.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))
# 320 x 16 pixels over the floor around x = H: about 0.1 mm a pixel across the edge.
CAMERA = fr.Camera.look_at(eye=(H, 300, 1), target=(H, 0, 0), fov_y_deg=0.3, size=(320, 16))


def _plate_over_floor() -> fr.Mesh:
    floor = [[-100, 0, -100], [100, 0, -100], [100, 0, 100], [-100, 0, 100]]
    plate = [[-100, H, -100], [0, H, -100], [0, H, 100], [-100, H, 100]]
    return fr.Mesh(
        np.array(floor + plate, np.float32),
        np.array([[0, 2, 1], [0, 3, 2], [4, 6, 5], [4, 7, 6]], np.uint32),
        np.tile([[0, 1, 0]], (8, 1)).astype(np.float32),
    )


MESH = _plate_over_floor()
BOUNDING_RADIUS = float(np.linalg.norm(np.ptp(MESH.positions, axis=0)) / 2.0)


def _texel_on_floor(size: int) -> float:
    return 2.0 * BOUNDING_RADIUS / size / TOWARDS_LIGHT[1]


def _integral(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _edge(v: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """Mean over rows of the edge's position and width (mm) from visibility v."""
    positions, widths = [], []
    for vs, xs in zip(v, x):
        order = np.argsort(xs)
        vs, xs = vs[order].astype(np.float64), xs[order].astype(np.float64)
        assert vs[0] < 1e-3 and vs[-1] > 1 - 1e-3, "the strip must hold the whole edge"
        # A shadow edge rises monotonically (to half-float rounding).
        assert np.diff(vs).min() > -2e-3
        positions.append(xs[0] + _integral(1.0 - vs, xs))
        widths.append(1.5 * _integral(4.0 * vs * (1.0 - vs), xs))
    return float(np.mean(positions)), float(np.mean(widths))


@pytest.fixture(scope="module")
def edges() -> dict[tuple[int, int], tuple[float, float]]:
    """(map size, PCF radius) -> (edge position, edge width), and the floor's x."""
    light = [fr.Light(direction=tuple(TOWARDS_LIGHT))]
    out: dict[tuple[int, int], tuple[float, float]] = {}
    for size in (256, 512, 1024, 2048):
        r = fr.Renderer(size=CAMERA.size, target="rgba16f", shadow_map_size=size)
        g = r.gbuffer(MESH, CAMERA)
        assert (g.coverage & (g.triangle < 2)).all()  # floor only, plate out of view
        lit = r.render(MESH, CAMERA, light, MATTE_WHITE, shadows=False, pcf_radius=0)[..., 0]
        for radius in (0, 1, 2, 3):
            img = r.render(MESH, CAMERA, light, MATTE_WHITE, shadows=True, pcf_radius=radius)
            out[size, radius] = _edge(img[..., 0] / lit, g.position[..., 0])
    return out


def test_the_edge_lies_where_shadow_rays_put_it():
    """The geometry's own edge, by the reference's shadow rays (one row of
    the strip: the edge is straight along z): x = H."""
    r = fr.Renderer(size=CAMERA.size, target="rgba16f")
    g = r.gbuffer(MESH, CAMERA)
    row = g.position[CAMERA.height // 2].astype(np.float64)
    blocked = np.array([segments_blocked(MESH, q[None], q + 1e4 * TOWARDS_LIGHT)[0] for q in row])
    position, width = _edge((~blocked)[None], row[None, :, 0])
    assert position == pytest.approx(H, abs=0.1)
    assert width < 0.2  # a step, to the pixel


@pytest.mark.parametrize("size", [256, 1024])
def test_pcf_widens_the_edge_by_two_texels_a_step(edges, size):
    """Radius 0 is one filtered tap: a one-texel ramp. Each step of the
    radius adds a tap on either side: two texels wider, monotonically, and
    centred where the one-tap edge is."""
    texel = _texel_on_floor(size)
    widths = [edges[size, r][1] / texel for r in (0, 1, 2, 3)]
    for r, w in enumerate(widths):
        assert w == pytest.approx(2 * r + 1, abs=0.15), widths
    assert all(b > a + 1.5 for a, b in zip(widths, widths[1:])), widths
    centres = [edges[size, r][0] for r in (0, 1, 2, 3)]
    assert np.ptp(centres) < 0.05 * texel, centres


def test_a_larger_map_gives_a_sharper_edge_nearer_the_exact_one(edges):
    """Without PCF the edge is one texel wide, so it narrows as the map grows,
    and its offset from the exact edge (the lookup's 1.5-texel normal offset
    and where the plate's edge falls in its texel) shrinks with the texel."""
    sizes = (256, 512, 1024, 2048)
    widths = [edges[s, 0][1] for s in sizes]
    offsets = [abs(edges[s, 0][0] - H) for s in sizes]
    for s, w, o in zip(sizes, widths, offsets):
        texel = _texel_on_floor(s)
        assert w == pytest.approx(texel, rel=0.1)
        # Normal offset: 1.5 texels (world) = 1.5 cos 45° floor texels; plus up to one texel.
        assert o <= (1.5 * TOWARDS_LIGHT[1] + 1.0) * texel, (s, o, texel)
    assert widths[-1] < widths[0] / 7
    assert all(b <= a + 0.02 for a, b in zip(offsets, offsets[1:])), offsets
    assert offsets[-1] < 0.3 and offsets[0] > 4 * offsets[-1], offsets


def _spread_texels(size_deg: float, size: int, pcf_radius: int) -> float:
    """The planner's rule (plan::rules::shadow_spread): the taps spread over
    tan(theta) times a tenth of the mesh's bounding radius."""
    half_width = np.tan(np.radians(size_deg)) * 0.1 * BOUNDING_RADIUS
    return max(1.0, half_width / (2.0 * BOUNDING_RADIUS / size) / pcf_radius)


def test_a_broad_source_softens_the_edge_to_its_penumbra():
    """A source size_deg across widens the edge: n = 2 r + 1 taps spread
    s texels apart make a staircase of n steps, whose width by _edge's
    measure is 6 s sum_k (k / n)(1 - k / n) (k = 1 .. n - 1) plus what one
    tap's bilinear ramp adds (the plain PCF width, 2 r + 1, at s = 1); a
    point's edge is the plain PCF one. The normal offset grows with the
    spread (1.5 s texels), which moves the edge towards the caster by as
    much."""
    size, radius = 1024, 1
    texel = _texel_on_floor(size)
    r = fr.Renderer(size=CAMERA.size, target="rgba16f", shadow_map_size=size)
    g = r.gbuffer(MESH, CAMERA)
    widths, centres = [], []
    for deg in (0.0, 4.0, 8.0):
        light = [fr.Light(direction=tuple(TOWARDS_LIGHT), size_deg=deg)]
        lit = r.render(MESH, CAMERA, light, MATTE_WHITE, shadows=False)[..., 0]
        img = r.render(
            MESH, CAMERA, light, MATTE_WHITE, shadows=True, pcf_radius=radius, soft_shadows=True
        )
        position, width = _edge(img[..., 0] / lit, g.position[..., 0])
        s = _spread_texels(deg, size, radius)
        widths.append(width / texel)
        centres.append(position)
        n = 2 * radius + 1
        steps = 6.0 * sum((k / n) * (1 - k / n) for k in range(1, n))
        assert width / texel == pytest.approx(steps * s + (n - steps), rel=0.1), (deg, s)
    assert widths[0] < widths[1] < widths[2], widths
    # Not asked for: the size changes nothing.
    light = [fr.Light(direction=tuple(TOWARDS_LIGHT), size_deg=8.0)]
    hard = r.render(MESH, CAMERA, light, MATTE_WHITE, shadows=True, pcf_radius=radius)
    point = [fr.Light(direction=tuple(TOWARDS_LIGHT))]
    assert np.array_equal(
        hard, r.render(MESH, CAMERA, point, MATTE_WHITE, shadows=True, pcf_radius=radius)
    )
    # The offset along the floor's normal shifts the edge by about that much.
    shift = centres[0] - centres[2]
    offset = 1.5 * (_spread_texels(8.0, size, radius) - 1.0) * 2.0 * BOUNDING_RADIUS / size
    assert shift == pytest.approx(offset, rel=0.35, abs=texel)


def test_a_broad_source_does_not_shadow_a_sloped_receiver_by_itself():
    """A sphere under a broad source: where the light meets it squarely
    (n.l > 0.4) nothing but the sphere itself could shadow it, and the wide
    filter must not: lit to within 2 % of the unshadowed render."""
    from reference import uv_sphere

    sphere = uv_sphere(40.0, (0.0, 0.0, 0.0), rings=64, segments=128)
    cam = fr.Camera.look_at(eye=(0, 60, 300), target=(0, 0, 0), fov_y_deg=20, size=(128, 128))
    towards = np.array([0.5, 0.6, 0.62])
    towards /= np.linalg.norm(towards)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    g = r.gbuffer(sphere, cam)
    for deg in (10.0, 30.0):
        light = [fr.Light(direction=tuple(towards), size_deg=deg)]
        lit = r.render(sphere, cam, light, MATTE_WHITE, shadows=False)[..., 0]
        img = r.render(sphere, cam, light, MATTE_WHITE, shadows=True, soft_shadows=True)[..., 0]
        facing = g.coverage & (g.normal @ towards > 0.4)
        assert facing.sum() > 2000
        assert (img[facing] / lit[facing]).min() > 0.98, deg


# -- Broad sources against area-light shadow rays ------------------------------
#
# The reference (reference.area_light_visibility) is the share of a distant
# disc's rays, spread evenly over its solid angle, that reach each receiver.
# The scenes are a floor under a plate or a ball, lit at 45° from above the
# plate's side; a strip of the floor across the shadow's far edge is seen from
# below (the floor hides the casters), so the whole penumbra, under the
# caster included, is in view. The frame's default filter: 3 x 3 taps.
#
# The engine's model (plan::rules::shadow_spread, NORMAL_OFFSET_TEXELS): the
# taps lie s = tan(theta) x 0.1 R apart in the map's plane (R the mesh's
# bounding radius: a face's relief is about a tenth of a head), s / cos 45° on
# the floor; the lookup's normal offset, 1.5 s along the floor's normal, moves
# the edge 1.5 s tan 45° towards the caster. The taps' staircase is centred
# on the edge (to where the caster's edge falls in its texel).

SOFT_PCF = 1
SOFT_STRIP = 480  # pixels along x across the edge, 8 rows (the edge runs along z)


def _floor_under(caster: fr.Mesh, half: float = 100.0) -> fr.Mesh:
    floor = np.array([[-half, 0, -half], [half, 0, -half], [half, 0, half], [-half, 0, half]])
    positions = np.concatenate([floor, caster.positions]).astype(np.float32)
    indices = np.concatenate([[[0, 2, 1], [0, 3, 2]], caster.indices.astype(np.int64) + 4])
    normals = np.concatenate([np.tile([[0.0, 1.0, 0.0]], (4, 1)), caster.normals])
    return fr.Mesh(positions, indices.astype(np.uint32), normals.astype(np.float32))


def _plate_at(height: float) -> fr.Mesh:
    plate = fr.Mesh(
        np.array([[-100, height, -100], [0, height, -100], [0, height, 100], [-100, height, 100]]),
        np.array([[0, 2, 1], [0, 3, 2]], np.uint32),
        np.tile([[0.0, 1.0, 0.0]], (4, 1)),
    )
    return _floor_under(plate)


def _relief_height() -> float:
    """The plate's height whose edge lies 0.1 R from the floor along the
    light, the distance the spread rule assumes (R changes with the height)."""
    height = 10.0
    for _ in range(8):
        radius = float(np.linalg.norm(np.ptp(_plate_at(height).positions, axis=0)) / 2.0)
        height = 0.1 * radius * TOWARDS_LIGHT[1]
    return height


BALL_RADIUS, BALL_HEIGHT = 12.0, 16.0


def _ball() -> fr.Mesh:
    return _floor_under(uv_sphere(BALL_RADIUS, (0.0, BALL_HEIGHT, 0.0), rings=24, segments=48))


SOFT_SCENES = {
    # name: (mesh, the strip's x range on the floor)
    "plate at the relief's distance": (lambda: _plate_at(_relief_height()), (-10.0, 50.0)),
    "plate at twice that": (lambda: _plate_at(2.0 * _relief_height()), (-10.0, 50.0)),
    "ball": (_ball, (12.0, 72.0)),
}


@functools.cache
def _penumbra(scene: str, size_deg: float) -> dict[str, Any]:
    """One row of the strip across the edge of `scene`'s shadow under a
    source `size_deg` in angular radius: x (sorted), the reference's
    visibility, the engine's with soft shadows and with the point's hard
    edge, and the engine's model of it (floor texel, tap spacing, offset)."""
    build, (x0, x1) = SOFT_SCENES[scene]
    mesh = build()
    fov = np.degrees(2.0 * np.arctan((x1 - x0) / 2.0 / 300.0)) * 8 / SOFT_STRIP
    middle = (x0 + x1) / 2.0
    cam = fr.Camera.look_at(eye=(middle, -300, 1), target=(middle, 0, 0), fov_y_deg=fov,
                            size=(SOFT_STRIP, 8))  # fmt: skip
    r = fr.Renderer(size=cam.size, target="rgba16f")
    g = r.gbuffer(mesh, cam)
    assert (g.coverage & (g.triangle < 2)).all()  # the floor only, from below
    light = [fr.Light(direction=tuple(TOWARDS_LIGHT), size_deg=size_deg)]
    lit = r.render(mesh, cam, light, MATTE_WHITE, shadows=False)[..., 0]

    def seen(**options: Any) -> np.ndarray:
        img = r.render(mesh, cam, light, MATTE_WHITE, shadows=True, pcf_radius=SOFT_PCF, **options)
        return (img[..., 0] / lit)[4]

    soft, hard = seen(soft_shadows=True), seen()
    row = g.position[4].astype(np.float64)
    samples = 128 if scene == "ball" else 256  # the ball's 2,304 triangles cost more rays
    ref = reference.area_light_visibility(mesh, row, TOWARDS_LIGHT, size_deg, samples)
    order = np.argsort(row[:, 0])
    radius = float(np.linalg.norm(np.ptp(mesh.positions, axis=0)) / 2.0)
    texel = 2.0 * radius / r.shadow_map_size
    spacing = max(texel, np.tan(np.radians(size_deg)) * 0.1 * radius / SOFT_PCF)
    tan_alpha = -TOWARDS_LIGHT[0] / TOWARDS_LIGHT[1]
    return {
        "x": row[order, 0],
        "ref": ref[order],
        "soft": soft[order].astype(np.float64),
        "hard": hard[order].astype(np.float64),
        "texel": texel / TOWARDS_LIGHT[1],
        "spacing": spacing / TOWARDS_LIGHT[1],
        "offset": 1.5 * spacing * tan_alpha,
        "radius": radius,
    }


def _edges(p: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """(centre, width) of the reference's, the soft and the hard edges."""
    return {k: _edge(p[k][None], p["x"][None]) for k in ("ref", "soft", "hard")}


def _l1(p: dict[str, Any], v: np.ndarray, shift: float = 0.0) -> float:
    """Area (mm) between profile v, moved `shift` along +x, and the reference."""
    moved = np.interp(p["x"] - shift, p["x"], v)
    return _integral(np.abs(moved - p["ref"]), p["x"])


def _width_ratio(p: dict[str, Any], size_deg: float, caster: tuple[float, float]) -> float:
    """The engine's width over the reference's that the engine's model
    predicts: its three equal steps 2 s across measure 4/3 of that, plus a
    third of a texel (each tap's bilinear ramp); a disc's S-curve measures
    0.865 of its penumbra, which is 2 d tan(theta) across the light (d the
    caster's distance along it from the edge's centre; `caster`, (x, y), is
    the plate's edge or the ball's centre), 1 / cos 45° that on the floor."""
    c_ref = _edges(p)["ref"][0]
    d = float(np.dot(np.array([caster[0] - c_ref, caster[1]]), TOWARDS_LIGHT[:2]))
    true = 0.8646 * 2.0 * d * np.tan(np.radians(size_deg)) / TOWARDS_LIGHT[1]
    return (4.0 / 3.0 * 2.0 * p["spacing"] + p["texel"] / 3.0) / true


@pytest.mark.parametrize(
    "scene, size_deg",
    [("plate at twice that", 5.0), ("plate at twice that", 20.0), ("ball", 5.0), ("ball", 20.0)],
)
def test_a_broad_sources_shadow_lies_where_area_light_rays_put_it(scene, size_deg):
    """Against the area light's rays, for a plate's straight edge twice the
    relief's distance from the floor and a ball's round one (its far edge
    about 2.4 times that distance behind the ball's silhouette):

    - centre: the engine's sits the normal offset (1.5 taps' spacing along
      the normal) closer to the caster than the reference's, to within half
      a tap spacing (where the taps sample the penumbra) and 1.5 texels
      (where the caster's edge falls in its texel). That offset is about a
      third of the reference's width here: it keeps sloped receivers lit,
      and moves the shadow about as much as the spread softens it (the soft
      edge as drawn is further from the rays' than the point's hard edge).
    - width: the taps span tan(theta) x 0.1 R whatever the caster's
      distance, so the engine's width over the true one is the taps' over
      the disc's at the caster's distance d (:func:`_width_ratio`: 0.64 to
      0.78 here, where the caster is further than 0.1 R), to 10 % (the
      disc's S-curve through the floor's slant, the ball's round edge).
    - shape: with the offset undone, the soft profile is closer to the
      rays' (by the area between them) than the point's hard edge is.
    """
    p = _penumbra(scene, size_deg)
    e = _edges(p)
    (c_ref, w_ref), (c_soft, w_soft), (_, w_hard) = e["ref"], e["soft"], e["hard"]
    residual = c_ref - c_soft - p["offset"]
    assert abs(residual) <= p["spacing"] / 2.0 + 1.5 * p["texel"], (e, p["offset"])
    caster = (0.0, BALL_HEIGHT) if scene == "ball" else (0.0, 2.0 * _relief_height())
    expected = _width_ratio(p, size_deg, caster)
    assert 0.6 < expected < 0.8
    assert w_soft / w_ref == pytest.approx(expected, rel=0.1), (e, expected)
    assert w_hard < 0.2 * w_ref, e
    undone = _l1(p, p["soft"], p["offset"])
    assert undone < 0.7 * _l1(p, p["hard"]), (undone, _l1(p, p["hard"]))


def test_the_penumbra_follows_the_taps_not_the_casters_distance():
    """A plate whose edge lies 0.1 R from the floor along the light, the
    distance the spread rule assumes, and one twice as high, under a source
    5° in radius.

    The reference first (the rays against the disc's geometry): its width
    is the disc's S-curve, 0.865 of the penumbra's extent H (tan(45° + θ) -
    tan(45° - θ)), and doubles with the height.

    At the relief's distance the engine's taps span that extent (the first
    to the last tap, 2 s); its three equal steps measure 4/3 of it where the
    disc's S-curve measures 0.865: 1.54 times the reference's width, plus a
    third of a texel (each tap's bilinear ramp). Twice as high, the engine's
    penumbra is the same width (it does not look for the caster, docs:
    environments.md, "Left out") while the true one doubles. Both edges sit
    where the offset puts them, as in the test above."""
    deg = 5.0
    near = _penumbra("plate at the relief's distance", deg)
    far = _penumbra("plate at twice that", deg)
    h = _relief_height()
    t = np.radians(deg)
    extent = h * (np.tan(np.pi / 4 + t) - np.tan(np.pi / 4 - t))
    e_near, e_far = _edges(near), _edges(far)
    assert e_near["ref"][1] == pytest.approx(0.8646 * extent, rel=0.03), e_near
    assert e_far["ref"][1] / e_near["ref"][1] == pytest.approx(2.0, rel=0.03)
    ratio = e_near["soft"][1] / e_near["ref"][1]
    expected = _width_ratio(near, deg, (0.0, h))
    assert expected == pytest.approx(1.56, abs=0.03)  # 1.54 and the ramp
    assert ratio == pytest.approx(expected, rel=0.06), (ratio, e_near)
    assert e_far["soft"][1] / e_near["soft"][1] == pytest.approx(1.0, abs=0.05)
    residual = e_near["ref"][0] - e_near["soft"][0] - near["offset"]
    assert abs(residual) <= near["spacing"] / 2.0 + 1.5 * near["texel"], (e_near, near["offset"])


def test_a_balls_penumbra_grows_with_the_source_as_the_true_one_does():
    """Under sources 5° and 20° in radius the ball's true penumbra widens
    about as tan(theta) does (4.0 times); the engine's taps spread by
    tan(theta) too, so its width grows by the same factor, to 10 %: the
    engine's error in a penumbra's width is the caster's distance's, not the
    source's size's."""
    widths = {deg: _edges(_penumbra("ball", deg)) for deg in (5.0, 20.0)}
    true = widths[20.0]["ref"][1] / widths[5.0]["ref"][1]
    drawn = widths[20.0]["soft"][1] / widths[5.0]["soft"][1]
    assert true > 3.5, widths
    assert drawn == pytest.approx(true, rel=0.1), widths


def test_a_broad_source_leaks_at_most_one_tap_column_under_a_near_tilted_caster():
    """A known limit: under a source 20° in radius, the plate at the relief's
    distance (tilted 45° to the light) lets a third of the light through
    under itself, where the rays let none: the normal offset (1.5 taps'
    spacing) lifts the receiver most of the way to the plate, and the taps
    on the far side of the filter read the plate's depth where it lies
    beyond the lifted point. At most one column of the 3 x 3 taps can see
    past a plane caster so: the light under it stays at or below a third."""
    p = _penumbra("plate at the relief's distance", 20.0)
    under = p["x"] < -2.0  # the umbra, more than a tap spacing from the soft edge
    assert under.sum() > 50 and p["spacing"] < 8.0
    assert p["ref"][under].max() == 0.0
    assert p["soft"][under].max() <= 1.0 / 3.0 + 0.01, p["soft"][under].max()
    # The hard edge does not leak.
    assert p["hard"][under].max() < 1e-3
