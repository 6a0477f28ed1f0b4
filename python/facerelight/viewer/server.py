"""The live view's server: one page of its own and a websocket (aiohttp).

``GET /`` is the page, ``/viewer.js`` and ``/viewer.css`` its script and
style (read from the package once, at start); ``/ws`` the websocket;
``/download/lights.json``, ``/download/frame.png`` and
``/download/frame.exr`` the current lights and frame, made in memory.
Nothing else is served: no path maps onto the disk, so any other request is
a 404.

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
import json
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
from ..io.asset import RelightableFace
from ..lights import MAX_LIGHTS
from ..live import FaceFrames, bgr8
from .state import ViewState, parse_state

__all__ = ["Viewer", "ViewerThread", "serve", "JPEG_QUALITY"]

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
        options = replace(
            ff.options, shadows=state.shadows, eyes=state.eyes, lighting=state.lighting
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
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def make_app(viewer: Viewer) -> Any:
    """The aiohttp application of `viewer`."""
    try:
        from aiohttp import WSMsgType, web
    except ImportError as e:
        raise InputError("the live view needs aiohttp: pip install 'facerelight[view]'") from e

    static = _static_files()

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
            body = await asyncio.get_running_loop().run_in_executor(None, make, frame)
            headers = {**_HEADERS, "Content-Disposition": f'attachment; filename="{name}"'}
            return web.Response(body=body, content_type=kind, headers=headers)

        return handler

    async def socket(request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE_BYTES, heartbeat=30.0)
        await ws.prepare(request)
        conn = _Connection(viewer, ws)
        loop_task = asyncio.create_task(conn.render_loop())
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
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

    app = web.Application(client_max_size=MAX_MESSAGE_BYTES)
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
    benchmarks and the notebook): :attr:`url` once started, :meth:`stop`."""

    def __init__(self, viewer: Viewer, host: str = "127.0.0.1", port: int = 0) -> None:
        self.viewer = viewer
        self.host = host
        self.port = port
        self.url = ""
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
        app = make_app(self.viewer)  # first: says so when aiohttp is missing
        from aiohttp import web

        self._runner = web.AppRunner(app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        server: Any = site._server
        sockets = server.sockets if server is not None else []
        port = sockets[0].getsockname()[1] if sockets else self.port
        self.url = f"http://{self.host}:{port}/"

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
    say(f"facerelight view: {server.url} (Ctrl-C stops it)")
    if open_browser:
        webbrowser.open(server.url)
    try:
        while server._thread.is_alive():
            server._thread.join(0.5)
    finally:
        server.stop()
