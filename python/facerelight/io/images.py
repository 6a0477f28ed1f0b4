"""Reading and writing images: 8-bit sRGB PNG/JPEG and linear float EXR.

Arrays are ``(H, W, 3)`` or ``(H, W, 4)`` float32 in linear RGB, or ``(H, W)``
for single-channel masks.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path
from typing import Any

# OpenCV reads and writes EXR only when this is set before it is imported.
os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from .._checks import check_path  # noqa: E402
from .._paths import require_file  # noqa: E402
from ..colour import srgb_to_linear  # noqa: E402
from ..errors import InputError  # noqa: E402
from ._imagecheck import (  # noqa: E402
    DEFAULT_MAX_PIXELS,
    MAX_PIXELS_ENV,
    ImageInfo,
    decoder_messages,
    inspect_image,
    max_pixels,
    set_max_pixels,
)
from .outputs import OutputError, prepare_file, write_bytes  # noqa: E402

__all__ = [
    "read_linear",
    "read_mask",
    "write_png",
    "write_exr",
    "DEFAULT_MAX_PIXELS",
    "MAX_PIXELS_ENV",
    "max_pixels",
    "set_max_pixels",
    "write_jpeg",
    "write_image",
    "WRITERS",
]

# What the decoders print on fd 2 (caught by decoder_messages):
# OpenCV's log, "[ WARN:0@0.034] global loadsave.cpp:279 f message";
_CV_LOG = re.compile(r"^\[\s*\w+:\d+@[\d.]+\]\s*(global\s+\S+:\d+\s+)?")
# libpng's errors, and its warnings (an incorrect ICC profile, extra data),
# which leave the pixels whole;
_LIBPNG_ERROR = re.compile(r"^libpng error:\s*")
_LIBPNG_WARNING = re.compile(r"^libpng warning:")
# libjpeg's messages, bare; the one about a whole file: a JFIF version it does not know.
_LIBJPEG_HARMLESS = re.compile(r"^Warning: unknown JFIF revision number")


def _decoder_said(lines: list[str]) -> tuple[list[str], list[str]]:
    """What the codecs (libpng's errors, libjpeg) and OpenCV's log said, harmless
    warnings left out."""
    log = [_CV_LOG.sub("", ln) for ln in lines if _CV_LOG.match(ln)]
    codec = [
        _LIBPNG_ERROR.sub("", ln)
        for ln in lines
        if not (_CV_LOG.match(ln) or _LIBPNG_WARNING.match(ln) or _LIBJPEG_HARMLESS.match(ln))
    ]
    return codec, log


def _checked(path: str | os.PathLike[str], what: str, budget: int | None) -> tuple[Path, ImageInfo]:
    """The path of an image file whose header and structure have been checked."""
    p = require_file(path, what)
    return p, inspect_image(p, what, budget)


def _decode(p: Path, info: ImageInfo, what: str) -> NDArray[Any]:
    """The file's pixels as OpenCV decodes them (BGR order)."""
    with decoder_messages() as lines:
        try:
            name = str(p)
            name.encode()
        except UnicodeEncodeError:
            # A name that is not UTF-8 (bytes kept as surrogates) crashes
            # OpenCV's imread outright: decode the file's bytes instead.
            data = np.fromfile(p, dtype=np.uint8)
            img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        else:
            img = cv2.imread(name, cv2.IMREAD_UNCHANGED)
    codec, log = _decoder_said(lines)
    said = "; ".join((codec or log)[:2])
    # libjpeg goes on past corrupt data (filling in grey) and only says so:
    # any word from it is a refusal.
    if img is None or (codec and info.format == "JPEG"):
        raise InputError(
            f"{what}: {p} is a corrupt {info.format} file: "
            + (f"the decoder says {said!r}" if said else "it could not be decoded")
        )
    if img.shape[:2] != (info.height, info.width):
        raise InputError(
            f"{what}: {p} is a corrupt {info.format} file: it decodes to "
            f"{img.shape[1]}x{img.shape[0]} pixels, its header says {info.width}x{info.height}"
        )
    return img


def _read_exr_core(p: Path, what: str) -> NDArray[np.float32]:
    from .. import _core

    try:
        return np.ascontiguousarray(_core.read_exr(str(p))[:, :, :3])
    except InputError as e:
        raise InputError(f"{what}: {e}") from None


def read_linear(
    path: str | os.PathLike[str], what: str = "image", *, max_pixels: int | None = None
) -> NDArray[np.float32]:
    """Read a colour image as linear RGB float32 ``(H, W, 3)``.

    PNG and JPEG files (8 or 16 bits) are taken as sRGB-encoded and decoded;
    EXR files are taken as linear already. The format is the file's content,
    whatever its name. An alpha channel is dropped.

    A file whose header declares more than ``max_pixels`` pixels (default: the
    budget of :func:`set_max_pixels`, ``FACERELIGHT_MAX_PIXELS`` or 64
    megapixels) is refused before it is decoded; so is a truncated or corrupt
    file. Both raise :class:`InputError` naming ``what`` and the path.
    """
    path = check_path(path, "path")
    p, info = _checked(path, what, max_pixels)
    return _read_inspected(p, info, what)


def _read_inspected(p: Path, info: ImageInfo, what: str) -> NDArray[np.float32]:
    """The pixels of ``p`` as :func:`read_linear` gives them, once
    :func:`inspect_image` has given ``info``."""
    if info.format == "EXR":
        out = _read_exr_core(p, what)
        if not np.all(np.isfinite(out)):
            raise InputError(f"{what}: {p} holds NaN or infinite values")
        return out
    img = _decode(p, info, what)
    if img.dtype not in (np.uint8, np.uint16) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise InputError(
            f"{what}: {p} decodes to {img.shape} {img.dtype} pixels; expected 8- or 16-bit "
            "grey, RGB or RGBA"
        )
    return _linear_rgb(img)


@functools.lru_cache(maxsize=2)
def _srgb_table(dtype: str) -> NDArray[np.float32]:
    """The linear value of every code of an sRGB-encoded unsigned integer type."""
    top = np.iinfo(dtype).max
    return srgb_to_linear(np.arange(top + 1, dtype=np.float32) / float(top))


# Pixels converted at a time: the temporaries stay a few MB.
_BLOCK_PIXELS = 1 << 18


def _linear_rgb(img: NDArray[Any]) -> NDArray[np.float32]:
    """Linear RGB float32 of OpenCV's 8- or 16-bit grey, BGR or BGRA pixels.

    A table lookup, block by block, gives the values srgb_to_linear gives on
    the whole image, with 12 bytes a pixel for the result and no more: the
    formula on the whole image held about four times that in temporaries.
    """
    table = _srgb_table(img.dtype.str)
    rgb = img[:, :, None] if img.ndim == 2 else img[:, :, 2::-1]  # OpenCV is BGR
    h, w = img.shape[:2]
    out = np.empty((h, w, 3), np.float32)
    step = max(1, _BLOCK_PIXELS // w)
    for r in range(0, h, step):
        out[r : r + step] = table[rgb[r : r + step]]
    return out


def read_mask(
    path: str | os.PathLike[str], what: str = "mask", *, max_pixels: int | None = None
) -> NDArray[np.bool_]:
    """Read a mask image: a pixel is in the mask when its first channel is above half.

    The file is checked as :func:`read_linear` checks it.
    """
    path = check_path(path, "path")
    p, info = _checked(path, what, max_pixels)
    img = _decode(p, info, what)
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
    path = check_path(path, "path")
    from .. import _core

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
    other thing at ``path`` is refused (OutputError). See :mod:`facerelight.io.outputs`.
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
    path = check_path(path, "path")
    from ..colour import linear_to_srgb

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
    p = check_path(path, "path")
    writer = WRITERS.get(p.suffix.lower())
    if writer is None:
        found = f"the extension {p.suffix!r}" if p.suffix else "no extension"
        raise OutputError(
            f"image: {p} has {found}; the formats written are {', '.join(sorted(WRITERS))}"
        )
    writer(p, image)
