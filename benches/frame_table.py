"""The paper's frame-rate table redone: facerelight against a plain OpenGL peer.

Section 6 of the paper times two meshes (``simple``, ~1,150 triangles, and
``scanner``) under one light (1L) and under eight lights with over-exposure
(8L: two more passes). This script times, in one process and on one machine,
facerelight's engine and the OpenGL renderer of ``benches/peer_gl.py`` on
the same scenes, and reports each row's ratio:

- meshes: ``simple`` (the sample face simplified to ~1,150 triangles),
  ``scanner`` (the sample face, 12,228 triangles) and ``large`` (the
  template head, 106,111 triangles, no UVs, its own units and pose); the
  faces are the bundled sample capture acquired at the start of the run,
  with the asset's own detail texture and eyes;
- scenes: 1 light; 8 lights + over-exposure (the lights sum to 2^2: the
  peer draws the paper's 2 doubling passes, the engine the planner's none,
  since it multiplies light and detail in float and clamps once at the
  write); the same with a 1024² shadow map per light and the eye highlights
  of section 5, lights static; the same with every light moving every
  frame. Both draw every frame whole, keeping only the shadow maps of
  lights that did not move (the engine's frame coherence is timed by
  ``benches/coherence.py``);
- 512×512 RGBA8, the detail texture in 8 bits on both (the engine's
  ``detail_format="rgba8"``), each without and with a readback to numpy.

A machine shared with other jobs changes speed from second to second, so
engine and peer frames are taken in alternating blocks (engine first in even
blocks, peer first in odd ones) and each column is the median over its
frames: a slow spell hits both renderers alike and the ratio holds.

    python benches/frame_table.py --frames 60   # writes benches/results/frame_table.md
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facerelight import Camera, Mesh
from facerelight.data import sample_capture_dir
from facerelight.io.asset import RelightableFace
from facerelight.lights import Light, Material
from facerelight.rendering.bench import frontal_camera, ring_of_lights
from facerelight.rendering.relight import eye_centres
from facerelight.rendering.renderer import Renderer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peer_gl import PeerRenderer  # noqa: E402

__all__ = [
    "MeshCase",
    "SceneCase",
    "MESHES",
    "SCENES",
    "engine_renderer",
    "measure_row",
    "markdown",
    "main",
]

SIZE = (512, 512)
SHADOW_MAP_SIZE = 1024  # both renderers: peer_gl.SHADOW_MAP_SIZE is 1024 too
DEFAULT_FRAMES = 60
DEFAULT_BLOCK = 10
DEFAULT_WARMUP = 5
SIMPLE_TRIANGLES = 1150  # the paper's "simple" model has 1,143 (section 6)
# The engine's shadow casters: the mesh simplified within this many
# shadow-map texels (the Renderer's default).
DEFAULT_CASTER_ERROR = 1.0
# The 106k-triangle template head of the project's shared data, beside the
# checkout (or where FACERELIGHT_TEMPLATE points).
TEMPLATE = Path(
    os.environ.get(
        "FACERELIGHT_TEMPLATE",
        Path(__file__).resolve().parents[2] / "shared" / "data" / "template" / "template.ply",
    )
)
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "frame_table.md"
# The skin-like material of benches/frame_rate.rs and peer_gl.sample_scene.
MATERIAL = Material.skin((0.55, 0.4, 0.32), 0.15, 6.0)
AMBIENT = (0.02, 0.02, 0.02)
# Lights sit on a cone in front of the mesh, this many bounding radii away.
LIGHT_DISTANCE_RADII = 4.0
# Eight lights of this power peak at 8 * 0.45 * (0.55 + 0.15) = 2.5 > 2:
# the over-exposure that two doubling passes (2^2 = 4) undo, section 5.
POWER_ONE_LIGHT = 1.0
POWER_EIGHT_LIGHTS = 0.45
# Moving lights: each frame every light is offset on a circle of this
# fraction of its distance, so no shadow map can be kept from the last frame.
MOVE_FRACTION = 0.01
MOVE_STEP_RAD = 0.1


@dataclass(frozen=True)
class MeshCase:
    """A mesh row group: the mesh, its camera, its detail texture and eyes."""

    name: str
    mesh: Mesh
    camera: Camera
    detail: NDArray[np.float32]
    # Hemisphere centres (world) and the forward direction; None: no eyes.
    eyes: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    note: str = ""

    @property
    def centre(self) -> NDArray[np.float64]:
        lo, hi = self.mesh.bounds
        return np.asarray((lo + hi) / 2, dtype=np.float64)

    @property
    def radius(self) -> float:
        lo, hi = self.mesh.bounds
        return float(np.linalg.norm(hi - lo)) / 2


@dataclass(frozen=True)
class SceneCase:
    """A scene column group of the paper's table, extended."""

    name: str
    lights: int
    doubling_passes: int
    shadows: bool = False
    eyes: bool = False
    moving_lights: bool = False


