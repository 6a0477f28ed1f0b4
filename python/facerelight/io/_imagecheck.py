"""Checks on an image file before any decoder sees it, and the decoders' own words.

A decoder allocates the pixels a header declares before it reads them, so a
few kilobytes can declare gigabytes (a decompression bomb, or a corrupt
header). The header is read here first and its size checked against a pixel
budget. The file's structure is then walked, streaming: every PNG chunk's
length and CRC up to IEND, every JPEG marker segment and scan up to EOI, so a
truncated or corrupted file is refused with its name rather than decoded into
a wrong image. What the C decoders print (libpng, libjpeg, OpenCV's log) goes
straight to file descriptor 2; :func:`decoder_messages` catches it there so
that it can become the error instead of noise on the user's terminal.

Only the formats facerelight reads are accepted, whatever the file is named:
PNG, JPEG (both decoded by OpenCV) and OpenEXR (decoded by the Rust core).
"""

from __future__ import annotations

import math
import os
import re
import struct
import sys
import tempfile
import threading
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Callable

from ..errors import InputError

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "MAX_PIXELS_ENV",
    "ImageInfo",
    "decoder_messages",
    "inspect_image",
    "max_pixels",
    "set_max_pixels",
]

DEFAULT_MAX_PIXELS = 1 << 26
"""The default pixel budget: 64 megapixels (2^26, an 8192 x 8192 image)."""

MAX_PIXELS_ENV = "FACERELIGHT_MAX_PIXELS"
"""Environment variable that sets the pixel budget (a positive integer)."""

_max_pixels: int | None = None

# Files are streamed in blocks of this size: memory stays bounded whatever
# the file's size.
_BLOCK = 1 << 20

# What the decoders print is kept up to this many bytes.
_MAX_MESSAGE_BYTES = 1 << 16


def _parse_budget(value: object, source: str) -> int:
    if isinstance(value, str):
        text = value.strip().replace("_", "")
        try:
            n = float(text) if any(c in text for c in ".eE") else int(text)
        except ValueError:
            raise InputError(
                f"{source}: expected a positive number of pixels, got {value!r}"
            ) from None
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        n = value
    else:
        raise InputError(
            f"{source}: expected a positive number of pixels, got {type(value).__name__}"
        )
    if isinstance(n, float):
        if not math.isfinite(n) or n != int(n):
            raise InputError(f"{source}: expected a whole number of pixels, got {value!r}")
        n = int(n)
    if n <= 0:
        raise InputError(f"{source}: expected a positive number of pixels, got {value!r}")
    return n


def set_max_pixels(n: int | None) -> None:
    """Set the pixel budget of every image read (``None``: back to the default).

    An image whose header declares more pixels than this is refused before it
    is decoded. The budget set here overrides ``FACERELIGHT_MAX_PIXELS``.
    """
    global _max_pixels
    _max_pixels = None if n is None else _parse_budget(n, "max_pixels")


def max_pixels() -> int:
    """The pixel budget now in force.

    :func:`set_max_pixels` if it was called, else the environment variable
    ``FACERELIGHT_MAX_PIXELS``, else :data:`DEFAULT_MAX_PIXELS` (64 megapixels).
    """
    if _max_pixels is not None:
        return _max_pixels
    text = os.environ.get(MAX_PIXELS_ENV, "")
    return _parse_budget(text, MAX_PIXELS_ENV) if text.strip() else DEFAULT_MAX_PIXELS


@dataclass(frozen=True)
class ImageInfo:
    """What a file's header says: its format and its size in pixels."""

    format: str
    """``"PNG"``, ``"JPEG"`` or ``"EXR"``."""
    width: int
    height: int


# Formats named in the refusal of a file facerelight does not read.
_OTHER_FORMATS: tuple[tuple[bytes, str], ...] = (
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"BM", "BMP"),
    (b"GIF8", "GIF"),
    (b"#?RADIANCE", "Radiance HDR"),
    (b"#?RGBE", "Radiance HDR"),
    (b"\x00\x00\x00\x0cjP  ", "JPEG 2000"),
    (b"\xff\x4f\xff\x51", "JPEG 2000"),
)


def _sniff(head: bytes) -> str | None:
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "PNG"
    if head.startswith(b"\xff\xd8"):
        return "JPEG"
    if head.startswith(b"\x76\x2f\x31\x01"):
        return "EXR"
    return None


