"""Hostile images: decompression bombs, truncated and corrupted files, wrong
names, empty files and folders, through the Python API (read_linear,
read_mask) and the CLI (acquire --photo/--probe, evaluate).

Every refusal is an InputError (or FileNotFoundError) naming the input; in
the CLI one line on stderr, exit 2, no traceback, nothing a decoder printed,
peak memory under 1 GB. Good files, whatever their flavour or name, read as
OpenCV (or the Rust core, for EXR) decodes them.

The bombs are a few KB built here: headers declaring 16000^2 and 20000^2
pixels (a PNG's zero rows compressed as they are made, a JPEG's and an EXR's
header patched). Their reads run under a cap on address space, so that a
regression fails the test instead of filling the machine's memory.
"""

from __future__ import annotations

import math
import os
import re
import resource
import struct
import subprocess
import sys
import time
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from facerelight import InputError
from facerelight.colour import srgb_to_linear
from facerelight.data import sample_capture_dir, sample_face_obj
from facerelight.io import images as imageio
from facerelight.io._imagecheck import (
    DEFAULT_MAX_PIXELS,
    MAX_PIXELS_ENV,
    inspect_image,
)
from facerelight.io.images import max_pixels, read_linear, read_mask, set_max_pixels
from hostile import CliResult, assert_clean_error, cli

CAP = sample_capture_dir()
MESH = sample_face_obj()

GIB = 1 << 30
BOMB_SIDES = (16000, 20000)
# Well under a second for a refusal from the header; slack for a loaded machine.
HEADER_REFUSAL_S = 0.5


# --- files built here -------------------------------------------------------


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


def png_of_zeros(width: int, height: int, depth: int = 1, colour: int = 0) -> bytes:
    """A whole, valid PNG of zero pixels; its rows are compressed as they are
    made, so a bomb of 20000^2 takes a few KB of memory and a fraction of a second."""
    row = (width * _PNG_CHANNELS[colour] * depth + 7) // 8 + 1
    left = row * height
    zeros = bytes(min(left, 1 << 22))
    co = zlib.compressobj(9)
    parts = []
    while left:
        n = min(left, len(zeros))
        parts.append(co.compress(zeros[:n]))
        left -= n
    parts.append(co.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", b"".join(parts))
        + _chunk(b"IEND", b"")
    )


def jpeg_declaring(width: int, height: int) -> bytes:
    """A small grey JPEG whose frame header is patched to declare width x height:
    libjpeg decodes what is there and fills in the rest of the declared frame."""
    ok, enc = cv2.imencode(".jpg", np.full((16, 16), 128, np.uint8))
    assert ok
    b = bytearray(enc.tobytes())
    sof = b.find(b"\xff\xc0")
    assert sof > 0
    b[sof + 5 : sof + 9] = struct.pack(">HH", height, width)
    return bytes(b)


def _attr(name: bytes, kind: bytes, value: bytes) -> bytes:
    return name + b"\0" + kind + b"\0" + struct.pack("<i", len(value)) + value


def exr_declaring(width: int, height: int) -> bytes:
    """An EXR header (RGB float, ZIP, 16 lines a chunk) declaring width x height
    and its offset table, with no pixels: a few KB."""
    # Each channel: name, pixel type (2: float), pLinear, 3 reserved, x and y sampling.
    channel = struct.pack("<iB3xii", 2, 0, 1, 1)
    channels = b"".join(c + b"\0" + channel for c in (b"B", b"G", b"R")) + b"\0"
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    header = (
        b"\x76\x2f\x31\x01"
        + struct.pack("<I", 2)
        + _attr(b"channels", b"chlist", channels)
        + _attr(b"compression", b"compression", b"\x03")
        + _attr(b"dataWindow", b"box2i", box)
        + _attr(b"displayWindow", b"box2i", box)
        + _attr(b"lineOrder", b"lineOrder", b"\x00")
        + _attr(b"pixelAspectRatio", b"float", struct.pack("<f", 1.0))
        + _attr(b"screenWindowCenter", b"v2f", struct.pack("<2f", 0.0, 0.0))
        + _attr(b"screenWindowWidth", b"float", struct.pack("<f", 1.0))
        + b"\0"
    )
    return header + bytes(8 * math.ceil(height / 16))


