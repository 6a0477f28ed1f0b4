"""Fitting the skin parameters of the Phong model to the flash photograph (Sec. 4.2).

With the shininess s fixed beforehand (:mod:`facerelight.acquisition.shininess`), the
remaining unknowns of the skin model are the skin colour (r, g, b), used for
both the ambient and the diffuse material colour, and the intensity i_s of the
grey specular colour (i_s, i_s, i_s). Section 4.1 adds one more: the ambient
light measured on the probe is scaled by k relative to the flash, because the
probe gives the ambient hue and intensity but not its intensity relative to
the flash. The flash photograph is modelled per skin pixel as::

    I = k A * skin + c * skin * max(n.l, 0) + c * i_s * max(r.v, 0)^s

with A the probe's ambient colour, c the flash colour (a point light, no
fall-off: Sec. 4.1 expresses its intensity relative to the photo), l the unit
vector from the surface point to the flash, v the one to the camera centre,
r = 2 (n.l) n - l, and the specular term only where n.l > 0.

The parameters minimise the L2 distance in CIE Luv over the skin pixels
(Sec. 4.2) by a varying-step gradient descent: each parameter has its own
step, which grows while its gradient keeps its sign and halves when the sign
flips or the loss rises (the "resilient" update of Riedmiller and Braun),
with exact gradients of the Luv distance. Steps start at a tenth of the
parameter range and end below a tolerance, so the search goes from coarse to
fine; it also runs first on small evenly spread subsets of the pixels, then
on larger ones and finally on all of them. The stages follow the paper: skin
colour and i_s with the ambient at the probe's value (k = 1), then k alone,
then (optionally) all five together.

The staged fit is a single pass of block-coordinate descent, so when the
probe's ambient is off (k != 1) the skin colour keeps a small bias (about
1.5 % for k = 1.5 on synthetic data); the joint polish removes it when the
model is exact. On a real photo, where Phong is only an approximation, the
joint polish trades skin colour for ambient freely (a very flat valley), so it
is off by default, as in the paper.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numpy.typing import NDArray

from ..colour import LUV_EPSILON, LUV_KAPPA, RGB_TO_XYZ, WHITE_UV, WHITE_XYZ, linear_to_luv
from ..errors import InputError

__all__ = [
    "PARAMETER_NAMES",
    "FitBounds",
    "FitSamples",
    "FitResult",
    "phong_flash",
    "fit_skin",
    "robustness_study",
]

PARAMETER_NAMES: tuple[str, ...] = ("skin_r", "skin_g", "skin_b", "specular", "ambient_scale")
"""The order of the parameter vector: skin RGB, specular intensity i_s, ambient scale k."""

_N_PARAMS = len(PARAMETER_NAMES)

FlashTerms = Callable[["FitSamples"], tuple[NDArray[np.float64], NDArray[np.float64]]]
"""A model's per-pixel diffuse and specular factors under the flash (see fit_skin)."""
_SKIN = np.array([True, True, True, False, False])
_SPECULAR = np.array([False, False, False, True, False])
_AMBIENT = np.array([False, False, False, False, True])

# Resilient-step constants: the usual growth and shrink factors of Rprop.
_STEP_GROW = 1.2
_STEP_SHRINK = 0.5
# Steps start at this fraction of each parameter's range (the coarse end) ...
_INITIAL_STEP_FRACTION = 0.1
# ... and may never exceed this fraction of it.
_MAX_STEP_FRACTION = 0.5
# The smallest pixel subset stops at this relative step; larger ones go finer.
_COARSE_TOL = 1e-4
# Pixel pyramid: each subset is this many times the previous one; a subset is only
# worth it when the next level is at least _PYRAMID_MIN_GAIN times larger.
_PYRAMID_RATIO = 4
_PYRAMID_MIN_GAIN = 2
# Below this length a direction is taken as undefined (a point on the light or camera).
_MIN_LENGTH = 1e-12


