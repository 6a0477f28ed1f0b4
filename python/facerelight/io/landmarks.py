"""3D facial landmarks in menpo's LJSON format (versions 2 and 3).

Only what the pipeline needs: the points and the named groups, with the eyes
(``leye``/``reye`` or ``left_eye``/``right_eye``), the brows and the mouth.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._checks import check_path
from ..errors import InputError

__all__ = ["Landmarks"]

_ALIASES = {
    "leye": "left_eye",
    "reye": "right_eye",
    "leyebrow": "left_eyebrow",
    "reyebrow": "right_eyebrow",
}


@dataclass(frozen=True)
class Landmarks:
    points: NDArray[np.float64]  # (K, 3), NaN rows for missing points
    groups: dict[str, NDArray[np.intp]]

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Landmarks:
        """Reads menpo LJSON (version 2 or 3); a missing file is a
        FileNotFoundError, anything else wrong an InputError naming the file
        and the JSON path of the bad value."""
        from ._schemas import read_ljson

        path = check_path(path, "path")
        p, pts, labels = read_ljson(path)
        points = np.array([[np.nan] * 3 if q is None else q for q in pts], dtype=np.float64)
        if len(points) == 0:
            raise InputError(f"landmarks: {p} holds no points")
        groups: dict[str, NDArray[np.intp]] = {}
        for label, mask in labels:
            name = _ALIASES.get(label, label)
            idx = np.asarray(mask, dtype=np.intp)
            if idx.size and idx.max() >= len(points):
                raise InputError(f"landmarks: {p}: group {name} refers past the last point")
            groups[name] = idx
        return cls(points=points, groups=groups)

    def group(self, name: str) -> NDArray[np.float64] | None:
        idx = self.groups.get(name)
        if idx is None:
            return None
        pts = self.points[idx]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        return pts if len(pts) else None

    def eye_centres(self) -> list[NDArray[np.float64]]:
        """The centre of each eye contour found (left first)."""
        out = []
        for name in ("left_eye", "right_eye"):
            pts = self.group(name)
            if pts is not None:
                out.append(pts.mean(axis=0))
        return out
