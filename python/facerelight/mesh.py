"""Triangle meshes and their validation.

Arrays follow the project's conventions: positions ``(N, 3) float32``,
normals ``(N, 3) float32``, uvs ``(N, 2) float32`` with (0, 0) the top-left
corner of the texture and v growing downwards, indices ``(M, 3) uint32``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import check_path
from ._paths import require_file
from .errors import InputError

__all__ = ["Mesh", "as_float_array", "as_index_array"]

_FLOAT32_MAX = float(np.finfo(np.float32).max)


def as_float_array(
    value: Any, cols: int, what: str, allow_empty: bool = False
) -> NDArray[np.float32]:
    """`value` as a C-contiguous ``(N, cols) float32`` array, or an InputError naming `what`."""
    a = np.asarray(value)
    if a.dtype.kind not in "fiu":
        raise InputError(f"{what}: expected real numbers, got dtype {a.dtype}")
    if a.ndim != 2 or a.shape[1] != cols:
        raise InputError(f"{what}: expected shape (N, {cols}), got {a.shape}")
    if a.shape[0] == 0 and not allow_empty:
        raise InputError(f"{what}: is empty")
    with np.errstate(over="ignore"):  # past float32: inf, said below (no numpy warning)
        out = np.ascontiguousarray(a, dtype=np.float32)
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        problem = (
            f"is past float32's range (at most {_FLOAT32_MAX:.4g})"
            if np.isfinite(a[i]).all()
            else "is not finite"
        )
        raise InputError(f"{what}: row {i} {problem}: {a[i].tolist()} ({int(bad.sum())} rows)")
    return out


def as_index_array(value: Any, n_vertices: int, what: str = "indices") -> NDArray[np.uint32]:
    """`value` as ``(M, 3) uint32`` triangle indices, each below `n_vertices`."""
    a = np.asarray(value)
    if a.dtype.kind not in "iu":
        raise InputError(f"{what}: expected an integer array, got dtype {a.dtype}")
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{what}: expected shape (M, 3), got {a.shape}")
    if a.shape[0] == 0:
        raise InputError(f"{what}: the mesh has no triangles")
    lo, hi = int(a.min()), int(a.max())
    if lo < 0 or hi >= n_vertices:
        raise InputError(
            f"{what}: indices must lie in [0, {n_vertices - 1}] (the vertex count is "
            f"{n_vertices}); found values in [{lo}, {hi}]"
        )
    return np.ascontiguousarray(a, dtype=np.uint32)


# OBJ statements that define one element each, with the name used in messages.
_OBJ_ELEMENTS = {b"v": "vertex", b"vt": "texture coordinate", b"vn": "normal"}
_OBJ_PLURALS = {b"v": "vertices", b"vt": "texture coordinates", b"vn": "normals"}
_OBJ_MIN_VALUES = {b"v": 3, b"vt": 1, b"vn": 3}


def _obj_statements(path: Path) -> Iterator[tuple[int, bytes, list[bytes]]]:
    """(1-based line number, line, words without the comment) of each non-blank line."""
    with path.open("rb") as fh:
        for lineno, raw in enumerate(fh, 1):
            parts = raw.split(b"#", 1)[0].split()
            if parts:
                yield lineno, raw, parts


def _obj_problem(path: Path) -> str | None:
    """The first thing wrong with an OBJ file in the file's own numbering (1-based
    lines, vertices and faces), or None when nothing is found. Two passes, as
    faces may refer to vertices defined after them."""
    if path.stat().st_size == 0:
        return "the file is empty"
    totals = dict.fromkeys(_OBJ_ELEMENTS, 0)
    for lineno, raw, parts in _obj_statements(path):
        if parts[0] not in _OBJ_ELEMENTS:
            continue
        key = parts[0]
        totals[key] += 1
        name = f"{_OBJ_ELEMENTS[key]} {totals[key]}"
        text = raw.decode(errors="replace").strip()
        try:
            values = [float(t) for t in parts[1:]]
        except ValueError:
            return f"line {lineno}: {name} is not a list of numbers: {text!r}"
        if len(values) < _OBJ_MIN_VALUES[key]:
            return (
                f"line {lineno}: {name} has {len(values)} values, expected {_OBJ_MIN_VALUES[key]}"
            )
        if not all(np.isfinite(values)):
            return f"line {lineno}: {name} is not finite: {text!r}"
        if any(abs(v) > _FLOAT32_MAX for v in values):
            # Read as float32, as the renderer takes it: it would be inf.
            return (
                f"line {lineno}: {name} is past float32's range (at most "
                f"{_FLOAT32_MAX:.4g}): {text!r}"
            )
    if totals[b"v"] == 0:
        return "the file defines no vertices ('v' lines)"

    seen = dict.fromkeys(_OBJ_ELEMENTS, 0)  # negative indices count back from here
    faces = 0
    for lineno, _, parts in _obj_statements(path):
        if parts[0] in seen:
            seen[parts[0]] += 1
            continue
        if parts[0] != b"f":
            continue
        faces += 1
        if len(parts) < 4:
            return f"line {lineno}: face {faces} has {len(parts) - 1} corners, expected at least 3"
        for corner in parts[1:]:
            for key, field in zip(_OBJ_ELEMENTS, corner.split(b"/")):
                if key != b"v" and field == b"":
                    continue
                what = _OBJ_ELEMENTS[key]
                try:
                    i = int(field)
                except ValueError:
                    return (
                        f"line {lineno}: face {faces}: {corner.decode(errors='replace')!r} "
                        f"is not a {what} index"
                    )
                n = totals[key]
                resolved = i if i > 0 else seen[key] + 1 + i
                if i == 0 or not 1 <= resolved <= n:
                    relative = f" ({i} counts back from {seen[key]})" if i < 0 else ""
                    return (
                        f"line {lineno}: face {faces} refers to {what} {i}{relative}, but the "
                        f"file has {n} {_OBJ_PLURALS[key] if n != 1 else what} (numbered from 1)"
                    )
    if faces == 0:
        return (
            f"the file has {totals[b'v']} vertices but no faces ('f' lines); "
            "expected a triangle mesh"
        )
    return None


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh; normals are computed when not given."""

    positions: NDArray[np.float32]
    indices: NDArray[np.uint32]
    normals: NDArray[np.float32] | None = None
    uvs: NDArray[np.float32] | None = None

    def __post_init__(self) -> None:
        pos = as_float_array(self.positions, 3, "positions")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "indices", as_index_array(self.indices, len(pos)))
        if self.normals is None:
            from . import _core

            object.__setattr__(self, "normals", _core.vertex_normals(pos, self.indices))
        else:
            normals = as_float_array(self.normals, 3, "normals")
            if len(normals) != len(pos):
                raise InputError(
                    f"normals: expected {len(pos)} rows (one per vertex), got {len(normals)}"
                )
            object.__setattr__(self, "normals", normals)
        if self.uvs is not None:
            uvs = as_float_array(self.uvs, 2, "uvs")
            if len(uvs) != len(pos):
                raise InputError(f"uvs: expected {len(pos)} rows (one per vertex), got {len(uvs)}")
            object.__setattr__(self, "uvs", uvs)

    @property
    def vertex_count(self) -> int:
        """The number of vertices."""
        return int(self.positions.shape[0])

    @property
    def triangle_count(self) -> int:
        """The number of triangles."""
        return int(self.indices.shape[0])

    def with_uvs(self, uvs: ArrayLike) -> Mesh:
        """The same mesh with these texture coordinates, (N, 2)."""
        return Mesh(self.positions, self.indices, self.normals, np.asarray(uvs))

    def simplified(self, target_triangles: int) -> Mesh:
        """A coarser mesh of about `target_triangles` (the paper's "simple"
        model, Fig. 13), by meshopt's edge collapse with the open border kept
        and the texture coordinates preserved; vertices keep their normals."""
        from . import _core

        if int(target_triangles) != target_triangles or target_triangles <= 0:
            raise InputError(
                f"target_triangles: expected a positive integer, got {target_triangles!r}"
            )
        d = _core.simplify(
            self.positions, self.normals, self.uvs, self.indices, int(target_triangles)
        )
        return Mesh(
            d["positions"], d["indices"], d["normals"], d["uvs"] if self.uvs is not None else None
        )

    @property
    def bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The corners (min, max) of the axis-aligned bounding box."""
        return self.positions.min(axis=0), self.positions.max(axis=0)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Mesh:
        """Loads OBJ (in Rust) or any format trimesh reads (PLY, STL, OFF, GLB...)."""
        p = require_file(check_path(path, "path"), "mesh")
        if p.suffix.lower() == ".obj":
            from . import _core

            try:
                d = _core.load_obj(str(p))
            except InputError as e:
                # The core's reader renumbers vertices and knows no lines:
                # say what is wrong in the file's own terms when that can be found.
                problem = _obj_problem(p)
                if problem is None:
                    raise
                raise InputError(f"mesh: {p}: {problem}") from e
            uvs = d["uvs"] if np.any(d["uvs"]) else None
            return _with_area(cls(d["positions"], d["indices"], d["normals"], uvs), p)
        import trimesh

        try:
            loaded = trimesh.load(str(p), force="mesh", process=False)
        except Exception as e:  # trimesh raises many kinds on bad files
            raise InputError(f"mesh: could not read {p}: {e}") from e
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise InputError(f"mesh: {p} holds no triangles")
        uvs = None
        visual = getattr(loaded, "visual", None)
        if visual is not None and getattr(visual, "uv", None) is not None:
            uv = np.asarray(visual.uv, dtype=np.float32)
            uvs = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)
        try:
            mesh = cls(np.asarray(loaded.vertices), np.asarray(loaded.faces), None, uvs)
        except InputError as e:
            raise InputError(f"mesh: {p}: {e}") from e
        return _with_area(mesh, p)

    def save_obj(self, path: str | os.PathLike[str], mtl_name: str | None = None) -> None:
        """Writes an OBJ with normals and (v-up) texture coordinates."""
        p = Path(path)
        lines = ["# facerelight mesh"]
        if mtl_name:
            lines += [f"mtllib {mtl_name}", "usemtl detail"]
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.positions]
        assert self.normals is not None
        lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in self.normals]
        idx = self.indices.astype(np.int64) + 1
        if self.uvs is not None:
            lines += [f"vt {u:.7f} {1.0 - v:.7f}" for u, v in self.uvs]
            lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in idx]
        else:
            lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in idx]
        p.write_text("\n".join(lines) + "\n")


def _with_area(mesh: Mesh, p: Path) -> Mesh:
    """``mesh``, refused when none of its triangles has an area: nothing of it
    can be seen, and a camera framed on it divides by its size of 0."""
    tri = mesh.positions.astype(np.float64)[mesh.indices.reshape(-1, 3)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if not np.any(cross):
        n = len(tri)
        raise InputError(
            f"mesh: {p}: {'its triangle has' if n == 1 else f'all {n} triangles have'} no "
            "area (their corners coincide or lie on one line)"
        )
    return mesh
