"""Tests of the skin-parameter fit of Sec. 4.2 on synthetic Phong photographs."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import facerelight.acquisition.fit as fit_module
from facerelight.acquisition.fit import (
    PARAMETER_NAMES,
    FitBounds,
    FitSamples,
    _Problem,
    fit_skin,
    phong_flash,
    robustness_study,
)
from facerelight.colour import linear_to_luv
from facerelight.errors import InputError

CAMERA = np.array([0.0, 0.0, 2500.0])
FLASH = np.array([0.0, 40.0, 2500.0])
FLASH_RGB = np.array([1.0, 0.95, 0.88])
AMBIENT = np.array([0.01, 0.011, 0.013])
SHININESS = 10.0
# skin r, g, b, specular i_s, ambient scale k
TRUTH = np.array([0.6, 0.35, 0.25, 0.3, 1.5])


def sphere(n: int, seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points and normals on the camera-facing half of an 80 mm sphere at the origin."""
    d = np.random.default_rng(seed).standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = np.abs(d[:, 2])
    return d, 80.0 * d


def make_samples(
    params: NDArray[np.float64] = TRUTH,
    n: int = 4000,
    seed: int = 0,
    noise: float = 0.0,
    shininess: float = SHININESS,
) -> FitSamples:
    normals, positions = sphere(n, seed)
    photo = phong_flash(
        normals,
        positions,
        CAMERA,
        FLASH,
        FLASH_RGB,
        params[4] * AMBIENT,
        params[:3],
        params[3],
        shininess,
    )
    if noise > 0.0:
        rng = np.random.default_rng(seed + 1000)
        photo = np.clip(photo * (1.0 + noise * rng.standard_normal(photo.shape)), 0.0, None)
    return FitSamples(normals, positions, photo, CAMERA, FLASH, FLASH_RGB, AMBIENT)


def reference_phong(
    n: NDArray[np.float64],
    p: NDArray[np.float64],
    skin: NDArray[np.float64],
    i_s: float,
    ambient: NDArray[np.float64],
    s: float,
) -> NDArray[np.float64]:
    """The Phong equation of Sec. 4 for one point, written out plainly."""
    n = n / np.linalg.norm(n)
    light = (FLASH - p) / np.linalg.norm(FLASH - p)
    view = (CAMERA - p) / np.linalg.norm(CAMERA - p)
    n_dot_l = float(n @ light)
    out = ambient * skin + FLASH_RGB * skin * max(n_dot_l, 0.0)
    if n_dot_l > 0.0:
        r = 2.0 * n_dot_l * n - light
        out = out + FLASH_RGB * i_s * max(float(r @ view), 0.0) ** s
    return out


# --- the Phong evaluation --------------------------------------------------------------


def test_phong_matches_the_equation_point_by_point() -> None:
    normals, positions = sphere(200, 7)
    normals = normals * 3.0  # not unit: phong_flash normalises
    got = phong_flash(
        normals, positions, CAMERA, FLASH, FLASH_RGB, AMBIENT, TRUTH[:3], TRUTH[3], 7.5
    )
    for i in range(normals.shape[0]):
        want = reference_phong(normals[i], positions[i], TRUTH[:3], TRUTH[3], AMBIENT, 7.5)
        np.testing.assert_allclose(got[i], want, rtol=1e-12, atol=1e-15)


def test_phong_at_the_mirror_point() -> None:
    # A normal pointing at the flash, seen from the flash: n.l = 1 and r.v = 1.
    p = np.array([[0.0, 0.0, 0.0]])
    n = FLASH[None, :] / np.linalg.norm(FLASH)
    got = phong_flash(n, p, FLASH, FLASH, FLASH_RGB, AMBIENT, TRUTH[:3], 0.4, 1e6)
    np.testing.assert_allclose(got[0], AMBIENT * TRUTH[:3] + FLASH_RGB * (TRUTH[:3] + 0.4))


