"""Frame-rate measurement of the engine: ``facerelight bench``.

Renders a mesh or a relightable-face asset under a synthetic light set for N
frames, timing each frame (submission to completion), without and with a
readback to numpy, and streamed (:meth:`Renderer.stream`: each frame read
back while the next draws; the time between images); reports medians, the
adapter, the triangle count and the pass plan.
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
from ..camera import Camera
from ..lights import Light, Material
from ..mesh import Mesh
from .options import FrameOptions
from .renderer import Renderer

__all__ = ["bench", "BENCH_OPTIONS", "ring_of_lights", "frontal_camera"]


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


def _median_hz(times: list[float]) -> dict[str, float]:
    med = statistics.median(times)
    return {
        "hz": 1.0 / med,
        "ms_median": med * 1e3,
        "hz_min": 1.0 / max(times),
        "hz_max": 1.0 / min(times),
    }


# The benchmark's frame: the paper's engine as it was timed (no shadow maps);
# --shadows, --pcf and the other flags of ``facerelight bench`` go over it.
BENCH_OPTIONS = FrameOptions(shadows=False, pcf_radius=0)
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
) -> dict[str, Any]:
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

    # How many of the lights move: all (True), the first N (an int), none.
    moving = len(lights) if moving_lights is True else int(moving_lights)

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

    out: dict[str, Any] = {}
    # (suffix of the keys, readback): none, float32, the target's own.
    for suffix, readback in (
        ("", "none"),
        ("_readback", "float32"),
        ("_readback_native", "native"),
    ):
        times = []
        frame_options = replace(options, readback=readback)
        for i in range(warmup + frames):
            t0 = time.perf_counter()
            r.render(mesh, cam, frame_lights(i), material, frame_options, **kw)
            if i >= warmup:
                times.append(time.perf_counter() - t0)
        out.update({f"{k}{suffix}": v for k, v in _median_hz(times).items()})
    # Streamed: each frame read back while the next one draws.
    for suffix, readback in (
        ("_stream_readback", "float32"),
        ("_stream_readback_native", "native"),
    ):
        times = []
        sequence = ({"lights": frame_lights(i)} for i in range(warmup + frames))
        stream_options = replace(options, readback=readback)
        t0 = time.perf_counter()
        for i, _ in enumerate(
            r.stream(sequence, stream_options, mesh=mesh, camera=cam, material=material, **kw)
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
            "lights": len(lights),
            "moving_lights": min(moving, len(lights)),
            "frames": frames,
            "plan": r.last_plan["passes"] if r.last_plan else [],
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
