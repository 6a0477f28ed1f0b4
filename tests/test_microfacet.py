"""The microfacet skin model (facerelight.acquisition.shading), its roughness fit and the
rule that chooses it over Phong (facerelight.acquisition.model_choice), and its asset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facerelight.acquisition.fit import FitSamples, _flash_terms, fit_skin, phong_flash
from facerelight.acquisition.model_choice import (
    ROUGHNESS_RANGE,
    choose_model,
    fit_roughness,
    microfacet_terms,
)
from facerelight.acquisition.shading import (
    SKIN_F0,
    ShadingModel,
    ggx_distribution,
    light_factors,
    shade,
)
from facerelight.errors import AssetError, InputError
from facerelight.io.asset import RelightableFace

CAMERA = np.array([0.0, 0.0, 2500.0])
FLASH = np.array([0.0, 40.0, 2500.0])
FLASH_RGB = np.array([1.0, 0.95, 0.88])
AMBIENT = np.array([0.01, 0.011, 0.013])
SKIN = np.array([0.45, 0.28, 0.13])


def grid_sphere(side: int = 160, radius: float = 80.0):
    """The camera-facing half of a sphere sampled on an image grid (orthographic
    look from +z), with each point's flat pixel index."""
    ys, xs = np.mgrid[0:side, 0:side]
    u = (xs + 0.5) / side * 2.0 - 1.0
    w = (ys + 0.5) / side * 2.0 - 1.0
    inside = u * u + w * w < 0.995
    nz = np.sqrt(np.clip(1.0 - u * u - w * w, 0.0, 1.0))
    normals = np.stack([u, -w, nz], -1)[inside]
    return normals, radius * normals, np.flatnonzero(inside.reshape(-1)), side


def one_point(n, to_light, v):
    """The module's equations for one point, written out plainly."""
    alpha, f0 = 0.2, SKIN_F0
    h = (to_light + v) / np.linalg.norm(to_light + v)
    nl, nv, nh, vh = n @ to_light, n @ v, n @ h, v @ h
    a2 = alpha**2
    d = a2 / (math.pi * (nh**2 * (a2 - 1) + 1) ** 2)
    lam = nl * math.sqrt(a2 + (1 - a2) * nv**2) + nv * math.sqrt(a2 + (1 - a2) * nl**2)
    g = 2 * nl * nv / lam
    f = f0 + (1 - f0) * (1 - vh) ** 5
    spec = math.pi * d * g * f / (4 * nl * nv) * nl
    f90 = 0.5 + 2 * math.sqrt(alpha) * vh**2
    diff = nl * (1 + (f90 - 1) * (1 - nl) ** 5) * (1 + (f90 - 1) * (1 - nv) ** 5)
    return diff, spec


def test_ggx_burley_factors_match_the_written_out_equations() -> None:
    rng = np.random.default_rng(3)
    model = ShadingModel("ggx", "burley", roughness=0.2)
    for _ in range(20):
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        n[2] = abs(n[2])
        p = rng.standard_normal(3) * 10.0
        light = np.array([800.0, 300.0, 900.0]) * rng.uniform(0.5, 1.5)
        fd, fs = light_factors(model, n[None], p[None], CAMERA, light)
        l_dir = (light - p) / np.linalg.norm(light - p)
        v_dir = (CAMERA - p) / np.linalg.norm(CAMERA - p)
        if n @ l_dir <= 1e-4 or n @ v_dir <= 1e-4:
            assert fd[0] == 0.0 or n @ l_dir > 1e-4
            continue
        diff, spec = one_point(n, l_dir, v_dir)
        assert fd[0] == pytest.approx(diff, rel=1e-9)
        assert fs[0] == pytest.approx(spec, rel=1e-9)


