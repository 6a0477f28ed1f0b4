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
from .outputs import OutputError, prepare_file, write_bytes  # noqa: E402

__all__ = ["read_linear", "read_mask", "write_png", "write_exr"]
__all__ += ["write_jpeg", "write_image", "WRITERS"]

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


def _write_with_core(path: str | os.PathLike[str], image: NDArray[np.floating], fmt: str) -> None:
    from . import _core

    # The core writes a temporary file beside the target and renames it.
    rgb = _as_rgb(image, "image")
    p = prepare_file(path, "image")
    try:
        (_core.write_png if fmt == "png" else _core.write_exr)(str(p), rgb)
    except OSError as e:
        if isinstance(e, FileNotFoundError):
            raise OutputError(f"image: could not write {p}: {e}") from e
        raise OutputError(f"image: could not write {p} ({e.strerror or e})") from e


def write_png(path: str | os.PathLike[str], image: NDArray[np.floating]) -> None:
    """Write a linear RGB(A) float image as an 8-bit sRGB PNG (alpha kept linear).

    Written atomically; an existing regular file is replaced, a folder or any
    other thing at ``path`` is refused (OutputError). See :mod:`facerelight.outputs`.
    """
    _write_with_core(path, image, "png")


def write_exr(path: str | os.PathLike[str], image: NDArray[np.floating]) -> None:
    """Write a linear RGB(A) float image as a 32-bit float EXR (atomically, as
    :func:`write_png`)."""
    _write_with_core(path, image, "exr")


JPEG_QUALITY = 95


def write_jpeg(path: str | os.PathLike[str], image: NDArray[np.floating]) -> None:
    """Write a linear RGB float image as an 8-bit sRGB JPEG (quality 95; alpha
    dropped), atomically as :func:`write_png`."""
    from .colorspace import linear_to_srgb

    rgb = _as_rgb(image, "image")[:, :, :3]
    srgb = np.clip(linear_to_srgb(rgb), 0.0, 1.0)
    bgr = np.ascontiguousarray((srgb * 255.0).round().astype(np.uint8)[:, :, ::-1])
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise OutputError(f"image: OpenCV could not encode {path} as JPEG")
    write_bytes(path, data.tobytes(), "image")


WRITERS = {".png": write_png, ".jpg": write_jpeg, ".jpeg": write_jpeg, ".exr": write_exr}
"""The image formats written, by file extension."""


def write_image(path: str | os.PathLike[str], image: NDArray[np.floating]) -> None:
    """Write ``image`` in the format its extension names (:data:`WRITERS`); any
    other extension is refused with the list of those written."""
    p = Path(path)
    writer = WRITERS.get(p.suffix.lower())
    if writer is None:
        found = f"the extension {p.suffix!r}" if p.suffix else "no extension"
        raise OutputError(
            f"image: {p} has {found}; the formats written are {', '.join(sorted(WRITERS))}"
        )
    writer(p, image)
