"""Light-probe analysis (paper 4.1, Fig. 7): the sample probe and rendered mirror balls."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from numpy.typing import NDArray

from facerelight.acquisition.probe import (
    Circle,
    ProbeLabel,
    ProbeWarning,
    analyse_probe,
    classify_probe,
    find_ball,
    probe_figure,
)
from facerelight.colour import SATURATION_LEVEL, linear_to_srgb, srgb_to_linear
from facerelight.data import sample_capture_dir
from facerelight.errors import InputError
from facerelight.io.images import read_linear

DATA = sample_capture_dir()

FLASH = (1.0, 0.9, 0.75)
AMBIENT = (0.02, 0.025, 0.03)
REFLECTANCE = 0.9
CENTRE = (131.3, 104.6)
RADIUS = 82.4


# --- A mirror-ball renderer ----------------------------------------------------------------


def unit(v: NDArray[np.float64] | tuple[float, ...]) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


def angle_deg(a: object, b: object) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(unit(a), unit(b)), -1.0, 1.0))))  # type: ignore[arg-type]


def light_at(angle: float, azimuth: float) -> NDArray[np.float64]:
    """Camera-frame direction towards a light `angle` degrees away from the camera's direction."""
    a, b = math.radians(angle), math.radians(azimuth)
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), -math.cos(a)])


def quantise(
    lin: NDArray[np.float32], seed: int = 0, noise_codes: float = 0.5
) -> NDArray[np.float32]:
    """Through an 8-bit sRGB file, with some sensor noise first."""
    enc = linear_to_srgb(lin).astype(np.float64)
    if noise_codes > 0.0:
        enc = enc + np.random.default_rng(seed).normal(0.0, noise_codes / 255.0, enc.shape)
    return srgb_to_linear(np.clip(np.round(enc * 255.0), 0.0, 255.0) / 255.0)


def render_probe(
    size: tuple[int, int] = (220, 260),
    centre: tuple[float, float] = CENTRE,
    radius: float = RADIUS,
    lights: tuple[tuple[NDArray[np.float64], tuple[float, float, float]], ...] = (
        (light_at(36.0, -40.0), FLASH),
    ),
    ambient: tuple[float, float, float] = AMBIENT,
    background: tuple[float, float, float] = (0.05, 0.045, 0.04),
    cap_deg: float = 5.0,
    flash_level: float = 4.0,
    halo_deg: float = 9.0,
    halo_level: float = 0.8,
    supersample: int = 4,
    k: NDArray[np.float64] | None = None,
    ball_distance: float = 20.0,
) -> NDArray[np.float32]:
    """Linear image of a mirror ball under uniform ambient light and distant lights.

    Each light is a disc of `cap_deg` angular radius (bright enough to clip) with a
    Gaussian halo; orthographic along +z unless `k` is given, then perspective with the
    ball (radius 1) at `ball_distance` on the ray through pixel `centre`.
    """
    h, w = size
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    acc = np.zeros((h, w, 3))
    for oy in offsets:
        for ox in offsets:
            u, v = uu + ox, vv + oy
            if k is None:
                x, y = (u - centre[0]) / radius, (v - centre[1]) / radius
                on = x * x + y * y < 1.0
                n = np.stack([x, y, -np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, 1.0))], axis=-1)
                d = np.zeros_like(n)
                d[..., 2] = 1.0
            else:
                k_inv = np.linalg.inv(k)
                d = np.stack([u, v, np.ones_like(u)], axis=-1) @ k_inv.T
                d /= np.linalg.norm(d, axis=-1, keepdims=True)
                c = unit(k_inv @ np.array([centre[0], centre[1], 1.0])) * ball_distance
                b = d @ c
                disc = b * b - (c @ c - 1.0)
                on = disc > 0.0
                n = (b - np.sqrt(np.clip(disc, 0.0, None)))[..., None] * d - c
                n /= np.linalg.norm(n, axis=-1, keepdims=True)
            r = d - 2.0 * np.sum(d * n, axis=-1, keepdims=True) * n
            rad = np.broadcast_to(np.asarray(ambient), r.shape).copy()
            for direction, colour in lights:
                g = np.degrees(np.arccos(np.clip(r @ unit(direction), -1.0, 1.0)))
                lobe = flash_level * (g < cap_deg) + halo_level * np.exp(-((g / halo_deg) ** 2))
                rad += lobe[..., None] * np.asarray(colour)
            acc += np.where(on[..., None], REFLECTANCE * rad, np.asarray(background))
    return (acc / supersample**2).astype(np.float32)


