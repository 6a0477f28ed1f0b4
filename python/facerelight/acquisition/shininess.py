"""The Phong shininess exponent measured from the size of the flash highlight.

Section 4.2 of the paper ("Specular exponent") relates the angle at which the
colour saturation of the reflectance map changes fastest, alpha_sat^max, to
the Phong exponent s. With the view and light directions equal (Fig. 1), a
normal at angle alpha from the highlight direction sees the diffuse term
``cos(alpha)`` and the specular term ``cos(2 alpha)^s``; their ratio is
relation (2), ``rho(alpha) = cos^s(2 alpha) / cos(alpha)``, and its fastest
change is where ``rho'' = 0``. With f = ln rho that is f'' + f'^2 = 0, which
with ``u = sin^2(alpha)`` becomes a quadratic in s,
``16 u (1-u)^2 s^2 - 4 (1-u)(1 + 2u - 4u^2) s + (1+u)(1-2u)^2 = 0``; its larger
root, with ``zeta = sin(alpha)``, is relation (3)::

    s = (4 z^4 - 2 z^2 - 1 - sqrt(-16 z^6 + 8 z^4 + 1)) / (8 z^2 (z - 1)(z + 1))

Domain of relation (3), with ``u = zeta^2``:

* The square root is real for ``16 u^3 - 8 u^2 - 1 <= 0``, i.e. for
  ``zeta <= ZETA_SQRT_LIMIT = sqrt(u*) ~ 0.805342`` (alpha ~ 53.64 deg), where
  ``u* = 1/6 + (cbrt(31 + sqrt(945)) + cbrt(31 - sqrt(945))) / (2 cbrt(108))``
  is the single real root of that cubic. There the two roots of the quadratic
  in s behind relation (3) meet (s ~ 0.337).
* The derivation only holds while the specular lobe is alive, ``cos(2 alpha)
  > 0``, i.e. ``alpha <= 45 deg``, ``zeta <= 1/sqrt(2)``, where relation (3)
  gives exactly s = 1. Between 1/sqrt(2) and ZETA_SQRT_LIMIT the formula is
  real but describes an inflection of a lobe that is already zero; it is
  accepted only with ``physical=False``.

Numerics: rewritten with the signs flipped, relation (3) is
``s = (1 + 2u - 4u^2 + sqrt(D)) / (8 u (1 - zeta)(1 + zeta))`` whose numerator
is a sum of positive terms on the whole domain (``1 + 2u - 4u^2 > 0`` for
``u < 0.809``), so nothing cancels at small zeta (there ``s ~ 1 / (4 zeta^2)``,
and below zeta = 1e-4 its series is used); a cancellation would only appear in
the smaller root of the quadratic (``s -> 1/4``), which relation (3) does not
use. The one delicate
spot is the square root near ZETA_SQRT_LIMIT, where ``D = 1 + 8u^2 - 16u^3``
is a difference of nearly equal numbers; D is evaluated in the factored form
``16 (u* - u)(u^2 + p u + q)`` instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from ..errors import InputError

__all__ = [
    "ZETA_SQRT_LIMIT",
    "ZETA_PHYSICAL_LIMIT",
    "MIN_PHYSICAL_SHININESS",
    "ShininessEstimate",
    "shininess_from_zeta",
    "alpha_max_from_shininess",
    "estimate_shininess",
    "inflection_residual",
]

# The real root u* of 16 u^3 - 8 u^2 - 1 = 0 by Cardano's formula (the cubic has
# a single real root: its discriminant 945 / 746496 is positive).
_U_STAR = 1.0 / 6.0 + (np.cbrt(31.0 + math.sqrt(945.0)) + np.cbrt(31.0 - math.sqrt(945.0))) / (
    2.0 * np.cbrt(108.0)
)
# 16 u^3 - 8 u^2 - 1 = 16 (u - u*)(u^2 + p u + q) with these p and q.
_P = _U_STAR - 0.5
_Q = _P * _U_STAR

ZETA_SQRT_LIMIT: float = math.sqrt(float(_U_STAR))
"""Largest zeta for which the square root of relation (3) is real (~0.805342)."""

ZETA_PHYSICAL_LIMIT: float = 1.0 / math.sqrt(2.0)
"""sin(45 deg): beyond it cos(2 alpha) < 0 and the specular lobe of Fig. 1 is zero."""

MIN_PHYSICAL_SHININESS: float = 1.0
"""Relation (3) at ZETA_PHYSICAL_LIMIT: the smallest exponent with an inflection below 45 deg."""

# Below this zeta the series s = 1/(4 z^2) + 1/2 + z^2/2 - z^4/2 + O(z^6) is exact to
# double precision and avoids forming z^2 at tiny z.
_SERIES_ZETA = 1e-4


def _sqrt_argument(u: float) -> float:
    """D = 1 + 8 u^2 - 16 u^3, evaluated without cancellation near its root u*."""
    return 16.0 * (float(_U_STAR) - u) * (u * u + float(_P) * u + float(_Q))


def shininess_from_zeta(zeta: float, *, physical: bool = True) -> float:
    """Relation (3) of the paper: the Phong exponent s from zeta = sin(alpha_sat^max).

    ``zeta`` must lie in (0, 1/sqrt(2)] (alpha up to 45 deg, s >= 1); with
    ``physical=False`` the upper end moves to ZETA_SQRT_LIMIT, where the
    square root of relation (3) stops being real (s down to ~0.337). The
    result is finite and strictly decreasing in zeta.
    """
    z = float(zeta)
    upper = ZETA_PHYSICAL_LIMIT if physical else ZETA_SQRT_LIMIT
    if not math.isfinite(z) or z <= 0.0 or z > upper:
        why = (
            "beyond it the highlight is wider than 45 deg and the specular lobe of Fig. 1 is gone"
            if physical
            else "beyond it the square root of relation (3) is imaginary"
        )
        raise InputError(
            f"zeta: expected a finite sine of the saturation angle in (0, {upper:.9f}] ({why}), "
            f"found {zeta!r}"
        )
    if z < _SERIES_ZETA:
        z2 = z * z
        return 0.25 / z2 + 0.5 + 0.5 * z2 - 0.5 * z2 * z2
    u = z * z
    d = max(_sqrt_argument(u), 0.0)
    numerator = 1.0 + 2.0 * u - 4.0 * u * u + math.sqrt(d)
    s = numerator / (8.0 * u * (1.0 - z) * (1.0 + z))
    # At zeta = 1/sqrt(2) the relation gives s = 1 exactly; rounding must not
    # take the physical end of the range below its own domain.
    return max(s, MIN_PHYSICAL_SHININESS) if physical else s


def inflection_residual(alpha: float, shininess: float) -> float:
    """rho''(alpha) / rho(alpha) times cos^2(2 alpha), for rho of relation (2).

    With f = ln rho, rho'' / rho = f'' + f'^2 where f' = tan(alpha) - 2 s tan(2 alpha)
    and f'' = sec^2(alpha) - 4 s sec^2(2 alpha); the factor cos^2(2 alpha) > 0 keeps
    the value finite up to alpha = 45 deg without changing its sign. It is
    1 - 4 s at alpha = 0 and 4 s (s - 1) at 45 deg.
    """
    c2 = math.cos(2.0 * alpha)
    first = c2 * math.tan(alpha) - 2.0 * shininess * math.sin(2.0 * alpha)
    ca = math.cos(alpha)
    return first * first + (c2 * c2) / (ca * ca) - 4.0 * shininess


def alpha_max_from_shininess(shininess: float) -> float:
    """The inflection angle alpha_I^max (radians) of rho(alpha) = cos^s(2 alpha) / cos(alpha).

    Solved numerically from rho'' = 0 (not from relation (3)), so it checks
    that relation independently. ``shininess`` must be finite and >= 1: for
    s < 1 the inflection lies beyond 45 deg, where the lobe of Fig. 1 is zero.
    """
    s = float(shininess)
    if not math.isfinite(s) or s < MIN_PHYSICAL_SHININESS:
        raise InputError(
            f"shininess: expected a finite exponent >= {MIN_PHYSICAL_SHININESS} (smaller ones "
            f"have no inflection below 45 deg), found {shininess!r}"
        )
    upper = math.pi / 4.0
    if inflection_residual(upper, s) <= 0.0:
        return upper  # s == 1 exactly: the inflection sits on the 45 deg boundary
    # The residual is 1 - 4 s < 0 at 0 and 4 s (s - 1) > 0 at 45 deg; the root is
    # near 1 / (2 sqrt(s)), so the tolerance must be relative.
    root: float = brentq(
        inflection_residual, 0.0, upper, args=(s,), xtol=1e-300, rtol=4.0 * np.finfo(float).eps
    )
    return root


# ---------------------------------------------------------------------------
# Measuring alpha_sat^max on the reflectance map


@dataclass(frozen=True)
class ShininessEstimate:
    """The result of :func:`estimate_shininess`.

    Angles are in degrees from the highlight. The profile arrays describe the
    row of the reflectance map through the highlight, for a figure:
    ``profile_angle_deg`` is the signed angle of each cell (negative to the
    left), ``profile_measure`` the saturation measure there and
    ``profile_rate`` its rate of change per degree along the row (from the
    interpolating spline). ``at_resolution_limit`` is set when a side's edge
    lies closer to the highlight than 1.5 cells, where the map cannot resolve
    it and s is unreliable (use a finer map).
    """

    shininess: float
    alpha_left_deg: float
    alpha_right_deg: float
    alpha_deg: float
    zeta: float
    measure: str
    at_resolution_limit: bool
    profile_angle_deg: NDArray[np.float64]
    profile_measure: NDArray[np.float64]
    profile_rate: NDArray[np.float64]


_MEASURES = ("inverse_saturation", "saturation")
# The highlight of relation (3) cannot be wider than 45 deg (see the module docstring).
_MAX_ALPHA_DEG = 45.0
# Chroma below this fraction of the brightest channel counts as grey.
_MIN_CHROMA = 1e-6
_HEMISPHERE_DEG = 180.0
_GRID_TOLERANCE_DEG = 1e-3
# An edge closer to the highlight than this many cells is not resolved by the map.
_RESOLVED_CELLS = 1.5
# The part of the row used: past the 45 deg of relation (3), with room for the spline.
_WINDOW_DEG = 60.0
# Cells needed on each side of the highlight: enough for the spline to see an edge.
_MIN_SIDE_CELLS = 3


def _gaussian_smooth(values: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    if sigma <= 0.0:
        return values
    radius = max(1, int(math.ceil(3.0 * sigma)))
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(values, radius, mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def _great_circle_deg(
    lat_deg: float, lon0_deg: float, lon_deg: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Angle between the normals (lat, lon0) and (lat, lon) on the unit sphere."""
    lat = math.radians(lat_deg)
    cos_d = math.sin(lat) ** 2 + math.cos(lat) ** 2 * np.cos(np.radians(lon_deg - lon0_deg))
    return np.degrees(np.arccos(np.clip(cos_d, -1.0, 1.0)))


