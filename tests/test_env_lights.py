"""Environment lights: an HDR map as directional lights plus a
spherical-harmonic ambient, against analytic environments, the shared maps'
energy, the orientation of the README beside them, and the SH ambient as the
shader draws it against numpy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

import facerelight as fr
from facerelight.environment_lights import extract_env, read_env, sh_basis
from reference import grey_face, raycast, uv_sphere

Y00 = 0.282094792


def _directions(w: int) -> np.ndarray:
    """(H, W, 3) directions of the README's convention."""
    h = w // 2
    phi = 2 * np.pi * (np.arange(w) + 0.5) / w - np.pi
    theta = np.pi / 2 - np.pi * (np.arange(h) + 0.5) / h
    ct, st = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return np.stack(
        [ct * np.sin(phi)[None], np.broadcast_to(st, (h, w)), ct * np.cos(phi)[None]], axis=-1
    )


def _solid_angles(w: int) -> np.ndarray:
    """(H, 1) solid angle of each pixel of a row (exact band)."""
    h = w // 2
    edges = np.pi / 2 - np.pi * np.arange(h + 1) / h
    return ((np.sin(edges[:-1]) - np.sin(edges[1:])) * 2 * np.pi / w)[:, None]


def _disc(w: int, centre, radius_deg: float, radiance, background: float = 0.0):
    c = np.asarray(centre, float) / np.linalg.norm(centre)
    env = np.full((w // 2, w, 3), background, np.float32)
    inside = _directions(w) @ c >= np.cos(np.radians(radius_deg))
    env[inside] = radiance
    power = (inside * _solid_angles(w)).sum() * np.asarray(radiance, float)
    return env, c, power


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1, 1))))


def _power(env: np.ndarray) -> np.ndarray:
    return (env.astype(np.float64) * _solid_angles(env.shape[1])[..., None]).sum(axis=(0, 1))


def test_a_small_bright_disc_is_one_light_with_its_direction_and_power():
    env, centre, power = _disc(512, (-0.4, 0.5, 0.6), 3.0, (30.0, 20.0, 10.0))
    lights, ambient = fr.lights_from_env(env, max_lights=8)
    assert len(lights) == 1
    light = lights[0]
    assert light.direction is not None and light.casts_shadow
    assert _angle_deg(light.direction, centre) < 0.5
    rgb = np.asarray(light.color) * light.power
    np.testing.assert_allclose(rgb, power, rtol=0.01)
    assert np.abs(ambient.coefficients).max() < 0.01 * power.max()


def test_a_uniform_map_needs_no_light_and_is_a_constant_sh_irradiance():
    radiance = 0.7
    env = np.full((128, 256, 3), radiance, np.float32)
    lights, ambient = fr.lights_from_env(env)
    assert lights == []
    normals = _directions(32).reshape(-1, 3)
    np.testing.assert_allclose(ambient.irradiance(normals), np.pi * radiance, rtol=1e-4)
    # Flash units: radiance 1/pi gives the flash's irradiance, 1.
    _, unit = fr.lights_from_env(np.full((64, 128, 3), 1 / np.pi, np.float32))
    np.testing.assert_allclose(unit.irradiance(normals), 1.0, rtol=1e-3)


def _synthetic(kind: str, w: int = 512) -> np.ndarray:
    """Maps of the three kinds a user brings, made here (radiance, flash units):
    a dark room with a softbox, a fill and a small rim light; a sky with a
    small bright sun low on one side over dark ground; a smooth overcast
    sky brighter at the zenith."""
    d = _directions(w)
    up = d[..., 1:2]
    if kind == "studio":
        env = np.full(d.shape, 0.002, np.float32)
        key = (d @ np.array([-0.5, 0.5, 0.7])) / np.linalg.norm([-0.5, 0.5, 0.7]) > 0.95
        fill = (d @ np.array([0.8, 0.1, 0.6])) / np.linalg.norm([0.8, 0.1, 0.6]) > 0.97
        rim = d @ np.array([0.0, 0.2, -1.0]) / np.linalg.norm([0.0, 0.2, -1.0]) > 0.995
        env[key] = (3.0, 2.9, 2.7)
        env[fill] = (0.5, 0.6, 0.8)
        env[rim] = (6.0, 6.0, 6.0)
    elif kind == "sunset_sky":
        sky = np.where(up > 0, 0.05 + 0.1 * up, 0.005)
        env = np.concatenate([sky * 1.2, sky * 0.9, sky * (0.6 + up.clip(0))], axis=-1)
        sun = d @ np.array([0.95, 0.1, 0.3]) / np.linalg.norm([0.95, 0.1, 0.3]) > 0.9995
        env[sun] = (400.0, 250.0, 120.0)
    else:
        env = np.where(up > 0, 0.1 + 0.2 * up, 0.02) * np.array([0.95, 1.0, 1.05])
    return np.ascontiguousarray(env, dtype=np.float32)


