"""Renderer tests on lavapipe: golden Phong images against an independent
numpy ray caster, the detail texture, doubling-pass precision, G-buffer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import facerelight as fr
from reference import phong, raycast, uv_sphere

SPHERE_CENTRE = (0.0, 0.0, 0.0)
SPHERE_RADIUS = 50.0


def _interior(hit: np.ndarray, margin: int = 2) -> np.ndarray:
    """Pixels whose whole (2·margin+1)² neighbourhood is covered: away from silhouettes."""
    from scipy.ndimage import binary_erosion

    return binary_erosion(hit, iterations=margin)


@pytest.fixture(scope="module")
def sphere_setup():
    mesh = uv_sphere(SPHERE_RADIUS, SPHERE_CENTRE, rings=96, segments=192)
    cam = fr.Camera.look_at(eye=(40, 60, 300), target=SPHERE_CENTRE, fov_y_deg=25, size=(160, 128))
    lights = [
        fr.Light(position=(200.0, 150.0, 250.0), color=(0.9, 0.8, 0.7), power=1.0),
        fr.Light(direction=(-1.0, 0.3, 0.5), color=(0.2, 0.3, 0.5), power=0.8),
    ]
    material = fr.Material(
        ambient=(0.3, 0.2, 0.1), diffuse=(0.6, 0.5, 0.4), specular=(0.3, 0.3, 0.3), shininess=12.0
    )
    return mesh, cam, lights, material


def test_sphere_matches_numpy_phong(sphere_setup):
    mesh, cam, lights, material = sphere_setup
    ambient = (0.05, 0.04, 0.03)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    img = r.render(mesh, cam, lights, material, ambient=ambient, shadows=False)
    ref = raycast(mesh, cam)
    expected = phong(ref["position"], ref["normal"], cam.centre, lights, material, ambient)
    inside = _interior(ref["hit"])
    # Coverage agrees with the ray caster except on silhouette pixels.
    assert np.mean((img[..., 3] > 0.5) != ref["hit"]) < 0.01
    err = np.abs(img[..., :3][inside] - expected[inside])
    # Half-float output (11-bit mantissa) and interpolation of normals on a
    # 36k-triangle sphere: errors well under one 8-bit step.
    assert np.median(err) < 1e-3
    assert np.percentile(err, 99.5) < 4e-3


# A point light 420 mm from the sphere's centre, holding its intensity at
# 400 mm: over the visible side the fall-off (d0 / d)^2 runs from 0.93 to 1.16.
FALLOFF_LIGHT = fr.Light(
    position=(150.0, 100.0, 380.0), color=(0.9, 0.85, 0.8), attenuation_distance=400.0
)


def test_point_light_falls_off_as_the_inverse_square(sphere_setup):
    """The fall-off that acquisition and relighting turn on by default, on
    the GPU against the reference; without it the reference misses by far."""
    mesh, cam, lights, material = sphere_setup
    lit = [FALLOFF_LIGHT, lights[1]]
    r = fr.Renderer(size=cam.size, target="rgba16f")
    img = r.render(mesh, cam, lit, material, ambient=(0.05, 0.04, 0.03), shadows=False)
    ref = raycast(mesh, cam)
    inside = _interior(ref["hit"])
    expected = phong(ref["position"], ref["normal"], cam.centre, lit, material, (0.05, 0.04, 0.03))
    err = np.abs(img[..., :3][inside] - expected[inside])
    # Measured: median 1.2e-4, 99.5th percentile 4.8e-4.
    assert np.median(err) < 3e-4
    assert np.percentile(err, 99.5) < 1.5e-3
    # The case exercises the fall-off: with none, or with 1 / d instead of
    # 1 / d^2, the reference is far off the render.
    pos, nrm = ref["position"], ref["normal"]
    constant = dataclasses.replace(FALLOFF_LIGHT, attenuation_distance=0.0)
    bare = phong(pos, nrm, cam.centre, [constant], material)
    others = expected - phong(pos, nrm, cam.centre, [FALLOFF_LIGHT], material)
    d = np.linalg.norm(np.asarray(FALLOFF_LIGHT.position) - pos, axis=-1, keepdims=True)
    for wrong in (others + bare, others + bare * (400.0 / d)):
        assert np.percentile(np.abs(img[..., :3][inside] - wrong[inside]), 75) > 0.01


def test_phong_flash_matches_the_reference_with_its_falloff():
    """fit.phong_flash, the model the fit and the detail texture use, is the
    reference's Phong equation for the skin material, fall-off included."""
    from facerelight.acquisition.fit import phong_flash

    rng = np.random.default_rng(5)
    n = rng.normal(size=(2000, 3))
    p = rng.uniform(-80.0, 80.0, size=(2000, 3))
    eye, flash = np.array([20.0, -10.0, 600.0]), np.array([-150.0, 90.0, 500.0])
    rgb, ambient, skin = (1.0, 0.9, 0.8), (0.05, 0.06, 0.07), (0.6, 0.45, 0.35)
    material = fr.Material.skin(skin, specular_intensity=0.3, shininess=7.0)
    for d0 in (0.0, 250.0, 900.0):
        light = fr.Light(position=tuple(flash), color=rgb, attenuation_distance=d0)
        want = phong(p, n, eye, [light], material, ambient)
        got = phong_flash(n, p, eye, flash, rgb, ambient, skin, 0.3, 7.0, d0)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # The distances vary enough that a missing or wrong fall-off shows.
    d = np.linalg.norm(flash - p, axis=1)
    assert (250.0 / d).max() ** 2 / (250.0 / d).min() ** 2 > 2.0


