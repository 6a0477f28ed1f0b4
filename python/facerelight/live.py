"""What the live views draw with: a face ready for many frames, lights given
by two angles, and frames turned into 8-bit sRGB quickly.

Used by ``facerelight animate`` (:mod:`facerelight.animate`), ``facerelight
view`` (:mod:`facerelight.viewer`) and the notebook widget
(:mod:`facerelight.notebook`).

Angles follow the convention of the environment maps
(:mod:`facerelight.environment_lights`): the azimuth is measured about +y
from +z (the camera's side) towards +x, the elevation up from the
horizontal plane; a light at azimuth 0, elevation 0 shines from the camera.
"""

from __future__ import annotations

import math
import threading
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._checks import check_instance, check_lights, check_number, check_size
from .colour import linear_to_srgb
from .errors import InputError
from .io.asset import RelightableFace
from .lights import MAX_LIGHTS, Light, Material
from .rendering.options import FrameOptions
from .rendering.renderer import Renderer

__all__ = ["light_direction", "light_angles", "srgb8", "bgr8", "FaceFrames"]


def light_direction(azimuth_deg: float, elevation_deg: float) -> tuple[float, float, float]:
    """The unit direction towards a light at these angles (see the module)."""
    az = math.radians(check_number(azimuth_deg, "azimuth_deg"))
    el = math.radians(check_number(elevation_deg, "elevation_deg"))
    if not (math.isfinite(az) and math.isfinite(el)):
        raise InputError(
            f"light angles: expected finite degrees, got {azimuth_deg}, {elevation_deg}"
        )
    return (math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az))


def light_angles(direction: Any) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of a direction (the inverse of
    :func:`light_direction`)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    return (
        math.degrees(math.atan2(float(d[0]), float(d[2]))),
        math.degrees(math.asin(max(-1.0, min(1.0, float(d[1]))))),
    )


_TABLES: dict[float, NDArray[np.uint8]] = {}
_TABLES_LOCK = threading.Lock()
# Exposures whose tables are kept (each 64 KiB).
_MAX_TABLES = 64


def _srgb_table(exposure_ev: float) -> NDArray[np.uint8]:
    """The 8-bit sRGB code of every half float, scaled by 2^exposure_ev
    (NaN and negative values: 0)."""
    with _TABLES_LOCK:
        table = _TABLES.get(exposure_ev)
        if table is None:
            halves = np.arange(1 << 16, dtype=np.uint32).astype(np.uint16).view(np.float16)
            with np.errstate(invalid="ignore", over="ignore"):
                linear = halves.astype(np.float32) * np.float32(2.0**exposure_ev)
            linear = np.nan_to_num(linear, nan=0.0, posinf=1.0, neginf=0.0)
            table = np.round(linear_to_srgb(linear) * 255.0).astype(np.uint8)
            if len(_TABLES) >= _MAX_TABLES:
                _TABLES.clear()
            _TABLES[exposure_ev] = table
        return table


def _codes(image: NDArray[Any], exposure_ev: float) -> NDArray[np.uint8]:
    """The 8-bit sRGB codes of every channel of a (H, W, 3|4) frame, alpha
    included (looked up as the colours are, and dropped by the callers)."""
    ev = check_number(exposure_ev, "exposure_ev")
    if not abs(ev) <= 64:
        raise InputError(f"exposure_ev: expected a finite exposure within +-64, got {exposure_ev}")
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise InputError(f"image: expected (H, W, 3) or (H, W, 4), got shape {a.shape}")
    if a.dtype == np.uint8:  # an rgba8 target's native frame: value / 255
        a = a.astype(np.float32) / np.float32(255.0)
    halves = np.ascontiguousarray(a, dtype=np.float16).view(np.uint16)
    return np.take(_srgb_table(float(ev)), halves)


def srgb8(image: NDArray[Any], exposure_ev: float = 0.0) -> NDArray[np.uint8]:
    """A linear RGB(A) frame (float16 or float32) as contiguous (H, W, 3)
    8-bit sRGB, scaled by 2^`exposure_ev` first; alpha is dropped. One table
    lookup per value (the frame taken as half floats): a 512² frame takes
    a few milliseconds."""
    import cv2

    codes = _codes(image, exposure_ev)
    if codes.shape[2] == 3:
        return codes
    return np.asarray(cv2.cvtColor(codes, cv2.COLOR_RGBA2RGB), dtype=np.uint8)


