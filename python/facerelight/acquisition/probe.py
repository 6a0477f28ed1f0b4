"""Light-probe analysis: the flash and the ambient light from a mirror ball (paper 4.1, Fig. 7).

A probe photograph shows a mirror ball taken with the camera orientation of the flash
photograph. Three things are read from it:

* the flash direction, from the saturated highlight: the sphere normal at the highlight
  halves the angle between the view ray and the light, ``(θl, φl) = (2θh, 2φh)``;
* the flash hue, from the unsaturated halo around the highlight (the highlight itself is
  clipped, so it carries no colour); the flash intensity is 1 by definition, so the hue
  is scaled to a largest channel of 1;
* the ambient light, colour and intensity, as a robust mean over a ring around the halo,
  kept away from the ball's rim where grazing reflections and the probe's support are,
  with the relative uncertainty of that mean (:func:`ambient_uncertainty`).

The probe camera's intrinsics are usually unknown (the probe is zoomed in), so the ball is
seen orthographically along the optical axis, view direction ``(0, 0, 1)`` in the camera
frame. When the probe's ``K`` is known the view ray of every pixel and the ball's
off-axis position are taken into account instead.

Decisions worth knowing:

* The highlight is the largest saturated region on the ball; when two saturated regions
  of similar size are found there is no clear peak and an :class:`InputError` is raised.
* A highlight that touches the ball's rim is still used, but part of it is hidden behind
  the rim, which pulls the estimate towards the ball's centre; a :class:`ProbeWarning` is
  issued and ``highlight_touches_rim`` is set.
* When there is no halo, the hue comes from the brightest unsaturated pixels next to the
  highlight (``hue_source == "highlight_edge"``, with a warning); when none of them is above
  the ambient level either, ``fallback_flash_rgb`` is used when given
  (``hue_source == "given"``), and otherwise an :class:`InputError` is raised.

Pixel coordinates follow the camera convention of the package: pixel (0, 0) has its centre
at (0, 0), x right, y down.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from ..colour import LUMINANCE_WEIGHTS, SATURATION_LEVEL, linear_to_srgb, srgb_to_linear
from ..errors import InputError

__all__ = [
    "Circle",
    "ProbeLabel",
    "ProbeAnalysis",
    "ProbeWarning",
    "find_ball",
    "classify_probe",
    "analyse_probe",
    "ambient_uncertainty",
    "probe_figure",
]


class ProbeLabel(IntEnum):
    """Per-pixel classes of a probe photograph (Fig. 7b)."""

    OUTSIDE = 0  # not on the ball
    BALL = 1  # on the ball, used for nothing
    AMBIENT = 2  # the ring the ambient light is measured on
    HALO = 3  # unsaturated glow around the highlight: gives the flash hue
    SATURATED = 4  # clipped by the sensor


class ProbeWarning(UserWarning):
    """The probe was analysed, but an estimate is less reliable than usual."""


# --- Constants -----------------------------------------------------------------------------

# One 8-bit code value, in sRGB-encoded units: smaller differences cannot be told from
# quantisation in an 8-bit photograph.
ONE_CODE = 1.0 / 255.0

# Ball detection.
BORDER_FRACTION = 0.02  # width of the image frame that samples the background
MIN_BORDER_PX = 2
SMOOTH_FRACTION = 0.003  # smoothing before segmentation, relative to the image size
MIN_SMOOTH_PX = 1.0
BACKGROUND_NOISE_SIGMAS = 6.0  # a ball pixel differs from the background by this many sigmas
MIN_BALL_RADIUS_PX = 8.0
MAX_BALL_AREA_FRACTION = 0.95  # a "ball" covering the whole picture is no ball
RAY_SPAN = 0.3  # rays sample radii within +-30 % of the coarse radius
RAY_STEP_PX = 0.25
RAY_SPACING_PX = 2.0  # one ray per this much rim length
MIN_RAYS, MAX_RAYS = 64, 1440
RIM_REFINE_ITERATIONS = 2
MIN_RIM_FRACTION = 0.3  # at least this share of the rays must give a rim point
MAX_RIM_GAP_RAD = math.pi  # the rim points must cover at least half the circle
RIM_OUTLIER_SIGMAS = 3.0
MIN_RIM_TOLERANCE_PX = 0.5
RIM_BLUR_SIGMAS = 3.0  # the rim's levels are read this many smoothing sigmas from it...
RIM_BAND_FRACTION = 0.02  # ...or this fraction of the radius, whichever is more
RIM_LEVEL_ITERATIONS = 4

# Classification.
RIM_MIX_PX = 1.5  # pixels this close to the rim mix ball and background
MAX_SATURATED_FRACTION = 0.5  # more of the ball clipped than this: "everything saturated"
AMBIGUOUS_PEAK_RATIO = 0.5  # a second saturated region this large (relative) leaves no peak
MIN_COS_WEIGHT = 0.05  # caps the solid-angle weight of grazing pixels
AMBIENT_MAX_RHO = 0.85  # the ambient is read inside this fraction of the ball radius
HALO_NOISE_SIGMAS = 5.0
HALO_MIN_EXCESS = 0.25  # a halo pixel is at least 25 % brighter than the ambient...
HALO_MIN_CODES = 2.0  # ...and at least two 8-bit code values brighter
MIN_HALO_PIXELS = 8
HIGHLIGHT_EDGE_PX = 2  # the "highlight edge" fallback looks this far around the highlight
EDGE_MIN_SIGMAS = 2.0
EDGE_BRIGHTEST_SHARE = 0.25
HALO_EXTENT_PERCENTILE = 99.0
AMBIENT_RING_GAP = 1.25  # the ring starts this many halo radii from the highlight...
AMBIENT_RING_WIDTH = 0.2  # ...and is this wide, relative to the ball radius
MIN_AMBIENT_PIXELS = 30
ROBUST_MEAN_SIGMAS = 3.0
AMBIENT_NOISE_ERRORS = 2.0  # the ambient's noise term: this many standard errors of its mean
# A ring whose sRGB-encoded values lie this close (in codes) to whole 8-bit codes came
# from an 8-bit file.
ON_CODE_TOLERANCE = 0.02
MAD_TO_SIGMA = 1.4826  # median absolute deviation to standard deviation, Gaussian noise

# Figure colours (linear RGB) and opacity.
FIGURE_COLOURS = {
    ProbeLabel.SATURATED: (1.0, 0.0, 0.0),
    ProbeLabel.HALO: (1.0, 1.0, 0.0),
    ProbeLabel.AMBIENT: (0.0, 0.0, 1.0),
}
FIGURE_RIM_COLOUR = (0.0, 1.0, 0.0)
FIGURE_OPACITY = 0.8
FIGURE_MID_GREY = 0.18


# --- Results -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Circle:
    """A circle in pixel coordinates (pixel (0, 0) centred at (0, 0))."""

    cx: float
    cy: float
    radius: float

    def to_dict(self) -> dict[str, float]:
        return {"cx": self.cx, "cy": self.cy, "radius": self.radius}


@dataclass(frozen=True, eq=False)
class ProbeAnalysis:
    """What a probe photograph says about the lighting (paper 4.1).

    ``direction_cam`` points from the ball towards the flash in the camera frame;
    ``direction_world`` is the same direction in world (``R^T d``), or None when no camera
    rotation was given. ``flash_rgb`` is the flash hue with a largest channel of 1;
    ``ambient_rgb`` is the ambient light in the units of the photograph (linear RGB): the
    room's radiance as the ball reflects it, so times the ball's reflectance, at the probe
    photograph's exposure. ``ambient_uncertainty`` is its relative uncertainty per channel
    (a bound: see :func:`ambient_uncertainty`), ``ambient_uncertainty_terms`` the terms
    that make it up.
    """

    circle: Circle
    labels: NDArray[np.uint8] = field(repr=False)
    highlight_px: tuple[float, float]
    highlight_normal_cam: tuple[float, float, float]
    direction_cam: tuple[float, float, float]
    direction_world: tuple[float, float, float] | None
    light_angle_deg: float  # angle between the flash and the direction back to the camera
    flash_rgb: tuple[float, float, float]
    hue_source: str  # "halo", "highlight_edge" or "given"
    ambient_rgb: tuple[float, float, float]
    saturated_pixels: int
    highlight_pixels: int
    halo_pixels: int
    ambient_pixels: int
    highlight_touches_rim: bool
    projection: str  # "orthographic" or "perspective" (probe K given)
    warnings: tuple[str, ...] = ()
    ambient_uncertainty: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ambient_uncertainty_terms: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def ambient_intensity(self) -> float:
        """Largest channel of ``ambient_rgb``, in the photograph's units."""
        return float(max(self.ambient_rgb))

    @property
    def ambient_hue(self) -> tuple[float, float, float]:
        """``ambient_rgb`` scaled to a largest channel of 1 (black stays black)."""
        m = self.ambient_intensity
        if m <= 0.0:
            return (0.0, 0.0, 0.0)
        r, g, b = self.ambient_rgb
        return (r / m, g / m, b / m)

    def to_dict(self) -> dict[str, Any]:
        """Everything but the label image, as plain JSON-ready values."""
        return {
            "circle": self.circle.to_dict(),
            "highlight_px": list(self.highlight_px),
            "highlight_normal_cam": list(self.highlight_normal_cam),
            "direction_cam": list(self.direction_cam),
            "direction_world": None if self.direction_world is None else list(self.direction_world),
            "light_angle_deg": self.light_angle_deg,
            "flash_rgb": list(self.flash_rgb),
            "hue_source": self.hue_source,
            "ambient_rgb": list(self.ambient_rgb),
            "ambient_intensity": self.ambient_intensity,
            "ambient_hue": list(self.ambient_hue),
            "saturated_pixels": self.saturated_pixels,
            "highlight_pixels": self.highlight_pixels,
            "halo_pixels": self.halo_pixels,
            "ambient_pixels": self.ambient_pixels,
            "ambient_uncertainty": list(self.ambient_uncertainty),
            "ambient_uncertainty_terms": {
                name: list(values) for name, values in self.ambient_uncertainty_terms.items()
            },
            "highlight_touches_rim": self.highlight_touches_rim,
            "projection": self.projection,
            "warnings": list(self.warnings),
        }


