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
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io.outputs import OutputError, finite_json, write_bytes
from .manifest import Manifest
from .olat import DIRECTIONS_FILE, directions_json
from .plan import AssetSource, Item, asset_identity, asset_sources, items_of, resolve_conditions

__all__ = ["BatchSummary", "run_batch", "read_index", "INDEX", "ERRORS", "SUMMARY"]

INDEX = "index.jsonl"
ERRORS = "errors.jsonl"
SUMMARY = "summary.json"
LOCK = ".batch.lock"
ACQUIRED = ".acquired"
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


def _file_sha(p: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def read_index(out: Path) -> tuple[list[dict[str, Any]], int]:
    """The entries of ``out/index.jsonl`` that are whole lines of JSON with
    the keys of an entry (the last of each item's, should one be there twice),
    and how many lines were dropped."""
    p = out / INDEX
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        return [], 0
    lines = raw.split(b"\n")
    dropped = 0
    if lines and lines[-1] != b"":
        dropped += 1  # torn: the run was killed while writing it
    entries: dict[tuple[str, str], dict[str, Any]] = {}
    for line in lines[:-1]:
        try:
            e = json.loads(line)
        except ValueError:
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
                self.out / name, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666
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
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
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
    progress: bool = True,
    say: Callable[[str], None] = _say,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> BatchSummary:
    """Draws every item of `manifest` not already complete in `out`.

    `engine`, `workers`, `address` default to the manifest's.
    `threads_per_worker` sets lavapipe's threads per worker
    (``LP_NUM_THREADS``; None leaves it as the environment has it).
    `on_result` is called with each index entry (or error entry, which has
    ``error``) once it is recorded. A Ctrl-C stops the workers, leaves
    everything recorded so far complete and raises KeyboardInterrupt; the
    summary is written to ``out/summary.json`` either way."""
    from .engines import make_engine

    root = Path(out)
    if root.exists() and not root.is_dir():
        raise OutputError(f"output: {root} is not a folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"output: cannot make the folder {root} ({e.strerror or e})") from e
    lock = _lock(root)
    journal = _Journal(root)
    summary = BatchSummary(engine=engine or manifest.engine)
    t_start = time.perf_counter()
    eng: Any = None
    planned = False
    try:
        items, directions = _plan(manifest, root, summary, say)
        planned = True
        todo = _resume(root, items, summary, say)
        write_bytes(root / ERRORS, b"", "errors")
        if directions is not None:
            for a in {i.asset.name for i in items}:
                write_bytes(root / a / DIRECTIONS_FILE, directions_json(directions), "directions")
        ready: list[Item] = []
        for it in todo:
            error = it.asset.error or it.condition.error
            if error is not None:
                _record_error(journal, summary, it, error, on_result)
            else:
                ready.append(it)
        if ready:
            eng = make_engine(
                engine or manifest.engine,
                workers or manifest.workers,
                address if address is not None else manifest.address,
                threads_per_worker,
            )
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


def _plan(
    m: Manifest, root: Path, summary: BatchSummary, say: Callable[[str], None]
) -> tuple[list[Item], Any]:
    assets = asset_sources(m)
    for a in assets:
        if a.capture is not None:
            try:
                summary.times["acquire"] += _acquire(a, root, say)
            except KeyboardInterrupt:
                raise
            except Exception as e:
                a.error = f"capture: {' '.join(str(e).split())}"
        if a.path is not None and a.error is None:
            p = Path(a.path)
            if not p.is_dir():
                a.error = f"asset: {p} is not a folder (expected a facerelight asset)"
            a.identity = asset_identity(p)
    conds, directions = resolve_conditions(m)
    if not conds:
        raise InputError("batch: no conditions: give --lights, --envs or --olat")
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
    """The items still to draw; the index rewritten with only its sound entries."""
    entries, dropped = read_index(root)
    wanted = {(i.asset.name, i.condition.name): i for i in items}
    keep: list[dict[str, Any]] = []
    done: set[tuple[str, str]] = set()
    for e in entries:
        k = (str(e["asset"]), str(e["condition"]))
        f = root / str(e["file"])
        sound = _file_sha(f) == e["sha256"]
        it = wanted.get(k)
        if it is not None and (
            not sound or e["fingerprint"] != it.fingerprint or e["file"] != it.file
        ):
            dropped += 1
            continue
        if not sound:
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
