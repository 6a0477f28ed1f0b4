"""The live view's server: one page of its own and a websocket (aiohttp).

``GET /`` is the page, ``/viewer.js`` and ``/viewer.css`` its script and
style (read from the package once, at start); ``/ws`` the websocket;
``/download/lights.json``, ``/download/frame.png`` and
``/download/frame.exr`` the current lights and frame, made in memory.
Nothing else is served: no path maps onto the disk, so any other request is
a 404.

Only this server's own names are answered (against DNS rebinding): every
request's ``Host`` must name the address the server is bound to and the
port the request came in on (see :func:`host_names`); any other is a 421.
The socket also takes only the page's own origin: an ``Origin`` header
(which a browser always sends on a websocket handshake) must be
``http://`` and such a host, or the handshake is a 403 — so no other web
page open in the browser can drive the view or read its frames. A client
that sends no ``Origin`` is not a browser page, and could send any origin
it liked: it is let in (the tests and ``benches/viewer.py`` are such
clients).

Over the websocket the page sends its state (see
:mod:`facerelight.viewer.state`) as ``{"type": "state", "seq": n, "t": ms,
"state": {...}}``; the server answers each frame with a text message
``{"type": "frame", "seq": n, "t": ms, "ms": render ms, "plan": text}``
then the JPEG itself as a binary message, or with ``{"type": "error",
"seq": n, "message": text}`` when a value is bad. Newest state wins: a
connection keeps only the latest state it was sent, and its render loop
draws whatever is latest once the frame before is sent, so a fast drag
never builds a queue.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import math
import re
import socket
import tempfile
import threading
import time
import webbrowser
from collections.abc import Callable
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import FaceRelightError, InputError
from ..io._schemas import MAX_DEPTH
from ..io.asset import RelightableFace
from ..lights import MAX_LIGHTS
from ..live import FaceFrames, bgr8
from .state import ViewState, parse_state

__all__ = ["Viewer", "ViewerThread", "serve", "host_names", "JPEG_QUALITY"]

JPEG_QUALITY = 85
# The preset whose renderer draws the frames of a drag (state.draft).
DRAFT_PRESET = "fast"
# The largest message the page may send (a state is well under 4 KiB).
MAX_MESSAGE_BYTES = 64 << 10
_STATIC = {
    "/": ("index.html", "text/html"),
    "/viewer.js": ("viewer.js", "text/javascript"),
    "/viewer.css": ("viewer.css", "text/css"),
}
# What every response carries: the page runs only its own script, and
# frames are images from this server.
_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
        "style-src 'self'; script-src 'self'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
}


# The addresses that listen on every interface.
_WILDCARDS = ("0.0.0.0", "::", "")
# A Host header (or an origin's host and port): a name or an IPv4 address,
# or an IPv6 address in brackets; then the port, if not 80.
_AUTHORITY = re.compile(r"(?:\[([0-9A-Fa-f:.]+)\]|([^\[\]:/@\s]+))(?::([0-9]{1,5}))?")
# JSON text as tokens that cover it end to end: a string (to its closing
# quote, or to the end of the text if it has none), a bracket, a run of
# anything else. Every match succeeds where it starts, so the scan is
# linear: no backtracking, whatever the text.
_JSON_TOKEN = re.compile(r'"(?:[^"\\]+|\\.)*"?|[\[\]{}]|[^"\[\]{}]+', re.S)


def _static_files() -> dict[str, tuple[bytes, str]]:
    root = resources.files("facerelight.viewer") / "static"
    return {route: ((root / name).read_bytes(), kind) for route, (name, kind) in _STATIC.items()}


@dataclass(frozen=True)
class Frame:
    """A drawn frame and what it was drawn with."""

    image: NDArray[Any]  # (H, W, 4) linear, as read back
    state: ViewState
    env_lights: tuple[Any, ...]
    ms: float
    plan: str


class Viewer:
    """The view of one face: its renderers (one per preset), the
    environment maps offered, and the last frame drawn."""

    def __init__(
        self,
        face: RelightableFace,
        env: str | Path | None = None,
        size: tuple[int, int] = (512, 512),
    ) -> None:
        from ..environment_lights import read_env

        self.face = face
        self.size = size
        self._frames: dict[str | None, FaceFrames] = {None: FaceFrames(face, size)}
        self.envs: dict[str, NDArray[np.float32]] = {}
        if env is not None:
            self.envs[Path(env).name] = read_env(env)
        self.last: Frame | None = None
        self._lock = threading.Lock()
        # The first frames compile the pipelines: drawn now, not on the first
        # drag. The lights still over three frames (the third keeps all of
        # them), then the first one moved (the others kept, it drawn alone):
        # the passes that keep the still lights' sum and read it compile too.
        for draft in (True, False):
            still = ViewState(draft=draft)
            first = still.lights[0]
            nudged = replace(first, azimuth=first.azimuth + 1.0)
            moved = replace(still, lights=(nudged, *still.lights[1:]))
            for state in (still, still, still, moved):
                self.draw(state)

    def frames_for(self, preset: str | None) -> FaceFrames:
        with self._lock:
            if preset not in self._frames:
                self._frames[preset] = FaceFrames(self.face, self.size, preset)
            return self._frames[preset]

    def parse(self, state: Any) -> ViewState:
        return parse_state(state, tuple(self.envs))

    def draw(self, state: ViewState) -> Frame:
        """Draws `state`'s frame (in the calling thread); a draft (a drag
        going on) with the ``fast`` preset's renderer settings."""
        ff = self.frames_for(DRAFT_PRESET if state.draft else state.preset)
        lights = [c.light() for c in state.lights]
        ambient: Any = ...
        env_lights: list[Any] = []
        if state.env is not None:
            room = MAX_LIGHTS - len(lights)
            env_lights, ambient = ff.env_lighting(
                self.envs[state.env], state.env_rotation, min(room, 4)
            )
            lights = lights + env_lights
        # A draft reuses the last frames' work (it is seen, never kept); a
        # full frame depends only on its inputs, as relight()'s does.
        options = replace(
            ff.options,
            shadows=state.shadows,
            eyes=state.eyes,
            lighting=state.lighting,
            reuse_lights=state.draft,
        )
        t = time.perf_counter()
        image = ff.render(lights, ambient, options, state.material(self.face.material))
        ms = (time.perf_counter() - t) * 1000.0
        plan = ff.last_plan or {}
        frame = Frame(image, state, tuple(env_lights), ms, str(plan.get("explain", "")))
        self.last = frame
        return frame

    def jpeg(self, frame: Frame) -> bytes:
        import cv2

        bgr = bgr8(frame.image, frame.state.exposure)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise FaceRelightError("the frame could not be encoded as JPEG")
        return bytes(buf)

    def png(self, frame: Frame) -> bytes:
        import cv2

        ok, buf = cv2.imencode(".png", bgr8(frame.image, frame.state.exposure))
        if not ok:
            raise FaceRelightError("the frame could not be encoded as PNG")
        return bytes(buf)

    def exr(self, frame: Frame) -> bytes:
        """The frame as linear float EXR (the exposure applied)."""
        from ..io.images import write_exr

        linear = frame.image[:, :, :3].astype(np.float32) * np.float32(2.0**frame.state.exposure)
        with tempfile.TemporaryDirectory(prefix="facerelight-view-") as d:
            path = Path(d) / "frame.exr"
            write_exr(path, linear)
            return path.read_bytes()

    def lights_json(self, frame: Frame) -> bytes:
        doc = frame.state.lights_file(frame.env_lights)
        return (json.dumps(doc, indent=1) + "\n").encode()


