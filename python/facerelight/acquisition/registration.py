"""Does the photo line up with the mesh? The registration of a capture.

Everything acquisition measures reads the photo at the pixels where the
camera projects the mesh: a camera of another capture or pose, or a
cropped or rotated photo, gives a reflectance map of background and hair,
a specular intensity of 0 and a smeared detail texture, without an error.
This module scores how well the mesh's outline, projected by the camera,
lies on the photo's edges.

The outline is the silhouette's border where the scan is seen edge-on (the
occluding contour: the head against what is behind it). Where the scan is
merely cut off (the neck, a mask-like scan's forehead) the photo's subject
goes on and shows no edge, so those pixels are left out. The outline is
halved by the direction of its normal, two ways: sideways or up-down, and
along one diagonal or the other. A shift slides the part of the outline
that runs along it along itself, unseen; the half whose normals lie within
45 degrees of the shift sees it whole. For each half:

- ``share``: the fraction of its pixels within ``r`` of an edge of the
  photo, ``r`` = 1.5 % of the face's size ``L`` (the square root of the
  silhouette's area; at least 1.5 px): edges are found to a pixel or two,
  and a camera calibrated on landmarks reprojects to 1 or 2 px (the
  ``calibrate`` command's, ``benches/imperfect_camera.py``), which ``r``
  must hold, while the smaller ``r`` the sharper the test;
- ``chance``: the same fraction for the outline moved by a tenth of ``L``,
  the median over 8 directions: what an outline near the face, but not on
  it, scores in this photo, with its hair, texture and background;
- ``(share - chance) / (1 - chance)``: 1 when the outline lies on the
  photo's edges, 0 when it is no closer to them than chance.

The score is the worst half's. What it means: an outline off by ``d``
moves each point of the half facing the offset by ``d cos(theta)`` across
its edge, theta within 45 degrees of the offset, so for a face-sized
ellipse that half keeps its points within ``r`` only while
``d cos(theta) <= r``: its score is 1 up to ``d = r`` and reaches chance, 0,
at ``d = sqrt(2) r``, 2 % of the face's size. A rotation counts through the
offsets it gives to the outline's points. So any registration error past 2
% of the face scores near 0, and a registered capture scores 1 less the
part of its outline where the photo has no edge: hair as dark as the room,
hair the scan lacks, a background as bright as the face. The thresholds
say how much of that is believable: below ``WARN`` (0.5) half of the worst
half is missing beyond chance, and acquisition warns; below ``REFUSE``
(0.25) three quarters are, which under a flash, that lights the face far
more than the room behind it, is a mesh that is not where the photo's face
is, and acquisition refuses. Neither number is fitted to any capture.

What the score sees less well: errors that leave the outline on edges of
the photo. A mirrored photo of a nearly symmetric face, seen from the
front, keeps its outline; a head is nearly round about its own vertical
axis, so a turn about it moves the outline less than the face. These
reach the warning sooner than the refusal, or neither.

The edges are found on the photo's log luminance, so that a step means the
same contrast in the dark hair as on the lit skin: 2^-6 of the face's
median luminance (of its pixels that did not clip) is the floor (the
darkest hair is about 4 stops under skin under the same light; below that
are noise and 8-bit quantisation), an edge a step of at least 0.15 stop
(11 %) over a 1.5 px blur, and never below 4 standard deviations of the
photo's own gradient noise, estimated from the median gradient (most
pixels are flat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..colour import SATURATION_LEVEL

__all__ = [
    "REFUSE",
    "WARN",
    "Registration",
    "RegistrationWarning",
    "measure_registration",
    "occluding_outline",
]

# The score's thresholds (see the module's docstring for why these).
WARN = 0.5
REFUSE = 0.25

# The luminance weights of Rec. 709 (linear RGB).
_LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)
# The log luminance's floor, in stops under the face's median luminance.
_FLOOR_STOPS = 6.0
# Log luminance is quantised to this many levels a stop (8 bits: 8 stops).
_LEVELS_PER_STOP = 32.0
# Blur before edges (px), and the smallest step an edge is (stops).
_BLUR_PX = 1.5
_EDGE_STOPS = 0.15
# An edge's gradient is at least this many standard deviations of the noise.
_NOISE_SIGMAS = 4.0
# The median of a Rayleigh variable is sigma * sqrt(2 ln 2): a 2-D gradient
# of pure noise, per component sigma.
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))
# Sobel's 3x3 kernel weighs a unit slope 8 times.
_SOBEL_GAIN = 8.0
# The outline: border pixels where the surface is seen within this cosine
# of edge-on (60 degrees or more from the view).
_GRAZING_COS = 0.5
# The tolerance, as a fraction of the face's size and at least in pixels.
_TOLERANCE = 0.015
_MIN_TOLERANCE_PX = 1.5
# Larger faces are looked at downscaled to this size (px, the square root of
# the silhouette's area): a blur of 1.5 px is then the same share of any face.
_WORK_SIZE = 400.0
# The chance outlines: moved by this fraction of the face's size, in 8 directions.
_CHANCE_SHIFT = 0.1
_CHANCE_DIRECTIONS = 8
# A half of the outline is scored only with at least this share of the
# outline's pixels and this many pixels.
_MIN_HALF_SHARE = 0.15
_MIN_HALF_PIXELS = 30


class RegistrationWarning(UserWarning):
    """The photo lines up with the mesh only roughly (a registration score
    between :data:`REFUSE` and :data:`WARN`)."""


@dataclass(frozen=True)
class Registration:
    """How well the mesh's outline lies on the photo's edges (see the module).

    ``score`` (from -1 to 1) is None when it could not be measured (``note``
    says why): no edge-on outline, a photo black, clipped or without edges
    around the face, or with edges everywhere."""

    score: float | None
    share: float | None
    chance: float | None
    outline_pixels: int
    tolerance_px: float
    note: str = ""

    @property
    def verdict(self) -> str:
        """``"good"``, ``"rough"`` (under WARN), ``"wrong"`` (under REFUSE) or
        ``"not measured"``."""
        if self.score is None:
            return "not measured"
        if self.score < REFUSE:
            return "wrong"
        return "rough" if self.score < WARN else "good"

    def to_dict(self) -> dict[str, Any]:
        def rounded(v: float | None) -> float | None:
            return None if v is None else round(float(v), 4)

        out: dict[str, Any] = {
            "score": rounded(self.score),
            "verdict": self.verdict,
            "outline_share": rounded(self.share),
            "chance": rounded(self.chance),
            "outline_pixels": self.outline_pixels,
            "tolerance_px": round(self.tolerance_px, 2),
            "warn_below": WARN,
            "refuse_below": REFUSE,
        }
        if self.note:
            out["note"] = self.note
        return out


def occluding_outline(
    coverage: NDArray[np.bool_],
    normal: NDArray[np.floating],
    position: NDArray[np.floating],
    camera_centre: NDArray[np.floating],
) -> NDArray[np.bool_]:
    """The border pixels of ``coverage`` where the surface is seen edge-on
    (|n . v| < 0.5), from a G-buffer's world ``normal`` and ``position``."""
    border = _border(coverage)
    ys, xs = np.nonzero(border)
    view = np.asarray(camera_centre, np.float64)[None, :] - position[ys, xs]
    view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
    cos = np.abs(np.sum(normal[ys, xs] * view, axis=1))
    out = np.zeros_like(border)
    out[ys[cos < _GRAZING_COS], xs[cos < _GRAZING_COS]] = True
    return out


