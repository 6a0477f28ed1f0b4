"""Automatic skin segmentation, for captures without a painted mask (section 3).

A skin-colour model is learnt from the photograph itself: the chromaticity
(Cr, Cb of YCrCb) of the central part of the projected face, where skin
dominates, gives a Gaussian; pixels of the projected face within a
Mahalanobis distance of it, and not too dark (hair, brows, nostrils), are
skin. With landmarks the eyes, brows and lips are cut out as well.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import Camera
from ..colour import linear_to_srgb
from ..errors import InputError
from ..io.landmarks import Landmarks

__all__ = ["auto_skin_mask"]

# Fraction of the face's extent, around its centre, used to learn the skin colour.
_CORE_FRACTION = 0.35
# Mahalanobis radius of the skin-colour Gaussian (about 99 % of a 2-D normal).
_COLOUR_RADIUS = 3.0
# Pixels darker than this fraction of the core's median luminance are not skin.
_DARK_FRACTION = 0.35
# Landmark regions are grown by this fraction of the inter-ocular distance.
_FEATURE_MARGIN = 0.12


def _feature_polygons(landmarks: Landmarks, camera: Camera) -> list[tuple[NDArray, float]]:
    eyes = landmarks.eye_centres()
    scale = 0.0
    if len(eyes) == 2:
        uv = camera.project(np.stack(eyes))
        scale = float(np.linalg.norm(uv[0] - uv[1]))
    out = []
    for name in ("left_eye", "right_eye", "left_eyebrow", "right_eyebrow", "mouth"):
        pts = landmarks.group(name)
        if pts is None:
            continue
        uv = camera.project(pts)
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        if len(uv) >= 3:
            out.append((uv, scale * _FEATURE_MARGIN))
    return out


def auto_skin_mask(
    photo: NDArray[np.float32],
    coverage: NDArray[np.bool_],
    camera: Camera,
    landmarks: Landmarks | None = None,
) -> NDArray[np.bool_]:
    """Skin pixels of `photo` inside the projected mesh `coverage`."""
    if coverage.sum() < 100:
        raise InputError("mask: the mesh covers too little of the photo to find skin automatically")
    srgb = (linear_to_srgb(photo) * 255).astype(np.uint8)
    ycc = cv2.cvtColor(srgb, cv2.COLOR_RGB2YCrCb).astype(np.float64)
    ys, xs = np.nonzero(coverage)
    cy, cx = ys.mean(), xs.mean()
    half_h = (ys.max() - ys.min()) * _CORE_FRACTION / 2
    half_w = (xs.max() - xs.min()) * _CORE_FRACTION / 2
    yy, xx = np.mgrid[: photo.shape[0], : photo.shape[1]]
    core = coverage & (np.abs(yy - cy) <= half_h) & (np.abs(xx - cx) <= half_w)
    chroma = ycc[..., 1:]
    lum = ycc[..., 0]
    bright_enough = lum > _DARK_FRACTION * np.median(lum[core])
    samples = chroma[core & bright_enough]
    if len(samples) < 50:
        raise InputError(
            "mask: too few bright pixels in the centre of the face to learn skin colour"
        )
    mean = samples.mean(axis=0)
    cov = np.cov(samples.T) + np.eye(2) * 1.0
    d = chroma - mean
    maha = np.sqrt(np.einsum("...i,ij,...j->...", d, np.linalg.inv(cov), d))
    mask = coverage & bright_enough & (maha < _COLOUR_RADIUS)
    if landmarks is not None:
        cut = np.zeros(mask.shape, np.uint8)
        for uv, margin in _feature_polygons(landmarks, camera):
            hull = cv2.convexHull(np.round(uv).astype(np.int32))
            cv2.fillConvexPoly(cut, hull, 1)
            if margin > 0:
                k = int(np.ceil(margin)) * 2 + 1
                grown = np.zeros_like(cut)
                cv2.fillConvexPoly(grown, hull, 1)
                disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
                cut = np.maximum(cut, cv2.dilate(grown, disc))
        mask &= cut == 0
    m8 = mask.astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    m8 = cv2.morphologyEx(m8, cv2.MORPH_OPEN, kernel)
    return m8.astype(bool) & coverage
