"""What an imperfect camera costs: acquisition from a camera calibrated on noisy landmarks.

Every other accuracy figure uses the capture's ``camera.json``, which equals
the render's truth. A user calibrates instead, from a few feature points:
here the scan's 68 landmarks (``data/james/james.ljson``) are projected
with the true camera, given ``--noise`` px of Gaussian noise per axis
(seeded), and calibrated by :func:`facerelight.acquisition.calibrate.calibrate_from_correspondences`
(what ``facerelight calibrate`` runs), the focal length unknown. The capture
is acquired with that camera and relit, from it, under the three validation
lights; every stage is compared with the same acquisition from the exact
camera:

- camera: focal length, rotation, centre (its depth above all: the long
  lens, 7 degrees across, leaves focal length and distance nearly
  interchangeable) and the landmarks' reprojection RMS;
- probe and flash: the flash direction against the capture's ground truth
  (``truth.json``, read here to score, never given to the pipeline), and the
  flash position the acquisition places at the camera's distance;
- shininess, skin colour, specular intensity and ambient scale against the
  exact camera's;
- relit skin PSNR / SSIM / CIEDE2000 against the validation photographs.

Writes ``imperfect_camera.json`` and ``imperfect_camera.md`` under ``--out``.

    python benches/imperfect_camera.py --seeds 0-9 --out benches/results
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
from _results import RESULTS, adapter_name, machine, write
from numpy.typing import NDArray

from facerelight.acquisition.calibrate import calibrate_from_correspondences
from facerelight.acquisition.pipeline import Acquisition, acquire
from facerelight.camera import Camera
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.evaluate import evaluate_images
from facerelight.io.images import read_linear, read_mask
from facerelight.io.landmarks import Landmarks
from facerelight.lights import load_lights
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import Renderer

CAP, FACE = sample_capture_dir(), sample_face_dir()
SETS = ("side30", "below20", "two_lights")


def noisy_camera(
    seed: int, noise_px: float = 1.0, known_k: bool = False
) -> tuple[Camera, dict[str, Any]]:
    """The camera calibrated from the landmarks projected exactly, plus noise
    (``known_k``: the true intrinsics given, only the pose solved)."""
    exact = Camera.load(CAP / "camera.json")
    marks = Landmarks.load(FACE / "james.ljson")
    pixels = exact.project(marks.points)
    noisy = pixels + np.random.default_rng(seed).normal(0.0, noise_px, pixels.shape)
    fields = calibrate_from_correspondences(
        marks.points, noisy, exact.size, K=exact.K if known_k else None
    )
    return Camera.from_dict(fields), fields


def camera_errors(cam: Camera, exact: Camera) -> dict[str, float]:
    cos = (float(np.trace(cam.R @ exact.R.T)) - 1.0) / 2.0
    offset = cam.centre - exact.centre
    view = exact.R[2]  # the exact camera's optical axis (towards the face), in world coordinates
    return {
        "focal_px": float(cam.K[0, 0]),
        "focal_rel_error": float(cam.K[0, 0] / exact.K[0, 0] - 1.0),
        "rotation_error_deg": math.degrees(math.acos(min(1.0, max(-1.0, cos)))),
        "centre_error_mm": float(np.linalg.norm(offset)),
        # + when the calibrated camera sits farther from the face than the true one
        "depth_error_mm": float(-(offset @ view)),
    }


def flash_truth() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    truth = json.loads((CAP / "truth.json").read_text())
    position = np.array(truth["flash"]["position"], dtype=np.float64)
    direction = position - np.array(truth["face_centre"], dtype=np.float64)
    return position, direction / np.linalg.norm(direction)


def acquire_with(cam: Camera, renderer: Renderer) -> Acquisition:
    return acquire(
        FACE / "james.obj",
        CAP / "flash.png",
        cam,
        CAP / "probe.png",
        mask=CAP / "skin_mask.png",
        landmarks=FACE / "james.ljson",
        renderer=renderer,
    )


def stages(a: Acquisition) -> dict[str, Any]:
    """Each stage's estimate from one acquisition, scored where a truth exists."""
    position, direction = flash_truth()
    cos = float(np.clip(a.face.flash_direction @ direction, -1.0, 1.0))
    fit = a.report["fit"]
    return {
        "flash_direction_error_deg": math.degrees(math.acos(cos)),
        "flash_position_error_mm": float(np.linalg.norm(a.face.flash_position - position)),
        "flash_distance_mm": float(a.face.attenuation_distance),
        "shininess": float(a.report["shininess"]["s"]),
        "skin_rgb": [float(v) for v in fit["skin_rgb"]],
        "specular_intensity": float(fit["specular_intensity"]),
        "ambient_scale": float(fit["ambient_scale"]),
        "fit_loss_luv": float(fit["loss_luv"]),
        "seconds": float(a.timings["total"]),
    }


