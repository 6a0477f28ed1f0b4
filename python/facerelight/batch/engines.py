"""Where a batch's items are drawn: a local process pool, or a Ray cluster.

Both engines take tasks and yield the workers' results (the encoded image,
or the item's error) as they arrive, in any order. A worker that dies
mid-item (killed, out of memory) loses nothing: its items go back in the
queue, at most :data:`MAX_ATTEMPTS` times each, and only the driver writes
outputs, so each item is recorded once whatever was retried.

- ``local``: a pool of ``workers`` processes (spawned, not forked: each
  opens its own GPU device), each with one :class:`~facerelight.batch.worker.Worker`.
- ``ray``: ``workers`` Ray actors, each a Worker with its own renderer,
  one GPU each (``num_gpus``) when the cluster has GPUs; assets travel
  through Ray's object store, so the nodes need no shared file system.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

from ..errors import InputError

__all__ = ["LocalEngine", "RayEngine", "make_engine", "MAX_ATTEMPTS", "worker_env"]

# Tries per item when its worker dies under it.
MAX_ATTEMPTS = 3
# Items queued per worker: one drawing, one waiting, so no worker idles
# while the driver writes.
_PER_WORKER = 2


def worker_env(threads_per_worker: int | None) -> dict[str, str]:
    """The environment of each worker: lavapipe's rasterizer threads."""
    if threads_per_worker is None:
        return {}
    return {"LP_NUM_THREADS": str(int(threads_per_worker))}


def _died(task: dict[str, Any], why: str) -> dict[str, Any]:
    return {"key": task["key"], "error": f"the worker died {MAX_ATTEMPTS} times on it ({why})"}


class LocalEngine:
    """A spawned process pool of `workers` processes."""

    name = "local"

    def __init__(self, workers: int, env: dict[str, str]) -> None:
        self.workers = workers
        self._env = env
        self._pool: Any = None
        self.restarts = 0

    def _start(self) -> Any:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from .worker import init_process

        self._pool = ProcessPoolExecutor(
            self.workers,
            mp_context=mp.get_context("spawn"),
            initializer=init_process,
            initargs=(self._env,),
        )
        return self._pool

    def results(self, tasks: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        from .worker import run_task

        pending = deque(tasks)
        attempts: dict[str, int] = {}
        in_flight: dict[Any, dict[str, Any]] = {}
        pool = self._pool or self._start()
        while pending or in_flight:
            broken = False
            while pending and len(in_flight) < self.workers * _PER_WORKER:
                t = pending.popleft()
                try:
                    in_flight[pool.submit(run_task, t)] = t
                except BrokenProcessPool:  # a process ended since the last wait
                    pending.appendleft(t)
                    broken = True
                    break
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED) if in_flight else (set(), set())
            for f in done:
                t = in_flight.pop(f)
                try:
                    yield f.result()
                except BrokenProcessPool:
                    broken = True
                    attempts[t["key"]] = attempts.get(t["key"], 0) + 1
                    if attempts[t["key"]] >= MAX_ATTEMPTS:
                        yield _died(t, "a pool process ended")
                    else:
                        pending.appendleft(t)
            if broken:
                # Every item in flight is lost with the pool: back in the queue.
                for f, t in in_flight.items():
                    f.cancel()
                    pending.appendleft(t)
                in_flight.clear()
                self._stop()
                self.restarts += 1
                pool = self._start()

    def _stop(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)

    def close(self) -> None:
        self._stop()


class RayEngine:
    """`workers` Ray actors on the cluster at `address` (None: a local one)."""

    name = "ray"

    def __init__(self, workers: int | None, address: str | None, env: dict[str, str]) -> None:
        try:
            import ray
        except ImportError as e:
            raise InputError(
                "--engine ray: Ray is not installed (pip install 'facerelight[ray]')"
            ) from e
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                # A cluster of this machine alone, started for the batch.
                kwargs["object_store_memory"] = 256 << 20
            ray.init(address=address, **kwargs)
            self._started = True
        res = ray.cluster_resources()
        cpus, gpus = float(res.get("CPU", 1.0)), float(res.get("GPU", 0.0))
        n = workers or int(gpus or cpus) or 1
        self.workers = n
        opts: dict[str, Any] = {
            "num_cpus": min(1.0, cpus / n),
            "max_restarts": -1,
            "max_task_retries": 0,
        }
        if gpus:
            opts["num_gpus"] = min(1.0, gpus / n)
        from .worker import Worker

        actor = ray.remote(Worker).options(**opts)
        self._actors: list[Any] = [actor.remote(env) for _ in range(n)]
        self.gpus = gpus
        self._blobs: dict[str, Any] = {}
        self.restarts = 0

    def share_asset(self, ref: dict[str, Any]) -> dict[str, Any]:
        """`ref` with its files in the object store (once per asset)."""
        from pathlib import Path

        key = ref["key"]
        if key not in self._blobs:
            root = Path(ref["path"])
            files = {}
            try:
                for p in sorted(root.rglob("*")):
                    if p.is_file() and "figures" not in p.relative_to(root).parts:
                        files[str(p.relative_to(root))] = p.read_bytes()
            except OSError:
                files = {}
            self._blobs[key] = self._ray.put(files) if files else None
        return {**ref, "blob": self._blobs[key]}

    def results(self, tasks: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        ray = self._ray
        pending = deque(self.share_asset_of(t) for t in tasks)
        attempts: dict[str, int] = {}
        in_flight: dict[Any, tuple[dict[str, Any], int]] = {}
        load = [0] * len(self._actors)
        while pending or in_flight:
            while pending and min(load) < _PER_WORKER:
                i = load.index(min(load))
                t = pending.popleft()
                in_flight[self._actors[i].run.remote(t)] = (t, i)
                load[i] += 1
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in ready:
                t, i = in_flight.pop(ref)
                load[i] -= 1
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as e:
                    # The actor died (it is restarted): the item goes again.
                    self.restarts += 1
                    attempts[t["key"]] = attempts.get(t["key"], 0) + 1
                    if attempts[t["key"]] >= MAX_ATTEMPTS:
                        yield _died(t, type(e).__name__)
                    else:
                        pending.appendleft(t)
                    continue
                yield result

    def share_asset_of(self, task: dict[str, Any]) -> dict[str, Any]:
        if task["asset"].get("path") is None:
            return task
        return {**task, "asset": self.share_asset(task["asset"])}

    def close(self) -> None:
        ray = self._ray
        try:  # the copies of the assets each actor made
            ray.get([a.close.remote() for a in self._actors], timeout=10)
        except Exception:
            pass
        for a in self._actors:
            try:
                ray.kill(a)
            except Exception:
                pass
        self._actors.clear()
        if self._started:
            ray.shutdown()


def make_engine(
    engine: str, workers: int | None, address: str | None, threads_per_worker: int | None
) -> Any:
    """The engine named `engine` (``local`` or ``ray``)."""
    env = worker_env(threads_per_worker)
    if engine == "local":
        if address is not None:
            raise InputError("--address: goes with --engine ray")
        return LocalEngine(workers or os.cpu_count() or 1, env)
    if engine == "ray":
        return RayEngine(workers, address, env)
    raise InputError(f"engine: expected 'local' or 'ray', got {engine!r}")
