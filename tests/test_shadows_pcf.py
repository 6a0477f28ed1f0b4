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

import numpy as np
import pytest

import facerelight as fr
from reference import segments_blocked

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
