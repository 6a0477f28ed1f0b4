"""The GGX specular lobe and Burley's diffuse beside the paper's Phong, value
by value against the numpy reference (tests/reference.py), on every path:
per-pixel forward and deferred, per-vertex, the 8-bit target with its
doubling passes and the float one, with shadows and with a detail texture.

GGX: S_l S_m pi D V F n.l with the GGX distribution D (width alpha =
roughness), the height-correlated Smith visibility V and Schlick's Fresnel F
from f0. Burley: Lambert's D_l D_m (n.l) times (1 + (F_D90 - 1)(1 - n.l)^5)
(1 + (F_D90 - 1)(1 - n.v)^5), F_D90 = 0.5 + 2 sqrt(roughness) (v.h)^2.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.ndimage import binary_erosion

import facerelight as fr
from facerelight.errors import InputError
from reference import ggx_specular, phong, raycast, uv_sphere

# (specular model, diffuse model, roughness): Burley shows most when rough.
MODELS = [("ggx", "lambert", 0.4), ("phong", "burley", 0.9), ("ggx", "burley", 0.6)]
MODEL_IDS = ["ggx", "burley", "ggx+burley"]

SPHERE = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=96, segments=192)
SPHERE_CAMERA = fr.Camera.look_at(
    eye=(40, 60, 300), target=(0, 0, 0), fov_y_deg=25, size=(160, 128)
)
SPHERE_LIGHTS = [
    fr.Light(position=(200.0, 150.0, 250.0), color=(0.9, 0.8, 0.7), power=1.0),
    fr.Light(direction=(-1.0, 0.3, 0.5), color=(0.2, 0.3, 0.5), power=0.8),
    # A rim light from behind: v.h down to about 0.35, where Fresnel rises.
    fr.Light(direction=(-0.6, 0.2, -0.8), color=(0.5, 0.5, 0.5)),
]
AMBIENT = (0.05, 0.04, 0.03)

# The frames these tests compare with references that cast no shadows.
NO_SHADOWS = dict(shadows=False, pcf_radius=0)


def _material(
    specular_model: str, diffuse_model: str, roughness: float = 0.4, **kw: float
) -> fr.Material:
    # A specular intensity that makes the lobe visible (the fitted i_s of a
    # GGX lobe absorbs its units, as D_m does Lambert's 1 / pi).
    args = dict(
        ambient=(0.3, 0.2, 0.1),
        diffuse=(0.6, 0.5, 0.4),
        specular=(1.5, 1.5, 1.5),
        shininess=12.0,
        roughness=roughness,
    )
    args.update(kw)
    return fr.Material(specular_model=specular_model, diffuse_model=diffuse_model, **args)


@pytest.fixture(scope="module")
def sphere_rays():
    return raycast(SPHERE, SPHERE_CAMERA)


def _expected(rc, material):
    return phong(
        rc["position"], rc["normal"], SPHERE_CAMERA.centre, SPHERE_LIGHTS, material, AMBIENT
    )


@pytest.mark.parametrize("shading", ["forward", "deferred"])
@pytest.mark.parametrize("models", MODELS, ids=MODEL_IDS)
def test_sphere_matches_the_reference_per_pixel(sphere_rays, models, shading):
    """Float target, per pixel, forward and deferred: the Phong test's
    tolerances (tests/test_render.py), relative above 1 (half floats); and
    the model differs from Phong's image where the check has power."""
    material = _material(*models)
    r = fr.Renderer(size=SPHERE_CAMERA.size, target="rgba16f")
    img = r.render(
        SPHERE,
        SPHERE_CAMERA,
        SPHERE_LIGHTS,
        material,
        ambient=AMBIENT,
        shading=shading,
        **NO_SHADOWS,
    )
    assert r.last_plan["deferred"] == (shading == "deferred")
    expected = _expected(sphere_rays, material)
    inside = binary_erosion(sphere_rays["hit"], iterations=2)
    err = np.abs(img[..., :3][inside] - expected[inside]) / np.maximum(expected[inside], 1.0)
    assert np.median(err) < 1e-3
    assert np.percentile(err, 99.5) < 4e-3
    paper = _expected(sphere_rays, _material("phong", "lambert"))
    assert np.abs(paper - expected)[inside].max() > 0.05