def _half_angles(alpha: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Polar angles of half vectors over [0, pi/2) and each one's width in
    angle: midpoints in u with tan(theta) = alpha tan(u), a change of
    variable that spreads the samples over the lobe whatever its width."""
    u = (np.arange(samples) + 0.5) / samples * (math.pi / 2)
    t = np.tan(u)
    theta = np.arctan(alpha * t)
    width = alpha / (np.cos(u) ** 2 * (1.0 + (alpha * t) ** 2)) * (math.pi / 2 / samples)
    return theta, width


def lobe_albedo(model: ShadingModel, n_dot_v: float, samples: int = 256) -> float:
    """The directional albedo of the library's specular term at n.v: the
    integral of Fs / pi over the light directions, Fs = pi D V F n.l of
    :func:`light_factors` (what a uniform sky of irradiance 1 in flash
    units, radiance 1 / pi, gives the specular term), by quadrature over half
    vectors h (l = 2 (v.h) h - v, d omega_l = 4 (v.h) d omega_h).

    light_factors takes one light a call, so the points take the turns:
    point j is the surface (normal n, eye along v) reflected by the mirror
    that takes l_j to the one light; a mirror keeps every dot product, all
    the terms depend on."""
    theta, width = _half_angles(model.roughness, samples)
    phi = (np.arange(2 * samples) + 0.5) / (2 * samples) * (2 * math.pi)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    h = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    d_omega_h = (np.sin(t) * width[:, None] * (math.pi / samples)).ravel()
    n = np.array([0.0, 0.0, 1.0])
    v = np.array([math.sqrt(1.0 - n_dot_v * n_dot_v), 0.0, n_dot_v])
    vh = h @ v
    to_light = 2.0 * vh[:, None] * h - v
    up = (vh > 0.0) & (to_light[:, 2] > 0.0)
    to_light, vh, d_omega_h = to_light[up], vh[up], d_omega_h[up]
    light = np.array([0.0, 0.0, 1.0])
    axis = to_light - light
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where(length > 1e-12, axis / np.maximum(length, 1e-300), 0.0)

    def mirrored(x: np.ndarray) -> np.ndarray:
        return x - 2.0 * (axis @ x)[:, None] * axis

    # The eye at the origin, each point one unit from it along -v_j.
    _, fs = light_factors(model, mirrored(n), -mirrored(v), np.zeros(3), light_direction=light)
    return float((fs / math.pi * 4.0 * vh * d_omega_h).sum())


@pytest.mark.parametrize("alpha", [0.002, 0.02, 0.1, 0.3, 0.6, 1.0])
def test_ggx_distribution_is_normalised(alpha: float) -> None:
    """The projected area of the microfacets is the macro surface's: the
    library's D (the one light_factors evaluates) gives
    integral of D(h) (n.h) over the hemisphere = 1 at every width."""
    theta, width = _half_angles(alpha, 2000)
    c = np.cos(theta)
    area = 2.0 * math.pi * float((ggx_distribution(c, alpha) * c * np.sin(theta) * width).sum())
    assert area == pytest.approx(1.0, abs=1e-6)


def test_ggx_lobe_reflects_at_most_the_light_it_receives() -> None:
    """The full lobe (D, the Smith visibility, Fresnel) of light_factors with
    F0 = 1: its directional albedo is at most 1 at every roughness and n.v
    (no energy made), nearly 1 for a near mirror seen from the front, and
    falls with roughness (the single-scattering lobe loses what the
    microfacets mask); Schlick's Fresnel from skin's F0 only takes away."""
    for alpha in (0.02, 0.1, 0.3, 0.6, 1.0):
        white = ShadingModel("ggx", "lambert", roughness=alpha, f0=1.0)
        skin = ShadingModel("ggx", "lambert", roughness=alpha)
        for n_dot_v in (1.0, 0.8, 0.5, 0.2, 0.05):
            e = lobe_albedo(white, n_dot_v)
            assert 0.0 < e <= 1.0 + 1e-6, (alpha, n_dot_v, e)
            assert lobe_albedo(skin, n_dot_v) < e
    for n_dot_v in (1.0, 0.8, 0.5):
        assert lobe_albedo(ShadingModel("ggx", roughness=0.02, f0=1.0), n_dot_v) > 0.995
    frontal = [lobe_albedo(ShadingModel("ggx", roughness=a, f0=1.0), 1.0) for a in (0.1, 0.3, 1.0)]
    assert frontal[0] > frontal[1] > frontal[2] > 0.2


def test_phong_factors_are_the_fit_s() -> None:
    normals, positions, _, _ = grid_sphere(40)
    fd, fs = light_factors(ShadingModel(shininess=10.4), normals, positions, CAMERA, FLASH)
    d0, s0 = _flash_terms(normals, positions, CAMERA, FLASH, 10.4)
    lit = d0 > 1e-4
    np.testing.assert_allclose(fd[lit], d0[lit], rtol=1e-12)
    np.testing.assert_allclose(fs[lit], s0[lit], rtol=1e-9, atol=1e-15)


def test_fresnel_raises_the_lobe_towards_grazing() -> None:
    """Under a light opposite the camera (a rim light) the specular term at a
    point turned half-way exceeds F0's share: Schlick's Fresnel, which Phong lacks."""
    model = ShadingModel("ggx", "lambert", roughness=0.2)
    n = np.array([[0.0, 0.0, 1.0]])
    p = np.zeros((1, 3))
    grazing = np.array([0.0, math.sin(1.4), math.cos(1.4)])
    eye = 1000.0 * np.array([0.0, -math.sin(1.4), math.cos(1.4)])
    _, fs = light_factors(model, n, p, eye, light_direction=grazing)
    f0_only = ShadingModel("ggx", "lambert", roughness=0.2, f0=1.0)
    _, fs1 = light_factors(f0_only, n, p, eye, light_direction=grazing)
    fresnel = fs[0] / fs1[0]
    assert fresnel > 5 * SKIN_F0


def test_bad_model_names_are_refused() -> None:
    with pytest.raises(InputError, match="specular_model"):
        ShadingModel("blinn")
    with pytest.raises(InputError, match="diffuse_model"):
        ShadingModel("ggx", "oren")
    with pytest.raises(InputError, match="roughness"):
        ShadingModel("ggx", roughness=0.0)


def synthetic(
    model: ShadingModel,
    i_s: float,
    k: float = 1.0,
    noise: float = 0.01,
    seed: int = 0,
    skin: np.ndarray = SKIN,
    flash_at: np.ndarray = FLASH,
    flash_rgb: np.ndarray = FLASH_RGB,
) -> tuple[FitSamples, np.ndarray, int]:
    normals, positions, index, side = grid_sphere()
    flash = [(flash_at, None, flash_rgb, 0.0)]
    photo = shade(model, normals, positions, CAMERA, flash, k * AMBIENT, skin, i_s)
    rng = np.random.default_rng(seed)
    # A multiplicative texture the models cannot explain (the detail).
    photo = photo * (1.0 + noise * rng.standard_normal(photo.shape))
    photo = np.clip(photo, 0, None)
    samples = FitSamples(normals, positions, photo, CAMERA, flash_at, flash_rgb, AMBIENT)
    return samples, index, side


def test_roughness_is_recovered_from_a_ggx_photo() -> None:
    truth = ShadingModel("ggx", "burley", roughness=0.18)
    samples, _, _ = synthetic(truth, i_s=1.2)
    rough = fit_roughness(samples, "burley")
    assert rough.inside
    assert rough.alpha == pytest.approx(0.18, rel=0.05)
    # The fit at that roughness recovers the skin colour and the lobe's intensity.
    np.testing.assert_allclose(rough.theta[:3], SKIN, rtol=0.02)
    assert rough.theta[3] == pytest.approx(1.2, rel=0.1)


@pytest.mark.parametrize(
    ("skin", "flash_at", "flash_rgb", "alpha"),
    [
        # darker skin, a warm flash
        (np.array([0.12, 0.07, 0.04]), FLASH, np.array([1.0, 0.85, 0.7]), 0.25),
        # a flash 15 degrees off the lens, a smoother skin
        (SKIN, np.array([0.0, 670.0, 2410.0]), FLASH_RGB, 0.12),
    ],
)
def test_the_rule_and_the_roughness_hold_for_other_skins_and_flashes(
    skin, flash_at, flash_rgb, alpha
) -> None:
    truth = ShadingModel("ggx", "burley", roughness=alpha)
    samples, index, side = synthetic(
        truth, i_s=0.4 if skin[0] < 0.2 else 1.2, skin=skin, flash_at=flash_at, flash_rgb=flash_rgb
    )
    choice = choose_model(samples, index, side, shininess=10.0)
    assert choice.name == "ggx", choice.evidence
    assert choice.model.roughness == pytest.approx(alpha, rel=0.08)


def test_fit_skin_with_microfacet_terms_recovers_the_parameters() -> None:
    truth = ShadingModel("ggx", "burley", roughness=0.18)
    samples, _, _ = synthetic(truth, i_s=1.2, k=1.1, noise=0.0)
    fit = fit_skin(samples, 1.0, terms=microfacet_terms(truth), joint_polish=True)
    np.testing.assert_allclose(fit.skin_rgb, SKIN, rtol=2e-3)
    assert fit.specular_intensity == pytest.approx(1.2, rel=5e-3)


def test_the_rule_keeps_ggx_on_a_ggx_photo_and_phong_on_a_phong_photo() -> None:
    truth = ShadingModel("ggx", "burley", roughness=0.18)
    samples, index, side = synthetic(truth, i_s=1.2)
    choice = choose_model(samples, index, side, shininess=10.0)
    assert choice.name == "ggx", choice.evidence
    assert choice.evidence["heldout_mse_luv"]["ggx"] < choice.evidence["heldout_mse_luv"]["phong"]
    # A sharp Phong lobe with a strong peak, which the GGX lobe's shape cannot take.
    normals, positions, index, side = grid_sphere()
    photo = phong_flash(normals, positions, CAMERA, FLASH, FLASH_RGB, AMBIENT, SKIN, 0.6, 4.0)
    rng = np.random.default_rng(1)
    photo = photo * (1.0 + 0.01 * rng.standard_normal(photo.shape))
    samples = FitSamples(normals, positions, photo, CAMERA, FLASH, FLASH_RGB, AMBIENT)
    choice = choose_model(samples, index, side, shininess=4.0)
    assert choice.name == "phong", choice.evidence
    assert choice.evidence["z"] < -3.0


@pytest.mark.parametrize("alpha", [0.015, 0.99])
def test_a_roughness_at_an_end_of_its_range_falls_back_to_phong(alpha: float) -> None:
    """A lobe sharper or broader than ROUGHNESS_RANGE holds: the fit ends at
    the range's edge, where the photo no longer constrains it, and the rule
    keeps Phong although GGX fits the held-out blocks far better (z > 1)."""
    truth = ShadingModel("ggx", "burley", roughness=alpha)
    samples, index, side = synthetic(truth, i_s=1.2)
    choice = choose_model(samples, index, side, shininess=10.0)
    lo, hi = ROUGHNESS_RANGE
    assert not choice.evidence["roughness_inside"]
    assert min(choice.evidence["roughness"] / lo, hi / choice.evidence["roughness"]) < 1.05
    assert choice.evidence["z"] > 1.0
    assert choice.name == "phong" and choice.model.specular == "phong", choice.evidence


def _face(shading: ShadingModel) -> RelightableFace:
    from facerelight.camera import Camera
    from facerelight.lights import Material
    from facerelight.mesh import Mesh

    mesh = Mesh(
        positions=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32),
        normals=np.array([[0, 0, 1]] * 3, np.float32),
        indices=np.array([[0, 1, 2]], np.uint32),
        uvs=np.array([[0, 0], [1, 0], [0, 1]], np.float32),
    )
    cam = Camera(
        K=np.array([[100.0, 0, 8], [0, 100.0, 8], [0, 0, 1]]),
        R=np.diag([1.0, -1.0, -1.0]),
        t=np.array([0.0, 0.0, 500.0]),
        width=16,
        height=16,
    )
    return RelightableFace(
        mesh=mesh,
        detail=np.ones((4, 4, 3), np.float32),
        material=Material.skin((0.4, 0.3, 0.2), 1.1, 10.0),
        flash_position=np.array([0.0, 0.0, 500.0]),
        flash_direction=np.array([0.0, 0.0, 1.0]),
        flash_rgb=np.ones(3),
        ambient_rgb=np.full(3, 0.01),
        camera=cam,
        shading=shading,
    )


def test_asset_round_trip_keeps_the_model(tmp_path) -> None:
    ggx = ShadingModel("ggx", "burley", shininess=10.0, roughness=0.2)
    _face(ggx).save(tmp_path / "g")
    loaded = RelightableFace.load(tmp_path / "g")
    assert loaded.shading == ggx
    assert '"format_version": 2' in (tmp_path / "g" / "params.json").read_text()
    _face(ShadingModel(shininess=10.0)).save(tmp_path / "p")
    text = (tmp_path / "p" / "params.json").read_text()
    assert '"format_version": 1' in text and "shading" not in text
    assert RelightableFace.load(tmp_path / "p").shading == ShadingModel(shininess=10.0)


def test_a_version_1_asset_with_a_shading_block_is_refused(tmp_path) -> None:
    _face(ShadingModel("ggx", "burley", shininess=10.0, roughness=0.2)).save(tmp_path / "g")
    params = tmp_path / "g" / "params.json"
    params.write_text(params.read_text().replace('"format_version": 2', '"format_version": 1'))
    with pytest.raises(AssetError, match="format_version 2"):
        RelightableFace.load(tmp_path / "g")


def test_acquisition_with_the_rule_records_the_choice_and_a_consistent_detail(tmp_path) -> None:
    """On the sample, "auto" keeps the microfacet model (its roughness inside the
    range, Phong not better on held-out blocks) and says why in the asset; the
    detail texture times the model's diffuse under the flash, plus its
    specular, gives the photo back."""
    from facerelight.acquisition.pipeline import AcquireOptions, _model_flash, acquire_sample

    a = acquire_sample(AcquireOptions(specular_model="auto"))
    face = a.face
    assert face.shading.specular == "ggx" and face.shading.diffuse == "burley"
    choice = a.report["shading"]["choice"]
    assert choice["chosen"] == "ggx" and choice["roughness_inside"]
    assert set(choice["heldout_mse_luv"]) == {"phong", "ggx"}
    # The asset's ambient is k times the probe's (k against the room and its
    # bounds: test_ambient.py).
    k, probe = a.report["fit"]["ambient_scale"], a.report["probe"]["ambient_rgb"]
    assert np.array_equal(face.ambient_rgb, k * np.asarray(probe))
    # Detail x diffuse(flash) + specular(flash), the latter weighted below the
    # knee, = photo on the skin the photo did not clip.
    from facerelight.rendering.renderer import Renderer

    g = Renderer(size=face.camera.size).gbuffer(face.mesh, face.camera)
    keep = a.skin_mask & g.coverage & (a.photo.max(axis=2) < 0.9)

    def flash_model(specular_intensity: float) -> np.ndarray:
        return _model_flash(
            face.shading,
            g.normal[keep],
            g.position[keep],
            face.camera.centre,
            face.flash_position,
            face.flash_rgb,
            face.ambient_rgb,
            np.asarray(face.material.diffuse),
            specular_intensity,
            face.attenuation_distance,
        )

    diffuse = flash_model(0.0)
    d = face.detail[keep].astype(np.float64)
    w = np.minimum(d / face.material.untinted_knee, 1.0)
    back = d * diffuse + (flash_model(face.material.specular[0]) - diffuse) * (w + (1 - w) * d)
    assert np.median(np.abs(back / a.photo[keep] - 1.0)) < 1e-3
    face.save(tmp_path / "asset")
    assert RelightableFace.load(tmp_path / "asset").shading == face.shading


@pytest.mark.parametrize(
    ("key", "value"),
    [("specular_model", "blinn"), ("roughness", 0.0), ("roughness", -1.0), ("f0", "0.03")],
)
def test_a_bad_shading_block_is_refused_naming_it(tmp_path, key, value) -> None:
    import json

    _face(ShadingModel("ggx", "burley", shininess=10.0, roughness=0.2)).save(tmp_path / "g")
    params = tmp_path / "g" / "params.json"
    p = json.loads(params.read_text())
    p["shading"][key] = value
    params.write_text(json.dumps(p))
    with pytest.raises(AssetError, match=f"shading.{key}"):
        RelightableFace.load(tmp_path / "g")