class _Connection:
    """One page's socket: the latest state sent, and a loop that draws it."""

    def __init__(self, viewer: Viewer, ws: Any) -> None:
        self.viewer = viewer
        self.ws = ws
        self.latest: dict[str, Any] | None = None
        self.wake = asyncio.Event()

    def offer(self, message: dict[str, Any]) -> None:
        self.latest = message  # any older state not yet drawn is dropped
        self.wake.set()

    async def render_loop(self) -> None:
        """Draws the latest state, again and again. A frame is encoded and
        sent while the next one draws; frames go out in order."""
        loop = asyncio.get_running_loop()
        sending: asyncio.Task[None] | None = None
        try:
            while True:
                await self.wake.wait()
                self.wake.clear()
                message, self.latest = self.latest, None
                if message is None:
                    continue
                seq = message.get("seq")
                try:
                    state = self.viewer.parse(message.get("state"))
                    frame = await loop.run_in_executor(None, self.viewer.draw, state)
                except Exception as e:  # said in the page; the view goes on
                    if sending is not None:
                        await sending
                    text = str(e) if isinstance(e, FaceRelightError) else _internal(e)
                    await self.ws.send_json({"type": "error", "seq": seq, "message": text})
                    continue
                if sending is not None:
                    await sending
                sending = asyncio.create_task(self._send(frame, seq, message.get("t")))
        finally:
            if sending is not None:
                sending.cancel()

    async def _send(self, frame: Frame, seq: Any, t: Any) -> None:
        loop = asyncio.get_running_loop()
        try:
            try:
                jpeg = await loop.run_in_executor(None, self.viewer.jpeg, frame)
            except Exception as e:
                text = str(e) if isinstance(e, FaceRelightError) else _internal(e)
                await self.ws.send_json({"type": "error", "seq": seq, "message": text})
                return
            meta = {"type": "frame", "seq": seq, "t": t, "ms": round(frame.ms, 2)}
            meta["plan"] = frame.plan
            meta["draft"] = frame.state.draft
            meta["width"], meta["height"] = self.viewer.size
            await self.ws.send_json(meta)
            await self.ws.send_bytes(jpeg)
        except ConnectionError:
            pass  # the page went away; its socket's handler ends the loop


