"""3D facial landmarks in menpo's LJSON format (versions 2 and 3).

Only what the pipeline needs: the points and the named groups, with the eyes
(``leye``/``reye`` or ``left_eye``/``right_eye``), the brows and the mouth.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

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
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"landmarks: no such file: {p}")
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise InputError(f"landmarks: {p} is not valid JSON: {e}") from e
        try:
            if "groups" in d:  # version 3: several groups, take the first
                group = next(iter(d["groups"].values()))
                pts, labels = group["landmarks"]["points"], group.get("labels", [])
            else:  # version 2
                pts, labels = d["landmarks"]["points"], d.get("labels", [])
            points = np.array([[np.nan] * 3 if q is None else q for q in pts], dtype=np.float64)
        except (KeyError, TypeError, ValueError, StopIteration) as e:
            raise InputError(f"landmarks: {p} is not menpo LJSON: {e}") from e
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"landmarks: expected 3D points, got shape {points.shape}")
        groups: dict[str, NDArray[np.intp]] = {}
        for label in labels:
            name = _ALIASES.get(label["label"], label["label"])
            idx = np.asarray(label["mask"], dtype=np.intp)
            if idx.size and (idx.min() < 0 or idx.max() >= len(points)):
                raise InputError(f"landmarks: group {name} refers past the last point")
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