@pytest.mark.parametrize("name", ["studio", "sunset_sky", "overcast"])
def test_lights_and_sh_carry_the_maps_energy(name):
    env = _synthetic(name)
    out = extract_env(env, max_lights=8)
    carried = 4 * Y00 * out.ambient.coefficients[0].astype(np.float64)
    for light in out.lights:
        carried += np.asarray(light.color) * light.power
    np.testing.assert_allclose(carried, _power(env), rtol=0.01)
    # And the irradiance they give, against the map's by brute force.
    d = _directions(env.shape[1]).reshape(-1, 3)
    weighted = (env * _solid_angles(env.shape[1])[..., None]).reshape(-1, 3)
    for n in ([0, 1, 0], [1, 0, 0], [0, 0, 1], [0, -0.6, -0.8]):
        truth = (np.maximum(d @ n, 0)[:, None] * weighted).sum(0)
        model = out.ambient.irradiance([n])[0].copy()
        for light in out.lights:
            model += np.asarray(light.color) * light.power * max(np.dot(light.direction, n), 0)
        np.testing.assert_allclose(model, truth, rtol=0.1, atol=0.02 * truth.max())


def test_a_turned_map_turns_the_light_and_exposure_scales_it():
    env, centre, _ = _disc(256, (0.0, 0.3, 1.0), 4.0, (8.0, 8.0, 8.0), 0.01)
    (a,), _ = fr.lights_from_env(env, max_lights=1)
    (b,), _ = fr.lights_from_env(env, max_lights=1, rotate_deg=90.0, exposure_ev=1.0)
    # A yaw of 90 degrees takes +z to +x.
    turned = (centre[2], centre[1], -centre[0])
    assert _angle_deg(b.direction, turned) < 0.5
    azimuth = [np.degrees(np.arctan2(d[0], d[2])) for d in (a.direction, b.direction)]
    assert azimuth[1] - azimuth[0] == pytest.approx(90.0, abs=0.5)
    assert b.power == pytest.approx(2 * a.power, rel=1e-3)


def _sphere_scene(size: int = 96):
    sphere = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=24, segments=48)
    cam = fr.Camera.look_at(eye=(0, 0, 300), target=(0, 0, 0), fov_y_deg=22, size=(size, size))
    return sphere, cam


def test_a_map_lit_at_plus_x_lights_the_plus_x_side():
    env, _, _ = _disc(256, (1.0, 0.0, 0.0), 10.0, (5.0, 5.0, 5.0))
    lights, ambient = fr.lights_from_env(env)
    sphere, cam = _sphere_scene()
    mat = fr.Material(ambient=(0.5,) * 3, diffuse=(0.5,) * 3, specular=(0, 0, 0))
    img = (
        fr.Renderer(size=cam.size, target="rgba16f")
        .render(sphere, cam, lights, mat, ambient=ambient, shadows=False)[..., :3]
        .astype(np.float64)
    )
    rc = raycast(sphere, cam)
    hit, normal = rc["hit"], rc["normal"]
    plus_x = hit & (normal[..., 0] > 0.5)
    minus_x = hit & (normal[..., 0] < -0.5)
    # The camera looks down -z from +z; world +x is image right.
    assert img[plus_x].mean() > 10 * max(img[minus_x].mean(), 1e-3)
    assert np.nonzero(plus_x)[1].mean() > cam.size[0] / 2


def test_the_sh_ambient_is_drawn_as_numpy_evaluates_it():
    """Per pixel and per vertex: the shader's A_m max(E_SH(n), 0) against
    numpy's at the ray caster's normals (no lights)."""
    rng = np.random.default_rng(3)
    coefficients = rng.normal(0.0, 0.3, (9, 3)).astype(np.float32)
    coefficients[0] = (1.5, 1.2, 1.0)
    ambient = fr.SHAmbient(coefficients)
    sphere, cam = _sphere_scene(128)
    mat = fr.Material(ambient=(0.6, 0.5, 0.4), diffuse=(0.5,) * 3, specular=(0, 0, 0))
    r = fr.Renderer(size=cam.size, target="rgba16f")
    rc = raycast(sphere, cam)
    inner = binary_erosion(rc["hit"], iterations=2)
    n = rc["normal"][inner]
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    expected = np.maximum(sh_basis(n) @ coefficients.astype(np.float64), 0) * mat.ambient
    assert (sh_basis(n) @ coefficients.astype(np.float64) < 0).any(), "the clamp is tested"
    for shading in ("forward", "deferred"):
        img = r.render(sphere, cam, [], mat, ambient=ambient, shadows=False, shading=shading)
        got = img[..., :3].astype(np.float64)[inner]
        assert np.abs(got - expected).max() < 4e-3 * max(1.0, expected.max()), shading
    vertex = r.render(sphere, cam, [], mat, ambient=ambient, shadows=False, lighting="vertex")
    # Gouraud: the per-vertex values interpolated, close to per-pixel on this mesh.
    assert np.abs(vertex[..., :3].astype(np.float64)[inner] - expected).max() < 0.05
    plan = r.plan(sphere, [], mat, camera=cam, ambient=ambient, shadows=False)
    assert "SH ambient" in plan["explain"]