@dataclass(frozen=True)
class FitBounds:
    """Box bounds of the parameters.

    Defaults: skin colour in [0, 2] (the flash intensity is 1 and the photo is
    not saturated, so an albedo above 2 is meaningless); i_s in [0, 2] (a
    specular peak of twice the flash would saturate any well-exposed photo);
    k in [0, 4] (the probe measures the ambient colour and intensity; Sec. 4.1
    only adjusts its intensity relative to the flash, a small change in
    practice, so a factor 4 either side of the probe is generous). A range of
    one value (lower == upper) holds that parameter there.
    """

    skin: tuple[float, float] = (0.0, 2.0)
    specular: tuple[float, float] = (0.0, 2.0)
    ambient_scale: tuple[float, float] = (0.0, 4.0)

    def __post_init__(self) -> None:
        for name in ("skin", "specular", "ambient_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise InputError(
                    f"bounds.{name}: expected finite bounds 0 <= lower <= upper, found ({lo}, {hi})"
                )

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower bounds in PARAMETER_NAMES order."""
        return np.array([self.skin[0]] * 3 + [self.specular[0], self.ambient_scale[0]])

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper bounds in PARAMETER_NAMES order."""
        return np.array([self.skin[1]] * 3 + [self.specular[1], self.ambient_scale[1]])


def _as_points(value: object, name: str, n: int | None) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name}: expected an array of shape (N, 3), found shape {a.shape}")
    if a.shape[0] == 0:
        raise InputError(f"{name}: expected at least one skin pixel, found none")
    if n is not None and a.shape[0] != n:
        raise InputError(
            f"{name}: expected {n} rows, one per skin pixel like normals, found {a.shape[0]}"
        )
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: expected finite values, found NaN or infinity")
    return a


def _as_vector(value: object, name: str, non_negative: bool) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (3,):
        raise InputError(f"{name}: expected 3 values, found shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: expected finite values, found {a.tolist()}")
    if non_negative and np.any(a < 0.0):
        raise InputError(f"{name}: expected non-negative values, found {a.tolist()}")
    return a


def _check_shininess(shininess: float) -> float:
    s = float(shininess)
    if not math.isfinite(s) or s < 0.0:
        raise InputError(f"shininess: expected a finite exponent >= 0, found {shininess!r}")
    return s


@dataclass(frozen=True)
class FitSamples:
    """The skin pixels of the flash photo with their geometry (from a G-buffer).

    ``normals`` (N, 3) world normals (normalised here; a zero one is an
    error), ``positions`` (N, 3) world points in mm, ``photo`` (N, 3) linear
    RGB of the photograph; ``camera_centre``, ``light_position`` (mm) and
    ``light_rgb`` (the flash colour, max channel 1 by Sec. 4.1's convention)
    and ``ambient_rgb`` (measured on the probe) are 3-vectors.
    """

    normals: NDArray[np.float64]
    positions: NDArray[np.float64]
    photo: NDArray[np.float64]
    camera_centre: NDArray[np.float64]
    light_position: NDArray[np.float64]
    light_rgb: NDArray[np.float64]
    ambient_rgb: NDArray[np.float64]
    # The flash's intensity holds at this distance and falls off as
    # (d0 / d)^2 across the face; 0 for no fall-off.
    attenuation_distance: float = 0.0

    def __post_init__(self) -> None:
        normals = _as_points(self.normals, "normals", None)
        n = normals.shape[0]
        length = np.linalg.norm(normals, axis=1)
        if np.any(length < _MIN_LENGTH):
            bad = int(np.argmax(length < _MIN_LENGTH))
            raise InputError(f"normals: expected non-zero normals, found a zero one at row {bad}")
        photo = _as_points(self.photo, "photo", n)
        if np.any(photo < 0.0):
            raise InputError("photo: expected non-negative linear RGB, found negative values")
        object.__setattr__(self, "normals", normals / length[:, None])
        object.__setattr__(self, "positions", _as_points(self.positions, "positions", n))
        object.__setattr__(self, "photo", photo)
        object.__setattr__(
            self, "camera_centre", _as_vector(self.camera_centre, "camera_centre", False)
        )
        object.__setattr__(
            self, "light_position", _as_vector(self.light_position, "light_position", False)
        )
        object.__setattr__(self, "light_rgb", _as_vector(self.light_rgb, "light_rgb", True))
        object.__setattr__(self, "ambient_rgb", _as_vector(self.ambient_rgb, "ambient_rgb", True))
        d0 = float(self.attenuation_distance)
        if not math.isfinite(d0) or d0 < 0.0:
            raise InputError(f"attenuation_distance: expected a finite value >= 0, got {d0!r}")
        object.__setattr__(self, "attenuation_distance", d0)

    @property
    def count(self) -> int:
        """The number of skin pixels N."""
        return int(self.normals.shape[0])

    def subset(self, index: NDArray[np.integer]) -> FitSamples:
        """The samples at the given pixel indices."""
        return FitSamples(
            self.normals[index],
            self.positions[index],
            self.photo[index],
            self.camera_centre,
            self.light_position,
            self.light_rgb,
            self.ambient_rgb,
            self.attenuation_distance,
        )