@pytest.mark.parametrize("models", MODELS, ids=MODEL_IDS)
def test_eight_bit_target_with_doubling_matches_the_reference(sphere_rays, models):
    """The 8-bit target with the planner's doubling passes: min(1, the
    reference) to half a step of 2^n / 255 (and interpolation); the float
    image's brightest pixel is within 2^n, so nothing clipped before the
    passes. (A rougher, dimmer lobe than above: the doubling count covers
    the lobe's peak at grazing angles, 1 / (2 pi alpha^3) S_l S_m, and each
    pass costs the 8-bit target a bit.)"""
    material = _material(models[0], models[1], max(models[2], 0.6), specular=(0.6,) * 3)
    byte = fr.Renderer(size=SPHERE_CAMERA.size, target="rgba8")
    img = byte.render(
        SPHERE,
        SPHERE_CAMERA,
        SPHERE_LIGHTS,
        material,
        ambient=AMBIENT,
        paper_doubling=True,
        **NO_SHADOWS,
    )
    n = byte.last_plan["doubling_passes"]
    assert n >= 1
    expected = _expected(sphere_rays, material)
    inside = binary_erosion(sphere_rays["hit"], iterations=2)
    assert expected[inside].max() <= 2.0**n
    err = np.abs(img[..., :3][inside] - np.minimum(expected[inside], 1.0))
    step = 2.0**n / 255.0
    assert np.median(err) < step / 2 + 1e-3
    assert np.percentile(err, 99.5) < step / 2 + 4e-3


@pytest.mark.parametrize("models", MODELS, ids=MODEL_IDS)
def test_per_vertex_lighting_is_the_model_at_the_vertices_interpolated(models):
    """Gouraud shading of the model: the reference at the vertices,
    interpolated with the ray caster's barycentrics (as the Phong per-vertex
    test, tests/test_shading_terms.py)."""
    from test_shading_terms import _barycentrics

    sphere = uv_sphere(50.0, (0.0, 0.0, 0.0), rings=16, segments=32)
    cam = fr.Camera.look_at(eye=(0, 0, 300), target=(0, 0, 0), fov_y_deg=22, size=(128, 128))
    lights = [fr.Light(position=(150.0, 100.0, 300.0))]
    material = _material(*models)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    vertex = r.render(
        sphere, cam, lights, material, ambient=AMBIENT, lighting="vertex", **NO_SHADOWS
    )[..., :3]
    rc = raycast(sphere, cam)
    at_vertices = phong(
        sphere.positions.astype(np.float64),
        sphere.normals.astype(np.float64),
        cam.centre,
        lights,
        material,
        AMBIENT,
    )
    tri = np.where(rc["hit"], rc["triangle"], 0)
    bary = _barycentrics(sphere, tri, rc["position"])
    gouraud = np.einsum("hwk,hwkc->hwc", bary, at_vertices[sphere.indices.astype(np.int64)[tri]])
    inner = binary_erosion(rc["hit"], iterations=2)
    assert inner.sum() > 5000
    assert (np.abs(vertex - gouraud)[inner] / np.maximum(gouraud[inner], 1.0)).max() < 2e-3
    per_pixel = phong(rc["position"], rc["normal"], cam.centre, lights, material, AMBIENT)
    assert np.abs(gouraud - per_pixel)[inner].max() > 0.02