def test_sample_face_matches_numpy_phong(face, photo_camera, float_renderer):
    cam = photo_camera.resized(256, 256)
    lights = [fr.Light(position=(600.0, 300.0, 2400.0), color=(1.0, 0.95, 0.9))]
    material = fr.Material.skin((0.7, 0.5, 0.4), specular_intensity=0.2, shininess=6.0)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    img = r.render(face, cam, lights, material, ambient=(0.02, 0.02, 0.02), shadows=False)
    ref = raycast(face, cam)
    expected = phong(ref["position"], ref["normal"], cam.centre, lights, material, (0.02,) * 3)
    inside = _interior(ref["hit"])
    err = np.abs(img[..., :3][inside] - expected[inside])
    assert inside.sum() > 10000
    assert np.median(err) < 1e-3
    # A few pixels straddle creases where the two rasterizers pick different triangles.
    assert np.percentile(err, 99) < 1e-2


def test_detail_texture_multiplies(sphere_setup):
    mesh, cam, lights, material = sphere_setup
    h, w = 64, 64
    # A texture that varies along u only; the sphere's uvs are set to its image projection.
    uv = cam.project(mesh.positions) / np.array([cam.width, cam.height])
    textured = mesh.with_uvs(uv)
    detail = np.ones((h, w, 3), dtype=np.float32)
    detail[..., 0] = 1.5
    detail[..., 2] = 0.25
    r = fr.Renderer(size=cam.size, target="rgba16f")
    plain = r.render(textured, cam, lights, material, shadows=False)
    mod = r.render(textured, cam, lights, material, detail=detail, shadows=False)
    lit = plain[..., 3] > 0.5
    for c, k in enumerate((1.5, 1.0, 0.25)):
        np.testing.assert_allclose(mod[..., c][lit], k * plain[..., c][lit], rtol=2e-3, atol=2e-3)