def _steepest(spline: CubicSpline, lo: float, hi: float, sign: float) -> float:
    """Where ``sign * spline'`` is largest on [lo, hi].

    The first derivative of a cubic spline is piecewise quadratic, so its
    extrema are the roots of the (piecewise linear) second derivative or the
    ends of the interval: the search is exact, with no sampling grid.
    """
    second = spline.derivative(2)
    roots = np.asarray(second.roots(extrapolate=False), dtype=np.float64)
    candidates = np.concatenate([roots[(roots >= lo) & (roots <= hi)], [lo, hi]])
    rates = sign * np.asarray(spline(candidates, 1), dtype=np.float64)
    return float(candidates[int(np.argmax(rates))])


def estimate_shininess(
    rmap: NDArray[np.floating],
    res_deg: float,
    highlight_lat_deg: float,
    highlight_lon_deg: float,
    *,
    light_rgb: NDArray[np.floating] | tuple[float, float, float] | None = None,
    measure: str = "inverse_saturation",
    smoothing_cells: float = 0.0,
    physical: bool = True,
) -> ShininessEstimate:
    """Measure alpha_sat^max on a reflectance map and turn it into s by relation (3).

    ``rmap`` is the dense reflectance map ``(n_lat, n_lon, 3)`` of linear RGB
    over the front hemisphere of normals in the photo camera frame: row 0 is
    latitude +90 deg (up), column 0 longitude -90 deg (left), cell centres at
    ``lat = 90 - (i + 0.5) res`` and ``lon = -90 + (j + 0.5) res``. The highlight
    direction (the normal halfway between view and flash) is given by its
    latitude and longitude in degrees.

    The map is sampled along the latitude of the highlight (interpolating
    between the two nearest rows) and the measure is interpolated along the
    row by a cubic spline in the angle from the highlight. On each side, the
    angle where the measure changes fastest is the extremum of the spline's
    derivative, found exactly; the left and right angles are averaged
    (Sec. 4.2) and s follows from relation (3) with zeta = sin(alpha).

    ``measure``:

    * ``"inverse_saturation"`` (default) uses ``1 / S - 1 = min / (max - min)``
      where S = (max - min) / max is the HSV saturation. For a cell that is
      diffuse skin ``d k`` plus a white specular ``sigma``, ``max - min = d
      (k_max - k_min)`` does not depend on the specular, so this measure is
      ``(k_min + rho) / (k_max - k_min)``: affine in the ratio rho = sigma / d
      of relation (2). Its fastest change is therefore exactly the fastest
      change of rho, and relation (1) holds without approximation.
    * ``"saturation"`` uses S itself, the literal reading of the paper. S =
      (k_max - k_min) / (k_max + rho) is not affine in rho, and its fastest
      change moves away from the highlight when the specular outshines the
      diffuse, which makes s too small; kept for comparison.

    ``light_rgb``: the flash colour (from the probe, Sec. 4.1). The map is
    divided by it first, so that the specular becomes grey, as both measures
    assume. ``None`` takes the light as white.

    ``smoothing_cells``: the standard deviation, in cells, of a Gaussian
    applied to the measure along the row before interpolation (0 = none). A
    cell or so tames the noise of maps built from photographs, at the price of
    a small outward bias of the angle.

    ``physical`` is passed to :func:`shininess_from_zeta`.
    """
    if measure not in _MEASURES:
        raise InputError(f"measure: expected one of {_MEASURES}, found {measure!r}")
    m = np.asarray(rmap, dtype=np.float64)
    if m.ndim != 3 or m.shape[2] != 3 or m.shape[0] < 2 or m.shape[1] < 2 * _MIN_SIDE_CELLS:
        raise InputError(
            f"rmap: expected a reflectance map of shape (n_lat >= 2, n_lon >= "
            f"{2 * _MIN_SIDE_CELLS}, 3), found shape {np.shape(rmap)}"
        )
    res = float(res_deg)
    if not math.isfinite(res) or res <= 0.0:
        raise InputError(f"res_deg: expected a positive cell size in degrees, found {res_deg!r}")
    n_lat, n_lon = m.shape[0], m.shape[1]
    for name, n in (("n_lat", n_lat), ("n_lon", n_lon)):
        if abs(n * res - _HEMISPHERE_DEG) > _GRID_TOLERANCE_DEG:
            raise InputError(
                f"rmap: expected {name} * res_deg = 180 (a front hemisphere), found "
                f"{n} * {res} = {n * res}"
            )
    lat_h, lon_h = float(highlight_lat_deg), float(highlight_lon_deg)
    for name, value in (("highlight_lat_deg", lat_h), ("highlight_lon_deg", lon_h)):
        if not math.isfinite(value) or abs(value) >= 90.0:
            raise InputError(f"{name}: expected an angle in (-90, 90) degrees, found {value!r}")
    if not math.isfinite(smoothing_cells) or smoothing_cells < 0.0:
        raise InputError(
            f"smoothing_cells: expected a finite value >= 0, found {smoothing_cells!r}"
        )

    # The row at the highlight's latitude, interpolated between neighbouring rows.
    row_f = (90.0 - lat_h) / res - 0.5
    i0 = int(np.clip(math.floor(row_f), 0, n_lat - 2))
    w = float(np.clip(row_f - i0, 0.0, 1.0))
    row = (1.0 - w) * m[i0] + w * m[i0 + 1]
    if not np.all(np.isfinite(row)):
        raise InputError(
            f"rmap: rows {i0} and {i0 + 1} around the highlight hold NaN or infinite "
            "values; expected a filled (dense) map"
        )
    if np.any(row < 0.0):
        raise InputError("rmap: expected non-negative linear RGB, found negative values")
    if light_rgb is not None:
        light = np.asarray(light_rgb, dtype=np.float64).reshape(-1)
        if light.shape != (3,) or not np.all(np.isfinite(light)) or np.any(light <= 0.0):
            raise InputError(
                f"light_rgb: expected three finite positive values, found {light_rgb!r}"
            )
        row = row / light

    lon = -90.0 + (np.arange(n_lon, dtype=np.float64) + 0.5) * res
    dist = _great_circle_deg(lat_h, lon_h, lon)
    # Only cells near the highlight matter; far ones may face away from the flash
    # and be black (grey, no chroma).
    window = dist <= _WINDOW_DEG
    lon, dist, row = lon[window], dist[window], row[window]
    left = lon < lon_h
    signed = np.where(left, -dist, dist)  # increasing along the row
    n_left = int(np.count_nonzero(left))
    if n_left < _MIN_SIDE_CELLS or lon.size - n_left < _MIN_SIDE_CELLS:
        raise InputError(
            f"highlight_lon_deg: expected at least {_MIN_SIDE_CELLS} cells on each side of the "
            f"highlight, found {n_left} left and {lon.size - n_left} right"
        )
    top = row.max(axis=1)
    chroma = top - row.min(axis=1)
    if np.any(chroma <= _MIN_CHROMA * np.maximum(top, _MIN_CHROMA)):
        raise InputError(
            f"rmap: some cells within {_WINDOW_DEG:g} deg of the highlight are grey or black "
            "(no chroma); the saturation estimate needs coloured skin under a whiter light"
        )
    if measure == "inverse_saturation":
        values = row.min(axis=1) / chroma
        sign = -1.0  # the measure falls away from the highlight
    else:
        values = chroma / top
        sign = 1.0  # saturation rises away from the highlight
    values = _gaussian_smooth(values, smoothing_cells)

    spline = CubicSpline(signed, values)
    reach_left = min(_MAX_ALPHA_DEG, float(-signed[0]))
    reach_right = min(_MAX_ALPHA_DEG, float(signed[-1]))
    # Going left the angle grows as the signed coordinate falls: the sign flips.
    a_left = -_steepest(spline, -reach_left, 0.0, -sign)
    a_right = _steepest(spline, 0.0, reach_right, sign)
    alpha = 0.5 * (a_left + a_right)
    zeta = math.sin(math.radians(alpha))
    if zeta <= 0.0:
        raise InputError(
            "rmap: found no saturation change on either side of the highlight; expected a "
            "map with a visible flash highlight at the given position"
        )
    s = shininess_from_zeta(zeta, physical=physical)
    return ShininessEstimate(
        shininess=s,
        alpha_left_deg=a_left,
        alpha_right_deg=a_right,
        alpha_deg=alpha,
        zeta=zeta,
        measure=measure,
        at_resolution_limit=min(a_left, a_right) < _RESOLVED_CELLS * res,
        profile_angle_deg=signed,
        profile_measure=values,
        profile_rate=np.asarray(spline(signed, 1), dtype=np.float64),
    )