def _other_format(head: bytes) -> str:
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return " (it is a WebP file)"
    for magic, name in _OTHER_FORMATS:
        if head.startswith(magic):
            return f" (it is a {name} file)"
    return ""


def inspect_image(path: str | os.PathLike[str], what: str, budget: int | None = None) -> ImageInfo:
    """Read the header of the image file ``path``, check its size against the
    pixel budget (``budget``, else :func:`max_pixels`) and walk its structure.

    Raises :class:`InputError` naming ``what`` and the path when the file is
    empty, not a PNG, JPEG or EXR file, declares more pixels than the budget,
    is truncated or is corrupt. ``path`` must name an existing file.
    """
    limit = max_pixels() if budget is None else _parse_budget(budget, "max_pixels")
    p = Path(path)
    try:
        return _inspect(p, what, limit)
    except OSError as e:  # a read error (EIO) names no file of its own
        raise InputError(f"{what}: could not read {p} ({e.strerror or e})") from e


def _inspect(p: Path, what: str, limit: int) -> ImageInfo:
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(16)
        if not head:
            raise InputError(f"{what}: {p} is an empty file; expected a PNG, JPEG or EXR image")
        fmt = _sniff(head)
        if fmt is None:
            raise InputError(f"{what}: {p} is not a PNG, JPEG or EXR image{_other_format(head)}")

        def fail(problem: str) -> InputError:
            return InputError(f"{what}: {p} is {problem}")

        def check_size(width: int, height: int) -> None:
            if width * height > limit:
                raise InputError(
                    f"{what}: {p} declares {width}x{height} = {width * height:,} pixels, "
                    f"over the limit of {limit:,} (raise it with {MAX_PIXELS_ENV} "
                    "or --max-pixels)"
                )

        f.seek(0)
        if fmt == "PNG":
            width, height = _check_png(f, size, fail, check_size)
        elif fmt == "JPEG":
            width, height = _check_jpeg(f, fail, check_size)
        else:
            width, height = _check_exr(f, size, fail, check_size)
    return ImageInfo(fmt, width, height)


_Fail = Callable[[str], InputError]
_CheckSize = Callable[[int, int], None]

# PNG (ISO/IEC 15948): the bit depths each colour type allows.
_PNG_DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}
_PNG_MAX_LENGTH = (1 << 31) - 1


def _check_png(f: BinaryIO, size: int, fail: _Fail, check_size: _CheckSize) -> tuple[int, int]:
    f.seek(8)
    ihdr = f.read(25)
    if len(ihdr) < 25:
        raise fail("a truncated PNG file: it ends inside its header")
    length, ctype = struct.unpack(">I4s", ihdr[:8])
    if ctype != b"IHDR" or length != 13:
        raise fail("a corrupt PNG file: it does not start with an IHDR chunk")
    width, height, depth, colour, compression, filtering, interlace = struct.unpack(
        ">IIBBBBB", ihdr[8:21]
    )
    if zlib.crc32(ihdr[4:21]) != struct.unpack(">I", ihdr[21:25])[0]:
        raise fail("a corrupt PNG file: its IHDR chunk fails its CRC check")
    if not (0 < width <= _PNG_MAX_LENGTH and 0 < height <= _PNG_MAX_LENGTH):
        raise fail(f"a corrupt PNG file: its header declares {width}x{height} pixels")
    if (
        depth not in _PNG_DEPTHS.get(colour, ())
        or compression != 0
        or filtering != 0
        or interlace not in (0, 1)
    ):
        raise fail(f"a corrupt PNG file: its header declares colour type {colour} at {depth} bits")
    check_size(width, height)

    pos = 33
    seen_idat = False
    while True:
        head = f.read(8)
        if len(head) < 8:
            raise fail("a truncated PNG file: it ends before its IEND chunk")
        length, ctype = struct.unpack(">I4s", head)
        name = ctype.decode("latin-1")
        if not ctype.isalpha() or length > _PNG_MAX_LENGTH:
            raise fail(f"a corrupt PNG file: no valid chunk at byte {pos}")
        if pos + 12 + length > size:
            raise fail(f"a truncated PNG file: its {name} chunk at byte {pos} runs past the end")
        crc = zlib.crc32(ctype)
        left = length
        while left:
            block = f.read(min(left, _BLOCK))
            if not block:
                raise fail("a truncated PNG file: it ends before its IEND chunk")
            crc = zlib.crc32(block, crc)
            left -= len(block)
        stored = f.read(4)
        if len(stored) < 4:
            raise fail("a truncated PNG file: it ends before its IEND chunk")
        if crc != struct.unpack(">I", stored)[0]:
            raise fail(f"a corrupt PNG file: its {name} chunk at byte {pos} fails its CRC check")
        if ctype == b"IDAT":
            seen_idat = True
        elif ctype == b"IEND":
            break
        pos += 12 + length
    if not seen_idat:
        raise fail("a corrupt PNG file: it holds no image data (IDAT chunk)")
    return width, height