def relit_scores(
    a: Acquisition, renderer: Renderer, sets: tuple[str, ...] = SETS
) -> dict[str, dict[str, float]]:
    """Skin scores of the face relit (from its own camera) against the validation photos."""
    skin = read_mask(CAP / "skin_mask.png")
    out = {}
    for name in sets:
        lights, ambient = load_lights(CAP / "lights" / f"{name}.json")
        img = relight(a.face, lights, ambient=ambient, renderer=renderer)
        ref = read_linear(CAP / f"{name}.png")
        out[name] = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]
    return out


def renderer_for(cam: Camera) -> Renderer:
    """The renderer relight() makes by default (a float target)."""
    return Renderer(size=cam.size, target="rgba16f")


def _losses(exact: dict[str, Any], got: dict[str, Any]) -> dict[str, Any]:
    e, g = exact["stages"], got["stages"]
    rel = lambda a, b: float(a / b - 1.0)  # noqa: E731
    return {
        "flash_direction_error_deg": g["flash_direction_error_deg"]
        - e["flash_direction_error_deg"],
        "flash_position_error_mm": g["flash_position_error_mm"] - e["flash_position_error_mm"],
        "shininess_rel": rel(g["shininess"], e["shininess"]),
        "skin_rgb_rel_max": max(
            abs(rel(x, y)) for x, y in zip(g["skin_rgb"], e["skin_rgb"], strict=True)
        ),
        "specular_intensity_rel": rel(g["specular_intensity"], e["specular_intensity"]),
        "ambient_scale_rel": rel(g["ambient_scale"], e["ambient_scale"]),
        "psnr_db": {k: exact["relit"][k]["psnr"] - got["relit"][k]["psnr"] for k in SETS},
        "delta_e": {k: got["relit"][k]["delta_e"] - exact["relit"][k]["delta_e"] for k in SETS},
    }


def parse_seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = (int(v) for v in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(v) for v in text.split(",")]


def run(args: argparse.Namespace) -> dict[str, Any]:
    exact_cam = Camera.load(CAP / "camera.json")
    renderer = renderer_for(exact_cam)
    t0 = time.perf_counter()
    a = acquire_with(exact_cam, renderer)
    exact: dict[str, Any] = {"stages": stages(a), "relit": relit_scores(a, renderer)}
    runs = []
    for known_k in (False, True):
        for seed in parse_seeds(args.seeds):
            cam, fields = noisy_camera(seed, args.noise, known_k)
            a = acquire_with(cam, renderer)
            r: dict[str, Any] = {
                "seed": seed,
                "focal": "known" if known_k else "calibrated",
                "camera": camera_errors(cam, exact_cam),
                "reprojection_rms_px": float(fields["reprojection_rms_px"]),
                "stages": stages(a),
                "relit": relit_scores(a, renderer),
            }
            r["loss_against_exact"] = _losses(exact, r)
            runs.append(r)

    def summary(focal: str) -> dict[str, Any]:
        some = [r for r in runs if r["focal"] == focal]
        psnr_loss = {k: [r["loss_against_exact"]["psnr_db"][k] for r in some] for k in SETS}
        return {
            "psnr_loss_db_median": {k: statistics.median(v) for k, v in psnr_loss.items()},
            "psnr_loss_db_max": {k: max(v) for k, v in psnr_loss.items()},
            "flash_direction_error_deg_median": statistics.median(
                r["stages"]["flash_direction_error_deg"] for r in some
            ),
            "depth_error_mm_median_abs": statistics.median(
                abs(r["camera"]["depth_error_mm"]) for r in some
            ),
        }

    return {
        "what": "acquisition from a camera calibrated on the 68 landmarks with Gaussian noise",
        "command": f"python benches/imperfect_camera.py --seeds {args.seeds} --noise {args.noise}",
        "meta": machine(adapter_name()),
        "noise_px": args.noise,
        "landmarks": 68,
        "seconds": time.perf_counter() - t0,
        "exact_camera": exact,
        "calibrated": runs,
        "summary": {"calibrated": summary("calibrated"), "known": summary("known")},
    }


