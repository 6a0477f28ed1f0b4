"""Finding the eyes on the flash photograph when no landmarks are given
(section 5's eye highlights need their centres), with OpenCV's Haar
cascades, back-projected onto the scan through the G-buffer."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
from numpy.typing import NDArray

from ..colour import linear_to_srgb

__all__ = ["detect_eyes"]

# Cascades shipped with OpenCV, tried in this order: the eyeglasses one
# gives far fewer false detections on faces.
_CASCADES = ("haarcascade_eye_tree_eyeglasses.xml", "haarcascade_eye.xml")
# Eyes lie in the upper part of the projected face, this share of its height.
_UPPER_SHARE = 0.7
# The two eyes are this far apart, as a share of the face's width.
_SEPARATION = (0.2, 0.65)
# Pixels around a detection's centre whose G-buffer positions are averaged.
_PROBE_RADIUS_PX = 2


def _pair_score(a: NDArray[np.int64], b: NDArray[np.int64], width: float) -> float | None:
    (xa, ya, wa, _), (xb, yb, wb, _) = a, b
    dx = abs((xb + wb / 2) - (xa + wa / 2))
    if not (_SEPARATION[0] * width <= dx <= _SEPARATION[1] * width):
        return None
    dy = abs((yb + wb / 2) - (ya + wa / 2))
    # Level and alike in size: smaller is better.
    return dy / max(wa, wb) + abs(wa - wb) / max(wa, wb)


def detect_eyes(
    photo: NDArray[np.float32],
    coverage: NDArray[np.bool_],
    positions: NDArray[np.float32],
) -> list[NDArray[np.float64]]:
    """World centres of the two eyes (left in the image first), or [] when
    no plausible pair is found. `positions` is the G-buffer's (H, W, 3)."""
    ys, xs = np.nonzero(coverage)
    if len(ys) == 0:
        return []
    top, bottom = ys.min(), ys.max()
    width = float(xs.max() - xs.min())
    gray = cv2.cvtColor((linear_to_srgb(photo) * 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
    min_side = max(8, int(width * 0.06))
    for name in _CASCADES:
        cascade = cv2.CascadeClassifier(cv2.data.haarcascades + name)  # type: ignore[attr-defined]
        found = cascade.detectMultiScale(gray, 1.05, 3, minSize=(min_side, min_side))
        boxes = [
            np.asarray(b, dtype=np.int64)
            for b in (found if len(found) else [])
            if coverage[int(b[1] + b[3] / 2), int(b[0] + b[2] / 2)]
            and b[1] + b[3] / 2 <= top + _UPPER_SHARE * (bottom - top)
        ]
        scored = [
            (s, a, b)
            for a, b in itertools.combinations(boxes, 2)
            if (s := _pair_score(a, b, width)) is not None
        ]
        if not scored:
            continue
        _, a, b = min(scored, key=lambda t: t[0])
        out = []
        for x, y, w, h in sorted([a, b], key=lambda box: int(box[0])):
            cx, cy = int(x + w / 2), int(y + h / 2)
            r = _PROBE_RADIUS_PX
            win = (slice(max(cy - r, 0), cy + r + 1), slice(max(cx - r, 0), cx + r + 1))
            pts = positions[win][coverage[win]]
            out.append(np.median(pts, axis=0).astype(np.float64))
        return out
    return []
