"""The live view's server without a browser: its socket, bad controls,
downloads, and that it serves nothing from the disk."""

from __future__ import annotations

import asyncio
import http.client
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiohttp
import cv2
import numpy as np
import pytest

import facerelight as fr
import facerelight.live
from facerelight.viewer.server import Viewer, ViewerThread
from facerelight.viewer.state import ViewState, parse_state


@pytest.fixture(scope="module")
def server(
    sample_face: fr.RelightableFace, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ViewerThread]:
    env = np.full((32, 64, 3), 0.01, np.float32)
    env[10:14, 12:18] = 40.0
    path = tmp_path_factory.mktemp("env") / "room.exr"
    fr.write_exr(path, env)
    with ViewerThread(Viewer(sample_face, env=path, size=(256, 256))) as s:
        yield s


def _raw_get(url: str, target: str) -> int:
    """The status of GET `target`, sent as is (no client normalises it)."""
    u = urlsplit(url)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    try:
        c.putrequest("GET", target, skip_host=False, skip_accept_encoding=True)
        c.endheaders()
        return c.getresponse().status
    finally:
        c.close()


@pytest.mark.parametrize(
    "target",
    [
        "/../../../../etc/passwd",
        "/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
        "/..%2f..%2f..%2fetc%2fpasswd",
        "/viewer.js/../../server.py",
        "/static/viewer.js",
        "/server.py",
        "/index.html",
        "//etc/passwd",
        "/download/../state.py",
        "/download/%2e%2e%2fstate.py",
        "/%5c..%5c..%5cetc%5cpasswd",
    ],
)
def test_nothing_but_the_page_is_served(server: ViewerThread, target: str) -> None:
    assert _raw_get(server.url, target) == 404


def test_the_page_and_its_files(server: ViewerThread) -> None:
    for target in ("/", "/viewer.js", "/viewer.css", "/config.json"):
        assert _raw_get(server.url, target) == 200
    assert urlsplit(server.url).hostname == "127.0.0.1"


async def _exchange(url: str, messages: list[Any], wanted: int) -> list[Any]:
    """Sends `messages` on the socket; returns the first `wanted` replies
    (dicts for text, bytes for frames)."""
    out: list[Any] = []
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(url + "ws") as ws:
            for m in messages:
                await ws.send_str(m if isinstance(m, str) else json.dumps(m))
            while len(out) < wanted:
                msg = await asyncio.wait_for(ws.receive(), 30)
                out.append(json.loads(msg.data) if msg.type == aiohttp.WSMsgType.TEXT else msg.data)
    return out


def _state(**over: Any) -> dict[str, Any]:
    return {**ViewState().to_dict(), **over}


def test_a_frame_for_a_state_and_errors_for_bad_values(server: ViewerThread) -> None:
    bad = _state(lights=[{"azimuth": 10, "elevation": 0, "power": -1}])
    replies = asyncio.run(
        _exchange(
            server.url,
            [
                "not json",
                {"type": "state", "seq": 1, "t": 5.0, "state": bad},
                {"type": "state", "seq": 2, "t": 6.0, "state": _state(exposure="bright")},
            ],
            2,
        )
    )
    assert replies[0]["type"] == "error" and "JSON" in replies[0]["message"]
    # The two states may be drawn as one (newest wins): the last is refused.
    assert replies[1]["type"] == "error" and replies[1]["seq"] in (1, 2)
    assert "power" in replies[1]["message"] or "exposure" in replies[1]["message"]
    # The server still draws after bad values.
    good = {"type": "state", "seq": 3, "t": 7.0, "state": _state()}
    meta, jpeg = asyncio.run(_exchange(server.url, [good], 2))
    assert meta["type"] == "frame" and meta["seq"] == 3 and meta["t"] == 7.0
    assert "lighting" in meta["plan"] and meta["ms"] > 0
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (256, 256, 3)
    assert image[96:160, 96:160].mean() > 20 and image[:8, :8].mean() < 10


