"""The live view's controls: what the page sends, checked, and turned into a frame.

The page sends its whole state as JSON each time a control changes::

    {"lights": [{"azimuth": deg, "elevation": deg, "color": [r, g, b],
                 "power": p, "shadow": true}, ...],          # 0 to 8
     "env": "room.exr" or null, "env_rotation": deg,
     "exposure": ev, "preset": null | "fast" | "balanced" | "accurate",
     "shadows": true, "eyes": true, "lighting": "pixel" | "vertex",
     "specular": "phong" | "ggx", "draft": false}

``draft`` is set by the page while a light is being dragged or a slider
moved: the frame is then drawn with the ``fast`` preset's shadow settings
(1024² maps, one bilinear tap), and the page sends the state again without
it when the drag ends, so the frame left on screen is drawn as asked.

Angles are those of :mod:`facerelight.live` (azimuth about +y from the
camera's side towards +x, elevation up). Every value is checked; a bad one
is an :class:`~facerelight.errors.InputError` naming it (``lights[1].power``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from .._checks import check_flag, check_number
from ..errors import InputError
from ..lights import MAX_LIGHTS, Light, Material
from ..live import light_direction
from ..rendering.options import LIGHTING

__all__ = ["LightControl", "ViewState", "parse_state", "PRESET_NAMES", "SPECULAR"]

PRESET_NAMES = ("fast", "balanced", "accurate")
SPECULAR = ("phong", "ggx")
# The largest power and exposure the page offers (and the server takes).
MAX_POWER = 64.0
MAX_EXPOSURE = 16.0
_STATE_KEYS = {
    "lights", "env", "env_rotation", "exposure", "preset", "shadows", "eyes", "lighting",
    "specular", "draft",
}  # fmt: skip
_LIGHT_KEYS = {"azimuth", "elevation", "color", "power", "shadow"}


@dataclass(frozen=True)
class LightControl:
    """One light of the page: a directional light at two angles."""

    azimuth: float = -40.0
    elevation: float = 20.0
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    power: float = 1.0
    shadow: bool = True

    def light(self) -> Light:
        return Light(
            direction=light_direction(self.azimuth, self.elevation),
            color=self.color,
            power=self.power,
            casts_shadow=self.shadow,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "azimuth": self.azimuth,
            "elevation": self.elevation,
            "color": list(self.color),
            "power": self.power,
            "shadow": self.shadow,
        }


@dataclass(frozen=True)
class ViewState:
    """Everything a frame of the live view depends on."""

    lights: tuple[LightControl, ...] = field(
        default_factory=lambda: (
            LightControl(-40.0, 20.0, (1.0, 0.95, 0.9), 1.0),
            LightControl(50.0, 10.0, (0.7, 0.8, 1.0), 0.4),
        )
    )
    env: str | None = None
    env_rotation: float = 0.0
    exposure: float = 0.0
    preset: str | None = None
    shadows: bool = True
    eyes: bool = True
    lighting: str = "pixel"
    specular: str | None = None  # None: the face's own model
    draft: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "lights": [c.to_dict() for c in self.lights],
            "env": self.env,
            "env_rotation": self.env_rotation,
            "exposure": self.exposure,
            "preset": self.preset,
            "shadows": self.shadows,
            "eyes": self.eyes,
            "lighting": self.lighting,
            "specular": self.specular,
            "draft": self.draft,
        }

    def material(self, face_material: Material) -> Material:
        """The face's material with the page's specular model."""
        if self.specular is None or self.specular == face_material.specular_model:
            return face_material
        diffuse = "burley" if self.specular == "ggx" else "lambert"
        return replace(face_material, specular_model=self.specular, diffuse_model=diffuse)

    def lights_file(self, extra: Sequence[Light] = ()) -> dict[str, Any]:
        """The lights as a lights file (:func:`facerelight.load_lights`
        reads it), the `extra` lights (an environment's) after them."""
        out = []
        for light in [c.light() for c in self.lights] + list(extra):
            d = light.to_dict()
            d["casts_shadow"] = light.casts_shadow
            out.append(d)
        return {"lights": out}


def _number(d: dict[str, Any], key: str, what: str, lo: float, hi: float) -> float:
    v = check_number(d[key], what)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InputError(f"{what}: expected a number in [{lo:g}, {hi:g}], got {d[key]!r}")
    return v


def _light(d: Any, i: int) -> LightControl:
    what = f"lights[{i}]"
    if not isinstance(d, dict):
        raise InputError(f"{what}: expected an object, got {d!r}")
    unknown = set(d) - _LIGHT_KEYS
    if unknown:
        raise InputError(f"{what}: unknown keys {sorted(unknown)}")
    base = LightControl()
    color = d.get("color", list(base.color))
    if (
        not isinstance(color, list)
        or len(color) != 3
        or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in color
        )
        or not all(0 <= c <= 1 for c in color)
    ):
        raise InputError(f"{what}.color: expected 3 numbers in [0, 1], got {color!r}")
    full = {**base.to_dict(), **d}
    return LightControl(
        azimuth=_number(full, "azimuth", f"{what}.azimuth", -360.0, 360.0),
        elevation=_number(full, "elevation", f"{what}.elevation", -90.0, 90.0),
        color=(float(color[0]), float(color[1]), float(color[2])),
        power=_number(full, "power", f"{what}.power", 0.0, MAX_POWER),
        shadow=check_flag(full["shadow"], f"{what}.shadow"),
    )


def _choice(value: Any, what: str, choices: tuple[str, ...]) -> Any:
    if value is None or value in choices:
        return value
    raise InputError(f"{what}: expected one of {list(choices)} or null, got {value!r}")


def _env(value: Any, envs: tuple[str, ...]) -> str | None:
    """The map chosen; the error does not list the maps offered (the names
    of the user's files are the page's to show, not a reply's)."""
    if value is None or value in envs:
        return value
    raise InputError(f"env: expected the name of a map offered, or null; got {value!r}")


def parse_state(d: Any, envs: tuple[str, ...] = ()) -> ViewState:
    """The page's JSON state, checked (see the module); `envs` are the
    names of the environment maps the page may choose."""
    if not isinstance(d, dict):
        raise InputError(f"state: expected an object, got {type(d).__name__}")
    unknown = set(d) - _STATE_KEYS
    if unknown:
        raise InputError(f"state: unknown keys {sorted(unknown)}")
    full = {**ViewState().to_dict(), **d}
    lights = full["lights"]
    if not isinstance(lights, list):
        raise InputError(f"lights: expected a list, got {lights!r}")
    if len(lights) > MAX_LIGHTS:
        raise InputError(f"lights: at most {MAX_LIGHTS}, got {len(lights)}")
    lighting = full["lighting"]
    if lighting not in LIGHTING:
        raise InputError(f"lighting: expected one of {list(LIGHTING)}, got {lighting!r}")
    return ViewState(
        lights=tuple(_light(x, i) for i, x in enumerate(lights)),
        env=_env(full["env"], envs),
        env_rotation=_number(full, "env_rotation", "env_rotation", -360.0, 360.0),
        exposure=_number(full, "exposure", "exposure", -MAX_EXPOSURE, MAX_EXPOSURE),
        preset=_choice(full["preset"], "preset", PRESET_NAMES),
        shadows=check_flag(full["shadows"], "shadows"),
        eyes=check_flag(full["eyes"], "eyes"),
        lighting=lighting,
        specular=_choice(full["specular"], "specular", SPECULAR),
        draft=check_flag(full["draft"], "draft"),
    )