def _border(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Pixels of ``mask`` next to one outside it; the image's own border is
    not a border of the mask (a face cut by the frame)."""
    m8 = mask.astype(np.uint8)
    inner = cv2.erode(m8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return mask & (inner == 0)


def _edges(
    photo: NDArray[np.float32], coverage: NDArray[np.bool_], box: tuple[slice, slice], scale: float
) -> NDArray[np.bool_] | None:
    """The photo's edges within ``box``, resized by ``scale``, on its log
    luminance (see the module); None when the face is black or clipped."""
    crop = photo[box]
    lum = crop @ _LUMA
    # Clipped pixels say nothing of the exposure: the face's median is of the others.
    exposed = coverage[box] & (crop.max(axis=2) < SATURATION_LEVEL)
    ref = float(np.median(lum[exposed])) if exposed.any() else 0.0
    if not ref > 0:
        return None
    floor = ref * 2.0**-_FLOOR_STOPS
    levels = np.log2(np.maximum(lum, floor) / floor) * _LEVELS_PER_STOP
    if scale < 1.0:
        size = (max(round(levels.shape[1] * scale), 1), max(round(levels.shape[0] * scale), 1))
        levels = cv2.resize(levels, size, interpolation=cv2.INTER_AREA)
    u8 = np.clip(np.round(levels), 0, 255).astype(np.uint8)
    blurred = cv2.GaussianBlur(u8, (0, 0), _BLUR_PX)
    gx = cv2.Sobel(blurred, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(blurred, cv2.CV_32F, 0, 1)
    noise = float(np.median(np.hypot(gx, gy))) / _RAYLEIGH_MEDIAN
    # A step of h levels, blurred, peaks at h / (sigma sqrt(2 pi)) a pixel.
    step = _SOBEL_GAIN * _EDGE_STOPS * _LEVELS_PER_STOP / (_BLUR_PX * math.sqrt(2 * math.pi))
    high = max(step, _NOISE_SIGMAS * noise)
    return np.asarray(cv2.Canny(blurred, high / 2, high, L2gradient=True) > 0)


def measure_registration(
    photo: NDArray[np.float32],
    coverage: NDArray[np.bool_],
    outline: NDArray[np.bool_] | None = None,
) -> Registration:
    """Scores how well the silhouette ``coverage`` (H, W) lines up with the
    linear ``photo`` (H, W, 3) along ``outline`` (the border pixels to score,
    :func:`occluding_outline`; all of the silhouette's border by default)."""
    h, w = coverage.shape
    area = int(coverage.sum())
    size = math.sqrt(area)
    tolerance = max(_MIN_TOLERANCE_PX, _TOLERANCE * size)
    border = _border(coverage) if outline is None else outline & coverage
    ys, xs = np.nonzero(border)
    n = len(ys)

    def unmeasured(note: str) -> Registration:
        return Registration(None, None, None, n, tolerance, note)

    if n < _MIN_HALF_PIXELS:
        return unmeasured("the mesh shows no edge-on outline to compare with the photo")
    # Only the neighbourhood of the face is looked at: the outline and its
    # moved copies, with room for the blur and the tolerance.
    margin = int(math.ceil(_CHANCE_SHIFT * size + 2 * tolerance)) + 8
    by, bx = np.nonzero(coverage)
    y0, y1 = max(int(by.min()) - margin, 0), min(int(by.max()) + margin + 1, h)
    x0, x1 = max(int(bx.min()) - margin, 0), min(int(bx.max()) + margin + 1, w)
    # Edges are found with the face at most _WORK_SIZE across, so that the
    # blur and the tolerance mean the same at every resolution.
    scale = min(1.0, _WORK_SIZE / size)
    edges = _edges(photo, coverage, (slice(y0, y1), slice(x0, x1)), scale)
    if edges is None:
        return unmeasured("the photo is black or clipped where the mesh falls")
    if not edges.any():
        return unmeasured("the photo shows no edges around the face")
    distance = cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    ys, xs = ys - y0, xs - x0
    bh, bw = edges.shape
    reach = max(_MIN_TOLERANCE_PX, tolerance * scale)

    # Each outline pixel's normal, from the blurred silhouette's gradient.
    soft = cv2.GaussianBlur(coverage[y0:y1, x0:x1].astype(np.float32), (0, 0), 2.0)
    nx = cv2.Sobel(soft, cv2.CV_32F, 1, 0)[ys, xs]
    ny = cv2.Sobel(soft, cv2.CV_32F, 0, 1)[ys, xs]
    # The two ways of halving the outline by its normal's direction: sideways
    # or up-down, and along one diagonal or the other (a shift along a
    # diagonal slides along half of an axis-aligned half).
    sideways = np.abs(nx) >= np.abs(ny)
    rising = nx * ny >= 0
    halves = (sideways, ~sideways, rising, ~rising)

    def near(dy: float, dx: float) -> NDArray[np.bool_]:
        """Which outline pixels, moved by (dx, dy), lie within the tolerance of an edge."""
        yy = np.floor((ys + dy + 0.5) * scale).astype(np.intp)
        xx = np.floor((xs + dx + 0.5) * scale).astype(np.intp)
        inside = (yy >= 0) & (yy < bh) & (xx >= 0) & (xx < bw)
        out = np.zeros(n, bool)
        out[inside] = distance[yy[inside], xx[inside]] <= reach
        return out

    on = near(0.0, 0.0)
    angles = np.arange(_CHANCE_DIRECTIONS) * (2 * math.pi / _CHANCE_DIRECTIONS)
    moved = [
        near(_CHANCE_SHIFT * size * math.sin(a), _CHANCE_SHIFT * size * math.cos(a)) for a in angles
    ]
    scored = [h for h in halves if h.sum() >= max(_MIN_HALF_PIXELS, _MIN_HALF_SHARE * n)]
    if not scored:
        return unmeasured("the mesh's edge-on outline is too short to score")
    worst: tuple[float, float, float] | None = None
    for half in scored:
        share = float(on[half].mean())
        chance = float(np.median([m[half].mean() for m in moved]))
        if chance >= 1.0:
            continue  # edges everywhere: this half cannot tell
        # Below chance is as wrong as chance; -1 bounds what is reported.
        score = max((share - chance) / (1.0 - chance), -1.0)
        if worst is None or score < worst[0]:
            worst = (score, share, chance)
    if worst is None:
        return unmeasured("the photo has edges everywhere around the face")
    score, share, chance = worst
    return Registration(score, share, chance, n, tolerance)