def test_a_zero_sh_ambient_adds_exactly_nothing():
    """The SH pipeline with zero coefficients draws the constant-ambient
    frame bit for bit (the frame without one runs the unchanged shader)."""
    sphere, cam = _sphere_scene()
    mat = fr.Material(ambient=(0.3,) * 3, diffuse=(0.6,) * 3, specular=(0.2,) * 3, shininess=8.0)
    lights = [fr.Light(position=(100.0, 80.0, 300.0))]
    r = fr.Renderer(size=cam.size)
    plain = r.render(sphere, cam, lights, mat, shadows=False)
    zero = r.render(sphere, cam, lights, mat, ambient=fr.SHAmbient(), shadows=False)
    assert "SH ambient" in r.last_plan["explain"]
    np.testing.assert_array_equal(plain, zero)


def test_the_planner_bounds_the_sh_ambient():
    sphere, cam = _sphere_scene(32)
    mat = fr.Material(ambient=(1.0,) * 3, diffuse=(0.5,) * 3, specular=(0, 0, 0))
    bright = np.zeros((9, 3), np.float32)
    bright[0] = 6.0 / Y00  # E = 6 everywhere: 3 doubling passes on an 8-bit target
    r = fr.Renderer(size=cam.size, target="rgba8")
    plan = r.plan(sphere, [], mat, camera=cam, ambient=fr.SHAmbient(bright), paper_doubling=True)
    assert plan["doubling_passes"] == 3


def test_bad_maps_are_refused_naming_the_input(tmp_path):
    with pytest.raises(fr.InputError, match="env.*twice as wide"):
        fr.lights_from_env(np.ones((64, 64, 3), np.float32))
    nan = np.ones((32, 64, 3), np.float32)
    nan[3, 4, 1] = np.nan
    with pytest.raises(fr.InputError, match="env.*finite"):
        fr.lights_from_env(nan)
    with pytest.raises(fr.InputError, match="env.*>= 0"):
        fr.lights_from_env(-np.ones((32, 64, 3), np.float32))
    with pytest.raises(fr.InputError, match="env"):
        fr.lights_from_env(np.ones((32, 64), np.float32))
    square = tmp_path / "square.exr"
    fr.write_exr(square, np.ones((16, 16, 3), np.float32))
    with pytest.raises(fr.InputError, match="square.exr.*twice as wide"):
        fr.lights_from_env(square)
    bad = np.ones((16, 32, 3), np.float32)
    bad[2, 2] = -5.0
    negative = tmp_path / "negative.exr"
    fr.write_exr(negative, bad)
    with pytest.raises(fr.InputError, match="negative.exr.*>= 0"):
        read_env(negative)
    with pytest.raises(FileNotFoundError, match="missing.hdr"):
        read_env(tmp_path / "missing.hdr")
    with pytest.raises(fr.InputError, match="max_lights"):
        fr.lights_from_env(np.ones((16, 32, 3), np.float32), max_lights=9)


def _quad_face():
    positions = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    mesh = fr.Mesh(positions, np.array([[0, 1, 2], [0, 2, 3]], np.uint32))
    camera = fr.Camera.look_at((0, 0, 10), (0, 0, 0), size=(32, 32))
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
    return grey_face(mesh.with_uvs(uv), camera, room_ambient=0.25)


def test_relight_under_an_environment():
    """relight(face, env=...) is the face under lights_from_env's lights and
    SH ambient (not the room's ambient); a map behind the face leaves it dark."""
    face = _quad_face()
    front, _, _ = _disc(128, (0.0, 0.2, 1.0), 8.0, (3.0, 3.0, 3.0), 0.02)
    lights, ambient = fr.lights_from_env(front, max_lights=2)
    by_hand = fr.relight(face, lights, ambient=ambient)
    by_env = fr.relight(face, env=front, env_lights=2)
    np.testing.assert_array_equal(by_env, by_hand)
    back, _, _ = _disc(128, (0.0, 0.2, -1.0), 8.0, (3.0, 3.0, 3.0), 0.0)
    dark = fr.relight(face, env=back, shadows=False)
    centre = (slice(12, 20), slice(12, 20))
    assert by_env[centre][..., :3].mean() > 0.1
    assert dark[centre][..., :3].mean() < 0.1 * by_env[centre][..., :3].mean()
    turned = fr.relight(face, env=back, env_rotate_deg=180.0, shadows=False)
    assert turned[centre][..., :3].mean() > 0.5 * by_env[centre][..., :3].mean()
    with pytest.raises(fr.InputError, match="ambient"):
        fr.relight(face, env=front, ambient=(0.1, 0.1, 0.1))
    with pytest.raises(fr.InputError, match="env_lights"):
        fr.relight(face, [fr.Light(direction=(0, 0, 1))], env=front, env_lights=8)