@pytest.mark.parametrize("models", MODELS, ids=MODEL_IDS)
def test_sample_face_matches_the_reference(face, photo_camera, models):
    cam = photo_camera.resized(256, 256)
    lights = [fr.Light(position=(600.0, 300.0, 2400.0), color=(1.0, 0.95, 0.9))]
    material = fr.Material(
        ambient=(0.7, 0.5, 0.4),
        diffuse=(0.7, 0.5, 0.4),
        specular=(0.8, 0.8, 0.8),
        specular_model=models[0],
        diffuse_model=models[1],
        roughness=models[2],
    )
    r = fr.Renderer(size=cam.size, target="rgba16f")
    img = r.render(face, cam, lights, material, ambient=(0.02, 0.02, 0.02), **NO_SHADOWS)
    rc = raycast(face, cam)
    expected = phong(rc["position"], rc["normal"], cam.centre, lights, material, (0.02,) * 3)
    inside = binary_erosion(rc["hit"], iterations=2)
    err = np.abs(img[..., :3][inside] - expected[inside])
    assert inside.sum() > 10000
    assert np.median(err) < 1e-3
    # A few pixels straddle creases where the two rasterizers pick different triangles.
    assert np.percentile(err, 99) < 1e-2


@pytest.mark.parametrize("shading", ["forward", "deferred"])
def test_shadows_and_detail_apply_to_the_new_models(face, photo_camera, shading):
    """A light from the side with shadows: the visibility the GGX + Burley
    frame shows (its light term with shadows over without) is the Phong
    frame's, so the shadow maps gate the new terms as they gate Phong's; a
    detail texture multiplies the new models' shade."""
    cam = photo_camera.resized(192, 192)
    lights = [fr.Light(position=(-1500.0, 200.0, 900.0))]
    zero = (0.0, 0.0, 0.0)
    r = fr.Renderer(size=cam.size, target="rgba16f")
    vis = {}
    for models in [("phong", "lambert"), ("ggx", "burley")]:
        m = fr.Material(
            ambient=zero,
            diffuse=(0.6, 0.45, 0.35),
            specular=(0.5,) * 3,
            shininess=8.0,
            specular_model=models[0],
            diffuse_model=models[1],
        )
        kw = dict(ambient=zero, shading=shading)
        lit = r.render(face, cam, lights, m, **kw, **NO_SHADOWS)[..., 0]
        shadowed = r.render(face, cam, lights, m, shadows=True, **kw)[..., 0]
        assert r.last_plan["shadow_layers"]
        vis[models] = np.where(lit > 0.02, shadowed / np.maximum(lit, 1e-6), np.nan)
        if models[0] == "ggx":
            detail = np.full((8, 8, 3), 0.6, np.float32)
            dimmed = r.render(face, cam, lights, m, detail=detail, **kw, **NO_SHADOWS)[..., 0]
            np.testing.assert_allclose(dimmed[lit > 0.02], 0.6 * lit[lit > 0.02], rtol=3e-3)
    both = np.isfinite(vis["phong", "lambert"]) & np.isfinite(vis["ggx", "burley"])
    shade = vis["phong", "lambert"][both]
    assert (shade < 0.5).mean() > 0.02  # the case has shadows
    assert np.abs(vis["ggx", "burley"][both] - shade).max() < 0.02


def test_default_material_is_the_phong_image_bit_for_bit(face, photo_camera):
    """The new material values do not reach the Phong frame: the default
    models with other roughness and f0 render the default's image exactly,
    on every path and both targets. (The default frame's image is the one
    before the models were added, compared bit for bit at the change.)"""
    cam = photo_camera.resized(128, 128)
    lights = [fr.Light(position=(600.0, 300.0, 2400.0)), fr.Light(direction=(-1.0, 0.2, 0.4))]
    base = fr.Material.skin((0.7, 0.5, 0.4), specular_intensity=0.4, shininess=6.0)
    other = dataclasses.replace(base, roughness=0.9, f0=0.6)
    ggx = dataclasses.replace(base, specular_model="ggx")
    for target in ("rgba8", "rgba16f"):
        r = fr.Renderer(size=cam.size, target=target)
        for kw in (
            dict(shading="forward"),
            dict(shading="deferred", shadows=True),
            dict(lighting="vertex"),
        ):
            a = r.render(face, cam, lights, base, **{**NO_SHADOWS, **kw})
            assert np.array_equal(a, r.render(face, cam, lights, other, **{**NO_SHADOWS, **kw})), (
                target,
                kw,
            )
            assert not np.array_equal(a, r.render(face, cam, lights, ggx, **{**NO_SHADOWS, **kw}))


