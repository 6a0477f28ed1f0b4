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

__all__ = [
    "LocalEngine",
    "RayEngine",
    "check_engine",
    "join_ray",
    "make_engine",
    "MAX_ATTEMPTS",
    "LOCAL_WORKERS_PER_CORE",
    "RAY_CONNECT_TIMEOUT_S",
    "worker_env",
]

# Tries per item when its worker dies under it.
MAX_ATTEMPTS = 3
# The most local workers a core: each is a process with its own renderer (a
# GPU device, its buffers, the assets it loaded); past a few a core they
# only wait for one while holding that memory.
LOCAL_WORKERS_PER_CORE = 4
# How long joining a Ray cluster at --address may take, its first answer
# (a TCP connection) and Ray's own connection to it each.
RAY_CONNECT_TIMEOUT_S = 10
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
        # Whether this engine is the one that connected (and so disconnects).
        self._started = join_ray(address)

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


def join_ray(address: str | None) -> bool:
    """Connects this process to the Ray cluster at `address` (None: starts a
    cluster of this machine alone), unless it is connected already; True
    when this call connected. A cluster that cannot be joined is an
    InputError naming ``--address``; Ray's own lines ("Connecting to
    existing Ray cluster ...", its retries) are not said, only its errors."""
    import logging

    import ray

    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": logging.ERROR,
    }
    if address is None:
        # A cluster of this machine alone, started for the batch.
        kwargs["object_store_memory"] = 256 << 20
    else:
        # Ray tries once a second, 20 times unless told.
        os.environ.setdefault("RAY_gcs_server_port_wait_time_s", str(RAY_CONNECT_TIMEOUT_S))
    try:
        ray.init(address=address, **kwargs)
    except Exception as e:
        if address is None:
            raise
        text = " ".join((str(e) or type(e).__name__).split())[:300]
        raise InputError(f"--address {address}: could not join the Ray cluster ({text})") from e
    return True


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


# What an HTTP/2 client sends first: the preface, then its (empty) SETTINGS
# frame. A Ray cluster's GCS, a gRPC server, answers with a SETTINGS frame
# (frame type 4, the fourth byte of its 9-byte header).
_H2_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
_H2_SETTINGS = 4


def _probe(address: str) -> None:
    """Refuses an address HOST:PORT (or ray://HOST:PORT) where no gRPC server
    (a Ray cluster's GCS, or its client server) answers within
    RAY_CONNECT_TIMEOUT_S: Ray itself would keep trying, and saying so."""
    import socket

    hostport = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port_text = hostport.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise InputError(f"--address: expected auto or HOST:PORT, got {address!r}")
    tls = os.environ.get("RAY_USE_TLS", "0").lower() not in ("", "0", "false")
    head = b""
    try:
        with socket.create_connection((host, int(port_text)), timeout=RAY_CONNECT_TIMEOUT_S) as s:
            if tls:  # a TLS handshake first: the connection is all that is checked
                return
            s.sendall(_H2_HELLO)
            while len(head) < 9:
                block = s.recv(9 - len(head))
                if not block:
                    break
                head += block
    except OSError as e:
        if isinstance(e, TimeoutError):
            why = f"no answer within {RAY_CONNECT_TIMEOUT_S} s"
        else:
            why = e.strerror or str(e) or type(e).__name__
        raise InputError(
            f"--address {address}: no Ray cluster answers there ({why}); start one "
            "(ray start --head) and give its address, or leave --address out to start one here"
        ) from None
    if len(head) < 9 or head[3] != _H2_SETTINGS:
        raise InputError(
            f"--address {address}: no Ray cluster answers there (a server answers, but not "
            "as a Ray cluster's head: give its GCS port, 6379 unless told); or leave "
            "--address out to start one here"
        )


def check_engine(
    engine: str, workers: int | None, address: str | None, threads_per_worker: int | None
) -> None:
    """Refuses, before the batch writes anything, what :func:`make_engine`
    would: an unknown engine, ``address`` without Ray, more local workers
    than LOCAL_WORKERS_PER_CORE a core, Ray not installed, an address no
    server answers."""
    from .manifest import MAX_WORKERS

    if engine not in ("local", "ray"):
        raise InputError(f"engine: expected 'local' or 'ray', got {engine!r}")
    for name, value in (("workers", workers), ("threads_per_worker", threads_per_worker)):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 1
        ):
            raise InputError(f"{name}: expected an integer >= 1, got {value!r}")
    if workers is not None and workers > MAX_WORKERS:
        raise InputError(f"workers: expected at most {MAX_WORKERS}, got {workers}")
    if engine == "local":
        if address is not None:
            raise InputError("--address: goes with --engine ray")
        most = LOCAL_WORKERS_PER_CORE * _cores()
        if workers is not None and workers > most:
            raise InputError(
                f"workers: {workers} local workers on {_cores()} core(s); at most {most} "
                f"({LOCAL_WORKERS_PER_CORE} a core: each holds its own renderer)"
            )
        return
    import importlib.util

    if importlib.util.find_spec("ray") is None:
        raise InputError("--engine ray: Ray is not installed (pip install 'facerelight[ray]')")
    if address is not None and address != "auto":
        _probe(address)


def make_engine(
    engine: str,
    workers: int | None,
    address: str | None,
    threads_per_worker: int | None,
    joined: bool = False,
) -> Any:
    """The engine named `engine` (``local`` or ``ray``), its arguments checked
    (:func:`check_engine`, again). `joined`: this batch connected to the Ray
    cluster already (:func:`join_ray`), and the engine disconnects at its end."""
    env = worker_env(threads_per_worker)
    if engine == "local":
        check_engine(engine, workers, address, threads_per_worker)
        return LocalEngine(workers or os.cpu_count() or 1, env)
    if engine == "ray":
        eng = RayEngine(workers, address, env)
        eng._started = eng._started or joined
        return eng
    raise InputError(f"engine: expected 'local' or 'ray', got {engine!r}")
