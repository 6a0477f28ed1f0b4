"""Hostile environment maps: a multi-part EXR whose first part is tiny and
whose second is huge, through every command that reads a map (render --env,
view --env, animate --rotate-env, batch --envs) and lights_from_env(path);
a loop of symbolic links; maps named for another format; 8-bit panoramas.

The bomb is built here: part 0 a 2 x 1 depth map, part 1 an RGB map of
16384^2 half pixels, ZIP-compressed (every chunk the same bytes), 1.6 MB.
Its size is checked on the part that is decoded, against the pixel budget
of every image read, before any memory is taken for its pixels. The reads
run under a cap on address space (as in test_hostile_images.py), so that a
regression fails the test instead of filling the machine's memory, and the
tests bound the process's peak memory.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

import facerelight as fr
from facerelight import InputError
from facerelight.colour import srgb_to_linear
from facerelight.environment_lights import extract_env, read_env
from facerelight.io._imagecheck import MAX_PIXELS_ENV
from facerelight.io.images import read_linear, set_max_pixels
from hostile import assert_clean_error, cli
from test_hostile_images import _attr, png_of_zeros, refused

BOMB_SIDE = 16384
LIMIT = "over the limit of 67,108,864"

# --- files built here -------------------------------------------------------

# OpenEXR pixel types and compressions (openexr.com, "OpenEXR File Layout").
_HALF, _FLOAT = 1, 2
_NO_COMPRESSION, _ZIP = 0, 3
_LINES_PER_CHUNK = {_NO_COMPRESSION: 1, _ZIP: 16}
_MULTIPART = 0x1000

# Bytes of every scan line from y0 to y1 (exclusive), channels in name order.
Rows = Callable[[int, int], bytes]


def _zip(raw: bytes) -> bytes:
    """OpenEXR's ZIP coding of a chunk: bytes split into even and odd
    positions, each byte the difference from the one before plus 128, deflated."""
    t = np.frombuffer(raw, np.uint8)
    t = np.concatenate([t[0::2], t[1::2]])
    d = t.copy()
    d[1:] = (t[1:].astype(np.int16) - t[:-1] + 128).astype(np.uint8)
    return zlib.compress(d.tobytes(), 9)


def _box(w: int, h: int) -> bytes:
    return struct.pack("<4i", 0, 0, w - 1, h - 1)


def _header(
    name: bytes,
    channels: list[tuple[bytes, int]],
    compression: int,
    size: tuple[int, int],
    display: tuple[int, int],
) -> bytes:
    w, h = size
    chlist = b"".join(c + b"\0" + struct.pack("<iB3xii", t, 0, 1, 1) for c, t in sorted(channels))
    chunks = -(-h // _LINES_PER_CHUNK[compression])
    return (
        _attr(b"channels", b"chlist", chlist + b"\0")
        + _attr(b"chunkCount", b"int", struct.pack("<i", chunks))
        + _attr(b"compression", b"compression", bytes([compression]))
        + _attr(b"dataWindow", b"box2i", _box(w, h))
        + _attr(b"displayWindow", b"box2i", _box(*display))
        + _attr(b"lineOrder", b"lineOrder", b"\0")
        + _attr(b"name", b"string", name)
        + _attr(b"pixelAspectRatio", b"float", struct.pack("<f", 1.0))
        + _attr(b"screenWindowCenter", b"v2f", struct.pack("<2f", 0.0, 0.0))
        + _attr(b"screenWindowWidth", b"float", struct.pack("<f", 1.0))
        + _attr(b"type", b"string", b"scanlineimage")
        + b"\0"
    )


def two_part_exr(rgb_size: tuple[int, int], rgb_rows: Rows) -> bytes:
    """A multi-part scan-line EXR: part 0 a 2 x 1 depth map (Z, float, not
    compressed), part 1 an RGB map (half, ZIP) of ``rgb_size`` pixels whose
    rows ``rgb_rows`` gives. A chunk whose rows are the very bytes object of
    the chunk before is compressed once."""
    w, h = rgb_size
    parts = [
        (b"depth", [(b"Z", _FLOAT)], _NO_COMPRESSION, (2, 1), lambda y0, y1: bytes(8 * (y1 - y0))),
        (b"rgb", [(b"B", _HALF), (b"G", _HALF), (b"R", _HALF)], _ZIP, (w, h), rgb_rows),
    ]
    headers = b"".join(_header(n, c, k, size, rgb_size) for n, c, k, size, _ in parts) + b"\0"
    chunks: list[list[bytes]] = []
    for number, (_, _, compression, (_, ph), rows) in enumerate(parts):
        step = _LINES_PER_CHUNK[compression]
        last: tuple[bytes, bytes] | None = None
        out = []
        for y in range(0, ph, step):
            raw = rows(y, min(y + step, ph))
            if last is None or last[0] is not raw:
                packed = _zip(raw) if compression == _ZIP else raw
                if len(packed) >= len(raw):
                    packed = raw  # OpenEXR stores such a chunk as it is
                last = (raw, packed)
            out.append(struct.pack("<iii", number, y, len(last[1])) + last[1])
        chunks.append(out)
    start = 8 + len(headers) + 8 * sum(len(c) for c in chunks)
    tables, offset = b"", start
    for part in chunks:
        for c in part:
            tables += struct.pack("<Q", offset)
            offset += len(c)
    version = struct.pack("<I", 2 | _MULTIPART)
    return b"\x76\x2f\x31\x01" + version + headers + tables + b"".join(b"".join(p) for p in chunks)


def half_rows(img: np.ndarray) -> Rows:
    """The rows of an (H, W, 3) RGB image as half B, G, R lines."""
    half = img.astype(np.float16)

    def rows(y0: int, y1: int) -> bytes:
        return b"".join(half[y, :, c].tobytes() for y in range(y0, y1) for c in (2, 1, 0))

    return rows


def bomb() -> bytes:
    zeros = bytes(16 * 3 * BOMB_SIDE * 2)
    return two_part_exr((BOMB_SIDE, BOMB_SIDE), lambda y0, y1: zeros)


@pytest.fixture(scope="module")
def capped_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Environment for a process whose address space is capped at 4 GiB (by a
    sitecustomize found first on its path), as in test_hostile_images.py."""
    root = tmp_path_factory.mktemp("cap")
    (root / "sitecustomize.py").write_text(
        "import resource\nresource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))\n"
    )
    path = os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH", "")) if p)
    return {"PYTHONPATH": path}


