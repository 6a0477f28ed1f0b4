"""Relighting a :class:`~facerelight.asset.RelightableFace` under new lights."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .asset import RelightableFace
from .camera import Camera
from .lights import Light
from .render import MAX_DOUBLING_PASSES, Renderer

__all__ = ["relight", "doubling_passes_for", "flash_light"]


def flash_light(face: RelightableFace) -> Light:
    """The acquisition flash as a light (intensity 1 by definition)."""
    return Light(
        position=tuple(face.flash_position),
        direction=tuple(face.flash_direction),
        color=tuple(face.flash_rgb),
        power=1.0,
    )


def doubling_passes_for(face: RelightableFace, lights: list[Light], ambient: Any) -> int:
    """The fewest doubling passes n with 2^n above the brightest texel times
    the brightest the Phong model can get under `lights` (section 5)."""
    m = face.material
    peak = max(m.diffuse) + m.specular[0]
    bound = sum(float(light.intensity.max()) * peak + max(light.ambient) * max(m.ambient) for light in lights)
    bound += float(np.max(ambient)) * max(m.ambient)
    brightest = float(face.detail.max()) * bound
    if brightest <= 1.0:
        return 0
    return min(MAX_DOUBLING_PASSES, math.ceil(math.log2(brightest)))


def relight(
    face: RelightableFace,
    lights: list[Light],
    ambient: Any = ...,
    camera: Camera | None = None,
    size: tuple[int, int] | None = None,
    target: str = "rgba16f",
    renderer: Renderer | None = None,
    doubling_passes: int | None = None,
) -> NDArray[np.float32]:
    """Renders `face` under `lights` (flash units). `ambient` defaults to the
    room's ambient light measured at acquisition; ``None`` removes it."""
    cam = camera or face.camera
    if size is not None:
        cam = cam.resized(*size)
    amb = face.ambient_rgb if ambient is ... else (np.zeros(3) if ambient is None else np.asarray(ambient))
    r = renderer or Renderer(size=cam.size, target=target)
    n = doubling_passes if doubling_passes is not None else doubling_passes_for(face, lights, amb)
    detail = getattr(face, "_detail_handle", None)
    if detail is None or getattr(face, "_detail_renderer", None) is not r:
        detail = r.upload_detail(face.detail)
        face._detail_handle = detail  # type: ignore[attr-defined]
        face._detail_renderer = r  # type: ignore[attr-defined]
    out = r.render(face.mesh, cam, lights, face.material, ambient=amb, detail=detail, doubling_passes=n)
    assert out is not None
    return out
