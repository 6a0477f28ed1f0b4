"""Tests of the shininess exponent of Sec. 4.2: relation (3) and its measurement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from facerelight.acquisition.shininess import (
    MIN_PHYSICAL_SHININESS,
    ZETA_PHYSICAL_LIMIT,
    ZETA_SQRT_LIMIT,
    alpha_max_from_shininess,
    estimate_shininess,
    inflection_residual,
    shininess_from_zeta,
)
from facerelight.errors import InputError

ZETA_MIN = 1e-6
ZETA_MAX = 1.0 - 1e-6
physical_zeta = st.floats(min_value=ZETA_MIN, max_value=ZETA_PHYSICAL_LIMIT)
any_zeta = st.floats(min_value=ZETA_MIN, max_value=ZETA_SQRT_LIMIT)


def paper_relation_3(z: float) -> float:
    """Relation (3) exactly as printed in the paper."""
    root = math.sqrt(-16.0 * z**6 + 8.0 * z**4 + 1.0)
    return (4.0 * z**4 - 2.0 * z**2 - 1.0 - root) / (8.0 * z**2 * (z - 1.0) * (z + 1.0))


def log_rho(alpha: float, s: float) -> float:
    """ln of relation (2), rho = cos^s(2 alpha) / cos(alpha)."""
    return s * math.log(math.cos(2.0 * alpha)) - math.log(math.cos(alpha))


# --- relation (3) -------------------------------------------------------------------


@pytest.mark.parametrize("z", [1e-3, 0.01, 0.1, 0.3, 0.5, 0.7, 0.75, 0.8, 0.805])
def test_matches_the_printed_formula(z: float) -> None:
    s = shininess_from_zeta(z, physical=False)
    assert s == pytest.approx(paper_relation_3(z), rel=1e-11)


def test_known_values_at_the_domain_ends() -> None:
    # s = 1 exactly at 45 deg, and the small-angle limit 1 / (4 zeta^2) + 1/2.
    assert shininess_from_zeta(ZETA_PHYSICAL_LIMIT) == pytest.approx(1.0, rel=1e-14)
    assert shininess_from_zeta(1e-6) == pytest.approx(0.25e12 + 0.5, rel=1e-14)
    # ZETA_SQRT_LIMIT is where the square root of relation (3) vanishes.
    u = ZETA_SQRT_LIMIT**2
    assert 16.0 * u**3 - 8.0 * u**2 - 1.0 == pytest.approx(0.0, abs=1e-14)
    assert ZETA_SQRT_LIMIT == pytest.approx(0.8053435627660, abs=1e-12)
    assert shininess_from_zeta(ZETA_SQRT_LIMIT, physical=False) == pytest.approx(
        0.33703128, abs=1e-7
    )


def test_series_branch_joins_the_closed_form() -> None:
    below = shininess_from_zeta(np.nextafter(1e-4, 0.0))
    above = shininess_from_zeta(1e-4)
    assert below == pytest.approx(above, rel=1e-12)
    assert below > above


@settings(max_examples=300, deadline=None)
@given(physical_zeta)
def test_finite_and_at_least_one_on_the_physical_domain(z: float) -> None:
    s = shininess_from_zeta(z)
    assert math.isfinite(s)
    assert s >= MIN_PHYSICAL_SHININESS - 1e-12


@settings(max_examples=300, deadline=None)
@given(any_zeta, any_zeta)
def test_strictly_decreasing(a: float, b: float) -> None:
    lo, hi = min(a, b), max(a, b)
    if hi <= lo * (1.0 + 1e-9):
        return
    assert shininess_from_zeta(lo, physical=False) > shininess_from_zeta(hi, physical=False)


def test_decreasing_on_a_dense_grid() -> None:
    zs = np.concatenate(
        [np.geomspace(ZETA_MIN, 0.1, 2000), np.linspace(0.1, ZETA_SQRT_LIMIT, 20000)[1:]]
    )
    s = np.array([shininess_from_zeta(float(z), physical=False) for z in zs])
    assert np.all(np.isfinite(s))
    assert np.all(np.diff(s) < 0.0)


@settings(max_examples=200, deadline=None)
@given(physical_zeta)
# The physical end: s = 1 exactly, which rounding once took to 1 - 1e-16.
@example(ZETA_PHYSICAL_LIMIT)
@example(0.7071067811865475)
def test_round_trip_through_the_inflection(z: float) -> None:
    s = shininess_from_zeta(z)
    alpha = alpha_max_from_shininess(s)
    assert math.sin(alpha) == pytest.approx(z, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=1.0, max_value=1e11))
def test_round_trip_from_the_exponent(s: float) -> None:
    z = math.sin(alpha_max_from_shininess(s))
    assert shininess_from_zeta(min(z, ZETA_PHYSICAL_LIMIT)) == pytest.approx(s, rel=1e-8)


@pytest.mark.parametrize("s", [1.5, 2.0, 5.0, 10.0, 20.0, 50.0, 1e4])
def test_rho_changes_curvature_at_relation_3(s: float) -> None:
    # Independent of both closed forms: finite differences of rho itself, on both
    # sides of the angle relation (3) gives (inverted by bisection).
    alpha = alpha_max_from_shininess(s)
    assert alpha == pytest.approx(math.asin(_zeta_for(s)), rel=1e-8)
    h = alpha * 1e-3
    for offset, sign in ((-20.0 * h, -1.0), (20.0 * h, 1.0)):
        a = alpha + offset
        second = (
            math.exp(log_rho(a + h, s))
            - 2.0 * math.exp(log_rho(a, s))
            + math.exp(log_rho(a - h, s))
        ) / (h * h)
        assert sign * second > 0.0  # concave before the inflection, convex after


def _zeta_for(s: float) -> float:
    """Invert relation (3) by bisection on the decreasing s(zeta)."""
    lo, hi = 1e-9, ZETA_PHYSICAL_LIMIT
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if shininess_from_zeta(mid) > s:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("s", [1.01, 2.0, 10.0, 100.0, 1e6])
def test_single_inflection_below_45_degrees(s: float) -> None:
    alphas = np.linspace(1e-9, math.pi / 4.0, 20001)
    signs = np.sign([inflection_residual(float(a), s) for a in alphas])
    assert np.count_nonzero(np.diff(signs) != 0) == 1


@pytest.mark.parametrize("z", [0.0, -0.1, 0.7072, 0.9, ZETA_MAX, 1.0, 1.5, math.nan, math.inf])
def test_outside_the_physical_domain_raises(z: float) -> None:
    with pytest.raises(InputError, match="zeta"):
        shininess_from_zeta(z)


@pytest.mark.parametrize("z", [0.8054, 0.9, ZETA_MAX, 1.0])
def test_imaginary_square_root_raises_even_when_not_physical(z: float) -> None:
    with pytest.raises(InputError, match="imaginary"):
        shininess_from_zeta(z, physical=False)


@settings(max_examples=100, deadline=None)
@given(st.floats(min_value=ZETA_PHYSICAL_LIMIT * (1 + 1e-12), max_value=ZETA_SQRT_LIMIT))
def test_beyond_the_lobe_is_below_one_and_finite(z: float) -> None:
    s = shininess_from_zeta(z, physical=False)
    assert math.isfinite(s)
    assert 0.337 < s < 1.0


@pytest.mark.parametrize("s", [0.5, 0.999, -1.0, math.nan, math.inf])
def test_alpha_max_rejects_exponents_without_a_physical_inflection(s: float) -> None:
    with pytest.raises(InputError, match="shininess"):
        alpha_max_from_shininess(s)


def test_alpha_max_of_one_is_45_degrees() -> None:
    assert alpha_max_from_shininess(1.0) == pytest.approx(math.pi / 4.0, rel=1e-12)


# --- measuring the highlight on a synthetic reflectance map -------------------------

SKIN = (0.75, 0.45, 0.33)


def cam_normal(lat_deg: NDArray[np.floating], lon_deg: NDArray[np.floating]) -> NDArray[np.float64]:
    """Normal of the map cell (lat, lon) in the camera frame (x right, y down, z forward)."""
    lat, lon = np.broadcast_arrays(np.radians(lat_deg), np.radians(lon_deg))
    return np.stack([np.sin(lon) * np.cos(lat), -np.sin(lat), -np.cos(lat) * np.cos(lon)], -1)


def phong_map(
    s: float,
    res: float,
    highlight: tuple[float, float] = (3.0, 0.0),
    *,
    specular: float = 0.6,
    light: tuple[float, float, float] = (1.0, 1.0, 1.0),
    ambient: float = 0.0,
    half_gap_deg: float = 0.0,
    noise: float = 0.0,
    seed: int = 0,
) -> NDArray[np.float32]:
    """Analytic Phong reflectance map: coloured diffuse skin plus a white specular.

    View and light are ``half_gap_deg`` above and below the highlight direction
    (0 = the v = l of Fig. 1).
    """
    n = int(round(180.0 / res))
    centres = (np.arange(n) + 0.5) * res
    normals = cam_normal((90.0 - centres)[:, None], (-90.0 + centres)[None, :])
    lat_h, lon_h = highlight
    to_light = cam_normal(np.array(lat_h + half_gap_deg), np.array(lon_h))
    to_view = cam_normal(np.array(lat_h - half_gap_deg), np.array(lon_h))
    n_dot_l = (normals * to_light).sum(-1)
    reflected = 2.0 * n_dot_l[..., None] * normals - to_light
    r_dot_v = np.clip((reflected * to_view).sum(-1), 0.0, None)
    spec = np.where(n_dot_l > 0.0, r_dot_v**s, 0.0)
    colour = np.asarray(light)
    img = np.asarray(SKIN) * (ambient + np.clip(n_dot_l, 0.0, None)[..., None]) * colour
    img = img + specular * spec[..., None] * colour
    if noise > 0.0:
        img = img * (1.0 + noise * np.random.default_rng(seed).standard_normal(img.shape))
    return img.astype(np.float32)


# Accuracy of the default estimator on noise-free maps, measured (relative error of s):
#   res 1 deg: <= 0.4 % for s in 2..50;  res 2 deg: <= 2.1 %;
#   res 5 deg: <= 3 % up to s = 10, 3.6 % at s = 20 (flagged), 33 % off at s = 50 (flagged).
# Relation (3) is steep (ds/s ~ -2 d(alpha)/alpha), so the tolerances below are these
# measurements with a margin, not a claim of more.
TOLERANCE = {
    (1.0, 2.0): 0.01,
    (1.0, 5.0): 0.01,
    (1.0, 10.0): 0.01,
    (1.0, 20.0): 0.01,
    (1.0, 50.0): 0.01,
    (2.0, 2.0): 0.01,
    (2.0, 5.0): 0.01,
    (2.0, 10.0): 0.01,
    (2.0, 20.0): 0.02,
    (2.0, 50.0): 0.04,
    (5.0, 2.0): 0.01,
    (5.0, 5.0): 0.02,
    (5.0, 10.0): 0.05,
    (5.0, 20.0): 0.06,
}


@pytest.mark.parametrize(("res", "s"), sorted(TOLERANCE))
def test_recovers_the_exponent_of_a_phong_map(res: float, s: float) -> None:
    est = estimate_shininess(phong_map(s, res), res, 3.0, 0.0)
    assert est.shininess == pytest.approx(s, rel=TOLERANCE[(res, s)])
    truth_deg = math.degrees(alpha_max_from_shininess(s))
    assert est.alpha_deg == pytest.approx(truth_deg, rel=TOLERANCE[(res, s)])
    # A symmetric highlight: both sides agree.
    assert est.alpha_left_deg == pytest.approx(est.alpha_right_deg, rel=0.03)
    assert est.at_resolution_limit == (est.alpha_deg < 1.5 * res)


def test_too_coarse_a_map_is_flagged() -> None:
    est = estimate_shininess(phong_map(50.0, 5.0), 5.0, 3.0, 0.0)
    assert est.at_resolution_limit
    assert not estimate_shininess(phong_map(50.0, 1.0), 1.0, 3.0, 0.0).at_resolution_limit


@pytest.mark.parametrize("specular", [0.05, 0.6, 3.0])
def test_inverse_saturation_does_not_depend_on_the_specular_strength(specular: float) -> None:
    est = estimate_shininess(phong_map(10.0, 1.0, specular=specular), 1.0, 3.0, 0.0)
    assert est.shininess == pytest.approx(10.0, rel=0.01)


def test_plain_saturation_underestimates_a_strong_highlight() -> None:
    # The literal measure S moves outwards when the specular outshines the diffuse.
    est = estimate_shininess(
        phong_map(10.0, 1.0, specular=1.0), 1.0, 3.0, 0.0, measure="saturation"
    )
    assert est.shininess < 0.6 * 10.0
    assert np.all(np.isfinite(est.profile_measure))


def test_coloured_flash_needs_its_colour() -> None:
    flash = (1.0, 0.95, 0.88)
    rmap = phong_map(20.0, 1.0, light=flash)
    balanced = estimate_shininess(rmap, 1.0, 3.0, 0.0, light_rgb=flash)
    assert balanced.shininess == pytest.approx(20.0, rel=0.01)
    raw = estimate_shininess(rmap, 1.0, 3.0, 0.0)
    assert abs(raw.shininess / 20.0 - 1.0) > 0.05


def test_robust_to_ambient_light_and_to_a_small_view_light_gap() -> None:
    rmap = phong_map(20.0, 1.0, ambient=0.05, half_gap_deg=1.0)
    assert estimate_shininess(rmap, 1.0, 3.0, 0.0).shininess == pytest.approx(20.0, rel=0.02)


def test_highlight_away_from_the_centre() -> None:
    rmap = phong_map(10.0, 1.0, highlight=(7.3, -4.6))
    est = estimate_shininess(rmap, 1.0, 7.3, -4.6)
    assert est.shininess == pytest.approx(10.0, rel=0.01)


def test_noise_with_smoothing() -> None:
    # 0.2 % per-cell noise: without smoothing the rate of change is dominated by
    # noise; a one-cell Gaussian brings s = 20 back within 10 % (seeded, measured).
    rmap = phong_map(20.0, 1.0, noise=0.002, seed=3)
    est = estimate_shininess(rmap, 1.0, 3.0, 0.0, smoothing_cells=1.0)
    assert est.shininess == pytest.approx(20.0, rel=0.10)


def test_profile_for_a_figure() -> None:
    est = estimate_shininess(phong_map(10.0, 2.0), 2.0, 3.0, 0.0)
    n = est.profile_angle_deg.shape[0]
    assert est.profile_measure.shape == (n,)
    assert est.profile_rate.shape == (n,)
    assert np.all(np.diff(est.profile_angle_deg) > 0.0)
    assert np.max(np.abs(est.profile_angle_deg)) <= 60.0 + 1e-9
    # The measure falls fastest at the reported angles.
    right = est.profile_angle_deg > 0.0
    steepest = est.profile_angle_deg[right][np.argmin(est.profile_rate[right])]
    assert abs(steepest - est.alpha_right_deg) <= 2.0
    assert est.zeta == pytest.approx(math.sin(math.radians(est.alpha_deg)))


def test_bad_inputs_name_the_argument() -> None:
    good = phong_map(10.0, 2.0)
    with pytest.raises(InputError, match="rmap"):
        estimate_shininess(good[..., :2], 2.0, 3.0, 0.0)
    with pytest.raises(InputError, match="n_lon"):
        estimate_shininess(good[:, :-1], 2.0, 3.0, 0.0)
    with pytest.raises(InputError, match="res_deg"):
        estimate_shininess(good, -2.0, 3.0, 0.0)
    with pytest.raises(InputError, match="highlight_lat_deg"):
        estimate_shininess(good, 2.0, 95.0, 0.0)
    with pytest.raises(InputError, match="highlight_lon_deg"):
        estimate_shininess(good, 2.0, 3.0, math.nan)
    with pytest.raises(InputError, match="measure"):
        estimate_shininess(good, 2.0, 3.0, 0.0, measure="hue")
    with pytest.raises(InputError, match="light_rgb"):
        estimate_shininess(good, 2.0, 3.0, 0.0, light_rgb=(1.0, 0.0, 1.0))
    with pytest.raises(InputError, match="smoothing_cells"):
        estimate_shininess(good, 2.0, 3.0, 0.0, smoothing_cells=-1.0)
    holes = good.copy()
    holes[43, 40] = np.nan
    with pytest.raises(InputError, match="NaN"):
        estimate_shininess(holes, 2.0, 3.0, 0.0)
    grey = np.full_like(good, 0.4)
    with pytest.raises(InputError, match="grey"):
        estimate_shininess(grey, 2.0, 3.0, 0.0)
