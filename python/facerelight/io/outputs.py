"""Writing outputs so that nothing a user has is lost and nothing is half-written.

Every writer in the package (assets, renders, camera JSON, the demo folder)
goes through this module and follows the same rules:

* **Nothing that is not ours is touched.** An output path that exists is
  replaced only when it is of the kind being written: a regular file for an
  image or a JSON file; for a folder, one that facerelight wrote (an asset:
  ``params.json`` with ``format_version``; a demo output folder). A folder of
  the user's, a device, a symbolic link are refused, whatever the caller asks.
  An empty folder counts as a missing one: there is nothing in it to lose.
* **Existing outputs are replaced only when asked** (``overwrite=True``,
  ``--overwrite`` on the command line). The image writers of
  :mod:`facerelight.io.images` replace an existing regular file as any image
  library does; the command line checks first.
* **Checked before the work.** :func:`check_file` and :func:`check_folder`
  run before an acquisition or a render: a target that would be refused, or a
  folder that cannot be written, is reported before minutes of work are spent.
* **Missing folders are made, and said.** The folders above a target that do
  not exist are made when it is written, and each one made is said through
  the callback of :func:`notices` (the command line prints
  ``facerelight CMD: made folder PATH``). A folder that would be made
  directly under the file system's root is refused, before the work: a
  mistyped path must not scatter folders there.
* **Atomic.** Everything is written under a temporary name beside the target
  and renamed in one step. A folder replaced is swapped with the new one in
  one step (``renameat2(RENAME_EXCHANGE)`` on Linux), so the old one stays
  complete until the new one is; the old one is removed after.
* **Debris is cleaned.** Temporary names are ``.NAME.PID.tmp`` (the image
  writers of the Rust core) and ``.NAME.PID-XXXXXXXX.tmp``. A process killed
  during a write (SIGKILL, SIGTERM) leaves one behind; the next write to the
  same target removes it when it is provably debris: its name is one of these
  for that target, the process that made it is gone, and a folder holds only
  what a partial output of that kind holds. A complete asset left under a
  temporary name while the target is missing (a replacement cut between its
  two renames, where the one-step swap is not available) is kept.
"""

from __future__ import annotations

import ctypes
import errno
import json
import math
import numbers
import os
import random
import re
import shutil
import stat
import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = [
    "ASSET",
    "DEMO",
    "WRITTEN_BY",
    "CLI_HINT",
    "FolderKind",
    "OutputError",
    "check_file",
    "check_folder",
    "clean_debris",
    "finite_json",
    "make_folder",
    "notices",
    "prepare_file",
    "write_bytes",
    "write_folder",
]

WRITTEN_BY = "facerelight"
"""The value of ``written_by`` in the params.json of every asset written."""

# Characters and length of the random part of a temporary name.
_RANDOM_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"
_RANDOM_LEN = 8
# Largest params.json read to decide whether a folder is an asset.
_MAX_PARAMS_BYTES = 16 << 20


class OutputError(InputError):
    """An output path cannot be written, or writing it would replace something
    that is not ours or that the caller did not ask to replace. The message
    names the path."""


# -- temporary names ---------------------------------------------------------


def _temp_pattern(name: str) -> re.Pattern[str]:
    """``.NAME.PID.tmp`` and ``.NAME.PID-XXXXXXXX.tmp`` for target ``name``."""
    return re.compile(
        rf"\.{re.escape(name)}\.(\d+)(?:-[{_RANDOM_ALPHABET}]{{{_RANDOM_LEN}}})?\.tmp"
    )


# Names earlier releases used: ``.NAME.tmp`` (camera JSON) and, for folders,
# ``.NAME.XXXXXXXX`` (tempfile.mkdtemp).
def _legacy_file_pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"\.{re.escape(name)}\.tmp")


def _legacy_folder_pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"\.{re.escape(name)}\.[{_RANDOM_ALPHABET}]{{{_RANDOM_LEN}}}")