SCENES = (
    SceneCase("1L", 1, 0),
    SceneCase("8L + over-exposure", 8, 2),
    SceneCase("8L + OE + shadows + eyes, static", 8, 2, shadows=True, eyes=True),
    SceneCase(
        "8L + OE + shadows + eyes, moving", 8, 2, shadows=True, eyes=True, moving_lights=True
    ),
)
MESHES = ("simple", "scanner", "large")


@functools.lru_cache(maxsize=1)
def sample_face() -> RelightableFace:
    """The bundled sample capture acquired once per run, as a user gets it:
    saved as an asset in a temporary folder and loaded back from there."""
    from facerelight.acquisition.pipeline import acquire_sample

    print(f"acquiring the sample capture ({sample_capture_dir()}) ...", file=sys.stderr, flush=True)
    face = acquire_sample().face
    with tempfile.TemporaryDirectory(prefix="frame_table_") as folder:
        path = Path(folder) / "sample.face"
        face.save(path)
        return RelightableFace.load(path)


def load_mesh_case(name: str) -> MeshCase:
    if name in ("simple", "scanner"):
        face = sample_face()
        mesh = face.mesh.simplified(SIMPLE_TRIANGLES) if name == "simple" else face.mesh
        camera = face.camera
        if camera.size != SIZE:
            camera = camera.resized(*SIZE)
        # The asset's own detail texture (in its uv space) and eyes.
        eyes = eye_centres(face) if face.eyes else None
        return MeshCase(name, mesh, camera, np.asarray(face.detail, dtype=np.float32), eyes)
    if name == "large":
        if not TEMPLATE.is_file():
            raise FileNotFoundError(f"large: no template mesh at {TEMPLATE}")
        mesh = Mesh.load(TEMPLATE)
        if mesh.uvs is None:  # the template has none: every pixel samples one texel
            mesh = mesh.with_uvs(np.zeros((mesh.vertex_count, 2), dtype=np.float32))
        # With every uv at (0, 0) any texture is one texel: a texture of ones
        # of the sample's size keeps the fetch's cost and the face visible.
        return MeshCase(
            name,
            mesh,
            frontal_camera(mesh, SIZE),
            np.ones_like(np.asarray(sample_face().detail, dtype=np.float32)),
            None,
            note="no eyes (the template has no landmarks): the eyes rows draw none",
        )
    raise ValueError(f"mesh: expected one of {MESHES}, got {name!r}")


def engine_renderer(caster_error: float = DEFAULT_CASTER_ERROR) -> Renderer:
    """The engine as the table draws it: SIZE, RGBA8, 1024² shadow maps and
    the detail texture in 8 bits (as the peer stores it)."""
    return Renderer(
        size=SIZE,
        target="rgba8",
        shadow_map_size=SHADOW_MAP_SIZE,
        shadow_caster_error=caster_error,
        detail_format="rgba8",
    )


def scene_lights(case: MeshCase, scene: SceneCase) -> list[Light]:
    power = POWER_ONE_LIGHT if scene.lights == 1 else POWER_EIGHT_LIGHTS
    return ring_of_lights(
        scene.lights, case.centre, LIGHT_DISTANCE_RADII * case.radius, power, scene.shadows
    )