def markdown(r: dict[str, Any]) -> str:
    e = r["exact_camera"]
    m = r["meta"]
    lines = [
        "# An imperfect camera: acquisition from noisy landmarks",
        "",
        f"`{r['command']}` — commit {m['commit']}, {m['date']}, adapter {m.get('adapter')}, "
        f"{m['cpus']} CPUs, {r['seconds']:.0f} s.",
        "",
        f"The scan's {r['landmarks']} landmarks projected with the true camera, "
        f"{r['noise_px']} px of Gaussian noise per axis (seeded), calibrated by "
        "`calibrate_from_correspondences` (focal length unknown, principal point at the centre); "
        "the capture acquired with that camera and relit from it. Exact camera: flash "
        f"direction error {e['stages']['flash_direction_error_deg']:.3f}°, shininess "
        f"{e['stages']['shininess']:.2f}, i_s {e['stages']['specular_intensity']:.4f}, "
        f"k {e['stages']['ambient_scale']:.3f}; relit PSNR "
        + " / ".join(f"{e['relit'][k]['psnr']:.2f}" for k in SETS)
        + " dB (side30 / below20 / two_lights).",
        "",
        "Focal length *calibrated* (what `facerelight calibrate` does without "
        "`--intrinsics`) and *known* (`--intrinsics`: the true K given, the pose solved).",
        "",
        "| focal | seed | reproj. RMS px | focal error % | rotation ° | centre error mm "
        "(depth, + farther) | flash dir. error ° | flash pos. error mm | shininess | i_s | k "
        "| skin rgb max rel. Δ % | PSNR side30 / below20 / two_lights dB "
        "| PSNR lost dB | ΔE2000 gained |",  # per set, against the exact camera
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---|",
        "| exact camera | — | — | 0 | 0 | 0 | "
        f"{e['stages']['flash_direction_error_deg']:.3f} | "
        f"{e['stages']['flash_position_error_mm']:.1f} | {e['stages']['shininess']:.2f} | "
        f"{e['stages']['specular_intensity']:.4f} | {e['stages']['ambient_scale']:.3f} | 0 | "
        + " / ".join(f"{e['relit'][k]['psnr']:.2f}" for k in SETS)
        + " | 0 | 0 |",
    ]
    for c in r["calibrated"]:
        s, cam, loss = c["stages"], c["camera"], c["loss_against_exact"]
        lines.append(
            f"| {c['focal']} | {c['seed']} | {c['reprojection_rms_px']:.2f} "
            f"| {100 * cam['focal_rel_error']:.1f} "
            f"| {cam['rotation_error_deg']:.3f} | {cam['centre_error_mm']:.1f} "
            f"({cam['depth_error_mm']:+.1f}) "
            f"| {s['flash_direction_error_deg']:.3f} | {s['flash_position_error_mm']:.1f} "
            f"| {s['shininess']:.2f} | {s['specular_intensity']:.4f} | {s['ambient_scale']:.3f} "
            f"| {100 * loss['skin_rgb_rel_max']:.2f} | "
            + " / ".join(f"{c['relit'][k]['psnr']:.2f}" for k in SETS)
            + " | "
            + " / ".join(f"{loss['psnr_db'][k]:.2f}" for k in SETS)
            + " | "
            + " / ".join(f"{loss['delta_e'][k]:.2f}" for k in SETS)
            + " |"
        )
    for focal, su in r["summary"].items():
        lines += [
            "",
            f"Focal {focal}: median PSNR lost over the seeds "
            + " / ".join(f"{su['psnr_loss_db_median'][k]:.2f}" for k in SETS)
            + " dB, largest "
            + " / ".join(f"{su['psnr_loss_db_max'][k]:.2f}" for k in SETS)
            + " dB; median |depth error| of the camera "
            f"{su['depth_error_mm_median_abs']:.0f} mm; median flash direction error "
            f"{su['flash_direction_error_deg_median']:.3f}°.",
        ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0-9", help="noise seeds: 0-9 or 0,3,5")
    p.add_argument("--noise", type=float, default=1.0, help="px of noise per axis")
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args()
    r = run(args)
    path = write("imperfect_camera", r, markdown(r), args.out)
    print(markdown(r))
    print(f"wrote {path} and {path.with_suffix('.md')}")


if __name__ == "__main__":
    main()