# JPEG markers (ITU T.81 table B.1).
_SOI, _EOI, _SOS, _TEM, _DNL = 0xD8, 0xD9, 0xDA, 0x01, 0xDC
_RST = range(0xD0, 0xD8)
# Start of frame: every 0xC0-0xCF but DHT (C4), JPG (C8) and DAC (CC).
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
# In entropy-coded data a marker is 0xFF then a byte that is not a stuffed
# zero, a restart marker or another 0xFF (fill).
_ENTROPY_END = re.compile(rb"\xff[^\x00\xd0-\xd7\xff]")


class _Stream:
    """Reads a file forward in bounded blocks."""

    def __init__(self, f: BinaryIO) -> None:
        self.f = f
        self.size = os.fstat(f.fileno()).st_size
        self.buf = b""
        self.i = 0
        self.base = 0  # file offset of buf[0]

    @property
    def offset(self) -> int:
        return self.base + self.i

    def _more(self) -> bool:
        block = self.f.read(_BLOCK)
        if not block:
            return False
        self.base += self.i
        self.buf = self.buf[self.i :] + block
        self.i = 0
        return True

    def take(self, n: int) -> bytes | None:
        """The next ``n`` bytes, or None at the end of the file."""
        while len(self.buf) - self.i < n:
            if not self._more():
                return None
        out = self.buf[self.i : self.i + n]
        self.i += n
        return out

    def skip(self, n: int) -> bool:
        """Skip ``n`` bytes; False when the file ends first."""
        if len(self.buf) - self.i >= n:
            self.i += n
            return True
        target = self.offset + n
        if target > self.size:
            return False
        self.f.seek(target)
        self.buf, self.i, self.base = b"", 0, target
        return True

    def to_marker(self) -> bool:
        """Move to the 0xFF of the marker that ends entropy-coded data."""
        while True:
            m = _ENTROPY_END.search(self.buf, self.i)
            if m:
                self.i = m.start()
                return True
            # Keep the last byte: it may be the 0xFF of a marker split across blocks.
            self.i = max(self.i, len(self.buf) - 1)
            if not self._more():
                return False


def _check_jpeg(f: BinaryIO, fail: _Fail, check_size: _CheckSize) -> tuple[int, int]:
    truncated = "a truncated JPEG file: it ends before its end-of-image marker"
    s = _Stream(f)
    s.take(2)  # SOI, already recognised
    frame: tuple[int, int] | None = None
    scans = 0
    while True:
        at = s.offset
        b = s.take(2)
        if b is None:
            raise fail(truncated)
        if b[0] != 0xFF:
            raise fail(f"a corrupt JPEG file: no marker at byte {at}")
        marker = b[1]
        while marker == 0xFF:  # fill bytes before a marker
            nxt = s.take(1)
            if nxt is None:
                raise fail(truncated)
            marker = nxt[0]
        if marker == _EOI:
            break
        if marker in _RST or marker == _TEM:
            continue
        if marker in (0x00, _SOI):
            raise fail(f"a corrupt JPEG file: a misplaced marker at byte {at}")
        seg = s.take(2)
        if seg is None:
            raise fail(truncated)
        length = struct.unpack(">H", seg)[0]
        if length < 2:
            raise fail(f"a corrupt JPEG file: a segment of length {length} at byte {at}")
        if marker in _SOF:
            body = s.take(length - 2)
            if body is None:
                raise fail(truncated)
            if frame is not None:
                raise fail(f"a corrupt JPEG file: a second frame header at byte {at}")
            if len(body) < 6:
                raise fail(f"a corrupt JPEG file: a short frame header at byte {at}")
            height, width = struct.unpack(">HH", body[1:5])
            if width == 0 or height == 0:
                raise fail(f"a corrupt or unsupported JPEG file: its frame is {width}x{height}")
            check_size(width, height)
            frame = (width, height)
        elif marker == _SOS:
            if frame is None:
                raise fail(f"a corrupt JPEG file: a scan before any frame header, at byte {at}")
            if not s.skip(length - 2) or not s.to_marker():
                raise fail(truncated)
            scans += 1
        elif not s.skip(length - 2):
            raise fail(truncated)
    if frame is None or scans == 0:
        raise fail("a corrupt JPEG file: it holds no image (no frame or no scan)")
    return frame


