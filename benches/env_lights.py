"""Relighting under HDR environments: skin accuracy and cost against the
number of extracted lights, with and without the spherical-harmonic ambient.

The bundled capture is acquired once with the library defaults and relit,
with the library defaults (float target, per-pixel lighting, cast shadows,
eye highlights), under each environment of ``shared/data/envs`` as
``facerelight.lights_from_env`` turns it into N directional lights
(N = 1, 2, 4, 8) and an ``SHAmbient`` of what the lights do not carry; with
the SH ambient off the frame has the N lights alone (no ambient at all).
N = 0 with the SH is the harmonics alone. Each image is scored against the
face photographed under the environment alone
(``shared/data/james_flash/env/NAME.png``) on the painted skin mask: skin
PSNR on 8-bit sRGB values, SSIM and mean CIEDE2000
(:func:`facerelight.evaluate.evaluate_images`), as ``light_sweep.py``
scores. ms/frame is the median of a few relights on one renderer (lavapipe
here: a loaded shared machine's times are slow); the extraction time is the
map's (512 x 256) and a 2048 x 1024 copy of it (nearest-neighbour upsampled).

Nothing here is tuned to these maps.

Writes ``env_lights.json`` and ``env_lights.md`` under ``--out``.

    nice -n 10 python benches/env_lights.py --out benches/results
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from facerelight.acquisition.pipeline import acquire_sample
from facerelight.data import sample_capture_dir
from facerelight.environment_lights import extract_env, read_env
from facerelight.evaluate import evaluate_images
from facerelight.io.images import read_linear, read_mask
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import Renderer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The project's shared data, beside the checkout (or where
# FACERELIGHT_SHARED_DATA points).
SHARED = Path(os.environ.get("FACERELIGHT_SHARED_DATA", ROOT.parent / "shared" / "data"))
ENVS = ("studio", "sunset_sky", "overcast")
COUNTS = (1, 2, 4, 8)
TIMED_FRAMES = 3


def _ms(f: Any, runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def run(args: argparse.Namespace) -> dict[str, Any]:
    a = acquire_sample()
    face = a.face
    cam = face.camera
    skin = read_mask(sample_capture_dir() / "skin_mask.png")
    renderer = Renderer(size=cam.size, target="rgba16f")
    rows: list[dict[str, Any]] = []
    extraction: dict[str, dict[str, float]] = {}
    for name in ENVS:
        env = read_env(SHARED / "envs" / f"{name}.exr")
        big = np.ascontiguousarray(np.repeat(np.repeat(env, 4, axis=0), 4, axis=1))
        extraction[name] = {
            "ms_512x256": _ms(lambda env=env: extract_env(env, 8), 5),
            "ms_2048x1024": _ms(lambda big=big: extract_env(big, 8), 5),
        }
        ref = read_linear(SHARED / "james_flash" / "env" / f"{name}.png", "reference")
        cases = [(0, True)] + [(n, sh) for n in COUNTS for sh in (True, False)]
        for n, sh in cases:
            out = extract_env(env, n)
            ambient = out.ambient if sh else None

            def frame(out: Any = out, ambient: Any = ambient) -> Any:
                return relight(face, out.lights, ambient=ambient, renderer=renderer)

            img = frame()
            scores = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]
            rows.append(
                {
                    "env": name,
                    "lights": len(out.lights),
                    "asked": n,
                    "sh": sh,
                    "psnr": scores["psnr"],
                    "ssim": scores["ssim"],
                    "delta_e": scores["delta_e"],
                    "ms_per_frame": _ms(frame, TIMED_FRAMES),
                    "solid_angles_sr": out.solid_angles,
                }
            )
            print(rows[-1]["env"], n, sh, f"{scores['psnr']:.2f} dB", file=sys.stderr)
    turntable = _turntable(face, renderer, read_env(SHARED / "envs" / "overcast.exr"))
    return {"machine": machine(), "rows": rows, "extraction": extraction, "turntable": turntable}


def _turntable(face: Any, renderer: Renderer, env: Any) -> dict[str, float]:
    """A turning environment (overcast: 8 lights) against 8 moving point
    lights, shadowed, on the scan: extraction and frame per step."""
    from facerelight.lights import Light

    centre = face.mesh.positions.mean(axis=0).astype(float)
    distance = float(np.linalg.norm(face.camera.centre - centre))
    steps = 12

    def env_frame(k: int) -> None:
        out = extract_env(env, 8, rotate_deg=360.0 * k / steps)
        relight(face, out.lights, ambient=out.ambient, renderer=renderer)

    def point_frame(k: int) -> None:
        lights = []
        for i in range(8):
            a = 2 * np.pi * (k / steps + i / 8)
            p = centre + distance * np.array([np.sin(a), 0.3, np.cos(a)])
            lights.append(Light(position=tuple(p), power=0.125))
        relight(face, lights, ambient=None, renderer=renderer)

    env_frame(0)
    point_frame(0)
    result: dict[str, float] = {}
    for name, f in (("env_ms_per_frame", env_frame), ("points_ms_per_frame", point_frame)):
        t0 = time.perf_counter()
        for k in range(steps):
            f(k)
        result[name] = (time.perf_counter() - t0) * 1e3 / steps
    result["ratio_of_rates"] = result["points_ms_per_frame"] / result["env_ms_per_frame"]
    return result


def markdown(data: dict[str, Any]) -> str:
    m = data["machine"]
    lines = [
        "# Relighting under HDR environments: lights extracted and the SH ambient",
        "",
        f"Made by `benches/env_lights.py` at {m['commit']} on {m['date']} "
        f"(load {m['load_average_1min']:.1f}, {m['cpus']} CPUs, lavapipe). The sample "
        "capture acquired with the library defaults, relit with the defaults under N "
        "directional lights of each environment, with its spherical-harmonic ambient "
        "(SH) or with the lights alone; skin PSNR, SSIM and mean CIEDE2000 against the "
        "face photographed under the environment alone. An environment gives fewer "
        "lights than asked where its radiance above the mean gathers into fewer "
        "30-degree clusters; the lights carry only that excess, so without the SH the "
        "frame lacks the map's mean.",
        "",
        "| environment | N asked | lights | SH ambient | skin PSNR (dB) | SSIM | ΔE2000 "
        "| ms/frame |",
        "|---|---:|---:|---|---:|---:|---:|---:|",
    ]
    for r in data["rows"]:
        lines.append(
            f"| {r['env']} | {r['asked']} | {r['lights']} | {'on' if r['sh'] else 'off'} | "
            f"{r['psnr']:.2f} | {r['ssim']:.4f} | {r['delta_e']:.2f} | {r['ms_per_frame']:.0f} |"
        )
    lines += [
        "",
        "Extraction (median of 5, through `extract_env`, up to 8 lights):",
        "",
        "| environment | 512 x 256 (ms) | 2048 x 1024 (ms) |",
        "|---|---:|---:|",
    ]
    for name, e in data["extraction"].items():
        lines.append(f"| {name} | {e['ms_512x256']:.1f} | {e['ms_2048x1024']:.1f} |")
    t = data["turntable"]
    lines += [
        "",
        "Turntable (overcast turned a step a frame, 8 extracted shadowed lights + SH, "
        "extraction included, against 8 moving shadowed point lights, same renderer, "
        f"12 frames each, float32 readback): {t['env_ms_per_frame']:.0f} ms/frame against "
        f"{t['points_ms_per_frame']:.0f} ms/frame, a frame rate ratio of "
        f"{t['ratio_of_rates']:.2f} (the issue's target: >= 0.9).",
    ]
    lines += [
        "",
        "For context, the Lambertian floor of the issue (the flash photo times the Lambert "
        "irradiance from the map over the flash's, true normals): 26.1 dB studio, 23.7 "
        "sunset_sky, 26.0 overcast.",
    ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "benches" / "results")
    args = p.parse_args()
    data = run(args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "env_lights.json").write_text(json.dumps(data, indent=1) + "\n")
    (args.out / "env_lights.md").write_text(markdown(data) + "\n")
    print(markdown(data))


if __name__ == "__main__":
    main()
