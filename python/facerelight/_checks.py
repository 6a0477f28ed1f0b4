"""Type checks at the public entry points.

A wrong type (None, a number or bytes for a path, a string for a material,
a list of something other than lights) is refused where the user passed it,
with an :class:`~facerelight.errors.ArgumentTypeError` that names the
argument, instead of a TypeError or AttributeError from deep inside.
"""

from __future__ import annotations

import numbers
import os
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .errors import ArgumentTypeError, InputError

__all__ = [
    "describe",
    "type_error",
    "check_path",
    "check_instance",
    "check_optional",
    "check_path_or",
    "check_image_arg",
    "check_lights",
    "check_size",
    "check_flag",
    "check_choice",
    "check_int",
    "check_number",
    "check_vector",
    "check_radiance",
    "MAX_LIGHT_VALUE",
    "MAX_INTENSITY",
    "MAX_COORDINATE",
    "MAX_RADIANCE",
]

T = TypeVar("T")

# Bounds on the numbers of the inputs. The renderer computes in float32
# (largest 3.4e38): a value that fits there can still overflow once
# multiplied (a light's colour x power, then the material, the detail
# texture, the fall-off, eight lights and the ambient summed; squared
# distances; K (R X + t); the harmonics of a map and its exposure). Each
# bound leaves a factor of 1e10 or more for those products, and is far past
# any real input (the flash is 1; a room measured in micrometres is 1e7 across).
MAX_LIGHT_VALUE = 1e9
"""The largest power, colour channel or ambient channel a lights file (or an
asset's colours) may hold, in flash units: their products stay under
:data:`MAX_INTENSITY`."""
MAX_INTENSITY = MAX_LIGHT_VALUE * MAX_LIGHT_VALUE
"""The largest intensity (colour x power) or ambient of a :class:`Light`."""
MAX_COORDINATE = 1e15
"""The largest magnitude of a position, a direction or a camera's K and t:
a squared distance (3e30) and K (R X + t) stay inside float32."""
MAX_RADIANCE = 1e15
"""The largest radiance of an environment map (times its exposure), in
flash units: the irradiance of a whole sphere of it (4 pi times) stays under
:data:`MAX_INTENSITY`, and its harmonics inside float32."""
BOUND_REASON = "larger values overflow the renderer's float32 arithmetic"

_REPR_CHARS = 40


def describe(value: Any) -> str:
    """What was given, for messages: the type and a short repr."""
    if value is None:
        return "None"
    if value is ...:
        return "Ellipsis"
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    text = repr(value)
    if len(text) > _REPR_CHARS:
        text = text[: _REPR_CHARS - 3] + "..."
    return f"{type(value).__name__} {text}"


def type_error(arg: str, expected: str, value: Any) -> ArgumentTypeError:
    return ArgumentTypeError(f"{arg}: expected {expected}, got {describe(value)}")


def check_path(value: Any, arg: str) -> Path:
    """``value`` as a Path when it is a str or an ``os.PathLike`` of str."""
    if isinstance(value, str):
        if not value:
            raise InputError(f"{arg}: expected a path, got an empty string")
        return Path(value)
    if isinstance(value, os.PathLike):
        fs = os.fspath(value)
        if isinstance(fs, str):
            return Path(fs)
    raise type_error(arg, "a path (str or os.PathLike)", value)


def check_instance(value: Any, arg: str, cls: type[T], expected: str | None = None) -> T:
    if not isinstance(value, cls):
        raise type_error(arg, expected or f"a {cls.__module__.split('.')[0]}.{cls.__name__}", value)
    return value


def check_optional(value: Any, arg: str, cls: type[T], expected: str | None = None) -> T | None:
    return None if value is None else check_instance(value, arg, cls, expected)


def check_path_or(value: Any, arg: str, cls: type[T]) -> T | Path:
    """An instance of ``cls`` as it is, or a path to load it from."""
    if isinstance(value, cls):
        return value
    try:
        return check_path(value, arg)
    except ArgumentTypeError:
        raise type_error(arg, f"a facerelight.{cls.__name__} or a path to one", value) from None


