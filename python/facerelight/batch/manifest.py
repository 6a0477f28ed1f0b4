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

from ..camera import MAX_IMAGE_SIDE
from ..errors import InputError
from ..io._schemas import _FAST, MAX_DEPTH, _check_tree, _Schema, plain, read_json, validate
from ..lights import MAX_LIGHTS

__all__ = [
    "Manifest",
    "AssetEntry",
    "load_manifest",
    "MANIFEST_SUFFIXES",
    "MAX_OLAT",
    "MAX_WORKERS",
    "MAX_YAML_NODES",
]

MANIFEST_SUFFIXES = (".json", ".yaml", ".yml")
# The largest manifest read (a list of assets and maps, not data).
MAX_MANIFEST_BYTES = 4 << 20
# The most values a YAML manifest may stand for once its aliases are
# expanded (``*a`` repeats what ``&a`` names): about as many as a manifest
# of the largest size holds written out, and far fewer than the billions a
# few hundred bytes of nested aliases stand for.
MAX_YAML_NODES = 1 << 20
# The most workers of one batch. The driver alone writes every image, hashes
# it and flushes its index line to disk: a few hundred workers keep it busy,
# more only wait on it (a local engine is held to a few a core besides,
# see facerelight.batch.engines).
MAX_WORKERS = 256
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
# The largest side of an image, as render's --size and a camera's image_size.
Side = Annotated[int, Field(gt=0, le=MAX_IMAGE_SIDE)]


class Manifest(_Schema):
    assets: Annotated[list[AssetEntry], _FAST, Field(min_length=1)]
    lights: Annotated[list[str], _FAST] = []
    envs: Annotated[list[str], _FAST] = []
    env_rotations: Annotated[list[float], _FAST] = [0.0]
    env_lights: Annotated[int, Field(ge=0, le=MAX_LIGHTS)] = 8
    exposure_ev: Annotated[float, Field(ge=-64, le=64)] = 0.0
    olat: Annotated[int, Field(ge=0, le=MAX_OLAT)] = 0
    size: Optional[Annotated[list[Side], _FAST, Field(min_length=2, max_length=2)]] = None
    exr: bool = False
    preset: Optional[Literal["fast", "balanced", "accurate"]] = None
    engine: Literal["local", "ray"] = "local"
    workers: Optional[Annotated[int, Field(gt=0, le=MAX_WORKERS)]] = None
    address: Optional[str] = None

    @field_validator("assets", mode="before")
    @classmethod
    def _folders(cls, value: Any) -> Any:
        """A bare string is an asset's folder: ``{"path": ...}``."""
        if isinstance(value, list):
            return [{"path": v} if isinstance(v, str) else v for v in value]
        return value


class _YamlRefused(Exception):
    """What the manifest loader refuses; the message follows the file's name."""


def _loader(yaml: Any) -> Any:
    """PyYAML's safe loader, refusing while it composes a node nested deeper
    than MAX_DEPTH (its composer recurses: thousands of levels would end in
    a RecursionError) or the node past MAX_YAML_NODES, and, as JSON's reader
    does, a key given twice in one mapping (PyYAML keeps the last)."""

    class Loader(yaml.SafeLoader):
        _depth = 0
        _nodes = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            self._depth += 1
            self._nodes += 1
            try:
                line = self.peek_event().start_mark.line + 1
                if self._depth > MAX_DEPTH + 1:
                    raise _YamlRefused(f"nested deeper than {MAX_DEPTH} levels (line {line})")
                if self._nodes > MAX_YAML_NODES:  # before the aliases: stop composing now
                    raise _YamlRefused(f"holds more than {MAX_YAML_NODES} values (line {line})")
                return super().compose_node(parent, index)
            finally:
                self._depth -= 1

        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<: *base" merges keys, which the mapping may override
                key = self.construct_object(key_node, deep=True)
                try:
                    twice = key in seen
                    seen.add(key)
                except TypeError:
                    continue  # unhashable: refused by PyYAML itself
                if twice:
                    line = key_node.start_mark.line + 1
                    raise _YamlRefused(f"key '{key}' given twice in one mapping (line {line})")
            return super().construct_mapping(node, deep=deep)

    return Loader


def _check_expansion(yaml: Any, root: Any) -> None:
    """Refuses a node graph that expands to more than MAX_YAML_NODES values
    or refers to itself, before anything walks it: each node's expanded size
    is counted once (aliases share nodes), so this takes time in the size
    of the file, not of what it stands for."""
    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, bool]] = [(root, False)]

    def children(node: Any) -> list[Any]:
        if isinstance(node, yaml.SequenceNode):
            return list(node.value)
        if isinstance(node, yaml.MappingNode):
            return [n for pair in node.value for n in pair]
        return []

    while stack:
        node, closing = stack.pop()
        key = id(node)
        if closing:
            on_path.discard(key)
            total = 1 + sum(size[id(c)] for c in children(node))
            if total > MAX_YAML_NODES:
                raise _YamlRefused(
                    f"holds more than {MAX_YAML_NODES} values once its aliases are expanded "
                    f"(line {node.start_mark.line + 1})"
                )
            size[key] = total
            continue
        if key in size:
            continue
        if key in on_path:
            line = node.start_mark.line + 1
            raise _YamlRefused(f"an alias refers to a node that holds it (line {line})")
        on_path.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children(node))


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
    loader = _loader(yaml)(text)
    try:
        node = loader.get_single_node()
        if node is not None:
            _check_expansion(yaml, node)
        doc = None if node is None else loader.construct_document(node)
    except _YamlRefused as e:
        raise InputError(f"manifest: {p}: {e}") from None
    except yaml.YAMLError as e:
        raise InputError(f"manifest: {p} is not valid YAML: {' '.join(str(e).split())}") from None
    finally:
        loader.dispose()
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
