"""How the figures of docs/ are written, by the benches and by ``figures.py``:
PNGs whose bytes depend only on what they show (no timestamp, no software
version of their own), each naming in its ``Source`` text chunk what its
pixels depend on (the plotting library and its font rasteriser, the
renderer's adapter, the browser), so that a check knows when it may ask for
the very same pixels."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

# The PNG keyword of the text chunk that says what made the pixels ("device
# used to create the image" in the PNG specification's list).
SOURCE = "Source"
DPI = 110
_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def plot_source() -> str:
    """What a matplotlib plot's pixels depend on beside its data."""
    import matplotlib
    from matplotlib import ft2font

    return f"matplotlib {matplotlib.__version__}, FreeType {ft2font.__freetype_version__}"


def render_source(adapter: dict[str, Any]) -> str:
    """What a rendered picture's pixels depend on beside its inputs: the
    adapter and its driver, and OpenCV (which draws the labels)."""
    import cv2

    return f"{adapter.get('name', '?')}; {adapter.get('driver', '?')}; OpenCV {cv2.__version__}"


def save_plot(fig: Any, path: Path, dpi: int = DPI) -> None:
    """``fig`` as a PNG at `path` (Agg): no software version or date in it,
    its ``Source`` naming matplotlib's and FreeType's versions."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, metadata={"Software": None, SOURCE: plot_source()})


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def with_source(png: bytes, source: str) -> bytes:
    """`png` with a ``Source`` text chunk after its header (any earlier one dropped)."""
    if not png.startswith(_SIGNATURE):
        raise ValueError("not a PNG")
    chunks = list(_chunks(png))
    kept = [
        (k, d) for k, d in chunks if not (k == b"tEXt" and d.startswith(SOURCE.encode() + b"\0"))
    ]
    text = SOURCE.encode("latin-1") + b"\0" + source.encode("latin-1", "replace")
    out = [_SIGNATURE, _chunk(*kept[0]), _chunk(b"tEXt", text)]
    out += [_chunk(k, d) for k, d in kept[1:]]
    return b"".join(out)


def write_with_source(path: Path, png: bytes, source: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(with_source(png, source))


def _chunks(png: bytes) -> Any:
    i = len(_SIGNATURE)
    while i + 8 <= len(png):
        (n,) = struct.unpack(">I", png[i : i + 4])
        yield png[i + 4 : i + 8], png[i + 8 : i + 8 + n]
        i += 12 + n


def png_text(path: Path) -> dict[str, str]:
    """The PNG's uncompressed text chunks (``tEXt``), keyword to text."""
    out = {}
    for kind, data in _chunks(Path(path).read_bytes()):
        if kind == b"tEXt":
            key, _, value = data.partition(b"\0")
            out[key.decode("latin-1")] = value.decode("latin-1")
    return out