# --- Input checks --------------------------------------------------------------------------


def _check_probe(img: ArrayLike) -> NDArray[np.float32]:
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3:
        raise InputError(f"probe: expected a linear RGB image of shape (H, W, 3), got {a.shape}")
    if a.shape[0] < 16 or a.shape[1] < 16:
        raise InputError(f"probe: expected an image of at least 16x16 pixels, got {a.shape[:2]}")
    if a.dtype.kind not in "fiu":
        raise InputError(f"probe: expected a numeric image, got dtype {a.dtype}")
    out = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise InputError("probe: the image holds NaN or infinite values")
    return np.maximum(out, 0.0)


def _check_rotation(camera_r: ArrayLike) -> NDArray[np.float64]:
    r = np.asarray(camera_r, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise InputError(f"camera_R: expected a finite 3x3 rotation matrix, got shape {r.shape}")
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    det = float(np.linalg.det(r))
    if err > 1e-4 or det < 0.0:
        raise InputError(
            f"camera_R: expected a rotation (orthonormal, det +1), got |R R^T - I| = {err:.2e}"
            f" and det = {det:.4f}"
        )
    return r


def _check_k(probe_k: ArrayLike) -> NDArray[np.float64]:
    k = np.asarray(probe_k, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise InputError(f"probe_K: expected a finite 3x3 intrinsic matrix, got shape {k.shape}")
    if k[0, 0] <= 0.0 or k[1, 1] <= 0.0 or abs(k[2, 2] - 1.0) > 1e-9:
        raise InputError(
            "probe_K: expected positive focal lengths and K[2][2] == 1, got "
            f"fx={k[0, 0]}, fy={k[1, 1]}, K[2][2]={k[2, 2]}"
        )
    return k


# --- Small helpers -------------------------------------------------------------------------


def _luminance(rgb: NDArray[np.floating]) -> NDArray[np.float64]:
    return np.asarray(rgb, dtype=np.float64) @ LUMINANCE_WEIGHTS


def _code_step(level: float) -> float:
    """Linear spacing of one 8-bit sRGB code value around the linear value ``level``."""
    e = float(linear_to_srgb(np.array([level]))[0])
    e = min(max(e, 0.5 * ONE_CODE), 1.0 - 0.5 * ONE_CODE)
    hi = float(srgb_to_linear(np.array([e + 0.5 * ONE_CODE]))[0])
    lo = float(srgb_to_linear(np.array([e - 0.5 * ONE_CODE]))[0])
    return hi - lo


def _robust_spread(values: NDArray[np.floating]) -> tuple[float, float]:
    """Median and MAD-based standard deviation."""
    med = float(np.median(values))
    return med, MAD_TO_SIGMA * float(np.median(np.abs(values - med)))


def _disc_kernel(radius: int) -> NDArray[np.uint8]:
    r = max(int(radius), 1)
    return np.asarray(
        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)), dtype=np.uint8
    )


