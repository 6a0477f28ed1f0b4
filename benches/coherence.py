"""What a frame could keep from the last one, measured: the motion rows of
``facerelight bench`` timed side by side in one run.

The bundled capture is acquired (library defaults) into a temporary folder
and loaded back as ``facerelight bench ASSET`` loads it; every row draws it
at 512x512 on an rgba8 target with its rgba8 detail texture, no readback
(the bench's ``hz``), lights on the bench's ring in front of the face:

1. 8 shadowed lights + eyes, none moving;
2. the same, one of the eight moving each frame (the viewer's case);
3. the same, all eight moving;
4. the same lights still, the camera orbiting the face (``--orbit``): only
   the shadow maps are reusable;
5. an environment's 8 shadowed lights and harmonics + eyes, the map turning
   each frame (``--env-rotate-per-frame``): every light moves;
6. the headline frame: 8 lights summing to 2^2 (over-exposure 2), no
   shadows, drawn anew (``reuse_lights`` off: nothing kept from the frame
   before), per-pixel, the planner's doubling passes (none: light x detail
   clamps once, at the 8-bit write);
7. the same with per-vertex lighting.

The environment of row 5 is analytic unless ``--env FILE`` gives one (the
sample maps are not shipped): a sky gradient over a dark ground with a sun
disc, see :func:`sky_map`.

Each row has its own Renderer (its shadow maps kept between its frames, as
in a viewer), and the rows are timed in alternating blocks (rows in order
in even blocks, reversed in odd ones; each row's frames continue its own
motion): a slow spell of this shared machine hits every row alike, and
each row's figure is the median over its frames. The result states, per
row, the median Hz, the shadow maps redrawn per frame, and the plan's
explain of one frame; and the ratio of row 2 to row 3 (the issue's target:
>= 2.4).

``--option FIELD=VALUE`` sets a FrameOptions field for every row;
``--compare FIELD=A,B`` times every row once per value, interleaved in the
same run (e.g. a frame cache off and on, once FrameOptions has one).

    python benches/coherence.py --frames 300 --out benches/results
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facerelight.acquisition.pipeline import acquire_sample
from facerelight.environment_lights import EnvLighting, extract_env, read_env
from facerelight.errors import FaceRelightError, InputError
from facerelight.lights import Light
from facerelight.rendering.bench import (
    BENCH_OPTIONS,
    BENCH_SHADOW_MAP_SIZE,
    load_for_bench,
    motion_frames,
    ring_of_lights,
)
from facerelight.rendering.options import FrameOptions, with_overrides
from facerelight.rendering.renderer import Renderer

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _results import machine, write  # noqa: E402

SIZE = (512, 512)
TARGET = "rgba8"
DETAIL_FORMAT = "rgba8"
DEFAULT_FRAMES = 300
DEFAULT_BLOCK = 10
DEFAULT_WARMUP = 5
# Row 4 turns the camera this much a frame; row 5 the environment.
ORBIT_DEG = 1.0
ENV_TURN_DEG = 2.0
# The target for row 2 against row 3.
TARGET_RATIO = 2.4
# The analytic sky: equirectangular, +y up (row 0), the map's centre +z.
SKY_SIZE = (256, 128)
SUN_ELEVATION_DEG = 35.0
SUN_AZIMUTH_DEG = 40.0
SUN_RADIUS_DEG = 2.5
SUN_RADIANCE = 300.0


def sky_map(size: tuple[int, int] = SKY_SIZE) -> NDArray[np.float32]:
    """An HDR environment made here: a blue sky brighter towards the horizon
    (0.5 at the zenith to 1.0 at the horizon), a dim brown ground (0.1) and
    a sun disc of radius :data:`SUN_RADIUS_DEG` at :data:`SUN_ELEVATION_DEG`
    above the horizon, of radiance :data:`SUN_RADIANCE` (its irradiance
    about the sky's: the map's 8 lights are the sun and 7 of the sky).
    (H, W, 3) linear float32."""
    w, h = size
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    elevation = (0.5 - v) * math.pi  # +pi/2 at row 0
    azimuth = (u - 0.5) * 2 * math.pi  # 0 at the centre column
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    up = np.clip(np.sin(el), 0.0, 1.0)[..., None]
    sky = np.array([0.45, 0.6, 1.0]) * (1.0 - 0.5 * up)
    ground = np.array([0.1, 0.08, 0.06]) * np.ones_like(up)
    rgb = np.where(el[..., None] > 0, sky, ground)
    sun_el, sun_az = math.radians(SUN_ELEVATION_DEG), math.radians(SUN_AZIMUTH_DEG)
    cos_angle = np.sin(el) * math.sin(sun_el) + np.cos(el) * math.cos(sun_el) * np.cos(az - sun_az)
    disc = cos_angle >= math.cos(math.radians(SUN_RADIUS_DEG))
    rgb[disc] = np.array([1.0, 0.95, 0.85]) * SUN_RADIANCE
    return np.ascontiguousarray(rgb, dtype=np.float32)


@dataclass
class Row:
    """One row: what is drawn, how it moves, and its renderer's state."""

    name: str
    options: FrameOptions
    lights: list[Light] = field(default_factory=list)
    moving_lights: bool | int = False
    orbit_deg: float = 0.0
    env: EnvLighting | None = None
    env_turn_deg: float = 0.0
    eyes: bool = True
    variant: str = ""
    # Set up by prepare():
    renderer: Renderer | None = None
    frames: list[dict[str, Any]] = field(default_factory=list)
    kw: dict[str, Any] = field(default_factory=dict)
    times: list[float] = field(default_factory=list)
    redrawn: list[int] = field(default_factory=list)
    drawn: int = 0

    @property
    def label(self) -> str:
        return f"{self.name} [{self.variant}]" if self.variant else self.name

    @property
    def motion(self) -> str:
        kinds = []
        if self.moving_lights:
            kinds.append(
                "all lights moving"
                if self.moving_lights is True
                else f"{self.moving_lights} moving"
            )
        if self.orbit_deg:
            kinds.append(f"camera orbit {self.orbit_deg:g} deg/frame")
        if self.env_turn_deg:
            kinds.append(f"environment turning {self.env_turn_deg:g} deg/frame")
        return ", ".join(kinds) or "none"


