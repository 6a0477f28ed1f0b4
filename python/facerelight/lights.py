"""Lights, materials and the lights file format.

A ``LIGHTS.json`` file (the format of ``data/james_flash/lights/*.json``)::

    {"lights": [{"position": [x, y, z], "direction": [dx, dy, dz],
                 "color": [r, g, b], "power": 1.0,
                 "ambient": [r, g, b], "casts_shadow": true}, ...],   # optional
     "ambient": [r, g, b]}                                         # optional

A light with a ``position`` is a point light there (its ``direction``, towards
the light, is then only informative); one with only a ``direction`` is
directional. Intensities are ``color * power`` in flash units: the flash of
the acquisition has intensity 1. A file's powers, colour and ambient channels
are at most 1e9, its positions and directions at most 1e15 in magnitude
(larger values would overflow the renderer's float32 products). ``ambient``,
when present, replaces the room's ambient light measured at acquisition;
``"ambient": null`` or ``[0,0,0]`` removes it. The file is checked strictly:
unknown keys, strings or booleans for numbers and NaN are refused, naming the
file and the bad value's JSON path.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import (
    BOUND_REASON,
    MAX_COORDINATE,
    MAX_INTENSITY,
    check_choice,
    check_flag,
    check_number,
    check_path,
)
from .errors import InputError

__all__ = ["Light", "Material", "load_lights", "MAX_LIGHTS"]

# The most lights one frame takes (the fixed-function limit the paper used).
MAX_LIGHTS = int(_core.MAX_LIGHTS)
SPECULAR_MODELS = ("phong", "ggx")
DIFFUSE_MODELS = ("lambert", "burley")
# A source's angular radius is below this (a hemisphere is 90 degrees).
MAX_SIZE_DEG = 90.0


def _vec3(value: Any, what: str, nonneg: bool = False) -> tuple[float, float, float]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{what}: expected 3 numbers, got {value!r}") from e
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what}: expected 3 finite numbers, got {value!r}")
    if nonneg and np.any(a < 0):
        raise InputError(f"{what}: expected values >= 0, got {value!r}")
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Light:
    """A point or directional light of RGB intensity ``color * power``.

    ``size_deg``: the angular radius of the source as the face sees it
    (0: a point, the default). A broad source (a softbox, a bright patch of
    sky) casts soft shadows: the shadow map's filter widens to the penumbra
    such a source casts across a face's relief (see docs/environments.md);
    the shading is still that of a point in its direction.
    """

    position: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] | None = None
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    power: float = 1.0
    ambient: tuple[float, float, float] = (0.0, 0.0, 0.0)
    casts_shadow: bool = True
    # Point lights: intensities hold at this distance and fall off as
    # (d0 / d)^2; 0 means no fall-off (GL's default constant attenuation).
    attenuation_distance: float = 0.0
    size_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("power", "attenuation_distance", "size_deg"):
            check_number(getattr(self, name), f"light.{name}")
        check_flag(self.casts_shadow, "light.casts_shadow")
        if self.position is None and self.direction is None:
            raise InputError("light: needs a position (point light) or a direction")
        if self.position is not None:
            object.__setattr__(self, "position", _vec3(self.position, "light.position"))
        if self.direction is not None:
            d = _vec3(self.direction, "light.direction")
            if np.linalg.norm(d) == 0:
                raise InputError("light.direction: must be non-zero")
            object.__setattr__(self, "direction", d)
        object.__setattr__(self, "color", _vec3(self.color, "light.color", nonneg=True))
        object.__setattr__(self, "ambient", _vec3(self.ambient, "light.ambient", nonneg=True))
        if not np.isfinite(self.attenuation_distance) or self.attenuation_distance < 0:
            raise InputError(
                f"light.attenuation_distance: expected a finite value >= 0, "
                f"got {self.attenuation_distance}"
            )
        if not np.isfinite(self.power) or self.power < 0:
            raise InputError(f"light.power: expected a finite value >= 0, got {self.power}")
        object.__setattr__(self, "size_deg", float(self.size_deg))
        if not 0.0 <= self.size_deg < MAX_SIZE_DEG:
            raise InputError(
                f"light.size_deg: expected an angle in [0, {MAX_SIZE_DEG:g}) degrees, "
                f"got {self.size_deg}"
            )
        # The core takes float32: a value past these bounds would overflow
        # there once multiplied (see facerelight._checks).
        for name, values, bound in (
            ("light.position", self.position or (), MAX_COORDINATE),
            ("light.direction", self.direction or (), MAX_COORDINATE),
            ("light.ambient", self.ambient, MAX_INTENSITY),
            ("light.color x power", tuple(self.intensity), MAX_INTENSITY),
            ("light.attenuation_distance", (self.attenuation_distance,), MAX_COORDINATE),
        ):
            big = [v for v in values if abs(v) > bound]
            if big:
                raise InputError(
                    f"{name}: {big[0]:g} is over the bound of {bound:g}: {BOUND_REASON}"
                )

    @property
    def is_point(self) -> bool:
        return self.position is not None

    @property
    def intensity(self) -> NDArray[np.float64]:
        return np.asarray(self.color, dtype=np.float64) * float(self.power)

    @classmethod
    def from_dict(cls, d: dict[str, Any], what: str = "light") -> Light:
        """A light from its JSON form (an entry of a lights file's ``"lights"``),
        checked strictly: unknown keys, strings or booleans for numbers, NaN are
        refused with ``what`` and the key in the message."""
        from .io._schemas import LightSchema, plain, validate

        return cls._from_schema(validate(LightSchema, plain(d), what), what)

    @classmethod
    def _from_schema(cls, s: Any, what: str) -> Light:
        try:
            return cls(
                position=None if s.position is None else tuple(s.position),
                direction=None if s.direction is None else tuple(s.direction),
                color=tuple(s.color),
                power=s.power,
                ambient=tuple(s.ambient),
                casts_shadow=s.casts_shadow,
                size_deg=s.size_deg,
            )
        except InputError as e:
            raise InputError(f"{what}: {e}") from e

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"color": list(self.color), "power": self.power}
        if self.position is not None:
            d["position"] = list(self.position)
        if self.direction is not None:
            d["direction"] = list(self.direction)
        if any(self.ambient):
            d["ambient"] = list(self.ambient)
        if self.size_deg:
            d["size_deg"] = self.size_deg
        return d


@dataclass(frozen=True)
class Material:
    """Material: RGB ambient, diffuse, specular, and the reflectance models.

    The defaults are the paper's Phong (section 4) with shininess s.
    ``specular_model="ggx"`` replaces Phong's specular term by a GGX
    microfacet lobe ``S_l S_m pi D V F n.l`` (the GGX distribution of width
    alpha = ``roughness``, the height-correlated Smith visibility V, Schlick's
    Fresnel from ``f0``; skin's refractive index 1.4 gives f0 = 0.028);
    ``diffuse_model="burley"`` multiplies Lambert's term by Burley's
    retro-reflection factor, with F_D90 = 0.5 + 2 sqrt(alpha) (v.h)^2. The
    equations are those of :mod:`facerelight.acquisition.shading` and
    ``docs/specular_model.md``.

    ``untinted_specular``: the detail texture tints the ambient and diffuse
    terms only, not the specular reflection (which leaves the skin's surface
    before its pigment can colour it); the detail is then the photo less the
    model's specular over the model's diffuse, as acquisition makes it. False:
    the detail multiplies the whole colour (the paper's GL_MODULATE).
    ``untinted_knee``: below this detail multiplier a texel is darker than
    the face's skin (hair, brows) and its highlight fades linearly to the
    tinted one at 0 (weight ``d / knee`` on the untinted one); 0: untinted
    everywhere.
    """

    ambient: tuple[float, float, float] = (0.8, 0.8, 0.8)
    diffuse: tuple[float, float, float] = (0.8, 0.8, 0.8)
    specular: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shininess: float = 1.0
    specular_model: str = "phong"
    diffuse_model: str = "lambert"
    roughness: float = 0.5
    f0: float = 0.028
    untinted_specular: bool = False
    untinted_knee: float = 0.0

    def __post_init__(self) -> None:
        check_number(self.shininess, "material.shininess")
        check_flag(self.untinted_specular, "material.untinted_specular")
        check_number(self.untinted_knee, "material.untinted_knee")
        object.__setattr__(self, "untinted_knee", float(self.untinted_knee))
        if not 0.0 <= self.untinted_knee <= 1.0:
            raise InputError(
                f"material.untinted_knee: expected a value in [0, 1], got {self.untinted_knee}"
            )
        check_choice(self.specular_model, "material.specular_model", SPECULAR_MODELS)
        check_choice(self.diffuse_model, "material.diffuse_model", DIFFUSE_MODELS)
        check_number(self.roughness, "material.roughness")
        check_number(self.f0, "material.f0")
        object.__setattr__(self, "roughness", float(self.roughness))
        object.__setattr__(self, "f0", float(self.f0))
        if not 0.0 < self.roughness <= 1.0:
            raise InputError(
                f"material.roughness: expected a value in (0, 1], got {self.roughness}"
            )
        if not 0.0 <= self.f0 <= 1.0:
            raise InputError(f"material.f0: expected a value in [0, 1], got {self.f0}")
        for name in ("ambient", "diffuse", "specular"):
            object.__setattr__(self, name, _vec3(getattr(self, name), f"material.{name}", True))
        if not np.isfinite(self.shininess) or self.shininess < 0:
            raise InputError(
                f"material.shininess: expected a finite value >= 0, got {self.shininess}"
            )

    @classmethod
    def skin(cls, rgb: Any, specular_intensity: float, shininess: float) -> Material:
        """The skin model of section 4.2: ambient = diffuse = rgb, specular grey."""
        s = float(specular_intensity)
        return cls(ambient=rgb, diffuse=rgb, specular=(s, s, s), shininess=float(shininess))


def load_lights(path: str | os.PathLike[str]) -> tuple[list[Light], Any]:
    """Reads a LIGHTS.json; returns the lights and the ``ambient`` entry
    (``...`` when the file does not mention it, meaning "keep the measured one").

    The file is checked strictly (see :mod:`facerelight.io._schemas`): a missing
    file is a FileNotFoundError, anything else wrong an InputError that names
    the file and the JSON path of the bad value."""
    from .io._schemas import LightsFile, read_json, validate

    path = check_path(path, "path")
    p, doc = read_json(path, "lights")
    s = validate(LightsFile, doc, f"lights: {p}")
    if len(s.lights) > MAX_LIGHTS:
        raise InputError(f"lights: {p} has {len(s.lights)} lights; at most {MAX_LIGHTS}")
    lights = [Light._from_schema(x, f"lights: {p}: lights[{i}]") for i, x in enumerate(s.lights)]
    ambient: Any = ...
    if "ambient" in s.model_fields_set:
        ambient = None if s.ambient is None else _vec3(s.ambient, f"{p}: ambient", True)
    return lights, ambient
