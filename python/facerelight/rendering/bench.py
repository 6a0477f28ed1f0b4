"""Frame-rate measurement of the engine: ``facerelight bench``.

Renders a mesh or a relightable-face asset under a synthetic light set for N
frames, timing each frame (submission to completion), without and with a
readback to numpy, and streamed (:meth:`Renderer.stream`: each frame read
back while the next draws; the time between images); reports medians, the
adapter, the triangle count and the pass plan.

What moves from frame to frame (the ``motion`` of the result) says what a
frame could keep from the last one:

- ``static``: nothing; every shadow map is kept.
- ``moving lights``: N of the lights move a little each frame: their shadow
  maps are redrawn, the others' kept.
- ``camera orbit``: the camera turns by a fixed angle a frame about the
  vertical (+y) axis through the mesh's centre, the lights staying put in
  the world: only the shadow maps are reusable.
- ``environment rotation``: an environment's lights (and its harmonics) turn
  by a fixed angle a frame about +y: every light moves every frame.

Every frame's inputs are made before the timing starts, so only the
engine's work is timed.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import _core
from .._checks import check_instance, check_number
from ..camera import Camera
from ..environment_lights import EnvLighting, yaw_matrix
from ..errors import InputError
from ..lights import Light, Material
from ..mesh import Mesh
from .options import FrameOptions
from .renderer import Renderer

__all__ = [
    "bench",
    "BENCH_OPTIONS",
    "ring_of_lights",
    "frontal_camera",
    "orbited",
    "motion_of",
    "motion_frames",
]


def ring_of_lights(
    n: int, centre: np.ndarray, distance: float, power: float, casts_shadow: bool
) -> list[Light]:
    """`n` point lights on a cone in front of `centre` (+z), warm white."""
    out = []
    for i in range(n):
        a = 2 * math.pi * i / max(n, 1)
        offset = np.array([0.6 * math.cos(a), 0.35 * math.sin(a), 0.85]) * distance
        out.append(
            Light(
                position=tuple(centre + offset),
                color=(1.0, 0.95, 0.9),
                power=power,
                casts_shadow=casts_shadow,
            )
        )
    return out


def frontal_camera(mesh: Mesh, size: tuple[int, int]) -> Camera:
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2
    distance = 6.0 * radius
    fov = math.degrees(2 * math.atan(1.1 * radius / distance))
    return Camera.look_at(centre + np.array([0.0, 0.0, distance]), centre, (0, 1, 0), fov, size)


def orbited(camera: Camera, centre: np.ndarray, deg: float) -> Camera:
    """`camera` turned by `deg` degrees about the vertical (+y) axis through
    `centre`: its centre and its orientation turn together, so `centre` is
    seen where it was in the image."""
    turn = yaw_matrix(deg)
    c = np.asarray(centre, dtype=np.float64)
    eye = c + turn @ (camera.centre - c)
    R = camera.R @ turn.T
    return replace(camera, R=R, t=-R @ eye)


def motion_of(
    moving_lights: bool | int = False,
    orbit_deg: float = 0.0,
    env: EnvLighting | None = None,
    env_rotate_per_frame_deg: float = 0.0,
) -> dict[str, Any]:
    """What moves each frame, as the bench's result states it (`kind`:
    static, moving lights, camera orbit, environment rotation, or those
    joined by " + ")."""
    kinds = []
    if moving_lights:
        kinds.append("moving lights")
    if orbit_deg:
        kinds.append("camera orbit")
    if env is not None and env_rotate_per_frame_deg:
        kinds.append("environment rotation")
    return {
        "kind": " + ".join(kinds) or "static",
        "moving_lights": moving_lights if isinstance(moving_lights, bool) else int(moving_lights),
        "orbit_deg_per_frame": float(orbit_deg),
        "environment": env is not None,
        "env_rotate_deg_per_frame": float(env_rotate_per_frame_deg),
    }


def _check_motion(
    lights: list[Light],
    moving_lights: bool | int,
    orbit_deg: float,
    env: EnvLighting | None,
    env_rotate_per_frame_deg: float,
) -> tuple[float, float]:
    orbit = check_number(orbit_deg, "orbit_deg")
    if not (math.isfinite(orbit) and abs(orbit) <= 360):
        raise InputError(f"orbit_deg: expected degrees a frame in [-360, 360], got {orbit_deg!r}")
    turn = check_number(env_rotate_per_frame_deg, "env_rotate_per_frame_deg")
    if not (math.isfinite(turn) and abs(turn) <= 360):
        raise InputError(
            f"env_rotate_per_frame_deg: expected degrees a frame in [-360, 360], "
            f"got {env_rotate_per_frame_deg!r}"
        )
    if isinstance(moving_lights, bool):
        pass
    elif not isinstance(moving_lights, int) or moving_lights < 0:
        raise InputError(
            f"moving_lights: expected True, False or a count >= 0, got {moving_lights!r}"
        )
    if env is None:
        if turn:
            raise InputError("env_rotate_per_frame_deg: only with an environment (env)")
        return orbit, turn
    check_instance(env, "env", EnvLighting)
    if lights:
        raise InputError(
            f"lights: an environment's frame draws its own lights, got {len(lights)} more"
        )
    if moving_lights:
        raise InputError(
            "moving_lights: an environment's lights move with env_rotate_per_frame_deg, "
            "not one by one"
        )
    return orbit, turn


def motion_frames(
    mesh: Mesh,
    camera: Camera,
    lights: list[Light],
    count: int,
    moving_lights: bool | int = False,
    orbit_deg: float = 0.0,
    env: EnvLighting | None = None,
    env_rotate_per_frame_deg: float = 0.0,
) -> list[dict[str, Any]]:
    """The `camera`, `lights` and `ambient` (with `env`) of `count` frames,
    as :meth:`Renderer.render` keywords, under the motion the arguments
    describe (see the module's notes; :func:`bench` checks them)."""
    # How many of the lights move: all (True), the first N (an int), none.
    moving = len(lights) if moving_lights is True else int(moving_lights)
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2

    def frame_lights(i: int) -> list[Light]:
        if not moving:
            return lights
        # A moving light moves a little every frame: its shadow map cannot be kept.
        d = np.array([math.sin(i * 0.1), math.cos(i * 0.1), 0.0]) * 5.0
        return [
            replace(light, position=tuple(np.asarray(light.position) + d))
            if light.position and k < moving
            else light
            for k, light in enumerate(lights)
        ]

    def frame_inputs(i: int) -> dict[str, Any]:
        frame_cam = orbited(camera, centre, i * orbit_deg) if orbit_deg else camera
        if env is None:
            return {"camera": frame_cam, "lights": frame_lights(i)}
        turned = env.rotated(i * env_rotate_per_frame_deg) if env_rotate_per_frame_deg else env
        return {"camera": frame_cam, "lights": turned.lights, "ambient": turned.ambient}

    return [frame_inputs(i) for i in range(count)]


def _median_hz(times: list[float]) -> dict[str, float]:
    med = statistics.median(times)
    return {
        "hz": 1.0 / med,
        "ms_median": med * 1e3,
        "hz_min": 1.0 / max(times),
        "hz_max": 1.0 / min(times),
    }


# The benchmark's frame: the paper's engine as it was timed (no shadow maps),
# reusing work between frames as a live view does (--no-reuse: every frame
# drawn whole, as saved frames are); --shadows, --pcf and the other flags of
# ``facerelight bench`` go over it.
BENCH_OPTIONS = FrameOptions(shadows=False, pcf_radius=0, reuse_lights=True)
# Its shadow maps when --shadows asks for them: the core's own default, the
# size every frame-rate table of docs/performance.md was measured at (the
# library's default for a frame is shadow_map_size_for(size)).
BENCH_SHADOW_MAP_SIZE = int(_core.DEFAULT_SHADOW_MAP_SIZE)


def bench(
    mesh: Mesh,
    camera: Camera,
    lights: list[Light],
    material: Material,
    detail: Any = None,
    eyes: tuple[np.ndarray, np.ndarray] | None = None,
    frames: int = 200,
    size: tuple[int, int] = (512, 512),
    target: str = "rgba8",
    options: FrameOptions = BENCH_OPTIONS,
    moving_lights: bool | int = False,
    warmup: int = 5,
    shadow_caster_error: float = 1.0,
    detail_format: str = "rgba16f",
    orbit_deg: float = 0.0,
    env: EnvLighting | None = None,
    env_rotate_per_frame_deg: float = 0.0,
) -> dict[str, Any]:
    """Times `frames` frames (after `warmup` untimed ones) of `mesh` seen by
    `camera` under `lights` (or, with `env`, under an environment's lights
    and harmonics, `lights` then being empty); see the module's notes for
    what `moving_lights`, `orbit_deg` and `env_rotate_per_frame_deg` move.
    Bad values raise :class:`~facerelight.InputError` naming the argument."""
    orbit, turn = _check_motion(lights, moving_lights, orbit_deg, env, env_rotate_per_frame_deg)
    r = Renderer(
        size=size,
        target=target,
        shadow_map_size=BENCH_SHADOW_MAP_SIZE,
        shadow_caster_error=shadow_caster_error,
        detail_format=detail_format,
    )
    cam = camera.resized(*size) if camera.size != size else camera
    handle = r.upload_detail(detail) if detail is not None else None
    face_eyes = r.upload_eyes(*eyes) if eyes is not None else None
    kw: dict[str, Any] = dict(detail=handle, eyes=face_eyes)

    moving = len(lights) if moving_lights is True else int(moving_lights)
    sequence = motion_frames(mesh, cam, lights, warmup + frames, moving_lights, orbit, env, turn)
    out: dict[str, Any] = {}
    # Shadow maps redrawn in each timed frame of the first run (read from the
    # frame's plan after its time is taken).
    redrawn: list[int] = []
    # (suffix of the keys, readback): none, float32, the target's own.
    for suffix, readback in (
        ("", "none"),
        ("_readback", "float32"),
        ("_readback_native", "native"),
    ):
        times = []
        frame_options = replace(options, readback=readback)
        for i, inputs in enumerate(sequence):
            t0 = time.perf_counter()
            r.render(mesh, material=material, options=frame_options, **inputs, **kw)
            if i >= warmup:
                times.append(time.perf_counter() - t0)
                if not suffix and r.last_plan:
                    redrawn.append(sum(1 for *_, again in r.last_plan["shadow_layers"] if again))
        out.update({f"{k}{suffix}": v for k, v in _median_hz(times).items()})
    # Streamed: each frame read back while the next one draws.
    for suffix, readback in (
        ("_stream_readback", "float32"),
        ("_stream_readback_native", "native"),
    ):
        times = []
        stream_options = replace(options, readback=readback)
        t0 = time.perf_counter()
        for i, _ in enumerate(
            r.stream(sequence, stream_options, mesh=mesh, material=material, **kw)
        ):
            t1 = time.perf_counter()
            if i >= warmup:
                times.append(t1 - t0)
            t0 = t1
        out.update({f"{k}{suffix}": v for k, v in _median_hz(times).items()})
    out.update(
        {
            "adapter": r.adapter["name"],
            "triangles": mesh.triangle_count,
            "caster_triangles": r.upload(mesh).caster_triangles,
            "size": list(size),
            "target": target,
            "detail_format": detail_format,
            "lights": len(sequence[0]["lights"]),
            "moving_lights": min(moving, len(lights)),
            "motion": motion_of(moving_lights, orbit, env, turn),
            "shadow_maps_redrawn_per_frame": statistics.median(redrawn) if redrawn else 0,
            "frames": frames,
            "plan": r.last_plan["passes"] if r.last_plan else [],
            "explain": r.last_plan["explain"] if r.last_plan else "",
            "readback_cost": 1.0 - out["hz_readback"] / out["hz"],
            "readback_native_cost": 1.0 - out["hz_readback_native"] / out["hz"],
            "stream_readback_cost": 1.0 - out["hz_stream_readback"] / out["hz"],
            "stream_readback_native_cost": 1.0 - out["hz_stream_readback_native"] / out["hz"],
        }
    )
    return out


def load_for_bench(
    asset: str | None, mesh_path: str | None
) -> tuple[Mesh, Camera | None, Any, Material, Any]:
    """Mesh, camera, detail texture, material and eyes from an asset or a mesh file."""
    if asset:
        from ..io.asset import RelightableFace
        from .relight import eye_centres

        face = RelightableFace.load(asset)
        eyes = eye_centres(face) if face.eyes else None
        return face.mesh, face.camera, face.detail, face.material, eyes
    assert mesh_path is not None
    return Mesh.load(Path(mesh_path)), None, None, Material.skin((0.55, 0.4, 0.32), 0.15, 6.0), None
