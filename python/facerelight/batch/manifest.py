"""The batch manifest: what a ``facerelight batch`` run draws, as one file.

A manifest is JSON or YAML (by its extension: ``.json``, ``.yaml``,
``.yml``), checked strictly as every other input file (unknown keys,
strings for numbers, NaN are refused with the file and the key)::

    assets:                       # at least one
      - me.face                   # an asset folder (facerelight acquire -o)
      - capture: caps/anna        # a capture folder, acquired first
        mesh: scans/anna.obj      #   its scan (default: the folder's one .obj/.ply)
        name: anna                #   the name of its output folder (optional)
    lights: [side30.json]         # LIGHTS.json files, one condition each
    envs: [studio.exr]            # environment maps (.exr / .hdr)
    env_rotations: [0, 90, 180, 270]   # degrees; each env once per rotation
    env_lights: 8                 # lights drawn from each environment
    exposure_ev: 0                # environments scaled by 2^EV
    olat: 64                      # one-light-at-a-time basis of 64 directions
    size: [512, 512]              # default: each asset's camera
    exr: false                    # write linear EXR instead of PNG
    preset: fast                  # fast | balanced | accurate
    engine: local                 # local | ray
    workers: 2                    # default: the machine's cores (local)
    address: auto                 # the Ray cluster (engine: ray)

Relative paths are taken from the manifest's folder. The same fields are
the flags of ``facerelight batch`` (``--assets``, ``--lights``, ...).
"""

import os
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import Field, field_validator

from ..errors import InputError
from ..io._schemas import _FAST, _check_tree, _Schema, plain, read_json, validate
from ..lights import MAX_LIGHTS

__all__ = ["Manifest", "AssetEntry", "load_manifest", "MANIFEST_SUFFIXES", "MAX_OLAT"]

MANIFEST_SUFFIXES = (".json", ".yaml", ".yml")
# The largest manifest read (a list of assets and maps, not data).
MAX_MANIFEST_BYTES = 4 << 20
# The most directions of an OLAT basis (a light stage has a few hundred).
MAX_OLAT = 4096
ENGINES = ("local", "ray")
PRESETS = ("fast", "balanced", "accurate")


class AssetEntry(_Schema):
    """One asset: an asset folder (``path``) or a capture folder to acquire
    (``capture``, with its scan ``mesh`` when the folder holds none)."""

    path: Optional[str] = None
    capture: Optional[str] = None
    mesh: Optional[str] = None
    name: Optional[Annotated[str, Field(min_length=1, max_length=100)]] = None


PositiveInt = Annotated[int, Field(gt=0)]


class Manifest(_Schema):
    assets: Annotated[list[AssetEntry], _FAST, Field(min_length=1)]
    lights: Annotated[list[str], _FAST] = []
    envs: Annotated[list[str], _FAST] = []
    env_rotations: Annotated[list[float], _FAST] = [0.0]
    env_lights: Annotated[int, Field(ge=0, le=MAX_LIGHTS)] = 8
    exposure_ev: Annotated[float, Field(ge=-64, le=64)] = 0.0
    olat: Annotated[int, Field(ge=0, le=MAX_OLAT)] = 0
    size: Optional[Annotated[list[PositiveInt], _FAST, Field(min_length=2, max_length=2)]] = None
    exr: bool = False
    preset: Optional[Literal["fast", "balanced", "accurate"]] = None
    engine: Literal["local", "ray"] = "local"
    workers: Optional[Annotated[int, Field(gt=0, le=1024)]] = None
    address: Optional[str] = None

    @field_validator("assets", mode="before")
    @classmethod
    def _folders(cls, value: Any) -> Any:
        """A bare string is an asset's folder: ``{"path": ...}``."""
        if isinstance(value, list):
            return [{"path": v} if isinstance(v, str) else v for v in value]
        return value


def _read_yaml(p: Path) -> Any:
    try:
        import yaml
    except ImportError as e:
        raise InputError(
            f"manifest: reading {p} needs PyYAML (pip install 'facerelight[batch]'), or give JSON"
        ) from e

    try:
        size = p.stat().st_size
    except OSError as e:
        raise InputError(f"manifest: could not read {p} ({e.strerror or e})") from e
    if size > MAX_MANIFEST_BYTES:
        raise InputError(
            f"manifest: {p} is {size} bytes, over the limit of {MAX_MANIFEST_BYTES} bytes"
        )
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"manifest: {p} is not YAML text (not UTF-8 at byte {e.start})") from None
    except OSError as e:
        raise InputError(f"manifest: could not read {p} ({e.strerror or e})") from e
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise InputError(f"manifest: {p} is not valid YAML: {' '.join(str(e).split())}") from None
    problem = _check_tree(doc)
    if problem is not None:
        raise InputError(f"manifest: {p}: {problem}")
    return doc


def _resolve(base: Path, value: Optional[str]) -> Optional[str]:
    if value is None:
        return None
    p = Path(os.path.expanduser(value))
    return str(p if p.is_absolute() else base / p)


def load_manifest(path: "str | os.PathLike[str]") -> Manifest:
    """The checked manifest at `path`, its relative paths made absolute
    from its folder. A missing file is a FileNotFoundError, anything else
    wrong an InputError naming the file and the key."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in MANIFEST_SUFFIXES:
        raise InputError(
            f"manifest: {p} has the extension {p.suffix!r}; expected one of "
            f"{', '.join(MANIFEST_SUFFIXES)}"
        )
    if suffix == ".json":
        p, doc = read_json(p, "manifest", max_bytes=MAX_MANIFEST_BYTES)
    else:
        if not p.exists():
            raise FileNotFoundError(f"manifest: no such file: {p}")
        if not p.is_file():
            raise InputError(f"manifest: {p} is not a regular file")
        doc = _read_yaml(p)
    m = validate(Manifest, plain(doc), f"manifest: {p}")
    return with_paths_from(m, p.parent, f"manifest: {p}")


def with_paths_from(m: Manifest, base: Path, what: str = "manifest") -> Manifest:
    """`m` with its relative paths taken from `base`, and each asset's entry
    checked: exactly one of ``path`` and ``capture``, ``mesh`` only with a
    capture (refusals start with `what`)."""
    assets: list[AssetEntry] = []
    for i, e in enumerate(m.assets):
        if (e.path is None) == (e.capture is None):
            raise InputError(f"{what}: assets[{i}]: give one of 'path' and 'capture'")
        if e.mesh is not None and e.capture is None:
            raise InputError(f"{what}: assets[{i}]: 'mesh' goes with a 'capture' folder")
        assets.append(
            e.model_copy(
                update={
                    "path": _resolve(base, e.path),
                    "capture": _resolve(base, e.capture),
                    "mesh": _resolve(base, e.mesh),
                }
            )
        )
    return m.model_copy(
        update={
            "assets": assets,
            "lights": [str(_resolve(base, v)) for v in m.lights],
            "envs": [str(_resolve(base, v)) for v in m.envs],
        }
    )