BOMBS = {"png": png_of_zeros, "jpg": jpeg_declaring, "exr": exr_declaring}


@pytest.fixture(scope="module")
def bombs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    root = tmp_path_factory.mktemp("bombs")
    out = {}
    for ext, make in BOMBS.items():
        for side in BOMB_SIDES:
            p = root / f"bomb{side}.{ext}"
            p.write_bytes(make(side, side))
            assert p.stat().st_size < 64 * 1024, p  # a few KB
            out[ext, side] = p
    return out


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Whole files of each format: the bundled photo, and a JPEG of it."""
    img = cv2.imread(str(CAP / "flash.png"))
    ok, jpg = cv2.imencode(".jpg", img)
    assert ok
    return {
        "png": (CAP / "flash.png").read_bytes(),
        "jpg": jpg.tobytes(),
        "exr": (CAP / "flash.exr").read_bytes(),
    }


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


# --- guards -----------------------------------------------------------------


def _vm_size() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


@contextmanager
def address_space_cap(extra: int = 2 * GIB) -> Iterator[None]:
    """This process may map at most ``extra`` more bytes inside the block: a
    reader that decodes a bomb gets a MemoryError, not the machine's memory."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = _vm_size() + extra
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


@pytest.fixture(scope="module")
def capped_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Environment for a CLI run whose address space is capped at 4 GiB (by a
    sitecustomize found first on its path): a bomb decoded by a regression
    fails there instead of taking the machine's memory."""
    root = tmp_path_factory.mktemp("cap")
    (root / "sitecustomize.py").write_text(
        "import resource\nresource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))\n"
    )
    path = os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH", "")) if p)
    return {"PYTHONPATH": path}


def refused(res: CliResult, *names: str) -> str:
    """The CLI refused cleanly (see hostile.assert_clean_error), said nothing a
    library printed, and stayed under 1 GB. acquire's opening "acquiring" line
    is not counted."""
    lines = res.stderr.splitlines()
    if lines and lines[0].startswith("acquiring"):
        res = replace(res, stderr="\n".join(lines[1:]))
    line = assert_clean_error(res, *names)
    # The one line is ours: what a decoder said is at most quoted in it.
    assert line.startswith("facerelight ") and ": error: " in line, line
    assert "Traceback" not in res.stderr and "[ WARN" not in res.stderr
    assert res.max_rss_mb < 1024, res.max_rss_mb
    return line


def said(error: BaseException, what: str, path: Path, pattern: str) -> None:
    """The error starts with the input's name, names the path, and says
    ``pattern`` (searched outside the path, which holds the test's name)."""
    msg = str(error)
    assert msg.startswith(f"{what}: ") and str(path) in msg, msg
    assert re.search(pattern, msg.replace(str(path), "<path>")), msg


def acquire_args(photo: Path, probe: Path, out: Path) -> list[str | Path]:
    return [
        "acquire",
        "--mesh",
        MESH,
        "--photo",
        photo,
        "--camera",
        CAP / "camera.json",
        "--probe",
        probe,
        "-o",
        out,
    ]


# --- bombs ------------------------------------------------------------------


@pytest.mark.parametrize("side", BOMB_SIDES)
@pytest.mark.parametrize("ext", sorted(BOMBS))
def test_bomb_refused_from_its_header(bombs, ext, side):
    path = bombs[ext, side]
    t = time.perf_counter()
    with address_space_cap(), pytest.raises(InputError) as e:
        read_linear(path, "photo")
    assert time.perf_counter() - t < HEADER_REFUSAL_S
    msg = str(e.value)
    assert msg.startswith("photo: ") and path.name in msg
    assert f"{side}x{side}" in msg and MAX_PIXELS_ENV in msg


