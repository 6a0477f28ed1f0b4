"""When per-vertex lighting buys nothing measurable against per-pixel.

The bundled capture is acquired (library defaults) and relit with
:func:`facerelight.relight` and the library's frame defaults (cast shadows,
PCF, eyes, the room's ambient, the default float target), once with
``lighting="pixel"`` and once with ``lighting="vertex"``. Two measures:

- *vertex vs pixel*: the skin PSNR of the per-vertex frame against the
  per-pixel one (:func:`facerelight.evaluate.compare` over the capture's
  skin mask, scaled to the frame, and the pixels both frames cover);
- *against the reference*: each frame's skin PSNR against the per-pixel
  frame drawn at :data:`SUPERSAMPLE` x :data:`SUPERSAMPLE` samples a pixel
  and averaged (what the pixel would show without aliasing); the *gain* is
  how much closer per-pixel comes to it than per-vertex. Where the gain is
  within :data:`GAIN_BOUND_DB`, per-pixel buys nothing measurable.

What varies:

- how many pixels fall on a triangle: the frame's size (the capture's
  camera resized: a smaller image of the same face is the same face seen
  from further away, at the same field of view) and the mesh (the scan and
  two simplified meshes, :meth:`Mesh.simplified`); each row carries the
  planner's own figure (``rules.rs`` ``pixels_per_triangle``: the bounding
  sphere's image over half the triangles, printed in the plan's surface
  reason as "about N pixels a triangle") and the same formula computed
  here unrounded;
- the lights: 1 and 8 point lights, frontal (from the camera), from the
  side (60 degrees) and grazing (85 degrees), each set summing to the
  flash's intensity;
- the highlight: the face's fitted material, the same without specular,
  and with a sharp lobe (:func:`materials_of`): vertices sample a
  highlight narrower than a triangle badly.

Writes ``per_vertex.json`` and ``per_vertex.md`` under ``--out``.

    python benches/per_vertex.py --out benches/results
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facerelight.acquisition.pipeline import acquire_sample
from facerelight.camera import Camera
from facerelight.data import sample_capture_dir
from facerelight.environment_lights import yaw_matrix
from facerelight.evaluate import compare
from facerelight.io.asset import RelightableFace
from facerelight.io.images import read_mask
from facerelight.lights import Light, Material
from facerelight.mesh import Mesh
from facerelight.rendering.options import FrameOptions
from facerelight.rendering.relight import relight
from facerelight.rendering.renderer import Renderer

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _results import adapter_name, machine, write  # noqa: E402

# The longer side of the frames (the capture is 512x512).
SIZES = (32, 64, 128, 256, 512)
# The meshes: the scan (None) and simplified to about these many triangles.
MESHES: tuple[int | None, ...] = (None, 3000, 1150)
# Light directions: degrees about +y from the camera's direction.
DIRECTIONS = {"frontal": 0.0, "side": 60.0, "grazing": 85.0}
LIGHT_COUNTS = (1, 8)
# Eight lights spread on a cone of this half-angle about the set's direction.
SPREAD_DEG = 12.0
# The sharp highlight: GGX roughness (the fitted material is GGX) or, for
# a Phong material, its exponent.
SHARP_ROUGHNESS = 0.05
SHARP_SHININESS = 200.0
# The reference: the per-pixel frame at this many samples a pixel a side.
SUPERSAMPLE = 4
# Per-pixel's gain over per-vertex against the reference below which
# per-vertex buys nothing measurable.
GAIN_BOUND_DB = 0.5
# The bounds the rule is stated against.
PSNR_BOUNDS_DB = (40.0, 45.0, 50.0)
PLANNER_FIGURE = re.compile(r"about (\d+) pixels a triangle")


def light_set(face: RelightableFace, name: str, count: int) -> list[Light]:
    """`count` point lights at the flash's distance from the face, about the
    direction `name` (:data:`DIRECTIONS`), summing to the flash's intensity."""
    lo, hi = face.mesh.bounds
    centre = (lo + hi) / 2
    to_camera = face.camera.centre - centre
    distance = float(np.linalg.norm(to_camera))
    axis = yaw_matrix(DIRECTIONS[name]) @ (to_camera / distance)
    # Two directions across the axis, for the cone of eight.
    side = np.cross(axis, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, axis)
    out = []
    for i in range(count):
        d = axis
        if count > 1:
            a = 2 * math.pi * i / count
            s = math.sin(math.radians(SPREAD_DEG))
            d = math.cos(math.radians(SPREAD_DEG)) * axis + s * (
                math.cos(a) * side + math.sin(a) * up
            )
        out.append(Light(position=tuple(centre + distance * d), power=1.0 / count))
    return out


