"""Strict schemas of the JSON files facerelight reads, checked at the file boundary.

Every JSON input (a lights file, a camera, an asset's ``params.json``, the
point pairs of ``facerelight calibrate``) is read by :func:`read_json` and
checked against a pydantic model here; the rest of the package keeps its own
types (:class:`~facerelight.lights.Light`, :class:`~facerelight.camera.Camera`,
...), which the loaders build from the checked values.

What is refused, each with the file and the JSON path of the bad value:

* a file too large for what it holds (checked before reading it), one that is
  not UTF-8 text (a binary file), one nested deeper than :data:`MAX_DEPTH`;
* ``NaN``, ``Infinity`` (which Python's json module accepts) and numbers that
  overflow a float;
* unknown keys, with the nearest valid name (``did you mean 'ambient'?``);
* a value of the wrong type: no strings for numbers, no booleans for numbers
  or integers, no floats for integers, no numbers for booleans;
* lists of the wrong length, values out of range;
* numbers that fit a float32 but would overflow the renderer's products:
  a light's power, colour and ambient (and an asset's colours) over
  :data:`~facerelight._checks.MAX_LIGHT_VALUE`, positions, directions and a
  camera's K and t over :data:`~facerelight._checks.MAX_COORDINATE`.

This module has no ``from __future__ import annotations``: pydantic reads the
annotations at run time, and ``X | None`` is not valid there on Python 3.9.
"""

import difflib
import json
import math
import os
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, TypeVar

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .._checks import BOUND_REASON, MAX_COORDINATE, MAX_LIGHT_VALUE
from .._paths import require_file
from ..errors import InputError

__all__ = [
    "MAX_DEPTH",
    "MAX_BYTES",
    "read_json",
    "validate",
    "plain",
    "LightSchema",
    "LightsFile",
    "CameraSchema",
    "PairsFile",
    "ParamsFile",
    "load_pairs",
    "read_ljson",
]

MAX_DEPTH = 32
"""Deepest nesting of lists and objects accepted in any JSON input (valid
files have at most 6 levels: a point in menpo LJSON; 4 in params.json)."""

MiB = 1 << 20
MAX_BYTES = {
    # At most 8 lights: a pretty-printed lights file is about 2 KB.
    "lights": 1 * MiB,
    # A camera is about 1 KB.
    "camera": 1 * MiB,
    # About 50 bytes a pair: tens of thousands of pairs.
    "pairs": 4 * MiB,
    # An acquired asset's params.json is about 4 KB.
    "asset": 4 * MiB,
    # menpo LJSON: 68 landmarks are about 10 KB; dense sets of thousands fit.
    "landmarks": 8 * MiB,
}
"""Largest file accepted for each kind of JSON input, checked before reading."""


# -- reading -----------------------------------------------------------------


class _Constant(str):
    """A ``NaN``/``Infinity``/``-Infinity`` literal as written, kept (rather
    than turned into a float) so that the check can name where it stands."""


def _key(key: Any) -> str:
    """A key as written in a message: escaped, never over a line."""
    return json.dumps(str(key))[1:-1][:40]


def _json_path(path: tuple[Any, ...]) -> str:
    """``lights[2].power``; a key that is not a plain name as ``["a b"]``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif str(part).isidentifier():
            out += f".{part}" if out else str(part)
        else:
            out += f'["{_key(part)}"]'
    return out


def _show(value: Any, limit: int = 60) -> str:
    """A value as JSON would write it, cut to ``limit`` characters."""
    if isinstance(value, _Constant):
        return str(value)
    try:
        text = json.dumps(value, default=repr)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_unicode(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:  # "\ud800" in JSON gives a lone surrogate
        return False
    return True


class _DuplicateKey(Exception):
    pass


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object; a key given twice (json keeps the last) is refused."""
    d = dict(pairs)
    if len(d) != len(pairs):
        seen: set[str] = set()
        for k, _ in pairs:
            if k in seen:
                raise _DuplicateKey(k)
            seen.add(k)
    return d


def _int(text: str) -> Any:
    """Integers as json reads them, but one of more than 19 characters becomes a
    float (infinite past 1e308, then refused): int() refuses over 4300 digits
    with a ValueError, and no valid input holds such an integer."""
    return int(text) if len(text) <= 19 else float(text)