def test_eight_bit_detail_stays_within_its_steps(sphere_setup):
    """The paper's 8-bit detail texture: m / 2^k stored as an 8-bit root."""
    mesh, cam, lights, material = sphere_setup
    uv = cam.project(mesh.positions) / np.array([cam.width, cam.height])
    textured = mesh.with_uvs(uv)
    # Multipliers from 0.5 to 6 along u (so 2^k = 8), three colours apart.
    ramp = np.linspace(0.5, 6.0, 64, dtype=np.float32)
    detail = np.stack([np.tile(ramp, (64, 1)) * f for f in (1.0, 0.7, 0.4)], axis=-1)
    half = fr.Renderer(size=cam.size, target="rgba16f")
    byte = fr.Renderer(size=cam.size, target="rgba16f", detail_format="rgba8")
    assert (byte.detail_format, half.detail_format) == ("rgba8", "rgba16f")
    stored = byte.upload_detail(detail)
    assert (stored.format, stored.scale) == ("rgba8", 8.0)
    assert half.upload_detail(detail).format == "rgba16f"
    want = half.render(textured, cam, lights, material, detail=detail, shadows=False)
    got = byte.render(textured, cam, lights, material, detail=detail, shadows=False)
    lit = want[..., 3] > 0.5
    rel = np.abs(got[..., :3][lit] - want[..., :3][lit]) / np.maximum(want[..., :3][lit], 1e-3)
    # Steps of 2 sqrt(8 m) / 255 in m: 3.1 % of m at m = 0.2, 1.5 % at 6.
    assert np.median(rel) < 0.01
    assert np.percentile(rel, 99) < 0.03
    # And not the same picture: the storage really is 8-bit.
    assert np.mean(rel) > 1e-4


def test_doubling_restores_range_and_halves_precision(face, photo_camera, renderer, float_renderer):
    """Section 5: a texture of value/2^n and n doubling passes give
    multipliers up to 2^n; on an 8-bit target each pass costs one bit."""
    lights = [fr.Light(position=(-24.1, 49.3, 2478.4), color=(1.0, 1.0, 1.0))]
    material = fr.Material.skin((0.45, 0.35, 0.3), specular_intensity=0.05, shininess=4.0)
    reference = float_renderer.render(
        face, photo_camera, lights, material, doubling_passes=0, shadows=False
    )
    covered = reference[..., 3] > 0.5
    ref = reference[..., :3][covered]
    rms = []
    for n in range(4):
        exact = float_renderer.render(
            face, photo_camera, lights, material, doubling_passes=n, shadows=False
        )
        # The float target gives the same image whatever n is.
        np.testing.assert_allclose(exact[..., :3][covered], ref, atol=2e-3)
        img = renderer.render(
            face, photo_camera, lights, material, doubling_passes=n, shadows=False
        )
        got = img[..., :3][covered]
        # Every value is a multiple of the 8-bit step times 2^n ...
        steps = got * 255.0 / 2**n
        assert np.abs(steps - np.round(steps)).max() < 1e-3
        # ... and lies within half such a step of the exact image (known to
        # one half-float spacing), which truncation would not ...
        step = 2**n / 255.0
        bound = step / 2 + np.spacing(ref.astype(np.float16)).astype(np.float64) + 1e-7
        err = np.abs(got - ref)
        assert np.all(err <= bound), (n, float((err - bound).max()))
        assert np.any(np.abs(np.floor(ref / step + 1e-6) * step - ref) > bound)
        # ... and reaches nearly half a step at every n (measured 0.51 to 0.56).
        assert err.max() >= 0.45 * step, (n, float(err.max() / step))
        rms.append(float(np.sqrt(np.mean((got - ref) ** 2))))
    bits_lost = np.log2(np.array(rms[1:]) / rms[0])
    # The paper: "each of these doubling passes divides the colour precision by two".
    np.testing.assert_allclose(bits_lost, [1, 2, 3], atol=0.35)