class Face:
    """The acquired sample as ``facerelight bench ASSET`` loads it."""

    def __init__(self, folder: Path) -> None:
        self.mesh, camera, self.detail, self.material, self.eyes = load_for_bench(str(folder), None)
        assert camera is not None
        self.camera = camera.resized(*SIZE) if camera.size != SIZE else camera
        lo, hi = self.mesh.bounds
        self.centre = (lo + hi) / 2
        self.distance = float(np.linalg.norm(self.camera.centre - self.centre))

    def ring(self, n: int, overexposure: int, shadows: bool) -> list[Light]:
        """The bench's ring of `n` lights summing to 2^`overexposure`."""
        return ring_of_lights(n, self.centre, self.distance, 2.0**overexposure / n, shadows)


def rows_for(face: Face, env: EnvLighting, base: FrameOptions) -> list[Row]:
    """The seven rows of the module's notes over the frame options `base`."""
    shadowed = replace(base, shadows=True)
    # The headline frame is drawn anew every frame, lit per pixel.
    plain = replace(base, shadows=False, reuse_lights=False, lighting="pixel")
    lit = face.ring(8, 0, True)
    return [
        Row("1. 8 shadowed lights + eyes, static", shadowed, lit),
        Row("2. one of the 8 moving", shadowed, lit, moving_lights=1),
        Row("3. all 8 moving", shadowed, lit, moving_lights=True),
        Row("4. camera orbit", shadowed, lit, orbit_deg=ORBIT_DEG),
        Row("5. environment rotation", shadowed, env=env, env_turn_deg=ENV_TURN_DEG),
        Row("6. 8 lights + over-exposure 2, no shadows", plain, face.ring(8, 2, False), eyes=False),
        Row(
            "7. the same per-vertex",
            replace(plain, lighting="vertex"),
            face.ring(8, 2, False),
            eyes=False,
        ),
    ]


def prepare(row: Row, face: Face, count: int) -> None:
    """Gives `row` its renderer, its uploads and its `count` frames' inputs."""
    r = Renderer(
        size=SIZE,
        target=TARGET,
        shadow_map_size=BENCH_SHADOW_MAP_SIZE,
        detail_format=DETAIL_FORMAT,
    )
    row.renderer = r
    row.kw = {
        "detail": r.upload_detail(face.detail),
        "eyes": r.upload_eyes(*face.eyes) if row.eyes and face.eyes is not None else None,
    }
    row.frames = motion_frames(
        face.mesh,
        face.camera,
        row.lights,
        count,
        row.moving_lights,
        row.orbit_deg,
        row.env,
        row.env_turn_deg,
    )


def draw(row: Row, face: Face) -> float:
    """Draws `row`'s next frame; its time (submission to completion)."""
    assert row.renderer is not None
    inputs = row.frames[row.drawn]
    t0 = time.perf_counter()
    row.renderer.render(face.mesh, material=face.material, options=row.options, **inputs, **row.kw)
    dt = time.perf_counter() - t0
    row.drawn += 1
    return dt