# OpenEXR (openexr.com, "OpenEXR File Layout"): version field flags.
_EXR_LONG_NAMES = 0x400
_EXR_MULTIPART = 0x1000
_EXR_MAX_ATTRIBUTES = 1 << 12


def _check_exr(f: BinaryIO, size: int, fail: _Fail, check_size: _CheckSize) -> tuple[int, int]:
    """The data window of every part, checked; the pixels are left to the Rust core,
    which decodes every chunk (a truncated or corrupt chunk is an error there)."""
    truncated = "a truncated EXR file: it ends inside its header"
    s = _Stream(f)
    s.take(4)
    v = s.take(4)
    if v is None:
        raise fail(truncated)
    version = struct.unpack("<I", v)[0]
    if version & 0xFF != 2:
        raise fail(f"a corrupt or unsupported EXR file: format version {version & 0xFF}")
    max_name = 255 if version & _EXR_LONG_NAMES else 31
    multipart = bool(version & _EXR_MULTIPART)

    def name() -> bytes:
        out = b""
        while True:
            c = s.take(1)
            if c is None:
                raise fail(truncated)
            if c == b"\x00":
                return out
            out += c
            if len(out) > max_name:
                raise fail(f"a corrupt EXR file: an over-long attribute name at byte {s.offset}")

    first: tuple[int, int] | None = None
    while True:
        window: tuple[int, int] | None = None
        count = 0
        while True:
            attr = name()
            if not attr:
                break
            count += 1
            if count > _EXR_MAX_ATTRIBUTES:
                raise fail("a corrupt EXR file: too many header attributes")
            kind = name()
            raw = s.take(4)
            if raw is None:
                raise fail(truncated)
            length = struct.unpack("<i", raw)[0]
            if length < 0:
                raise fail(
                    f"a corrupt EXR file: attribute {attr.decode('latin-1')!r} has size {length}"
                )
            if s.offset + length > size:
                raise fail(truncated)
            if attr == b"dataWindow":
                body = s.take(length)
                if kind != b"box2i" or body is None or length != 16:
                    raise fail("a corrupt EXR file: its dataWindow is not a box2i")
                xmin, ymin, xmax, ymax = struct.unpack("<4i", body)
                width, height = xmax - xmin + 1, ymax - ymin + 1
                if width <= 0 or height <= 0:
                    raise fail(f"a corrupt EXR file: its dataWindow is {width}x{height}")
                check_size(width, height)
                window = (width, height)
            elif not s.skip(length):
                raise fail(truncated)
        if count == 0 and first is not None:
            break  # the empty header that ends a multi-part file's headers
        if window is None:
            raise fail("a corrupt EXR file: a header without a dataWindow")
        first = first or window
        if not multipart:
            break
    assert first is not None
    return first


# One capture of file descriptor 2 at a time: it is process-wide.
_capture_lock = threading.Lock()


@contextmanager
def decoder_messages() -> Iterator[list[str]]:
    """Catch what C code writes to file descriptor 2 inside the block.

    The list yielded is filled, on leaving the block, with the non-empty lines
    written. Anything else the process writes to stderr meanwhile (another
    thread) is caught too, so keep the block to the decode call.
    """
    lines: list[str] = []
    with _capture_lock, tempfile.TemporaryFile() as sink:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):
            yield lines  # no stderr to protect
            return
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text = sink.read(_MAX_MESSAGE_BYTES).decode("utf-8", "replace")
            lines.extend(ln.strip() for ln in text.splitlines() if ln.strip())