def frame_lights(lights: list[Light], frame: int, moving: bool, amplitude: float) -> list[Light]:
    """The lights of frame number `frame`: the same for engine and peer."""
    if not moving:
        return lights
    a = frame * MOVE_STEP_RAD
    d = np.array([math.sin(a), math.cos(a), 0.0]) * amplitude
    return [
        replace(light, position=tuple(np.asarray(light.position) + d))
        if light.position is not None
        else light
        for light in lights
    ]


def peer_lights(lights: list[Light]) -> list[dict[str, Any]]:
    """The peer's form of `lights`: point lights (with the engine's fall-off
    distance) and directional ones."""
    out = []
    for light in lights:
        if any(light.ambient):
            raise ValueError("lights: the peer has no per-light ambient (light.ambient)")
        d: dict[str, Any] = {"color": list(light.color), "power": light.power}
        if light.position is not None:
            d["position"] = list(light.position)
            d["attenuation_distance"] = light.attenuation_distance
        else:
            assert light.direction is not None  # Light requires one of the two
            d["direction"] = list(light.direction)
        out.append(d)
    return out


def peer_material(m: Material) -> dict[str, Any]:
    return {
        "ambient": list(m.ambient),
        "diffuse": list(m.diffuse),
        "specular": list(m.specular),
        "shininess": m.shininess,
    }


class Pair:
    """The engine and the peer set up for one mesh, drawing frame by frame."""

    def __init__(self, case: MeshCase, peer: PeerRenderer, engine: Renderer) -> None:
        self.case = case
        self.peer = peer
        self.engine = engine
        m = case.mesh
        uvs = m.uvs if m.uvs is not None else np.zeros((m.vertex_count, 2), dtype=np.float32)
        assert m.normals is not None  # Mesh computes them when not given
        # The very same arrays: both renderers draw identical geometry.
        peer.set_mesh(m.positions, m.normals, uvs, m.indices)
        peer.set_detail(case.detail)
        self.detail = engine.upload_detail(case.detail)
        engine.upload(m)
        self.eyes = None if case.eyes is None else engine.upload_eyes(*case.eyes)
        self.peer_eyes = None if case.eyes is None else [c.tolist() for c in case.eyes[0]]
        cam = case.camera
        self.K, self.R, self.t = cam.K, cam.R, cam.t
        self.peer_material = peer_material(MATERIAL)

    def engine_frame(self, scene: SceneCase, lights: list[Light], readback: bool) -> Any:
        return self.engine.render(
            self.case.mesh,
            self.case.camera,
            lights,
            MATERIAL,
            ambient=AMBIENT,
            detail=self.detail,
            # The planner's doubling passes (none: light x detail clamps once,
            # at the 8-bit write); the peer draws the paper's passes.
            doubling_passes=None,
            # Every frame drawn whole, as the peer draws it: only the shadow
            # maps are kept on both (frame coherence: benches/coherence.py).
            reuse_lights=False,
            lighting="pixel",
            readback="float32" if readback else "none",
            shadows=scene.shadows,
            pcf_radius=0,  # one filtered tap: the peer's hardware 2x2 PCF
            eyes=self.eyes if scene.eyes else None,
        )

    def peer_frame(self, scene: SceneCase, lights: list[dict[str, Any]], readback: bool) -> Any:
        """One peer frame of `lights` in the peer's form (:func:`peer_lights`)."""
        out = self.peer.render(
            self.K,
            self.R,
            self.t,
            lights,
            self.peer_material,
            AMBIENT,
            doubling_passes=scene.doubling_passes,
            shadows=scene.shadows,
            eyes=self.peer_eyes if scene.eyes else None,
            readback=readback,
        )
        self.peer.ctx.finish()
        return out


def _stats(times: list[float]) -> dict[str, float]:
    med = statistics.median(times)
    q = np.percentile(times, [25, 75])
    return {
        "hz": 1.0 / med,
        "ms_median": 1e3 * med,
        "ms_q1": 1e3 * float(q[0]),
        "ms_q3": 1e3 * float(q[1]),
        "hz_min": 1.0 / max(times),
        "hz_max": 1.0 / min(times),
        "frames": len(times),
    }