def planner_pixels_per_triangle(mesh: Mesh, camera: Camera) -> float:
    """rules.rs ``pixels_per_triangle`` computed here, unrounded: the mesh's
    bounding sphere (the box's centre, half its diagonal) as seen by the
    camera, at most the image, over half the triangles."""
    lo, hi = mesh.bounds
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    image = float(camera.width * camera.height)
    z = float(camera.to_camera_frame(centre[None])[0, 2])
    if z <= radius:
        covered = image
    else:
        focal = max(camera.K[0, 0], camera.K[1, 1])
        r_px = focal * radius / math.sqrt(z * z - radius * radius)
        covered = math.pi * r_px * r_px
    return min(covered, image) / max(mesh.triangle_count / 2.0, 1.0)


def planner_figure(r: Renderer, mesh: Mesh, camera: Camera) -> int:
    """The planner's printed figure: the surface reason of the plan of an
    unshadowed per-pixel frame (the reason that states it)."""
    plan = r.plan(
        mesh,
        [Light(position=tuple(camera.centre))],
        None,
        FrameOptions(shadows=False, shading="auto", lighting="pixel"),
        camera=camera,
    )
    for name, _, why in plan["passes"]:
        if name == "surface":
            m = PLANNER_FIGURE.search(why)
            if m:
                return int(m.group(1))
    raise RuntimeError(f"no pixels-a-triangle figure in the plan: {plan['explain']}")


def resized_mask(mask: NDArray[np.bool_], size: tuple[int, int]) -> NDArray[np.bool_]:
    """`mask` at `size` (W, H), nearest pixel centre (as Camera.resized maps them)."""
    h, w = mask.shape
    ys = np.minimum(((np.arange(size[1]) + 0.5) * h / size[1]).astype(int), h - 1)
    xs = np.minimum(((np.arange(size[0]) + 0.5) * w / size[0]).astype(int), w - 1)
    return mask[np.ix_(ys, xs)]


def _downsampled(image: NDArray[np.float32], factor: int) -> NDArray[np.float32]:
    """`image` averaged over `factor` x `factor` blocks (linear light)."""
    h, w = image.shape[0] // factor, image.shape[1] // factor
    blocks = image[: h * factor, : w * factor].reshape(h, factor, w, factor, -1)
    return np.asarray(blocks.mean(axis=(1, 3)), dtype=np.float32)


def materials_of(fitted: Material) -> dict[str, Material]:
    """The fitted material, the same without its specular lobe, and with a
    sharp one (:data:`SHARP_ROUGHNESS` for GGX, :data:`SHARP_SHININESS`
    for Phong)."""
    sharp = (
        replace(fitted, roughness=min(fitted.roughness, SHARP_ROUGHNESS))
        if fitted.specular_model == "ggx"
        else replace(fitted, shininess=max(fitted.shininess, SHARP_SHININESS))
    )
    return {"matte": replace(fitted, specular=(0.0, 0.0, 0.0)), "fitted": fitted, "sharp": sharp}


def lobe(material: Material) -> str:
    if material.specular == (0.0, 0.0, 0.0):
        return "no specular"
    if material.specular_model == "ggx":
        return f"GGX roughness {material.roughness:.3f}"
    return f"Phong shininess {material.shininess:.1f}"