_ANY_TEMP = re.compile(rf"\.(.+)\.\d+(?:-[{_RANDOM_ALPHABET}]{{{_RANDOM_LEN}}})?\.tmp")


def _target_of_temp(entry: str) -> str | None:
    """The target name a temporary entry name stands for, or None."""
    m = _ANY_TEMP.fullmatch(entry)
    return m.group(1) if m else None


def _new_temp(target: Path, folder: bool) -> Path:
    """Create ``.NAME.PID-XXXXXXXX.tmp`` beside ``target`` (exclusively, with the
    permissions a plain ``open`` or ``mkdir`` would give)."""
    for _ in range(100):
        tag = "".join(random.choices(_RANDOM_ALPHABET, k=_RANDOM_LEN))
        tmp = target.with_name(f".{target.name}.{os.getpid()}-{tag}.tmp")
        try:
            if folder:
                os.mkdir(tmp, 0o777)
            else:
                os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(target))


# -- the kinds of folder we write -------------------------------------------


@dataclass(frozen=True)
class FolderKind:
    """A kind of output folder: how to tell a complete one, and a partial one,
    from a folder that is not ours."""

    description: str
    """What it is, with its article: "a facerelight asset"."""
    is_complete: Callable[[Path], bool]
    looks_partial: Callable[[Path], bool]
    foreign: Callable[[Path], list[str]] = lambda folder: []
    """For a folder of this kind but for some entries of the user's: their
    names (replacing the folder would delete them); else nothing."""


ASSET_FILES = frozenset({"params.json", "mesh.obj", "detail.exr", "reflectance_map.exr"})
ASSET_FIGURES = "figures"


