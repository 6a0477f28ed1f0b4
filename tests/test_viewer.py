"""The live view's server without a browser: its socket, bad controls,
downloads, and that it serves nothing from the disk."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import http.client
import json
import os
import signal
import subprocess
import sys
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


def _download(url: str, name: str) -> bytes:
    """GET url/download/NAME, which must answer 200."""

    async def get() -> bytes:
        async with aiohttp.ClientSession() as session:
            async with session.get(f"{url}download/{name}") as r:
                assert r.status == 200
                return await r.read()

    return asyncio.run(get())


def test_downloads_are_the_current_frame(server: ViewerThread, tmp_path: Path) -> None:
    lights = [{"azimuth": 70.0, "elevation": 5.0, "color": [1, 0.5, 0.25], "power": 2.0,
               "shadow": False}]  # fmt: skip
    asyncio.run(_exchange(server.url, [{"type": "state", "seq": 1, "state": _state(
        lights=lights, env="room.exr", env_rotation=30)}], 2))  # fmt: skip

    (tmp_path / "lights.json").write_bytes(_download(server.url, "lights.json"))
    loaded, ambient = fr.load_lights(tmp_path / "lights.json")
    assert ambient is ...
    assert loaded[0].direction == pytest.approx(fr.live.light_direction(70.0, 5.0))
    assert loaded[0].power == 2.0 and loaded[0].casts_shadow is False
    assert len(loaded) > 1  # the environment's lights after the page's
    png = cv2.imdecode(np.frombuffer(_download(server.url, "frame.png"), np.uint8), 1)
    assert png.shape == (256, 256, 3)
    (tmp_path / "frame.exr").write_bytes(_download(server.url, "frame.exr"))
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


@contextlib.contextmanager
def _view_command(*args: str) -> Iterator[subprocess.Popen[str]]:
    """`facerelight view ARGS --port 0 --no-browser` with its stderr read by
    the test; killed at the end if still running."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "facerelight", "view", *args, "--port", "0", "--no-browser"],
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()


def test_the_view_command_serves_on_localhost_and_stops_on_sigterm(sample_asset: Path) -> None:
    import re
    import urllib.request

    with _view_command(str(sample_asset), "--size", "128x128") as proc:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m, line
        with urllib.request.urlopen(m.group(0), timeout=10) as r:
            assert r.status == 200 and b"/viewer.js" in r.read()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 143
        assert "terminated" in proc.stderr.read()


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


# -- who may talk to the server ----------------------------------------------


def _port(server: ViewerThread) -> int:
    port = urlsplit(server.url).port
    assert port is not None
    return port


async def _handshake(url: str, headers: dict[str, str]) -> int:
    """The status of the socket's handshake with `headers` (101 when let in,
    after one frame drawn through it)."""
    async with aiohttp.ClientSession() as session:
        try:
            async with session.ws_connect(url + "ws", headers=headers) as ws:
                msg = {"type": "state", "seq": 1, "state": _state()}
                await ws.send_str(json.dumps(msg))
                reply = await asyncio.wait_for(ws.receive(), 30)
                assert json.loads(reply.data)["type"] == "frame"
                return 101
        except aiohttp.WSServerHandshakeError as e:
            return e.status


@pytest.mark.parametrize(
    "origin",
    [
        "http://evil.example",
        "null",
        "http://evil.example:{port}",
        "http://127.0.0.1:{port}.evil.example",
        "http://127.0.0.1.evil.example:{port}",
        "http://127.0.0.1:{other}",
        "https://127.0.0.1:{port}",
        "http://127.0.0.1:{port}/",
        "http://user@127.0.0.1:{port}",
        "file://",
        "",
    ],
)
def test_the_socket_refuses_other_origins(server: ViewerThread, origin: str) -> None:
    port = _port(server)
    text = origin.format(port=port, other=port + 1 if port < 65535 else port - 1)
    assert asyncio.run(_handshake(server.url, {"Origin": text})) == 403