@pytest.mark.parametrize("ext", sorted(BOMBS))
def test_bomb_refused_as_a_mask(bombs, ext):
    with address_space_cap(), pytest.raises(InputError, match="over the limit"):
        read_mask(bombs[ext, 20000], "mask")


@pytest.mark.parametrize(("ext", "side"), [("png", 20000), ("jpg", 16000), ("exr", 20000)])
def test_cli_acquire_refuses_a_bomb_photo(bombs, capped_env, tmp_path, ext, side):
    path = bombs[ext, side]
    out = tmp_path / "out.face"
    res = cli(*acquire_args(path, CAP / "probe.png", out), env=capped_env)
    line = refused(res, "photo", path.name, f"{side}x{side}")
    assert "over the limit" in line
    assert not out.exists()


def test_cli_acquire_refuses_a_bomb_probe(bombs, capped_env, tmp_path):
    path = bombs["png", 20000]
    res = cli(*acquire_args(CAP / "flash.png", path, tmp_path / "o"), env=capped_env)
    refused(res, "probe", path.name, "20000x20000")


def test_cli_evaluate_refuses_a_bomb(bombs, capped_env):
    path = bombs["jpg", 16000]
    refused(cli("evaluate", path, CAP / "flash.png", env=capped_env), "pred", path.name)


# --- the pixel budget -------------------------------------------------------


def test_default_budget_is_64_megapixels():
    assert max_pixels() == DEFAULT_MAX_PIXELS == 8192 * 8192


def test_budget_from_the_environment(monkeypatch):
    monkeypatch.setenv(MAX_PIXELS_ENV, "1000")
    assert max_pixels() == 1000
    with pytest.raises(InputError, match="512x512"):
        read_linear(CAP / "flash.png", "photo")
    monkeypatch.setenv(MAX_PIXELS_ENV, "1e6")
    assert read_linear(CAP / "flash.png").shape == (512, 512, 3)


@pytest.mark.parametrize("value", ["lots", "-5", "0", "1.5", "inf"])
def test_bad_budget_in_the_environment_is_named(monkeypatch, value):
    monkeypatch.setenv(MAX_PIXELS_ENV, value)
    with pytest.raises(InputError, match=MAX_PIXELS_ENV):
        read_linear(CAP / "flash.png")


def test_budget_set_in_the_api_and_per_call(monkeypatch):
    monkeypatch.setenv(MAX_PIXELS_ENV, "1000")
    try:
        set_max_pixels(10**6)  # overrides the environment
        assert read_linear(CAP / "flash.png").shape == (512, 512, 3)
        set_max_pixels(1000)
        with pytest.raises(InputError, match="over the limit"):
            read_mask(CAP / "skin_mask.png")
        assert read_mask(CAP / "skin_mask.png", max_pixels=512 * 512).shape == (512, 512)
        for bad in (0, -1, True, "many", 2.5):
            with pytest.raises(InputError, match="max_pixels"):
                set_max_pixels(bad)  # type: ignore[arg-type]
    finally:
        set_max_pixels(None)
    assert max_pixels() == 1000


@pytest.mark.parametrize("ext", sorted(BOMBS))
def test_raised_budget_lets_a_big_header_through(bombs, ext):
    info = inspect_image(bombs[ext, 20000], "photo", 20000 * 20000)
    assert (info.width, info.height) == (20000, 20000)


def test_cli_budget_flag_and_environment():
    ref = CAP / "flash.png"
    line = refused(
        cli("evaluate", ref, ref, env={MAX_PIXELS_ENV: "1000"}), "pred", ref.name, MAX_PIXELS_ENV
    )
    assert "limit of 1,000 " in line
    refused(cli("evaluate", ref, ref, "--max-pixels", "1000"), "pred", ref.name)
    ok = cli("evaluate", ref, ref, "--max-pixels", "1e6", env={MAX_PIXELS_ENV: "1000"})
    assert ok.rc == 0 and ok.stderr == "", ok.stderr
    bad = cli("evaluate", ref, ref, "--max-pixels", "lots")
    assert bad.rc == 2 and "--max-pixels" in bad.stderr and "Traceback" not in bad.stderr