def check_image_arg(value: Any, arg: str) -> Path | Any:
    """A path to an image, or an image as an array of real numbers."""
    if isinstance(value, (str, os.PathLike)):
        return check_path(value, arg)
    if isinstance(value, np.ndarray) and value.dtype.kind in "fiub":
        return value
    if isinstance(value, (list, tuple)):
        return value
    raise type_error(arg, "a path to an image or an array of pixels", value)


def check_lights(value: Any, arg: str = "lights") -> list[Any]:
    """A list (or any iterable but a string or a mapping) of Light objects."""
    from .lights import Light

    if isinstance(value, Light):
        raise type_error(arg, "a list of facerelight.Light (wrap one light in a list)", value)
    if value is None or isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
        raise type_error(arg, "a list of facerelight.Light", value)
    lights = list(value)
    for i, light in enumerate(lights):
        if not isinstance(light, Light):
            raise type_error(f"{arg}[{i}]", "a facerelight.Light", light)
    return lights


def _is_int(v: Any) -> bool:
    return isinstance(v, (numbers.Integral, np.integer)) and not isinstance(v, (bool, np.bool_))


def check_size(value: Any, arg: str = "size") -> tuple[int, int]:
    """(width, height): two positive integers (no floats, no booleans)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise type_error(arg, "(width, height), two integers", value)
    if not all(_is_int(v) for v in value):
        raise type_error(arg, "(width, height) as integers (no floats or booleans)", value)
    w, h = int(value[0]), int(value[1])
    if w <= 0 or h <= 0:
        raise InputError(f"{arg}: width and height must be positive, got {w}x{h}")
    return w, h


def check_flag(value: Any, arg: str) -> bool:
    """True or False (0 and 1 pass too); a string such as "no" is refused
    rather than taken as true."""
    if isinstance(value, (bool, np.bool_)) or (_is_int(value) and value in (0, 1)):
        return bool(value)
    raise type_error(arg, "True or False", value)


def check_flags(**flags: Any) -> None:
    """:func:`check_flag` on each keyword argument, named by its keyword."""
    for arg, value in flags.items():
        check_flag(value, arg)


def check_choice(value: Any, arg: str, choices: tuple[str, ...]) -> str:
    """One of the strings ``choices``: another type is an ArgumentTypeError,
    another string an InputError."""
    if not isinstance(value, str):
        raise type_error(arg, f"one of {choices}", value)
    if value not in choices:
        raise InputError(f"{arg}: expected one of {choices}, got {value!r}")
    return value


def check_int(value: Any, arg: str) -> int:
    """An integer (a float or a boolean is refused)."""
    if not _is_int(value):
        raise type_error(arg, "an integer", value)
    return int(value)


def check_number(value: Any, arg: str) -> float:
    """A real number (a boolean or a string is refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.number)):
        raise type_error(arg, "a number", value)
    return float(value)


def check_vector(value: Any, arg: str) -> Any:
    """Something numpy reads as real numbers: a list, a tuple or an array."""
    if value is None or isinstance(value, (str, bytes, dict)):
        raise type_error(arg, "numbers (a list, a tuple or an array)", value)
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise type_error(arg, "numbers (a list, a tuple or an array)", value) from None
    return a


def check_radiance(radiance: Any, scale: float, what: str, scaled_by: str = "") -> None:
    """Refuse an environment map whose brightest value, times ``scale`` (its
    exposure), is over :data:`MAX_RADIANCE`; ``what`` names the map (its
    flag and file), ``scaled_by`` what gave the scale (" times 2^EV of
    --exposure")."""
    a = np.asarray(radiance)
    peak = float(a.max()) if a.size else 0.0
    # NaN and infinity are the map reader's to refuse, with their own words.
    if np.isfinite(peak) and peak * scale > MAX_RADIANCE:
        fix = "lower the exposure or scale the map down" if scaled_by else "scale the map down"
        raise InputError(
            f"{what}: its brightest value, {peak:g}{scaled_by}, is over the bound of "
            f"{MAX_RADIANCE:g} on radiances ({BOUND_REASON}); {fix}"
        )