def _dilate(mask: NDArray[np.bool_], radius: int) -> NDArray[np.bool_]:
    return cv2.dilate(mask.astype(np.uint8), _disc_kernel(radius)).astype(bool)


# --- Ball detection ------------------------------------------------------------------------


def _fit_circle(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[float, float, float]:
    """Least-squares circle: algebraic (Kasa) start, then Gauss-Newton on the distances."""
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    sol, *_ = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)
    cx, cy = -0.5 * sol[0], -0.5 * sol[1]
    r = math.sqrt(max(cx * cx + cy * cy - sol[2], 1e-12))
    for _ in range(10):
        dx, dy = x - cx, y - cy
        d = np.maximum(np.hypot(dx, dy), 1e-12)
        res = d - r
        jac = np.stack([-dx / d, -dy / d, -np.ones_like(d)], axis=1)
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
        if float(np.abs(step).max()) < 1e-6:
            break
    return float(cx), float(cy), float(abs(r))


def _robust_circle(
    x: NDArray[np.float64], y: NDArray[np.float64]
) -> tuple[float, float, float, NDArray[np.bool_]]:
    """Circle fit that drops rim points off the circle (probe support, reflections)."""
    keep = np.ones(x.shape, dtype=bool)
    cx, cy, r = _fit_circle(x, y)
    for _ in range(10):
        res = np.abs(np.hypot(x - cx, y - cy) - r)
        tol = max(
            RIM_OUTLIER_SIGMAS * MAD_TO_SIGMA * float(np.median(res[keep])), MIN_RIM_TOLERANCE_PX
        )
        new_keep = res <= tol
        if int(new_keep.sum()) < 3:
            break
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
        cx, cy, r = _fit_circle(x[keep], y[keep])
    return cx, cy, r, keep


@dataclass(frozen=True)
class _Contrast:
    """How far every pixel is from the background colour, and where the ball starts."""

    encoded: NDArray[np.float64]  # distance in smoothed sRGB-encoded values
    linear: NDArray[np.float64]  # distance in smoothed linear values
    threshold: float  # on ``encoded``: above it a pixel is not background
    sigma: float  # smoothing, px


def _contrast(img: NDArray[np.float32]) -> _Contrast:
    """Distance of every smoothed pixel from the background colour seen on the image frame.

    The threshold that separates the ball from the background is set on sRGB-encoded values,
    where 8-bit quantisation is uniform, from the frame's own spread and never below one
    code value. Rim positions are then read on linear values, where a pixel straddling the
    rim is the area-weighted mean of ball and background.
    """
    h, w = img.shape[:2]
    sigma = max(MIN_SMOOTH_PX, SMOOTH_FRACTION * min(h, w))
    bw = max(MIN_BORDER_PX, int(round(BORDER_FRACTION * min(h, w))))
    frame = np.zeros((h, w), dtype=bool)
    frame[:bw, :] = frame[-bw:, :] = frame[:, :bw] = frame[:, -bw:] = True
    lin = np.minimum(img, 1.0)
    enc = cv2.GaussianBlur(linear_to_srgb(lin), (0, 0), sigma)
    lin = cv2.GaussianBlur(lin, (0, 0), sigma)
    d_enc = np.linalg.norm(enc - np.median(enc[frame], axis=0), axis=2).astype(np.float64)
    d_lin = np.linalg.norm(lin - np.median(lin[frame], axis=0), axis=2).astype(np.float64)
    level, noise = _robust_spread(d_enc[frame])
    threshold = level + max(BACKGROUND_NOISE_SIGMAS * noise, ONE_CODE)
    return _Contrast(d_enc, d_lin, threshold, sigma)