# The sample's mirror ball: rough aluminium, whose normal-incidence reflectance from its
# optical constants is 0.91 to 0.93 across the visible (Rakic 1995).
BALL_REFLECTANCE = 0.92
BALL_REFLECTANCE_SPREAD = 0.015


def render_ambient(truth: dict[str, object]) -> NDArray[np.float64]:
    """The room's radiance in the photographs' units: the render's ambient constant."""
    found = re.search(r"ambient constant \[([^\]]+)\]", str(truth["renderer"]))
    assert found, truth["renderer"]
    return np.array([float(v) for v in found.group(1).split(",")])


def rg(c: object) -> NDArray[np.float64]:
    """rg chromaticity r/(r+g+b), g/(r+g+b)."""
    a = np.asarray(c, dtype=np.float64)
    return a[:2] / a.sum()


# --- The sample probe ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def sample() -> tuple[NDArray[np.float32], dict[str, object], dict[str, object]]:
    img = read_linear(DATA / "probe.png", "probe")
    camera = json.loads((DATA / "camera.json").read_text())
    truth = json.loads((DATA / "truth.json").read_text())
    return img, camera, truth


def test_sample_direction_hue_and_ambient(sample: tuple) -> None:
    img, camera, truth = sample
    a = analyse_probe(img, camera_R=camera["R"])
    true_dir = unit(np.subtract(truth["flash"]["position"], truth["face_centre"]))
    err = angle_deg(a.direction_world, true_dir)
    assert err < 1.0, f"direction error {err:.3f} deg"
    hue_err = np.abs(rg(a.flash_rgb) - rg(truth["flash"]["color"])).max()
    assert hue_err < 0.01, f"rg chromaticity error {hue_err:.4f}"
    assert max(a.flash_rgb) == pytest.approx(1.0)
    assert a.hue_source == "halo" and not a.highlight_touches_rim and a.warnings == ()
    # (θl, φl) = (2θh, 2φh): the flash is 60 mm above a camera 2.5 m away.
    assert a.light_angle_deg == pytest.approx(math.degrees(math.atan2(60.0, 2500.0)), abs=0.3)
    # The ball: centred in the picture, radius from the probe's field of view.
    probe = truth["probe"]
    w = probe["image_size"][0]
    focal = 0.5 * w / math.tan(math.radians(probe["fov_x_deg"]) / 2.0)
    rot, t = np.asarray(camera["R"]), np.asarray(camera["t"])
    dist = np.linalg.norm(np.asarray(probe["ball_centre"]) + rot.T @ t)  # |ball - camera centre|
    radius = focal * math.tan(math.asin(probe["ball_radius_mm"] / dist))
    assert a.circle.cx == pytest.approx(191.5, abs=0.5)
    assert a.circle.cy == pytest.approx(191.5, abs=0.5)
    assert a.circle.radius == pytest.approx(radius, abs=1.0)
    # The ambient: the room's radiance as the ball reflects it, in the photograph's units
    # (the render's ambient constant), within the uncertainty the analysis states and the
    # ball's reflectance, which it cannot resolve.
    u = np.asarray(a.ambient_uncertainty)
    assert np.all(u > 0.0) and np.all(u < 0.06), u  # 8-bit rounding at this level
    assert a.ambient_uncertainty_terms["quantisation"][1] > 0.0
    room = render_ambient(truth)
    err = np.asarray(a.ambient_rgb) / (BALL_REFLECTANCE * room) - 1.0
    assert np.all(np.abs(err) <= u + BALL_REFLECTANCE_SPREAD / BALL_REFLECTANCE), (err, u)
    assert a.ambient_pixels > 1000 and a.halo_pixels > 100 and a.saturated_pixels > 100


def test_sample_with_probe_k_agrees(sample: tuple) -> None:
    img, camera, truth = sample
    probe = truth["probe"]
    w, h = probe["image_size"]
    focal = 0.5 * w / math.tan(math.radians(probe["fov_x_deg"]) / 2.0)
    k = [[focal, 0.0, (w - 1) / 2.0], [0.0, focal, (h - 1) / 2.0], [0.0, 0.0, 1.0]]
    a = analyse_probe(img, camera_R=camera["R"], probe_K=k)
    true_dir = unit(np.subtract(truth["flash"]["position"], truth["face_centre"]))
    assert a.projection == "perspective"
    assert angle_deg(a.direction_world, true_dir) < 1.0


