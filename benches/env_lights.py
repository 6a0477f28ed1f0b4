"""Relighting under HDR environments: what each light, the spherical-harmonic
ambient and the shadows buy, and what they cost.

The bundled capture is acquired once with the library defaults and relit,
with the library defaults (float target, per-pixel lighting, eye
highlights, ambient occlusion on the harmonics), under each environment of
``shared/data/envs`` as ``facerelight.extract_env`` turns it into N
directional lights (N = 1, 2, 4, 8) with the harmonics of the rest (SH on)
or the lights alone (SH off), cast shadows on or off. Three more rows per
map: ``auto`` (``choose_env_lights``: the count it picks and its frame),
8 lights with the harmonics unoccluded (what the occlusion buys), and the
dense frame (the whole map as 64 shadowed lights in 8 passes, the
reference ``auto`` predicts against). Each image is scored against the face
photographed under the environment alone (``shared/data/james_flash/env/``)
on the painted skin mask: skin PSNR on 8-bit sRGB values and mean CIEDE2000
(``facerelight.evaluate.evaluate_images``, as ``light_sweep.py`` scores).

ms/frame is the median of a few relights on one renderer (lavapipe here: a
shared machine's times are noisy; compare rows of one run). Costs measured
in the same run: the 8-light environment frame against a frame of 8
shadowed point lights, and a turntable (the map turned a step a frame,
``EnvLighting.rotated`` of one extraction) against 8 moving shadowed point
lights; extraction of the map and of a 2048 x 1024 copy.

Nothing here is tuned to these maps.

Writes ``env_lights.json`` and ``env_lights.md`` under ``--out`` and the
figures ``docs/env_tradeoff.png`` and ``docs/env_faces.png``
(``benches/figures.py`` draws the first again from the stored JSON and
renders the second anew through :func:`face_images`).

    nice -n 10 python benches/env_lights.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from facerelight.acquisition.pipeline import AcquireOptions, acquire_sample
from facerelight.data import sample_capture_dir
from facerelight.environment_lights import DENSE_LIGHTS, extract_env, read_env
from facerelight.evaluate import evaluate_images
from facerelight.io.images import read_linear, read_mask, write_png
from facerelight.lights import Light
from facerelight.rendering.env_choice import choose_env_lights
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import Renderer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figure import render_source, save_plot, write_with_source  # noqa: E402
from _results import RESULTS, machine, write  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The project's shared data, beside the checkout (or where
# FACERELIGHT_SHARED_DATA points).
SHARED = Path(os.environ.get("FACERELIGHT_SHARED_DATA", ROOT.parent / "shared" / "data"))
ENVS = ("studio", "sunset_sky", "overcast")
COUNTS = (1, 2, 4, 8)
TIMED_FRAMES = 5
TURNTABLE_STEPS = 24
# The issue's Lambertian floor (the flash photo times the Lambert irradiance
# from the map over the flash's, true normals), for context.
LAMBERT_FLOOR_DB = {"studio": 26.1, "sunset_sky": 23.7, "overcast": 26.0}


def _ms(f: Any, runs: int = TIMED_FRAMES) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _score(img: Any, ref: Any, skin: Any) -> dict[str, float]:
    s = evaluate_images(img[..., :3], ref, skin, img[..., 3] > 0.5)["skin"]
    return {"psnr": float(s["psnr"]), "delta_e": float(s["delta_e"])}


def auto_frame(face: Any, chosen: Any, renderer: Renderer) -> Any:
    """The frame of `face` under the lighting ``choose_env_lights`` chose."""
    return relight(face, chosen.lights, ambient=chosen.ambient, renderer=renderer)


def dense_frame(face: Any, env: Any, renderer: Renderer) -> Any:
    """The frame of `face` under `env` as 64 shadowed lights (the reference
    ``auto`` predicts against)."""
    return relight(face, env=env, env_lights=DENSE_LIGHTS, renderer=renderer)


def face_images(face: Any, renderer: Renderer) -> dict[str, dict[str, Any]]:
    """Per map, the photograph and the auto and dense frames of `face`:
    what ``docs/env_faces.png`` shows, rendered as :func:`run` renders them."""
    images = {}
    for name in ENVS:
        env = read_env(SHARED / "envs" / f"{name}.exr")
        ref = read_linear(SHARED / "james_flash" / "env" / f"{name}.png", "reference")
        chosen = choose_env_lights(face, env).lighting
        images[name] = {
            "reference": ref,
            "auto": auto_frame(face, chosen, renderer),
            "dense": dense_frame(face, env, renderer),
        }
    return images


def run() -> dict[str, Any]:
    measured_on = machine()  # before the figures below are written
    face = acquire_sample().face
    # The paper's detail, which also tints the highlights: what leaving them
    # untinted contributes.
    tinted = acquire_sample(AcquireOptions(untinted_specular=False)).face
    cam = face.camera
    skin = read_mask(sample_capture_dir() / "skin_mask.png")
    renderer = Renderer(size=cam.size, target="rgba16f")
    rows: list[dict[str, Any]] = []
    extraction: dict[str, dict[str, float]] = {}
    images: dict[str, dict[str, Any]] = {}
    for name in ENVS:
        env = read_env(SHARED / "envs" / f"{name}.exr")
        big = np.ascontiguousarray(np.repeat(np.repeat(env, 4, axis=0), 4, axis=1))
        extraction[name] = {
            "ms_map": _ms(lambda env=env: extract_env(env, 8)),
            "ms_2048x1024": _ms(lambda big=big: extract_env(big, 8)),
            "map_size": f"{env.shape[1]} x {env.shape[0]}",
        }
        ref = read_linear(SHARED / "james_flash" / "env" / f"{name}.png", "reference")
        images[name] = {"reference": ref}

        def add(
            kind: str,
            n: int,
            lights: int,
            sh: bool,
            shadows: bool,
            frame: Any,
            name: str = name,
            ref: Any = ref,
        ) -> None:
            img = frame()
            rows.append(
                {
                    "env": name,
                    "kind": kind,
                    "asked": n,
                    "lights": lights,
                    "sh": sh,
                    "shadows": shadows,
                    **_score(img, ref, skin),
                    "ms_per_frame": _ms(frame),
                }
            )
            print(name, kind, n, sh, shadows, f"{rows[-1]['psnr']:.2f} dB", file=sys.stderr)

        for n in COUNTS:
            out = extract_env(env, n)
            for sh in (True, False):
                for shadows in (True, False):

                    def frame(out: Any = out, sh: bool = sh, shadows: bool = shadows) -> Any:
                        ambient = out.ambient if sh else None
                        return relight(
                            face, out.lights, ambient=ambient, renderer=renderer, shadows=shadows
                        )

                    add("grid", n, len(out.lights), sh, shadows, frame)
        eight = extract_env(env, 8)
        add(
            "no occlusion",
            8,
            len(eight.lights),
            True,
            True,
            lambda eight=eight: relight(
                face,
                eight.lights,
                ambient=eight.ambient,
                renderer=renderer,
                ambient_occlusion=False,
            ),
        )
        t0 = time.perf_counter()
        choice = choose_env_lights(face, env)
        choice_ms = (time.perf_counter() - t0) * 1e3
        chosen = choice.lighting
        add(
            "auto",
            choice.count,
            len(chosen.lights),
            True,
            True,
            lambda chosen=chosen: relight(
                face, chosen.lights, ambient=chosen.ambient, renderer=renderer
            ),
        )
        rows[-1]["choice_ms"] = choice_ms
        rows[-1]["predicted_db"] = {str(k): v for k, v in choice.predicted_db.items()}
        # Variants of a frame: soft shadows, and auto's lights on the face
        # whose detail also tints the highlights.
        for kind, asked, lit, on, extra in (
            ("auto, soft shadows", choice.count, chosen, face, {"soft_shadows": True}),
            ("8, soft shadows", 8, eight, face, {"soft_shadows": True}),
            ("auto, tinted", choice.count, chosen, tinted, {}),
        ):
            add(
                kind,
                asked,
                len(lit.lights),
                True,
                True,
                lambda lit=lit, on=on, extra=extra: relight(
                    on, lit.lights, ambient=lit.ambient, renderer=renderer, **extra
                ),
            )
        images[name]["auto"] = auto_frame(face, chosen, renderer)
        add(
            "dense",
            DENSE_LIGHTS,
            DENSE_LIGHTS,
            True,
            True,
            lambda env=env: dense_frame(face, env, renderer),
        )
        images[name]["dense"] = dense_frame(face, env, renderer)
    costs = _costs(face, read_env(SHARED / "envs" / "overcast.exr"))
    tradeoff_figure(rows, ROOT / "docs" / "env_tradeoff.png")
    faces_figure(images, ROOT / "docs" / "env_faces.png", renderer.adapter)
    return {"machine": measured_on, "rows": rows, "extraction": extraction, "costs": costs}


def _point_lights(face: Any, k: float) -> list[Light]:
    """8 shadowed point lights on a ring about the face, turned by k turns."""
    centre = face.mesh.positions.mean(axis=0).astype(float)
    distance = float(np.linalg.norm(face.camera.centre - centre))
    lights = []
    for i in range(8):
        a = 2 * np.pi * (k + i / 8)
        p = centre + distance * np.array([np.sin(a), 0.3, np.cos(a)])
        lights.append(Light(position=(float(p[0]), float(p[1]), float(p[2])), power=0.125))
    return lights


def _costs(face: Any, env: Any) -> dict[str, float]:
    """The 8-light environment frame against 8 shadowed point lights, both
    still and both turning, interleaved so that load drifts hit both; one
    renderer each, so that a still frame keeps its shadow maps. The still
    frames are drawn whole (the cost of the frame, and the library's default)
    and, as a live view draws them (reuse_lights), with their lights kept
    from the frame before (plan::reuse), where what is left is the
    ambient's own cost."""
    lit = extract_env(env, 8)
    still_points = _point_lights(face, 0.0)
    r = {k: Renderer(size=face.camera.size, target="rgba16f") for k in range(7)}
    whole = {"reuse_lights": False}
    kept = {"reuse_lights": True}
    frames = {
        "env_still": lambda k: relight(
            face, lit.lights, ambient=lit.ambient, renderer=r[0], **whole
        ),
        "points_still": lambda k: relight(face, still_points, ambient=None, renderer=r[1], **whole),
        "env_still_soft": lambda k: relight(
            face, lit.lights, ambient=lit.ambient, renderer=r[6], soft_shadows=True, **whole
        ),
        "env_still_kept": lambda k: relight(
            face, lit.lights, ambient=lit.ambient, renderer=r[4], **kept
        ),
        "points_still_kept": lambda k: relight(
            face, still_points, ambient=None, renderer=r[5], **kept
        ),
        # The turntable: one extraction turned a step a frame (shadow maps redrawn).
        "env_turning": lambda k: (
            lambda t: relight(face, t.lights, ambient=t.ambient, renderer=r[2])
        )(lit.rotated(360.0 * k / TURNTABLE_STEPS)),
        "points_moving": lambda k: relight(
            face, _point_lights(face, k / TURNTABLE_STEPS), ambient=None, renderer=r[3]
        ),
    }
    for f in frames.values():
        f(0)
    times: dict[str, list[float]] = {name: [] for name in frames}
    for k in range(TURNTABLE_STEPS):
        for name, f in frames.items():
            t0 = time.perf_counter()
            f(k + 1)
            times[name].append((time.perf_counter() - t0) * 1e3)
    out = {f"{name}_ms": statistics.median(t) for name, t in times.items()}
    out["env_over_points_still"] = out["env_still_ms"] / out["points_still_ms"]
    out["env_soft_over_points_still"] = out["env_still_soft_ms"] / out["points_still_ms"]
    out["env_over_points_still_kept"] = out["env_still_kept_ms"] / out["points_still_kept_ms"]
    out["turntable_rate_over_moving_points"] = out["points_moving_ms"] / out["env_turning_ms"]
    return out


def tradeoff_figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Skin PSNR against ms per frame, per map, from a run's rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ENVS), figsize=(13, 4.2), sharey=True)
    styles = {
        (True, True): ("SH + shadows", "o-", "C0"),
        (True, False): ("SH, no shadows", "s--", "C1"),
        (False, True): ("lights alone, shadows", "^-", "C2"),
        (False, False): ("lights alone, no shadows", "v--", "C3"),
    }
    for ax, name in zip(axes, ENVS):
        grid = [r for r in rows if r["env"] == name and r["kind"] == "grid"]
        for (sh, shadows), (label, style, colour) in styles.items():
            pts = [r for r in grid if r["sh"] == sh and r["shadows"] == shadows]
            ax.plot(
                [r["ms_per_frame"] for r in pts],
                [r["psnr"] for r in pts],
                style,
                color=colour,
                label=label,
            )
            for r in pts:
                ax.annotate(str(r["lights"]), (r["ms_per_frame"], r["psnr"]), fontsize=7)
        for kind, marker, colour in (("auto", "*", "k"), ("dense", "D", "C4")):
            r = next(r for r in rows if r["env"] == name and r["kind"] == kind)
            ax.plot(
                r["ms_per_frame"],
                r["psnr"],
                marker,
                color=colour,
                markersize=11,
                label=f"{kind} ({r['lights']} lights)" if name == ENVS[0] else None,
            )
            ax.annotate(f" {kind}: {r['lights']}", (r["ms_per_frame"], r["psnr"]), fontsize=8)
        ax.axhline(LAMBERT_FLOOR_DB[name], color="grey", lw=0.8, ls=":")
        ax.set_title(name)
        ax.set_xlabel("ms / frame (lavapipe, 512 x 512)")
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("skin PSNR against the photograph (dB)")
    axes[0].set_ylim(bottom=5)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Environment lighting: lights x SH ambient x shadows (numbers: lights drawn)")
    fig.tight_layout()
    save_plot(fig, path)
    plt.close(fig)


def faces_figure(images: dict[str, dict[str, Any]], path: Path, adapter: dict[str, Any]) -> None:
    """The faces, a row per map: reference, auto, dense (`adapter`: the
    renderer's, named in the PNG's ``Source``)."""
    tiles = []
    for name in ENVS:
        row = [images[name][k][..., :3] for k in ("reference", "auto", "dense")]
        tiles.append(np.concatenate(row, axis=1))
    sheet = np.concatenate(tiles, axis=0).astype(np.float32)
    alpha = np.ones(sheet.shape[:2] + (1,), np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "faces.png"
        write_png(png, np.concatenate([sheet, alpha], axis=2))
        write_with_source(path, png.read_bytes(), render_source(adapter))


def markdown(data: dict[str, Any]) -> str:
    m = data["machine"]
    rows = data["rows"]
    lines = [
        "# Relighting under HDR environments: lights, SH ambient, shadows",
        "",
        f"Made by `benches/env_lights.py` at {m['commit']} on {m['date']} "
        f"(load {m['load_average_1min']:.1f}, {m['cpus']} CPUs, lavapipe, 512 x 512). The "
        "sample capture acquired with the library defaults, relit with the defaults under "
        "N lights extracted from each map, with the spherical-harmonic ambient of the rest "
        "(SH, weighted by the ambient occlusion) or the lights alone, cast shadows on or "
        "off; skin PSNR and mean CIEDE2000 against the face photographed under the map "
        "alone. A map gives fewer lights than asked where its radiance above the mean "
        "gathers into fewer 30-degree clusters. `auto`: the count `choose_env_lights` "
        "picks (its own time is the choice column). `no occlusion`: 8 lights + SH, the "
        "harmonics unoccluded. `soft shadows`: the lights' shadows softened by their "
        "clusters' size (`soft_shadows=True`). `auto, tinted`: auto's lights on the face "
        "acquired with the paper's detail, which also tints the highlights. `dense`: the "
        "whole map as 64 shadowed lights in 8 passes.",
        "",
        "| environment | frame | lights | SH | shadows | skin PSNR (dB) | ΔE2000 | ms/frame "
        "| choice (ms) |",
        "|---|---|---:|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        frame = "N = " + str(r["asked"]) if r["kind"] == "grid" else r["kind"]
        lines.append(
            f"| {r['env']} | {frame} | {r['lights']} | {'on' if r['sh'] else 'off'} | "
            f"{'on' if r['shadows'] else 'off'} | {r['psnr']:.2f} | {r['delta_e']:.2f} | "
            f"{r['ms_per_frame']:.0f} | "
            + (f"{r['choice_ms']:.0f}" if "choice_ms" in r else "")
            + " |"
        )
    lines += ["", "Headline (library defaults):", ""]
    lines += [
        "| environment | Lambertian floor (dB) | auto: lights | auto (dB) "
        "| auto, soft shadows (dB) | auto, highlights tinted (dB) | 8 lights (dB) "
        "| dense, 64 lights (dB) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in ENVS:

        def pick(kind: str, n: int | None = None, name: str = name) -> dict[str, Any]:
            return next(
                r
                for r in rows
                if r["env"] == name
                and r["kind"] == kind
                and (n is None or (r["asked"] == n and r["sh"] and r["shadows"]))
            )

        a, e, d = pick("auto"), pick("grid", 8), pick("dense")
        t, soft = pick("auto, tinted"), pick("auto, soft shadows")
        lines.append(
            f"| {name} | {LAMBERT_FLOOR_DB[name]:.1f} | {a['lights']} | {a['psnr']:.2f} | "
            f"{soft['psnr']:.2f} | {t['psnr']:.2f} | {e['psnr']:.2f} | {d['psnr']:.2f} |"
        )
    lines += [
        "",
        "Extraction (median of 5, through `extract_env`, up to 8 lights):",
        "",
        "| environment | the map (ms) | 2048 x 1024 copy (ms) |",
        "|---|---:|---:|",
    ]
    for name, e in data["extraction"].items():
        lines.append(f"| {name} ({e['map_size']}) | {e['ms_map']:.1f} | {e['ms_2048x1024']:.1f} |")
    c = data["costs"]
    lines += [
        "",
        f"Costs, interleaved, medians of {TURNTABLE_STEPS} frames (overcast, 8 lights, "
        "float32 readback):",
        "",
        "| frame | ms |",
        "|---|---:|",
        f"| 8 environment lights + SH, still, drawn whole | {c['env_still_ms']:.1f} |",
        f"| 8 shadowed point lights, still, drawn whole | {c['points_still_ms']:.1f} |",
        f"| 8 environment lights + SH, still, soft shadows, drawn whole "
        f"| {c['env_still_soft_ms']:.1f} |",
        f"| 8 environment lights + SH, still, lights kept | {c['env_still_kept_ms']:.1f} |",
        f"| 8 shadowed point lights, still, lights kept | {c['points_still_kept_ms']:.1f} |",
        f"| turntable: 8 environment lights + SH, turned each frame | {c['env_turning_ms']:.1f} |",
        f"| 8 shadowed point lights moving each frame | {c['points_moving_ms']:.1f} |",
        "",
        f"The environment frame costs {c['env_over_points_still']:.2f} times the point-light "
        "frame drawn whole (target <= 1.3), "
        f"{c['env_soft_over_points_still']:.2f} times with soft shadows (their taps lie "
        "further apart in the shadow maps, which costs lavapipe its texture cache), "
        f"{c['env_over_points_still_kept']:.2f} times with the lights kept (the harmonics "
        "and the occlusion are then most of what is drawn); the turntable runs at "
        f"{c['turntable_rate_over_moving_points']:.2f} times the frame rate of the moving "
        "point lights (target >= 0.9).",
    ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args()
    data = run()
    write("env_lights", data, markdown(data), args.out)
    print(markdown(data))


if __name__ == "__main__":
    main()