def _write_hdr(path: Path, img: np.ndarray) -> None:
    """A flat (uncompressed) Radiance RGBE file."""
    h, w, _ = img.shape
    m = img.max(axis=2)
    e = np.where(m > 1e-32, np.floor(np.log2(np.maximum(m, 1e-32))) + 1, 0)
    scale = np.where(m > 1e-32, 256.0 / np.exp2(e), 0)
    rgb = np.clip(img * scale[..., None], 0, 255).astype(np.uint8)
    exponent = np.where(m > 1e-32, e + 128, 0).astype(np.uint8)[..., None]
    header = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" + f"-Y {h} +X {w}\n".encode()
    path.write_bytes(header + np.concatenate([rgb, exponent], axis=2).tobytes())


def test_radiance_hdr_maps_are_read_and_checked(tmp_path):
    img = np.random.default_rng(0).uniform(0, 4, (16, 32, 3)).astype(np.float32)
    _write_hdr(tmp_path / "env.hdr", img)
    back = read_env(tmp_path / "env.hdr")
    assert back.shape == (16, 32, 3) and back.dtype == np.float32
    # RGBE keeps 8 bits of mantissa under the pixel's largest channel.
    assert np.all(np.abs(back - img) <= img.max(axis=2, keepdims=True) / 128)
    lights, _ = fr.lights_from_env(tmp_path / "env.hdr")
    assert len(lights) <= 8
    _write_hdr(tmp_path / "square.hdr", img[:, :16])
    with pytest.raises(fr.InputError, match="square.hdr.*twice as wide"):
        read_env(tmp_path / "square.hdr")
    # A header claiming a huge map is refused before its pixels are read.
    huge = tmp_path / "huge.hdr"
    huge.write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 50000 +X 100000\n" + bytes(64))
    with pytest.raises(fr.InputError, match="huge.hdr.*larger than"):
        read_env(huge)
    (tmp_path / "env.png").write_bytes(b"x")
    with pytest.raises(fr.InputError, match="env.png is not an OpenEXR, Radiance HDR, PNG or JPEG"):
        read_env(tmp_path / "env.png")


@pytest.mark.parametrize("radius_deg", [2.0, 8.0, 14.0])
def test_a_disc_light_is_as_broad_as_the_disc(radius_deg):
    """The light's size_deg (for shadow softness) is the disc's angular
    radius, to the median cut's regions."""
    env, _, _ = _disc(512, (0.3, 0.4, 0.8), radius_deg, (5.0, 5.0, 5.0))
    out = extract_env(env, 8)
    assert len(out.lights) == 1
    assert out.lights[0].size_deg == pytest.approx(radius_deg, rel=0.3, abs=0.7)


def test_a_sun_in_a_glow_casts_the_sharp_shadow_of_the_sun():
    """A small, bright disc that holds most of a cluster's power, inside a
    dimmer glow 20 degrees across: the light is as sharp as the sun, though
    the glow widens the cluster's mean spread; the glow alone is broad."""
    centre = (0.6, 0.2, 0.77)
    glow, _, glow_power = _disc(512, centre, 20.0, (0.4, 0.3, 0.2))
    sun, _, sun_power = _disc(512, centre, 1.5, (400.0, 300.0, 200.0))
    assert sun_power.sum() > 2 * glow_power.sum()
    both = np.maximum(glow, sun)
    lights = extract_env(both, 8).lights
    assert len(lights) == 1 and lights[0].size_deg < 3.0
    assert extract_env(glow, 8).lights[0].size_deg > 12.0


def test_a_light_size_is_checked_and_kept_in_lights_files():
    from facerelight.errors import InputError

    for bad in (-1.0, 90.0, float("nan")):
        with pytest.raises(InputError, match="light.size_deg"):
            fr.Light(direction=(0.0, 0.0, 1.0), size_deg=bad)
    light = fr.Light.from_dict({"direction": [0.0, 1.0, 0.0], "size_deg": 12.5})
    assert light.size_deg == 12.5
    assert fr.Light.from_dict(light.to_dict()) == light
    assert "size_deg" not in fr.Light(direction=(0.0, 1.0, 0.0)).to_dict()