def run(sizes: tuple[int, ...], supersample: int, say: Any) -> dict[str, Any]:
    measured_on = machine()
    say("acquiring the sample capture")
    acquired = acquire_sample().face
    skin = read_mask(sample_capture_dir() / "skin_mask.png")
    materials = materials_of(acquired.material)
    rows: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    w0, h0 = acquired.camera.size
    for triangles in MESHES:
        mesh = acquired.mesh if triangles is None else acquired.mesh.simplified(triangles)
        base = replace(acquired, mesh=mesh)
        for side in sizes:
            scale = side / max(w0, h0)
            size = (max(1, round(w0 * scale)), max(1, round(h0 * scale)))
            camera = acquired.camera.resized(*size)
            r = Renderer(size=size)
            big = (size[0] * supersample, size[1] * supersample)
            # The reference: the same frame per pixel at supersample^2 samples
            # a pixel, with the same shadow maps' resolution.
            rr = Renderer(size=big, shadow_map_size=r.shadow_map_size)
            big_camera = acquired.camera.resized(*big)
            mask = resized_mask(skin, size)
            figure = planner_figure(r, mesh, camera)
            exact = planner_pixels_per_triangle(mesh, camera)
            for material_name, material in materials.items():
                face = replace(base, material=material)
                for direction in DIRECTIONS:
                    for count in LIGHT_COUNTS:
                        lights = light_set(face, direction, count)
                        pixel = relight(face, lights, camera=camera, renderer=r, lighting="pixel")
                        vertex = relight(face, lights, camera=camera, renderer=r, lighting="vertex")
                        ref = _downsampled(
                            relight(face, lights, camera=big_camera, renderer=rr), supersample
                        )
                        both = (pixel[..., 3] > 0.5) & (vertex[..., 3] > 0.5) & mask
                        inner = both & (ref[..., 3] > 0.999)  # pixels wholly on the face
                        direct = compare(vertex[..., :3], pixel[..., :3], both)
                        p_ref = compare(pixel[..., :3], ref[..., :3], inner)["psnr"]
                        v_ref = compare(vertex[..., :3], ref[..., :3], inner)["psnr"]
                        rows.append(
                            {
                                "triangles": mesh.triangle_count,
                                "size": list(size),
                                "pixels_per_triangle": exact,
                                "planner_pixels_per_triangle": figure,
                                "material": material_name,
                                "lobe": lobe(material),
                                "lights": direction,
                                "light_count": count,
                                "skin_psnr_db": direct["psnr"],
                                "skin_delta_e": direct["delta_e"],
                                "skin_pixels": direct["pixels"],
                                "pixel_vs_reference_db": p_ref,
                                "vertex_vs_reference_db": v_ref,
                                "per_pixel_gain_db": p_ref - v_ref,
                            }
                        )
                        say(
                            f"  {mesh.triangle_count:>6} tris {size[0]:>4}px "
                            f"{exact:7.2f} px/tri {material_name:<6} {direction:<7} "
                            f"{count}L: {direct['psnr']:6.2f} dB; against the reference "
                            f"pixel {p_ref:6.2f}, vertex {v_ref:6.2f} dB"
                        )
    return {
        "machine": machine(adapter_name())
        | {"load_average_1min_start": measured_on["load_average_1min"]},
        "sizes": list(sizes),
        "supersample": supersample,
        "meshes": [m or acquired.mesh.triangle_count for m in MESHES],
        "directions_deg": DIRECTIONS,
        "spread_deg": SPREAD_DEG,
        "lobes": {name: lobe(m) for name, m in materials.items()},
        "options": "the library's defaults (FrameOptions()), lighting pixel / vertex",
        "rows": rows,
        "rules": rules(rows),
        "gain_rules": gain_rules(rows),
        "seconds": time.perf_counter() - t_start,
    }


def _largest_x(rows: list[dict[str, Any]], ok: Any) -> float | None:
    """The largest pixels-a-triangle X such that every row at or below X is `ok`."""
    best = None
    for x in sorted({r["pixels_per_triangle"] for r in rows}):
        if all(ok(r) for r in rows if r["pixels_per_triangle"] <= x):
            best = x
        else:
            break
    return best