def test_newest_state_wins(server: ViewerThread) -> None:
    states = [
        {"type": "state", "seq": i, "t": float(i), "state": _state(exposure=i / 10)}
        for i in range(1, 41)
    ]

    async def run() -> list[int]:
        seqs: list[int] = []
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(server.url + "ws") as ws:
                for m in states:
                    await ws.send_str(json.dumps(m))
                while not seqs or seqs[-1] != 40:
                    msg = await asyncio.wait_for(ws.receive(), 30)
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        seqs.append(json.loads(msg.data)["seq"])
        return seqs

    seqs = asyncio.run(run())
    assert seqs == sorted(seqs) and seqs[-1] == 40
    assert len(seqs) < 40  # stale states were dropped, not queued


def test_downloads_are_the_current_frame(server: ViewerThread, tmp_path: Path) -> None:
    lights = [{"azimuth": 70.0, "elevation": 5.0, "color": [1, 0.5, 0.25], "power": 2.0,
               "shadow": False}]  # fmt: skip
    asyncio.run(_exchange(server.url, [{"type": "state", "seq": 1, "state": _state(
        lights=lights, env="room.exr", env_rotation=30)}], 2))  # fmt: skip

    async def get(path: str) -> bytes:
        async with aiohttp.ClientSession() as session:
            async with session.get(server.url + path) as r:
                assert r.status == 200
                return await r.read()

    (tmp_path / "lights.json").write_bytes(asyncio.run(get("download/lights.json")))
    loaded, ambient = fr.load_lights(tmp_path / "lights.json")
    assert ambient is ...
    assert loaded[0].direction == pytest.approx(fr.live.light_direction(70.0, 5.0))
    assert loaded[0].power == 2.0 and loaded[0].casts_shadow is False
    assert len(loaded) > 1  # the environment's lights after the page's
    png = cv2.imdecode(np.frombuffer(asyncio.run(get("download/frame.png")), np.uint8), 1)
    assert png.shape == (256, 256, 3)
    (tmp_path / "frame.exr").write_bytes(asyncio.run(get("download/frame.exr")))
    exr = fr.read_linear(tmp_path / "frame.exr")
    assert exr.shape[:2] == (256, 256) and exr[96:160, 96:160].mean() > 0.01


def test_state_checks_name_the_bad_value() -> None:
    with pytest.raises(fr.InputError, match=r"lights\[0\]\.color"):
        parse_state(_state(lights=[{"color": [2, 0, 0]}]))
    with pytest.raises(fr.InputError, match="at most 8"):
        parse_state(_state(lights=[{}] * 9))
    with pytest.raises(fr.InputError, match="env"):
        parse_state(_state(env="../../etc/passwd"), envs=("room.exr",))
    with pytest.raises(fr.InputError, match="unknown keys"):
        parse_state({"path": "/etc"})
    with pytest.raises(fr.InputError, match="shadows"):
        parse_state(_state(shadows="yes"))
    s = parse_state(_state(preset="fast", lighting="vertex"))
    assert s.preset == "fast" and s.lighting == "vertex"


def test_the_view_command_serves_on_localhost_and_stops_on_sigterm(sample_asset: Path) -> None:
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.request

    proc = subprocess.Popen(
        [sys.executable, "-m", "facerelight", "view", str(sample_asset), "--port", "0",
         "--no-browser", "--size", "128x128"],
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m, line
        with urllib.request.urlopen(m.group(0), timeout=10) as r:
            assert r.status == 200 and b"/viewer.js" in r.read()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 143
        assert "terminated" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()


def test_a_failing_frame_is_said_and_a_page_that_leaves_costs_nothing(
    server: ViewerThread, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = server.viewer.draw
    calls = []

    def broken(state: Any) -> Any:
        calls.append(state)
        if len(calls) == 1:
            raise RuntimeError("the GPU caught fire")
        return real(state)

    monkeypatch.setattr(server.viewer, "draw", broken)
    msg = {"type": "state", "seq": 1, "state": _state()}
    (error,) = asyncio.run(_exchange(server.url, [msg], 1))
    assert error["type"] == "error" and "internal error" in error["message"]

    async def leave_mid_frame() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(server.url + "ws") as ws:
                await ws.send_str(json.dumps({**msg, "seq": 2}))
            # closed before the frame came back

    asyncio.run(leave_mid_frame())
    meta, jpeg = asyncio.run(_exchange(server.url, [{**msg, "seq": 3}], 2))
    assert meta["type"] == "frame" and meta["seq"] == 3 and len(jpeg) > 1000
