"""One Renderer shared by several threads, as a web server or a worker pool
would share it: frames are drawn one after another under the renderer's
lock, each bit for bit what it would be alone (issue 11, item 11)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import facerelight as fr

SIZE = (128, 128)
THREADS = 4
FRAMES_PER_THREAD = 3


def _lights(i: int, centre: np.ndarray) -> list[fr.Light]:
    """A point light on a ring around the face, a different one per i."""
    a = 0.7 * i
    offset = np.array([400 * np.sin(a), 100 * np.cos(3 * a), 400 * np.cos(a)])
    return [fr.Light(position=tuple(centre + offset), color=(1.0, 0.8, 0.6))]


def _run_threads(targets: list[Callable[[], Any]]) -> list[BaseException]:
    """Runs each target in its own thread, all released at once; returns
    what they raised."""
    barrier = threading.Barrier(len(targets))
    errors: list[BaseException] = []

    def run(target: Callable[[], Any]) -> None:
        barrier.wait()
        try:
            target()
        except BaseException as e:  # collected and asserted on below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(t,)) for t in targets]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not any(t.is_alive() for t in threads), "a thread hung"
    return errors


@pytest.fixture(scope="module")
def setup(face: fr.Mesh, photo_camera: fr.Camera) -> dict[str, Any]:
    centre = face.positions.mean(axis=0)
    n = THREADS * FRAMES_PER_THREAD
    lights = [_lights(i, centre) for i in range(n)]
    # References drawn one at a time on a renderer of their own.
    alone = fr.Renderer(size=SIZE, target="rgba8")
    refs = [alone.render(face, photo_camera, ls, shadows=True, pcf_radius=0) for ls in lights]
    # The lights differ enough that a frame mixed up with another shows.
    assert all(not np.array_equal(refs[0], r) for r in refs[1:])
    return {"lights": lights, "refs": refs}


def test_four_threads_share_one_renderer(face, photo_camera, setup) -> None:
    r = fr.Renderer(size=SIZE, target="rgba8")
    out: dict[int, np.ndarray] = {}

    def worker(k: int) -> Callable[[], None]:
        def run() -> None:
            for j in range(FRAMES_PER_THREAD):
                i = k * FRAMES_PER_THREAD + j
                img = r.render(face, photo_camera, setup["lights"][i], shadows=True, pcf_radius=0)
                assert img is not None
                out[i] = img

        return run

    errors = _run_threads([worker(k) for k in range(THREADS)])
    assert errors == [], errors
    assert sorted(out) == list(range(THREADS * FRAMES_PER_THREAD))
    for i, img in out.items():
        np.testing.assert_array_equal(img, setup["refs"][i], err_msg=f"frame {i}")


def test_a_stream_and_renders_from_another_thread(face, photo_camera, setup) -> None:
    """A stream's queued frames stay its own while another thread renders."""
    r = fr.Renderer(size=SIZE, target="rgba8")
    lights, refs = setup["lights"], setup["refs"]
    half = len(lights) // 2
    streamed: list[np.ndarray] = []
    rendered: dict[int, np.ndarray] = {}

    def stream() -> None:
        frames = [{"lights": ls} for ls in lights[:half]]
        streamed.extend(
            r.stream(frames, mesh=face, camera=photo_camera, shadows=True, pcf_radius=0)
        )

    def render() -> None:
        for i in range(half, len(lights)):
            img = r.render(face, photo_camera, lights[i], shadows=True, pcf_radius=0)
            assert img is not None
            rendered[i] = img

    errors = _run_threads([stream, render])
    assert errors == [], errors
    assert len(streamed) == half
    for i, img in enumerate(streamed):
        np.testing.assert_array_equal(img, refs[i], err_msg=f"streamed frame {i}")
    for i, img in rendered.items():
        np.testing.assert_array_equal(img, refs[i], err_msg=f"rendered frame {i}")
    assert r._inner.queued_readbacks == 0


def test_a_second_stream_at_once_is_refused(face, photo_camera, setup) -> None:
    """Two streams on one renderer would take each other's queued frames:
    the second is refused, clearly; the first goes on unharmed."""
    r = fr.Renderer(size=SIZE, target="rgba8")
    lights, refs = setup["lights"], setup["refs"]
    common = {"mesh": face, "camera": photo_camera, "shadows": True, "pcf_radius": 0}
    first = r.stream([{"lights": ls} for ls in lights[:3]], **common)
    np.testing.assert_array_equal(next(first), refs[0])
    with pytest.raises(fr.RendererBusyError, match="stream") as info:
        list(r.stream([{"lights": lights[3]}], **common))
    assert isinstance(info.value, RuntimeError)
    assert "one Renderer per stream" in str(info.value)
    rest = list(first)
    for img, ref in zip(rest, refs[1:3], strict=True):
        np.testing.assert_array_equal(img, ref)
    # Once the first is done, a new stream runs.
    again = list(r.stream([{"lights": lights[3]}], **common))
    np.testing.assert_array_equal(again[0], refs[3])