@pytest.fixture(scope="module")
def bomb_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("envbomb") / "bomb.exr"
    p.write_bytes(bomb())
    assert p.stat().st_size < 2 << 20, p.stat().st_size
    return p


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


def _png(img: np.ndarray) -> bytes:
    ok, enc = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    assert ok
    return enc.tobytes()


def _jpeg(img: np.ndarray) -> bytes:
    ok, enc = cv2.imencode(".jpg", np.ascontiguousarray(img[:, :, ::-1]))
    assert ok
    return enc.tobytes()


def _hdr(img: np.ndarray) -> bytes:
    """A flat Radiance RGBE file of an (H, W, 3) image."""
    h, w, _ = img.shape
    m = img.max(axis=2)
    e = np.ceil(np.log2(np.maximum(m, 1e-32))).astype(np.int32)
    mant = np.clip(img * (np.ldexp(1.0, -e)[..., None] * 256.0), 0, 255).astype(np.uint8)
    px = np.concatenate([mant, (e + 128).astype(np.uint8)[..., None]], axis=2)
    return f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n".encode() + px.tobytes()


# A panorama of 8-bit codes (64 x 32), and the linear radiance they stand for.
CODES = np.random.default_rng(7).integers(0, 256, (32, 64, 3), dtype=np.uint8)
CODES[4:8, 40:46] = 255  # a clipped lamp
RADIANCE = srgb_to_linear(CODES.astype(np.float32) / 255.0).astype(np.float32)


# --- the multi-part bomb ----------------------------------------------------


def test_a_small_two_part_file_reads_its_rgb_part(tmp_path):
    """The builder makes files the core reads: the bomb is a real one."""
    img = np.random.default_rng(1).uniform(0, 4, (32, 64, 3)).astype(np.float32)
    path = _write(tmp_path, "two.exr", two_part_exr((64, 32), half_rows(img)))
    np.testing.assert_array_equal(read_env(path), img.astype(np.float16).astype(np.float32))


_API = """
import sys
from facerelight import InputError, lights_from_env
try:
    lights_from_env(sys.argv[1])
except InputError as e:
    print(e)
with open("/proc/self/status") as f:
    print(next(ln.split()[1] for ln in f if ln.startswith("VmHWM:")))
"""