def _plane() -> fr.Mesh:
    # In front of the camera at 75 degrees (the reference skips a triangle
    # with a corner behind it); no diagonal through the origin.
    x0, x1, y0, y1 = -200.0, 170.0, -130.0, 160.0
    return fr.Mesh(
        np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], np.float32),
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
        np.tile([[0.0, 0.0, 1.0]], (4, 1)).astype(np.float32),
    )


def _mirror_setup(theta_deg: float) -> tuple[fr.Camera, list[fr.Light]]:
    """The camera theta from the plane's normal looking at the origin, a
    directional light mirrored about the normal: at the origin h = n."""
    t = math.radians(theta_deg)
    eye = (300.0 * math.sin(t), 0.0, 300.0 * math.cos(t))
    cam = fr.Camera.look_at(eye=eye, target=(0, 0, 0), fov_y_deg=6, size=(33, 33))
    return cam, [fr.Light(direction=(-math.sin(t), 0.0, math.cos(t)))]


def test_grazing_highlight_rises_with_fresnel():
    """The mirror-direction peak (n.h = 1, the same D) of a plane lit from the
    side and seen at 75 degrees from its normal, against normal incidence:
    Phong's peak is S_l S_m at both; GGX's rises (G F / (4 n.v) grows), and
    with skin's f0 = 0.028 by the factor Schlick's F(cos 75) / f0 more than
    with F = 1 at every angle (f0 = 1): Fresnel raises grazing highlights."""
    plane = _plane()
    zero = (0.0, 0.0, 0.0)
    peak = {}
    for model, f0 in [("phong", 0.028), ("ggx", 0.028), ("ggx", 1.0)]:
        m = fr.Material(
            ambient=zero,
            diffuse=zero,
            specular=(0.2,) * 3,
            shininess=20.0,
            specular_model=model,
            roughness=0.35,
            f0=f0,
        )
        for theta in (0.0, 75.0):
            cam, lights = _mirror_setup(theta)
            r = fr.Renderer(size=cam.size, target="rgba16f")
            img = r.render(plane, cam, lights, m, ambient=zero, **NO_SHADOWS)[..., 0]
            rc = raycast(plane, cam)
            hit = rc["hit"]
            assert hit.mean() > 0.95 and hit[16, 16]
            l_vec = np.broadcast_to(np.asarray(lights[0].direction), rc["position"].shape)
            l_vec = l_vec / np.linalg.norm(l_vec, axis=-1, keepdims=True)
            v = cam.centre - np.where(hit[..., None], rc["position"], 0.0)
            v /= np.linalg.norm(v, axis=-1, keepdims=True)
            n = np.broadcast_to([0.0, 0.0, 1.0], v.shape)
            expected = phong(rc["position"], n, cam.centre, lights, m)[..., 0]
            np.testing.assert_allclose(img[hit], expected[hit], rtol=5e-3, atol=1e-4)
            if model == "ggx":
                # The reference is the formula at the centre pixel (h = n there).
                ggx = 0.2 * ggx_specular(n, v, l_vec, 0.35, f0)[..., 0]
                np.testing.assert_allclose(expected[hit], ggx[hit], rtol=1e-12)
            peak[model, f0, theta] = float(img[16, 16])
    assert peak["phong", 0.028, 75.0] == pytest.approx(peak["phong", 0.028, 0.0], rel=0.01)
    rise = peak["ggx", 0.028, 75.0] / peak["ggx", 0.028, 0.0]
    rise_without_fresnel = peak["ggx", 1.0, 75.0] / peak["ggx", 1.0, 0.0]
    assert rise > 5.0
    c = math.cos(math.radians(75.0))
    fresnel = (0.028 + 0.972 * (1 - c) ** 5) / 0.028
    assert fresnel > 8.0
    assert rise / rise_without_fresnel == pytest.approx(fresnel, rel=0.03)


