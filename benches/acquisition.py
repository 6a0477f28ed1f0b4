"""Accuracy and speed of acquisition on the bundled capture (issue targets).

Prints JSON: the flash direction and hue against the capture's ground
truth, each stage's seconds (median of --runs), the asset rendered back
under its own flash and under the three validation lights (skin PSNR /
SSIM / CIEDE2000, each with the Lambertian quotient baseline it is held to:
the flash photo times the Lambert shading ratio under the true lights and
the scan's G-buffer normals), and with --starts N the spread of the fitted
parameters over N random starts (section 4.2's robustness study).

    python benches/acquisition.py --runs 3 --starts 200

With --out DIR it also writes acquisition.json and acquisition.md there,
with the counts the README quotes (clipped skin pixels, the detail's range).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics

import numpy as np

from facerelight import Light, Renderer
from facerelight.acquisition.pipeline import acquire_sample
from facerelight.colour import SATURATION_LEVEL
from facerelight.data import sample_capture_dir
from facerelight.evaluate import evaluate_images, lambertian_baseline
from facerelight.io.images import read_linear, read_mask
from facerelight.lights import load_lights
from facerelight.rendering.relight import flash_light, relight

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
    unclipped = skin & (a.photo.max(axis=2) < SATURATION_LEVEL)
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
        from facerelight.acquisition.fit import robustness_study

        assert a.fit_samples is not None
        study = robustness_study(a.fit_samples, a.face.material.shininess, n_starts=args.starts)
        study.pop("values", None)
        out["robustness"] = study
    return out


def facts() -> dict:
    """Counts the README quotes, from one more acquisition of the sample."""
    import time

    from facerelight import _core
    from facerelight.rendering.renderer import Renderer

    a = acquire_sample()
    skin = read_mask(CAP / "skin_mask.png")
    clipped = skin & (a.photo.max(axis=2) >= SATURATION_LEVEL)
    detail = a.face.detail[a.coverage]
    peak = float(detail.max())
    # The G-buffer and the reflectance map as the acquisition builds them.
    cam, mesh = a.face.camera, a.face.mesh
    r = Renderer(size=cam.size)
    g = r.gbuffer(mesh, cam)
    ys, xs = np.nonzero(g.coverage)
    reproj = np.abs(cam.project(g.position[ys, xs].astype(np.float64)) - np.c_[xs, ys]).max()
    samples = skin & g.coverage & ~(a.photo.max(axis=2) >= SATURATION_LEVEL)
    n_cam = np.ascontiguousarray((g.normal[samples] @ cam.R.T.astype(np.float32)), np.float32)
    colours = np.ascontiguousarray(a.photo[samples], np.float32)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        rm = _core.reflectance_map(n_cam, colours, 1.0)
        times.append(time.perf_counter() - t0)
    count = np.asarray(rm["count"])
    caster = r.upload(mesh)
    return {
        "skin_pixels": int(skin.sum()),
        "skin_pixels_clipped": int(clipped.sum()),
        "saturation_level": SATURATION_LEVEL,
        "detail_max": peak,
        "detail_rgba8_scale": float(2.0 ** math.ceil(math.log2(peak))),
        "gbuffer_reprojection_max_px": float(reproj),
        "map_1deg_samples": int(samples.sum()),
        "map_1deg_cells_with_samples": int((count > 0).sum()),
        "map_1deg_samples_per_cell_mean": float(count[count > 0].mean()),
        "map_1deg_rust_seconds_median": statistics.median(times),
        "face_pixels": int(g.coverage.sum()),
        "triangles_seen": int(len(np.unique(g.triangle[g.coverage]))),
        "mesh_triangles": int(mesh.triangle_count),
        "shadow_caster_triangles": int(caster.caster_triangles),
        "shadow_map_size": int(r.shadow_map_size),
        "shadow_caster_error_mm": float(caster.caster_error_mesh_units),
    }


def markdown(r: dict) -> str:
    from _results import machine

    m = machine()
    sc, f = r["skin_scores"], r["facts"]
    lines = [
        "# Acquisition of the bundled capture against its ground truth",
        "",
        f"`{r['command']}` — commit {m['commit']}, {m['date']}, {m['cpus']} CPUs "
        f"(load average {m['load_average_1min']:.1f} when written).",
        "",
        "| | measured | target |",
        "|---|---|---|",
        f"| flash direction error | {r['flash_direction_error_deg']:.3f}° | < 1° |",
        f"| flash hue error (rg chromaticity) | {r['flash_hue_error_rg']:.4f} | < 0.01 |",
        f"| acquisition time (median of {r['runs']}) | {r['seconds']['total']:.2f} s | < 5 s |",
        f"| asset under its own flash, skin PSNR | {sc['flash']['psnr']:.1f} dB "
        f"({sc['flash_unclipped']['psnr']:.1f} dB on the pixels the photo did not clip) "
        "| ≥ 35 dB |",
        "",
        f"{f['skin_pixels_clipped']} of the {f['skin_pixels']:,} skin pixels reach "
        f"{f['saturation_level']} in the flash photo (clipped). Detail multipliers reach "
        f"{f['detail_max']:.1f} (2^k = {f['detail_rgba8_scale']:.0f} for the 8-bit texture).",
        "",
        f"G-buffer: largest reprojection error {f['gbuffer_reprojection_max_px']:.4f} px; "
        f"{f['face_pixels']:,} face pixels on {f['triangles_seen']:,} triangles seen, "
        f"{f['face_pixels'] / f['triangles_seen']:.1f} pixels a triangle. "
        f"Reflectance map at 1°: {f['map_1deg_samples']:,} samples in "
        f"{f['map_1deg_cells_with_samples']:,} cells, {f['map_1deg_samples_per_cell_mean']:.1f} "
        f"a cell; built in {1000 * f['map_1deg_rust_seconds_median']:.0f} ms (Rust, median of 5). "
        f"Shadow caster ({f['shadow_map_size']}² map, within one texel): "
        f"{f['shadow_caster_triangles']:,} of "
        f"{f['mesh_triangles']:,} triangles, {f['shadow_caster_error_mm']:.2f} mm.",
        "",
        "Seconds per stage (median): " + ", ".join(f"{k} {v:.3f}" for k, v in r["seconds"].items()),
        "",
        "Relit against the validation photographs (skin pixels, library defaults):",
        "",
        "| light set | PSNR (dB) | SSIM | CIEDE2000 | Lambertian quotient baseline "
        "| target (+3 dB) |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("side30", "below20", "two_lights"):
        s = sc[name]
        base = s["psnr"] - s["above_baseline_db"]
        lines.append(
            f"| {name} | {s['psnr']:.1f} | {s['ssim']:.3f} | {s['delta_e']:.2f} "
            f"| {base:.1f} | {base + 3.0:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--starts", type=int, default=0)
    p.add_argument(
        "--out",
        help="also write acquisition.json and acquisition.md there (e.g. benches/results)",
    )
    args = p.parse_args()
    r = run(args)
    if args.out is not None:
        from pathlib import Path

        from _results import machine, write

        r["runs"] = args.runs
        r["command"] = f"python benches/acquisition.py --runs {args.runs} --out {args.out}"
        r["facts"] = facts()
        r["meta"] = machine()
        write("acquisition", r, markdown(r), Path(args.out))
    print(json.dumps(r, indent=1, default=float))


if __name__ == "__main__":
    main()
