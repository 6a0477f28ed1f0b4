"""What one batch worker does: load assets once, keep one renderer per frame
size, draw an item and encode it. The same :class:`Worker` runs in a local
process (:mod:`facerelight.batch.engines`) or as a Ray actor; either way it
returns the encoded file to the driver, which alone writes outputs."""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

__all__ = ["Worker", "run_task", "init_process"]


def _one_line(e: BaseException) -> str:
    text = str(e) or type(e).__name__
    return " ".join(text.split())


class Worker:
    """A renderer per (size, preset), created once, and the assets loaded so far."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        # Before the first renderer opens the GPU device (lavapipe reads
        # LP_NUM_THREADS when the device is made).
        for k, v in (env or {}).items():
            os.environ[k] = v
        self._renderers: dict[tuple[Any, ...], Any] = {}
        self._assets: dict[str, Any] = {}
        # Frames are encoded through a file (the core's writers take paths):
        # in memory where there is a tmpfs, one file per item, removed at once.
        shm = "/dev/shm"
        self._tmp_dir = shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None
        self._asset_dirs: list[str] = []
        _clean_asset_copies()
        self.pid = os.getpid()
        self.host = socket.gethostname()

    def close(self) -> None:
        for d in self._asset_dirs:
            shutil.rmtree(d, ignore_errors=True)
        self._asset_dirs.clear()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def _renderer(self, size: tuple[int, int], preset: str | None) -> Any:
        key = (size, preset)
        r = self._renderers.get(key)
        if r is None:
            from ..rendering.presets import preset as get_preset
            from ..rendering.renderer import DEFAULT_TARGET, Renderer

            settings = (
                get_preset(preset).renderer_settings() if preset else {"target": DEFAULT_TARGET}
            )
            r = self._renderers[key] = Renderer(size=size, **settings)
        return r

    def _asset(self, ref: dict[str, Any]) -> Any:
        """The asset of `ref`, loaded once: from its ``path``, or (on a cluster
        without a shared file system) from its files' bytes in ``blob``."""
        key = ref["key"]
        cached = self._assets.get(key)
        if cached is None:
            from ..io.asset import RelightableFace

            try:
                path = ref["path"]
                if ref.get("blob") is not None:
                    import ray

                    files: dict[str, bytes] = ray.get(ref["blob"])
                    path = Path(tempfile.mkdtemp(prefix=f"{_COPY_PREFIX}{os.getpid()}-"))
                    self._asset_dirs.append(str(path))
                    for name, data in files.items():
                        (path / name).parent.mkdir(parents=True, exist_ok=True)
                        (path / name).write_bytes(data)
                face = RelightableFace.load(path)
                cached = (face, _params(face), None)
            except Exception as e:  # kept: every item of a bad asset fails alike
                text = _one_line(e)  # "asset: PATH: ..." names it once
                if not text.startswith("asset:"):
                    text = f"asset: {ref['name']}: {text}"
                cached = (None, None, text)
            self._assets[key] = cached
        return cached

    def run(self, task: dict[str, Any]) -> dict[str, Any]:
        """Draws and encodes one item; a failure is returned, not raised."""
        out: dict[str, Any] = {"key": task["key"], "worker": {"pid": self.pid, "host": self.host}}
        t0 = time.perf_counter()
        try:
            face, params, error = self._asset(task["asset"])
            if error is not None:
                out["error"] = error
                return out
            cam = face.camera if task["size"] is None else face.camera.resized(*task["size"])
            r = self._renderer(cam.size, task["preset"])
            t1 = time.perf_counter()
            image, drawn = self._draw(face, cam, r, task)
            t2 = time.perf_counter()
            out["data"] = self._encode(image, task["ext"])
            t3 = time.perf_counter()
        except Exception as e:
            out["error"] = f"{type(e).__name__}: {_one_line(e)}"
            if os.environ.get("FACERELIGHT_DEBUG", "") not in ("", "0"):
                out["traceback"] = traceback.format_exc()
            return out
        out["timings"] = {"load": t1 - t0, "render": t2 - t1, "encode": t3 - t2}
        out["lights"] = drawn
        out["asset_params"] = params
        out["size"] = [int(image.shape[1]), int(image.shape[0])]
        return out

    def _draw(
        self, face: Any, cam: Any, r: Any, task: dict[str, Any]
    ) -> tuple[Any, list[dict[str, Any]]]:
        from dataclasses import asdict

        from ..rendering.relight import in_face_units, relight

        lights = task["lights"]
        image = relight(
            face, lights, ambient=task["ambient"], camera=cam, renderer=r, preset=task["preset"]
        )
        drawn = [asdict(x) for x in in_face_units(face, lights)]
        return image, drawn

    def _encode(self, image: Any, ext: str) -> bytes:
        from .. import _core
        from ..io.images import _as_rgb

        fd, name = tempfile.mkstemp(prefix="facerelight-frame-", suffix=ext, dir=self._tmp_dir)
        os.close(fd)
        p = Path(name)
        try:
            writer = _core.write_png if ext == ".png" else _core.write_exr
            writer(str(p), _as_rgb(image, "image"))
            return p.read_bytes()
        finally:
            p.unlink(missing_ok=True)


# The copies of assets a worker makes from the object store:
# TMPDIR/facerelight-asset-PID-XXXX, removed by the worker at the end, or
# by the next worker on the machine when the one that made it was killed.
_COPY_PREFIX = "facerelight-asset-"


def _clean_asset_copies() -> None:
    base = Path(tempfile.gettempdir())
    try:
        found = [p for p in base.iterdir() if p.name.startswith(_COPY_PREFIX)]
    except OSError:
        return
    for p in found:
        pid = p.name[len(_COPY_PREFIX) :].split("-", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except OSError:
            pass


def _params(face: Any) -> dict[str, Any]:
    """The asset's parameters worth keeping with each item (its camera is in
    the asset; the skin model and the light it was measured under are here)."""
    p = face.params()
    keep = ("format_version", "material", "flash", "ambient_rgb", "shading", "eyes")
    return {k: p[k] for k in keep if k in p}


# -- the local engine's process pool ------------------------------------------

_worker: Worker | None = None


def init_process(env: dict[str, str]) -> None:
    """A pool process's initializer: Ctrl-C is the driver's to handle (it
    stops the pool), and the worker's renderer is made on its first item."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    global _worker
    _worker = Worker(env)


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    assert _worker is not None, "init_process was not run"
    return _worker.run(task)
