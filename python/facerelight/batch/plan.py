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

__all__ = [
    "AssetSource",
    "Condition",
    "Item",
    "asset_sources",
    "condition_names",
    "item_file",
    "items_of",
    "resolve",
    "resolve_conditions",
]

# Part of every item's fingerprint: a change to how items are drawn redoes them.
PLAN_VERSION = 1
_SAFE = re.compile(r"[^A-Za-z0-9_.+-]")
CAPTURE_PHOTOS = ("flash.png", "flash.exr", "flash.jpg")
CAPTURE_PROBES = ("probe.png", "probe.exr", "probe.jpg")


def safe_name(text: str) -> str:
    """`text` as a file name: letters, digits and ``_.+-`` only."""
    name = _SAFE.sub("_", text).strip(".") or "_"
    return name[:100]


def _unique(names: list[str], taken: set[str] | frozenset[str] = frozenset()) -> list[str]:
    """`names` made unique, against each other and every name in `taken`: each
    keeps its own name where it is free (the first of a name given twice),
    and the others take the first free ``NAME-2``, ``NAME-3``, ... So a
    second ``side30`` beside a real ``side30-2`` becomes ``side30-3``."""
    used = set(taken)
    out: list[str | None] = [None] * len(names)
    for i, n in enumerate(names):
        if n not in used:
            used.add(n)
            out[i] = n
    for i, n in enumerate(names):
        if out[i] is None:
            k = 2
            while f"{n}-{k}" in used:
                k += 1
            out[i] = f"{n}-{k}"
            used.add(f"{n}-{k}")
    return [str(n) for n in out]


def prefixed(prefix: str, e: BaseException) -> str:
    """The one-line message of `e` after ``PREFIX:``, said once: messages that
    already start with it (``env: no such file: ...``) are kept as they are."""
    text = _one_line(e)
    return text if text.startswith(f"{prefix}:") else f"{prefix}: {text}"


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
    """The manifest's assets, named (uniquely, and never as one of the batch's
    own files, ``index.jsonl`` ...) and told apart: a folder with
    ``params.json`` is an asset, one with a flash photo and a probe a capture."""
    from .folder import OWN_FILES

    entries = list(m.assets)
    names = _unique([_default_name(e) for e in entries], frozenset(OWN_FILES))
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


def condition_names(m: Manifest) -> list[Condition]:
    """The manifest's conditions, named but not yet read: each lights file,
    each environment at each rotation, each OLAT direction. One name each,
    unique over all of them: the OLAT basis keeps ``olat-NNN`` (its readers
    look for those), and a lights file or a map that would take a name
    already taken gets ``-2``, ``-3``, ..."""
    olat = [olat_condition(i) for i in range(m.olat)]
    taken = set(olat)
    light_names = _unique([safe_name(Path(p).stem) for p in m.lights], taken)
    taken.update(light_names)
    env_stems = _unique([safe_name(Path(p).stem) for p in m.envs])
    env_names = iter(
        _unique([f"{s}-rot{rot:g}" for s in env_stems for rot in m.env_rotations], taken)
    )
    conds = [Condition(n, "lights", p) for p, n in zip(m.lights, light_names)]
    for path in m.envs:
        for rot in m.env_rotations:
            conds.append(Condition(next(env_names), "env", path, rotate_deg=rot))
    conds += [Condition(n, "olat", None, ambient=None, ext=".exr") for n in olat]
    return conds


def resolve_conditions(m: Manifest) -> tuple[list[Condition], Any]:
    """The manifest's conditions (:func:`condition_names`), each resolved or
    carrying its error, and the OLAT directions (None without ``olat``)."""
    conds = condition_names(m)
    return conds, resolve(conds, m)


def resolve(conds: list[Condition], m: Manifest) -> Any:
    """Reads what each of `conds` (of :func:`condition_names`) draws: its
    lights and ambient, or its error. Returns the OLAT directions (None
    without ``olat``)."""
    from ..environment_lights import extract_env, read_env
    from ..lights import load_lights

    # One map held at a time: a map's conditions follow one another.
    env_path: str | None = None
    env: Any = None
    error: str | None = None
    directions = fibonacci_directions(m.olat) if m.olat else None
    lights_of_olat = iter(olat_lights(directions)) if directions is not None else iter(())
    for c in conds:
        if c.kind == "lights":
            try:
                c.lights, c.ambient = load_lights(str(c.source))
            except Exception as e:
                c.error = prefixed("lights", e)
        elif c.kind == "env":
            if c.source != env_path:
                env_path, env, error = c.source, None, None
                try:
                    env = read_env(str(c.source))
                except Exception as e:
                    error = prefixed("env", e)
            if error is not None:
                c.error = error
                continue
            try:
                rot = c.rotate_deg if c.rotate_deg is not None else 0.0
                lit = extract_env(env, m.env_lights, rot, m.exposure_ev)
                c.lights, c.ambient = lit.lights, lit.ambient
            except Exception as ex:
                c.error = prefixed("env", ex)
        else:
            c.lights = [next(lights_of_olat)]
    return directions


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


def _ext(cond: Condition, m: Manifest) -> str:
    return cond.ext or (".exr" if m.exr else ".png")


def item_file(asset: AssetSource, cond: Condition, m: Manifest) -> str:
    """Where the image of `asset` under `cond` goes, relative to the output folder."""
    return f"{asset.name}/{cond.name}{_ext(cond, m)}"


def items_of(assets: list[AssetSource], conds: list[Condition], m: Manifest) -> list[Item]:
    """Every asset under every condition, in that order."""
    settings = {"size": m.size, "preset": m.preset}
    out = []
    for a in assets:
        for c in conds:
            ext = _ext(c, m)
            out.append(Item(a, c, item_file(a, c, m), fingerprint(a, c, {**settings, "ext": ext})))
    if len({i.key for i in out}) != len(out):  # the names above are unique
        raise RuntimeError("batch: two items of one name")
    return out
