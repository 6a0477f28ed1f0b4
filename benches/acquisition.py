"""Accuracy and speed of acquisition on the bundled capture (issue targets).

Prints JSON: the flash direction and hue against the capture's ground
truth, each stage's seconds (median of --runs), the asset rendered back
under its own flash and under the three validation lights (skin PSNR /
SSIM / CIEDE2000, each with the Lambertian quotient baseline it is held to:
the flash photo times the Lambert shading ratio under the true lights and
the scan's G-buffer normals), and with --starts N the spread of the fitted
parameters over N random starts (section 4.2's robustness study).

    python benches/acquisition.py --runs 3 --starts 200
"""

from __future__ import annotations

import argparse
import json
import math
import statistics

import numpy as np

from facerelight import Light, Renderer
from facerelight.acquire import acquire_sample
from facerelight.data import sample_capture_dir
from facerelight.evaluate import evaluate_images, lambertian_baseline
from facerelight.imageio import read_linear, read_mask
from facerelight.lights import load_lights
from facerelight.relight import flash_light, relight

CAP = sample_capture_dir()
VALIDATION_SETS = ("side30", "below20", "two_lights")


def run(args: argparse.Namespace) -> dict:
    runs = []
    for _ in range(args.runs):
        runs.append(acquire_sample())
    a = runs[-1]
    truth = json.loads((CAP / "truth.json").read_text())
    want = np.array(truth["flash"]["position"]) - np.array(truth["face_centre"])
    want /= np.linalg.norm(want)
    angle = math.degrees(math.acos(float(np.clip(a.face.flash_direction @ want, -1, 1))))
    rg = lambda c: np.asarray(c, float)[:2] / np.sum(c)  # noqa: E731
    hue_err = float(np.abs(rg(a.face.flash_rgb) - rg(truth["flash"]["color"])).max())
    stages = {k: statistics.median(r.timings[k] for r in runs) for k in a.timings}
    skin = read_mask(CAP / "skin_mask.png")
    scores = {}
    img = relight(a.face, [flash_light(a.face)])
    scores["flash"] = evaluate_images(img[..., :3], a.photo, skin, img[..., 3] > 0.5)["skin"]
    unclipped = skin & (a.photo.max(axis=2) < 0.98)
    scores["flash_unclipped"] = evaluate_images(
        img[..., :3], a.photo, unclipped, img[..., 3] > 0.5
    )["skin"]
    # The baseline: true flash, true lights, the scan's normals in the photo's pose.
    g = Renderer(size=a.face.camera.size).gbuffer(a.face.mesh, a.face.camera)
    f = truth["flash"]
    flash = Light(position=f["position"], color=f["color"], power=f["power"])
    for name in VALIDATION_SETS:
        lights, ambient = load_lights(CAP / "lights" / f"{name}.json")
        img = relight(a.face, lights, ambient=ambient)
        ref = read_linear(CAP / f"{name}.png")
        s = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]
        base = lambertian_baseline(a.photo, g.normal, g.position, g.coverage, flash, lights)
        s["lambertian_baseline_psnr"] = evaluate_images(base, ref, skin, g.coverage)["skin"]["psnr"]
        s["above_baseline_db"] = s["psnr"] - s["lambertian_baseline_psnr"]
        scores[name] = s
    out = {
        "flash_direction_error_deg": angle,
        "flash_hue_error_rg": hue_err,
        "seconds": stages,
        "skin_scores": scores,
        "material": a.face.params()["material"],
        "ambient_scale": a.report["fit"]["ambient_scale"],
    }
    if args.starts:
        from facerelight.fit import robustness_study

        assert a.fit_samples is not None
        study = robustness_study(a.fit_samples, a.face.material.shininess, n_starts=args.starts)
        study.pop("values", None)
        out["robustness"] = study
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--starts", type=int, default=0)
    print(json.dumps(run(p.parse_args()), indent=1, default=float))


if __name__ == "__main__":
    main()
