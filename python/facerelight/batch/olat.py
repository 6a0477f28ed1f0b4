"""One-light-at-a-time (OLAT) bases, as a light stage records them.

A basis is the face drawn under each of N white directional lights of
intensity 1 (flash units), no ambient, spread evenly over the sphere on a
Fibonacci lattice (:func:`fibonacci_directions`). Light adds linearly, so
the face under any lighting is ``sum_i w_i OLAT_i`` (linear RGB), with
``w_i`` the RGB intensity that lighting sends from around direction i.

For an environment map the weights (:func:`olat_weights`) are its radiance
integrated over each direction's Voronoi cell on the sphere (the map's
pixels nearest to that direction), in steradians: what a light stage does
when it plays an environment back. A directional light gives its whole
intensity to its nearest direction.

``facerelight batch --olat N`` writes ``olat-000.exr`` ... and
``directions.json`` in each asset's output folder; :func:`olat_relight`
reads such a folder (or takes an :class:`OlatBasis`) and relights it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._checks import check_number
from ..errors import InputError
from ..lights import Light

__all__ = [
    "OlatBasis",
    "fibonacci_directions",
    "olat_lights",
    "olat_weights",
    "olat_relight",
    "load_olat_basis",
    "olat_condition",
    "DIRECTIONS_FILE",
]

DIRECTIONS_FILE = "directions.json"
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def olat_condition(i: int) -> str:
    """The condition name (and file stem) of basis image `i`."""
    return f"olat-{i:03d}"


def fibonacci_directions(n: int) -> NDArray[np.float64]:
    """`n` unit directions (n, 3) spread evenly over the sphere (a Fibonacci
    lattice in the world frame, +y up): direction i at height
    y = 1 - (2i + 1) / n, turned by the golden angle from the one before."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"olat: expected a number of directions >= 1, got {n!r}")
    i = np.arange(int(n), dtype=np.float64)
    y = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(np.maximum(0.0, 1.0 - y * y))
    phi = i * _GOLDEN_ANGLE
    return np.stack([r * np.sin(phi), y, r * np.cos(phi)], axis=1)