@dataclass(frozen=True)
class FitResult:
    """The fitted skin parameters.

    ``loss`` is the root-mean-square CIE Luv distance per skin pixel between
    the photo and the render (the paper's L2 norm divided by sqrt(N), so that
    it does not depend on the number of pixels), over all pixels used by the
    final stage (``pixels`` of them). ``iterations`` counts descent steps (accepted or not) over
    all stages; ``history`` is the loss after each accepted step, on the pixel
    set of that phase.
    """

    skin_rgb: NDArray[np.float64]
    specular_intensity: float
    ambient_scale: float
    loss: float
    iterations: int
    converged: bool
    pixels: int
    history: list[float] = field(default_factory=list)

    @property
    def parameters(self) -> NDArray[np.float64]:
        """The parameter vector in PARAMETER_NAMES order."""
        return np.concatenate(
            [self.skin_rgb, [self.specular_intensity, self.ambient_scale]]
        ).astype(np.float64)


def _flash_terms(
    normals: NDArray[np.float64],
    positions: NDArray[np.float64],
    camera_centre: NDArray[np.float64],
    light_position: NDArray[np.float64],
    shininess: float,
    attenuation_distance: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """max(n.l, 0) and the specular factor max(r.v, 0)^s (zero where n.l <= 0),
    both times (d0 / d)^2 when an attenuation distance d0 > 0 is given."""
    to_light = light_position[None, :] - positions
    to_light_len = np.linalg.norm(to_light, axis=1, keepdims=True)
    l_dir = to_light / np.maximum(to_light_len, _MIN_LENGTH)
    to_eye = camera_centre[None, :] - positions
    v_dir = to_eye / np.maximum(np.linalg.norm(to_eye, axis=1, keepdims=True), _MIN_LENGTH)
    n_dot_l = np.einsum("ij,ij->i", normals, l_dir)
    lit = n_dot_l > 0.0
    reflected = 2.0 * n_dot_l[:, None] * normals - l_dir
    r_dot_v = np.clip(np.einsum("ij,ij->i", reflected, v_dir), 0.0, 1.0)
    # 0^0 = 1 keeps s = 0 meaning "constant specular"; huge s underflows to 0 quietly.
    with np.errstate(under="ignore"):
        specular = np.where(lit, np.power(r_dot_v, shininess), 0.0)
    diffuse = np.maximum(n_dot_l, 0.0)
    if attenuation_distance > 0.0:
        falloff = (attenuation_distance / np.maximum(to_light_len[:, 0], _MIN_LENGTH)) ** 2
        diffuse = diffuse * falloff
        specular = specular * falloff
    return diffuse, specular


def phong_flash(
    normals: NDArray[np.floating],
    positions: NDArray[np.floating],
    camera_centre: NDArray[np.floating] | Sequence[float],
    light_position: NDArray[np.floating] | Sequence[float],
    light_rgb: NDArray[np.floating] | Sequence[float],
    ambient_rgb: NDArray[np.floating] | Sequence[float],
    skin_rgb: NDArray[np.floating] | Sequence[float],
    specular_intensity: float,
    shininess: float,
    attenuation_distance: float = 0.0,
) -> NDArray[np.float64]:
    """The Phong model of Sec. 4 under the flash, per point: linear RGB (N, 3).

    ``I = A_l * skin + light_rgb * skin * max(n.l, 0) + light_rgb * i_s * max(r.v, 0)^s``
    with ``A_l = ambient_rgb`` (pass the scaled ambient k * A yourself). Normals
    are normalised; the result is finite for any shininess in [0, 1e6] and
    beyond, including where r.v < 0 or n.l <= 0.
    """
    n = _as_points(normals, "normals", None)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.maximum(length, _MIN_LENGTH)
    p = _as_points(positions, "positions", n.shape[0])
    c = _as_vector(light_rgb, "light_rgb", True)
    a = _as_vector(ambient_rgb, "ambient_rgb", True)
    skin = _as_vector(skin_rgb, "skin_rgb", True)
    i_s = float(specular_intensity)
    if not math.isfinite(i_s) or i_s < 0.0:
        raise InputError(
            f"specular_intensity: expected a finite value >= 0, found {specular_intensity!r}"
        )
    diffuse, specular = _flash_terms(
        n,
        p,
        _as_vector(camera_centre, "camera_centre", False),
        _as_vector(light_position, "light_position", False),
        _check_shininess(shininess),
        float(attenuation_distance),
    )
    return skin * (a + c * diffuse[:, None]) + i_s * c * specular[:, None]


def phong_terms(
    samples: FitSamples, shininess: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Phong's diffuse and specular factors under the flash at the samples
    (the paper's model's :data:`FlashTerms`)."""
    return _flash_terms(
        samples.normals,
        samples.positions,
        samples.camera_centre,
        samples.light_position,
        shininess,
        samples.attenuation_distance,
    )


def _luv_vjp(rgb: NDArray[np.float64], residual: NDArray[np.float64]) -> NDArray[np.float64]:
    """residual (N, 3) in Luv pulled back to RGB: J_luv(rgb)^T residual, per pixel.

    The analytic derivative of :func:`facerelight.colour.linear_to_luv`
    (same constants, same branches; where x + 15 y + 3 z = 0 the chromaticity
    is the constant white point, so u and v only vary through L).
    """
    xyz = rgb @ RGB_TO_XYZ.T
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    y_n = WHITE_XYZ[1]
    yr = y / y_n
    bright = yr > LUV_EPSILON
    root = np.cbrt(np.maximum(yr, LUV_EPSILON))
    lum = np.where(bright, 116.0 * root - 16.0, LUV_KAPPA * yr)
    d_lum_dy = np.where(bright, (116.0 / 3.0 / y_n) / (root * root), LUV_KAPPA / y_n)
    denom = x + 15.0 * y + 3.0 * z
    positive = denom > 0.0
    inv = np.where(positive, 1.0 / np.where(positive, denom, 1.0), 0.0)
    e_l, e_u, e_v = residual[:, 0], residual[:, 1], residual[:, 2]
    # u = 13 L (u' - u'_n) with u' = 4x / denom, v likewise with v' = 9y / denom.
    up_rel = np.where(positive, 4.0 * x * inv, WHITE_UV[0]) - WHITE_UV[0]
    vp_rel = np.where(positive, 9.0 * y * inv, WHITE_UV[1]) - WHITE_UV[1]
    w = 13.0 * lum * inv * inv
    eu_x = e_u * x
    ev_y = e_v * y
    g = np.empty_like(xyz)
    g[:, 0] = w * (4.0 * e_u * (denom - x) - 9.0 * ev_y)
    g[:, 1] = d_lum_dy * (e_l + 13.0 * (e_u * up_rel + e_v * vp_rel)) + w * (
        9.0 * e_v * (denom - 15.0 * y) - 60.0 * eu_x
    )
    g[:, 2] = w * (-12.0 * eu_x - 27.0 * ev_y)
    return g @ RGB_TO_XYZ


class _Problem:
    """The Luv loss of one set of skin pixels, with the geometry precomputed.

    Only the five parameters change during the fit, and the render is linear
    in each of them: ``R = skin * (k A + B) + i_s * C`` with B = c max(n.l, 0)
    and C = c max(r.v, 0)^s fixed per pixel.
    """

    def __init__(
        self, samples: FitSamples, shininess: float, terms: FlashTerms | None = None
    ) -> None:
        diffuse, specular = (terms or partial(phong_terms, shininess=shininess))(samples)
        self.ambient = samples.ambient_rgb
        self.diffuse = samples.light_rgb[None, :] * diffuse[:, None]
        self.specular = samples.light_rgb[None, :] * specular[:, None]
        self.target = linear_to_luv(samples.photo)
        self.count = samples.count

    def render(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        skin, i_s, k = theta[:3], theta[3], theta[4]
        return skin * (k * self.ambient + self.diffuse) + i_s * self.specular

    def loss(self, theta: NDArray[np.float64]) -> float:
        """Mean squared Luv distance per pixel."""
        diff = linear_to_luv(self.render(theta)) - self.target
        return float(np.einsum("ij,ij->", diff, diff)) / self.count

    def loss_and_gradient(self, theta: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        rgb = self.render(theta)
        diff = linear_to_luv(rgb) - self.target
        loss = float(np.einsum("ij,ij->", diff, diff)) / self.count
        g_rgb = _luv_vjp(rgb, diff) * (2.0 / self.count)
        skin, k = theta[:3], theta[4]
        grad = np.empty(_N_PARAMS)
        grad[:3] = np.einsum("ij,ij->j", g_rgb, k * self.ambient + self.diffuse)
        grad[3] = float(np.einsum("ij,ij->", g_rgb, self.specular))
        grad[4] = float(g_rgb.sum(axis=0) @ (skin * self.ambient))
        return loss, grad


@dataclass
class _Descent:
    theta: NDArray[np.float64]
    loss: float
    iterations: int
    converged: bool
    history: list[float]


def _resilient_descent(
    problem: _Problem,
    theta0: NDArray[np.float64],
    free: NDArray[np.bool_],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    initial_step: NDArray[np.float64],
    min_step: NDArray[np.float64],
    max_iter: int,
) -> _Descent:
    """Varying-step gradient descent on the free parameters inside the box.

    Per parameter: move against the sign of its partial derivative by its own
    step; grow the step (x1.2) while the sign holds, halve it when the sign
    flips (and skip that move, iRprop-); a step that raises the loss is
    undone and the steps that caused it are halved. Converged when the step of
    every parameter with a non-zero projected gradient is below ``min_step``.
    """
    span = upper - lower
    max_step = _MAX_STEP_FRACTION * span
    theta = np.clip(theta0, lower, upper)
    loss, grad = problem.loss_and_gradient(theta)
    step = np.where(free, np.minimum(initial_step, max_step), 0.0)
    previous = np.zeros(_N_PARAMS)
    history: list[float] = []
    converged = False
    iterations = 0
    while iterations < max_iter:
        # Projected gradient: a bound that the gradient pushes against holds.
        g = np.where(free, grad, 0.0)
        pinned = ((theta <= lower) & (g > 0.0)) | ((theta >= upper) & (g < 0.0))
        g[pinned] = 0.0
        # A parameter the loss does not depend on here (zero gradient) holds too.
        active = g != 0.0
        if not np.any(g != 0.0):
            converged = True
            break
        agreement = g * previous
        step = np.where(
            agreement > 0.0,
            np.minimum(step * _STEP_GROW, max_step),
            np.where(agreement < 0.0, step * _STEP_SHRINK, step),
        )
        if np.all(step[active] < min_step[active]):
            converged = True
            break
        move = np.where(agreement < 0.0, 0.0, np.sign(g))
        iterations += 1
        if not np.any(move != 0.0):
            previous = np.where(agreement < 0.0, 0.0, g)
            continue
        candidate = np.clip(theta - move * step, lower, upper)
        new_loss, new_grad = problem.loss_and_gradient(candidate)
        if new_loss <= loss:
            theta, loss, grad = candidate, new_loss, new_grad
            previous = np.where(agreement < 0.0, 0.0, g)
            history.append(math.sqrt(loss))
        else:
            step = np.where(move != 0.0, step * _STEP_SHRINK, step)
            previous = np.zeros(_N_PARAMS)
    return _Descent(theta, loss, iterations, converged, history)


def _even_subset(count: int, size: int) -> NDArray[np.intp]:
    """``size`` indices spread evenly over range(count) (deterministic)."""
    if size >= count:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, size).round().astype(np.intp))


def fit_skin(
    samples: FitSamples,
    shininess: float,
    start: Sequence[float] | NDArray[np.floating] | None = None,
    rng: np.random.Generator | None = None,
    max_iter: int = 2000,
    tol: float = 1e-6,
    *,
    bounds: FitBounds | None = None,
    coarse_pixels: int | None = 4096,
    max_pixels: int | None = None,
    joint_polish: bool = False,
    saturation_level: float | None = None,
    terms: FlashTerms | None = None,
) -> FitResult:
    """Fit skin colour, specular intensity and ambient scale to the flash photo.

    ``start`` is a parameter vector (skin r, g, b, i_s, k). Without one, a
    random start uniform in the bounds is drawn from ``rng`` when given, else
    the linear least-squares solution in RGB (k = 1) is used: a good start only
    saves iterations. ``max_iter`` bounds the steps of each descent phase;
    ``tol`` is the final step size relative to each parameter's range.

    Stages (Sec. 4.1 and 4.2): 1) skin and i_s with k = 1; 2) k alone; 3) with
    ``joint_polish`` all five together. Each stage runs on a pyramid of evenly
    spread pixel subsets, ``coarse_pixels``, 4x that, ... and finally all
    pixels (or ``max_pixels`` evenly spread ones), with the relative step
    tolerance falling from 1e-4 on the smallest subset to ``tol`` on all
    pixels; ``coarse_pixels = None`` uses all pixels throughout.

    ``saturation_level``: pixels whose photo value reaches it in any channel
    (clipped in an 8-bit photo) are left out.

    ``terms`` replaces the Phong model's per-pixel diffuse and specular
    factors under the flash (max(n.l, 0) and max(r.v, 0)^s, times the
    fall-off) by those of another model linear in the skin colour and i_s:
    a function of the samples returning the two (N,) arrays (see
    :func:`facerelight.shading.light_factors`); ``shininess`` is then unused.
    """
    s = _check_shininess(shininess)
    if not isinstance(samples, FitSamples):
        raise InputError(f"samples: expected FitSamples, found {type(samples).__name__}")
    if max_iter < 1:
        raise InputError(f"max_iter: expected at least 1, found {max_iter}")
    if not math.isfinite(tol) or not 0.0 < tol < 1.0:
        raise InputError(f"tol: expected a relative step in (0, 1), found {tol!r}")
    for name, value in (("coarse_pixels", coarse_pixels), ("max_pixels", max_pixels)):
        if value is not None and value < 1:
            raise InputError(f"{name}: expected a positive pixel count or None, found {value}")
    box = bounds if bounds is not None else FitBounds()
    lower, upper = box.lower, box.upper
    span = upper - lower

    if saturation_level is not None:
        keep = np.flatnonzero(np.all(samples.photo < saturation_level, axis=1))
        if keep.size == 0:
            raise InputError(
                f"photo: every skin pixel reaches the saturation level {saturation_level}"
            )
        samples = samples.subset(keep)
    if max_pixels is not None:
        samples = samples.subset(_even_subset(samples.count, max_pixels))
    full = _Problem(samples, s, terms)
    # The pixel pyramid: evenly spread subsets growing by _PYRAMID_RATIO, then all.
    levels: list[_Problem] = []
    if coarse_pixels is not None:
        size = coarse_pixels
        while size * _PYRAMID_MIN_GAIN < samples.count:
            levels.append(_Problem(samples.subset(_even_subset(samples.count, size)), s, terms))
            size *= _PYRAMID_RATIO
    levels.append(full)

    if start is not None:
        theta = np.asarray(start, dtype=np.float64).reshape(-1)
        if theta.shape != (_N_PARAMS,) or not np.all(np.isfinite(theta)):
            raise InputError(
                f"start: expected {_N_PARAMS} finite values {PARAMETER_NAMES}, found "
                f"{np.asarray(start).tolist()}"
            )
        theta = np.clip(theta, lower, upper)
    elif rng is not None:
        theta = rng.uniform(lower, upper)
    else:
        theta = _least_squares_start(samples, full, lower, upper)

    # Stage 1 holds the ambient at the probe's value; the start's k waits for stage 2.
    k_start = float(theta[4])
    theta[4] = float(np.clip(1.0, lower[4], upper[4]))
    stages: list[NDArray[np.bool_]] = [_SKIN | _SPECULAR, _AMBIENT]
    if joint_polish:
        stages.append(_SKIN | _SPECULAR | _AMBIENT)
    if not np.any(samples.ambient_rgb > 0.0):
        # No ambient light: k has no effect on the render and stays at 1.
        stages = [_SKIN | _SPECULAR]

    history: list[float] = []
    iterations = 0
    converged = True
    for index, free in enumerate(stages):
        if index == 1:
            theta[4] = k_start
        step = _INITIAL_STEP_FRACTION * span
        for level, problem in enumerate(levels):
            # Tolerances fall geometrically from _COARSE_TOL on the smallest subset
            # to tol on all pixels; each level starts from steps 10x its predecessor's end.
            fraction = level / (len(levels) - 1) if len(levels) > 1 else 1.0
            coarse_tol = max(_COARSE_TOL, tol)
            level_tol = coarse_tol ** (1.0 - fraction) * tol**fraction
            run = _resilient_descent(
                problem, theta, free, lower, upper, step, level_tol * span, max_iter
            )
            theta, iterations = run.theta, iterations + run.iterations
            history.extend(run.history)
            step = 10.0 * level_tol * span
            if level == len(levels) - 1:
                converged = converged and run.converged
    return FitResult(
        skin_rgb=theta[:3].copy(),
        specular_intensity=float(theta[3]),
        ambient_scale=float(theta[4]),
        loss=math.sqrt(full.loss(theta)),
        iterations=iterations,
        converged=converged,
        pixels=full.count,
        history=history,
    )


def _least_squares_start(
    samples: FitSamples, problem: _Problem, lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Linear least squares in RGB for skin and i_s at k = 1 (a start, not the fit)."""
    n = problem.count
    design = np.zeros((3 * n, 4))
    for ch in range(3):
        rows = slice(ch * n, (ch + 1) * n)
        design[rows, ch] = problem.ambient[ch] + problem.diffuse[:, ch]
        design[rows, 3] = problem.specular[:, ch]
    target = samples.photo.T.reshape(-1)
    solution = np.linalg.lstsq(design, target, rcond=None)[0]
    return np.clip(np.concatenate([solution, [1.0]]), lower, upper)