def _params(folder: Path) -> dict[str, Any] | None:
    p = folder / "params.json"
    try:
        if p.is_symlink() or not p.is_file() or p.stat().st_size > _MAX_PARAMS_BYTES:
            return None
        data = json.loads(p.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def is_asset(folder: Path) -> bool:
    """A folder holding an asset facerelight wrote: params.json with an integer
    ``format_version`` and ``"written_by": "facerelight"``; assets written before
    that marker existed count when params.json has their material, flash and camera."""
    if folder.is_symlink() or not folder.is_dir():
        return False
    p = _params(folder)
    if p is None:
        return False
    version = p.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        return False
    if p.get("written_by") == WRITTEN_BY:
        return True
    return all(isinstance(p.get(k), dict) for k in ("material", "flash", "camera"))


def _only(folder: Path, allowed: Callable[[os.DirEntry[str]], bool]) -> bool:
    """Every entry of ``folder`` passes ``allowed`` (a temporary name counts as
    the entry it stands for)."""
    try:
        with os.scandir(folder) as it:
            return all(allowed(e) for e in it)
    except OSError:
        return False


def _is_file_named(e: os.DirEntry[str], ok: Callable[[str], bool]) -> bool:
    if e.is_symlink() or not e.is_file():
        return False
    return ok(e.name) or ok(_target_of_temp(e.name) or "")


def _partial_figures(folder: Path) -> bool:
    return _only(folder, lambda e: _is_file_named(e, lambda n: n.endswith(".png")))


def _asset_entry(e: os.DirEntry[str]) -> bool:
    if e.name == ASSET_FIGURES and e.is_dir() and not e.is_symlink():
        return _partial_figures(Path(e.path))
    return _is_file_named(e, lambda n: n in ASSET_FILES)


def _partial_asset(folder: Path) -> bool:
    return not folder.is_symlink() and _only(folder, _asset_entry)


def _not_passing(folder: Path, allowed: Callable[[os.DirEntry[str]], bool]) -> list[str]:
    try:
        with os.scandir(folder) as it:
            return sorted(e.name for e in it if not allowed(e))
    except OSError:
        return []


def _complete_asset(folder: Path) -> bool:
    """An asset facerelight wrote that holds nothing else: replacing it loses
    nothing of the user's."""
    return is_asset(folder) and _partial_asset(folder)


def _foreign_in_asset(folder: Path) -> list[str]:
    if not is_asset(folder):
        return []
    found = _not_passing(folder, _asset_entry)
    figures = folder / ASSET_FIGURES
    if ASSET_FIGURES in found and figures.is_dir() and not figures.is_symlink():
        pngs = lambda e: _is_file_named(e, lambda n: n.endswith(".png"))  # noqa: E731
        found.remove(ASSET_FIGURES)
        found += [f"{ASSET_FIGURES}/{n}" for n in _not_passing(figures, pngs)]
    return found


ASSET = FolderKind("a facerelight asset", _complete_asset, _partial_asset, _foreign_in_asset)

_DEMO_FILES = re.compile(r"relit_[A-Za-z0-9_]+\.png|side_by_side\.png|scores\.json")


def _is_demo(folder: Path) -> bool:
    return (
        not folder.is_symlink()
        and (folder / "scores.json").is_file()
        and is_asset(folder / "asset")
        and _partial_demo(folder)
    )


def _demo_entry(e: os.DirEntry[str]) -> bool:
    if e.name == "asset" and e.is_dir() and not e.is_symlink():
        return _partial_asset(Path(e.path))
    return _is_file_named(e, lambda n: _DEMO_FILES.fullmatch(n) is not None)


def _partial_demo(folder: Path) -> bool:
    return not folder.is_symlink() and _only(folder, _demo_entry)


def _foreign_in_demo(folder: Path) -> list[str]:
    if folder.is_symlink() or not (folder / "scores.json").is_file():
        return []
    if not is_asset(folder / "asset"):
        return []
    found = _not_passing(folder, _demo_entry)
    return (
        [f"asset/{n}" for n in _foreign_in_asset(folder / "asset")] if found == ["asset"] else found
    )


DEMO = FolderKind("a facerelight demo output", _is_demo, _partial_demo, _foreign_in_demo)


# -- is the process that made a temporary name gone? -------------------------


def _process_start(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), or None when it
    is not running. Where that cannot be read the process counts as running
    and as started long ago (never take its files)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except (PermissionError, OverflowError, ValueError):
        pass
    try:
        line = Path(f"/proc/{pid}/stat").read_text()
        ticks = int(line[line.rindex(")") + 2 :].split()[19])
        boot = next(
            float(line.split()[1])
            for line in Path("/proc/stat").read_text().splitlines()
            if line.startswith("btime ")
        )
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return -math.inf


def _writer_gone(pid: int | None, path: Path) -> bool:
    """The process that made ``path`` no longer runs: none with that id, or the
    one with it started after ``path`` was last changed (an id reused)."""
    if pid is None:
        return True  # names of earlier releases carry no process id
    start = _process_start(pid)
    if start is None:
        return True
    try:
        mtime = path.lstat().st_mtime
    except OSError:
        return False
    # /proc gives the boot time to the second.
    return start > mtime + 1.0


def clean_debris(target: str | os.PathLike[str], kind: FolderKind | None = None) -> list[Path]:
    """Remove what an interrupted write to ``target`` left beside it; returns what
    was removed. Only names this package uses for ``target`` are considered, only
    when the process that made them is gone, and, for a folder, only when it
    holds nothing but a partial output of ``kind``. Errors are ignored: debris
    never stops a write."""
    t = Path(target)
    parent = t.parent
    new = _temp_pattern(t.name)
    legacy = _legacy_folder_pattern(t.name) if kind else _legacy_file_pattern(t.name)
    removed: list[Path] = []
    try:
        with os.scandir(parent) as it:
            entries = list(it)
    except OSError:
        return removed
    for e in entries:
        m = new.fullmatch(e.name)
        if m is None and legacy.fullmatch(e.name) is None:
            continue
        p = Path(e.path)
        try:
            if e.is_symlink():
                continue
            if not _writer_gone(int(m.group(1)) if m else None, p):
                continue
            if kind is None:
                if e.is_file():
                    p.unlink()
                    removed.append(p)
            elif e.is_file() and m is not None and p.lstat().st_size == 0:
                p.unlink()  # the empty test file of a writability check
                removed.append(p)
            elif e.is_dir() and kind.looks_partial(p):
                if kind.is_complete(p) and not os.path.lexists(t):
                    continue  # perhaps the only copy of a replaced output
                shutil.rmtree(p)
                removed.append(p)
        except OSError:
            continue
    return removed


# -- checks before the work --------------------------------------------------


def _check_name(p: Path, what: str) -> None:
    if p.name in ("", ".", ".."):
        raise OutputError(f"{what}: {p} names no file or folder to write; give a new name")


def lstat_entry(p: Path, what: str, doing: str = "write") -> os.stat_result | None:
    """``lstat(p)``; None when nothing is there (or a parent is a file). Any
    other failure is an OutputError: ``WHAT: cannot DOING P (why)``."""
    try:
        return os.lstat(p)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise OutputError(f"{what}: cannot write {p}: the name is too long") from e
        raise OutputError(f"{what}: cannot {doing} {p} ({e.strerror or e})") from e


def _missing(folder: Path) -> tuple[Path, list[Path]]:
    """The nearest existing entry at or above ``folder``, and the folders from
    it down to ``folder`` that do not exist, outermost first: what writing
    into ``folder`` makes."""
    missing = []
    while not os.path.lexists(folder) and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return folder, missing[::-1]


def _is_root(folder: Path) -> bool:
    try:
        return os.path.samestat(os.stat(folder), os.stat(folder.absolute().anchor))
    except OSError:
        return False


def _check_not_under_root(p: Path, existing: Path, missing: list[Path], what: str) -> None:
    """Refuse a path whose first missing folder would be made directly under
    the file system's root (``-o /nonexistent/dir/a.png``, a mistyped path)."""
    if missing and _is_root(existing):
        raise OutputError(
            f"{what}: cannot write {p}: the folder {missing[0]} does not exist and would "
            f"be made directly under the root folder {existing.absolute().anchor}; make it "
            "first if it is meant"
        )


def _check_writable(p: Path, what: str) -> None:
    """The nearest existing folder above ``p`` accepts a new entry of ``p``'s name
    (a test file is made and removed: permission bits say nothing for root or on
    a read-only file system), and the folders missing above ``p`` would not be
    made directly under the root."""
    folder, missing = _missing(p.parent)
    if not folder.is_dir():
        raise OutputError(f"{what}: cannot write {p}: {folder} is a file, not a folder")
    _check_not_under_root(p, folder, missing, what)
    try:
        probe = _new_temp(folder / p.name, folder=False)
        probe.unlink()
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:
            raise OutputError(f"{what}: cannot write {p}: the name is too long") from e
        raise OutputError(
            f"{what}: cannot write {p}: the folder {folder} is not writable ({e.strerror or e})"
        ) from e


def _inside(inner: Path, outer: Path) -> bool:
    try:
        a, b = inner.resolve(), outer.resolve()
    except (OSError, RuntimeError):
        return False
    return a == b or b in a.parents


def _check_inputs(p: Path, what: str, inputs: Iterable[str | os.PathLike[str] | None]) -> None:
    for i in inputs:
        if i is None or not os.path.lexists(i):
            continue
        if _inside(Path(i), p):
            raise OutputError(
                f"{what}: {p} would replace the input {i}; write the output elsewhere"
            )
        if Path(i).is_dir() and _inside(p, Path(i)):
            raise OutputError(
                f"{what}: {p} is inside the input folder {i}; write the output elsewhere"
            )


PYTHON_HINT = "pass overwrite=True to replace it"
CLI_HINT = "pass --overwrite to replace it"


def check_file(
    path: str | os.PathLike[str],
    what: str = "output",
    *,
    overwrite: bool = False,
    suffixes: Iterable[str] | None = None,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    hint: str = PYTHON_HINT,
) -> Path:
    """Check, before any work, that a file can be written at ``path``: its
    extension is one of ``suffixes`` (when given), it is not a folder, a link or
    a device, it exists only if ``overwrite``, it is none of ``inputs`` nor inside
    an input folder, and its folder can be written. Returns ``path`` as a Path."""
    p = Path(path)
    _check_name(p, what)
    st = lstat_entry(p, what)
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputError(
            f"{what}: {p} is a symbolic link; give the path it points to, or a new name"
        )
    exists = st is not None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{what}: {p} is a folder; give the name of a file to write")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{what}: {p} is not a regular file; facerelight never replaces it")
    if suffixes is not None:
        ok = sorted({s.lower() for s in suffixes})
        if p.suffix.lower() not in ok:
            found = f"the extension {p.suffix!r}" if p.suffix else "no extension"
            raise OutputError(f"{what}: {p} has {found}; the formats written are {', '.join(ok)}")
    if exists and not overwrite:
        raise OutputError(f"{what}: {p} already exists; {hint}")
    _check_inputs(p, what, inputs)
    _check_writable(p, what)
    return p