def _case(r: dict[str, Any]) -> dict[str, Any]:
    keys = ("pixels_per_triangle", "triangles", "size", "lights", "light_count")
    return {k: r[k] for k in keys}


def rules(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each material and each PSNR bound on per-vertex against
    per-pixel: the largest pixels-a-triangle X such that every row at or
    below X meets the bound (the rule "per-vertex when pixels per triangle
    <= X"), the worst PSNR at or below X and the worst case measured."""
    out = []
    for material in sorted({r["material"] for r in rows}):
        mine = [r for r in rows if r["material"] == material]
        worst = min(mine, key=lambda r: r["skin_psnr_db"])
        for bound in PSNR_BOUNDS_DB:
            x = _largest_x(mine, lambda r, b=bound: r["skin_psnr_db"] >= b)
            within = [
                r["skin_psnr_db"] for r in mine if x is not None and r["pixels_per_triangle"] <= x
            ]
            out.append(
                {
                    "material": material,
                    "bound_db": bound,
                    "max_pixels_per_triangle": x,
                    "worst_db_within": min(within, default=None),
                    "worst_case": _case(worst) | {"skin_psnr_db": worst["skin_psnr_db"]},
                }
            )
    return out


def gain_rules(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each material: the largest pixels-a-triangle X at or below which
    per-pixel lighting is never more than :data:`GAIN_BOUND_DB` closer to
    the supersampled reference than per-vertex (per-vertex buys nothing
    measurable), and the largest gain measured there."""
    out = []
    for material in sorted({r["material"] for r in rows}):
        mine = [r for r in rows if r["material"] == material]
        x = _largest_x(mine, lambda r: r["per_pixel_gain_db"] <= GAIN_BOUND_DB)
        within = [r for r in mine if x is not None and r["pixels_per_triangle"] <= x]
        out.append(
            {
                "material": material,
                "bound_db": GAIN_BOUND_DB,
                "max_pixels_per_triangle": x,
                "largest_gain_within_db": max(
                    (r["per_pixel_gain_db"] for r in within), default=None
                ),
                "worst_vertex_vs_pixel_within_db": min(
                    (r["skin_psnr_db"] for r in within), default=None
                ),
            }
        )
    return out


def markdown(data: dict[str, Any]) -> str:
    m = data["machine"]
    turned = ", ".join(f"{k} {v:g}°" for k, v in data["directions_deg"].items())
    lobes = "; ".join(f"{k}: {v}" for k, v in data["lobes"].items())
    lines = [
        "# Per-vertex against per-pixel lighting, by pixels a triangle",
        "",
        f"`python benches/per_vertex.py` on {m['adapter']}, commit {m['commit']}, "
        f"{m['date']}. The acquired sample relit with `relight()` and the library's frame "
        "defaults (shadows, PCF, eyes, the room's ambient, the default target); lights: 1 or 8 "
        f"point lights about the camera's direction turned by {turned} (the eight on a "
        f"{data['spread_deg']:g}° cone), each set the flash's intensity; materials ({lobes}). "
        "Sizes: the capture's camera resized (a smaller image is the face seen from further "
        "away); meshes: the scan and two simplified ones. Pixels a triangle: the planner's "
        "figure (`pixels_per_triangle` of rules.rs, unrounded; the plan prints it rounded, in "
        "brackets). PSNR over the capture's skin mask (sRGB values, peak 1). *vertex vs pixel*: "
        '`lighting="vertex"` against `lighting="pixel"`. *against the reference*: each '
        f"against the per-pixel frame drawn at {data['supersample']}x{data['supersample']} "
        "samples a pixel and averaged (over the skin pixels wholly on the face); *gain*: how "
        "much closer per-pixel is to it than per-vertex.",
        "",
        "## Per-vertex against per-pixel: the rule per bound",
        "",
        "| material | bound | per-vertex when pixels a triangle ≤ | worst there | worst case |",
        "|---|---|---|---|---|",
    ]
    for rule in data["rules"]:
        x, worst, case = (
            rule["max_pixels_per_triangle"],
            rule["worst_db_within"],
            rule["worst_case"],
        )
        lines.append(
            f"| {rule['material']} | {rule['bound_db']:g} dB | "
            f"{'none measured' if x is None else f'{x:.2f}'} | "
            f"{'–' if worst is None else f'{worst:.2f} dB'} | "
            f"{case['skin_psnr_db']:.2f} dB ({case['triangles']} triangles at "
            f"{case['size'][0]}², {case['pixels_per_triangle']:.2f} px/tri, "
            f"{case['light_count']} {case['lights']}) |"
        )
    lines += [
        "",
        f"## Per-pixel's gain against the reference (≤ {GAIN_BOUND_DB:g} dB: nothing measurable)",
        "",
        "| material | per-vertex when pixels a triangle ≤ | largest gain there | "
        "worst vertex vs pixel there |",
        "|---|---|---|---|",
    ]
    for rule in data["gain_rules"]:
        x, gain = rule["max_pixels_per_triangle"], rule["largest_gain_within_db"]
        direct = rule["worst_vertex_vs_pixel_within_db"]
        lines.append(
            f"| {rule['material']} | {'none measured' if x is None else f'{x:.2f}'} | "
            f"{'–' if gain is None else f'{gain:.2f} dB'} | "
            f"{'–' if direct is None else f'{direct:.2f} dB'} |"
        )
    sizes = sorted({r["size"][0] for r in data["rows"]})
    lines += [
        "",
        "## Worst vertex vs pixel over the light sets, by mesh and frame size",
        "",
        "| material | triangles | " + " | ".join(f"{w}² (px/tri)" for w in sizes) + " |",
        "|---|---|" + "---|" * len(sizes),
    ]
    for material in sorted({r["material"] for r in data["rows"]}):
        for tris in sorted({r["triangles"] for r in data["rows"]}, reverse=True):
            cells = []
            for w in sizes:
                mine = [
                    r
                    for r in data["rows"]
                    if r["material"] == material and r["triangles"] == tris and r["size"][0] == w
                ]
                worst = min(r["skin_psnr_db"] for r in mine)
                cells.append(f"{worst:.1f} dB ({mine[0]['pixels_per_triangle']:.2f})")
            lines.append(f"| {material} | {tris} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Every case",
        "",
        "| triangles | size | pixels a triangle | material | lights | vertex vs pixel | "
        "pixel vs reference | vertex vs reference | gain |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(
        data["rows"],
        key=lambda r: (r["material"], r["pixels_per_triangle"], r["lights"], r["light_count"]),
    ):
        lines.append(
            f"| {r['triangles']} | {r['size'][0]}×{r['size'][1]} | "
            f"{r['pixels_per_triangle']:.2f} ({r['planner_pixels_per_triangle']}) | "
            f"{r['material']} | {r['light_count']} {r['lights']} | "
            f"{r['skin_psnr_db']:.2f} dB | {r['pixel_vs_reference_db']:.2f} dB | "
            f"{r['vertex_vs_reference_db']:.2f} dB | {r['per_pixel_gain_db']:+.2f} dB |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--sizes",
        type=lambda s: tuple(int(v) for v in s.split(",")),
        default=SIZES,
        help="longer sides of the frames, comma-separated (default 32,64,128,256,512)",
    )
    p.add_argument(
        "--supersample",
        type=int,
        default=SUPERSAMPLE,
        help=f"the reference's samples a pixel a side (default {SUPERSAMPLE})",
    )
    p.add_argument("--out", type=Path, help="folder for per_vertex.json / .md")
    args = p.parse_args(argv)
    if not args.sizes or min(args.sizes) < 8 or args.supersample < 1:
        p.error("--sizes: sides of 8 pixels or more; --supersample: 1 or more")

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    data = run(args.sizes, args.supersample, say)
    text = markdown(data)
    if args.out:
        path = write("per_vertex", data, text, args.out)
        say(f"wrote {path} and {path.with_suffix('.md')}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
