"""A batch's output folder: how a batch knows its own folder and its own files.

A batch writes into a folder it may share with the user's files, and a
rerun must replace what an earlier run wrote (a torn image, one drawn with
other settings) and nothing else. So:

- the folder is a batch's when it holds :data:`MARKER` (``.batch.json``,
  ``"written_by": "facerelight"``), written when a run first takes it;
  folders of earlier releases, without one, count by their ``.batch.lock``.
- every file a run is about to write is first named in :data:`CLAIMS`
  (``.batch.files``, one path a line relative to the folder, flushed to
  disk before the file is written). An existing file a run would write
  that is not named there is the user's: the run is refused before
  anything is written, naming it.
- nothing is followed out of the folder: the folder itself, an asset's
  folder in it and every file written must not be a symbolic link, and an
  index line names a regular file inside the folder or nothing
  (:func:`read_indexed`).

Only :func:`check_output` decides whether a folder may be written; it
reads and writes nothing. :func:`take` and :func:`claim` write the marker
and the claims once the run holds the folder's lock.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..io.outputs import WRITTEN_BY, OutputError, is_asset, lstat_entry, write_bytes

__all__ = [
    "ACQUIRED",
    "CLAIMS",
    "ERRORS",
    "INDEX",
    "LOCK",
    "MARKER",
    "OWN_FILES",
    "SUMMARY",
    "Folder",
    "check_output",
    "claim",
    "indexed_path",
    "read_indexed",
    "take",
]

INDEX = "index.jsonl"
ERRORS = "errors.jsonl"
SUMMARY = "summary.json"
LOCK = ".batch.lock"
MARKER = ".batch.json"
CLAIMS = ".batch.files"
ACQUIRED = ".acquired"
# The files a batch writes at the top of its folder: no asset's folder may
# take one of these names.
OWN_FILES = (INDEX, ERRORS, SUMMARY)
# The marker's contents; ``format_version`` counts changes to the folder's layout.
MARKER_KIND = "batch output"
MARKER_VERSION = 1
# The largest marker read (it holds three keys).
_MAX_MARKER_BYTES = 64 << 10
_HINT = "pass --overwrite (overwrite=True in Python) to write the batch beside them"


@dataclass
class Folder:
    """What :func:`check_output` found: ``state`` is ``new`` (missing or
    empty), ``batch`` (a batch's, with its marker), ``legacy`` (a batch's of
    an earlier release: ``.batch.lock``, no marker) or ``shared`` (a folder
    of the user's, written into with ``overwrite``); ``claimed``: the files
    earlier runs set out to write."""

    root: Path
    state: str
    claimed: set[str] = field(default_factory=set)


def _lstat(p: Path) -> os.stat_result | None:
    return lstat_entry(p, "output", "read")


def _is_marker(p: Path) -> bool:
    try:
        st = os.lstat(p)
        if not stat.S_ISREG(st.st_mode) or st.st_size > _MAX_MARKER_BYTES:
            return False
        doc = json.loads(p.read_bytes())
    except (OSError, ValueError, RecursionError):
        return False
    return (
        isinstance(doc, dict)
        and doc.get("written_by") == WRITTEN_BY
        and doc.get("kind") == MARKER_KIND
    )


def _is_regular(p: Path) -> bool:
    st = _lstat(p)
    return st is not None and stat.S_ISREG(st.st_mode)


def indexed_path(rel: object) -> list[str] | None:
    """The parts of `rel`, an index line's ``file``, when it names a path
    inside the folder (relative, no ``..``, ``.`` or empty part); else None."""
    if not isinstance(rel, str) or not rel or "\x00" in rel or rel.startswith("/"):
        return None
    parts = rel.split("/")
    if any(p in ("", ".", "..") for p in parts):
        return None
    return parts


def read_indexed(root: Path, rel: object) -> str | None:
    """The sha256 of the file `rel` names inside `root`, read only when it is
    a regular file reached without following a symbolic link; else None (a
    device, a FIFO, a link, a path outside the folder: never opened for
    reading, so never a hang nor a read outside)."""
    parts = indexed_path(rel)
    if parts is None:
        return None
    fds: list[int] = []
    try:
        fds.append(os.open(root, os.O_RDONLY | os.O_DIRECTORY))
        for part in parts[:-1]:
            fds.append(os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fds[-1]))
        # O_NONBLOCK: a FIFO opens at once (and is then refused by its kind).
        fd = os.open(parts[-1], os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK, dir_fd=fds[-1])
        fds.append(fd)
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        h = hashlib.sha256()
        with os.fdopen(os.dup(fd), "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return h.hexdigest()
    except OSError:
        return None
    finally:
        for fd in fds:
            os.close(fd)


def _read_claims(root: Path) -> set[str]:
    p = root / CLAIMS
    if not _is_regular(p):
        return set()
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise OutputError(f"output: could not read {p} ({e.strerror or e})") from e
    lines = raw.split(b"\n")
    # A torn last line named a file not yet written: it is not claimed.
    return {line.decode("utf-8", "replace") for line in lines[:-1] if line}


def _legacy_claims(root: Path, asset_dirs: Iterable[str]) -> set[str]:
    """What a batch of an earlier release wrote (it kept no claims): its own
    files, each asset's directions.json and every file its index names."""
    from .olat import DIRECTIONS_FILE

    claimed = set(OWN_FILES) | {f"{a}/{DIRECTIONS_FILE}" for a in asset_dirs}
    p = root / INDEX
    if _is_regular(p):
        try:
            raw = p.read_bytes()
        except OSError as e:
            raise OutputError(f"output: could not read {p} ({e.strerror or e})") from e
        for line in raw.split(b"\n"):
            try:
                entry = json.loads(line)
            except (ValueError, RecursionError):
                continue
            if isinstance(entry, dict) and indexed_path(entry.get("file")) is not None:
                claimed.add(str(entry["file"]))
    return claimed


def _inside(inner: Path, outer: Path) -> bool:
    try:
        a, b = inner.resolve(), outer.resolve()
    except (OSError, RuntimeError):
        return False
    return a == b or b in a.parents


def _asset_above(root: Path) -> Path | None:
    """The facerelight asset `root` is, or is inside."""
    try:
        p = root.resolve()
    except (OSError, RuntimeError):
        return None
    for folder in (p, *p.parents):
        if is_asset(folder):
            return folder
    return None


def _check_inputs(root: Path, asset_dirs: list[str], inputs: Iterable[str | None]) -> None:
    """Refuses `root` inside an input folder, and an input inside a folder
    the batch writes in `root` (each path resolved once)."""
    try:
        top = root.resolve()
        found = [(i, Path(i).resolve()) for i in inputs if i is not None and os.path.lexists(i)]
    except (OSError, RuntimeError):
        return
    written = {*asset_dirs, ACQUIRED}
    for i, p in found:
        if (top == p or p in top.parents) and p.is_dir():
            raise OutputError(
                f"output: {root} is inside the input folder {i}; write the batch elsewhere"
            )
        if top in p.parents and p.relative_to(top).parts[0] in written:
            name = p.relative_to(top).parts[0]
            raise OutputError(
                f"output: the batch writes in {root / name}, which holds the input {i}; "
                "write the batch elsewhere"
            )


def check_output(
    root: Path,
    *,
    overwrite: bool,
    asset_dirs: list[str],
    files: list[str],
    inputs: Iterable[str | None],
) -> Folder:
    """Whether a batch may write `files` (relative to `root`) and the folders
    `asset_dirs` in `root`, decided before anything is written: refuses
    (OutputError naming the path) a link or a file at `root`; an asset, or
    a folder inside one, or inside an input folder, with or without
    `overwrite`; a non-empty folder that is not a batch's, unless
    `overwrite`; an input in an asset's output folder; a symbolic link, a
    non-regular file or a file no batch run claimed where a file is to be
    written, or anything but a folder where a folder is to be made."""
    st = _lstat(root)
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputError(
            f"output: {root} is a symbolic link; give the folder it points to, or a new name"
        )
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"output: {root} is not a folder")
    asset = _asset_above(root)
    if asset is not None:
        where = "is" if _inside(asset, root) else "is inside"
        raise OutputError(
            f"output: {root} {where} the facerelight asset {asset}; facerelight batch never "
            "writes into an asset (give another -o)"
        )
    _check_inputs(root, asset_dirs, inputs)
    entries: list[str] = []
    if st is not None:
        try:
            with os.scandir(root) as it:
                entries = sorted(e.name for e in it)
        except OSError as e:
            raise OutputError(f"output: cannot read the folder {root} ({e.strerror or e})") from e
    if not entries:
        return Folder(root, "new")
    if _is_marker(root / MARKER):
        folder = Folder(root, "batch", _read_claims(root))
    elif _is_regular(root / LOCK) and not os.path.lexists(root / MARKER):
        folder = Folder(root, "legacy", _legacy_claims(root, asset_dirs))
    else:
        if not overwrite:
            listed = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            raise OutputError(
                f"output: {root} is a folder that is not a facerelight batch output (it holds "
                f"{listed}); {_HINT} (nothing of yours is replaced)"
            )
        folder = Folder(root, "shared")
        for own in (MARKER, CLAIMS, LOCK, ACQUIRED):
            if os.path.lexists(root / own):
                raise OutputError(
                    f"output: {root / own} exists and facerelight batch did not write it; "
                    "facerelight never replaces it (move it out, or give another -o)"
                )
    for name in (*asset_dirs, ACQUIRED):
        p = root / name
        s = _lstat(p)
        if s is None:
            continue
        if stat.S_ISDIR(s.st_mode):
            if is_asset(p):
                raise OutputError(
                    f"output: {p} is a facerelight asset; facerelight batch never writes into "
                    "an asset (move it out, or give another -o)"
                )
            continue
        if stat.S_ISLNK(s.st_mode):
            raise OutputError(
                f"output: {p} is a symbolic link; facerelight batch never writes through one "
                "(move it out, or give another -o)"
            )
        raise OutputError(
            f"output: {p} is in the way of the folder the batch writes there; facerelight "
            "never replaces it (move it out, or give another -o)"
        )
    for rel in files:
        p = root / rel
        s = _lstat(p)
        if s is None:
            continue
        if stat.S_ISLNK(s.st_mode):
            raise OutputError(
                f"output: {p} is a symbolic link; facerelight batch never writes through one "
                "(move it out, or give another -o)"
            )
        if not stat.S_ISREG(s.st_mode):
            raise OutputError(
                f"output: {p} is not a regular file; facerelight never replaces it "
                "(move it out, or give another -o)"
            )
        if rel not in folder.claimed:
            raise OutputError(
                f"output: {p} exists and facerelight batch did not write it (no run in "
                f"{root} set out to); facerelight never replaces it (move it out, or give "
                "another -o)"
            )
    return folder