def olat_lights(directions: Any) -> list[Light]:
    """One white directional light of intensity 1, casting shadows, per direction."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    return [Light(direction=tuple(float(v) for v in row), power=1.0) for row in d]  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class OlatBasis:
    """The images (N, H, W, C) float32 linear RGB(A) of a face under each of
    N `directions` (N, 3)."""

    directions: NDArray[np.float64]
    images: NDArray[np.float32]

    def __post_init__(self) -> None:
        d = np.asarray(self.directions, dtype=np.float64)
        im = np.asarray(self.images, dtype=np.float32)
        if d.ndim != 2 or d.shape[1] != 3 or len(d) == 0:
            raise InputError(f"basis: expected (N, 3) directions, got shape {d.shape}")
        if im.ndim != 4 or im.shape[0] != len(d) or im.shape[3] not in (3, 4):
            raise InputError(
                f"basis: expected ({len(d)}, H, W, 3 or 4) images for {len(d)} directions, "
                f"got shape {im.shape}"
            )
        object.__setattr__(self, "directions", d)
        object.__setattr__(self, "images", im)


def _unit(directions: Any) -> NDArray[np.float64]:
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if len(d) == 0 or not np.all(np.isfinite(d)) or np.any(norm == 0):
        raise InputError("directions: expected (N, 3) finite, non-zero directions")
    return d / norm


def _env_directions(h: int, w: int, rotate_deg: float) -> tuple[NDArray, NDArray]:
    """Per pixel of an (h, w) map: the unit direction (h*w, 3) and its solid
    angle (h*w,), in the convention of :mod:`facerelight.environment_lights`
    (the map turned by `rotate_deg`, as the core turns it)."""
    d_phi = 2.0 * math.pi / w
    phi = d_phi * (np.arange(w) + 0.5) - math.pi + math.radians(rotate_deg)
    v = np.arange(h, dtype=np.float64)
    top = math.pi / 2 - math.pi * v / h
    bottom = math.pi / 2 - math.pi * (v + 1) / h
    theta = math.pi / 2 - math.pi * (v + 0.5) / h
    solid = (np.sin(top) - np.sin(bottom)) * d_phi
    ct, st = np.cos(theta)[:, None], np.sin(theta)[:, None]
    dirs = np.stack(
        np.broadcast_arrays(ct * np.sin(phi)[None, :], st, ct * np.cos(phi)[None, :]), axis=-1
    )
    return dirs.reshape(-1, 3), np.repeat(solid, w)


def _nearest(points: NDArray, directions: NDArray, block: int = 1 << 16) -> NDArray[np.intp]:
    out = np.empty(len(points), dtype=np.intp)
    for s in range(0, len(points), block):
        out[s : s + block] = np.argmax(points[s : s + block] @ directions.T, axis=1)
    return out


def olat_weights(
    directions: Any, env: Any, rotate_deg: float = 0.0, exposure_ev: float = 0.0
) -> NDArray[np.float64]:
    """The RGB weight (N, 3) of each basis direction under `env`.

    `env` is an environment map (a path or an (H, W, 3) array, see
    :mod:`facerelight.environment_lights`; turned by `rotate_deg` about +y
    and scaled by 2^`exposure_ev`): each weight is the map's radiance
    integrated over the direction's Voronoi cell. Or `env` is a list of
    directional :class:`~facerelight.Light` s: each adds its intensity to
    its nearest direction (exactly the light, for lights on the lattice)."""
    d = _unit(directions)
    rot = check_number(rotate_deg, "rotate_deg")
    ev = check_number(exposure_ev, "exposure_ev")
    if not math.isfinite(rot) or not abs(ev) <= 64:
        raise InputError(
            f"olat: expected a finite rotate_deg and |exposure_ev| <= 64, got {rot}, {ev}"
        )
    w = np.zeros((len(d), 3))
    if isinstance(env, list):
        for i, light in enumerate(env):
            if not isinstance(light, Light) or light.direction is None or light.is_point:
                raise InputError(f"env[{i}]: expected a directional facerelight.Light")
            k = int(_nearest(_unit(light.direction), d)[0])
            w[k] += light.intensity
        return w
    from ..environment_lights import _env_array

    a = _env_array(env).astype(np.float64)
    h, wd = a.shape[:2]
    if h == 0 or wd == 0:
        raise InputError(f"env: expected a non-empty map, got shape {a.shape}")
    dirs, solid = _env_directions(h, wd, rot)
    cell = _nearest(dirs, d)
    radiance = a.reshape(-1, 3) * solid[:, None] * 2.0**ev
    for c in range(3):
        w[:, c] = np.bincount(cell, weights=radiance[:, c], minlength=len(d))
    return w


def load_olat_basis(folder: str | os.PathLike[str]) -> OlatBasis:
    """The basis written by ``facerelight batch --olat N`` in one asset's
    output `folder`: ``directions.json`` and its ``olat-XXX`` images."""
    from ..io.images import read_linear

    f = Path(folder)
    directions = read_directions(f / DIRECTIONS_FILE)
    images = np.stack([read_linear(p, "basis") for p in basis_files(f, len(directions))])
    return OlatBasis(directions, images)


def read_directions(path: Path) -> NDArray[np.float64]:
    from ..io._schemas import read_json

    p, doc = read_json(path, "basis", max_bytes=64 << 20)
    d = doc.get("directions") if isinstance(doc, dict) else None
    try:
        a = np.asarray(d, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros((0,))
    if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0 or not np.all(np.isfinite(a)):
        raise InputError(f"basis: {p}: expected 'directions', a list of [x, y, z]")
    return a


def basis_files(folder: Path, n: int) -> list[Path]:
    """The image of each of the `n` directions in `folder` (EXR, or PNG)."""
    out = []
    for i in range(n):
        stem = olat_condition(i)
        found = [
            folder / f"{stem}{ext}"
            for ext in (".exr", ".png")
            if (folder / f"{stem}{ext}").is_file()
        ]
        if not found:
            raise FileNotFoundError(f"basis: no image of direction {i} ({stem}.exr) in {folder}")
        out.append(found[0])
    return out


def olat_relight(
    basis: OlatBasis | str | os.PathLike[str],
    env: Any,
    rotate_deg: float = 0.0,
    exposure_ev: float = 0.0,
) -> NDArray[np.float32]:
    """The face of `basis` (an :class:`OlatBasis`, or an asset's output folder
    of ``facerelight batch --olat``) under `env`: ``sum_i w_i OLAT_i`` in
    linear RGB, with the weights of :func:`olat_weights` (an environment
    map, or a list of directional lights). Returns (H, W, C) float32; the
    alpha channel, where there is one, is the basis's coverage."""
    from ..io.images import read_linear

    if isinstance(basis, OlatBasis):
        w = olat_weights(basis.directions, env, rotate_deg, exposure_ev)
        ims = basis.images
        out = np.einsum("nc,nhwc->hwc", w, ims[..., :3].astype(np.float64))
        return _with_alpha(out, ims[0])
    if not isinstance(basis, (str, os.PathLike)):
        raise InputError(
            f"basis: expected an OlatBasis or a folder of olat images, got {type(basis).__name__}"
        )
    folder = Path(basis)
    directions = read_directions(folder / DIRECTIONS_FILE)
    w = olat_weights(directions, env, rotate_deg, exposure_ev)
    acc: NDArray[np.float64] | None = None
    first: NDArray[np.float32] | None = None
    for i, p in enumerate(basis_files(folder, len(directions))):
        im = read_linear(p, "basis")
        if acc is None:
            acc, first = np.zeros(im.shape[:2] + (3,)), im
        elif im.shape[:2] != acc.shape[:2]:
            raise InputError(f"basis: {p} is {im.shape[1]}x{im.shape[0]}; the first image is not")
        acc += im[..., :3] * w[i]
    assert acc is not None and first is not None
    return _with_alpha(acc, first)


def _with_alpha(rgb: NDArray[np.float64], first: NDArray[np.float32]) -> NDArray[np.float32]:
    if first.shape[2] == 4:
        return np.concatenate([rgb, first[..., 3:]], axis=2).astype(np.float32)
    return rgb.astype(np.float32)


def directions_json(directions: NDArray[np.float64]) -> bytes:
    """What ``directions.json`` holds: the lattice, in the world frame, and
    how the basis was drawn."""
    doc = {
        "lattice": "fibonacci",
        "frame": "world (+y up), towards the light",
        "light": "directional, white, intensity 1 (flash units), casts shadows; no ambient",
        "directions": [[float(v) for v in row] for row in directions],
        "files": [olat_condition(i) + ".exr" for i in range(len(directions))],
    }
    return (json.dumps(doc, indent=1) + "\n").encode()
