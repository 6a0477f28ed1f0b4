"""Image sizes over the GPU's limits, through the CLI (issue 11, item 5):
refused before any work, exit 2, one line naming the input and the limit,
no wgpu text, no traceback, nothing written."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.rendering.renderer import gpu
from hostile import assert_clean_error, cli, snapshot

CAP = sample_capture_dir()
FACE = sample_face_dir()
# Nothing large may be allocated before the refusal.
MAX_RSS_MB = 1000.0


@pytest.fixture(scope="module")
def limits() -> dict[str, int]:
    return dict(gpu().limits())


def _over_buffer(limits: dict[str, int], bytes_per_pixel: int) -> int:
    """The side of a square image whose readback buffer just exceeds the
    device's largest buffer (skips where a texture cannot be that big)."""
    side = math.isqrt(limits["max_buffer_size"] // bytes_per_pixel) + 1
    if side > limits["max_texture_dimension_2d"]:
        pytest.skip("this device's buffers hold any image its textures can")
    return side


def _refused(res, *names: str) -> str:
    # acquire's progress ("acquiring", indented stage lines) is not an error line.
    progress = [ln for ln in res.lines if ln.startswith("acquiring") or ln.startswith("  ")]
    rest = "\n".join(ln for ln in res.lines if ln not in progress)
    line = assert_clean_error(replace(res, stderr=rest), *names)
    assert "Validation Error" not in res.stderr and "Caused by" not in res.stderr
    assert res.max_rss_mb < MAX_RSS_MB, res.max_rss_mb
    return line


def test_render_size_over_the_buffer_limit(tmp_path: Path, limits) -> None:
    side = _over_buffer(limits, 8)  # render's default target: rgba16f
    out = tmp_path / "out.png"
    res = cli(
        "render", "asset", "--lights", "l.json", "-o", out, "--size", f"{side}x{side}", cwd=tmp_path
    )
    _refused(res, "facerelight render", "--size", f"{side}x{side}", str(limits["max_buffer_size"]))
    assert not out.exists()


def test_render_size_over_the_buffer_limit_with_a_preset(tmp_path: Path, limits) -> None:
    side = _over_buffer(limits, 8)
    res = cli(
        "render", "asset", "--lights", "l.json", "-o", tmp_path / "o.png", "--preset", "fast",
        "--size", f"{side}x{side}",
    )  # fmt: skip
    _refused(res, "--size", "max_buffer_size")


def test_render_size_over_the_texture_limit(tmp_path: Path, limits) -> None:
    wide = limits["max_texture_dimension_2d"] + 1
    res = cli(
        "render", "asset", "--lights", "l.json", "-o", tmp_path / "o.png", "--size", f"{wide}x8"
    )
    line = _refused(res, "--size", "max_texture_dimension_2d")
    assert str(limits["max_texture_dimension_2d"]) in line


@pytest.mark.parametrize("target", ["rgba8", "rgba16f"])
def test_bench_size_over_the_buffer_limit(target: str, limits) -> None:
    side = _over_buffer(limits, 4 if target == "rgba8" else 8)
    res = cli("bench", "--size", f"{side}x{side}", "--target", target, "--frames", "2")
    line = _refused(res, "facerelight bench", "--size", "max_buffer_size")
    assert target in line


def test_acquire_gbuffer_over_the_buffer_limit(tmp_path: Path, limits) -> None:
    """The G-buffer is drawn at the photo's size (16 bytes a pixel): a camera
    whose image_size is over the limit is refused before the photo is read."""
    side = _over_buffer(limits, 16)
    cam = json.loads((CAP / "camera.json").read_text())
    cam["image_size"] = [side, side]
    (tmp_path / "camera.json").write_text(json.dumps(cam))
    before = snapshot(tmp_path)
    res = cli(
        "acquire", "--mesh", FACE / "james.obj", "--photo", CAP / "flash.png",
        "--camera", tmp_path / "camera.json", "--probe", CAP / "probe.png",
        "-o", tmp_path / "face",
    )  # fmt: skip
    line = _refused(res, "facerelight acquire", "camera image_size", "G-buffer")
    assert str(limits["max_buffer_size"]) in line
    assert snapshot(tmp_path) == before
