"""A batch as items: every asset under every condition.

A *condition* is one lighting: a lights file, an environment map at one
rotation, or one direction of an OLAT basis. Conditions are resolved once,
in the driver (the lights read, the environment turned into lights and an
ambient), so each item the workers get is the asset and the lights alone.
An input that cannot be read (a corrupt asset, a bad map) fails its items,
each recorded in ``errors.jsonl``; the others are drawn.

Names on disk: an asset's output folder is its folder's name (without
``.face``), a condition's file its source's name: ``side30.png`` for
``side30.json``, ``studio-rot90.png`` for ``studio.exr`` turned by 90
degrees, ``olat-007.exr`` for direction 7 of an OLAT basis (always EXR:
a basis is summed in linear light, which an 8-bit PNG would clip).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .manifest import AssetEntry, Manifest
from .olat import fibonacci_directions, olat_condition, olat_lights

__all__ = ["AssetSource", "Condition", "Item", "resolve_conditions", "asset_sources", "items_of"]

# Part of every item's fingerprint: a change to how items are drawn redoes them.
PLAN_VERSION = 1
_SAFE = re.compile(r"[^A-Za-z0-9_.+-]")
CAPTURE_PHOTOS = ("flash.png", "flash.exr", "flash.jpg")
CAPTURE_PROBES = ("probe.png", "probe.exr", "probe.jpg")


def safe_name(text: str) -> str:
    """`text` as a file name: letters, digits and ``_.+-`` only."""
    name = _SAFE.sub("_", text).strip(".") or "_"
    return name[:100]


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        k = seen.get(n, 0) + 1
        seen[n] = k
        out.append(n if k == 1 else f"{n}-{k}")
    return out


@dataclass
class AssetSource:
    """An asset folder, or a capture folder to acquire into one."""

    name: str
    path: str | None
    capture: str | None = None
    mesh: str | None = None
    error: str | None = None
    identity: str = ""

    @property
    def key(self) -> str:
        return f"{self.name}:{self.identity}"

    def ref(self) -> dict[str, Any]:
        """What a worker is given to load the asset."""
        return {"key": self.key, "name": self.name, "path": self.path}


def _default_name(e: AssetEntry) -> str:
    if e.name:
        return safe_name(e.name)
    p = Path(e.path or e.capture or "asset")
    stem = p.name[: -len(".face")] if p.name.endswith(".face") and len(p.name) > 5 else p.name
    return safe_name(stem)


def asset_sources(m: Manifest) -> list[AssetSource]:
    """The manifest's assets, named (uniquely) and told apart: a folder with
    ``params.json`` is an asset, one with a flash photo and a probe a capture."""
    entries = list(m.assets)
    names = _unique([_default_name(e) for e in entries])
    out = []
    for e, name in zip(entries, names):
        if e.capture is not None:
            out.append(AssetSource(name, None, e.capture, e.mesh))
            continue
        p = Path(str(e.path))
        if p.is_dir() and not (p / "params.json").exists() and _is_capture(p):
            out.append(AssetSource(name, None, str(p)))
        else:
            out.append(AssetSource(name, str(p)))
    return out


def _is_capture(folder: Path) -> bool:
    return (
        any((folder / n).is_file() for n in CAPTURE_PHOTOS)
        and any((folder / n).is_file() for n in CAPTURE_PROBES)
        and (folder / "camera.json").is_file()
    )


def asset_identity(folder: Path) -> str:
    """What tells two versions of an asset apart: its params.json and the
    size and time of its other files."""
    h = hashlib.sha256()
    try:
        h.update((folder / "params.json").read_bytes())
        for name in ("mesh.obj", "detail.exr"):
            st = (folder / name).stat()
            h.update(f"{name}:{st.st_size}:{st.st_mtime_ns}".encode())
    except OSError as e:
        h.update(f"unreadable:{e.errno}".encode())
    return h.hexdigest()[:16]


@dataclass
class Condition:
    """One lighting: its name, where it came from, the lights and the ambient
    (``...``: the asset's measured room ambient; None: no ambient)."""

    name: str
    kind: str
    source: str | None
    lights: list[Any] = field(default_factory=list)
    ambient: Any = ...
    rotate_deg: float | None = None
    ext: str | None = None
    error: str | None = None

    def spec(self) -> dict[str, Any]:
        """The condition as JSON: what it draws (for the index and the fingerprint)."""
        amb: Any
        if self.ambient is ...:
            amb = "asset"
        elif self.ambient is None:
            amb = None
        elif hasattr(self.ambient, "coefficients"):
            amb = {"sh": np.asarray(self.ambient.coefficients, dtype=float).tolist()}
        else:
            amb = [float(v) for v in self.ambient]
        return {
            "kind": self.kind,
            "source": self.source,
            "rotate_deg": self.rotate_deg,
            "lights": [asdict(x) for x in self.lights],
            "ambient": amb,
        }


def _one_line(e: BaseException) -> str:
    return " ".join((str(e) or type(e).__name__).split())


def resolve_conditions(m: Manifest) -> tuple[list[Condition], Any]:
    """The manifest's conditions, each resolved (or carrying its error), and
    the OLAT directions (None without ``olat``)."""
    from ..environment_lights import extract_env, read_env
    from ..lights import load_lights

    conds: list[Condition] = []
    stems = _unique([safe_name(Path(p).stem) for p in m.lights])
    for path, stem in zip(m.lights, stems):
        try:
            lights, ambient = load_lights(path)
            conds.append(Condition(stem, "lights", path, lights, ambient))
        except Exception as e:
            conds.append(Condition(stem, "lights", path, error=f"lights: {_one_line(e)}"))
    env_stems = _unique([safe_name(Path(p).stem) for p in m.envs])
    taken = {c.name for c in conds}
    for path, stem in zip(m.envs, env_stems):
        try:
            env: Any = read_env(path)
            error = None
        except Exception as e:
            env, error = None, f"env: {_one_line(e)}"
        for rot in m.env_rotations:
            name = f"{stem}-rot{rot:g}"
            while name in taken:
                name += "_"
            taken.add(name)
            if error is not None:
                conds.append(Condition(name, "env", path, rotate_deg=rot, error=error))
                continue
            try:
                lit = extract_env(env, m.env_lights, rot, m.exposure_ev)
                conds.append(Condition(name, "env", path, lit.lights, lit.ambient, rotate_deg=rot))
            except Exception as ex:
                conds.append(
                    Condition(name, "env", path, rotate_deg=rot, error=f"env: {_one_line(ex)}")
                )
    directions = None
    if m.olat:
        directions = fibonacci_directions(m.olat)
        for i, light in enumerate(olat_lights(directions)):
            conds.append(Condition(olat_condition(i), "olat", None, [light], None, ext=".exr"))
    return conds, directions


@dataclass
class Item:
    """One asset under one condition, and where its image goes."""

    asset: AssetSource
    condition: Condition
    file: str  # relative to the output folder
    fingerprint: str

    @property
    def key(self) -> str:
        return f"{self.asset.name}/{self.condition.name}"


def fingerprint(asset: AssetSource, cond: Condition, settings: dict[str, Any]) -> str:
    doc = {
        "version": PLAN_VERSION,
        "asset": asset.identity,
        "condition": cond.spec(),
        **settings,
    }
    text = json.dumps(doc, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def items_of(assets: list[AssetSource], conds: list[Condition], m: Manifest) -> list[Item]:
    """Every asset under every condition, in that order."""
    settings = {"size": m.size, "preset": m.preset}
    out = []
    for a in assets:
        for c in conds:
            ext = c.ext or (".exr" if m.exr else ".png")
            f = f"{a.name}/{c.name}{ext}"
            out.append(Item(a, c, f, fingerprint(a, c, {**settings, "ext": ext})))
    return out
