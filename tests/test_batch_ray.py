"""facerelight batch on a real Ray cluster of this machine (two workers):
the same records as the local engine, and a worker process killed in the
middle of the batch loses nothing and doubles nothing."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
import ray

from batch_cases import check_output, save_asset
from facerelight.batch import run_batch
from facerelight.batch.manifest import Manifest, with_paths_from


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster of two CPUs, for the whole module."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=128 << 20,
    )
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def asset(tmp_path_factory) -> Path:
    return save_asset(tmp_path_factory.mktemp("ray-asset"))


def _manifest(asset: Path, olat: int) -> Manifest:
    return with_paths_from(
        Manifest(assets=[str(asset)], olat=olat, size=[64, 64], engine="ray"), Path.cwd()
    )


def test_ray_draws_the_same_images_as_the_local_engine(cluster, asset, tmp_path):
    m = _manifest(asset, 6)
    s = run_batch(m, tmp_path / "ray", workers=2, progress=False, say=lambda s: None)
    assert (s.done, s.failed, s.workers, s.engine) == (6, 0, 2, "ray")
    expected = {("me", f"olat-{i:03d}") for i in range(6)}
    on_ray = check_output(tmp_path / "ray", expected)
    assert len({e["worker"]["pid"] for e in on_ray}) == 2  # both actors drew
    local = run_batch(m, tmp_path / "local", engine="local", workers=1, progress=False,
                      say=lambda s: None)  # fmt: skip
    assert local.done == 6
    here = {e["condition"]: e["sha256"] for e in check_output(tmp_path / "local", expected)}
    assert {e["condition"]: e["sha256"] for e in on_ray} == here


def test_a_ray_worker_killed_mid_batch_leaves_every_item_done_once(cluster, asset, tmp_path):
    m = _manifest(asset, 30)
    killed: list[int] = []

    def kill_once(entry):
        if not killed and "worker" in entry:
            killed.append(entry["worker"]["pid"])
            os.kill(entry["worker"]["pid"], signal.SIGKILL)

    s = run_batch(m, tmp_path / "out", workers=2, progress=False, say=lambda s: None,
                  on_result=kill_once)  # fmt: skip
    assert killed
    assert (s.done, s.failed) == (30, 0)
    entries = check_output(tmp_path / "out", {("me", f"olat-{i:03d}") for i in range(30)})
    # The killed actor is restarted as a new process: what it held when it
    # died was drawn again (a restart counted), or it held nothing then and
    # the new process drew what came to it after (a third pid).
    pids = {e["worker"]["pid"] for e in entries}
    assert killed[0] in pids
    assert s.worker_restarts >= 1 or len(pids) >= 3, (s.worker_restarts, pids)
