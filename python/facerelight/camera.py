"""Calibrated pinhole cameras in the OpenCV convention.

x right, y down, z forward; a world point X projects to ``x_img ~ K (R X + t)``;
pixel (0, 0)'s centre is at image coordinates (0, 0). The JSON form is that of
``data/james_flash/camera.json``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import check_path
from .errors import InputError

__all__ = ["Camera"]

_FLOAT32_MAX = float(np.finfo(np.float32).max)
# No GPU's textures go past this on a side (the adapter's own limit, 16384 on
# many, is the renderer's to check): larger sizes are refused here, not by an
# integer conversion deep inside (OverflowError past 2^32).
MAX_IMAGE_SIDE = 65536
CONVENTION = "OpenCV: x right, y down, z forward; pixel (0,0) centre at (0,0); x_img ~ K (R X + t)"


def _matrix(value: Any, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{what}: expected numbers of shape {shape}, got {value!r}") from e
    if a.shape != shape:
        raise InputError(f"{what}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: holds NaN or infinite values: {a.tolist()}")
    big = np.abs(a) > _FLOAT32_MAX
    if np.any(big):
        # The renderer takes float32: such a value would be inf there.
        raise InputError(
            f"{what}: {float(a[big][0]):g} is past the renderer's float32 range "
            f"(at most {_FLOAT32_MAX:.4g})"
        )
    return a


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated camera: intrinsics K, rotation R, translation t, image size."""

    K: NDArray[np.float64]
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    width: int
    height: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _matrix(self.K, (3, 3), "camera.K"))
        object.__setattr__(self, "R", _matrix(self.R, (3, 3), "camera.R"))
        object.__setattr__(self, "t", _matrix(self.t, (3,), "camera.t"))
        for side in (self.width, self.height):
            # int(1.5) would truncate and int(True) be 1: whole numbers only.
            whole = isinstance(side, (int, np.integer, float, np.floating)) and not isinstance(
                side, (bool, np.bool_)
            )
            if not whole or not math.isfinite(side) or side != int(side):
                raise InputError(
                    f"camera: image size must be whole numbers, got {self.width!r}x{self.height!r}"
                )
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InputError(f"camera: image size must be positive, got {self.width}x{self.height}")
        if int(self.width) > MAX_IMAGE_SIDE or int(self.height) > MAX_IMAGE_SIDE:
            raise InputError(
                f"camera.image_size: expected at most {MAX_IMAGE_SIDE} on each side, got "
                f"{self.width}x{self.height}"
            )
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        K, R = self.K, self.R
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"camera.K: focal lengths must be positive, got {K[0, 0]}, {K[1, 1]}")
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or abs(K[2, 2] - 1) > 1e-12:
            raise InputError("camera.K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > 1e-4:
            raise InputError(
                f"camera.R: expected a rotation (R^T R = I, det +1); |R^T R - I| = {err:.2e}"
            )
        det = float(np.linalg.det(R))
        if det < 0:
            raise InputError(
                f"camera.R: is a reflection (det {det:.3f}), not a rotation (det +1): one "
                "axis is mirrored, as when converting from another convention by flipping "
                "a single axis"
            )

    # -- files ---------------------------------------------------------------

    @classmethod
    def from_dict(cls, d: dict[str, Any], what: str = "camera") -> Camera:
        """A camera from its JSON form (``camera.json``), checked strictly:
        unknown keys, strings or booleans for numbers, floats for the image
        size, NaN and lens distortion are refused, naming ``what`` and the key."""
        from .io._schemas import CameraSchema, plain, validate

        return cls._from_schema(validate(CameraSchema, plain(d), what), what)

    @classmethod
    def _from_schema(cls, s: Any, what: str) -> Camera:
        w, h = s.image_size
        try:
            return cls(K=s.K, R=s.R, t=s.t, width=w, height=h)
        except InputError as e:
            raise InputError(f"{what}: {e}") from e

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Camera:
        """Reads a ``camera.json``; a missing file is a FileNotFoundError,
        anything else wrong an InputError naming the file and the bad key."""
        from .io._schemas import read_json

        path = check_path(path, "path")
        p, d = read_json(path, "camera")
        return cls.from_dict(d, f"camera: {p}")

    def to_dict(self) -> dict[str, Any]:
        """The camera as its JSON file holds it (see :meth:`from_dict`)."""
        return {
            "image_size": [self.width, self.height],
            "K": self.K.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "convention": CONVENTION,
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the camera's JSON file at ``path`` (atomically)."""
        p = Path(path)
        tmp = p.with_name(f".{p.name}.tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        os.replace(tmp, p)

    # -- geometry ------------------------------------------------------------

    @property
    def size(self) -> tuple[int, int]:
        """The image size, (width, height) in pixels."""
        return (self.width, self.height)

    @property
    def centre(self) -> NDArray[np.float64]:
        """The camera centre in world coordinates, -R^T t."""
        return np.asarray(-self.R.T @ self.t)

    def to_camera_frame(self, points: ArrayLike) -> NDArray[np.float64]:
        """World points (N, 3) in the camera's frame: ``R X + t``."""
        p = np.asarray(points, dtype=np.float64)
        return np.asarray(p @ self.R.T + self.t)

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """World points (N, 3) to image coordinates (N, 2); NaN behind the camera."""
        pc = self.to_camera_frame(points)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = pc @ self.K.T
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[z <= 0] = np.nan
        return np.asarray(uv)

    def resized(self, width: int, height: int) -> Camera:
        """The same camera drawing an image of another size (pixel centres kept)."""
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(K=K, R=self.R, t=self.t, width=width, height=height)

    @classmethod
    def look_at(
        cls,
        eye: ArrayLike,
        target: ArrayLike,
        up: ArrayLike = (0.0, 1.0, 0.0),
        fov_y_deg: float = 20.0,
        size: tuple[int, int] = (512, 512),
    ) -> Camera:
        """A camera at `eye` looking at `target`, `up` pointing up in the image."""
        eye_v = _matrix(eye, (3,), "eye")
        forward = _matrix(target, (3,), "target") - eye_v
        if np.linalg.norm(forward) == 0:
            raise InputError("target: must differ from eye")
        z = forward / np.linalg.norm(forward)
        down = -_matrix(up, (3,), "up")
        x = np.cross(down, z)
        if np.linalg.norm(x) < 1e-9:
            raise InputError("up: must not be parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        w, h = size
        f = 0.5 * h / math.tan(math.radians(fov_y_deg) / 2)
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
        return cls(K=K, R=R, t=-R @ eye_v, width=w, height=h)