def test_sample_labels_and_figure(sample: tuple) -> None:
    img, camera, _ = sample
    a = analyse_probe(img, camera_R=camera["R"])
    labels = classify_probe(img)
    assert labels.shape == img.shape[:2] and labels.dtype == np.uint8
    assert set(np.unique(labels)) == {int(v) for v in ProbeLabel}
    assert np.array_equal(labels, a.labels)
    # Saturated pixels are on the ball; the ambient ring surrounds the halo.
    assert int((labels == ProbeLabel.SATURATED).sum()) == a.saturated_pixels
    assert labels[int(a.highlight_px[1]), int(a.highlight_px[0])] == ProbeLabel.SATURATED
    assert labels[0, 0] == ProbeLabel.OUTSIDE
    fig = probe_figure(img, a)
    assert fig.shape == img.shape and fig.dtype == np.float32
    sat = labels == ProbeLabel.SATURATED
    assert np.all(fig[sat][:, 0] > fig[sat][:, 2])  # red
    amb = labels == ProbeLabel.AMBIENT
    assert np.all(fig[amb][:, 2] > fig[amb][:, 0])  # blue
    d = a.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert "labels" not in d and d["hue_source"] == "halo"


# --- Rendered probes -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("background", "centre", "radius"),
    [
        ((0.05, 0.045, 0.04), CENTRE, RADIUS),  # ball darker than the background
        ((0.001, 0.001, 0.001), (120.7, 98.2), 71.3),  # ball brighter than the background
        ((0.3, 0.3, 0.3), (140.05, 110.45), 90.9),  # much darker
    ],
)
def test_find_ball_subpixel(
    background: tuple[float, float, float], centre: tuple[float, float], radius: float
) -> None:
    img = quantise(render_probe(centre=centre, radius=radius, background=background))
    c = find_ball(img)
    assert isinstance(c, Circle)
    assert math.hypot(c.cx - centre[0], c.cy - centre[1]) < 0.1
    assert c.radius == pytest.approx(radius, abs=0.15)


def test_find_ball_ignores_probe_support() -> None:
    img = render_probe()
    # A stick holding the ball, from its bottom to the image's lower edge.
    img[int(CENTRE[1] + RADIUS * 0.9) :, 120:142] = (0.2, 0.1, 0.05)
    c = find_ball(quantise(img))
    assert math.hypot(c.cx - CENTRE[0], c.cy - CENTRE[1]) < 0.1
    assert c.radius == pytest.approx(RADIUS, abs=0.15)


@pytest.mark.parametrize(("angle", "azimuth"), [(36.0, -40.0), (70.0, 100.0), (120.0, 30.0)])
def test_off_centre_light(angle: float, azimuth: float) -> None:
    light = light_at(angle, azimuth)
    a = analyse_probe(quantise(render_probe(lights=((light, FLASH),))))
    assert angle_deg(a.direction_cam, light) < 0.5
    assert a.light_angle_deg == pytest.approx(angle, abs=0.5)
    # The normal at the highlight halves the angle: (θl, φl) = (2θh, 2φh).
    assert angle_deg(a.highlight_normal_cam, (0.0, 0.0, -1.0)) == pytest.approx(angle / 2, abs=0.3)
    assert np.abs(rg(a.flash_rgb) - rg(FLASH)).max() < 0.003
    assert np.allclose(a.ambient_rgb, np.multiply(REFLECTANCE, AMBIENT), rtol=0.02)
    assert a.hue_source == "halo" and not a.highlight_touches_rim and a.warnings == ()