def claim(folder: Folder, files: Iterable[str]) -> None:
    """Names `files` in the claims before they are written (the lines
    flushed to disk), those not named already."""
    new = [f for f in dict.fromkeys(files) if f not in folder.claimed]
    if not new:
        return
    p = folder.root / CLAIMS
    try:
        fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as e:
        raise OutputError(f"output: could not write {p} ({e.strerror or e})") from e
    try:
        data = "".join(f"{f}\n" for f in new).encode()
        while data:
            data = data[os.write(fd, data) :]
        os.fsync(fd)
    except OSError as e:
        raise OutputError(f"output: could not write {p} ({e.strerror or e})") from e
    finally:
        os.close(fd)
    folder.claimed.update(new)


def take(folder: Folder) -> None:
    """Makes `folder` a batch's (once the run holds its lock): its own files
    claimed (and, for a folder of an earlier release, what that release
    wrote), then the marker written."""
    if folder.state == "legacy":
        found, folder.claimed = folder.claimed, set()
        claim(folder, [*sorted(found), *OWN_FILES])
    else:
        claim(folder, OWN_FILES)
    if folder.state != "batch":
        doc = {"written_by": WRITTEN_BY, "kind": MARKER_KIND, "format_version": MARKER_VERSION}
        write_bytes(folder.root / MARKER, (json.dumps(doc) + "\n").encode(), "output")
        folder.state = "batch"