def robustness_study(
    samples: FitSamples,
    shininess: float,
    n_starts: int = 200,
    seed: int = 0,
    *,
    max_pixels: int | None = 8192,
    bounds: FitBounds | None = None,
    tol: float = 1e-6,
    joint_polish: bool = False,
    saturation_level: float | None = None,
) -> dict[str, object]:
    """Run the fit from ``n_starts`` random starts uniform in the bounds (Sec. 4.2).

    For speed each fit uses ``max_pixels`` evenly spread skin pixels (None =
    all); the other keywords are passed to :func:`fit_skin`. Returns a dict
    with ``n_starts``, ``n_converged``, ``pixels`` (per fit), ``parameters``
    (PARAMETER_NAMES), and ``mean``, ``std``, ``rel_std_percent`` (std / |mean|
    in percent) and ``max_rel_dev_percent`` (largest |value - mean| / |mean|
    in percent), each a dict keyed by parameter name; ``loss`` (mean and std
    of the final RMS Luv distance) and ``values``, the (n_starts, 5) results.
    """
    if n_starts < 2:
        raise InputError(f"n_starts: expected at least 2 starts, found {n_starts}")
    rng = np.random.default_rng(seed)
    values = np.empty((n_starts, _N_PARAMS))
    losses = np.empty(n_starts)
    n_converged = 0
    pixels_used = 0
    for i in range(n_starts):
        result = fit_skin(
            samples,
            shininess,
            rng=rng,
            tol=tol,
            bounds=bounds,
            max_pixels=max_pixels,
            joint_polish=joint_polish,
            saturation_level=saturation_level,
        )
        values[i] = result.parameters
        losses[i] = result.loss
        n_converged += int(result.converged)
        pixels_used = result.pixels
    mean = values.mean(axis=0)
    std = values.std(axis=0, ddof=1)
    scale = np.where(np.abs(mean) > 0.0, np.abs(mean), 1.0)
    rel = 100.0 * std / scale
    dev = 100.0 * np.abs(values - mean).max(axis=0) / scale
    return {
        "n_starts": n_starts,
        "n_converged": n_converged,
        "pixels": pixels_used,
        "parameters": PARAMETER_NAMES,
        "mean": dict(zip(PARAMETER_NAMES, mean.tolist())),
        "std": dict(zip(PARAMETER_NAMES, std.tolist())),
        "rel_std_percent": dict(zip(PARAMETER_NAMES, rel.tolist())),
        "max_rel_dev_percent": dict(zip(PARAMETER_NAMES, dev.tolist())),
        "loss": {"mean": float(losses.mean()), "std": float(losses.std(ddof=1))},
        "values": values,
    }