@pytest.mark.parametrize(
    "ambient",
    [(0.004, 0.005, 0.0065), (0.01, 0.012, 0.014), (0.02, 0.025, 0.03), (0.07, 0.06, 0.05)],
)
@pytest.mark.parametrize("noise_codes", [None, 0.0, 2.0])
def test_the_stated_ambient_uncertainty_bounds_the_error(
    ambient: tuple[float, float, float], noise_codes: float | None
) -> None:
    """Rendered balls in uniform rooms, as float (None), through an 8-bit file
    without noise (every ring pixel rounds the same way: up to half a code
    step off) and with 2 codes of noise (which dithers the rounding): the
    ambient is within the uncertainty the analysis states, per channel, and
    that uncertainty is what the photograph can resolve, not a blanket one."""
    img = render_probe(ambient=ambient)
    a = analyse_probe(img if noise_codes is None else quantise(img, noise_codes=noise_codes))
    truth = REFLECTANCE * np.asarray(ambient)
    err = np.abs(np.asarray(a.ambient_rgb) / truth - 1.0)
    u = np.asarray(a.ambient_uncertainty)
    assert np.all(err <= u), (err, u, a.ambient_uncertainty_terms)
    terms = {k: np.asarray(v) for k, v in a.ambient_uncertainty_terms.items()}
    assert np.allclose(terms["noise"] + terms["quantisation"] + terms["room"], u)
    # One 8-bit code step at each channel's level, in linear values.
    enc = linear_to_srgb(truth)
    step = srgb_to_linear(enc + 0.5 / 255) - srgb_to_linear(enc - 0.5 / 255)
    if noise_codes is None:
        assert np.all(terms["quantisation"] == 0.0) and np.all(u < 0.01), u
    elif noise_codes == 0.0:  # half a code step, not dithered
        assert np.all(terms["quantisation"] > 0.4 * step / truth), (terms, step / truth)
        assert np.all(u < 0.06), u
    else:  # dithered: far below half a step
        assert np.all(terms["quantisation"] < 0.01 * step / truth), terms
        assert np.all(u < 0.02), u
    # JSON-ready in the report.
    d = a.to_dict()
    assert d["ambient_uncertainty"] == list(a.ambient_uncertainty)
    assert set(d["ambient_uncertainty_terms"]) == {"noise", "quantisation", "room"}


def test_a_room_brighter_away_from_the_camera_widens_the_uncertainty() -> None:
    """The ring reads the directions near the flash's (here by the camera); a
    room twice as bright beyond 60 degrees from the camera gives a surface
    facing the camera a quarter more light (a cosine-weighted quarter of its
    hemisphere lies there) than the ring reads. The rest of the ball shows it:
    the room term covers the error."""
    a1 = np.array((0.02, 0.025, 0.03))
    lights = ((light_at(4.0, 30.0), FLASH),)
    near = render_probe(ambient=tuple(a1), lights=lights)
    far = render_probe(ambient=tuple(2.0 * a1), lights=lights)
    h, w = near.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    # An orthographic ball's pixel at rho (ball radii) reflects 2 asin(rho) from the camera.
    inner = np.hypot(xx - CENTRE[0], yy - CENTRE[1]) < 0.5 * RADIUS
    a = analyse_probe(quantise(np.where(inner[..., None], near, far)))
    truth = REFLECTANCE * (0.75 * a1 + 0.25 * 2.0 * a1)
    err = np.abs(np.asarray(a.ambient_rgb) / truth - 1.0)
    assert np.all(err > 0.15)  # the ring reads the inner room
    assert np.all(err <= np.asarray(a.ambient_uncertainty)), (err, a.ambient_uncertainty)
    assert np.all(np.asarray(a.ambient_uncertainty_terms["room"]) > err)


def test_world_direction_uses_rotation_transpose() -> None:
    rot = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    a = analyse_probe(quantise(render_probe()), camera_R=rot)
    assert a.direction_world is not None
    assert np.allclose(a.direction_world, rot.T @ np.asarray(a.direction_cam))
    assert analyse_probe(quantise(render_probe())).direction_world is None


def test_highlight_touching_rim_warns_and_still_answers() -> None:
    light = light_at(150.0, 30.0)
    with pytest.warns(ProbeWarning, match="touches the ball's rim"):
        a = analyse_probe(quantise(render_probe(lights=((light, FLASH),))))
    assert a.highlight_touches_rim
    assert angle_deg(a.direction_cam, light) < 1.5
    assert np.abs(rg(a.flash_rgb) - rg(FLASH)).max() < 0.003
    # Mostly hidden behind the rim: the estimate is pulled towards the centre, but stays
    # on the right side of the ball.
    light = light_at(160.0, 30.0)
    with pytest.warns(ProbeWarning, match="touches the ball's rim"):
        a = analyse_probe(quantise(render_probe(lights=((light, FLASH),))))
    assert a.highlight_touches_rim
    assert angle_deg(a.direction_cam, light) < 10.0


