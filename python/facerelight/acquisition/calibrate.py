"""Camera calibration from 3D-2D correspondences (landmarks on the scan and in the photograph).

The result is a camera in the form of ``camera.json`` (OpenCV convention, see
:mod:`facerelight.camera`) plus the reprojection RMS in pixels.

One view gives little to calibrate from, so the model is kept small: no lens distortion,
square pixels, no skew. With ``K`` given only the pose is solved (``cv2.solvePnP``, then
Levenberg-Marquardt refinement). Without it the principal point is put at the image's
centre and the focal length is estimated with the pose: starting values come from a direct
linear transform (when the points are not coplanar) and from a sweep over fields of view,
the best of which ``cv2.calibrateCamera`` refines with the principal point and aspect ratio
fixed.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..camera import CONVENTION
from ..errors import InputError

__all__ = ["calibrate_from_correspondences", "MIN_CORRESPONDENCES"]

# Six pairs determine the eleven unknowns of a projection matrix (DLT); fewer leave the
# focal length and pose without any redundancy to detect a bad pair.
MIN_CORRESPONDENCES = 6
# Fields of view swept for a starting focal length when K is unknown.
SWEEP_FOV_DEG = (0.5, 150.0)
SWEEP_STEPS = 48
# Relative spread below which a point cloud counts as flat (planar) or thin (collinear).
FLAT_RATIO = 1e-6
CALIBRATE_FLAGS = (
    cv2.CALIB_USE_INTRINSIC_GUESS
    | cv2.CALIB_FIX_PRINCIPAL_POINT
    | cv2.CALIB_FIX_ASPECT_RATIO
    | cv2.CALIB_ZERO_TANGENT_DIST
    | cv2.CALIB_FIX_K1
    | cv2.CALIB_FIX_K2
    | cv2.CALIB_FIX_K3
)
PNP_METHODS = (cv2.SOLVEPNP_ITERATIVE, cv2.SOLVEPNP_EPNP)
REFINE_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-12)


def _points(value: ArrayLike, cols: int, what: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{what}: expected an (N, {cols}) array of numbers, got {value!r}") from e
    if a.ndim != 2 or a.shape[1] != cols:
        raise InputError(f"{what}: expected an (N, {cols}) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: holds NaN or infinite values")
    return a


def _image_size(value: Any) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value)
    except (TypeError, ValueError) as e:
        raise InputError(f"image_size: expected [width, height], got {value!r}") from e
    if w <= 0 or h <= 0:
        raise InputError(f"image_size: expected positive [width, height], got [{w}, {h}]")
    return w, h


def _intrinsics(value: ArrayLike) -> NDArray[np.float64]:
    k = np.asarray(value, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise InputError(f"K: expected a finite 3x3 intrinsic matrix, got shape {k.shape}")
    if k[0, 0] <= 0.0 or k[1, 1] <= 0.0:
        raise InputError(f"K: expected positive focal lengths, got fx={k[0, 0]}, fy={k[1, 1]}")
    if k[1, 0] != 0.0 or k[2, 0] != 0.0 or k[2, 1] != 0.0 or abs(k[2, 2] - 1.0) > 1e-12:
        raise InputError(f"K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {k.tolist()}")
    return k


def _rms(
    obj: NDArray[np.float64],
    img: NDArray[np.float64],
    k: NDArray[np.float64],
    rvec: NDArray[np.float64],
    tvec: NDArray[np.float64],
) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, None)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def _pose(
    obj: NDArray[np.float64], img: NDArray[np.float64], k: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """Pose for a known K, the best of EPnP and OpenCV's iterative solver, LM-refined.

    SQPnP is not used: it rejects the tiny normalised spread of a long-focus view.
    """
    best: tuple[NDArray[np.float64], NDArray[np.float64], float] | None = None
    for method in PNP_METHODS:
        try:
            ok, rvec0, tvec0 = cv2.solvePnP(obj, img, k, None, flags=method)
            if not ok:
                continue
            rvec_lm, tvec_lm = cv2.solvePnPRefineLM(
                obj, img, k, None, rvec0, tvec0, REFINE_CRITERIA
            )
            rvec = np.asarray(rvec_lm, dtype=np.float64)
            tvec = np.asarray(tvec_lm, dtype=np.float64)
        except cv2.error:
            continue  # a degenerate layout for this solver; the other may cope
        rms = _rms(obj, img, k, rvec, tvec)
        if math.isfinite(rms) and (best is None or rms < best[2]):
            best = (rvec, tvec, rms)
    return best


def _dlt_focal(obj: NDArray[np.float64], img: NDArray[np.float64]) -> float | None:
    """Focal length of the projection matrix fitted by a normalised DLT (Hartley)."""

    def normaliser(p: NDArray[np.float64]) -> NDArray[np.float64]:
        mean = p.mean(axis=0)
        scale = math.sqrt(p.shape[1]) / max(float(np.mean(np.linalg.norm(p - mean, axis=1))), 1e-12)
        t = np.eye(p.shape[1] + 1)
        t[:-1, :-1] *= scale
        t[:-1, -1] = -scale * mean
        return t

    t3, t2 = normaliser(obj), normaliser(img)
    xw = np.c_[obj, np.ones(len(obj))] @ t3.T
    xi = np.c_[img, np.ones(len(img))] @ t2.T
    rows = []
    for (x, y, z, w), (u, v, _) in zip(xw, xi, strict=True):
        rows.append([x, y, z, w, 0, 0, 0, 0, -u * x, -u * y, -u * z, -u * w])
        rows.append([0, 0, 0, 0, x, y, z, w, -v * x, -v * y, -v * z, -v * w])
    _, _, vt = np.linalg.svd(np.asarray(rows))
    p = np.linalg.inv(t2) @ vt[-1].reshape(3, 4) @ t3
    k = np.asarray(cv2.RQDecomp3x3(p[:, :3])[1], dtype=np.float64)
    if abs(k[2, 2]) < 1e-12:
        return None
    f = 0.5 * (abs(k[0, 0]) + abs(k[1, 1])) / abs(k[2, 2])
    return f if math.isfinite(f) and f > 0.0 else None


def calibrate_from_correspondences(
    points_3d: ArrayLike,
    points_2d: ArrayLike,
    image_size: tuple[int, int] | list[int],
    K: ArrayLike | None = None,  # named as in camera.json
    *,
    units: str = "mm",
) -> dict[str, Any]:
    """Camera from ``N >= 6`` world points ``(N, 3)`` and their pixels ``(N, 2)``.

    ``image_size`` is ``[width, height]``. With ``K`` only the pose is solved; without it
    the focal length is estimated too, with square pixels and the principal point at the
    image's centre, ``((W - 1) / 2, (H - 1) / 2)``. Returns the ``camera.json`` fields
    ``image_size``, ``K``, ``R``, ``t``, ``units``, ``convention`` and
    ``reprojection_rms_px``, the RMS distance in pixels between the given and the
    reprojected points. Raises :class:`InputError` for bad or degenerate input.
    """
    obj = _points(points_3d, 3, "points_3d")
    img = _points(points_2d, 2, "points_2d")
    if len(obj) != len(img):
        raise InputError(
            f"points_2d: expected as many points as points_3d ({len(obj)}), got {len(img)}"
        )
    if len(obj) < MIN_CORRESPONDENCES:
        raise InputError(
            f"points_3d: expected at least {MIN_CORRESPONDENCES} correspondences, got {len(obj)}"
        )
    w, h = _image_size(image_size)
    spread = np.linalg.svd(obj - obj.mean(axis=0), compute_uv=False)
    if spread[0] == 0.0 or spread[1] <= FLAT_RATIO * spread[0]:
        raise InputError(
            "points_3d: the points are all on one line (or one point); no pose follows"
        )
    planar = bool(spread[2] <= FLAT_RATIO * spread[0])

    if K is not None:
        k = _intrinsics(K)
        pose = _pose(obj, img, k)
        if pose is None:
            raise InputError("points_3d: solvePnP found no pose for these correspondences")
        rvec, tvec, rms = pose
    else:
        k, rvec, tvec, rms = _calibrate(obj, img, w, h, planar)

    rot, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    depth = obj @ rot.T + t
    behind = int((depth[:, 2] <= 0.0).sum())
    if behind:
        raise InputError(
            f"points_3d: {behind} of {len(obj)} points end up behind the calibrated camera;"
            " check that points_2d pairs up with points_3d"
        )
    return {
        "image_size": [w, h],
        "K": k.tolist(),
        "R": rot.tolist(),
        "t": t.tolist(),
        "units": units,
        "convention": CONVENTION,
        "reprojection_rms_px": rms,
    }


def _calibrate(
    obj: NDArray[np.float64], img: NDArray[np.float64], w: int, h: int, planar: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Focal length and pose, principal point at the centre, square pixels."""
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0

    def intrinsics(f: float) -> NDArray[np.float64]:
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    lo, hi = (math.radians(v) for v in SWEEP_FOV_DEG)
    fovs = np.exp(np.linspace(math.log(lo), math.log(hi), SWEEP_STEPS))
    candidates = [0.5 * max(w, h) / math.tan(0.5 * fov) for fov in fovs]
    if not planar:
        f_dlt = _dlt_focal(obj, img)
        if f_dlt is not None:
            candidates.append(f_dlt)
    best: tuple[float, float] | None = None
    for f in candidates:
        pose = _pose(obj, img, intrinsics(f))
        if pose is not None and (best is None or pose[2] < best[1]):
            best = (f, pose[2])
    if best is None:
        raise InputError("points_3d: solvePnP found no pose for any focal length")
    k0 = intrinsics(best[0])
    _, k_cal, _, rvecs, tvecs = cv2.calibrateCamera(
        [obj.astype(np.float32)],
        [img.astype(np.float32)],
        (w, h),
        k0,
        np.zeros(5),
        flags=CALIBRATE_FLAGS,
        criteria=REFINE_CRITERIA,
    )
    k = np.asarray(k_cal, dtype=np.float64)
    # calibrateCamera works in float32; a last pose refinement in double keeps the RMS honest.
    pose = _pose(obj, img, k)
    if pose is None:
        raise InputError("points_3d: solvePnP found no pose with the calibrated focal length")
    rvec, tvec, rms = pose
    cal_rvec = np.asarray(rvecs[0], dtype=np.float64)
    cal_tvec = np.asarray(tvecs[0], dtype=np.float64)
    cal_rms = _rms(obj, img, k, cal_rvec, cal_tvec)
    if cal_rms < rms:
        rvec, tvec, rms = cal_rvec, cal_tvec, cal_rms
    return k, rvec, tvec, rms