def _internal(e: BaseException) -> str:
    return f"internal error: {type(e).__name__}: {e} (a bug; please report it)"


def _number_or_none(v: Any) -> Any:
    """`v` if a finite number (echoed in the reply, which must stay valid
    JSON: no NaN or infinity), else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return v if isinstance(v, int) or math.isfinite(v) else None


def _too_deep(text: str, limit: int = MAX_DEPTH) -> bool:
    """Whether the JSON `text` nests lists and objects deeper than `limit`,
    counted before it is parsed (json recurses once a level: a message
    nested 30,000 deep would reach Python's recursion limit). Strings are
    skipped; the count is exact for valid JSON and, for invalid JSON, for
    the part before the mistake (all that json would read). One pass, in
    time linear in the text's length."""
    depth = 0
    for m in _JSON_TOKEN.finditer(text):
        c = text[m.start()]
        if c == "[" or c == "{":
            depth += 1
            if depth > limit:
                return True
        elif c == "]" or c == "}":
            depth -= 1
    return False


def _canonical(host: str) -> str:
    """`host` as compared: an address in its usual form (``::1``, never
    ``0:0:0:0:0:0:0:1``; no ``%zone``), a name in lower case."""
    try:
        return str(ipaddress.ip_address(host.split("%")[0]))
    except ValueError:
        return host.lower()


def _is_loopback(host: str) -> bool:
    """Whether `host` (an address or a name) reaches this machine only."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except (OSError, UnicodeError):
        return False
    return bool(infos) and all(_is_loopback(str(info[4][0])) for info in infos)


def _own_addresses() -> set[str]:
    """This machine's names and addresses, as far as they can be listed
    portably: its host name and what it resolves to, the address each
    family's default route leaves from (a datagram socket connected, which
    sends nothing), and the loopback ones."""
    names = {"localhost", "127.0.0.1", "::1"}
    name = socket.gethostname()
    if name:
        names.add(name.lower())
        try:
            names |= {str(info[4][0]) for info in socket.getaddrinfo(name, None)}
        except (OSError, UnicodeError):
            pass
    for family, target in ((socket.AF_INET, "192.0.2.1"), (socket.AF_INET6, "2001:db8::1")):
        try:
            with socket.socket(family, socket.SOCK_DGRAM) as s:
                s.connect((target, 9))
                names.add(str(s.getsockname()[0]))
        except OSError:
            pass  # no route of that family
    return {_canonical(n) for n in names if n}


def host_names(host: str) -> frozenset[str]:
    """The host names a request to a server bound to `host` may give in its
    ``Host`` header (compared in :func:`_canonical` form): for a loopback
    address, it and ``localhost``; for ``0.0.0.0`` or ``::``, this
    machine's names and addresses (:func:`_own_addresses`); for any other
    host, that host. Besides these, the address a connection came in on is
    always taken (the server is listening there)."""
    if host in _WILDCARDS:
        return frozenset(_own_addresses())
    names = {_canonical(host)}
    if _is_loopback(host):
        names.add("localhost")
    return frozenset(names)


def _split_authority(text: str) -> tuple[str, int] | None:
    """The host (canonical) and port of a Host header or of an origin's
    ``host[:port]``; None when it is not one."""
    m = _AUTHORITY.fullmatch(text)
    if m is None:
        return None
    if m.group(1) is not None:
        try:
            host = str(ipaddress.IPv6Address(m.group(1)))
        except ValueError:
            return None
    else:
        host = _canonical(m.group(2))
    return host, int(m.group(3)) if m.group(3) else 80


def _page_url(host: str, port: int) -> str:
    """The page's address for a server bound to `host`: a wildcard is
    reached through the loopback address of its family; an IPv6 address is
    written in brackets."""
    if host in _WILDCARDS:
        host = "::1" if host == "::" else "127.0.0.1"
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{port}/"


class _ServerLog(logging.LoggerAdapter):
    """aiohttp's server log, where a request that it could not parse (a bad
    header, a line too long) is one line: a client's mistake, not a fault
    of the server, whose traceback would say nothing. Anything else is
    logged as aiohttp logs it."""

    def exception(self, msg: object, *args: object, exc_info: Any = True, **kwargs: Any) -> None:
        from aiohttp.http_exceptions import HttpProcessingError

        if isinstance(exc_info, HttpProcessingError):
            reason = (str(exc_info.message).strip().splitlines() or ["bad request"])[0]
            self.logger.warning(
                "facerelight view: refused a malformed request from %s (%s: %s)",
                args[0] if args else "a client",
                exc_info.code,
                reason.rstrip(":")[:200],
            )
            return
        self.logger.exception(msg, *args, exc_info=exc_info, **kwargs)


def make_app(viewer: Viewer, host: str = "127.0.0.1") -> Any:
    """The aiohttp application of `viewer`, served on `host` (whose names
    alone it answers for: see the module)."""
    try:
        from aiohttp import WSMsgType, web
    except ImportError as e:
        raise InputError("the live view needs aiohttp: pip install 'facerelight[view]'") from e

    static = _static_files()
    names = host_names(host)

    def answers_for(authority: str, request: web.Request) -> bool:
        """Whether `authority` (``host[:port]``) is this server as `request`
        reached it: one of its names, and the port the request came in on."""
        parsed = _split_authority(authority)
        where = request.transport.get_extra_info("sockname") if request.transport else None
        if parsed is None or not where:
            return False
        name, port = parsed
        return port == where[1] and (name in names or name == _canonical(str(where[0])))

    @web.middleware
    async def own_host_only(request: web.Request, handler: Any) -> Any:
        hosts = request.headers.getall("Host", [])
        if len(hosts) != 1 or not answers_for(hosts[0], request):
            return web.Response(
                status=421,
                text="refused: the Host header does not name this server\n",
                headers=_HEADERS,
            )
        return await handler(request)

    async def page(request: web.Request) -> web.Response:
        body, kind = static[request.path]
        return web.Response(body=body, content_type=kind, headers=_HEADERS)

    async def config(request: web.Request) -> web.Response:
        doc = {
            "envs": sorted(viewer.envs),
            "max_lights": MAX_LIGHTS,
            "specular": viewer.face.material.specular_model,
            "state": ViewState().to_dict(),
            "size": list(viewer.size),
        }
        return web.json_response(doc, headers=_HEADERS)

    def _download(make: Callable[[Frame], bytes], name: str, kind: str) -> Any:
        async def handler(request: web.Request) -> web.Response:
            frame = viewer.last
            if frame is None:
                raise web.HTTPNotFound(text="no frame drawn yet")
            loop = asyncio.get_running_loop()
            if frame.state.draft:
                # A draft never reaches a download: its state drawn in full.
                frame = await loop.run_in_executor(
                    None, viewer.draw, replace(frame.state, draft=False)
                )
            body = await loop.run_in_executor(None, make, frame)
            headers = {**_HEADERS, "Content-Disposition": f'attachment; filename="{name}"'}
            return web.Response(body=body, content_type=kind, headers=headers)

        return handler

    async def socket(request: web.Request) -> web.StreamResponse:
        origins = request.headers.getall("Origin", [])
        if origins and (
            len(origins) != 1
            or not origins[0].startswith("http://")
            or not answers_for(origins[0][len("http://") :], request)
        ):
            return web.Response(
                status=403,
                text="refused: the socket is only for this server's own page\n",
                headers=_HEADERS,
            )
        ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE_BYTES, heartbeat=30.0)
        await ws.prepare(request)
        conn = _Connection(viewer, ws)
        loop_task = asyncio.create_task(conn.render_loop())
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                if _too_deep(msg.data):  # before json recurses into it
                    text = f"not a message of the page: nested deeper than {MAX_DEPTH} levels"
                    await ws.send_json({"type": "error", "seq": None, "message": text})
                    continue
                try:
                    message = json.loads(msg.data)
                except ValueError as e:
                    await ws.send_json({"type": "error", "seq": None, "message": f"not JSON: {e}"})
                    continue
                if not isinstance(message, dict) or message.get("type") != "state":
                    await ws.send_json(
                        {
                            "type": "error",
                            "seq": None,
                            "message": 'expected {"type": "state", "seq": n, "state": {...}}',
                        }
                    )
                    continue
                message["seq"] = _number_or_none(message.get("seq"))
                message["t"] = _number_or_none(message.get("t"))
                conn.offer(message)
        finally:
            loop_task.cancel()
            try:
                await loop_task
            except (asyncio.CancelledError, ConnectionError):
                pass
        return ws

    app = web.Application(client_max_size=MAX_MESSAGE_BYTES, middlewares=[own_host_only])
    for route in _STATIC:
        app.router.add_get(route, page)
    app.router.add_get("/config.json", config)
    app.router.add_get("/ws", socket)
    app.router.add_get(
        "/download/lights.json", _download(viewer.lights_json, "lights.json", "application/json")
    )
    app.router.add_get("/download/frame.png", _download(viewer.png, "frame.png", "image/png"))
    app.router.add_get("/download/frame.exr", _download(viewer.exr, "frame.exr", "image/x-exr"))
    return app


class ViewerThread:
    """The server of `viewer` on its own thread and event loop (for tests,
    benchmarks and the notebook): :attr:`url` and :attr:`bound_port` once
    started, :meth:`stop`."""

    def __init__(self, viewer: Viewer, host: str = "127.0.0.1", port: int = 0) -> None:
        self.viewer = viewer
        self.host = host
        self.port = port
        self.url = ""
        self.bound_port = port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: Any = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="facerelight-view", daemon=True)

    def start(self) -> ViewerThread:
        self._thread.start()
        self._ready.wait(60)
        if self._error is not None:
            raise self._error
        return self

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._start())
        except BaseException as e:  # reported by start()
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        loop.run_forever()
        loop.run_until_complete(self._runner.cleanup())
        loop.close()

    async def _start(self) -> None:
        app = make_app(self.viewer, self.host)  # first: says so when aiohttp is missing
        from aiohttp import web
        from aiohttp.log import server_logger

        self._runner = web.AppRunner(app, access_log=None, logger=_ServerLog(server_logger))
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        server: Any = site._server
        sockets = server.sockets if server is not None else []
        self.bound_port = sockets[0].getsockname()[1] if sockets else self.port
        self.url = _page_url(self.host, self.bound_port)

    def stop(self) -> None:
        if self._loop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(30)

    def __enter__(self) -> ViewerThread:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def serve(
    face: RelightableFace,
    env: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    open_browser: bool = True,
    size: tuple[int, int] = (512, 512),
    say: Callable[[str], None] = print,
) -> None:
    """Serves the live view of `face` at http://`host`:`port`/ until
    interrupted (Ctrl-C), opening a browser on it unless told not to."""
    viewer = Viewer(face, env, size)
    server = ViewerThread(viewer, host, port)
    try:
        server.start()
    except OSError as e:
        raise InputError(f"--port: cannot listen on {host}:{port} ({e.strerror or e})") from e
    if not _is_loopback(host):  # said first: the address is the last line
        name = socket.gethostname() if host in _WILDCARDS else host
        where = _page_url(name, server.bound_port)
        say(
            f"facerelight view: warning: --host {host!r} is not a loopback address: the page, "
            f"and the face in it, is served to the network ({where} from other machines)"
        )
    say(f"facerelight view: {server.url} (Ctrl-C stops it)")
    if open_browser:
        webbrowser.open(server.url)
    try:
        while server._thread.is_alive():
            server._thread.join(0.5)
    finally:
        server.stop()