# --- truncated and corrupt files --------------------------------------------

# Where each good file is cut: a byte count, a fraction, or bytes off the end.
TRUNCATIONS = [
    ("png", 8),  # the signature alone
    ("png", 20),  # inside IHDR
    ("png", 1 / 3),
    ("png", -12),  # all but the IEND chunk
    ("png", -1),
    ("jpg", 2),  # SOI alone
    ("jpg", 100),  # inside the tables
    ("jpg", 1 / 3),  # the case of the issue: libjpeg said "Premature end" and went on
    ("jpg", 2 / 3),
    ("jpg", -2),  # all but EOI
    ("exr", 8),
    ("exr", 100),  # inside the header
    ("exr", 1 / 2),
    ("exr", -1),
]


def _cut(data: bytes, at: float) -> bytes:
    if isinstance(at, float):
        return data[: int(len(data) * at)]
    return data[:at]


@pytest.mark.parametrize(("ext", "at"), TRUNCATIONS)
def test_truncated_file_is_refused(good, tmp_path, ext, at):
    path = _write(tmp_path, f"cut.{ext}", _cut(good[ext], at))
    with pytest.raises(InputError) as e:
        read_linear(path, "photo")
    said(e.value, "photo", path, "truncated|corrupt|not a readable")


def _jpeg_scan(data: bytes) -> int:
    """Offset of the first byte of entropy-coded data."""
    sos = data.find(b"\xff\xda")
    return sos + 2 + struct.unpack(">H", data[sos + 2 : sos + 4])[0]


def _png_idat(data: bytes) -> tuple[int, int]:
    """Offset and length of the first IDAT chunk's data."""
    at = data.find(b"IDAT")
    return at + 4, struct.unpack(">I", data[at - 4 : at])[0]


def _flip(data: bytes, at: int, mask: int = 0xFF) -> bytes:
    b = bytearray(data)
    b[at] ^= mask
    return bytes(b)


def _zlib_broken_png(data: bytes) -> bytes:
    """The IDAT data garbled but its CRC recomputed: only the decoder can tell."""
    start, length = _png_idat(data)
    b = bytearray(data)
    b[start + 2 : start + 66] = bytes(range(64))
    b[start + length : start + length + 4] = struct.pack(
        ">I", zlib.crc32(b[start - 4 : start + length])
    )
    return bytes(b)


def _rst_in_scan(data: bytes) -> bytes:
    """A restart marker where none is expected, in the middle of the scan."""
    mid = (_jpeg_scan(data) + len(data)) // 2
    return data[:mid] + b"\xff\xd3" + data[mid:]


def _garbled_scan(data: bytes) -> bytes:
    at = _jpeg_scan(data) + 200
    return data[:at] + bytes(range(1, 255)) * 4 + data[at + 1016 :]