def _interleaved(
    draw: dict[str, Callable[[int], Any]], frames: int, block: int, warmup: int
) -> dict[str, dict[str, float]]:
    """Times `frames` frames of each renderer in alternating blocks of `block`."""
    names = list(draw)
    for name in names:
        for i in range(warmup):
            draw[name](i)
    times: dict[str, list[float]] = {name: [] for name in names}
    done = 0
    b = 0
    while done < frames:
        n = min(block, frames - done)
        for name in names if b % 2 == 0 else names[::-1]:
            for i in range(done, done + n):
                t0 = time.perf_counter()
                draw[name](warmup + i)
                times[name].append(time.perf_counter() - t0)
        done += n
        b += 1
    return {name: _stats(t) for name, t in times.items()}


def _image_difference(pair: Pair, scene: SceneCase, lights: list[Light]) -> dict[str, float]:
    """How far the two renderers' images of the row are apart (a check that
    both draw the same scene), in 8-bit levels."""
    rgba_a = np.asarray(pair.engine_frame(scene, lights, readback=True))
    rgba_b = np.asarray(pair.peer_frame(scene, peer_lights(lights), readback=True))
    a, b = rgba_a[..., :3], rgba_b[..., :3]
    d = np.abs(a - b) * 255.0
    # Both clear to alpha 0 and draw alpha 1.
    covered_a, covered_b = rgba_a[..., 3] > 0.5, rgba_b[..., 3] > 0.5
    lit = covered_a | covered_b
    return {
        "mean_abs_diff_levels": float(d[lit].mean()) if lit.any() else 0.0,
        "p99_abs_diff_levels": float(np.percentile(d[lit], 99)) if lit.any() else 0.0,
        "coverage_engine": float(covered_a.mean()),
        "coverage_peer": float(covered_b.mean()),
        "covered_by_one_only": float((covered_a != covered_b).mean()),
    }


def _drawers(
    pair: Pair, scene: SceneCase, lights: list[Light], amplitude: float, readback: bool
) -> dict[str, Callable[[int], Any]]:
    """Frame number -> one frame drawn, for the engine and the peer, with the
    same lights at the same frame number."""

    def at(i: int) -> list[Light]:
        return frame_lights(lights, i, scene.moving_lights, amplitude)

    # Static lights are converted to the peer's form once, as a program
    # would keep them; moving ones each frame, as the engine's are made.
    still = peer_lights(lights)

    def peer_at(i: int) -> list[dict[str, Any]]:
        return peer_lights(at(i)) if scene.moving_lights else still

    return {
        "engine": lambda i: pair.engine_frame(scene, at(i), readback),
        "peer": lambda i: pair.peer_frame(scene, peer_at(i), readback),
    }


def measure_row(
    pair: Pair, scene: SceneCase, frames: int, block: int, warmup: int
) -> dict[str, Any]:
    """One row: engine and peer, without and with readback, interleaved."""
    case = pair.case
    lights = scene_lights(case, scene)
    amplitude = MOVE_FRACTION * LIGHT_DISTANCE_RADII * case.radius
    row: dict[str, Any] = {
        "mesh": case.name,
        "scene": scene.name,
        "triangles": case.mesh.triangle_count,
        "lights": scene.lights,
        "doubling_passes": scene.doubling_passes,
        "shadows": scene.shadows,
        "eyes": scene.eyes and case.eyes is not None,
        "moving_lights": scene.moving_lights,
    }
    if scene.eyes and case.eyes is None:
        row["note"] = case.note
    row["check"] = _image_difference(pair, scene, lights)
    draws_before = pair.peer.shadow_map_draws
    for readback in (False, True):
        stats = _interleaved(
            _drawers(pair, scene, lights, amplitude, readback), frames, block, warmup
        )
        suffix = "_readback" if readback else ""
        row[f"engine{suffix}"] = stats["engine"]
        row[f"peer{suffix}"] = stats["peer"]
    row["peer_shadow_map_draws"] = pair.peer.shadow_map_draws - draws_before
    row["frames_drawn"] = 2 * (warmup + frames)
    plan = pair.engine.last_plan or {}
    row["engine_plan"] = [list(p) for p in plan.get("passes", [])]
    e, p = row["engine"]["hz"], row["peer"]["hz"]
    er, pr = row["engine_readback"]["hz"], row["peer_readback"]["hz"]
    row["ratio"] = e / p
    row["ratio_readback"] = er / pr
    row["engine_readback_cost"] = 1.0 - er / e
    row["peer_readback_cost"] = 1.0 - pr / p
    return row