def check_folder(
    path: str | os.PathLike[str],
    kind: FolderKind,
    what: str = "output",
    *,
    overwrite: bool = False,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    hint: str = PYTHON_HINT,
) -> Path:
    """Check, before any work, that an output folder of ``kind`` can be written
    at ``path``: it is missing or empty, or it is a complete one of ``kind`` and
    ``overwrite`` is set; it holds none of ``inputs``; its parent can be written.
    Returns ``path`` as a Path."""
    p = Path(path)
    _check_name(p, what)
    st = lstat_entry(p, what)
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputError(
            f"{what}: {p} is a symbolic link; give the folder it points to, or a new name"
        )
    if st is not None:
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(
                f"{what}: {p} exists and is not a folder; facerelight never replaces it "
                "(give a new name)"
            )
        try:
            with os.scandir(p) as it:
                empty = next(it, None) is None
        except OSError as e:
            raise OutputError(f"{what}: cannot read the folder {p} ({e.strerror or e})") from e
        if not empty:
            complete = kind.is_complete(p)
            foreign = [] if complete else kind.foreign(p)
            if foreign:
                listed = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise OutputError(
                    f"{what}: {p} is {kind.description} but also holds {listed}, which "
                    "facerelight did not write and never deletes (move it out, or give a new "
                    "name)"
                )
            if not complete:
                raise OutputError(
                    f"{what}: {p} is a folder that is not {kind.description}; facerelight "
                    "never replaces it (give a new name)"
                )
            if not overwrite:
                raise OutputError(f"{what}: {p} already holds {kind.description}; {hint}")
    _check_inputs(p, what, inputs)
    _check_writable(p, what)
    return p