def test_doubling_on_a_grazing_ggx_peak_loses_nothing_but_steps():
    """A lobe seen and lit near grazing (80 degrees) peaks far above what
    Phong's bound D_l D_m + S_l S_m = 1.7 covers. The planner counts the
    doubling passes from the models' peak over the mesh's samples seen from
    the camera (fewer than the analytic bound's 6), and a pixel brighter
    than their cover clips where the 8-bit frame clips it anyway: the 8-bit
    image is min(1, the float image) to half a step."""
    plane = _plane()
    m = fr.Material(
        ambient=(0.0,) * 3,
        diffuse=(0.2,) * 3,
        specular=(1.5,) * 3,
        specular_model="ggx",
        roughness=0.25,
    )
    cam, lights = _mirror_setup(80.0)
    half = fr.Renderer(size=cam.size, target="rgba16f")
    exact = half.render(plane, cam, lights, m, ambient=(0.0,) * 3, **NO_SHADOWS)[..., :3]
    byte = fr.Renderer(size=cam.size, target="rgba8")
    paper = dict(ambient=(0.0,) * 3, paper_doubling=True, **NO_SHADOWS)
    img = byte.render(plane, cam, lights, m, **paper)[..., :3]
    n = byte.last_plan["doubling_passes"]
    assert exact.max() > 2.0
    assert n < 6
    blind = byte.plan(plane, lights, m, **paper)
    assert blind["doubling_passes"] == 6  # no camera: the analytic bound
    step = 2.0**n / 255.0
    assert np.abs(img - np.minimum(exact, 1.0)).max() <= step / 2 + 2e-3


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        (dict(specular_model="blinn"), "material.specular_model"),
        (dict(diffuse_model="oren-nayar"), "material.diffuse_model"),
        (dict(roughness=0.0), "material.roughness"),
        (dict(roughness=1.5), "material.roughness"),
        (dict(roughness=float("nan")), "material.roughness"),
        (dict(f0=-0.1), "material.f0"),
        (dict(f0=1.2), "material.f0"),
        (dict(f0=float("inf")), "material.f0"),
    ],
)
def test_material_refuses_bad_model_values(kw, name):
    with pytest.raises(InputError, match=name):
        fr.Material(**kw)


def test_material_refuses_non_string_models_and_non_numbers():
    for kw in (dict(specular_model=1), dict(roughness="0.5"), dict(f0=True)):
        with pytest.raises(TypeError, match="material"):
            fr.Material(**kw)


def test_eye_highlights_stay_phong_under_a_ggx_face():
    """The eye pass (section 5) keeps its own Phong material whatever the
    face's models: the cornea's highlight (frame with eyes less frame
    without) over a GGX + Burley face is the one over a Phong face."""
    card = fr.Mesh(
        np.array([[-20, -20, -10], [20, -20, -10], [20, 20, -10], [-20, 20, -10]], np.float32),
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
    )
    cam = fr.Camera.look_at(eye=(0, 0, 40), target=(0, 0, 0), fov_y_deg=8, size=(96, 96))
    r = fr.Renderer(size=cam.size, target="rgba16f")
    eyes = r.upload_eyes(np.zeros((1, 3)), (0.0, 0.0, 1.0), radius=7.8)
    lights = [fr.Light(position=(30.0, 20.0, 100.0))]
    terms = []
    for models in [("phong", "lambert"), ("ggx", "burley")]:
        m = fr.Material(
            ambient=(0, 0, 0),
            diffuse=(0.5, 0.5, 0.5),
            specular=(0.2, 0.2, 0.2),
            specular_model=models[0],
            diffuse_model=models[1],
        )
        with_eyes = r.render(card, cam, lights, m, eyes=eyes, **NO_SHADOWS)
        assert r.last_plan["eyes"]
        terms.append(with_eyes - r.render(card, cam, lights, m, **NO_SHADOWS))
    assert terms[0].max() > 0.5
    np.testing.assert_allclose(terms[1], terms[0], atol=2e-3)


