"""HDR environment maps as lights: a few directional lights and a
spherical-harmonic ambient.

An environment is an equirectangular (latitude-longitude) map, twice as wide
as high, linear RGB, read from OpenEXR (half or float) or Radiance HDR, or an
8-bit (or 16-bit) PNG or JPEG panorama, sRGB-encoded; by the file's content,
whatever its name.

**Convention** (the world frame of the captures' ``camera.json``): +y up;
the column u (0 ... W-1) is the azimuth phi = 2 pi (u + 0.5) / W - pi,
measured from +z (the camera's side) towards +x; the row v (0 ... H-1) is
the elevation theta = pi/2 - pi (v + 0.5) / H; the direction towards the
pixel is (cos theta sin phi, sin theta, cos theta cos phi). The image
centre is straight ahead of the face, the left quarter its -x side, the top
row straight up. Maps made for another convention are turned with
``rotate_deg`` (a yaw about +y, from +z towards +x).

**Units: flash units.** A uniform radiance of 1/pi gives every surface the
irradiance of the acquisition flash (1). Maps from elsewhere come in
arbitrary units: ``exposure_ev`` scales them by 2^EV. A PNG or JPEG map is
decoded from sRGB to linear radiance in the same units (a code of 255 is a
radiance of 1) and scaled the same way; it cannot hold more than 1, so a sun
or a lamp in it is clipped (see docs/environments.md).

The extraction (in the Rust core, ``facerelight-core/src/env.rs``): median
cut (Debevec 2005) on a solid-angle-weighted summed-area table of the
radiance above the map's mean, regions gathered into clusters within a
30-degree cone, the ``max_lights`` most powerful clusters as directional
lights (each one's Lambert term is its cluster's irradiance), and the rest
of the map as 9 spherical-harmonic coefficients of irradiance (Ramamoorthi
& Hanrahan 2001), drawn as a normal-dependent ambient: the ambient term of
the frame becomes ``A_m * max(E_SH(n), 0)``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import check_number, check_radiance
from ._paths import require_file
from .errors import InputError
from .lights import MAX_LIGHTS, Light

__all__ = [
    "SHAmbient",
    "EnvLighting",
    "read_env",
    "extract_env",
    "lights_from_env",
    "sh_basis",
    "yaw_matrix",
    "DENSE_LIGHTS",
]

# Lights of a dense extraction (extract_env(dense=True)): the median cut's
# regions, each a light.
DENSE_LIGHTS = 64

# The largest |Y_i| of each basis function over the sphere (sh_basis order).
SH_BASIS_MAX = np.array(
    [0.2820948, 0.4886025, 0.4886025, 0.4886025, 0.5462742, 0.5462742, 0.6307831, 0.5462742,
     0.5462742]
)  # fmt: skip


def sh_basis(normals: Any) -> NDArray[np.float64]:
    """The 9 real spherical harmonics of bands 0-2 at unit vectors (N, 3) of
    the world frame, (N, 9), in the order Y00, Y1-1 (y), Y10 (z), Y11 (x),
    Y2-2 (xy), Y2-1 (yz), Y20 (3z^2 - 1), Y21 (xz), Y22 (x^2 - y^2)."""
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    return np.stack(
        [
            np.full_like(x, 0.282094792),
            0.488602512 * y,
            0.488602512 * z,
            0.488602512 * x,
            1.092548431 * x * y,
            1.092548431 * y * z,
            0.315391565 * (3.0 * z * z - 1.0),
            1.092548431 * x * z,
            0.546274215 * (x * x - y * y),
        ],
        axis=1,
    )


def yaw_matrix(rotate_deg: float) -> NDArray[np.float64]:
    """The rotation of an environment turned by `rotate_deg` about +y (from
    +z towards +x, the convention above): ``R @ d`` is where direction d of
    the map points once turned."""
    r = np.radians(float(rotate_deg))
    c, s = np.cos(r), np.sin(r)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _fibonacci_sphere(n: int) -> NDArray[np.float64]:
    i = np.arange(n) + 0.5
    y = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - y * y)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.sin(phi), y, r * np.cos(phi)], axis=1)


# Directions the harmonics are refitted at when turned (bands 0-2 need 9;
# more make the fit well conditioned and exact to float rounding).
_SH_FIT_DIRECTIONS = _fibonacci_sphere(64)


@dataclass(frozen=True, eq=False)
class SHAmbient:
    """A normal-dependent ambient: 9 spherical-harmonic coefficients (RGB)
    of irradiance in flash units, ``E(n) = sum_i c_i Y_i(n)`` (:func:`sh_basis`).
    Given as the ``ambient`` of :meth:`facerelight.Renderer.render` or
    :func:`facerelight.relight`, the ambient term is ``A_m * max(E(n), 0)``
    per pixel (per vertex with per-vertex lighting)."""

    coefficients: NDArray[np.float32] = field(default_factory=lambda: np.zeros((9, 3), np.float32))

    def __post_init__(self) -> None:
        try:
            c = np.array(self.coefficients, dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise InputError(
                f"ambient: expected 9x3 SH coefficients, got {self.coefficients!r}"
            ) from e
        if c.shape != (9, 3) or not np.all(np.isfinite(c)):
            raise InputError(f"ambient: expected 9x3 finite SH coefficients, got shape {c.shape}")
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)

    def irradiance(self, normals: Any) -> NDArray[np.float64]:
        """E(n) at unit normals (N, 3), (N, 3) RGB, clamped at 0."""
        e = sh_basis(normals) @ self.coefficients.astype(np.float64)
        return np.maximum(e, 0.0)

    def bound(self) -> float:
        """|c0| Y0 + sum |c_i| max |Y_i|: no channel of E exceeds it."""
        return float((np.abs(self.coefficients) * SH_BASIS_MAX[:, None]).sum(axis=0).max())

    def rotated(self, rotate_deg: float) -> SHAmbient:
        """This irradiance turned by `rotate_deg` about +y (see
        :func:`yaw_matrix`): ``E'(R n) = E(n)``. A rotation keeps each band,
        so refitting the turned function at a few dozen directions is exact."""
        d = _SH_FIT_DIRECTIONS
        turned = sh_basis(d @ yaw_matrix(rotate_deg)) @ self.coefficients.astype(np.float64)
        c, *_ = np.linalg.lstsq(sh_basis(d), turned, rcond=None)
        return SHAmbient(c.astype(np.float32))


@dataclass(frozen=True, eq=False)
class EnvLighting:
    """An environment as lights: the directional `lights`, each one's
    `solid_angles` (steradians: the uniform cap that casts shadows as soft
    as its cluster's, 0 for a point; its angular radius is the light's
    ``size_deg``, which soft shadows read, save in a dense extraction,
    whose regions stay points) and the `ambient` of what the lights do not
    carry."""

    lights: list[Light]
    solid_angles: list[float]
    ambient: SHAmbient

    def rotated(self, rotate_deg: float) -> EnvLighting:
        """The same lighting turned by `rotate_deg` about +y: what
        :func:`extract_env` gives for the map turned by that much more (the
        median cut runs on the map's pixel grid, which a yaw does not change,
        so only directions turn), save where float rounding of the turned
        directions settles a near tie of the gathering the other way. A
        turntable extracts once and turns: cheaper, and no light changes
        its cluster from one frame to the next."""
        rot = yaw_matrix(check_number(rotate_deg, "rotate_deg"))
        lights = []
        for light in self.lights:
            x, y, z = (float(v) for v in rot @ np.asarray(light.direction))
            lights.append(replace(light, direction=(x, y, z)))
        return EnvLighting(lights, list(self.solid_angles), self.ambient.rotated(rotate_deg))


# What an environment map's file may be.
_ENV_FORMATS = "an OpenEXR, Radiance HDR, PNG or JPEG map"


def read_env(path: str | os.PathLike[str]) -> NDArray[np.float32]:
    """Reads an environment map as (H, W, 3) linear float32, by the file's
    content whatever its name: OpenEXR (half or float; its first part with
    R, G and B channels) or Radiance HDR, linear; PNG or JPEG (8 or 16 bits),
    sRGB-encoded and decoded to linear (a code of 255 is a radiance of 1).

    The size is checked from the header before any pixel is decoded: every
    part of an EXR file against the pixel budget of every image read
    (:func:`facerelight.io.images.set_max_pixels`, ``FACERELIGHT_MAX_PIXELS``
    or 64 megapixels), the part decoded also against 8192 x 4096 and 2:1.
    Maps that are empty, truncated or corrupt, or hold NaN, infinite or
    negative values are refused too: an :class:`InputError` that names the
    file."""
    # Here, not at the top: the image readers import OpenCV.
    from .io._imagecheck import _other_format, _sniff, inspect_image, max_pixels
    from .io.images import _read_inspected

    p = require_file(path, "env")
    budget = max_pixels()
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise InputError(f"env: could not read {p} ({e.strerror or e})") from e
    if not head:
        raise InputError(f"env: {p} is an empty file; expected {_ENV_FORMATS}")
    if head.startswith(b"#?"):  # Radiance HDR's program type line
        return _read_env_core(p, budget)
    if _sniff(head) is None:
        raise InputError(f"env: {p} is not {_ENV_FORMATS}{_other_format(head)}")
    # Every part of an EXR file, a PNG's chunks or a JPEG's segments, walked
    # before any pixel is decoded.
    info = inspect_image(p, "env", budget)
    if info.format == "EXR":
        return _read_env_core(p, budget)
    try:
        _core.check_env_size(str(p), info.width, info.height, budget)
    except InputError as e:
        raise InputError(f"env: {e}") from None
    return _read_inspected(p, info, "env")


def _read_env_core(p: Path, budget: int) -> NDArray[np.float32]:
    """An OpenEXR or Radiance HDR map, read by the core."""
    from .io._imagecheck import MAX_PIXELS_ENV

    try:
        return np.asarray(_core.read_env(str(p), budget))
    except InputError as e:
        hint = f" (raise it with {MAX_PIXELS_ENV} or --max-pixels)"
        raise InputError(f"env: {e}{hint if 'over the limit of' in str(e) else ''}") from None


def _env_array(env: Any) -> NDArray[np.float32]:
    if isinstance(env, (str, os.PathLike)):
        return read_env(env)
    try:
        a = np.asarray(env, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise InputError(
            f"env: expected a path or an (H, W, 3) array, got {type(env).__name__}"
        ) from e
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise InputError(f"env: expected an (H, W, 3) radiance array, got shape {a.shape}")
    return np.ascontiguousarray(a[:, :, :3])


def extract_env(
    env: Any,
    max_lights: int = 8,
    rotate_deg: float = 0.0,
    exposure_ev: float = 0.0,
    *,
    dense: bool = False,
) -> EnvLighting:
    """`env` (a path or an (H, W, 3) array) as at most `max_lights`
    directional lights (casting shadows) and a spherical-harmonic ambient,
    the map turned by `rotate_deg` about +y and scaled by 2^`exposure_ev`.

    With `dense`, every region of the median cut is a light of its own (up
    to :data:`DENSE_LIGHTS`, more than a frame draws: a reference to measure
    a frame's few lights against, drawn over several frames) instead of the
    regions gathered into 30-degree clusters (up to 8)."""
    most = DENSE_LIGHTS if dense else MAX_LIGHTS
    if isinstance(max_lights, bool) or not isinstance(max_lights, (int, np.integer)):
        raise InputError(f"max_lights: expected an integer 0..{most}, got {max_lights!r}")
    if not 0 <= int(max_lights) <= most:
        raise InputError(f"max_lights: expected 0..{most}, got {max_lights}")
    rot = check_number(rotate_deg, "rotate_deg")
    ev = check_number(exposure_ev, "exposure_ev")
    if not np.isfinite(rot):
        raise InputError(f"rotate_deg: expected a finite angle, got {rot}")
    if not abs(ev) <= 64:
        raise InputError(f"exposure_ev: expected a finite exposure within +-64, got {ev}")
    a = _env_array(env)
    # Every command's environment comes through here: no product of the
    # extraction may overflow float32 (see check_radiance).
    named = f"env: {env}" if isinstance(env, (str, os.PathLike)) else "env"
    check_radiance(a, float(2.0**ev), named, f" times 2^{ev:g} of the exposure" if ev else "")
    raw, sh = _core.env_lights(a, int(max_lights), float(rot), float(2.0**ev), bool(dense))
    lights = []
    solid = []
    for direction, rgb, solid_angle in raw:
        power = max(rgb)
        if power <= 0:
            continue
        d = [float(v) for v in direction]
        c = [float(v) / power for v in rgb]
        lights.append(
            Light(
                direction=(d[0], d[1], d[2]),
                color=(c[0], c[1], c[2]),
                power=float(power),
                casts_shadow=True,
                # A dense region is one of many points that together
                # spread the shadow of its part of the sky: it stays a point.
                size_deg=0.0 if dense else cap_radius_deg(float(solid_angle)),
            )
        )
        solid.append(float(solid_angle))
    return EnvLighting(lights, solid, SHAmbient(np.asarray(sh)))


def cap_radius_deg(solid_angle: float) -> float:
    """The angular radius (degrees) of the spherical cap of `solid_angle`
    steradians, 2 pi (1 - cos r): a region's spread as a light's
    ``size_deg``, held below a hemisphere."""
    cos_r = 1.0 - max(float(solid_angle), 0.0) / (2.0 * math.pi)
    return min(math.degrees(math.acos(max(-1.0, min(1.0, cos_r)))), 89.0)


def lights_from_env(
    env: Any, max_lights: int = 8, rotate_deg: float = 0.0, exposure_ev: float = 0.0
) -> tuple[list[Light], SHAmbient]:
    """``lights, ambient`` of an environment (see :func:`extract_env`):
    pass them to :func:`facerelight.relight` (``relight(face, lights,
    ambient=ambient)``) or :meth:`facerelight.Renderer.render`."""
    out = extract_env(env, max_lights, rotate_deg, exposure_ev)
    return out.lights, out.ambient