def test_the_socket_takes_the_pages_own_origin_or_none(server: ViewerThread) -> None:
    port = _port(server)
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}"):
        assert asyncio.run(_handshake(server.url, {"Origin": origin})) == 101
    # No Origin: not a browser's page (a browser always sends one).
    assert asyncio.run(_handshake(server.url, {})) == 101


def _get(url: str, target: str, host: str | None) -> tuple[int, bytes]:
    """GET `target` with the Host header `host` (none if None), sent as is."""
    u = urlsplit(url)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    try:
        c.putrequest("GET", target, skip_host=True, skip_accept_encoding=True)
        if host is not None:
            c.putheader("Host", host)
        c.endheaders()
        r = c.getresponse()
        return r.status, r.read()
    finally:
        c.close()


ROUTES = ["/", "/viewer.js", "/config.json", "/download/frame.png", "/download/lights.json",
          "/ws", "/etc/passwd"]  # fmt: skip


@pytest.mark.parametrize(
    "host",
    [
        "evil.example:{port}",
        "evil.example",
        "127.0.0.1",
        "127.0.0.1:{other}",
        "localhost.evil.example:{port}",
        "127.0.0.1.nip.io:{port}",
        "[::1]:{port}",  # a loopback address, but not the one bound
        "0.0.0.0:{port}",
        "127.0.0.1:{port}@evil.example",
        "",
        None,
    ],
)
def test_requests_for_other_hosts_are_refused(server: ViewerThread, host: str | None) -> None:
    # The downloads have a frame to give (a refusal is not their 404).
    asyncio.run(_exchange(server.url, [{"type": "state", "seq": 1, "state": _state()}], 2))
    port = _port(server)
    text = None if host is None else host.format(port=port, other=port + 1)
    for target in ROUTES:
        status, body = _get(server.url, target, text)
        if host is None and status == 400:
            continue  # aiohttp's own refusal of HTTP/1.1 without Host
        assert status == 421, target
        assert body == b"refused: the Host header does not name this server\n"


def test_requests_for_its_own_names_are_served(server: ViewerThread) -> None:
    asyncio.run(_exchange(server.url, [{"type": "state", "seq": 1, "state": _state()}], 2))
    port = _port(server)
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LocalHost:{port}"):
        for target in ROUTES[:5]:
            assert _get(server.url, target, host)[0] == 200, (host, target)
        assert _get(server.url, "/etc/passwd", host)[0] == 404


def test_host_names_of_each_kind_of_address() -> None:
    import socket

    from facerelight.viewer.server import host_names

    assert host_names("127.0.0.1") == {"127.0.0.1", "localhost"}
    assert host_names("::1") == {"::1", "localhost"}
    assert host_names("192.0.2.7") == {"192.0.2.7"}
    assert host_names("Example.org") == {"example.org"}
    everywhere = host_names("0.0.0.0")
    assert {"localhost", "127.0.0.1", "::1", socket.gethostname().lower()} <= everywhere
    assert "evil.example" not in everywhere and "0.0.0.0" not in everywhere


def test_a_server_on_every_interface_answers_for_the_machines_names(
    sample_face: fr.RelightableFace,
) -> None:
    import socket

    with ViewerThread(Viewer(sample_face, size=(64, 64)), host="0.0.0.0") as s:
        port = _port(s)
        assert s.url == f"http://127.0.0.1:{port}/"
        for host in (socket.gethostname(), "localhost", "127.0.0.1"):
            assert _get(s.url, "/", f"{host}:{port}")[0] == 200, host
        assert _get(s.url, "/", f"evil.example:{port}")[0] == 421
        origin = f"http://{socket.gethostname()}:{port}"
        assert asyncio.run(_handshake(s.url, {"Origin": origin})) == 101
        assert asyncio.run(_handshake(s.url, {"Origin": "http://evil.example"})) == 403


def _ipv6() -> bool:
    import socket

    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _ipv6(), reason="no IPv6 loopback here")
