"""Reading and writing images: 8-bit sRGB PNG/JPEG and linear float EXR.

Arrays are ``(H, W, 3)`` or ``(H, W, 4)`` float32 in linear RGB, or ``(H, W)``
for single-channel masks.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

# OpenCV reads and writes EXR only when this is set before it is imported.
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from .colorspace import srgb_to_linear  # noqa: E402
from .errors import InputError  # noqa: E402

__all__ = ["read_linear", "read_mask", "write_png", "write_exr"]

_FLOAT_EXTS = {".exr", ".hdr"}


def _read_raw(path: str | os.PathLike[str], what: str) -> NDArray[Any]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what}: no such file: {p}")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{what}: {p} is not an image OpenCV can read")
    return img


def read_linear(path: str | os.PathLike[str], what: str = "image") -> NDArray[np.float32]:
    """Read a colour image as linear RGB float32 ``(H, W, 3)``.

    8- and 16-bit files are taken as sRGB-encoded and decoded; EXR and HDR
    files are taken as linear already. An alpha channel is dropped.
    """
    if Path(path).suffix.lower() == ".exr":
        from . import _core

        if not Path(path).is_file():
            raise FileNotFoundError(f"{what}: no such file: {path}")
        out = np.ascontiguousarray(_core.read_exr(str(path))[:, :, :3])
        if not np.all(np.isfinite(out)):
            raise InputError(f"{what}: {path} holds NaN or infinite values")
        return out
    img = _read_raw(path, what)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    img = img[:, :, :3][:, :, ::-1]  # OpenCV is BGR
    if Path(path).suffix.lower() in _FLOAT_EXTS or img.dtype.kind == "f":
        out = np.ascontiguousarray(img, dtype=np.float32)
        if not np.all(np.isfinite(out)):
            raise InputError(f"{what}: {path} holds NaN or infinite values")
        return out
    scale = float(np.iinfo(img.dtype).max)
    return np.ascontiguousarray(srgb_to_linear(img.astype(np.float32) / scale))


def read_mask(path: str | os.PathLike[str], what: str = "mask") -> NDArray[np.bool_]:
    """Read a mask image: a pixel is in the mask when its first channel is above half."""
    img = _read_raw(path, what)
    if img.ndim == 3:
        img = img[:, :, 0] if img.shape[2] < 3 else img[:, :, 2]
    if img.dtype.kind == "f":
        return np.asarray(img > 0.5)
    return np.asarray(img > np.iinfo(img.dtype).max // 2)


def _as_rgb(image: NDArray[np.floating], what: str) -> NDArray[np.float32]:
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.shape[0] == 0 or a.shape[1] == 0:
        raise InputError(f"{what}: expected an (H, W, 3) or (H, W, 4) image, got shape {a.shape}")
    return np.ascontiguousarray(a)


def write_png(path: str | os.PathLike[str], image: NDArray[np.floating]) -> None:
    """Write a linear RGB(A) float image as an 8-bit sRGB PNG (alpha kept linear)."""
    from . import _core

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    _core.write_png(str(path), _as_rgb(image, "image"))


def write_exr(path: str | os.PathLike[str], image: NDArray[np.floating]) -> None:
    """Write a linear RGB(A) float image as a 32-bit float EXR."""
    from . import _core

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    _core.write_exr(str(path), _as_rgb(image, "image"))
