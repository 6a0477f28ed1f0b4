"""Cost against accuracy, knob by knob, on the bundled capture.

Each knob a user turns is swept alone from a baseline (the library's
defaults: the 12,228-triangle scan, a float target, per-pixel lighting,
2048² shadow maps (the default for 512² frames) with a 3x3 PCF, a 1°
reflectance map, the skin model chosen per capture (``auto``) with the
ambient within [0.8, 1.25] of the probe's, the fit run to 2000 iterations /
tolerance 1e-6, the detail texture against the fitted model's render), and
in the combinations that matter. Every point is scored
against the three validation photographs of the capture (skin PSNR and mean
CIEDE2000) and costed:

- ms per frame: median frame time (submission to GPU completion, no
  readback) at the photo's 512x512, under the capture's two-light
  validation set, lights moving a little every frame (every shadow map
  redrawn: interactive relighting) and, in a second column, static (shadow
  maps kept). All render points are timed in interleaved blocks, so a slow
  spell of a shared machine falls on every point alike; the ratio to the
  baseline is the number to read;
- acquisition seconds: median of ``Acquisition.timings["total"]`` over
  ``--acq-runs`` rounds, the acquisition points interleaved round by round;
- memory of acquisition, from a fresh subprocess per acquisition point
  (Linux): the process's resident peak (VmHWM, reset just before) during one
  acquisition, imports and the warm Vulkan driver included; its growth over
  the resident size just before; and the ``tracemalloc`` peak of a second
  acquisition (Python-side and numpy allocations only).

Render-side points reuse one (baseline) acquisition; acquisition points are
rendered with the baseline render settings. From the two Pareto fronts
(ms/frame against mean skin PSNR over the render points, acquisition seconds
against mean skin PSNR over the acquisition points) three presets are
picked, ``fast``, ``balanced`` and ``accurate``, then measured as whole
configurations.

Writes ``tradeoff.csv`` and ``tradeoff.md`` under ``--out`` and the figure
``--figure`` (``docs/pareto.png``; ``benches/figures.py`` draws it again from
the stored ``tradeoff.csv``).

    python benches/tradeoff.py --frames 40 --out benches/results
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

import facerelight as fr
from facerelight.acquisition.pipeline import AcquireOptions, Acquisition, acquire_sample
from facerelight.data import sample_capture_dir, sample_face_dir
from facerelight.evaluate import evaluate_images
from facerelight.io.asset import RelightableFace
from facerelight.io.images import read_linear, read_mask
from facerelight.lights import Light, load_lights
from facerelight.rendering.relight import eye_centres, in_face_units, relight

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figure import save_plot  # noqa: E402

CAP = sample_capture_dir()
FACE = sample_face_dir()
VALIDATION_LIGHTS = ("side30", "below20", "two_lights")
# The light set frames are timed under: the heaviest of the three (2 shadowed lights).
TIMING_LIGHTS = "two_lights"
# Lights move this far (mm) between frames in the "moving" timing: enough
# for every shadow map to be redrawn, too little to change the image's cost.
MOVE_MM = 5.0
# The render meshes: the paper's "simple" model has 1,143 triangles (Fig. 13);
# "mid" is about half the scan; "large" the scan subdivided once.
MESHES = ("simple", "mid", "scanner", "large")
SIMPLIFIED_TRIANGLES = {"simple": 1150, "mid": 6000}
# Frames thrown away after switching to another point or light mode, per
# block (the first static frame after moving ones redraws its shadow maps).
WARMUP_FRAMES = 1
# Preset rules, on each Pareto front: "accurate" is the most accurate point,
# "balanced" the cheapest within BALANCED_DB of it, "fast" the cheapest
# within FAST_DB of it.
BALANCED_DB = 0.25
FAST_DB = 1.0
# Costs within this fraction of the cheapest candidate's count as a tie (the
# machine's noise), broken by accuracy.
COST_TIE = 0.10
KIB = 1024.0
MIB = 1024.0 * 1024.0


# ---------------------------------------------------------------- knobs


@dataclass(frozen=True)
class RenderKnobs:
    mesh: str = "scanner"  # one of MESHES
    target: str = "rgba16f"
    lighting: str = "pixel"
    shadows: bool = True
    shadow_map_size: int = 2048
    pcf_radius: int = 1
    shadow_caster_error: float = 1.0
    detail_format: str = "rgba16f"
    # 8-bit targets only: the paper's doubling passes (the fewest that cover
    # the brightest pixel), instead of none (light x detail clamps once).
    paper_doubling: bool = False


BASE_R = RenderKnobs()
# The acquisition knobs are AcquireOptions itself: the sweep varies some of
# its fields and keeps the library's defaults for the rest.
BASE_A = AcquireOptions()

RENDER_POINTS: list[RenderKnobs] = [
    BASE_R,
    # each knob alone
    replace(BASE_R, mesh="simple"),
    replace(BASE_R, mesh="mid"),
    replace(BASE_R, mesh="large"),
    replace(BASE_R, target="rgba8"),
    replace(BASE_R, target="rgba8", paper_doubling=True),
    replace(BASE_R, lighting="vertex"),
    replace(BASE_R, shadow_map_size=256),
    replace(BASE_R, shadow_map_size=512),
    replace(BASE_R, shadow_map_size=1024),
    replace(BASE_R, pcf_radius=0),
    replace(BASE_R, pcf_radius=2),
    replace(BASE_R, shadow_caster_error=0.0),
    replace(BASE_R, shadow_caster_error=2.0),
    replace(BASE_R, detail_format="rgba8"),
    replace(BASE_R, shadows=False),
    # combinations: the cheap end
    replace(BASE_R, mesh="simple", lighting="vertex"),
    replace(BASE_R, mesh="mid", lighting="vertex"),
    replace(BASE_R, mesh="mid", shadow_map_size=512, pcf_radius=0),
    replace(BASE_R, mesh="simple", lighting="vertex", shadows=False),
    replace(BASE_R, mesh="simple", lighting="vertex", shadows=False, target="rgba8"),
    replace(
        BASE_R,
        mesh="simple",
        lighting="vertex",
        shadows=False,
        target="rgba8",
        detail_format="rgba8",
    ),
    replace(BASE_R, pcf_radius=0, detail_format="rgba8"),
    replace(BASE_R, mesh="simple", shadows=False),
    replace(BASE_R, mesh="simple", shadow_map_size=512, pcf_radius=0),
    replace(BASE_R, mesh="simple", shadow_map_size=512),
    replace(BASE_R, lighting="vertex", shadow_map_size=512, pcf_radius=0),
    replace(BASE_R, lighting="vertex", shadows=False),
    # the paper's hardware: 8-bit frame buffer and texture, Gouraud shading
    replace(BASE_R, target="rgba8", lighting="vertex"),
    replace(BASE_R, target="rgba8", lighting="vertex", detail_format="rgba8"),
    replace(BASE_R, target="rgba8", lighting="vertex", detail_format="rgba8", paper_doubling=True),
    # shadow map size against filtering
    replace(BASE_R, shadow_map_size=512, pcf_radius=2),
    replace(BASE_R, shadow_map_size=1024, pcf_radius=0),
    replace(BASE_R, shadow_map_size=1024, pcf_radius=2),
    # the expensive end
    replace(BASE_R, mesh="large", shadow_map_size=2048, pcf_radius=2),
]

ACQ_POINTS: list[AcquireOptions] = [
    BASE_A,
    replace(BASE_A, map_res_deg=2.0),
    replace(BASE_A, map_res_deg=5.0),
    replace(BASE_A, detail_reference="map"),
    # the paper's detail reference depends on the map's resolution
    replace(BASE_A, detail_reference="map", map_res_deg=2.0),
    replace(BASE_A, detail_reference="map", map_res_deg=5.0),
    replace(BASE_A, fit_max_iter=10),
    replace(BASE_A, fit_max_iter=50),
    replace(BASE_A, fit_max_iter=200),
    replace(BASE_A, fit_tol=1e-3),
    replace(BASE_A, fit_max_iter=50, fit_tol=1e-3),
    replace(BASE_A, fit_max_iter=200, fit_tol=1e-3),
    replace(BASE_A, fit_pixels=5000),
    # the skin model and the ambient rule (section 4 and its microfacet
    # alternative; the ambient as the probe measured it or fitted freely)
    replace(BASE_A, specular_model="phong"),
    replace(BASE_A, specular_model="ggx"),
    replace(BASE_A, ambient_bounds=(0.0, 4.0)),
    replace(BASE_A, specular_model="phong", ambient_bounds=(0.0, 4.0)),
    # combinations: the cheap end
    replace(BASE_A, map_res_deg=2.0, fit_max_iter=200, fit_tol=1e-3),
    replace(BASE_A, map_res_deg=5.0, fit_max_iter=50, fit_tol=1e-3, fit_pixels=5000),
]

_SHORT = {
    "mesh": lambda v: f"mesh {v}",
    "target": lambda v: "8-bit" if v == "rgba8" else "float",
    "lighting": lambda v: f"{v} lighting",
    "shadows": lambda v: "shadows" if v else "no shadows",
    "shadow_map_size": lambda v: f"smap {v}",
    "pcf_radius": lambda v: f"pcf {v}",
    "shadow_caster_error": lambda v: f"caster {v:g}",
    "detail_format": lambda v: "8-bit detail" if v == "rgba8" else "half detail",
    "paper_doubling": lambda v: "paper's doubling" if v else "no doubling",
    "map_res_deg": lambda v: f"map {v:g}°",
    "detail_reference": lambda v: f"detail/{v}",
    "fit_max_iter": lambda v: f"iter {v}",
    "fit_tol": lambda v: f"tol {v:g}",
    "fit_pixels": lambda v: f"{v} px",
    "specular_model": lambda v: f"model {v}",
    "ambient_bounds": lambda v: f"k in [{v[0]:g}, {v[1]:g}]",
}


# Knobs that mean nothing without shadows.
SHADOW_KNOBS = ("shadow_map_size", "pcf_radius", "shadow_caster_error")


def point_name(r: RenderKnobs, a: AcquireOptions) -> str:
    parts = [
        _SHORT[k](v)
        for base, knobs in ((BASE_R, r), (BASE_A, a))
        for k, v in asdict(knobs).items()
        if v != asdict(base)[k] and not (k in SHADOW_KNOBS and not r.shadows)
    ]
    return " + ".join(parts) if parts else "baseline"


# ---------------------------------------------------------------- helpers


def _acquire(knobs: AcquireOptions, renderer: fr.Renderer | None = None) -> Acquisition:
    return acquire_sample(options=knobs, renderer=renderer)


def subdivided(mesh: fr.Mesh) -> fr.Mesh:
    """Every triangle split into four at its edge midpoints, UVs and normals
    interpolated along the edges (normals renormalised). The new vertices lie
    on the old facets: recomputing normals from them would shade the same
    surface flatter, a loss that is not the triangle count's."""
    assert mesh.uvs is not None
    assert mesh.normals is not None
    pos, idx, attrs = trimesh.remesh.subdivide(
        mesh.positions, mesh.indices, vertex_attributes={"uv": mesh.uvs, "normal": mesh.normals}
    )
    normals = np.asarray(attrs["normal"], np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return fr.Mesh(
        np.asarray(pos, np.float32),
        np.asarray(idx, np.uint32),
        normals.astype(np.float32),
        np.asarray(attrs["uv"], np.float32),
    )


def with_mesh(face: RelightableFace, mesh: str) -> RelightableFace:
    """`face` on one of the render meshes (the detail texture, acquired on
    the scan, is kept: the simplifier keeps the UVs)."""
    if mesh == "scanner":
        return face
    if mesh == "large":
        return replace(face, mesh=subdivided(face.mesh))
    return replace(face, mesh=face.mesh.simplified(SIMPLIFIED_TRIANGLES[mesh]))


@dataclass
class Capture:
    skin: NDArray[np.bool_]
    refs: dict[str, NDArray[np.float32]]
    lights: dict[str, tuple[list[Light], Any]]

    @classmethod
    def load(cls) -> Capture:
        return cls(
            skin=read_mask(CAP / "skin_mask.png"),
            refs={n: read_linear(CAP / f"{n}.png", "reference") for n in VALIDATION_LIGHTS},
            lights={n: load_lights(CAP / "lights" / f"{n}.json") for n in VALIDATION_LIGHTS},
        )


def score(
    face: RelightableFace, knobs: RenderKnobs, renderer: fr.Renderer, cap: Capture
) -> dict[str, float]:
    """Skin PSNR and mean CIEDE2000 under each validation light, and their means."""
    out: dict[str, float] = {}
    for name in VALIDATION_LIGHTS:
        lights, ambient = cap.lights[name]
        img = relight(
            face,
            lights,
            ambient=ambient,
            renderer=renderer,
            shadows=knobs.shadows,
            pcf_radius=knobs.pcf_radius,
            eyes=True,
            lighting=knobs.lighting,
            paper_doubling=knobs.paper_doubling,
        )
        s = evaluate_images(img[..., :3], cap.refs[name], cap.skin, img[..., 3] > 0.5)["skin"]
        out[f"psnr_{name}"] = float(s["psnr"])
        out[f"de_{name}"] = float(s["delta_e"])
    out["psnr_mean"] = statistics.fmean(out[f"psnr_{n}"] for n in VALIDATION_LIGHTS)
    out["de_mean"] = statistics.fmean(out[f"de_{n}"] for n in VALIDATION_LIGHTS)
    return out


class Renderers:
    """One renderer per (target, shadow-map size, caster bound, detail format), each with the face's
    detail texture and eyes uploaded once."""

    def __init__(self, face: RelightableFace) -> None:
        self.face = face
        self._r: dict[tuple[Any, ...], tuple[fr.Renderer, Any, Any]] = {}

    def get(self, knobs: RenderKnobs) -> tuple[fr.Renderer, Any, Any]:
        kwargs = {
            "target": knobs.target,
            "shadow_map_size": knobs.shadow_map_size,
            "shadow_caster_error": knobs.shadow_caster_error,
            "detail_format": knobs.detail_format,
        }
        key = tuple(kwargs.values())
        if key not in self._r:
            r = fr.Renderer(size=self.face.camera.size, **kwargs)
            handle = r.upload_detail(self.face.detail)
            eyes = r.upload_eyes(*eye_centres(self.face))
            self._r[key] = (r, handle, eyes)
        return self._r[key]


# ---------------------------------------------------------------- timing


def _iqr(values: Sequence[float]) -> float:
    q = statistics.quantiles(values, n=4)
    return q[2] - q[0]


def time_render_points(
    points: Sequence[RenderKnobs],
    faces: dict[str, RelightableFace],
    renderers: Renderers,
    cap: Capture,
    frames: int,
    blocks: int,
) -> dict[RenderKnobs, dict[str, float]]:
    """Median ms per frame of each point, moving and static lights, the points
    taken in interleaved blocks (order reversed every other block)."""
    base = faces["scanner"]
    lights, ambient = cap.lights[TIMING_LIGHTS]
    lights = in_face_units(base, lights)
    amb = base.ambient_rgb if ambient is ... else np.zeros(3) if ambient is None else ambient
    per_block = max(1, math.ceil(frames / blocks))
    times: dict[tuple[RenderKnobs, bool], list[float]] = {
        (p, moving): [] for p in points for moving in (True, False)
    }

    def frame_lights(i: int, moving: bool) -> list[Light]:
        if not moving:
            return lights
        d = MOVE_MM * (i % 2)
        return [replace(li, position=tuple(np.asarray(li.position) + d)) for li in lights]

    for b in range(blocks):
        order = list(points) if b % 2 == 0 else list(reversed(points))
        for p in order:
            r, handle, eyes = renderers.get(p)
            face = faces[p.mesh]
            for moving in (True, False) if b % 2 == 0 else (False, True):
                for i in range(WARMUP_FRAMES + per_block):
                    t0 = time.perf_counter()
                    r.render(
                        face.mesh,
                        face.camera,
                        frame_lights(i, moving),
                        face.material,
                        ambient=amb,
                        detail=handle,
                        readback="none",
                        lighting=p.lighting,
                        shadows=p.shadows,
                        pcf_radius=p.pcf_radius,
                        eyes=eyes,
                        paper_doubling=p.paper_doubling,
                    )
                    if i >= WARMUP_FRAMES:
                        times[(p, moving)].append(time.perf_counter() - t0)
    return {
        p: {
            "ms_frame": statistics.median(times[(p, True)]) * 1e3,
            "ms_frame_static": statistics.median(times[(p, False)]) * 1e3,
            "ms_frame_iqr": _iqr(times[(p, True)]) * 1e3,
        }
        for p in points
    }


def time_acquisitions(
    points: Sequence[AcquireOptions], runs: int
) -> tuple[dict[AcquireOptions, float], dict[AcquireOptions, Acquisition]]:
    """Median acquisition seconds of each point, interleaved round by round;
    and each point's last acquisition."""
    seconds: dict[AcquireOptions, list[float]] = {p: [] for p in points}
    last: dict[AcquireOptions, Acquisition] = {}
    for k in range(runs):
        for p in list(points) if k % 2 == 0 else list(reversed(points)):
            a = _acquire(p)
            seconds[p].append(a.timings["total"])
            last[p] = a
    return {p: statistics.median(s) for p, s in seconds.items()}, last


def _status_mib(key: str) -> float:
    """A memory line of /proc/self/status (Linux), in MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return float(line.split()[1]) / KIB  # the file gives kB
    raise RuntimeError(f"/proc/self/status has no {key} line")


def memory_worker(knobs_json: str) -> None:
    """Subprocess entry: the memory of one acquisition, printed as JSON.

    ``ru_maxrss`` cannot be used here: a child's starts from its parent's
    resident size at fork, which dwarfs an acquisition. The resident peak
    (VmHWM) is reset just before the acquisition instead."""
    knobs = AcquireOptions(**json.loads(knobs_json))
    # Warm the GPU first: the driver's own memory is not the acquisition's.
    r = fr.Renderer(size=(512, 512))
    r.gbuffer(fr.Mesh.load(FACE / "james.obj"), fr.Camera.load(CAP / "camera.json"))
    # Writing 5 resets the process's resident peak to its current size (Linux >= 4.0).
    Path("/proc/self/clear_refs").write_text("5")
    before = _status_mib("VmRSS")
    _acquire(knobs, renderer=r)
    peak = _status_mib("VmHWM")
    tracemalloc.start()
    _acquire(knobs, renderer=r)
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(
        json.dumps(
            {"rss_peak_mib": peak, "rss_delta_mib": peak - before, "py_peak_mib": py_peak / MIB}
        )
    )


def measure_memory(knobs: AcquireOptions) -> dict[str, float]:
    proc = subprocess.run(
        [sys.executable, __file__, "--memory-worker", json.dumps(asdict(knobs))],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"memory worker for {knobs} failed:\n{proc.stderr}")
    out: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


# ---------------------------------------------------------------- fronts and presets


def pareto(rows: Sequence[dict[str, Any]], cost: str) -> set[int]:
    """Indices of the rows no other row beats: as cheap or cheaper in `cost`
    and as accurate or more in mean skin PSNR, strictly in one."""
    front = set()
    for i, p in enumerate(rows):
        dominated = any(
            q[cost] <= p[cost]
            and q["psnr_mean"] >= p["psnr_mean"]
            and (q[cost] < p[cost] or q["psnr_mean"] > p["psnr_mean"])
            for j, q in enumerate(rows)
            if j != i
        )
        if not dominated:
            front.add(i)
    return front


def pick(rows: Sequence[dict[str, Any]], front: set[int], cost: str) -> dict[str, dict[str, Any]]:
    on = [rows[i] for i in front]
    best = max(on, key=lambda r: r["psnr_mean"])

    def cheapest_within(db: float) -> dict[str, Any]:
        ok = [r for r in on if r["psnr_mean"] >= best["psnr_mean"] - db]
        cheapest = min(r[cost] for r in ok)
        tied = [r for r in ok if r[cost] <= cheapest * (1 + COST_TIE)]
        return max(tied, key=lambda r: r["psnr_mean"])

    return {
        "fast": cheapest_within(FAST_DB),
        "balanced": cheapest_within(BALANCED_DB),
        "accurate": best,
    }


def preset_dict(r: RenderKnobs, a: AcquireOptions, triangles: dict[str, int]) -> dict[str, Any]:
    return {
        "target": r.target,
        "lighting": r.lighting,
        "shadows": r.shadows,
        "shadow_map_size": r.shadow_map_size if r.shadows else None,
        "pcf_radius": r.pcf_radius if r.shadows else None,
        "shadow_caster_error": r.shadow_caster_error if r.shadows else None,
        "detail_format": r.detail_format,
        # None: the scan as acquired; fewer: Mesh.simplified(n); more: subdivided once.
        "mesh_triangles": None if r.mesh == "scanner" else triangles[r.mesh],
        "map_res_deg": a.map_res_deg,
        "fit_max_iter": a.fit_max_iter,
        "fit_tol": a.fit_tol,
        "fit_pixels": a.fit_pixels,
        "detail_reference": a.detail_reference,
    }


# ---------------------------------------------------------------- output

COLUMNS = [
    "name",
    "group",
    "mesh",
    "triangles",
    "target",
    "lighting",
    "shadows",
    "shadow_map_size",
    "pcf_radius",
    "shadow_caster_error",
    "detail_format",
    "map_res_deg",
    "detail_reference",
    "fit_max_iter",
    "fit_tol",
    "fit_pixels",
    "fit_iterations",
    "ms_frame",
    "ms_frame_iqr",
    "ms_ratio",
    "ms_frame_static",
    "acq_s",
    "acq_ratio",
    "rss_peak_mib",
    "rss_delta_mib",
    "py_peak_mib",
    *[f"{m}_{n}" for n in VALIDATION_LIGHTS for m in ("psnr", "de")],
    "psnr_mean",
    "de_mean",
    "front",
]


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None or v == "":
        return "—"
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if abs(v) >= 0.01 or v == 0 else f"{v:g}"
    return str(v)


def write_markdown(
    path: Path,
    rows: list[dict[str, Any]],
    presets: dict[str, dict[str, Any]],
    meta: dict[str, Any],
) -> None:
    lines = [
        "# Cost against accuracy on the bundled capture",
        "",
        f"Adapter: {meta['adapter']}; {meta['cpus']} CPUs; commit {meta['commit']}; "
        f"run time {meta['run_s']:.0f} s; {meta['frames']} frames per timing in "
        f"{meta['blocks']} interleaved blocks; {meta['acq_runs']} acquisition rounds.",
        "",
        "- ms/frame: median, no readback, 512x512, the two-light validation set, lights "
        "moving every frame (shadow maps redrawn); IQR: its interquartile range; *static*: "
        "lights still (shadow maps kept). ×base: ratio to the baseline measured in the same "
        "run. The machine is shared: differences within the IQR are noise.",
        "- acq s: median of `timings['total']`; acquisition points interleaved.",
        "- memory (of acquisition; render rows inherit the baseline acquisition's): *rss "
        "peak* is the resident peak (VmHWM, reset just before) of a fresh subprocess during "
        "one acquisition, imports and the warm driver included; *Δrss* its growth over the "
        "resident size just before; *py peak* the `tracemalloc` peak of a second acquisition "
        "(Python and numpy allocations only).",
        "- accuracy: skin PSNR (dB) and mean CIEDE2000 against the validation photos; "
        "render rows use the baseline acquisition, acquisition rows the baseline render.",
        "- front: `R` on the ms/frame front of the render rows, `A` on the acquisition-s "
        "front of the acquisition rows.",
        "",
        "| name | tris | ms/frame | IQR | ×base | static ms | acq s | ×base | fit it "
        "| rss peak MiB | Δrss MiB | py peak MiB | "
        + " | ".join(f"{n} PSNR | {n} ΔE" for n in VALIDATION_LIGHTS)
        + " | mean PSNR | mean ΔE | front |",
        "|" + "---|" * 21,
    ]
    for r in rows:
        cells = [
            f"{r['name']} *({r['group']})*",
            _fmt(r["triangles"]),
            _fmt(r["ms_frame"], 1),
            _fmt(r["ms_frame_iqr"], 1),
            _fmt(r["ms_ratio"]),
            _fmt(r["ms_frame_static"], 1),
            _fmt(r["acq_s"]),
            _fmt(r["acq_ratio"]),
            _fmt(r["fit_iterations"]),
            _fmt(r["rss_peak_mib"], 0),
            _fmt(r["rss_delta_mib"], 1),
            _fmt(r["py_peak_mib"], 1),
            *[_fmt(r[f"{m}_{n}"]) for n in VALIDATION_LIGHTS for m in ("psnr", "de")],
            _fmt(r["psnr_mean"]),
            _fmt(r["de_mean"]),
            r["front"] or "",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Presets",
        "",
        f"On each front: `accurate` is the most accurate point, `balanced` the cheapest "
        f"within {BALANCED_DB} dB of it, `fast` the cheapest within {FAST_DB} dB of it (costs "
        f"within {COST_TIE:.0%} of the cheapest count as a tie, broken by accuracy); the "
        "render knobs come from the render front, the acquisition knobs from the "
        "acquisition front. The `preset` rows above measure each as a whole configuration.",
        "",
        "```json",
        json.dumps(presets, indent=1),
        "```",
        "",
    ]
    path.write_text("\n".join(lines))


def _xy(rows: Sequence[dict[str, Any]], cost: str) -> tuple[list[float], list[float]]:
    return [r[cost] for r in rows], [r["psnr_mean"] for r in rows]


def _cell(text: str) -> Any:
    """A cell of ``tradeoff.csv`` as the run had it: empty is None, then
    bool, int, float, else the text."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_table(path: Path) -> list[dict[str, Any]]:
    """The rows a run stored in ``tradeoff.csv`` (what :func:`plot` draws)."""
    with path.open(newline="") as f:
        rows = [{k: _cell(v) for k, v in r.items()} for r in csv.DictReader(f)]
    for r in rows:
        # A row off both fronts holds no mark, not None.
        r["front"] = r["front"] or ""
    return rows


def plot(path: Path, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(16, 7.5))
    panels = (
        (axes[0], "render", "ms_frame", "R", "ms per frame (lights moving, median; log)", True),
        (axes[1], "acquisition", "acq_s", "A", "acquisition seconds (median)", False),
    )
    for ax, group, cost, mark, xlabel, log_x in panels:
        mine = [r for r in rows if r["group"] in (group, "baseline")]
        presets = [r for r in rows if r["group"] == "preset"]
        on = [r for r in mine if mark in r["front"]]
        off = [r for r in mine if mark not in r["front"]]
        ax.scatter(*_xy(off, cost), c="0.6", s=25, label=f"{group} points")
        for r in off:
            ax.annotate(
                r["name"],
                (r[cost], r["psnr_mean"]),
                fontsize=6,
                color="0.5",
                xytext=(3, -7),
                textcoords="offset points",
            )
        on.sort(key=lambda r: r[cost])
        ax.plot(*_xy(on, cost), "-o", c="tab:red", ms=6, label="Pareto front")
        for k, r in enumerate(on):
            # Alternate sides: neighbours on the front are close together.
            ax.annotate(
                r["name"],
                (r[cost], r["psnr_mean"]),
                fontsize=8,
                color="tab:red",
                xytext=(6, 4) if k % 2 == 0 else (6, -11),
                textcoords="offset points",
            )
        ax.scatter(
            *_xy(presets, cost),
            marker="*",
            s=160,
            c="tab:blue",
            zorder=5,
            label="presets (measured as whole configurations)",
        )
        for r in presets:
            ax.annotate(
                r["name"],
                (r[cost], r["psnr_mean"]),
                fontsize=9,
                color="tab:blue",
                xytext=(-8, 6),
                ha="right",
                textcoords="offset points",
            )
        if log_x:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("mean skin PSNR over the 3 validation photos (dB)")
        ax.set_title(f"{group} knobs")
        ax.grid(alpha=0.3)
        ax.legend(loc="center right", fontsize=8)
    fig.tight_layout()
    save_plot(fig, path)
    plt.close(fig)


# ---------------------------------------------------------------- main


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


@dataclass
class Row:
    render: RenderKnobs
    acq: AcquireOptions
    group: str
    values: dict[str, Any] = field(default_factory=dict)


def run(args: argparse.Namespace) -> None:
    t_start = time.perf_counter()
    say = lambda s: print(f"[{time.perf_counter() - t_start:6.1f} s] {s}", flush=True)  # noqa: E731
    args.out.mkdir(parents=True, exist_ok=True)
    cap = Capture.load()

    say(f"timing {len(ACQ_POINTS)} acquisition points x {args.acq_runs} rounds")
    acq_s, acqs = time_acquisitions(ACQ_POINTS, args.acq_runs)
    base = acqs[BASE_A].face
    faces = {m: with_mesh(base, m) for m in MESHES}
    triangles = {k: f.mesh.triangle_count for k, f in faces.items()}
    say(f"meshes: {triangles}")
    renderers = Renderers(base)

    say(f"timing {len(RENDER_POINTS)} render points, {args.frames} frames each, moving + static")
    ms = time_render_points(RENDER_POINTS, faces, renderers, cap, args.frames, args.blocks)

    say("memory of each acquisition point (one subprocess each)")
    mem = {p: measure_memory(p) for p in ACQ_POINTS}

    say("scoring against the validation photographs")
    rows: list[Row] = []
    for p in RENDER_POINTS:
        g = "baseline" if p == BASE_R else "render"
        rows.append(Row(p, BASE_A, g, score(faces[p.mesh], p, renderers.get(p)[0], cap)))
    base_renderer = renderers.get(BASE_R)[0]
    for a in ACQ_POINTS[1:]:
        rows.append(Row(BASE_R, a, "acquisition", score(acqs[a].face, BASE_R, base_renderer, cap)))

    def fill(row: Row) -> dict[str, Any]:
        a = acqs[row.acq]
        d: dict[str, Any] = {
            "name": point_name(row.render, row.acq),
            "group": row.group,
            **asdict(row.render),
            "triangles": triangles[row.render.mesh],
            **asdict(row.acq),
            "fit_iterations": a.report["fit"]["iterations"],
            **ms[row.render],
            "ms_ratio": ms[row.render]["ms_frame"] / ms[BASE_R]["ms_frame"],
            "acq_s": acq_s[row.acq],
            "acq_ratio": acq_s[row.acq] / acq_s[BASE_A],
            **mem[row.acq],
            **row.values,
            "front": "",
        }
        if not row.render.shadows:
            for k in SHADOW_KNOBS:
                d[k] = None
        return d

    table = [fill(r) for r in rows]
    render_idx = [i for i, r in enumerate(table) if r["group"] in ("baseline", "render")]
    acq_idx = [0] + [i for i, r in enumerate(table) if r["group"] == "acquisition"]
    for sub, cost, mark in ((render_idx, "ms_frame", "R"), (acq_idx, "acq_s", "A")):
        for k in pareto([table[i] for i in sub], cost):
            table[sub[k]]["front"] += mark

    # Presets from the fronts, then measured as whole configurations.
    rsub = [table[i] for i in render_idx]
    asub = [table[i] for i in acq_idx]
    rpick = pick(rsub, pareto(rsub, "ms_frame"), "ms_frame")
    apick = pick(asub, pareto(asub, "acq_s"), "acq_s")
    knobs_of_r = {point_name(p, BASE_A): p for p in RENDER_POINTS}
    knobs_of_a = {point_name(BASE_R, a): a for a in ACQ_POINTS}
    presets: dict[str, dict[str, Any]] = {}
    for name in ("fast", "balanced", "accurate"):
        rk = knobs_of_r[rpick[name]["name"]]
        ak = knobs_of_a[apick[name]["name"]]
        presets[name] = preset_dict(rk, ak, triangles)
        face = with_mesh(acqs[ak].face, rk.mesh)
        row = Row(rk, ak, "preset", score(face, rk, renderers.get(rk)[0], cap))
        d = fill(row)
        d["name"] = name
        table.append(d)
        say(f"preset {name}: {point_name(rk, ak)}; mean skin PSNR {d['psnr_mean']:.2f} dB")

    run_s = time.perf_counter() - t_start
    meta = {
        "adapter": renderers.get(BASE_R)[0].adapter["name"],
        "cpus": os.cpu_count(),
        "commit": _commit(),
        "run_s": run_s,
        "frames": args.frames,
        "blocks": args.blocks,
        "acq_runs": args.acq_runs,
    }
    with (args.out / "tradeoff.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
    write_markdown(args.out / "tradeoff.md", table, presets, meta)
    plot(args.figure, table)
    say(f"wrote {args.out / 'tradeoff.csv'}, tradeoff.md and {args.figure}")
    print(json.dumps(presets, indent=1))
    print(f"run time {time.perf_counter() - t_start:.0f} s")


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    p.add_argument(
        "--figure",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "docs" / "pareto.png",
        help="the Pareto fronts' figure (default docs/pareto.png)",
    )
    p.add_argument("--frames", type=int, default=40, help="frames per timing (default 40)")
    p.add_argument("--blocks", type=int, default=8, help="interleaved blocks (default 8)")
    p.add_argument("--acq-runs", type=int, default=5, help="acquisition rounds (default 5)")
    p.add_argument("--memory-worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.memory_worker:
        memory_worker(args.memory_worker)
        return
    run(args)


if __name__ == "__main__":
    main()