# -- writing -----------------------------------------------------------------


# Who is told of the folders made for outputs (see notices); none by default.
_SAY_MADE: list[Callable[[str], None]] = []


@contextmanager
def notices(say: Callable[[str], None]) -> Iterator[None]:
    """Within the block, each folder made for an output is said through
    ``say``, one line a write: ``made folder PATH`` (``made folders A, B``
    for several). The command line runs every command inside one."""
    _SAY_MADE.append(say)
    try:
        yield
    finally:
        _SAY_MADE.remove(say)


def make_folder(
    path: str | os.PathLike[str], what: str = "output", *, target: Path | None = None
) -> list[Path]:
    """Make the folder ``path`` and the missing folders above it; each folder
    made is said (see :func:`notices`). One that would be made directly under
    the root is refused (OutputError; ``target``, the output the folder is
    made for, is named in the messages). Returns the folders made, outermost
    first."""
    p = Path(path)
    t = p if target is None else target
    existing, missing = _missing(p)
    _check_not_under_root(t, existing, missing, what)
    for_t = "" if target is None else f" for {t}"
    if not missing and not existing.is_dir():
        raise OutputError(f"{what}: cannot make the folder {p}{for_t} (a file is in its place)")
    made: list[Path] = []
    try:
        for folder in missing:
            try:
                os.mkdir(folder, 0o777)
            except FileExistsError:
                if not folder.is_dir():
                    raise
                continue  # made meanwhile by another writer: not ours to say
            made.append(folder)
    except OSError as e:
        raise OutputError(f"{what}: cannot make the folder {p}{for_t} ({e.strerror or e})") from e
    finally:
        if made and _SAY_MADE:
            names = ", ".join(str(f) for f in made)
            _SAY_MADE[-1](f"made folder{'s' if len(made) > 1 else ''} {names}")
    return made


