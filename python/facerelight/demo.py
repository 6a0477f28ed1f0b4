"""The main job: the whole pipeline on the bundled sample capture.

Acquires the sample face, relights it under the capture's three validation
lights, and writes the renders, a side-by-side picture (photo / shaded face /
detail texture / relit / reference) and the scores against the reference
photographs.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .acquisition.pipeline import Acquisition, acquire_sample
from .colour import SATURATION_LEVEL, linear_to_srgb
from .data import sample_capture_dir
from .evaluate import evaluate_images
from .io.images import read_linear, read_mask, write_png
from .io.outputs import DEMO, OutputError, check_folder, finite_json, write_folder
from .lights import load_lights
from .rendering.relight import flash_light, relight
from .rendering.renderer import Renderer

__all__ = ["run_demo", "VALIDATION_LIGHTS", "validation_frames", "side_by_side", "encode_png"]

VALIDATION_LIGHTS = ("side30", "below20", "two_lights")


def _tile(img: NDArray[np.floating], label: str, encode: bool = True) -> NDArray[np.uint8]:
    rgb = np.asarray(img, dtype=np.float32)[..., :3]
    srgb = linear_to_srgb(rgb) if encode else np.clip(rgb, 0, 1)
    out = np.ascontiguousarray((srgb * 255).round().astype(np.uint8))
    cv2.putText(out, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def validation_frames(
    a: Acquisition, renderer: Renderer | None = None
) -> dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]]:
    """Per validation light, the sample's relit frame and the reference
    photograph (``renderer``: a float one at the camera's size when None)."""
    cap = sample_capture_dir()
    r = renderer or Renderer(size=a.face.camera.size, target="rgba16f")
    frames = {}
    for name in VALIDATION_LIGHTS:
        lights, ambient = load_lights(cap / "lights" / f"{name}.json")
        img = relight(a.face, lights, ambient=ambient, renderer=r)
        frames[name] = (img, read_linear(cap / f"{name}.png", "reference"))
    return frames


def side_by_side(
    a: Acquisition, frames: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]]
) -> NDArray[np.uint8]:
    """The side-by-side picture, 8-bit sRGB: a row per frame of
    :func:`validation_frames`, its tiles the flash photo, the shaded face,
    the detail texture, the relit face and the reference photograph."""
    rows = [
        np.concatenate(
            [
                _tile(a.photo, "photo"),
                _tile(a.shaded, "shaded face"),
                _tile(np.clip(a.face.detail / 2, 0, 1), "detail / 2", encode=False),
                _tile(img, f"relit {name}"),
                _tile(ref, "reference"),
            ],
            axis=1,
        )
        for name, (img, ref) in frames.items()
    ]
    return np.concatenate(rows, axis=0)


def encode_png(sheet: NDArray[np.uint8], path: Path) -> bytes:
    """An RGB picture as PNG bytes (``path``: where it goes, for the error)."""
    ok, png = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OutputError(f"out: OpenCV could not encode {path}")
    return bytes(png.tobytes())


def run_demo(
    out: Path,
    progress: Callable[[str, float, str], None] | None = None,
    say: Callable[[str], None] = print,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Run the main job and write its outputs in the folder ``out``.

    ``out`` may be missing or empty; an earlier demo output there is replaced
    only with ``overwrite``; any other folder is refused before the work
    starts. The folder is written whole under a temporary name and put in
    place in one step (see :mod:`facerelight.io.outputs`).
    """
    out = check_folder(out, DEMO, "out", overwrite=overwrite)
    cap = sample_capture_dir()
    say("acquiring the sample capture")
    a = acquire_sample(progress=progress)
    skin = read_mask(cap / "skin_mask.png")
    r = Renderer(size=a.face.camera.size, target="rgba16f")
    scores: dict[str, Any] = {"acquisition_seconds": a.timings, "lights": {}}
    flash = relight(a.face, [flash_light(a.face)], renderer=r)
    scores["lights"]["flash"] = evaluate_images(flash[..., :3], a.photo, skin, flash[..., 3] > 0.5)
    # Clipped photo pixels hold no detail: the asset cannot give them back.
    unclipped = skin & (a.photo.max(axis=2) < SATURATION_LEVEL)
    scores["lights"]["flash_unclipped"] = evaluate_images(
        flash[..., :3], a.photo, unclipped, flash[..., 3] > 0.5
    )
    say(
        f"  {'flash':<12} skin PSNR {scores['lights']['flash_unclipped']['skin']['psnr']:5.2f} dB "
        f"on unclipped skin ({int((skin & ~unclipped).sum())} clipped pixels left out)"
    )
    frames = validation_frames(a, r)
    relit = {name: img for name, (img, _) in frames.items()}
    for name, (img, ref) in frames.items():
        s = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)
        scores["lights"][name] = s
        say(
            f"  {name:<12} skin PSNR {s['skin']['psnr']:5.2f} dB  SSIM {s['skin']['ssim']:.3f}  "
            f"dE2000 {s['skin']['delta_e']:.2f}"
        )
    sheet = side_by_side(a, frames)

    def fill(tmp: Path) -> None:
        a.face.save(tmp / "asset", a.figures)
        for name, img in relit.items():
            write_png(tmp / f"relit_{name}.png", img)
        (tmp / "side_by_side.png").write_bytes(encode_png(sheet, out / "side_by_side.png"))
        # JSON has no NaN or infinity: such a score is written as null.
        (tmp / "scores.json").write_text(
            json.dumps(finite_json(scores), indent=1, default=float, allow_nan=False)
        )

    write_folder(out, fill, DEMO, "out", overwrite=overwrite)
    say(f"  total            {a.timings['total']:6.2f} s -> {out / 'asset'}")
    say(f"wrote {out / 'side_by_side.png'} and {out / 'scores.json'}")
    return scores