def test_perspective_probe_needs_k_off_axis() -> None:
    focal = 800.0
    k = np.array([[focal, 0.0, 127.5], [0.0, focal, 127.5], [0.0, 0.0, 1.0]])
    light = light_at(30.0, 200.0)
    img = quantise(
        render_probe(size=(256, 256), centre=(190.0, 80.0), k=k, lights=((light, FLASH),))
    )
    ortho = analyse_probe(img)
    persp = analyse_probe(img, probe_K=k)
    assert angle_deg(persp.direction_cam, light) < 0.3
    # The ball is 5.6 degrees off the axis: the orthographic model is off by degrees.
    assert angle_deg(ortho.direction_cam, light) > 2.0


def test_antialiased_highlight_without_halo_still_gives_hue() -> None:
    a = analyse_probe(quantise(render_probe(halo_level=0.0)))
    assert a.halo_pixels > 0
    assert np.abs(rg(a.flash_rgb) - rg(FLASH)).max() < 0.005


def test_no_halo_raises_unless_a_fallback_is_given() -> None:
    img = quantise(render_probe(halo_level=0.0, supersample=1))
    with pytest.raises(InputError, match="probe: no halo"):
        analyse_probe(img)
    with pytest.warns(ProbeWarning, match="fallback"):
        a = analyse_probe(img, fallback_flash_rgb=(2.0, 2.0, 1.0))
    assert a.hue_source == "given" and a.flash_rgb == (1.0, 1.0, 0.5)
    assert angle_deg(a.direction_cam, light_at(36.0, -40.0)) < 0.5


def test_tiny_halo_falls_back_to_highlight_edge() -> None:
    img = quantise(render_probe(halo_level=0.0, supersample=1), noise_codes=0.0)
    sat = img.max(axis=2) >= SATURATION_LEVEL
    ys, xs = np.nonzero(sat)
    top = int(ys.min())
    row = xs[ys == top]
    edge_pixels = [(top - 1, int(row[0])), (top - 1, int(row[-1]))]
    glow = np.multiply(REFLECTANCE, AMBIENT) + 0.4 * np.asarray(FLASH)
    for y, x in edge_pixels:
        img[y, x] = glow
    with pytest.warns(ProbeWarning, match="edge"):
        a = analyse_probe(img)
    assert a.hue_source == "highlight_edge"
    assert np.abs(rg(a.flash_rgb) - rg(FLASH)).max() < 0.01


def test_errors_name_the_probe_and_the_problem() -> None:
    with pytest.raises(InputError, match="probe: no mirror ball"):
        analyse_probe(np.full((120, 120, 3), 0.1, dtype=np.float32))
    with pytest.raises(InputError, match="probe: no mirror ball"):
        find_ball(quantise(np.full((120, 120, 3), 0.1, dtype=np.float32), noise_codes=3.0))
    with pytest.raises(InputError, match="probe: no highlight"):
        analyse_probe(quantise(render_probe(flash_level=0.0, halo_level=0.3)))
    with pytest.raises(InputError, match="probe: everything saturated"):
        analyse_probe(quantise(render_probe(ambient=(2.0, 2.0, 2.0))))
    two = ((light_at(36.0, -40.0), FLASH), (light_at(40.0, 120.0), FLASH))
    with pytest.raises(InputError, match="probe: no clear highlight peak"):
        analyse_probe(quantise(render_probe(lights=two)))
    with pytest.raises(InputError, match=r"probe: expected .*\(H, W, 3\)"):
        analyse_probe(np.zeros((64, 64), dtype=np.float32))
    with pytest.raises(InputError, match="probe: the image holds NaN"):
        analyse_probe(np.full((64, 64, 3), np.nan, dtype=np.float32))
    img = quantise(render_probe())
    with pytest.raises(InputError, match="camera_R"):
        analyse_probe(img, camera_R=np.eye(3) * 2.0)
    with pytest.raises(InputError, match="probe_K"):
        analyse_probe(img, probe_K=np.zeros((3, 3)))
    with pytest.raises(InputError, match="fallback_flash_rgb"):
        analyse_probe(img, fallback_flash_rgb=(0.0, 0.0, 0.0))


def test_a_weaker_second_reflection_does_not_move_the_flash() -> None:
    main = light_at(36.0, -40.0)
    lights = ((main, FLASH), (light_at(60.0, 150.0), (0.2, 0.2, 0.2)))
    a = analyse_probe(quantise(render_probe(lights=lights, cap_deg=5.0)))
    assert angle_deg(a.direction_cam, main) < 0.5