def _mkdir_parent(p: Path, what: str) -> None:
    make_folder(p.parent, what, target=p)


def _write_failed(p: Path, what: str, e: OSError) -> OutputError:
    return OutputError(f"{what}: could not write {p} ({e.strerror or e})")


def prepare_file(path: str | os.PathLike[str], what: str = "output") -> Path:
    """Before a file is written at ``path`` (by a writer that itself writes a
    temporary file and renames it): refuse a folder or a non-regular file there,
    make the parent folders and clean the debris of earlier writes."""
    p = Path(path)
    _check_name(p, what)
    st = lstat_entry(p, what)
    if st is not None and not stat.S_ISREG(st.st_mode) and not stat.S_ISLNK(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise OutputError(f"{what}: {p} is {kind}; facerelight never replaces it")
    _mkdir_parent(p, what)
    clean_debris(p)
    return p


def write_bytes(path: str | os.PathLike[str], data: bytes, what: str = "output") -> Path:
    """Write ``data`` at ``path`` atomically (a temporary file beside it, renamed).
    An existing regular file is replaced; see :func:`check_file` to refuse it."""
    p = prepare_file(path, what)
    try:
        tmp = _new_temp(p, folder=False)
    except OSError as e:
        raise _write_failed(p, what, e) from e
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException as e:
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(e, OSError):
            raise _write_failed(p, what, e) from e
        raise
    return p


_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False where the system or the file system
    does not offer it (the caller falls back), OSError for any other failure."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def _commit_folder(tmp: Path, target: Path) -> None:
    """Put the complete folder ``tmp`` at ``target``; an existing ``target`` (an
    empty folder or one the caller checked may be replaced) stays whole until the
    swap and is removed after it."""
    if not os.path.lexists(target):
        if not _renameat2(tmp, target, _RENAME_NOREPLACE):
            os.rename(tmp, target)
        return
    if _renameat2(tmp, target, _RENAME_EXCHANGE):
        shutil.rmtree(tmp, ignore_errors=True)  # the old folder, now at tmp's name
        return
    old = _new_temp(target, folder=True)
    os.rmdir(old)
    os.rename(target, old)
    os.rename(tmp, target)
    shutil.rmtree(old, ignore_errors=True)


def write_folder(
    path: str | os.PathLike[str],
    fill: Callable[[Path], None],
    kind: FolderKind,
    what: str = "output",
    *,
    overwrite: bool = False,
) -> Path:
    """Run ``fill(tmp)`` on a new temporary folder beside ``path`` and put it at
    ``path`` in one step. ``path`` is checked as by :func:`check_folder` (again,
    after ``fill``, in case it changed meanwhile). On any failure the temporary
    folder is removed and ``path`` is as it was."""
    p = check_folder(path, kind, what, overwrite=overwrite)
    _mkdir_parent(p, what)
    clean_debris(p, kind)
    try:
        tmp = _new_temp(p, folder=True)
    except OSError as e:
        raise _write_failed(p, what, e) from e
    try:
        fill(tmp)
        check_folder(p, kind, what, overwrite=overwrite)
        _commit_folder(tmp, p)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise _write_failed(p, what, e) from e
        raise
    return p


# -- JSON that is JSON -------------------------------------------------------


def finite_json(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None: JSON has no
    such numbers (``json.dumps`` would write ``Infinity``, which no JSON reader
    takes)."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if (
        isinstance(value, numbers.Real)
        and not isinstance(value, numbers.Integral)
        and not math.isfinite(value)
    ):
        return None
    return value
