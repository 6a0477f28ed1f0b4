"""What a frame is drawn with: :class:`FrameOptions`, the one table of defaults.

Every way of drawing a frame takes these options: :meth:`Renderer.render`,
:meth:`Renderer.plan` and :meth:`Renderer.stream`, :func:`relight`, the
presets (:meth:`Preset.options`) and the ``facerelight render`` and
``bench`` commands. Each field is checked where the options are made.

The defaults are those of a relit face at its best: cast shadows with a
one-texel PCF kernel, eye highlights wherever the frame is given eyes, the
frame planner's choice of doubling passes and of forward or deferred
shading, and the image read back as float32. Measurements that want less
(``facerelight bench``: no shadows) pass their own options.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from .. import _core
from .._checks import check_choice, check_flag, check_int, describe
from ..errors import ArgumentTypeError, InputError

__all__ = [
    "FrameOptions",
    "LIGHTING",
    "SHADING",
    "READBACK",
    "MAX_DOUBLING_PASSES",
    "MAX_PCF_RADIUS",
    "with_overrides",
]

# Where lighting is evaluated: per pixel, per vertex as the paper's GL, or as
# the planner picks (per vertex only where the mesh has five or more
# front-facing triangles a pixel: its vertices sample the shading more
# finely than the pixels; benches/results/per_vertex.md).
LIGHTING = ("auto", "pixel", "vertex")
# Per-pixel lighting forward (as the mesh is drawn), deferred (normal and uv
# per pixel, then each covered pixel lit once) or as the planner picks.
SHADING = ("auto", "forward", "deferred")
# How the frame comes back: read as float32 RGBA, read in the target's own
# values (uint8 on rgba8, float16 on rgba16f; no conversion), queued for a
# later read (what Renderer.stream does), or not read at all.
READBACK = ("float32", "native", "queue", "none")
MAX_DOUBLING_PASSES = int(_core.MAX_DOUBLING_PASSES)
# The widest PCF kernel, in shadow-map texels either side.
MAX_PCF_RADIUS = int(_core.MAX_PCF_RADIUS)


@dataclass(frozen=True)
class FrameOptions:
    """How one frame is drawn (the scene and the face are given apart).

    - ``doubling_passes``: n, the lighting pass scaled by 2^-n and followed
      by n doubling passes (section 5), so intensities and detail
      multipliers up to 2^n are not clamped on 8-bit targets; ``None``: none,
      since the lighting shader multiplies light and detail in float and
      the target clamps once, at the write (what the passes rebuilt on the
      paper's hardware), unless ``paper_doubling``.
    - ``paper_doubling``: with ``doubling_passes=None``, count the passes as
      the paper's engine did: the fewest that cover the brightest pixel, on
      8-bit targets (each costs a full-screen blend and a bit of precision).
    - ``lighting``: ``"pixel"``, ``"vertex"`` or ``"auto"`` (:data:`LIGHTING`):
      per vertex where the mesh is so dense on screen (at most 0.2 pixels a
      triangle) that per-pixel lighting buys nothing measurable, else per
      pixel.
    - ``shading``: per-pixel lighting ``"forward"``, ``"deferred"`` or
      ``"auto"``, the planner's pick (:data:`SHADING`).
    - ``shadows``: shadow maps for the lights that cast shadows.
    - ``pcf_radius``: PCF kernel radius in shadow-map texels, 0 to
      :data:`MAX_PCF_RADIUS` (0: one bilinear comparison tap).
    - ``soft_shadows``: lights with a ``size_deg`` spread their PCF taps
      over the penumbra a source that broad casts across a face's relief:
      a softbox's shadows soft, the sun's sharp, for the same taps (they lie
      further apart, which costs a software rasterizer its texture cache;
      see ``docs/environments.md``). Off: every shadow is as sharp as the
      map and ``pcf_radius`` make it.
    - ``eyes``: draw the eye highlights of the frame's eyes, when it is
      given some (see :meth:`Renderer.upload_eyes`).
    - ``force_all_passes``: run every pass the options allow even where the
      planner would skip it (to check that skipping changes nothing).
    - ``cull_back_faces``: cull back faces of meshes whose winding agrees
      with their normals (a few per cent faster; folds of a scan can lose
      silhouette pixels).
    - ``reuse_lights``: reuse work between frames, for frames that are
      seen rather than kept (a live view while a light is dragged, a
      benchmark): keep the summed light of the lights that did not change
      between frames in a float texture (16 bytes a pixel) and draw only the
      lights that changed (the planner draws the whole frame where nothing
      stays), and redraw shadow maps without clearing them (see
      ``docs/performance.md``). Such a frame matches the frame drawn whole
      to within float rounding, not bit for bit: it depends on the frames
      drawn before it. Off (the default), a frame depends only on its
      inputs: the same inputs give the same bytes through any renderer,
      whatever it drew before.
    - ``readback``: ``"float32"``, ``"native"``, ``"queue"`` or ``"none"``
      (:data:`READBACK`).
    """

    doubling_passes: int | None = None
    paper_doubling: bool = False
    lighting: str = "auto"
    shading: str = "auto"
    shadows: bool = True
    pcf_radius: int = 1
    soft_shadows: bool = False
    eyes: bool = True
    force_all_passes: bool = False
    cull_back_faces: bool = False
    reuse_lights: bool = False
    readback: str = "float32"

    def __post_init__(self) -> None:
        if self.doubling_passes is not None:
            n = check_int(self.doubling_passes, "doubling_passes")
            if not 0 <= n <= MAX_DOUBLING_PASSES:
                raise InputError(
                    f"doubling_passes: expected an integer in [0, {MAX_DOUBLING_PASSES}], "
                    f"got {self.doubling_passes!r}"
                )
            object.__setattr__(self, "doubling_passes", n)
        check_choice(self.lighting, "lighting", LIGHTING)
        check_choice(self.shading, "shading", SHADING)
        pcf = check_int(self.pcf_radius, "pcf_radius")
        if not 0 <= pcf <= MAX_PCF_RADIUS:
            raise InputError(
                f"pcf_radius: expected an integer in [0, {MAX_PCF_RADIUS}], got {self.pcf_radius!r}"
            )
        object.__setattr__(self, "pcf_radius", pcf)
        for name in (
            "shadows",
            "eyes",
            "force_all_passes",
            "cull_back_faces",
            "paper_doubling",
            "reuse_lights",
            "soft_shadows",
        ):
            object.__setattr__(self, name, check_flag(getattr(self, name), name))
        check_choice(self.readback, "readback", READBACK)


_FIELDS = tuple(f.name for f in fields(FrameOptions))


def with_overrides(options: Any, overrides: Mapping[str, Any]) -> FrameOptions:
    """`options` (a :class:`FrameOptions`, or None for the defaults) with the
    fields named in `overrides` replaced: the one place keyword options are
    resolved. A name that is no field is refused, naming it."""
    if options is None:
        options = FrameOptions()
    elif not isinstance(options, FrameOptions):
        raise ArgumentTypeError(
            f"options: expected a facerelight.FrameOptions or None, got {describe(options)}"
        )
    for name, value in overrides.items():
        if name not in _FIELDS:
            raise ArgumentTypeError(
                f"{name}: not an option of a frame (FrameOptions has {', '.join(_FIELDS)}); "
                f"got {describe(value)}"
            )
    return replace(options, **overrides) if overrides else options