def test_an_ipv6_server_has_its_address_in_brackets(sample_face: fr.RelightableFace) -> None:
    with ViewerThread(Viewer(sample_face, size=(64, 64)), host="::1") as s:
        port = _port(s)
        assert s.url == f"http://[::1]:{port}/"
        assert _get(s.url, "/", f"[::1]:{port}")[0] == 200
        assert _get(s.url, "/", f"[0:0:0:0:0:0:0:1]:{port}")[0] == 200
        assert _get(s.url, "/", f"localhost:{port}")[0] == 200
        assert _get(s.url, "/", f"::1:{port}")[0] == 421
        assert _get(s.url, "/", f"127.0.0.1:{port}")[0] == 421
        assert asyncio.run(_handshake(s.url, {"Origin": f"http://[::1]:{port}"})) == 101


def test_an_error_reply_does_not_list_the_users_files(server: ViewerThread) -> None:
    msg = {"type": "state", "seq": 1, "state": _state(env="other.exr")}
    (error,) = asyncio.run(_exchange(server.url, [msg], 1))
    assert error["type"] == "error" and "env" in error["message"]
    assert "room.exr" not in error["message"]


def _strict(text: str) -> Any:
    def refuse(constant: str) -> Any:
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_json_nested_30000_deep_is_refused_and_the_socket_goes_on(
    server: ViewerThread, caplog: pytest.LogCaptureFixture
) -> None:
    deep = [
        "[" * 30000 + "]" * 30000,
        '{"type": "state", "seq": 1, "state": ' + '{"a":' * 10000 + "1" + "}" * 10001,
        "[" * 30000,  # never closed
        '["\\"]", ' * 10 + "[" * 30000 + "]" * 30000 + "]",  # brackets in strings, then deep
    ]
    assert all(len(m) < 64 << 10 for m in deep)
    good = {"type": "state", "seq": 2, "t": 1.0, "state": _state()}
    replies = asyncio.run(_exchange(server.url, [*deep, good], len(deep) + 2))
    for reply in replies[: len(deep)]:
        assert reply["type"] == "error" and "nested deeper than 32 levels" in reply["message"]
    meta, jpeg = replies[len(deep) :]
    assert meta["type"] == "frame" and meta["seq"] == 2 and len(jpeg) > 1000
    assert not [r for r in caplog.records if r.exc_info], caplog.text


def test_a_message_nested_as_deep_as_allowed_is_still_read(server: ViewerThread) -> None:
    def nested(levels: int) -> Any:
        value: Any = ']]}}\\"[['  # brackets, quotes and escapes in strings are not nesting
        for _ in range(levels):
            value = ['[{"', value]
        return value

    # The message itself and 31 lists in it: 32 levels, the most taken.
    msg = {"type": "state", "seq": 1, "state": _state(), "x": nested(31)}
    meta, _ = asyncio.run(_exchange(server.url, [msg], 2))
    assert meta["type"] == "frame"
    (error,) = asyncio.run(_exchange(server.url, [{**msg, "x": nested(32)}], 1))
    assert "nested deeper than 32 levels" in error["message"]