@pytest.mark.parametrize("s", [0.0, 1e-3, 1.0, 50.0, 1e6, 1e300])
def test_phong_is_finite_for_any_exponent(s: float) -> None:
    normals = np.random.default_rng(3).standard_normal((500, 3))  # many face away
    positions = np.random.default_rng(4).uniform(-100.0, 100.0, (500, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = phong_flash(normals, positions, CAMERA, FLASH, FLASH_RGB, AMBIENT, TRUTH[:3], 0.3, s)
    assert np.all(np.isfinite(out))
    assert np.all(out >= 0.0)
    # Where n.l <= 0 only the ambient remains, whatever s.
    light = FLASH - positions
    away = np.einsum("ij,ij->i", normals, light) <= 0.0
    assert np.count_nonzero(away) > 100
    np.testing.assert_allclose(out[away], np.broadcast_to(AMBIENT * TRUTH[:3], out[away].shape))


def test_phong_rejects_bad_arguments() -> None:
    n, p = sphere(10, 0)
    args = (CAMERA, FLASH, FLASH_RGB, AMBIENT, TRUTH[:3], 0.3, 10.0)
    with pytest.raises(InputError, match="positions"):
        phong_flash(n, p[:9], *args)
    with pytest.raises(InputError, match="shininess"):
        phong_flash(n, p, CAMERA, FLASH, FLASH_RGB, AMBIENT, TRUTH[:3], 0.3, -1.0)
    with pytest.raises(InputError, match="specular_intensity"):
        phong_flash(n, p, CAMERA, FLASH, FLASH_RGB, AMBIENT, TRUTH[:3], math.nan, 10.0)
    with pytest.raises(InputError, match="skin_rgb"):
        phong_flash(n, p, CAMERA, FLASH, FLASH_RGB, AMBIENT, (0.5, 0.5), 0.3, 10.0)


# --- the loss and its gradient -----------------------------------------------------------


@pytest.mark.parametrize("theta", [[0.5, 0.4, 0.3, 0.2, 1.2], [1e-4, 0.02, 1.9, 1.5, 3.0]])
def test_gradient_matches_finite_differences(theta: list[float]) -> None:
    samples = make_samples(n=800, seed=2)
    problem = _Problem(samples, SHININESS)
    th = np.array(theta)
    loss, grad = problem.loss_and_gradient(th)
    diff = linear_to_luv(problem.render(th)) - linear_to_luv(samples.photo)
    assert loss == pytest.approx(float((diff**2).sum(axis=1).mean()), rel=1e-12)
    h = 1e-6
    numeric = np.array(
        [(problem.loss(th + h * e) - problem.loss(th - h * e)) / (2.0 * h) for e in np.eye(5)]
    )
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


def test_gradient_on_black_pixels_is_finite() -> None:
    samples = make_samples(n=50, seed=1)
    problem = _Problem(samples, SHININESS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loss, grad = problem.loss_and_gradient(np.zeros(5))
    assert math.isfinite(loss)
    assert np.all(np.isfinite(grad))


# --- the fit -------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_joint_fit_recovers_the_parameters_from_random_starts(seed: int) -> None:
    samples = make_samples(seed=seed)
    result = fit_skin(samples, SHININESS, rng=np.random.default_rng(100 + seed), joint_polish=True)
    assert result.converged
    np.testing.assert_allclose(result.parameters, TRUTH, rtol=1e-3)
    assert result.loss < 0.01  # RMS Luv distance of a noise-free photo
    assert result.pixels == samples.count


def test_staged_fit_is_exact_when_the_probe_ambient_is_right() -> None:
    truth = TRUTH.copy()
    truth[4] = 1.0
    result = fit_skin(make_samples(truth), SHININESS, rng=np.random.default_rng(5))
    assert result.converged
    np.testing.assert_allclose(result.parameters, truth, rtol=1e-3)


def test_staged_fit_bias_when_the_probe_ambient_is_off() -> None:
    # Sec. 4.1 order: skin with k = 1, then k alone. With k = 1.5 in truth the
    # skin absorbs part of the extra ambient: measured 1.3-1.9 % on skin, 2 % on
    # i_s and 8 % on k; the joint polish removes it (test above).
    result = fit_skin(make_samples(), SHININESS)
    error = np.abs(result.parameters / TRUTH - 1.0)
    assert np.all(error[:4] < 0.03)
    assert error[4] < 0.12
    assert result.ambient_scale > 1.2  # k did move from the probe's value towards 1.5


def test_fit_with_noise() -> None:
    samples = make_samples(noise=0.01, seed=4)
    result = fit_skin(samples, SHININESS, rng=np.random.default_rng(9), joint_polish=True)
    np.testing.assert_allclose(result.parameters[:3], TRUTH[:3], rtol=0.005)
    assert result.parameters[3] == pytest.approx(TRUTH[3], rel=0.02)
    assert result.parameters[4] == pytest.approx(TRUTH[4], rel=0.02)


def test_fit_on_scattered_points() -> None:
    rng = np.random.default_rng(11)
    n = 3000
    positions = rng.uniform([-80.0, -100.0, -50.0], [80.0, 100.0, 50.0], (n, 3))
    normals = rng.standard_normal((n, 3))
    normals[:, 2] = np.abs(normals[:, 2]) + 0.3
    truth = np.array([0.8, 0.5, 0.4, 0.15, 0.7])
    photo = phong_flash(
        normals, positions, CAMERA, FLASH, FLASH_RGB, truth[4] * AMBIENT, truth[:3], 0.15, 25.0
    )
    samples = FitSamples(normals, positions, photo, CAMERA, FLASH, FLASH_RGB, AMBIENT)
    for start_seed in (0, 1, 2):
        result = fit_skin(samples, 25.0, rng=np.random.default_rng(start_seed), joint_polish=True)
        np.testing.assert_allclose(result.parameters, truth, rtol=2e-3)


def test_default_start_is_deterministic_and_no_worse() -> None:
    samples = make_samples(n=3000, seed=8)
    a = fit_skin(samples, SHININESS)
    b = fit_skin(samples, SHININESS)
    np.testing.assert_array_equal(a.parameters, b.parameters)
    assert a.iterations > 0
    assert a.history[-1] <= a.history[0]


def test_explicit_start_and_bounds() -> None:
    samples = make_samples(n=2000, seed=3)
    bounds = FitBounds(skin=(0.0, 0.5), specular=(0.0, 1.0), ambient_scale=(0.0, 2.0))
    result = fit_skin(samples, SHININESS, start=[0.1, 0.1, 0.1, 0.9, 0.1], bounds=bounds)
    # skin_r = 0.6 lies outside these bounds: the fit stops on the bound.
    assert result.skin_rgb[0] == pytest.approx(0.5)
    assert np.all(result.parameters <= bounds.upper)
    assert np.all(result.parameters >= bounds.lower)


def test_subsampling_options() -> None:
    samples = make_samples(n=6000, seed=6)
    small = fit_skin(samples, SHININESS, max_pixels=1500, joint_polish=True)
    assert small.pixels == 1500
    np.testing.assert_allclose(small.parameters, TRUTH, rtol=2e-3)
    direct = fit_skin(samples, SHININESS, coarse_pixels=None, joint_polish=True)
    np.testing.assert_allclose(direct.parameters, TRUTH, rtol=1e-3)


def test_saturated_pixels_can_be_left_out() -> None:
    samples = make_samples(n=3000, seed=5)
    clipped = FitSamples(
        samples.normals,
        samples.positions,
        np.minimum(samples.photo, 0.5),
        CAMERA,
        FLASH,
        FLASH_RGB,
        AMBIENT,
    )
    result = fit_skin(clipped, SHININESS, saturation_level=0.5, joint_polish=True)
    assert result.pixels < samples.count
    np.testing.assert_allclose(result.parameters, TRUTH, rtol=5e-3)


def test_all_normals_grazing_gives_finite_results() -> None:
    n = 500
    rng = np.random.default_rng(2)
    positions = rng.uniform(-50.0, 50.0, (n, 3))
    to_light = FLASH - positions
    tangent = np.cross(to_light, rng.standard_normal((n, 3)))  # n.l = 0
    photo = np.full((n, 3), 0.004)
    for ambient in (AMBIENT, np.zeros(3)):
        samples = FitSamples(tangent, positions, photo, CAMERA, FLASH, FLASH_RGB, ambient)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            result = fit_skin(samples, SHININESS, rng=np.random.default_rng(0))
        assert np.all(np.isfinite(result.parameters))
        assert math.isfinite(result.loss)
        assert result.converged


def test_sample_validation_names_the_argument() -> None:
    n, p = sphere(20, 0)
    photo = np.full((20, 3), 0.2)
    rest = (CAMERA, FLASH, FLASH_RGB, AMBIENT)
    with pytest.raises(InputError, match="normals"):
        FitSamples(n[:, :2], p, photo, *rest)
    with pytest.raises(InputError, match="positions"):
        FitSamples(n, p[:19], photo, *rest)
    with pytest.raises(InputError, match="photo"):
        FitSamples(n, p, photo[:, None], *rest)
    bad = photo.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="photo"):
        FitSamples(n, p, bad, *rest)
    with pytest.raises(InputError, match="normals.*none"):
        FitSamples(n[:0], p[:0], photo[:0], *rest)
    zero = n.copy()
    zero[5] = 0.0
    with pytest.raises(InputError, match="normals.*row 5"):
        FitSamples(zero, p, photo, *rest)
    with pytest.raises(InputError, match="camera_centre"):
        FitSamples(n, p, photo, CAMERA[:2], FLASH, FLASH_RGB, AMBIENT)
    with pytest.raises(InputError, match="light_position"):
        FitSamples(n, p, photo, CAMERA, np.array([0.0, math.inf, 0.0]), FLASH_RGB, AMBIENT)
    with pytest.raises(InputError, match="light_rgb"):
        FitSamples(n, p, photo, CAMERA, FLASH, np.array([1.0, -0.1, 1.0]), AMBIENT)
    with pytest.raises(InputError, match="ambient_rgb"):
        FitSamples(n, p, photo, CAMERA, FLASH, FLASH_RGB, np.array([0.1, 0.1]))


def test_fit_arguments_are_checked() -> None:
    samples = make_samples(n=100)
    with pytest.raises(InputError, match="shininess"):
        fit_skin(samples, math.nan)
    with pytest.raises(InputError, match="start"):
        fit_skin(samples, SHININESS, start=[0.5, 0.5, 0.5])
    with pytest.raises(InputError, match="tol"):
        fit_skin(samples, SHININESS, tol=0.0)
    with pytest.raises(InputError, match="max_iter"):
        fit_skin(samples, SHININESS, max_iter=0)
    with pytest.raises(InputError, match="coarse_pixels"):
        fit_skin(samples, SHININESS, coarse_pixels=0)
    with pytest.raises(InputError, match="saturation level"):
        fit_skin(samples, SHININESS, saturation_level=0.0)
    with pytest.raises(InputError, match="bounds.skin"):
        FitBounds(skin=(1.0, 0.5))


# Bounds of the 12-start study below, about twice what it measures (percent).
REL_STD_BOUND = 0.025
MAX_DEV_BOUND = 0.045


class _RecordingRng:
    """Passed to ``fit_skin`` in place of the study's generator: keeps every start drawn."""

    def __init__(self, rng: np.random.Generator, starts: list[NDArray[np.float64]]) -> None:
        self._rng, self._starts = rng, starts

    def uniform(self, low: Any, high: Any, size: Any = None) -> NDArray[np.float64]:
        value = np.asarray(self._rng.uniform(low, high, size), dtype=np.float64)
        self._starts.append(value.copy())
        return value


def test_robustness_study(monkeypatch: pytest.MonkeyPatch) -> None:
    # The starts the study draws are recorded as fit_skin receives them.
    starts: list[NDArray[np.float64]] = []
    real = fit_module.fit_skin

    def recording(*args: Any, rng: np.random.Generator | None = None, **kw: Any) -> Any:
        assert rng is not None, "each fit of the study must start at random"
        return real(*args, rng=_RecordingRng(rng, starts), **kw)

    monkeypatch.setattr(fit_module, "fit_skin", recording)
    samples = make_samples(n=3000, seed=9, noise=0.01)
    study = robustness_study(samples, SHININESS, n_starts=12, seed=1, max_pixels=2000)
    assert study["n_starts"] == 12
    assert study["n_converged"] == 12
    assert study["pixels"] == 2000
    assert study["parameters"] == PARAMETER_NAMES
    values = study["values"]
    assert isinstance(values, np.ndarray)
    assert values.shape == (12, 5)

    # The starts are spread over the bounds: each parameter's range over at least
    # 60 % of its bounds (measured 72-94 %), and no two starts closer than 5 % of
    # the bounds' diagonal in bound-relative units (measured 13.7 %).
    drawn = np.array(starts)
    assert drawn.shape == (12, 5)
    bounds = FitBounds()
    span = bounds.upper - bounds.lower
    assert np.all(drawn >= bounds.lower) and np.all(drawn <= bounds.upper)
    spread = (drawn.max(axis=0) - drawn.min(axis=0)) / span
    assert np.all(spread > 0.6), spread
    unit = (drawn - bounds.lower) / span
    gaps = np.linalg.norm(unit[:, None, :] - unit[None, :, :], axis=2)
    assert gaps[np.triu_indices(12, 1)].min() > 0.05 * math.sqrt(5.0)

    # ... and the converged results agree: relative std and largest deviation from
    # the mean measured at most 0.012 % and 0.021 % (ambient scale), bounded at
    # about twice that; each result's range is at most 1.3e-4 of its starts' range.
    rel = study["rel_std_percent"]
    dev = study["max_rel_dev_percent"]
    assert isinstance(rel, dict) and isinstance(dev, dict)
    assert set(rel) == set(PARAMETER_NAMES)
    assert max(rel.values()) < REL_STD_BOUND, rel
    assert max(dev.values()) < MAX_DEV_BOUND, dev
    result_range = values.max(axis=0) - values.min(axis=0)
    assert np.all(result_range < 3e-4 * (drawn.max(axis=0) - drawn.min(axis=0)))
    # The agreement is on the right answer: the staged fit's known bias (the test
    # above) and the 1 % noise keep it within 3 % on skin and i_s, 12 % on k.
    error = np.abs(values.mean(axis=0) / TRUTH - 1.0)
    assert np.all(error[:4] < 0.03) and error[4] < 0.12
    with pytest.raises(InputError, match="n_starts"):
        robustness_study(samples, SHININESS, n_starts=1)