# A uniform sky as lights: a Fibonacci sphere of directions, each light the
# irradiance 4 / count (a radiance of 1 / pi, irradiance 1 on every surface,
# in flash units). Drawn 8 lights a frame and summed on the float target.
SKY_LIGHTS = 512


def _sky(count: int = SKY_LIGHTS) -> list[fr.Light]:
    i = np.arange(count) + 0.5
    y = 1.0 - 2.0 * i / count
    r = np.sqrt(1.0 - y * y)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    dirs = np.stack([r * np.sin(phi), y, r * np.cos(phi)], axis=1)
    return [fr.Light(direction=tuple(d), power=4.0 / count, casts_shadow=False) for d in dirs]


def _under_the_sky(material: fr.Material) -> np.ndarray:
    r = fr.Renderer(size=SPHERE_CAMERA.size, target="rgba16f")
    sky = _sky()
    total = np.zeros(SPHERE_CAMERA.size[::-1], np.float64)
    for k in range(0, len(sky), fr.MAX_LIGHTS):
        frame = r.render(SPHERE, SPHERE_CAMERA, sky[k : k + fr.MAX_LIGHTS], material, **NO_SHADOWS)
        total += frame[..., 0]
    return total


def _n_dot_v(rc) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        n = rc["normal"] / np.linalg.norm(rc["normal"], axis=-1, keepdims=True)
        v = SPHERE_CAMERA.centre - rc["position"]
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
    return np.nan_to_num((n * v).sum(-1))


def _seen(rc) -> tuple[np.ndarray, np.ndarray]:
    """The sphere's pixels away from its outline and from grazing views, and
    every pixel's n.v."""
    n_dot_v = _n_dot_v(rc)
    return binary_erosion(rc["hit"], iterations=2) & (n_dot_v > 0.3), n_dot_v


def test_the_lights_of_the_sky_give_every_normal_irradiance_one(sphere_rays):
    """The furnace's sky below: a white Lambert sphere under it reflects 1
    at every pixel (to 0.17 % here), so its lights sum to a uniform sky."""
    seen, _ = _seen(sphere_rays)
    lambert = fr.Material(ambient=(0, 0, 0), diffuse=(1, 1, 1), specular=(0, 0, 0))
    np.testing.assert_allclose(_under_the_sky(lambert)[seen], 1.0, atol=3e-3)


@pytest.mark.parametrize("roughness", [0.3, 0.6, 1.0])
def test_ggx_lobe_passes_the_white_furnace(sphere_rays, roughness):
    """A sphere of GGX with F0 = 1 and no diffuse term under a uniform sky of
    irradiance 1 reflects, at each pixel, the lobe's directional albedo at
    its n.v: the library's lobe (facerelight.acquisition.shading) integrated
    numerically, at most 1. The shader's lobe is pi D V F n.l with the pi of
    D cancelled by hand (phong.wgsl's reflectance()), so a normalisation
    lost there (a pi kept, alpha for alpha^2 in D, V without its 1/2) moves
    every pixel by a factor of 1.5 or more at one of these roughnesses at
    least (alpha for alpha^2 only below 1), far outside the 1 % allowed. The 512
    lights sample the sky: the same sum of the library's own terms is within
    0.6 % of the integral for the sharpest lobe here, 0.3 % for the others."""
    from facerelight.acquisition.shading import ShadingModel
    from test_microfacet import lobe_albedo

    seen, n_dot_v = _seen(sphere_rays)
    white = fr.Material(
        ambient=(0, 0, 0),
        diffuse=(0, 0, 0),
        specular=(1, 1, 1),
        specular_model="ggx",
        roughness=roughness,
        f0=1.0,
    )
    img = _under_the_sky(white)
    model = ShadingModel("ggx", "lambert", roughness=roughness, f0=1.0)
    grid = np.linspace(0.3, 1.0, 36)
    albedo = np.interp(n_dot_v[seen], grid, [lobe_albedo(model, float(c)) for c in grid])
    assert albedo.max() <= 1.0
    np.testing.assert_allclose(img[seen], albedo, rtol=0.01)
    assert img[seen].max() <= 1.0 + 2e-3