def _check_tree(doc: Any) -> Optional[str]:
    """The first problem no schema can see: nesting deeper than MAX_DEPTH, a
    NaN or infinity, a lone surrogate. One pass over iterators, one per level
    (no recursion, memory bounded by the depth), the path kept as a list."""
    stack: list[Any] = [iter(((None, doc),))]
    path: list[Any] = []  # path[i]: the key of the current item at depth i + 1
    while stack:
        depth = len(stack) - 1  # of the items of stack[-1]
        for key, value in stack[-1]:
            if depth:
                del path[depth - 1 :]
                path.append(key)
            if depth > MAX_DEPTH:
                return f"{_json_path(tuple(path[:3]))}...: nested deeper than {MAX_DEPTH} levels"
            kind = type(value)
            if kind is list:
                if value:
                    stack.append(iter(enumerate(value)))
                    break
            elif kind is dict:
                for k in value:
                    if isinstance(k, str) and not k.isascii() and not _is_unicode(k):
                        at = _json_path(tuple(path[:depth]))
                        return (
                            f"{at + ': ' if at else ''}a key with a lone surrogate "
                            f"({_key(k)}): not valid Unicode"
                        )
                if value:
                    stack.append(iter(value.items()))
                    break
            elif kind is _Constant or kind is float or kind is str:
                at = _json_path(tuple(path[:depth]))
                at = f"{at}: " if at else ""
                if kind is _Constant:
                    return f"{at}expected a finite number, got {value} (which is not valid JSON)"
                if kind is float and not math.isfinite(value):
                    return f"{at}expected a finite number, got one too large for a 64-bit float"
                if kind is str and not value.isascii() and not _is_unicode(value):
                    return f"{at}a string with a lone surrogate ({_show(value)}): not valid Unicode"
        else:
            stack.pop()
    return None


