"""Relighting accuracy against the angle between the new light and the flash.

The bundled capture is acquired once with the library defaults and relit,
with the library defaults (float target, per-pixel lighting, cast shadows
with 1024² maps and PCF 1, eye highlights), under the ten lights of the
sweep (``shared/data/james_flash/sweep``: reference photographs rendered by
the same path tracer as the validation set) and the capture's three
validation lights. Each relit image is scored against its reference on the
painted skin mask: skin PSNR on 8-bit sRGB values, SSIM and mean CIEDE2000
(:func:`facerelight.evaluate.evaluate_images`). Beside it, the Lambertian
quotient baseline: the flash photo times the ratio of Lambert shadings under
the new lights and under the flash, with the true normals (the scan's
G-buffer in the photo's pose), the true flash and no shadows, highlights or
ambient — a floor any method must clear.

The angle of a light is taken at the face centre (the mean of the scan's
points seen in the photo, as acquisition takes it) between the direction to
the light and the flash direction that acquisition found on the probe (not
the capture's truth). For a set of several lights the table gives the
power-weighted mean of their angles, the weight of a light being the mean
of its RGB intensity (colour x power); the largest angle is in the JSON.

The library's defaults choose the skin model per capture (``auto``: the
microfacet model unless the flash photo supports Phong better), keep the
ambient within ``AMBIENT_BOUNDS`` of the probe's, and size the shadow maps
for the frame (``shadow_map_size_for``) and leave the highlights untinted by
the detail texture. For studies, ``--specular-model``, ``--ambient-bounds
LO HI``, ``--shadow-map-size`` and ``--tinted-specular`` set them otherwise
(the committed results are the defaults'). ``--before JSON`` draws an
earlier run's curve beside this one in the figure (the committed
``light_sweep_paper_model.json`` is the paper's model as the library had it
before: Phong, the ambient fitted in [0, 4], 1024² shadow maps;
``light_sweep_tinted.json`` the library's defaults while the detail still
tinted the highlights; ``light_sweep_clipped_k.json`` while the fit still
stepped a k on its bound and clipped it, which moved the other parameters
too).

Writes ``light_sweep.json`` and ``light_sweep.md`` under ``--out`` and the
figure ``--figure`` (skin PSNR and CIEDE2000 against the angle;
``benches/figures.py`` draws it again from the stored JSON).

    nice -n 10 python benches/light_sweep.py --out benches/results
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facerelight.acquisition.pipeline import (
    SPECULAR_MODEL_CHOICES,
    AcquireOptions,
    Acquisition,
    acquire_sample,
)
from facerelight.colour import SATURATION_LEVEL
from facerelight.data import sample_capture_dir
from facerelight.evaluate import evaluate_images, lambertian_baseline
from facerelight.io.images import read_linear, read_mask
from facerelight.lights import Light, load_lights
from facerelight.rendering.relight import flash_light, relight
from facerelight.rendering.renderer import Renderer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figure import save_plot  # noqa: E402

CAP = sample_capture_dir()
ROOT = Path(__file__).resolve().parents[1]
# The sweep's photographs live in the project's shared data, beside the
# checkout (or where FACERELIGHT_SWEEP points).
SWEEP = Path(
    os.environ.get("FACERELIGHT_SWEEP", ROOT.parent / "shared" / "data" / "james_flash" / "sweep")
)
SWEEP_LIGHTS = (
    "left70",
    "left35_low",
    "right35",
    "right75_low",
    "top50",
    "below30",
    "upper_left",
    "upper_right",
    "back_rim",
    "four_lights",
)
VALIDATION_LIGHTS = ("side30", "below20", "two_lights")


def light_angles(
    lights: list[Light], face_centre: NDArray[np.float64], flash_direction: NDArray[np.float64]
) -> tuple[float, float, list[float]]:
    """Per light, the angle (degrees) at the face centre between it and the
    flash; their power-weighted mean and their largest."""
    f = np.asarray(flash_direction, dtype=np.float64)
    f /= np.linalg.norm(f)
    angles, weights = [], []
    for light in lights:
        if light.position is not None:
            d = np.asarray(light.position, dtype=np.float64) - face_centre
        else:
            assert light.direction is not None
            d = np.asarray(light.direction, dtype=np.float64)
        d /= np.linalg.norm(d)
        angles.append(math.degrees(math.acos(float(np.clip(d @ f, -1.0, 1.0)))))
        weights.append(float(light.intensity.mean()))
    mean = float(np.average(angles, weights=weights)) if sum(weights) > 0 else float("nan")
    return mean, max(angles), angles


def _scores(s: dict[str, Any]) -> dict[str, float]:
    return {k: s[k] for k in ("psnr", "ssim", "delta_e")}


def run(args: argparse.Namespace) -> dict[str, Any]:
    opts = AcquireOptions(
        specular_model=args.specular_model, untinted_specular=not args.tinted_specular
    )
    if args.ambient_bounds is not None:
        opts = replace(
            opts, ambient_bounds=(float(args.ambient_bounds[0]), float(args.ambient_bounds[1]))
        )
    acquisitions: list[Acquisition] = [acquire_sample(opts) for _ in range(args.runs)]
    a = acquisitions[-1]
    face = a.face
    cam = face.camera
    skin = read_mask(CAP / "skin_mask.png")
    renderer = Renderer(size=cam.size, target="rgba16f", shadow_map_size=args.shadow_map_size)
    g = renderer.gbuffer(face.mesh, cam)
    face_centre = g.position[g.coverage].astype(np.float64).mean(axis=0)
    truth = json.loads((CAP / "truth.json").read_text())["flash"]
    true_flash = Light(position=truth["position"], color=truth["color"], power=truth["power"])

    flash = relight(face, [flash_light(face)], renderer=renderer)
    unclipped = skin & (a.photo.max(axis=2) < SATURATION_LEVEL)
    self_relight = {
        "skin": _scores(
            evaluate_images(flash[..., :3], a.photo, skin, flash[..., 3] > 0.5)["skin"]
        ),
        "unclipped_skin": _scores(
            evaluate_images(flash[..., :3], a.photo, unclipped, flash[..., 3] > 0.5)["skin"]
        ),
    }

    rows: list[dict[str, Any]] = []
    sets = [("sweep", name, SWEEP) for name in SWEEP_LIGHTS]
    sets += [("validation", name, CAP) for name in VALIDATION_LIGHTS]
    relight_seconds = []
    for kind, name, folder in sets:
        lights, ambient = load_lights(folder / "lights" / f"{name}.json")
        ref = read_linear(folder / f"{name}.png", "reference")
        t0 = time.perf_counter()
        img = relight(face, lights, ambient=ambient, renderer=renderer)
        relight_seconds.append(time.perf_counter() - t0)
        ours = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]
        base_img = lambertian_baseline(
            a.photo, g.normal, g.position, g.coverage, true_flash, lights
        )
        base = evaluate_images(base_img, ref, skin, g.coverage)["skin"]
        mean_angle, max_angle, angles = light_angles(lights, face_centre, face.flash_direction)
        rows.append(
            {
                "light": name,
                "set": kind,
                "angle_deg": mean_angle,
                "max_angle_deg": max_angle,
                "angles_deg": angles,
                "baseline": _scores(base),
                "facerelight": _scores(ours),
            }
        )
        print(
            f"{name:<12} {mean_angle:6.1f} deg  baseline {base['psnr']:5.2f} dB  "
            f"facerelight {ours['psnr']:5.2f} dB  dE2000 {ours['delta_e']:.2f}",
            flush=True,
        )

    def mean_of(kind: str, who: str, key: str) -> float:
        return float(np.mean([r[who][key] for r in rows if r["set"] == kind]))

    summary = {
        kind: {
            who: {key: mean_of(kind, who, key) for key in ("psnr", "ssim", "delta_e")}
            for who in ("baseline", "facerelight")
        }
        for kind in ("sweep", "validation")
    }
    return {
        "specular_model": a.report["shading"]["specular_model"],
        "diffuse_model": a.report["shading"]["diffuse_model"],
        "roughness": a.report["shading"]["roughness"],
        "requested_model": args.specular_model,
        "untinted_specular": face.material.untinted_specular,
        "model_choice": a.report["shading"]["choice"],
        "ambient_bounds": list(opts.ambient_bounds),
        "ambient_scale": a.report["fit"]["ambient_scale"],
        "shadow_map_size": renderer.shadow_map_size,
        "ambient_rgb": face.ambient_rgb.tolist(),
        "probe_ambient_rgb": list(a.report["probe"]["ambient_rgb"]),
        "material": face.params()["material"],
        "flash_direction": face.flash_direction.tolist(),
        "face_centre": face_centre.tolist(),
        "baseline_function": "facerelight.evaluate.lambertian_baseline",
        "acquisition_seconds": statistics.median(x.timings["total"] for x in acquisitions),
        "relight_seconds_median": statistics.median(relight_seconds),
        "runs": args.runs,
        "adapter": renderer.adapter,
        "flash_self_relight": self_relight,
        "lights": rows,
        "mean": summary,
    }


def _setup(result: dict[str, Any]) -> str:
    """The model, ambient and shadow maps of a run, in words."""
    if "specular_model" not in result:  # a run of the paper's model, before
        return f"Phong, k = {result['ambient_scale']:.2f} fitted in [0, 4], 1024² shadow maps"
    model = "Phong"
    if result["specular_model"] == "ggx":
        model = f"GGX + {result['diffuse_model'].title()} (alpha {result['roughness']:.3f})"
    lo, hi = result["ambient_bounds"]
    # Runs from before the option tinted the highlights with the detail.
    tint = "untinted" if result.get("untinted_specular", False) else "tinted by the detail"
    return (
        f"{model}, k = {result['ambient_scale']:.2f} fitted in [{lo:g}, {hi:g}], "
        f"{result['shadow_map_size']}² shadow maps, highlights {tint}"
    )


def markdown(result: dict[str, Any], before: dict[str, Any] | None = None) -> str:
    lines = [
        "# Skin PSNR against the angle between light and flash",
        "",
        "`python benches/light_sweep.py`: the bundled capture acquired once with the "
        f"library defaults ({_setup(result)}; the ambient is k x the probe's), relit with "
        "the library defaults under the sweep's ten lights and "
        "the three validation lights; skin pixels, 8-bit sRGB. Angle: at the face centre, "
        "between the light and the flash direction found on the probe; for several lights "
        "the power-weighted mean (largest in brackets). Baseline: the flash photo times the "
        "Lambert shading ratio (true normals, true flash, no shadows, highlights or ambient).",
        "",
        "| light | set | angle (°) | baseline (dB) | before (dB) | facerelight (dB) "
        "| facerelight − before | ΔE2000 baseline | ΔE2000 before | ΔE2000 facerelight |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    earlier = {r["light"]: r["facerelight"] for r in (before or {}).get("lights", [])}
    nothing = {"psnr": math.nan, "delta_e": math.nan}
    for r in result["lights"]:
        angle = f"{r['angle_deg']:.1f}"
        if len(r["angles_deg"]) > 1:
            angle += f" ({r['max_angle_deg']:.1f})"
        b, e, f = r["baseline"], earlier.get(r["light"], nothing), r["facerelight"]
        lines.append(
            f"| {r['light']} | {r['set']} | {angle} | {b['psnr']:.1f} | {e['psnr']:.1f} | "
            f"{f['psnr']:.1f} | {f['psnr'] - e['psnr']:+.1f} | {b['delta_e']:.2f} | "
            f"{e['delta_e']:.2f} | {f['delta_e']:.2f} |"
        )
    for kind in ("sweep", "validation"):
        m = result["mean"][kind]
        b, f = m["baseline"], m["facerelight"]
        e = (before or {}).get("mean", {}).get(kind, {}).get("facerelight", nothing)
        lines.append(
            f"| **mean** | {kind} | | {b['psnr']:.1f} | {e['psnr']:.1f} | {f['psnr']:.1f} | "
            f"{f['psnr'] - e['psnr']:+.1f} | {b['delta_e']:.2f} | {e['delta_e']:.2f} | "
            f"{f['delta_e']:.2f} |"
        )
    if before is not None:
        lines += ["", f"Before: {_setup(before)}."]
    s = result["flash_self_relight"]
    lines += [
        "",
        f"Under its own flash the asset scores {s['skin']['psnr']:.1f} dB on the skin and "
        f"{s['unclipped_skin']['psnr']:.1f} dB on the skin the photo did not clip. "
        f"Acquisition {result['acquisition_seconds']:.2f} s (median of {result['runs']}), "
        f"relighting {result['relight_seconds_median']:.2f} s a frame with readback "
        f"(median; {result['adapter'].get('name', '?')}).",
        "",
    ]
    return "\n".join(lines)


# Labels of points closer than this in angle (degrees) are set in one column
# beside them, at least _LABEL_GAP_DB apart, with leader lines.
_LABEL_CLUSTER_DEG = 6.0
_LABEL_GAP_DB = 0.9


def _label_points(ax: Any, points: list[tuple[str, float, float]]) -> None:
    """Names each point: alone just above it, in a crowd in a column to its right."""
    points = sorted(points, key=lambda p: p[1])
    clusters: list[list[tuple[str, float, float]]] = []
    for p in points:
        if clusters and p[1] - clusters[-1][-1][1] < _LABEL_CLUSTER_DEG:
            clusters[-1].append(p)
        else:
            clusters.append([p])
    for cluster in clusters:
        if len(cluster) == 1:
            name, x, y = cluster[0]
            ax.annotate(
                name, (x, y), textcoords="offset points", xytext=(0, 8), ha="center", fontsize=8
            )
            continue
        cluster.sort(key=lambda p: p[2])
        ys = [p[2] for p in cluster]
        # Spread upwards from the lowest, then centre the column on the points.
        spread = [ys[0]]
        for y in ys[1:]:
            spread.append(max(y, spread[-1] + _LABEL_GAP_DB))
        shift = (np.mean(ys) - np.mean(spread)) if spread[-1] - spread[0] > ys[-1] - ys[0] else 0.0
        x_text = max(p[1] for p in cluster) + 3.0
        for (name, x, y), y_text in zip(cluster, spread):
            ax.annotate(
                name,
                (x, y),
                xytext=(x_text, y_text + shift),
                fontsize=8,
                va="center",
                arrowprops={"arrowstyle": "-", "color": "0.55", "lw": 0.6},
            )


def figure(result: dict[str, Any], path: Path, before: dict[str, Any] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(result["lights"], key=lambda r: r["angle_deg"])
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(9, 8), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    styles = {
        "baseline": ("tab:grey", "s", "Lambertian quotient baseline"),
        "facerelight": ("tab:blue", "o", "facerelight"),
    }
    x = np.array([r["angle_deg"] for r in rows])
    for who, (colour, marker, label) in styles.items():
        for ax, key in ((top, "psnr"), (bottom, "delta_e")):
            y = np.array([r[who][key] for r in rows])
            ax.plot(x, y, "-", color=colour, alpha=0.5, lw=1.2)
            for kind, fill in (("sweep", colour), ("validation", "white")):
                sel = np.array([r["set"] == kind for r in rows])
                ax.plot(
                    x[sel],
                    y[sel],
                    marker,
                    color=colour,
                    mfc=fill,
                    ms=7,
                    label=f"{label} ({kind})" if ax is top else None,
                )
    if before is not None:
        earlier = sorted(before["lights"], key=lambda r: r["angle_deg"])
        xb = np.array([r["angle_deg"] for r in earlier])
        for ax, key in ((top, "psnr"), (bottom, "delta_e")):
            yb = np.array([r["facerelight"][key] for r in earlier])
            ax.plot(
                xb,
                yb,
                "^--",
                color="tab:orange",
                alpha=0.8,
                lw=1.0,
                ms=5,
                label=f"before: {_setup(before)}" if ax is top else None,
            )
    _label_points(top, [(r["light"], r["angle_deg"], r["facerelight"]["psnr"]) for r in rows])
    top.axhline(27.0, color="tab:green", ls="--", lw=1)
    top.text(56.0, 27.15, "target 27 dB (back_rim 23 dB)", color="tab:green", fontsize=8)
    top.set_ylabel("skin PSNR (dB, 8-bit sRGB)")
    top.grid(alpha=0.3)
    top.legend(fontsize=8, loc="lower left")
    top.set_title(
        "Relit skin against the reference photographs, by the angle between light and flash\n"
        f"facerelight: {_setup(result)}\n(several lights: their power-weighted mean angle)",
        fontsize=10,
    )
    bottom.set_ylabel("mean CIEDE2000")
    bottom.set_xlabel("angle between the light and the flash at the face (degrees)")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    save_plot(fig, path)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "benches" / "results")
    p.add_argument("--figure", type=Path, default=ROOT / "docs" / "accuracy_vs_angle.png")
    p.add_argument("--runs", type=int, default=1, help="acquisitions timed (median)")
    p.add_argument("--specular-model", choices=SPECULAR_MODEL_CHOICES, default="auto")
    p.add_argument(
        "--ambient-bounds",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="k's range (default: the library's AMBIENT_BOUNDS)",
    )
    p.add_argument(
        "--shadow-map-size", type=int, default=None, help="default: the library's, for the frame"
    )
    p.add_argument(
        "--tinted-specular",
        action="store_true",
        help="the detail tints the highlights too (AcquireOptions(untinted_specular=False))",
    )
    p.add_argument(
        "--before",
        type=Path,
        default=ROOT / "benches" / "results" / "light_sweep_paper_model.json",
        help="an earlier run's light_sweep.json, drawn beside this one ('' for none)",
    )
    args = p.parse_args()
    if args.runs < 1:
        p.error("--runs: expected at least 1")
    if not SWEEP.is_dir():
        p.error(f"no sweep photographs at {SWEEP} (set FACERELIGHT_SWEEP)")
    before = None
    if str(args.before) not in ("", "."):
        before = json.loads(args.before.read_text())
    result = run(args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "light_sweep.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    (args.out / "light_sweep.md").write_text(markdown(result, before))
    figure(result, args.figure, before)
    m = result["mean"]
    print(
        f"sweep mean {m['sweep']['facerelight']['psnr']:.2f} dB (baseline "
        f"{m['sweep']['baseline']['psnr']:.2f}), validation mean "
        f"{m['validation']['facerelight']['psnr']:.2f} dB; wrote {args.out}/light_sweep.* "
        f"and {args.figure}"
    )


if __name__ == "__main__":
    main()
