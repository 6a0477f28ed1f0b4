"""The batch driver: acquire, plan, resume, draw on an engine, record.

Only the driver writes in the output folder, so an item is recorded once
however often a worker retried it:

- each image is written atomically (a temporary file beside it, fsynced,
  renamed: :func:`facerelight.io.outputs.write_bytes`), then its line is
  appended to ``index.jsonl`` and fsynced. A line is the proof that its file
  is complete.
- on start, ``index.jsonl`` is read back: a torn last line (a process killed
  while writing it), a line whose file is missing or whose sha256 differs,
  or one drawn with other settings is dropped, the index rewritten without
  them (atomically) and those items are drawn again; the others are skipped.
- ``errors.jsonl`` holds the items that failed in this run (one JSON line
  each: asset, condition, error); a rerun tries them again.
- a lock on ``OUT/.batch.lock`` keeps two runs from writing one folder.
- the folder, and the files a run writes, are checked before anything is
  written (:mod:`facerelight.batch.folder`): nothing of the user's is
  replaced, and nothing is written through a symbolic link.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import signal
import stat
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io.outputs import OutputError, finite_json, make_folder, write_bytes
from . import folder as _folder
from .folder import ACQUIRED, ERRORS, INDEX, LOCK, OWN_FILES, SUMMARY, Folder, read_indexed
from .manifest import Manifest
from .olat import DIRECTIONS_FILE, directions_json
from .plan import (
    AssetSource,
    Condition,
    Item,
    asset_identity,
    asset_sources,
    condition_names,
    item_file,
    items_of,
    prefixed,
    resolve,
)

__all__ = ["BatchSummary", "run_batch", "read_index", "INDEX", "ERRORS", "SUMMARY"]

_REQUIRED = ("asset", "condition", "file", "sha256", "ms", "fingerprint")


@dataclass
class BatchSummary:
    """What a run did: item counts, images a second, where the time went
    (seconds; ``load``, ``render`` and ``encode`` summed over the workers)."""

    total: int = 0
    done: int = 0
    skipped: int = 0
    failed: int = 0
    interrupted: bool = False
    seconds: float = 0.0
    times: dict[str, float] = field(
        default_factory=lambda: {
            "acquire": 0.0,
            "load": 0.0,
            "render": 0.0,
            "encode": 0.0,
            "write": 0.0,
        }
    )
    engine: str = ""
    workers: int = 0
    worker_restarts: int = 0

    @property
    def images_per_s(self) -> float:
        return self.done / self.seconds if self.seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "total": self.total,
            "done": self.done,
            "skipped": self.skipped,
            "failed": self.failed,
            "interrupted": self.interrupted,
            "seconds": self.seconds,
            "images_per_s": self.images_per_s,
            "times_s": dict(self.times),
            "engine": self.engine,
            "workers": self.workers,
            "worker_restarts": self.worker_restarts,
        }

    def lines(self) -> list[str]:
        t = self.times
        head = "interrupted" if self.interrupted else "finished"
        return [
            f"{head}: {self.done} done, {self.skipped} skipped (already complete), "
            f"{self.failed} failed, of {self.total} items",
            f"  {self.images_per_s:.2f} images/s over {self.seconds:.2f} s "
            f"({self.engine}, {self.workers} worker(s))",
            f"  time: acquire {t['acquire']:.2f} s, load {t['load']:.2f} s, "
            f"render {t['render']:.2f} s, encode {t['encode']:.2f} s (summed over workers), "
            f"write {t['write']:.2f} s",
        ]


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@contextmanager
def _whole() -> Iterator[None]:
    """Ctrl-C and SIGTERM held off while a record is written and counted: an
    index line appended is counted in the summary, one not appended is not.
    Their handlers are swapped for one that notes the signal, which is then
    handed to the handler it was meant for as soon as the record is whole.
    (Blocking the signals would not do: one sent to the process reaches
    whichever of its threads does not block it, the pool's among them.)"""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield  # signals are the main thread's to handle, not this one's
        return
    caught: list[tuple[int, Any]] = []
    before: dict[int, Any] = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler is not None:  # None: a handler not set from Python, left alone
            before[signum] = signal.signal(signum, lambda n, f: caught.append((n, f)))
    try:
        yield
    finally:
        for held, handler in before.items():
            signal.signal(held, handler)
        for n, frame in caught:
            handler = before[n]
            if callable(handler):
                handler(n, frame)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(n)


def read_index(out: Path) -> tuple[list[dict[str, Any]], int]:
    """The entries of ``out/index.jsonl`` that are whole lines of JSON with
    the keys of an entry (the last of each item's, should one be there twice),
    and how many lines were dropped."""
    p = out / INDEX
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        return [], 0
    except OSError as err:
        raise OutputError(f"output: could not read {p} ({err.strerror or err})") from err
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OutputError(f"output: {p} is not a regular file")
        raw = f.read()
    lines = raw.split(b"\n")
    dropped = 0
    if lines and lines[-1] != b"":
        dropped += 1  # torn: the run was killed while writing it
    entries: dict[tuple[str, str], dict[str, Any]] = {}
    for line in lines[:-1]:
        try:
            e = json.loads(line)
        except (ValueError, RecursionError):
            dropped += 1
            continue
        if not isinstance(e, dict) or any(k not in e for k in _REQUIRED):
            dropped += 1
            continue
        k = (str(e["asset"]), str(e["condition"]))
        if k in entries:
            dropped += 1
        entries[k] = e
    return list(entries.values()), dropped


class _Journal:
    """``index.jsonl`` and ``errors.jsonl``, appended a whole line at a time,
    each line flushed to disk before the next item is recorded."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self._fds: dict[str, int] = {}

    def append(self, name: str, entry: dict[str, Any]) -> None:
        fd = self._fds.get(name)
        if fd is None:
            fd = self._fds[name] = os.open(
                self.out / name, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666
            )
        line = json.dumps(finite_json(entry), allow_nan=False, separators=(",", ":")) + "\n"
        data = line.encode()
        while data:
            n = os.write(fd, data)
            data = data[n:]
        os.fsync(fd)

    def close(self) -> None:
        for fd in self._fds.values():
            os.close(fd)
        self._fds.clear()


def _lock(out: Path) -> int:
    try:
        fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as e:
        raise OutputError(f"output: cannot open {out / LOCK} ({e.strerror or e})") from e
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise OutputError(
            f"output: another facerelight batch is writing {out}; wait for it or choose another -o"
        ) from None
    return fd


def _find_mesh(folder: Path) -> Path:
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".obj", ".ply"))
    if len(found) != 1:
        raise InputError(
            f"{folder} holds {len(found)} meshes (.obj/.ply); give the scan as 'mesh' in a manifest"
        )
    return found[0]


def _first(folder: Path, names: tuple[str, ...]) -> Path | None:
    return next((folder / n for n in names if (folder / n).is_file()), None)


def _acquire(src: AssetSource, out: Path, say: Callable[[str], None]) -> float:
    """Acquires a capture into ``out/.acquired/NAME.face`` (once: a later run
    reuses it while the capture's files are unchanged); sets ``src.path``."""
    from ..acquisition.pipeline import acquire
    from ..io.asset import RelightableFace
    from .plan import CAPTURE_PHOTOS, CAPTURE_PROBES

    t = time.perf_counter()
    folder = Path(str(src.capture))
    if not folder.is_dir():
        raise InputError(f"capture: {folder} is not a folder")
    photo = _first(folder, CAPTURE_PHOTOS)
    probe = _first(folder, CAPTURE_PROBES)
    if photo is None or probe is None or not (folder / "camera.json").is_file():
        raise InputError(f"capture: {folder} needs flash.png, probe.png and camera.json")
    mesh = Path(src.mesh) if src.mesh else _find_mesh(folder)
    mask = _first(folder, ("skin_mask.png",))
    ljson = sorted(folder.glob("*.ljson"))
    inputs = [mesh, photo, probe, folder / "camera.json", *([mask] if mask else []), *ljson[:1]]
    stamp = hashlib.sha256()
    for p in inputs:
        st = p.stat()
        stamp.update(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode())
    target = out / ACQUIRED / f"{src.name}.face"
    stamp_file = out / ACQUIRED / f"{src.name}.stamp"
    try:
        if stamp_file.read_text() == stamp.hexdigest():
            RelightableFace.load(target)
            src.path = str(target)
            return 0.0
    except (OSError, Exception):
        pass
    say(f"acquiring {src.name} from {folder}")
    a = acquire(
        mesh, photo, folder / "camera.json", probe, mask=mask, landmarks=ljson[0] if ljson else None
    )
    a.face.save(target, overwrite=True)
    write_bytes(stamp_file, stamp.hexdigest().encode(), "acquired asset stamp")
    src.path = str(target)
    return time.perf_counter() - t


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_batch(
    manifest: Manifest,
    out: str | os.PathLike[str],
    *,
    engine: str | None = None,
    workers: int | None = None,
    address: str | None = None,
    threads_per_worker: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
    say: Callable[[str], None] = _say,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> BatchSummary:
    """Draws every item of `manifest` not already complete in `out`.

    `engine`, `workers`, `address` default to the manifest's.
    `threads_per_worker` sets lavapipe's threads per worker
    (``LP_NUM_THREADS``; None leaves it as the environment has it).
    `out` is a new or empty folder, or one an earlier batch wrote; a folder
    holding other files only with `overwrite`, which writes the batch beside
    them (a file the batch did not write is never replaced, whatever
    `overwrite` says; an asset folder is never written into).
    Every argument and the folder are checked before anything is written.
    `on_result` is called with each index entry (or error entry, which has
    ``error``) once it is recorded. A Ctrl-C stops the workers, leaves
    everything recorded so far complete and raises KeyboardInterrupt; the
    summary is written to ``out/summary.json`` either way."""
    from .engines import check_engine, join_ray, make_engine

    root = Path(out)
    engine = engine or manifest.engine
    workers = workers or manifest.workers
    address = address if address is not None else manifest.address
    check_engine(engine, workers, address, threads_per_worker)
    if not (manifest.lights or (manifest.envs and manifest.env_rotations) or manifest.olat):
        raise InputError("batch: no conditions: give --lights, --envs or --olat")
    if manifest.size is not None:
        check_size(manifest)
    assets = asset_sources(manifest)
    conds = condition_names(manifest)
    place = _check_folder(root, manifest, assets, conds, overwrite)
    # A cluster named by its address is joined before anything is written:
    # one that cannot be is said as a bad --address, the folder untouched.
    joined = engine == "ray" and address is not None and join_ray(address)
    try:
        # Said once, and refused directly under the root, as every output's
        # folders are (io.outputs.make_folder).
        make_folder(root, "output")
        lock = _lock(root)
    except BaseException as e:
        if joined:
            _leave_ray()
        if isinstance(e, OSError):
            raise OutputError(f"output: cannot make the folder {root} ({e.strerror or e})") from e
        raise
    journal = _Journal(root)
    summary = BatchSummary(engine=engine)
    t_start = time.perf_counter()
    eng: Any = None
    planned = False
    try:
        _folder.take(place)
        items, directions = _plan(manifest, assets, conds, root, summary, say)
        planned = True
        # The asset folders are the batch's own layout, made quietly here so
        # that no image's write says it made one.
        for name in sorted({i.asset.name for i in items if i.asset.error is None}):
            (root / name).mkdir(exist_ok=True)
        todo = _resume(root, items, summary, say)
        write_bytes(root / ERRORS, b"", "errors")
        if directions is not None:
            names = sorted({i.asset.name for i in items})
            _folder.claim(place, [f"{a}/{DIRECTIONS_FILE}" for a in names])
            for a in names:
                write_bytes(root / a / DIRECTIONS_FILE, directions_json(directions), "directions")
        ready: list[Item] = []
        for it in todo:
            error = it.asset.error or it.condition.error
            if error is not None:
                _record_error(journal, summary, it, error, on_result)
            else:
                ready.append(it)
        if ready:
            _folder.claim(place, [i.file for i in ready])
            eng = make_engine(engine, workers, address, threads_per_worker, joined)
            summary.workers = eng.workers
            say(f"{len(ready)} items to draw on {eng.name} ({eng.workers} workers)")
            _draw(
                eng,
                ready,
                root,
                journal,
                summary,
                progress,
                on_result,
                manifest.size,
                manifest.preset,
            )
    except KeyboardInterrupt:
        summary.interrupted = True
        raise
    finally:
        if eng is not None:
            summary.worker_restarts = getattr(eng, "restarts", 0)
            try:
                eng.close()
            except Exception:
                pass
        elif joined:
            _leave_ray()
        journal.close()
        summary.seconds = time.perf_counter() - t_start - summary.times["acquire"]
        if planned:  # not for a batch refused before it began
            try:
                body = (json.dumps(summary.to_dict(), indent=1) + "\n").encode()
                write_bytes(root / SUMMARY, body, "summary")
            except OutputError:
                pass
            for line in summary.lines():
                say(line)
        os.close(lock)
    return summary


def _leave_ray() -> None:
    import ray

    try:
        ray.shutdown()
    except Exception:
        pass


def check_size(m: Manifest, arg: str = "size") -> None:
    """Refuses, naming `arg`, a manifest's size over the limits of this
    machine's GPU, as ``render --size`` is (a readback buffer, a texture side)."""
    from ..rendering.presets import preset as get_preset
    from ..rendering.renderer import DEFAULT_TARGET, check_frame_size

    target = get_preset(m.preset).renderer_settings()["target"] if m.preset else DEFAULT_TARGET
    assert m.size is not None
    check_frame_size(tuple(m.size), arg, target)


def _check_folder(
    root: Path, m: Manifest, assets: list[AssetSource], conds: list[Condition], overwrite: bool
) -> Folder:
    """The output folder checked (:func:`facerelight.batch.folder.check_output`)
    against every file the batch may write there, before any is written."""
    files = list(OWN_FILES)
    for a in assets:
        files += [item_file(a, c, m) for c in conds]
        if m.olat:
            files.append(f"{a.name}/{DIRECTIONS_FILE}")
    inputs = [*(x for a in assets for x in (a.path, a.capture, a.mesh)), *m.lights, *m.envs]
    return _folder.check_output(
        root, overwrite=overwrite, asset_dirs=[a.name for a in assets], files=files, inputs=inputs
    )


def _plan(
    m: Manifest,
    assets: list[AssetSource],
    conds: list[Condition],
    root: Path,
    summary: BatchSummary,
    say: Callable[[str], None],
) -> tuple[list[Item], Any]:
    for a in assets:
        if a.capture is not None:
            try:
                summary.times["acquire"] += _acquire(a, root, say)
            except KeyboardInterrupt:
                raise
            except Exception as e:
                a.error = prefixed("capture", e)
        if a.path is not None and a.error is None:
            p = Path(a.path)
            if not p.is_dir():
                a.error = f"asset: {p} is not a folder (expected a facerelight asset)"
            a.identity = asset_identity(p)
    directions = resolve(conds, m)
    for c in conds:
        if c.error:
            say(f"warning: {c.name}: {c.error}")
    for a in assets:
        if a.error:
            say(f"warning: {a.name}: {a.error}")
    items = items_of(assets, conds, m)
    summary.total = len(items)
    return items, directions


def _resume(
    root: Path, items: list[Item], summary: BatchSummary, say: Callable[[str], None]
) -> list[Item]:
    """The items still to draw; the index rewritten with only its sound
    entries. A line's file is read only where it is a regular file inside
    `root` (:func:`facerelight.batch.folder.read_indexed`); a line of an item
    drawn here names that item's own file, or it is dropped unread."""
    entries, dropped = read_index(root)
    wanted = {(i.asset.name, i.condition.name): i for i in items}
    keep: list[dict[str, Any]] = []
    done: set[tuple[str, str]] = set()
    for e in entries:
        k = (str(e["asset"]), str(e["condition"]))
        it = wanted.get(k)
        if it is not None and (e["fingerprint"] != it.fingerprint or e["file"] != it.file):
            dropped += 1
            continue
        if read_indexed(root, e["file"]) != e["sha256"]:
            dropped += 1
            continue
        keep.append(e)
        done.add(k)
    if dropped or (root / INDEX).exists():
        body = "".join(
            json.dumps(e, allow_nan=False, separators=(",", ":")) + "\n" for e in keep
        ).encode()
        write_bytes(root / INDEX, body, "index")
    summary.skipped = sum(1 for k in wanted if k in done)
    if summary.skipped or dropped:
        say(
            f"resuming: {summary.skipped} items complete, {dropped} index line(s) dropped "
            "(torn, missing or changed files, other settings)"
        )
    return [i for k, i in wanted.items() if k not in done]


def _record_error(
    journal: _Journal,
    summary: BatchSummary,
    it: Item,
    error: str,
    on_result: Callable[[dict[str, Any]], None] | None,
    worker: Any = None,
) -> None:
    entry = {
        "asset": it.asset.name,
        "condition": it.condition.name,
        "file": it.file,
        "error": error,
    }
    if worker is not None:
        entry["worker"] = worker
    with _whole():
        journal.append(ERRORS, entry)
        summary.failed += 1
    if on_result is not None:
        on_result(entry)


def _task(it: Item, size: Any, preset: Any) -> dict[str, Any]:
    return {
        "key": it.key,
        "asset": it.asset.ref(),
        "lights": it.condition.lights,
        "ambient": it.condition.ambient,
        "size": None if size is None else tuple(size),
        "preset": preset,
        "ext": Path(it.file).suffix,
    }


def _draw(
    eng: Any,
    items: list[Item],
    root: Path,
    journal: _Journal,
    summary: BatchSummary,
    progress: bool,
    on_result: Callable[[dict[str, Any]], None] | None,
    size: Any,
    preset: Any,
) -> None:
    try:
        from tqdm import tqdm
    except ImportError as e:
        raise InputError(
            "batch: the progress bar needs tqdm (pip install 'facerelight[batch]')"
        ) from e

    by_key = {i.key: i for i in items}
    recorded: set[str] = set()
    bar = tqdm(
        total=len(items),
        unit="img",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
        desc="batch",
    )
    try:
        tasks = (_task(i, size, preset) for i in items)
        for r in eng.results(tasks):
            key = r["key"]
            it = by_key[key]
            if key in recorded:
                continue  # a retried item that had already come back
            recorded.add(key)
            if "error" in r:
                error = r["error"] + (f"\n{r['traceback']}" if "traceback" in r else "")
                _record_error(journal, summary, it, error, on_result, r.get("worker"))
            else:
                entry = _write(root, it, r, summary)
                with _whole():
                    journal.append(INDEX, entry)
                    summary.done += 1
                if on_result is not None:
                    on_result(entry)
            bar.set_postfix(failed=summary.failed, refresh=False)
            bar.update(1)
    finally:
        bar.close()


def _write(root: Path, it: Item, r: dict[str, Any], summary: BatchSummary) -> dict[str, Any]:
    t = time.perf_counter()
    data: bytes = r["data"]
    write_bytes(root / it.file, data, "output")
    dt = time.perf_counter() - t
    for k, v in r["timings"].items():
        summary.times[k] += v
    summary.times["write"] += dt
    timings = {**r["timings"], "write": dt}
    return {
        "asset": it.asset.name,
        "condition": it.condition.name,
        "file": it.file,
        "sha256": sha256(data),
        "ms": round(1000.0 * sum(timings.values()), 3),
        "ms_split": {k: round(1000.0 * v, 3) for k, v in timings.items()},
        "size": r["size"],
        "inputs": {
            "asset": it.asset.capture or it.asset.path,
            "asset_kind": "capture" if it.asset.capture else "asset",
            "condition": it.condition.kind,
            "source": it.condition.source,
            "rotate_deg": it.condition.rotate_deg,
            "ambient": it.condition.spec()["ambient"],
        },
        "lights": r["lights"],
        "asset_params": r["asset_params"],
        "worker": r["worker"],
        "fingerprint": it.fingerprint,
    }