def read_json(
    path: "str | os.PathLike[str]",
    what: str,
    *,
    max_bytes: Optional[int] = None,
    error: type[Exception] = InputError,
) -> tuple[Path, Any]:
    """The path and the parsed contents of the JSON file ``path``, a ``what``.

    A missing file is a FileNotFoundError; a folder, a file over ``max_bytes``
    (default: ``MAX_BYTES[what]``), a binary file, invalid JSON, nesting
    deeper than :data:`MAX_DEPTH`, NaN or infinity are ``error`` (InputError
    unless told), with ``what`` and the path in the message."""
    try:
        p = require_file(path, what)
    except InputError as e:
        raise error(str(e)) from e
    limit = MAX_BYTES[what] if max_bytes is None else max_bytes
    try:
        size = p.stat().st_size
        if size <= limit:
            with open(p, "rb") as f:
                raw = f.read(limit + 1)  # a file growing since stat() is still bounded
    except OSError as e:  # a read error (EIO) names no file of its own
        raise error(f"{what}: could not read {p} ({e.strerror or e})") from e
    if size > limit:
        raise error(f"{what}: {p} is {size / MiB:.1f} MiB, over the limit of {limit / MiB:g} MiB")
    if len(raw) > limit:
        raise error(f"{what}: {p} is over the limit of {limit / MiB:g} MiB")
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark is allowed
    except UnicodeDecodeError as e:
        raise error(
            f"{what}: {p} is not JSON text (not UTF-8 at byte {e.start}: a binary file?)"
        ) from None
    if "\x00" in text:
        raise error(f"{what}: {p} is not JSON text (it holds NUL bytes: a binary file?)")
    try:
        doc = json.loads(text, parse_constant=_Constant, parse_int=_int, object_pairs_hook=_object)
    except json.JSONDecodeError as e:
        raise error(f"{what}: {p} is not valid JSON: {e}") from None
    except _DuplicateKey as e:
        raise error(f"{what}: {p}: key '{_key(e.args[0])}' given twice in one object") from None
    except RecursionError:
        raise error(f"{what}: {p}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as e:  # any other refusal of json's own
        raise error(f"{what}: {p} is not valid JSON: {e}") from None
    problem = _check_tree(doc)
    if problem is not None:
        raise error(f"{what}: {p}: {problem}")
    return p, doc


# -- checking ----------------------------------------------------------------


def plain(value: Any) -> Any:
    """``value`` as JSON would give it: tuples and NumPy arrays as lists, NumPy
    scalars as Python ones (for dicts built in Python rather than read)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if callable(tolist) and type(value).__module__ == "numpy":
        return plain(tolist())
    return value


_TYPES = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "string_type": "a string",
    "list_type": "a list",
    "dict_type": "an object",
    "model_type": "an object",
    "model_attributes_type": "an object",
}


def _describe(err: Any) -> str:
    """One pydantic error as ``json.path: what was expected, got what``."""
    kind, loc, ctx = err["type"], tuple(err["loc"]), err.get("ctx") or {}
    got = _show(err.get("input"))
    if kind == "missing":
        parent = _json_path(loc[:-1])
        return f"{parent + ': ' if parent else ''}missing key '{_key(loc[-1])}'"
    if kind == "unknown_key":
        # Raised by _Schema._known_keys at the object's location.
        parent = _json_path(loc)
        return f"{parent + ': ' if parent else ''}unknown key '{ctx['key']}'{ctx['hint']}"
    where = _json_path(loc)
    at = f"{where}: " if where else ""  # nothing for the whole document
    if kind in _TYPES:
        return f"{at}expected {_TYPES[kind]}, got {got}"
    if kind == "finite_number":
        return f"{at}expected a finite number, got {got}"
    if kind in ("greater_than_equal", "greater_than", "less_than_equal", "less_than"):
        sign = {"greater_than_equal": ">=", "greater_than": ">"}.get(kind) or (
            "<=" if kind == "less_than_equal" else "<"
        )
        bound = f"{next(iter(ctx.values())):g}"
        return f"{at}expected a number {sign} {bound}, got {got}"
    if kind == "literal_error":
        return f"{at}expected {ctx.get('expected')}, got {got}"
    if kind == "too_short":
        return f"{at}at least {ctx.get('min_length')} items, got {ctx.get('actual_length')}"
    if kind == "too_long":
        return f"{at}at most {ctx.get('max_length')} items, got {ctx.get('actual_length')}"
    msg = str(err.get("msg", kind))
    # Our own checks (PydanticCustomError, ValueError) say what is expected.
    msg = msg.removeprefix("Value error, ")
    return f"{at}{msg}"


def validate(model: type["_M"], doc: Any, prefix: str, error: type[Exception] = InputError) -> "_M":
    """``doc`` checked against ``model``; the first problem is an ``error``
    whose message starts with ``prefix`` (what and which file)."""
    problem = _check_tree(doc)
    if problem is not None:
        raise error(f"{prefix}: {problem}")
    try:
        return model.model_validate(doc)
    except ValidationError as e:
        errors = e.errors()
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise error(f"{prefix}: {_describe(errors[0])}{more}") from None


class _Schema(BaseModel):
    """Strict: no unknown keys, no coercion (strings, booleans), finite numbers."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            known = list(cls.model_fields)
            for key in data:
                if key not in known:
                    close = difflib.get_close_matches(str(key), known, n=1)
                    hint = (
                        f"; did you mean '{close[0]}'?"
                        if close
                        else f"; expected one of {', '.join(repr(k) for k in known)}"
                    )
                    raise PydanticCustomError(
                        "unknown_key", "unknown key {key}{hint}", {"key": _key(key), "hint": hint}
                    )
        return data


_M = TypeVar("_M", bound=BaseModel)


def _length(n: int) -> Any:
    def check(value: Any) -> Any:
        if isinstance(value, list) and len(value) != n:
            raise PydanticCustomError(
                "length",
                "expected {n} items, got {actual}",
                {"n": n, "actual": len(value)},
            )
        return value

    return BeforeValidator(check)


# Stop a list at its first bad item: a file of a million bad items gives one
# error, not a million (gigabytes of them).
_FAST = Field(fail_fast=True)


def _at_most(limit: float, of: str) -> Any:
    """A number's magnitude at most ``limit`` (``of``: what is bounded, for
    the message, which says the bound and why)."""

    def check(v: float) -> float:
        if abs(v) > limit:
            raise PydanticCustomError(
                "bound",
                "{v} is over the bound of {limit} on {of}: {why}",
                {"v": f"{v:g}", "limit": f"{limit:g}", "of": of, "why": BOUND_REASON},
            )
        return v

    return AfterValidator(check)


Number = float  # strict: int or float, never a string or a boolean; finite
NonNegative = Annotated[float, Field(ge=0)]
Positive = Annotated[float, Field(gt=0)]
PositiveInt = Annotated[int, Field(gt=0)]
# A coordinate (a position, a direction, a camera's K and t), and a light's
# power or colour channel: bounded so that no product of them overflows.
Coordinate = Annotated[float, _at_most(MAX_COORDINATE, "positions, directions and camera entries")]
LightValue = Annotated[
    float, Field(ge=0), _at_most(MAX_LIGHT_VALUE, "powers, colours and ambients")
]
Vec2 = Annotated[list[Number], _FAST, _length(2)]
Vec3 = Annotated[list[Coordinate], _FAST, _length(3)]
Colour = Annotated[list[LightValue], _FAST, _length(3)]
Mat3 = Annotated[list[Vec3], _FAST, _length(3)]


# -- lights ------------------------------------------------------------------


class LightSchema(_Schema):
    position: Optional[Vec3] = None
    direction: Optional[Vec3] = None
    color: Colour = [1.0, 1.0, 1.0]
    power: LightValue = 1.0
    ambient: Colour = [0.0, 0.0, 0.0]
    casts_shadow: bool = True
    # The source's angular radius seen from the face (facerelight.Light).
    size_deg: NonNegative = 0.0

    @model_validator(mode="after")
    def _placed(self) -> "LightSchema":
        if self.position is None and self.direction is None:
            raise PydanticCustomError(
                "light", "needs a position (point light) or a direction (directional light)"
            )
        return self

    @field_validator("direction")
    @classmethod
    def _non_zero(cls, v: Optional[list[float]]) -> Optional[list[float]]:
        if v is not None and not any(v):
            raise PydanticCustomError("direction", "must be non-zero, got [0, 0, 0]")
        return v


class LightsFile(_Schema):
    lights: Annotated[list[LightSchema], _FAST]
    ambient: Optional[Colour] = None


# -- cameras -----------------------------------------------------------------


def _one_row(value: Any) -> Any:
    """OpenCV writes distortion as one row, [[k1, k2, p1, p2, k3]]: flattened."""
    if isinstance(value, list) and len(value) == 1 and isinstance(value[0], list):
        return value[0]
    return value


class CameraSchema(_Schema):
    image_size: Annotated[list[PositiveInt], _FAST, _length(2)]
    K: Mat3
    R: Mat3
    t: Vec3
    units: Optional[str] = None
    convention: Optional[str] = None
    reprojection_rms_px: Optional[NonNegative] = None
    dist_coeffs: Optional[
        Annotated[list[Number], _FAST, Field(max_length=14), BeforeValidator(_one_row)]
    ] = None

    @field_validator("dist_coeffs")
    @classmethod
    def _no_distortion(cls, v: Optional[list[float]]) -> Optional[list[float]]:
        # Every stage (acquisition's projection of the photo onto the scan, the
        # renderer, calibrate) is a pinhole camera: refuse distortion rather
        # than ignore it.
        if v is not None and any(v):
            raise PydanticCustomError(
                "distortion",
                "lens distortion {v} is not supported: undistort the photograph and the "
                "probe first (e.g. cv2.undistort with these coefficients) and give the "
                "camera with no dist_coeffs (or all zeros)",
                {"v": _show(v)},
            )
        return v


# -- calibration pairs -------------------------------------------------------


class PairsFile(_Schema):
    points_3d: Annotated[list[Vec3], _FAST]
    points_2d: Annotated[list[Vec2], _FAST]
    units: Optional[str] = None

    @model_validator(mode="after")
    def _paired(self) -> "PairsFile":
        if len(self.points_3d) != len(self.points_2d):
            raise PydanticCustomError(
                "pairs",
                "points_3d has {a} points and points_2d {b}; expected one pixel per point",
                {"a": len(self.points_3d), "b": len(self.points_2d)},
            )
        return self


def load_pairs(path: "str | os.PathLike[str]") -> PairsFile:
    """The point pairs of ``facerelight calibrate --pairs``, checked."""
    p, doc = read_json(path, "pairs")
    return validate(PairsFile, doc, f"pairs: {p}")


# -- an asset's params.json --------------------------------------------------


class MaterialSchema(_Schema):
    diffuse_rgb: Colour
    ambient_rgb: Optional[Colour] = None
    specular_intensity: NonNegative
    shininess: NonNegative


class FlashSchema(_Schema):
    position: Vec3
    direction: Vec3
    color: Colour
    power: Number = 1.0
    attenuation_distance: NonNegative = 0.0

    @field_validator("power")
    @classmethod
    def _unit(cls, v: float) -> float:
        if v != 1.0:
            raise PydanticCustomError(
                "flash_power",
                "expected 1 (the flash is the unit of light intensity), got {v}",
                {"v": v},
            )
        return v


class ShadingSchema(_Schema):
    # The skin model (facerelight.shading); absent: Phong, as format_version 1.
    specular_model: Literal["phong", "ggx"] = "phong"
    diffuse_model: Literal["lambert", "burley"] = "lambert"
    roughness: Positive = 0.3
    f0: NonNegative = 0.028
    # The detail tints the diffuse terms only (Material.untinted_specular);
    # absent: it tints the whole colour, as the files written before it.
    untinted_specular: bool = False
    untinted_knee: NonNegative = 0.0


class ReflectanceMapSchema(_Schema):
    file: Literal["reflectance_map.exr"] = "reflectance_map.exr"
    res_deg: Positive = 1.0


class FilesSchema(_Schema):
    mesh: Literal["mesh.obj"] = "mesh.obj"
    detail: Literal["detail.exr"] = "detail.exr"


class ParamsFile(_Schema):
    format_version: int
    # The mark of an asset written by facerelight (outputs.WRITTEN_BY); assets
    # of earlier releases lack it.
    written_by: Optional[Literal["facerelight"]] = None
    material: MaterialSchema
    flash: FlashSchema
    ambient_rgb: Colour
    eyes: Optional[Annotated[list[Vec3], _FAST]] = None
    camera: CameraSchema
    reflectance_map: Optional[ReflectanceMapSchema] = None
    files: Optional[FilesSchema] = None
    # format_version 2: the skin model when it is not Phong.
    shading: Optional[ShadingSchema] = None
    # The acquisition's report, for people: any JSON object (finite numbers).
    acquisition: Optional[dict[str, Any]] = None


# -- menpo LJSON landmarks ---------------------------------------------------
# A format of another project: its other fields (connectivity, ...) are
# ignored, but what is read is checked as strictly as our own files.


class _Open(BaseModel):
    model_config = ConfigDict(extra="ignore", strict=True, allow_inf_nan=False)


class _LjsonPoints(_Open):
    points: Annotated[list[Optional[Vec3]], _FAST]  # null: a missing point


class _LjsonLabel(_Open):
    label: str
    mask: Annotated[list[Annotated[int, Field(ge=0)]], _FAST]


class _LjsonGroup(_Open):
    landmarks: _LjsonPoints
    labels: Annotated[list[_LjsonLabel], _FAST] = []


class _LjsonV3(_Open):
    groups: Annotated[dict[str, Any], Field(min_length=1)]


def read_ljson(
    path: "str | os.PathLike[str]",
) -> tuple[Path, list[Optional[list[float]]], list[tuple[str, list[int]]]]:
    """The points (None where missing) and the labelled groups of a menpo
    LJSON file: version 3 (the first of its groups) or version 2."""
    p, doc = read_json(path, "landmarks")
    prefix = f"landmarks: {p}"
    if isinstance(doc, dict) and "groups" in doc:  # version 3
        groups = validate(_LjsonV3, doc, prefix).groups
        name, first = next(iter(groups.items()))
        group = validate(_LjsonGroup, first, f"{prefix}: {_json_path(('groups', name))}")
    else:  # version 2: the group's fields at the top level
        group = validate(_LjsonGroup, doc, prefix)
    return p, group.landmarks.points, [(x.label, x.mask) for x in group.labels]