CORRUPTIONS = {
    "png: a bit of the width in IHDR": ("png", lambda d: _flip(d, 18, 0x01), "CRC"),
    "png: a byte of IDAT": ("png", lambda d: _flip(d, _png_idat(d)[0] + 100), "CRC"),
    "png: the IEND type": ("png", lambda d: _flip(d, len(d) - 7, 0x20), "CRC"),
    "png: a chunk length": ("png", lambda d: _flip(d, 33, 0x40), "truncated|corrupt"),
    "png: IDAT garbled, CRC kept": ("png", _zlib_broken_png, "decoder says"),
    "jpg: the DQT marker": ("jpg", lambda d: _flip(d, d.find(b"\xff\xdb"), 0x01), "no marker"),
    "jpg: a segment length": ("jpg", lambda d: _flip(d, 5, 0x80), "truncated|corrupt"),
    "jpg: a stray restart marker": ("jpg", _rst_in_scan, "decoder says"),
    "jpg: garbage in the scan": ("jpg", _garbled_scan, "decoder says"),
    "exr: the version": ("exr", lambda d: _flip(d, 4, 0x01), "version"),
    "exr: a byte of pixel data": ("exr", lambda d: _flip(d, len(d) // 2), "not a readable"),
    "exr: the magic number": ("exr", lambda d: _flip(d, 0, 0x01), "not a PNG, JPEG or EXR"),
}


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_corrupt_file_is_refused(good, tmp_path, case):
    ext, damage, pattern = CORRUPTIONS[case]
    path = _write(tmp_path, f"bad.{ext}", damage(good[ext]))
    with pytest.raises(InputError) as e:
        read_linear(path, "photo")
    said(e.value, "photo", path, pattern)


def test_exr_data_window_declaring_nonsense_is_refused(tmp_path):
    h = exr_declaring(8, 8)
    at = h.find(b"dataWindow") + len(b"dataWindow\0box2i\0") + 4
    b = bytearray(h)
    b[at + 8 : at + 12] = struct.pack("<i", -100)  # xmax left of xmin
    path = _write(tmp_path, "w.exr", bytes(b))
    with pytest.raises(InputError, match="dataWindow"):
        read_linear(path)


def test_decoder_noise_becomes_the_error(good, tmp_path, capfd):
    """What libpng and libjpeg print goes into the message, not onto fd 2."""
    png = _write(tmp_path, "z.png", _zlib_broken_png(good["png"]))
    jpg = _write(tmp_path, "r.jpg", _rst_in_scan(good["jpg"]))
    with pytest.raises(InputError, match="decoder says") as e:
        read_linear(png)
    with pytest.raises(InputError, match="Corrupt JPEG data"):
        read_mask(jpg)
    out, err = capfd.readouterr()
    assert (out, err) == ("", ""), err
    assert "libpng" not in str(e.value)  # the library's name is not the user's problem


def test_harmless_decoder_warning_is_silent(tmp_path, capfd):
    """libjpeg warns about a JFIF version it does not know; the pixels are whole."""
    ok, enc = cv2.imencode(".jpg", _smooth(16, 16, 3))
    assert ok
    b = bytearray(enc.tobytes())
    b[b.find(b"JFIF\0") + 5] = 2  # version 2.01
    path = _write(tmp_path, "v2.jpg", bytes(b))
    capfd.readouterr()
    np.testing.assert_array_equal(read_linear(path), _cv_linear(path))
    assert capfd.readouterr().err.count("JFIF") == 1  # the test's own decode only


CLI_CORRUPT = [
    ("jpg", lambda d: _cut(d, 1 / 3)),  # the case: it was accepted, with a wrong fit
    ("png", _zlib_broken_png),  # libpng printed "libpng error: ..."
]


@pytest.mark.parametrize(("ext", "damage"), CLI_CORRUPT)
def test_cli_acquire_refuses_a_corrupt_photo(good, tmp_path, ext, damage):
    path = _write(tmp_path, f"photo.{ext}", damage(good[ext]))
    out = tmp_path / "out.face"
    refused(cli(*acquire_args(path, CAP / "probe.png", out)), "photo", path.name)
    assert not out.exists()


def test_cli_acquire_refuses_a_truncated_probe(tmp_path):
    probe = (CAP / "probe.png").read_bytes()
    path = _write(tmp_path, "probe.png", probe[: len(probe) // 2])
    refused(cli(*acquire_args(CAP / "flash.png", path, tmp_path / "o")), "probe", path.name)


@pytest.mark.parametrize(("ext", "at"), [("jpg", 1 / 3), ("png", -12), ("exr", 1 / 2)])
def test_cli_evaluate_refuses_a_truncated_image(good, tmp_path, ext, at):
    path = _write(tmp_path, f"pred.{ext}", _cut(good[ext], at))
    refused(cli("evaluate", path, CAP / "flash.png"), "pred", path.name)


# --- names, empty files, folders, other formats -----------------------------


@pytest.mark.parametrize(
    ("content", "name"), [("png", "a.jpg"), ("jpg", "a.png"), ("exr", "a.png"), ("png", "a.exr")]
)
def test_content_decides_the_format_not_the_name(good, tmp_path, content, name):
    right = read_linear(_write(tmp_path, f"right.{content}", good[content]))
    wrong = read_linear(_write(tmp_path, name, good[content]))
    np.testing.assert_array_equal(wrong, right)


@pytest.mark.parametrize("ext", ["png", "jpg", "exr"])
def test_empty_file_is_refused(tmp_path, ext):
    path = _write(tmp_path, f"empty.{ext}", b"")
    with pytest.raises(InputError, match="empty file") as e:
        read_linear(path, "photo")
    assert str(path) in str(e.value)


def test_other_formats_are_refused_by_name(tmp_path):
    tif = tmp_path / "photo.tiff"
    assert cv2.imwrite(str(tif), np.zeros((8, 8, 3), np.uint8))
    disguised = _write(tmp_path, "photo.png", tif.read_bytes())
    with pytest.raises(InputError, match="not a PNG, JPEG or EXR image .it is a TIFF file"):
        read_linear(disguised, "photo")
    text = _write(tmp_path, "notes.exr", b'{"not": "an image"}')
    with pytest.raises(InputError, match="not a PNG, JPEG or EXR image$"):
        read_mask(text)


@pytest.mark.parametrize("reader", [read_linear, read_mask])
def test_folder_or_missing_file(tmp_path, reader):
    with pytest.raises(InputError, match="is a folder"):
        reader(tmp_path, "photo")
    with pytest.raises(FileNotFoundError, match="photo: no such file"):
        reader(tmp_path / "none.png", "photo")


@pytest.mark.parametrize("flag", ["--photo", "--probe"])
def test_cli_acquire_refuses_a_folder(tmp_path, flag):
    folder = tmp_path / "shots"
    folder.mkdir()
    photo, probe = (folder, CAP / "probe.png") if flag == "--photo" else (CAP / "flash.png", folder)
    line = refused(cli(*acquire_args(photo, probe, tmp_path / "o")), str(folder))
    assert "is a folder" in line


@pytest.mark.parametrize("bad", ["folder", "text"])
def test_cli_evaluate_refuses_what_is_no_image(tmp_path, bad):
    if bad == "folder":
        path = tmp_path / "renders"
        path.mkdir()
    else:
        path = _write(tmp_path, "pred.png", b"hello\n")
    line = refused(cli("evaluate", path, CAP / "flash.png"), "pred", path.name)
    assert ("is a folder" if bad == "folder" else "not a PNG, JPEG or EXR image") in line


# --- good files read as before ----------------------------------------------


def _cv_linear(path: Path) -> np.ndarray:
    """What read_linear gave before the checks: OpenCV's pixels, decoded from sRGB."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    img = img[:, :, :3][:, :, ::-1]
    return srgb_to_linear(img.astype(np.float32) / float(np.iinfo(img.dtype).max))


def _smooth(h: int, w: int, c: int, dtype: type = np.uint8) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w]
    top = np.iinfo(dtype).max
    planes = [(np.sin(x / 7.0 + k) * np.cos(y / 5.0) + 1) / 2 * top for k in range(c)]
    return np.stack(planes, axis=2).squeeze().astype(dtype)


GOOD = {
    "png rgb8": (".png", _smooth(40, 56, 3), []),
    "png rgba8": (".png", _smooth(40, 56, 4), []),
    "png grey8": (".png", _smooth(40, 56, 1), []),
    "png rgb16": (".png", _smooth(40, 56, 3, np.uint16), []),
    "jpeg baseline": (".jpg", _smooth(40, 56, 3), []),
    "jpeg grey": (".jpg", _smooth(40, 56, 1), []),
    "jpeg progressive": (".jpg", _smooth(40, 56, 3), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]),
    "jpeg restarts": (".jpg", _smooth(40, 56, 3), [cv2.IMWRITE_JPEG_RST_INTERVAL, 1]),
}


@pytest.mark.parametrize("case", sorted(GOOD))
def test_good_files_read_as_opencv_decodes_them(tmp_path, case):
    ext, pixels, params = GOOD[case]
    path = tmp_path / f"good{ext}"
    assert cv2.imwrite(str(path), pixels, params)
    np.testing.assert_array_equal(read_linear(path), _cv_linear(path))
    # Bytes after the end (a camera's trailer) change nothing.
    tail = _write(tmp_path, f"tail{ext}", path.read_bytes() + b"\0trailer" * 100)
    np.testing.assert_array_equal(read_linear(tail), _cv_linear(path))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_srgb_table_gives_the_formula_bit_for_bit(dtype):
    """read_linear looks codes up in a table (12 bytes a pixel, no temporaries);
    every code gives what srgb_to_linear gives on a whole image."""
    top = np.iinfo(dtype).max
    codes = np.random.default_rng(0).permutation(np.tile(np.arange(top + 1, dtype=dtype), 6))
    img = codes.reshape(-1, 16, 3)  # BGR, as OpenCV gives it
    formula = srgb_to_linear(img[:, :, ::-1].astype(np.float32) / float(top))
    np.testing.assert_array_equal(imageio._linear_rgb(img), formula)
    grey = img[:, :, 0]
    np.testing.assert_array_equal(
        imageio._linear_rgb(grey),
        srgb_to_linear(np.repeat(grey[:, :, None], 3, axis=2).astype(np.float32) / float(top)),
    )


def test_hand_built_png_reads(tmp_path):
    """The bomb builder makes real PNGs: a small one decodes to black."""
    path = _write(tmp_path, "zeros.png", png_of_zeros(37, 5))
    assert read_linear(path).shape == (5, 37, 3) and not read_linear(path).any()
    assert not read_mask(path).any()


def test_bundled_capture_reads_as_before():
    for name in ("flash", "probe", "side30"):
        np.testing.assert_array_equal(
            read_linear(CAP / f"{name}.png"), _cv_linear(CAP / f"{name}.png")
        )
        assert read_linear(CAP / f"{name}.exr").dtype == np.float32
    mask = cv2.imread(str(CAP / "skin_mask.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(read_mask(CAP / "skin_mask.png"), mask > 127)


# --- noise on normal runs ---------------------------------------------------


def test_no_colour_science_warning_without_matplotlib():
    """colour-science warns at import when Matplotlib is absent (a plain install)."""
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "from facerelight.cli import main\n"
        f"sys.exit(main(['evaluate', {str(CAP / 'flash.png')!r}, {str(CAP / 'side30.png')!r}]))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert '"psnr"' in res.stdout


def test_first_render_is_silent_without_xdg_runtime_dir(tmp_path):
    """The library makes a private runtime folder for the Vulkan loader."""
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["TMPDIR"] = str(tmp_path)
    code = (
        "import os, facerelight as fr\n"
        f"cam = fr.Camera.load({str(CAP / 'camera.json')!r}).resized(64, 64)\n"
        "r = fr.Renderer(size=cam.size)\n"
        f"assert r.gbuffer(fr.Mesh.load({str(MESH)!r}), cam).coverage.any()\n"
        "print(os.environ['XDG_RUNTIME_DIR'])\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert res.returncode == 0 and res.stderr == "", res.stderr
    runtime = Path(res.stdout.strip())
    assert runtime.parent == tmp_path and runtime.is_dir()
    assert runtime.stat().st_mode & 0o777 == 0o700