@pytest.mark.parametrize("constant", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_a_non_finite_seq_is_not_echoed(server: ViewerThread, constant: str) -> None:
    state = json.dumps(_state())
    raw = f'{{"type": "state", "seq": {constant}, "t": {constant}, "state": {state}}}'

    async def run() -> str:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(server.url + "ws") as ws:
                await ws.send_str(raw)
                msg = await asyncio.wait_for(ws.receive(), 30)
                assert msg.type == aiohttp.WSMsgType.TEXT
                return str(msg.data)

    meta = _strict(asyncio.run(run()))  # valid JSON
    assert meta["type"] == "frame" and meta["seq"] is None and meta["t"] is None


BAD_REQUESTS = [
    b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nBad Header\r\n\r\n",
    b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX: \x01\r\n\r\n",
    b"GET / HTTP/1.1\r\nX: " + b"a" * 10000 + b"\r\n\r\n",
]


def _raw(url: str, data: bytes) -> bytes:
    import socket

    u = urlsplit(url)
    with socket.create_connection((u.hostname, u.port), timeout=10) as s:
        s.sendall(data)
        out = b""  # until the server closes the connection, after its reply
        while chunk := s.recv(65536):
            out += chunk
    return out


@pytest.mark.parametrize("data", BAD_REQUESTS)
def test_a_malformed_request_is_one_line_in_the_log(
    server: ViewerThread, caplog: pytest.LogCaptureFixture, data: bytes
) -> None:
    caplog.set_level("DEBUG")
    assert _raw(server.url, data).startswith(b"HTTP/1.0 400 ")
    records = [r for r in caplog.records if r.name.startswith("aiohttp")]
    assert not [r for r in records if r.exc_info], caplog.text  # no traceback
    said = [r.getMessage() for r in records if "malformed" in r.getMessage()]
    assert len(said) == 1 and "\n" not in said[0], caplog.text
    assert said[0].startswith("facerelight view: refused a malformed request from 127.0.0.1 (400: ")


@pytest.mark.parametrize("host", ["0.0.0.0", "::1"])
def test_the_view_command_says_its_url_and_warns_off_loopback(
    sample_asset: Path, host: str
) -> None:
    if host == "::1" and not _ipv6():
        pytest.skip("no IPv6 loopback here")
    with _view_command(str(sample_asset), "--size", "64x64", "--host", host) as proc:
        assert proc.stderr is not None
        said = [proc.stderr.readline()]  # the warning, if any, then the address
        if "warning" in said[0]:
            said.append(proc.stderr.readline())
        url = said[-1].split()[2]
        port = urlsplit(url).port
        assert url == (
            f"http://127.0.0.1:{port}/" if host == "0.0.0.0" else f"http://[::1]:{port}/"
        )
        assert _get(url, "/", urlsplit(url).netloc)[0] == 200
        assert _raw(url, BAD_REQUESTS[0]).startswith(b"HTTP/1.0 400 ")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 143
        warning = f"facerelight view: warning: --host '{host}' is not a loopback address"
        assert [line.startswith(warning) for line in said] == (
            [True, False] if host == "0.0.0.0" else [False]
        ), said
        rest = proc.stderr.read()
        assert "Traceback" not in rest and "warning" not in rest
        assert rest.count("refused a malformed request") == 1, rest


def test_a_downloaded_frame_is_relight_of_its_inputs_and_never_a_draft(
    server: ViewerThread, sample_face: fr.RelightableFace, tmp_path: Path
) -> None:
    """A drag's draft (fast preset, work reused between frames) is what the
    page shows while a light moves; the download of the same state is the
    full frame, bit for bit the frame relight() draws of the same inputs."""
    lights = [{"azimuth": -40.0, "elevation": 15.0, "color": [1, 0.9, 0.8], "power": 1.5,
               "shadow": True}]  # fmt: skip
    state = _state(lights=lights, exposure=0.0)
    drafts = [{"type": "state", "seq": i, "state": {**state, "draft": True}} for i in range(1, 4)]
    asyncio.run(_exchange(server.url, drafts[:1], 2))
    asyncio.run(_exchange(server.url, drafts[1:2], 2))
    asyncio.run(_exchange(server.url, drafts[2:], 2))
    viewer = server.viewer
    assert viewer.last is not None and viewer.last.state.draft

    (tmp_path / "frame.exr").write_bytes(_download(server.url, "frame.exr"))
    got = fr.read_linear(tmp_path / "frame.exr")
    parsed = parse_state(state)
    face = dataclasses.replace(sample_face, material=parsed.material(sample_face.material))
    want = fr.relight(
        face,
        [c.light() for c in parsed.lights],
        size=(256, 256),
        shadows=parsed.shadows,
        eyes=parsed.eyes,
        lighting=parsed.lighting,
    )
    assert np.array_equal(got, want[..., :3])