def redrawn_shadow_maps(row: Row) -> int:
    assert row.renderer is not None and row.renderer.last_plan is not None
    return sum(1 for *_, again in row.renderer.last_plan["shadow_layers"] if again)


def interleaved(
    rows: list[Row], face: Face, frames: int, block: int, warmup: int, say: Callable[[str], None]
) -> None:
    """Times `frames` frames of every row in alternating blocks of `block`."""
    for row in rows:
        for _ in range(warmup):
            draw(row, face)
    done, b = 0, 0
    while done < frames:
        n = min(block, frames - done)
        for row in rows if b % 2 == 0 else rows[::-1]:
            for _ in range(n):
                row.times.append(draw(row, face))
                row.redrawn.append(redrawn_shadow_maps(row))
        done += n
        b += 1
        if b % 5 == 0:
            say(f"  {done}/{frames} frames a row")


def _stats(times: list[float]) -> dict[str, float]:
    med = statistics.median(times)
    q1, q3 = np.percentile(times, [25, 75])
    return {
        "hz": 1.0 / med,
        "ms_median": 1e3 * med,
        "ms_q1": 1e3 * float(q1),
        "ms_q3": 1e3 * float(q3),
        "frames": len(times),
    }


def parse_value(text: str) -> Any:
    """An option's value: JSON (true, 2, "x") or, failing that, the text."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_options(pairs: list[str], flag: str) -> dict[str, Any]:
    """``FIELD=VALUE`` pairs as FrameOptions overrides, checked by FrameOptions
    itself (an unknown field or a bad value is refused, naming it)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise InputError(f"{flag}: expected FIELD=VALUE, got {pair!r}")
        out[name] = parse_value(value)
    with_overrides(BENCH_OPTIONS, out)
    return out


def parse_compare(text: str | None) -> tuple[str, list[Any]] | None:
    """``FIELD=A,B,...``: every row is timed once per value of FIELD."""
    if text is None:
        return None
    name, sep, values = text.partition("=")
    choices = [parse_value(v) for v in values.split(",") if v]
    if not sep or not name or len(choices) < 2:
        raise InputError(f"--compare: expected FIELD=A,B (two values or more), got {text!r}")
    for v in choices:
        with_overrides(BENCH_OPTIONS, {name: v})
    return name, choices


def run(args: argparse.Namespace) -> dict[str, Any]:
    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    extra = parse_options(args.option or [], "--option")
    compare = parse_compare(args.compare)
    measured_on = machine()
    say("acquiring the sample capture")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "sample.face"
        acquire_sample().face.save(folder)
        face = Face(folder)
    env_source = str(args.env) if args.env else "analytic sky (sky_map): gradient + sun disc"
    env_map = read_env(args.env) if args.env else sky_map()
    env = extract_env(env_map, 8)
    base = with_overrides(BENCH_OPTIONS, extra)
    # ---- The place for the frame cache's comparison -------------------------
    # When FrameOptions gains the option that keeps the unchanged lights' sum
    # between frames, run this script with --compare FIELD=false,true to time
    # every row without and with it in the same run; nothing here names it.
    variants: list[tuple[str, FrameOptions]] = [("", base)]
    if compare is not None:
        name, values = compare
        variants = [(f"{name}={v}", with_overrides(base, {name: v})) for v in values]
    # -------------------------------------------------------------------------
    rows: list[Row] = []
    for label, options in variants:
        for row in rows_for(face, env, options):
            row.variant = label
            rows.append(row)
    count = args.warmup + args.frames
    for row in rows:
        prepare(row, face, count)
    say(f"timing {len(rows)} rows, {args.frames} frames each, in blocks of {args.block}")
    interleaved(rows, face, args.frames, args.block, args.warmup, say)
    out_rows = []
    for row in rows:
        assert row.renderer is not None and row.renderer.last_plan is not None
        out_rows.append(
            {
                "row": row.name,
                "variant": row.variant,
                "motion": row.motion,
                "lights": len(row.frames[0]["lights"]),
                "options": {f.name: getattr(row.options, f.name) for f in fields(row.options)},
                **_stats(row.times),
                "shadow_maps_redrawn_per_frame": statistics.median(row.redrawn),
                "explain": row.renderer.last_plan["explain"],
            }
        )
        say(f"  {row.label}: {out_rows[-1]['hz']:.1f} Hz")
    ratios = {}
    for label, _ in variants:
        hz = {r["row"][:2]: r["hz"] for r in out_rows if r["variant"] == label}
        ratios[label or "all"] = hz["2."] / hz["3."]
    adapter = rows[0].renderer.adapter["name"] if rows[0].renderer else "unknown"
    return {
        "machine": machine(adapter) | {"load_average_1min_start": measured_on["load_average_1min"]},
        "size": list(SIZE),
        "target": TARGET,
        "detail_format": DETAIL_FORMAT,
        "shadow_map_size": BENCH_SHADOW_MAP_SIZE,
        "triangles": face.mesh.triangle_count,
        "frames_per_row": args.frames,
        "block": args.block,
        "warmup": args.warmup,
        "orbit_deg_per_frame": ORBIT_DEG,
        "env_turn_deg_per_frame": ENV_TURN_DEG,
        "environment": env_source,
        "environment_lights": len(env.lights),
        "options": extra,
        "compare": None if compare is None else {"field": compare[0], "values": compare[1]},
        "rows": out_rows,
        "ratio_one_moving_to_all_moving": ratios,
        "target_ratio": TARGET_RATIO,
    }