def _rim_points(
    con: _Contrast, cx: float, cy: float, radius: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Sub-pixel rim points along rays from (cx, cy).

    On each ray the outermost crossing of the background threshold is found first. The
    rim is then put where the linear profile crosses halfway between its level just inside
    and its level just outside the rim, iterated until the halfway point stops moving, so
    that neither the contrast (which varies around the ball) nor the sharpness of the rim
    shifts the centre.
    """
    n_rays = int(np.clip(round(2.0 * math.pi * radius / RAY_SPACING_PX), MIN_RAYS, MAX_RAYS))
    angles = np.linspace(0.0, 2.0 * math.pi, n_rays, endpoint=False)
    radii = np.arange(radius * (1.0 - RAY_SPAN), radius * (1.0 + RAY_SPAN), RAY_STEP_PX)
    xs = (cx + np.cos(angles)[:, None] * radii[None, :]).ravel()
    ys = (cy + np.sin(angles)[:, None] * radii[None, :]).ravel()
    shape = (n_rays, radii.size)
    p_enc = ndimage.map_coordinates(
        con.encoded, [ys, xs], order=1, mode="constant", cval=np.nan
    ).reshape(shape)
    p_lin = ndimage.map_coordinates(
        con.linear, [ys, xs], order=1, mode="constant", cval=np.nan
    ).reshape(shape)
    # Levels are read this far from the rim: past the blur of the smoothing and of the lens.
    band = int(
        math.ceil(max(RIM_BLUR_SIGMAS * con.sigma + 1.0, RIM_BAND_FRACTION * radius) / RAY_STEP_PX)
    )
    n = radii.size
    out_x: list[float] = []
    out_y: list[float] = []
    for i in range(n_rays):
        pe, pl = p_enc[i], p_lin[i]
        above = np.nonzero(pe >= con.threshold)[0]
        if above.size == 0:
            continue
        k = int(above[-1])
        if k + 2 * band >= n or not np.all(np.isfinite(pl[k : k + 2 * band + 1])):
            continue  # the rim is cut by the image border or lies outside the searched span
        outside = float(np.median(pl[k + band : k + 2 * band + 1]))
        j = k
        ok = False
        for _ in range(RIM_LEVEL_ITERATIONS):
            lo, hi = j - 2 * band, j - band + 1
            if lo < 0 or not np.all(np.isfinite(pl[lo:hi])):
                break
            if float(np.median(pe[lo:hi])) <= con.threshold:
                break  # no clear ball level inside this rim point
            mid = 0.5 * (float(np.median(pl[lo:hi])) + outside)
            idx = np.nonzero(pl[: k + 1] >= mid)[0] if mid > outside else np.empty(0, int)
            if idx.size == 0:
                break
            ok = True
            j_new = int(idx[-1])
            if j_new == j:
                break
            j = j_new
        if not ok or j + 1 >= n:
            continue
        drop = pl[j] - pl[j + 1]
        frac = (pl[j] - mid) / drop if drop > 0.0 else 0.0
        r_edge = radii[j] + float(np.clip(frac, 0.0, 1.0)) * RAY_STEP_PX
        out_x.append(cx + math.cos(angles[i]) * r_edge)
        out_y.append(cy + math.sin(angles[i]) * r_edge)
    return np.asarray(out_x), np.asarray(out_y), n_rays


def find_ball(img: ArrayLike) -> Circle:
    """Find the mirror ball in a probe photograph, to a fraction of a pixel.

    The ball is whatever stands out from the background colour seen on the image frame; it
    may be darker or brighter than the background. Its coarse centre is the centre of the
    largest inscribed disc of that region (which ignores a probe support attached to it),
    then rim points found along rays are fitted with an outlier-rejecting circle fit.
    Raises :class:`InputError` when no ball is found.
    """
    a = _check_probe(img)
    h, w = a.shape[:2]
    con = _contrast(a)
    mask = con.encoded > con.threshold
    area_fraction = float(mask.mean())
    if area_fraction > MAX_BALL_AREA_FRACTION:
        raise InputError(
            f"probe: no mirror ball found: {100 * area_fraction:.0f} % of the image differs from"
            " the colour of its border; expected a ball against a background visible all around"
        )
    clean = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, _disc_kernel(1))
    filled = ndimage.binary_fill_holes(clean > 0)
    dist = cv2.distanceTransform(filled.astype(np.uint8), cv2.DIST_L2, 5)
    r0 = float(dist.max())
    if r0 < MIN_BALL_RADIUS_PX:
        raise InputError(
            f"probe: no mirror ball found: the largest region that differs from the background"
            f" has an inscribed radius of {r0:.1f} px, expected at least {MIN_BALL_RADIUS_PX} px"
        )
    cy0, cx0 = np.unravel_index(int(np.argmax(dist)), dist.shape)
    cx, cy, radius = float(cx0), float(cy0), r0
    for _ in range(RIM_REFINE_ITERATIONS):
        xs, ys, n_rays = _rim_points(con, cx, cy, radius)
        if xs.size < max(MIN_RAYS // 4, MIN_RIM_FRACTION * n_rays):
            raise InputError(
                f"probe: no mirror ball found: only {xs.size} of {n_rays} rays met a clear rim"
                f" around ({cx:.1f}, {cy:.1f}) radius {radius:.1f} px"
            )
        cx, cy, radius, keep = _robust_circle(xs, ys)
        ang = np.sort(np.arctan2(ys[keep] - cy, xs[keep] - cx))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2.0 * math.pi]))
        if int(keep.sum()) < MIN_RIM_FRACTION * n_rays or float(gaps.max()) > MAX_RIM_GAP_RAD:
            raise InputError(
                f"probe: no mirror ball found: the rim points do not lie on one circle"
                f" ({int(keep.sum())} of {n_rays} fit, largest angular gap"
                f" {math.degrees(float(gaps.max())):.0f} deg)"
            )
    if not (0.0 <= cx < w and 0.0 <= cy < h) or radius < MIN_BALL_RADIUS_PX:
        raise InputError(
            f"probe: no mirror ball found: fitted circle ({cx:.1f}, {cy:.1f}) radius"
            f" {radius:.1f} px is not inside the {w}x{h} image"
        )
    return Circle(cx, cy, radius)


# --- Geometry ------------------------------------------------------------------------------


def _reflect(
    u: NDArray[np.float64],
    v: NDArray[np.float64],
    circle: Circle,
    probe_k: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """View rays, sphere normals and reflected rays (towards the light) at pixels (u, v).

    Orthographic: every view ray is (0, 0, 1) and the normal follows from the position on
    the disc. With the probe's K: the ball, of unit radius, is put where its outline spans
    the fitted circle's extent away from the optical axis, and each pixel's ray is
    intersected with it.
    """
    if probe_k is None:
        x = (u - circle.cx) / circle.radius
        y = (v - circle.cy) / circle.radius
        z = -np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, 1.0))
        normals = np.stack([x, y, z], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        views = np.zeros_like(normals)
        views[:, 2] = 1.0
    else:
        k_inv = np.linalg.inv(probe_k)
        pix = np.stack([u, v, np.ones_like(u)], axis=1)
        views = pix @ k_inv.T
        views /= np.linalg.norm(views, axis=1, keepdims=True)
        # Off the axis the ball's outline is an ellipse whose centre lies further out than the
        # image of the ball's centre: the outline spans polar angles beta - alpha to
        # beta + alpha around the optical axis, alpha the ball's angular radius.
        centre_n = k_inv @ np.array([circle.cx, circle.cy, 1.0])
        rho = math.hypot(float(centre_n[0]), float(centre_n[1]))
        radius_n = circle.radius / math.sqrt(probe_k[0, 0] * probe_k[1, 1])
        near, far = math.atan(rho - radius_n), math.atan(rho + radius_n)
        beta, alpha = 0.5 * (far + near), 0.5 * (far - near)
        azimuth = math.atan2(float(centre_n[1]), float(centre_n[0]))
        c = np.array(
            [math.sin(beta) * math.cos(azimuth), math.sin(beta) * math.sin(azimuth), math.cos(beta)]
        )
        distance = 1.0 / math.sin(alpha)
        centre = distance * c
        b = views @ centre
        disc = np.clip(b * b - (distance * distance - 1.0), 0.0, None)
        hit = (b - np.sqrt(disc))[:, None] * views
        normals = hit - centre
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    dots = np.sum(views * normals, axis=1, keepdims=True)
    reflected = views - 2.0 * dots * normals
    reflected /= np.linalg.norm(reflected, axis=1, keepdims=True)
    return views, normals, reflected


def _unit(v: NDArray[np.float64]) -> tuple[float, float, float]:
    n = v / np.linalg.norm(v)
    return (float(n[0]), float(n[1]), float(n[2]))


# --- Classification ------------------------------------------------------------------------


@dataclass(frozen=True)
class _Classes:
    ball: NDArray[np.bool_]
    saturated: NDArray[np.bool_]
    highlight: NDArray[np.bool_]
    halo: NDArray[np.bool_]
    ambient: NDArray[np.bool_]
    usable: NDArray[np.bool_]  # the ball the ambient may be read on (the ring is part of it)
    ambient_level: float
    ambient_noise: float
    highlight_px: tuple[float, float]
    touches_rim: bool
    notes: tuple[str, ...]


def _classify(img: NDArray[np.float32], circle: Circle) -> _Classes:
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    dist_c = np.hypot(xx - circle.cx, yy - circle.cy)
    ball = dist_c < circle.radius - RIM_MIX_PX
    n_ball = int(ball.sum())
    saturated = ball & (img.max(axis=2) >= SATURATION_LEVEL)
    n_sat = int(saturated.sum())
    lum = _luminance(img)
    if n_sat == 0:
        raise InputError(
            "probe: no highlight: no pixel on the ball is saturated (brightest channel"
            f" {float(img[ball].max()):.3f}, saturation at {SATURATION_LEVEL}); expected the flash"
            " to clip in its mirror reflection"
        )
    if n_sat > MAX_SATURATED_FRACTION * n_ball:
        raise InputError(
            f"probe: everything saturated: {100.0 * n_sat / n_ball:.0f} % of the ball is clipped,"
            f" expected a highlight covering less than {100 * MAX_SATURATED_FRACTION:.0f} %;"
            " take the probe photograph with a shorter exposure"
        )
    n_comp, comp, stats, _ = cv2.connectedComponentsWithStats(
        saturated.astype(np.uint8), connectivity=8
    )
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(areas)[::-1]
    if areas.size > 1 and areas[order[1]] >= AMBIGUOUS_PEAK_RATIO * areas[order[0]]:
        raise InputError(
            f"probe: no clear highlight peak: two saturated regions of {int(areas[order[0]])} and"
            f" {int(areas[order[1]])} pixels; expected one dominant flash reflection"
        )
    highlight = comp == int(order[0]) + 1
    n_hl = int(highlight.sum())
    hy, hx = np.nonzero(highlight)
    highlight_px = (float(hx.mean()), float(hy.mean()))
    touches_rim = bool(dist_c[highlight].max() >= circle.radius - RIM_MIX_PX - 1.0)

    # Ambient reference level, for thresholds: the ball away from every clipped pixel and
    # from the rim; the halo is small next to it, so the median is the ambient level.
    hl_radius = math.sqrt(n_hl / math.pi)
    near_sat = _dilate(saturated, int(math.ceil(2.0 * hl_radius)) + 2)
    zone = ball & ~near_sat & (dist_c <= AMBIENT_MAX_RHO * circle.radius)
    if int(zone.sum()) < MIN_AMBIENT_PIXELS:
        zone = ball & ~saturated
    if int(zone.sum()) < MIN_AMBIENT_PIXELS:
        raise InputError(
            f"probe: no ambient area: only {int(zone.sum())} unsaturated pixels on the ball,"
            f" expected at least {MIN_AMBIENT_PIXELS}"
        )
    amb_level, amb_noise = _robust_spread(lum[zone])
    halo_threshold = amb_level + max(
        HALO_NOISE_SIGMAS * amb_noise,
        HALO_MIN_EXCESS * amb_level,
        HALO_MIN_CODES * _code_step(amb_level),
    )

    # Halo: unsaturated pixels above the threshold, connected to the highlight.
    bright = ball & ~saturated & (lum > halo_threshold)
    _, cc = cv2.connectedComponents((bright | highlight).astype(np.uint8), connectivity=8)
    hl_label = int(cc[hy[0], hx[0]])
    halo = (cc == hl_label) & bright

    # Ambient ring around the halo, kept inside AMBIENT_MAX_RHO of the ball radius.
    lit = halo | highlight
    ly, lx = np.nonzero(lit)
    extent = float(
        np.percentile(np.hypot(lx - highlight_px[0], ly - highlight_px[1]), HALO_EXTENT_PERCENTILE)
    )
    r_in = AMBIENT_RING_GAP * extent + RIM_MIX_PX
    r_out = r_in + AMBIENT_RING_WIDTH * circle.radius
    dist_h = np.hypot(xx - highlight_px[0], yy - highlight_px[1])
    others = _dilate(saturated & ~highlight, int(math.ceil(hl_radius)) + 2)
    usable = ball & ~saturated & ~halo & ~others & (dist_c <= AMBIENT_MAX_RHO * circle.radius)
    notes: list[str] = []
    ambient = usable & (dist_h >= r_in) & (dist_h <= r_out)
    if int(ambient.sum()) < MIN_AMBIENT_PIXELS:
        ambient = usable & (dist_h >= r_in)
        notes.append(
            "probe: the ring around the halo is mostly off the ball; the ambient light was"
            " measured on the rest of the ball"
        )
    if int(ambient.sum()) < MIN_AMBIENT_PIXELS:
        raise InputError(
            f"probe: no ambient area: {int(ambient.sum())} usable pixels around the halo (halo"
            f" radius {extent:.1f} px on a ball of {circle.radius:.1f} px), expected at least"
            f" {MIN_AMBIENT_PIXELS}"
        )
    if touches_rim:
        notes.append(
            "probe: the highlight touches the ball's rim; part of it is hidden, which biases the"
            " flash direction towards the ball's centre"
        )
    return _Classes(
        ball=ball,
        saturated=saturated,
        highlight=highlight,
        halo=halo,
        ambient=ambient,
        usable=usable,
        ambient_level=amb_level,
        ambient_noise=amb_noise,
        highlight_px=highlight_px,
        touches_rim=touches_rim,
        notes=tuple(notes),
    )


def _labels(cls: _Classes) -> NDArray[np.uint8]:
    labels = np.full(cls.ball.shape, ProbeLabel.OUTSIDE, dtype=np.uint8)
    labels[cls.ball] = ProbeLabel.BALL
    labels[cls.ambient] = ProbeLabel.AMBIENT
    labels[cls.halo] = ProbeLabel.HALO
    labels[cls.saturated] = ProbeLabel.SATURATED
    return labels


def classify_probe(img: ArrayLike, circle: Circle | None = None) -> NDArray[np.uint8]:
    """Label image of a probe photograph, values of :class:`ProbeLabel` (Fig. 7b)."""
    a = _check_probe(img)
    return _labels(_classify(a, find_ball(a) if circle is None else circle))


def _robust_keep(rgb: NDArray[np.floating]) -> NDArray[np.bool_]:
    """The pixels whose luminance is within a few sigmas of the median."""
    lum = _luminance(rgb)
    med, sigma = _robust_spread(lum)
    sigma = max(sigma, _code_step(med))
    return np.asarray(np.abs(lum - med) <= ROBUST_MEAN_SIGMAS * sigma)


def _robust_mean(rgb: NDArray[np.floating]) -> NDArray[np.float64]:
    """Mean colour of the pixels whose luminance is within a few sigmas of the median."""
    return np.asarray(rgb[_robust_keep(rgb)], dtype=np.float64).mean(axis=0)


def _on_8bit_codes(rgb: NDArray[np.floating]) -> bool:
    """Whether linear values are those of an 8-bit sRGB file (whole codes once encoded)."""
    codes = linear_to_srgb(np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)) * 255.0
    return bool(np.all(np.abs(codes - np.round(codes)) <= ON_CODE_TOLERANCE))


def ambient_uncertainty(
    ring: NDArray[np.floating], rest: NDArray[np.floating]
) -> dict[str, NDArray[np.float64]]:
    """The relative uncertainty of the ambient read on the probe, per channel, and its terms.

    ``ring`` holds the (N, 3) linear pixels the ambient is the robust mean of, ``rest`` the
    other pixels of the ball it could have been read on (the usable ball outside the ring).
    What the probe photograph can resolve bounds the error of that mean, relative to it:

    * ``noise``: ``AMBIENT_NOISE_ERRORS`` standard errors of the mean (the spread sigma of
      the pixels the robust mean keeps, over sqrt(N));
    * ``quantisation``: in an 8-bit photograph (the ring's values on whole sRGB codes) every
      pixel is rounded to a code; without noise they all round the same way and the mean
      can be off by half a code step D, and noise of sigma dithers the rounding, the mean's
      error falling as exp(-2 pi^2 sigma^2 / D^2) (the quantiser's first Fourier term,
      Widrow's quantisation theorem): ``0.5 D exp(-2 pi^2 (sigma / D)^2)``. 0 for a float
      (EXR) probe;
    * ``room``: the ring reflects one band of directions around the flash's, a surface open
      to the room gathers light from all of them; how far the rest of the ball reads from
      the ring bounds how far the band is from the room as a whole (0 for a uniform room).
      Without enough rest pixels the ring's own spread stands in.

    Sigma for the dithering is the pixels' MAD sigma: where most of the ring shares one
    code it is 0, and the probe cannot show that noise dithers the rounding.

    The bound is their sum. What the probe cannot resolve is not in it: the ball's
    reflectance and the probe photograph's exposure relative to the flash (the ambient is
    in the photograph's units; acquisition's ambient scale k is what relates it to the
    flash's). Returns ``{"total", "noise", "quantisation", "room"}``, each three values.
    """
    ring = np.asarray(ring, dtype=np.float64)
    rest = np.asarray(rest, dtype=np.float64)
    kept = ring[_robust_keep(ring)]
    mean = kept.mean(axis=0)
    level = np.maximum(mean, 1e-12)
    noise = AMBIENT_NOISE_ERRORS * kept.std(axis=0) / math.sqrt(len(kept)) / level
    sigma = MAD_TO_SIGMA * np.median(np.abs(kept - np.median(kept, axis=0)), axis=0)
    quant = np.zeros(3)
    if _on_8bit_codes(ring):
        step = np.array([_code_step(float(v)) for v in mean])
        quant = 0.5 * step * np.exp(-2.0 * math.pi**2 * (sigma / step) ** 2) / level
    if len(rest) >= MIN_AMBIENT_PIXELS:
        room = np.abs(_robust_mean(rest) - mean) / level
    else:
        room = sigma / level
    return {"total": noise + quant + room, "noise": noise, "quantisation": quant, "room": room}


# The highlight-edge fallback needs at least this many pixels above the
# floor, or fewer whose summed excess is this many 8-bit code steps.
MIN_EDGE_PIXELS = 8
EDGE_MIN_CODES = 20.0


def _flash_hue(
    img: NDArray[np.float32],
    cls: _Classes,
    ambient_rgb: NDArray[np.float64],
    fallback: tuple[float, float, float] | None,
) -> tuple[NDArray[np.float64], str, NDArray[np.bool_], list[str]]:
    """Flash hue from the halo minus the ambient; sums weight the brighter, surer pixels."""
    notes: list[str] = []
    pixels = cls.halo
    source = "halo"
    if int(pixels.sum()) < MIN_HALO_PIXELS:
        ring = _dilate(cls.highlight, HIGHLIGHT_EDGE_PX) & cls.ball & ~cls.saturated
        lum = _luminance(img)
        ring_lum = lum[ring]
        pixels = np.zeros_like(ring)
        if ring_lum.size:
            cut = np.quantile(ring_lum, 1.0 - EDGE_BRIGHTEST_SHARE)
            floor = cls.ambient_level + max(
                EDGE_MIN_SIGMAS * cls.ambient_noise, _code_step(cls.ambient_level)
            )
            pixels = ring & (lum >= cut) & (lum > floor)
            # A few pixels that noise lifted just above the floor carry no
            # hue: a handful is trusted only when clearly brighter than it.
            excess_lum = float((lum[pixels] - cls.ambient_level).sum())
            if int(pixels.sum()) < MIN_EDGE_PIXELS and excess_lum < EDGE_MIN_CODES * _code_step(
                cls.ambient_level
            ):
                pixels = np.zeros_like(ring)
        source = "highlight_edge"
    excess = (np.asarray(img[pixels], dtype=np.float64) - ambient_rgb).sum(axis=0)
    if int(pixels.sum()) == 0 or float(excess.max()) <= 0.0:
        if fallback is None:
            raise InputError(
                "probe: no halo: no unsaturated pixel around the highlight is brighter than the"
                f" ambient level ({cls.ambient_level:.4f}), so the flash hue cannot be measured;"
                " give the flash colour (facerelight acquire --flash-rgb R,G,B; in Python,"
                " fallback_flash_rgb=)"
            )
        notes.append(
            "probe: no halo around the highlight; the given fallback flash colour was used"
        )
        return np.asarray(fallback, dtype=np.float64), "given", np.zeros_like(pixels), notes
    if source == "highlight_edge":
        notes.append(
            f"probe: no halo around the highlight; the hue comes from {int(pixels.sum())} pixels"
            " at its edge and is less reliable"
        )
    excess = np.maximum(excess, 0.0)
    return excess / float(excess.max()), source, pixels, notes


def analyse_probe(
    img: ArrayLike,
    camera_R: ArrayLike | None = None,  # named as in camera.json
    probe_K: ArrayLike | None = None,
    *,
    fallback_flash_rgb: tuple[float, float, float] | None = None,
) -> ProbeAnalysis:
    """Analyse a mirror-ball photograph: flash direction and hue, ambient light (paper 4.1).

    ``img`` is linear RGB float ``(H, W, 3)``. ``camera_R`` is the rotation of the flash
    photograph's camera (world to camera); with it the direction is also given in world.
    ``probe_K`` is the probe photograph's intrinsic matrix, when known; without it the ball
    is taken as seen orthographically along the optical axis. ``fallback_flash_rgb`` is the
    flash colour to use when the probe has no halo (see the module notes).

    Warnings are issued as :class:`ProbeWarning` and kept in ``warnings``.
    """
    a = _check_probe(img)
    rot = None if camera_R is None else _check_rotation(camera_R)
    k = None if probe_K is None else _check_k(probe_K)
    if fallback_flash_rgb is not None:
        fb = np.asarray(fallback_flash_rgb, dtype=np.float64)
        if fb.shape != (3,) or not np.all(np.isfinite(fb)) or fb.min() < 0.0 or fb.max() <= 0.0:
            raise InputError(
                f"fallback_flash_rgb: expected three non-negative values, not all zero, got {fb}"
            )
        fallback_flash_rgb = (
            float(fb[0] / fb.max()),
            float(fb[1] / fb.max()),
            float(fb[2] / fb.max()),
        )
    circle = find_ball(a)
    cls = _classify(a, circle)

    # Flash direction: mean of the reflected directions of the highlight's pixels, each
    # weighted by the solid angle it covers (which grows as 1/cos towards the rim).
    hy, hx = np.nonzero(cls.highlight)
    views, normals, refl = _reflect(hx.astype(np.float64), hy.astype(np.float64), circle, k)
    cos = np.maximum(np.abs(np.sum(views * normals, axis=1)), MIN_COS_WEIGHT)
    direction = np.sum(refl / cos[:, None], axis=0)
    direction_cam = _unit(direction)
    view_c, _, _ = _reflect(
        np.array([cls.highlight_px[0]]), np.array([cls.highlight_px[1]]), circle, k
    )
    normal_cam = _unit(np.asarray(direction_cam) - view_c[0])
    light_angle = math.degrees(
        math.acos(float(np.clip(-np.dot(direction_cam, view_c[0]), -1.0, 1.0)))
    )
    direction_world = None if rot is None else _unit(rot.T @ np.asarray(direction_cam))

    ambient_rgb = _robust_mean(a[cls.ambient])
    spread = ambient_uncertainty(a[cls.ambient], a[cls.usable & ~cls.ambient])
    flash, source, hue_pixels, hue_notes = _flash_hue(a, cls, ambient_rgb, fallback_flash_rgb)
    halo = cls.halo | hue_pixels
    cls = replace(cls, halo=halo)
    notes = list(cls.notes) + hue_notes
    for note in notes:
        warnings.warn(note, ProbeWarning, stacklevel=2)
    return ProbeAnalysis(
        circle=circle,
        labels=_labels(cls),
        highlight_px=cls.highlight_px,
        highlight_normal_cam=normal_cam,
        direction_cam=direction_cam,
        direction_world=direction_world,
        light_angle_deg=light_angle,
        flash_rgb=(float(flash[0]), float(flash[1]), float(flash[2])),
        hue_source=source,
        ambient_rgb=(float(ambient_rgb[0]), float(ambient_rgb[1]), float(ambient_rgb[2])),
        saturated_pixels=int(cls.saturated.sum()),
        highlight_pixels=int(cls.highlight.sum()),
        halo_pixels=int(halo.sum()),
        ambient_pixels=int(cls.ambient.sum()),
        highlight_touches_rim=cls.touches_rim,
        projection="orthographic" if k is None else "perspective",
        warnings=tuple(notes),
        ambient_uncertainty=_triple(spread["total"]),
        ambient_uncertainty_terms={
            name: _triple(spread[name]) for name in ("noise", "quantisation", "room")
        },
    )


def _triple(v: NDArray[np.float64]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def probe_figure(img: ArrayLike, analysis: ProbeAnalysis) -> NDArray[np.float32]:
    """Picture of the classification (Fig. 7b) as linear RGB float32 ``(H, W, 3)``.

    The photograph is brightened so that the ambient level reads mid-grey, then saturated
    pixels are tinted red, the halo yellow and the ambient ring blue; the fitted rim is
    drawn in green.
    """
    a = _check_probe(img)
    if analysis.labels.shape != a.shape[:2]:
        raise InputError(
            f"analysis: its label image is {analysis.labels.shape}, expected the probe image's"
            f" {a.shape[:2]}"
        )
    amb = float(_luminance(np.asarray(analysis.ambient_rgb)))
    gain = FIGURE_MID_GREY / amb if amb > 0.0 else 1.0
    out = np.clip(a * gain, 0.0, 1.0)
    for label, colour in FIGURE_COLOURS.items():
        sel = analysis.labels == label
        out[sel] = (1.0 - FIGURE_OPACITY) * out[sel] + FIGURE_OPACITY * np.asarray(colour)
    h, w = a.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    c = analysis.circle
    rim = np.abs(np.hypot(xx - c.cx, yy - c.cy) - c.radius) < 0.75
    out[rim] = FIGURE_RIM_COLOUR
    return np.ascontiguousarray(out, dtype=np.float32)