def markdown(result: dict[str, Any]) -> str:
    """The table and the conditions it was measured under, as Markdown."""
    lines = [
        "# Frame-rate table (paper section 6, redone)",
        "",
        f"{result['size'][0]}×{result['size'][1]} RGBA8 target, {result['engine_detail_format']} "
        f"detail texture, medians over {result['frames']} "
        f"frames per cell, engine and peer interleaved in blocks of {result['block']} "
        "frames. Ratio = engine Hz / peer Hz. Readback cost = 1 − Hz with readback / Hz "
        "without (engine; peer in brackets).",
        "",
        f"- engine: facerelight, adapter `{result['engine_adapter']}`; shadow casters "
        + (
            f"simplified within {result['engine_caster_error']:g} shadow-map texel(s) "
            "(the default; the peer draws the full mesh)"
            if result.get("engine_caster_error", 0.0) > 0
            else "the full mesh, as the peer's"
        ),
        f"- peer: benches/peer_gl.py, `{result['peer_renderer']}` ({result['peer_gl_version']})",
        f"- build: commit {result['engine_build']['commit']}, extension built "
        f"{result['engine_build']['core_built']}"
        + (
            " (the file was rebuilt during the run; the run used the one loaded at its start)"
            if result["engine_rebuilt_during_run"]
            else ""
        ),
        f"- machine: {result['machine']}; started {result['started']}, {result['seconds']:.0f} s",
        "",
        "| mesh (triangles) | scene | engine Hz | peer Hz | ratio | engine Hz, readback "
        "| peer Hz, readback | readback cost % |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    notes = []
    for r in result["rows"]:
        scene = r["scene"] + (" ¹" if "note" in r else "")
        if "note" in r and r["note"] not in notes:
            notes.append(r["note"])
        lines.append(
            f"| {r['mesh']} ({r['triangles']:,}) | {scene} | {r['engine']['hz']:.1f} "
            f"| {r['peer']['hz']:.1f} | {r['ratio']:.2f} | {r['engine_readback']['hz']:.1f} "
            f"| {r['peer_readback']['hz']:.1f} | {100 * r['engine_readback_cost']:.0f} "
            f"({100 * r['peer_readback_cost']:.0f}) |"
        )
    worst = max(result["rows"], key=lambda r: r["check"]["mean_abs_diff_levels"])
    lines += [
        "",
        "Each row's engine and peer images were compared once: their mean |difference| "
        f"is at most {worst['check']['mean_abs_diff_levels']:.2f} 8-bit levels "
        f"({worst['mesh']}, {worst['scene']}), the pixels covered by one renderer only "
        f"at most {100 * max(r['check']['covered_by_one_only'] for r in result['rows']):.2f} %.",
        "",
    ]
    for n in notes:
        lines.append(f"¹ large: {n}.")
    d = result["detail_size"]
    lines += [
        "Shadow maps are 1024² per light on both, and both redraw a map only when its "
        "light or the mesh changed (static vs moving rows): "
        + "; ".join(
            f"{r['mesh']}, {r['scene']}: the peer drew {r['peer_shadow_map_draws']:,} maps "
            f"in {r['frames_drawn']:,} frames"
            for r in result["rows"]
            if r["shadows"]
        )
        + ". The eye highlights are two 256-vertex hemispheres. Both multiply by the "
        f"sample asset's own {d[1]}×{d[0]} detail texture (acquired from the bundled capture "
        "at the start of the run), stored in 8 bits (the engine's `rgba8`: square roots of "
        "the multipliers over a power of two; the peer's RGBA8 the same); on the large mesh, "
        "whose uvs are all zero, a texture of ones of that size.",
        "",
    ]
    return "\n".join(lines)


def _engine_build() -> dict[str, str]:
    """The commit and the extension's build time: the numbers belong to that build."""
    from facerelight import _core

    out = {"core": str(_core.__file__)}
    out["core_built"] = time.strftime(
        "%Y-%m-%d %H:%M:%S", time.localtime(os.path.getmtime(_core.__file__))
    )
    try:
        repo = Path(__file__).resolve().parents[1]
        head = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        out["commit"] = head + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        out["commit"] = "unknown"
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help="frames per cell")
    ap.add_argument("--block", type=int, default=DEFAULT_BLOCK, help="frames per block")
    ap.add_argument("--warmup", type=int, default=DEFAULT_WARMUP, help="untimed frames")
    ap.add_argument("--meshes", default=",".join(MESHES), help="comma-separated subset")
    ap.add_argument(
        "--scenes",
        default=",".join(str(i) for i in range(len(SCENES))),
        help="comma-separated scene numbers (0: 1L, 1: 8L+OE, 2: +shadows+eyes, 3: moving)",
    )
    ap.add_argument(
        "--caster-error",
        type=float,
        default=DEFAULT_CASTER_ERROR,
        help="engine's shadow casters: the mesh simplified within this many shadow-map "
        "texels (default 1, the engine's default; 0: the full mesh, as the peer draws)",
    )
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="Markdown table")
    ap.add_argument("--json", type=Path, help="also write every measurement as JSON")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.block < 1 or args.warmup < 0:
        ap.error(
            f"--frames, --block >= 1 and --warmup >= 0; got {args.frames}, "
            f"{args.block}, {args.warmup}"
        )
    meshes = [m.strip() for m in args.meshes.split(",") if m.strip()]
    for m in meshes:
        if m not in MESHES:
            ap.error(f"--meshes: expected names from {MESHES}, got {m!r}")
    try:
        scenes = [SCENES[int(s)] for s in args.scenes.split(",") if s.strip()]
    except (ValueError, IndexError):
        ap.error(f"--scenes: expected numbers 0..{len(SCENES) - 1}, got {args.scenes!r}")

    start = time.perf_counter()
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    peer = PeerRenderer(SIZE)
    engine = engine_renderer(args.caster_error)
    # The extension this process loaded, taken now: a rebuild during the run
    # replaces the file but not the loaded library.
    build = _engine_build()
    rows = []
    for name in meshes:
        pair = Pair(load_mesh_case(name), peer, engine)
        for scene in scenes:
            row = measure_row(pair, scene, args.frames, args.block, args.warmup)
            rows.append(row)
            print(
                f"{row['mesh']:8s} {row['scene']:34s} engine {row['engine']['hz']:7.1f} Hz  "
                f"peer {row['peer']['hz']:7.1f} Hz  ratio {row['ratio']:.2f}",
                file=sys.stderr,
                flush=True,
            )
    result = {
        "size": list(SIZE),
        "frames": args.frames,
        "block": args.block,
        "warmup": args.warmup,
        "detail_size": list(sample_face().detail.shape[:2]),
        "engine_detail_format": engine.detail_format,
        "engine_adapter": engine.adapter["name"],
        "engine_caster_error": args.caster_error,
        "engine_adapter_info": engine.adapter,
        "peer_renderer": peer.gl_renderer,
        "peer_gl_version": peer.gl_version,
        "machine": f"{platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, {len(os.sched_getaffinity(0))} CPUs",
        "engine_build": build,
        "engine_rebuilt_during_run": _engine_build()["core_built"] != build["core_built"],
        "started": started,
        "seconds": time.perf_counter() - start,
        "rows": rows,
    }
    peer.release()
    table = markdown(result)
    print(table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(table)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