def markdown(data: dict[str, Any]) -> str:
    m = data["machine"]
    lines = [
        "# Frame coherence rows: what a frame could keep from the last one",
        "",
        f"`python benches/coherence.py` on {m['adapter']}, {m['cpus']} CPUs (load "
        f"{m['load_average_1min_start']:.2f} at the start, {m['load_average_1min']:.2f} at "
        f"the end), commit {m['commit']}, {m['date']}. The acquired sample "
        f"({data['triangles']:,} triangles) at {data['size'][0]}x{data['size'][1]}, "
        f"{data['target']} target, {data['detail_format']} detail, shadow maps "
        f"{data['shadow_map_size']}², no readback; {data['frames_per_row']} frames a row, "
        f"rows interleaved in blocks of {data['block']}, medians. Camera orbit: "
        f"{data['orbit_deg_per_frame']:g}° a frame; environment: {data['environment']}, "
        f"{data['environment_lights']} lights + SH, turning {data['env_turn_deg_per_frame']:g}° "
        "a frame. Rows 6 and 7 are drawn anew (`reuse_lights` off); every row takes the "
        "planner's doubling passes (see each plan).",
        "",
    ]
    if data["options"]:
        lines += [f"Frame options over the bench's: `{json.dumps(data['options'])}`.", ""]
    lines += [
        "| row | variant | moving | Hz | ms (median) | ms (q1–q3) | shadow maps redrawn a frame |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        lines.append(
            f"| {r['row']} | {r['variant'] or '–'} | {r['motion']} | {r['hz']:.1f} | "
            f"{r['ms_median']:.2f} | {r['ms_q1']:.2f}–{r['ms_q3']:.2f} | "
            f"{r['shadow_maps_redrawn_per_frame']:g} |"
        )
    lines += [""]
    for label, ratio in data["ratio_one_moving_to_all_moving"].items():
        which = "" if label == "all" else f" ({label})"
        lines.append(
            f"Row 2 / row 3{which}: **{ratio:.2f}×** (target ≥ {data['target_ratio']:g}×)."
        )
    lines += ["", "## The plan of one frame of each row", ""]
    for r in data["rows"]:
        lines += [
            f"**{r['row']}**" + (f" [{r['variant']}]" if r["variant"] else ""),
            "",
            "```",
            r["explain"].rstrip(),
            "```",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help="frames timed a row")
    p.add_argument("--block", type=int, default=DEFAULT_BLOCK, help="frames a row per block")
    p.add_argument("--warmup", type=int, default=DEFAULT_WARMUP, help="untimed frames a row")
    p.add_argument("--env", type=Path, help="environment map (.exr, .hdr) for row 5")
    p.add_argument(
        "--option",
        action="append",
        metavar="FIELD=VALUE",
        help="a FrameOptions field for every row (JSON value), e.g. pcf_radius=1",
    )
    p.add_argument(
        "--compare",
        metavar="FIELD=A,B",
        help="time every row once per value of a FrameOptions field, interleaved",
    )
    p.add_argument("--out", type=Path, help="folder for coherence.json / .md")
    args = p.parse_args(argv)
    for name in ("frames", "block"):
        if getattr(args, name) < 1:
            p.error(f"--{name}: expected an integer >= 1")
    if args.warmup < 0:
        p.error("--warmup: expected an integer >= 0")
    try:
        data = run(args)
    except FaceRelightError as e:
        p.error(str(e))
    text = markdown(data)
    if args.out:
        path = write("coherence", data, text, args.out)
        print(f"wrote {path} and {path.with_suffix('.md')}", file=sys.stderr)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