def bgr8(image: NDArray[Any], exposure_ev: float = 0.0) -> NDArray[np.uint8]:
    """:func:`srgb8` in OpenCV's channel order (B, G, R), for its encoders."""
    import cv2

    codes = _codes(image, exposure_ev)
    code = cv2.COLOR_RGB2BGR if codes.shape[2] == 3 else cv2.COLOR_RGBA2BGR
    return np.asarray(cv2.cvtColor(codes, code), dtype=np.uint8)


class FaceFrames:
    """A relightable face set up for many frames on one renderer: the
    camera at `size`, the detail texture and the eyes uploaded once, the
    renderer made with the `preset`'s settings (``fast``, ``balanced``,
    ``accurate``; None: the library's defaults).

    :meth:`frame` gives the keyword arguments of :meth:`Renderer.render`
    (and of each item of :meth:`Renderer.stream`) for a set of lights, so
    a sequence of frames is drawn exactly as :func:`facerelight.relight`
    would draw each one."""

    def __init__(
        self,
        face: RelightableFace,
        size: tuple[int, int] = (512, 512),
        preset: str | None = None,
    ) -> None:
        from .rendering.presets import preset as get_preset
        from .rendering.relight import _eyes, face_detail

        check_instance(face, "face", RelightableFace)
        self.face = face
        self.size = check_size(size, "size")
        self.preset = None if preset is None else get_preset(preset)
        settings = {} if self.preset is None else self.preset.renderer_settings()
        self.options = FrameOptions() if self.preset is None else self.preset.options
        self.camera = face.camera.resized(*self.size)
        self.renderer = Renderer(size=self.size, **settings)
        self.detail = face_detail(face, self.renderer, False)
        self.eyes = _eyes(face, self.renderer)
        self._env_cache: dict[tuple[int, float, int], tuple[list[Light], Any]] = {}

    def env_lighting(
        self, env: NDArray[np.float32], rotate_deg: float = 0.0, max_lights: int = MAX_LIGHTS
    ) -> tuple[list[Light], Any]:
        """``lights, ambient`` of the environment `env` (an array read once
        with :func:`facerelight.environment_lights.read_env`) turned by
        `rotate_deg`; the last few rotations are kept."""
        from .environment_lights import lights_from_env

        key = (id(env), round(float(rotate_deg), 3), int(max_lights))
        hit = self._env_cache.get(key)
        if hit is None:
            hit = lights_from_env(env, int(max_lights), float(rotate_deg))
            if len(self._env_cache) >= 16:
                self._env_cache.clear()
            self._env_cache[key] = hit
        return hit

    def frame(
        self,
        lights: list[Light],
        ambient: Any = ...,
        options: FrameOptions | None = None,
        material: Material | None = None,
    ) -> dict[str, Any]:
        """render()'s keyword arguments for the face under `lights` (flash
        units; at most :data:`~facerelight.MAX_LIGHTS`). `ambient`: the
        room's measured ambient when ``...``, none when None, else RGB or an
        :class:`~facerelight.SHAmbient`; `material`: the face's when None."""
        from .environment_lights import SHAmbient
        from .rendering.relight import face_detail, in_face_units

        lights = check_lights(lights)
        if len(lights) > MAX_LIGHTS:
            raise InputError(f"lights: at most {MAX_LIGHTS} a frame, got {len(lights)}")
        amb = (
            self.face.ambient_rgb if ambient is ... else np.zeros(3) if ambient is None else ambient
        )
        opts = self.options if options is None else options
        if self.eyes is None:
            opts = replace(opts, eyes=False)
        # An environment's harmonics are weighted by the face's ambient
        # occlusion, as relight() weights them: the detail with it.
        occluded = isinstance(amb, SHAmbient)
        detail = face_detail(self.face, self.renderer, True) if occluded else self.detail
        return {
            "mesh": self.face.mesh,
            "camera": self.camera,
            "lights": in_face_units(self.face, lights),
            "material": self.face.material if material is None else material,
            "ambient": amb,
            "detail": detail,
            "eyes": self.eyes,
            "options": opts,
        }

    def render(
        self,
        lights: list[Light],
        ambient: Any = ...,
        options: FrameOptions | None = None,
        material: Material | None = None,
    ) -> NDArray[Any]:
        """One frame (``(H, W, 4)``, float16 on the half-float target) under
        `lights`; :attr:`last_plan` holds its plan."""
        kw = self.frame(lights, ambient, options, material)
        opts = replace(kw.pop("options"), readback="native")
        out = self.renderer.render(options=opts, **kw)
        assert out is not None
        return out

    @property
    def last_plan(self) -> dict[str, Any] | None:
        return self.renderer.last_plan