def test_lights_from_env_refuses_the_bomb_in_bounded_memory(bomb_path, capped_env):
    """In a process of its own under a 4 GiB cap on address space: the core's
    abort on a failed allocation would end the test run itself."""
    env = {**os.environ, **capped_env}
    env.pop(MAX_PIXELS_ENV, None)
    res = subprocess.run(
        [sys.executable, "-c", _API, str(bomb_path)], env=env, capture_output=True, text=True
    )
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    message, hwm_kib = res.stdout.splitlines()
    assert message.startswith(f"env: {bomb_path} declares {BOMB_SIDE}x{BOMB_SIDE}"), message
    assert LIMIT in message and MAX_PIXELS_ENV in message, message
    assert int(hwm_kib) < 1024 * 1024, hwm_kib


@pytest.mark.parametrize("command", ["render", "view", "animate", "raised budget"])
def test_every_command_refuses_the_bomb(bomb_path, capped_env, sample_asset, tmp_path, command):
    out = tmp_path / "out"
    args: list[str | Path] = {
        "render": ["render", sample_asset, "--env", bomb_path, "-o", out.with_suffix(".png")],
        "view": ["view", sample_asset, "--env", bomb_path, "--port", "0", "--no-browser"],
        "animate": ["animate", sample_asset, "--rotate-env", bomb_path, "--frames", "2",
                    "--size", "64x64", "-o", out.with_suffix(".gif")],
        # The budget raised past the part: the core's own check of the part
        # it decodes refuses it, by the size of the largest map read.
        "raised budget": ["render", sample_asset, "--env", bomb_path, "--max-pixels", "1e9",
                          "-o", out.with_suffix(".png")],
    }[command]  # fmt: skip
    line = refused(cli(*args, env=capped_env), "env", str(bomb_path), f"{BOMB_SIDE}x{BOMB_SIDE}")
    limit = "larger than the 8192x4096 read" if command == "raised budget" else LIMIT
    assert limit in line, line
    assert list(tmp_path.iterdir()) == []


def test_batch_fails_the_bombs_conditions_in_bounded_memory(
    bomb_path, capped_env, sample_asset, tmp_path
):
    out = tmp_path / "out"
    res = cli("batch", "--assets", sample_asset, "--envs", bomb_path, "--size", "64x64",
              "--workers", "1", "-o", out, env=capped_env)  # fmt: skip
    assert res.rc == 2 and "Traceback" not in res.stderr, res.stderr
    assert res.max_rss_mb < 1024, res.max_rss_mb
    errors = [json.loads(x) for x in (out / "errors.jsonl").read_text().splitlines()]
    assert errors
    for e in errors:
        for said in (str(bomb_path), f"{BOMB_SIDE}x{BOMB_SIDE}", LIMIT):
            assert said in e["error"], e
    assert not list(out.rglob("*.png")) and not list(out.rglob("*.exr"))


def test_the_pixel_budget_of_images_is_the_budget_of_maps(tmp_path, monkeypatch):
    img = np.ones((32, 64, 3), np.float32)
    exr = tmp_path / "sky.exr"
    fr.write_exr(exr, img)
    hdr = _write(tmp_path, "sky.hdr", _hdr(img))
    png = _write(tmp_path, "sky.png", _png(CODES))
    monkeypatch.setenv(MAX_PIXELS_ENV, str(64 * 32 - 1))
    for path in (exr, hdr, png):
        with pytest.raises(InputError) as e:
            read_env(path)
        assert re.fullmatch(
            rf"env: {re.escape(str(path))}:? declares 64x32 = 2,048 pixels, over the limit of "
            rf"2,047 \(raise it with {MAX_PIXELS_ENV} or --max-pixels\)",
            str(e.value),
        ), e.value
    try:
        set_max_pixels(64 * 32)
        for path in (exr, hdr, png):
            assert read_env(path).shape == (32, 64, 3)
    finally:
        set_max_pixels(None)


# --- a loop of symbolic links -----------------------------------------------


def test_a_loop_of_symbolic_links_is_said_to_be_one(tmp_path, sample_asset):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    a.symlink_to(b)
    b.symlink_to(a)
    with pytest.raises(InputError, match="a.exr is a loop of symbolic links"):
        read_env(a)
    with pytest.raises(InputError, match="loop of symbolic links"):
        fr.lights_from_env(a)
    out = tmp_path / "out.png"
    line = assert_clean_error(cli("render", sample_asset, "--env", a, "-o", out), str(a), "loop")
    assert "no such file" not in line
    assert not out.exists()
    with pytest.raises(FileNotFoundError, match="env: no such file"):
        read_env(tmp_path / "none.exr")