def test_overexposure_clamps_once_at_the_end(face, photo_camera, renderer, float_renderer):
    """A light of intensity 3 with n = 2 over a detail texture of 0.5 (left
    half) and 1 (right): the float target keeps values above 1; the 8-bit one
    clamps the product shade x detail once, at the end, so skin lit to 1.5
    under a multiplier of 0.5 reads 0.75, not min(1.5, 1) x 0.5 = 0.5."""
    lights = [fr.Light(position=(-24.1, 49.3, 2478.4), power=3.0)]
    material = fr.Material.skin((0.5, 0.5, 0.5), 0.0, 1.0)
    detail = np.ones((64, 64, 3), np.float32)
    detail[:, :32] = 0.5
    left = np.zeros((64, 64, 3), np.float32)
    left[:, :32] = 1.0
    kw = dict(doubling_passes=2, detail=detail, shadows=False)
    once = float_renderer.render(face, photo_camera, lights, material, **kw)
    clamped = renderer.render(face, photo_camera, lights, material, **kw)
    lights1 = [fr.Light(position=(-24.1, 49.3, 2478.4), power=1.0)]
    base = float_renderer.render(
        face, photo_camera, lights1, material, doubling_passes=0, shadows=False
    )
    half = float_renderer.render(face, photo_camera, lights1, material, detail=left, shadows=False)[
        ..., 0
    ]
    covered = base[..., 3] > 0.5
    shade = 3 * base[..., :3]
    # Away from the texture's seam between 0.5 and 1.
    dimmed = covered & (half > 0.999 * base[..., 0])
    full = covered & (half < 1e-3)
    np.testing.assert_allclose(once[dimmed][:, :3], 0.5 * shade[dimmed], rtol=3e-3, atol=2e-3)
    np.testing.assert_allclose(once[full][:, :3], shade[full], rtol=3e-3, atol=2e-3)
    assert (shade[full] > 1.05).mean() > 0.3 and (shade[dimmed] > 1.05).mean() > 0.3
    want = np.minimum(once[..., :3], 1.0)
    step = 4 / 255.0
    err = np.abs(clamped[..., :3] - want)[covered]
    bound = step / 2 + np.spacing(want[covered].astype(np.float16)).astype(np.float64) + 1e-7
    assert np.all(err <= bound)
    # Clamping before the multiplier would be off by at least 0.1 - a step
    # where shade > 1.2.
    early = np.minimum(shade, 1.0) * np.where(dimmed[..., None], 0.5, 1.0)
    over = dimmed[..., None] & (shade > 1.2)
    assert over.sum() > 1000
    assert np.abs(clamped[..., :3] - early)[over].min() > 0.1 - step


def test_gbuffer_reprojects_onto_pixel_centres(face, photo_camera, renderer):
    g = renderer.gbuffer(face, photo_camera)
    ys, xs = np.nonzero(g.coverage)
    assert len(ys) > 50000
    uv = photo_camera.project(g.position[ys, xs].astype(np.float64))
    err = np.abs(uv - np.stack([xs, ys], axis=1))
    assert err.max() < 0.01
    depth = photo_camera.to_camera_frame(g.position[ys, xs].astype(np.float64))[:, 2]
    np.testing.assert_allclose(g.depth[ys, xs], depth, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(g.normal[ys, xs], axis=1), 1.0, atol=1e-5)
    assert (g.triangle[~g.coverage] == fr.GBuffer.NO_TRIANGLE).all()
    assert g.triangle[g.coverage].max() < face.triangle_count
    # Visible normals face the camera.
    n_cam = g.normal[ys, xs] @ photo_camera.R.T
    assert np.mean(n_cam[:, 2] < 0) > 0.97


def test_gbuffer_agrees_with_ray_caster(face, photo_camera, renderer):
    cam = photo_camera.resized(128, 128)
    g = renderer.gbuffer(face, cam)
    ref = raycast(face, cam)
    inside = _interior(ref["hit"], 1)
    same = g.triangle[inside].astype(np.int64) == ref["triangle"][inside]
    assert same.mean() > 0.99
    np.testing.assert_allclose(g.position[inside], ref["position"][inside], atol=0.05)


def test_png_and_exr_round_trip(tmp_path, face, photo_camera, float_renderer):
    from facerelight.io.images import read_linear, write_exr, write_png

    img = float_renderer.render(face, photo_camera, [fr.Light(direction=(0, 0, 1))], shadows=False)
    write_exr(tmp_path / "a.exr", img)
    write_png(tmp_path / "a.png", img)
    back = read_linear(tmp_path / "a.exr")
    np.testing.assert_array_equal(back, img[..., :3])
    png = read_linear(tmp_path / "a.png")
    # 8-bit sRGB: within half a code value after decoding.
    assert np.abs(png - np.clip(img[..., :3], 0, 1)).max() < 0.01
    assert not list(tmp_path.glob(".*tmp"))


def test_adapter_summary(renderer):
    a = renderer.adapter
    assert a["backend"] == "Vulkan"
    assert a["name"]