# --- by content, not by name; 8-bit panoramas -------------------------------


@pytest.mark.parametrize(
    ("content", "name"),
    [("png", "a.exr"), ("png", "a.hdr"), ("jpg", "a.exr"), ("exr", "a.png"), ("hdr", "a.exr"),
     ("exr", "a")],
)  # fmt: skip
def test_maps_are_read_by_their_content_not_their_name(tmp_path, content, name):
    img = np.random.default_rng(2).uniform(0, 3, (32, 64, 3)).astype(np.float32)
    right = tmp_path / f"right.{content}"
    if content == "exr":
        fr.write_exr(right, img)
    else:
        right.write_bytes(
            {"png": _png, "jpg": _jpeg, "hdr": _hdr}[content](img if content == "hdr" else CODES)
        )
    data = right.read_bytes()
    wrong = _write(tmp_path, name, data)
    np.testing.assert_array_equal(read_env(wrong), read_env(right))
    if content in ("png", "jpg"):
        np.testing.assert_array_equal(read_env(wrong), read_linear(right))


def test_an_8bit_panorama_is_srgb_radiance_in_flash_units_scaled_by_the_exposure(tmp_path):
    path = _write(tmp_path, "pano.png", _png(CODES))
    env = read_env(path)
    assert env.dtype == np.float32 and env.shape == (32, 64, 3)
    np.testing.assert_allclose(env, RADIANCE, rtol=1e-6, atol=1e-7)
    assert env[5, 42].tolist() == [1.0, 1.0, 1.0]  # 255: a radiance of 1 flash unit
    lit = extract_env(path, 4, exposure_ev=2.0)
    ref = extract_env(RADIANCE * 4.0, 4)
    assert len(lit.lights) == len(ref.lights) > 0
    for a, b in zip(lit.lights, ref.lights):
        assert a.power == pytest.approx(b.power, rel=1e-5)
        assert a.direction == pytest.approx(b.direction, abs=1e-6)
    np.testing.assert_allclose(
        lit.ambient.coefficients, ref.ambient.coefficients, rtol=1e-5, atol=1e-7
    )


def test_cli_renders_under_an_8bit_panorama(tmp_path, sample_asset):
    pano = _write(tmp_path, "pano.jpg", _jpeg(CODES))
    frames = []
    for ev in ("0", "1"):
        out = tmp_path / f"ev{ev}.exr"
        res = cli("render", sample_asset, "--env", pano, "--env-lights", "2", "--exposure", ev,
                  "--size", "64x64", "-o", out)  # fmt: skip
        assert res.rc == 0, res.stderr
        frames.append(read_linear(out))
    # One EV more on the map: twice the light (the frame is linear).
    lit = frames[0] > 0.01
    assert lit.mean() > 0.05
    np.testing.assert_allclose(frames[1][lit], 2.0 * frames[0][lit], rtol=0.02, atol=2e-3)


def test_a_panorama_that_is_not_2_to_1_is_refused_before_it_is_decoded(tmp_path):
    square = _write(tmp_path, "square.png", _png(CODES[:, :32]))
    with pytest.raises(InputError, match=r"square.png: an equirectangular map is twice as wide"):
        read_env(square)
    # A PNG declaring 20000 x 10000 (a few KB): refused from its header.
    big = _write(tmp_path, "big.exr", png_of_zeros(20000, 10000))
    with pytest.raises(InputError, match=f"big.exr declares 20000x10000 = .* {LIMIT}"):
        read_env(big)


FORMATS = "an OpenEXR, Radiance HDR, PNG or JPEG map"


@pytest.mark.parametrize(
    ("data", "said"),
    [
        (b"", f"is an empty file; expected {FORMATS}$"),
        (b"II*\x00" + bytes(60), f"is not {FORMATS} .it is a TIFF file.$"),
        (b'{"not": "a map"}', f"is not {FORMATS}$"),
    ],
)
def test_what_is_no_map_is_refused_naming_the_file(tmp_path, data, said):
    path = _write(tmp_path, "sky.exr", data)
    with pytest.raises(InputError, match=said) as e:
        read_env(path)
    assert str(e.value).startswith(f"env: {path} ")
