"""The live view and the animations, measured: frames a second the page
shows while a light is dragged, the latency from a control change to its
frame on screen, and the wall time of a 120-frame animation.

The bundled capture is acquired once (library defaults) and served by
``facerelight view``'s server at 512x512 with the page's default lights
(two, both casting shadows). Headless Chromium (Debian's, driven by
Selenium as the browser tests do) loads the page; the drag is real input:
one pointer held on the image and moved every 16 ms for ``--drag`` seconds
(WebDriver actions), back and forth across the face. The page records
when each frame is drawn on its canvas and, since every state message
carries the page's timestamp and the server echoes it with the frame, the
time from the control change to that frame drawn:

- frames/s: frames drawn during the drag over its duration;
- latency while dragging: median and 90th percentile over those frames;
- latency of single changes: the light moved once through the page's own
  control function, with the view idle, the frame waited for, ``--changes``
  times; median and 90th percentile.

``animate``: ``facerelight.animate.animate`` of the orbit (120 frames,
512x512, MP4) in this process, ``--runs`` times; the median and each run.
The screenshot of the page (``docs/viewer.png``) is taken after the drag,
the page set back as it opens (:func:`take_screenshot`);
``benches/figures.py`` takes it on a page just opened (:func:`screenshot`).

Writes ``viewer.json`` and ``viewer.md`` under ``--out``.

    nice -n 10 python benches/viewer.py --out benches/results --screenshot docs/viewer.png
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from facerelight.acquisition.pipeline import acquire_sample
from facerelight.animate import animate
from facerelight.viewer.server import Viewer, ViewerThread

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from _figure import write_with_source  # noqa: E402
from _results import adapter_name, machine, write  # noqa: E402

from browser import chromium, wait_for  # noqa: E402

SIZE = 512
STEP_MS = 16
# The browser window of the measured page and of its screenshot.
WINDOW = (1000, 1060)


def take_screenshot(driver: Any, path: Path) -> None:
    """The page as it opens, the first light a little to the left, saved
    at `path` (its ``Source`` naming the browser)."""
    from selenium.webdriver.common.by import By

    if not driver.execute_script("return $('draft').checked"):
        driver.find_element(By.ID, "draft").click()
    driver.execute_script("window.scrollTo(0, 0); viewer.setDirection(0, -40, 20)")
    sent = driver.execute_script("return viewer.seq")
    wait_for(lambda: driver.execute_script("return viewer.shown") >= sent, 10, "frame")
    browser = f"Chromium {driver.capabilities.get('browserVersion', '?')}"
    write_with_source(path, driver.get_screenshot_as_png(), browser)


def screenshot(face: Any, path: Path) -> None:
    """:func:`take_screenshot` of `face`'s live view on a page just opened."""
    with ViewerThread(Viewer(face, size=(SIZE, SIZE))) as server:
        driver = chromium(size=WINDOW)
        try:
            driver.get(server.url)
            wait_for(lambda: driver.execute_script("return viewer.stats.frames"), 60, "a frame")
            # The light elsewhere first, as the bench's drags leave it: the
            # frame shown then redraws its shadow map, as the bench's does.
            driver.execute_script("viewer.setDirection(0, 0, 15)")
            sent = driver.execute_script("return viewer.seq")
            wait_for(lambda: driver.execute_script("return viewer.shown") >= sent, 10, "frame")
            take_screenshot(driver, path)
        finally:
            driver.quit()


def _drag(driver: Any, seconds: float) -> tuple[float, float]:
    """Holds the pointer on the image and sweeps it back and forth for
    `seconds`; returns the page's clock (ms) at the start and the end."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    canvas = driver.find_element(By.ID, "frame")
    steps = int(seconds * 1000 / STEP_MS)
    chain = ActionChains(driver, duration=STEP_MS)
    half = SIZE // 2 - 40
    chain.move_to_element_with_offset(canvas, -half, 0).click_and_hold()
    x = -half
    for i in range(steps):
        # A sweep across the face each second, a little up and down.
        target = int(half * np.sin(2 * np.pi * (i * STEP_MS / 1000.0) - np.pi / 2))
        dy = 1 if (i // 10) % 2 == 0 else -1
        chain.move_by_offset(target - x, dy)
        x = target
    chain.release()
    start = float(driver.execute_script("return performance.now()"))
    chain.perform()
    end = float(driver.execute_script("return performance.now()"))
    return start, end


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))


def _drag_stats(driver: Any, drag_s: float) -> dict[str, Any]:
    """A drag of `drag_s` seconds: what the page showed during it."""
    start, end = _drag(driver, drag_s)
    # The last frames of the drag arrive after the pointer stops.
    time.sleep(0.5)
    stats = driver.execute_script("return viewer.stats")
    shown = np.asarray(stats["shownAt"])
    during = (shown >= start) & (shown <= end)
    latencies = list(np.asarray(stats["latencies"])[during])
    render_ms = list(np.asarray(stats["renderMs"])[during])
    seconds = (end - start) / 1000.0
    return {
        "drag_seconds": seconds,
        "frames_during_drag": int(during.sum()),
        "fps_during_drag": float(during.sum()) / seconds,
        "latency_drag_median_ms": statistics.median(latencies),
        "latency_drag_p90_ms": _percentile(latencies, 90),
        "render_drag_median_ms": statistics.median(render_ms),
    }


def measure_view(
    drag_s: float, changes: int, screenshot: Path | None, rounds: int
) -> dict[str, Any]:
    from selenium.webdriver.common.by import By

    face = acquire_sample().face
    viewer = Viewer(face, size=(SIZE, SIZE))
    with ViewerThread(viewer) as server:
        driver = chromium(size=WINDOW)
        try:
            driver.get(server.url)
            wait_for(lambda: driver.execute_script("return viewer.stats.frames"), 60, "a frame")
            # Single changes, the view idle: the light moved, its frame waited for.
            single = []
            for i in range(changes):
                az = -60.0 + 120.0 * (i % 7) / 6
                driver.execute_script(f"viewer.setDirection(0, {az}, 15)")
                sent = driver.execute_script("return viewer.seq")
                wait_for(lambda s=sent: driver.execute_script("return viewer.shown") >= s, 10,
                         "the frame")  # fmt: skip
                single.append(float(driver.execute_script("return viewer.stats.latencies.at(-1)")))
                time.sleep(0.05)
            # Draft and full drags alternated, so a change of the machine's
            # load meanwhile falls on both.
            drags: dict[str, list[dict[str, Any]]] = {"draft": [], "full": []}
            for _ in range(rounds):
                for draft in (True, False):
                    if driver.execute_script("return $('draft').checked") != draft:
                        driver.find_element(By.ID, "draft").click()
                    drags["draft" if draft else "full"].append(_drag_stats(driver, drag_s))
            severe = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
            if screenshot is not None:
                take_screenshot(driver, screenshot)
        finally:
            driver.quit()
    out: dict[str, Any] = {"rounds": rounds, "drag_asked_s": drag_s}
    for name, runs in drags.items():
        for key in runs[0]:
            values = [run[key] for run in runs]
            out[f"{key}_{name}_runs"] = values
            out[f"{key}_{name}"] = statistics.median(values)
    return {
        **out,
        "latency_single_median_ms": statistics.median(single),
        "latency_single_p90_ms": _percentile(single, 90),
        "single_changes": changes,
        "console_errors": len(severe),
    }


async def _socket_drag(url: str, seconds: float, draft: bool) -> dict[str, Any]:
    """A drag without a browser: states sent every STEP_MS ms over the
    socket for `seconds`, the light sweeping; frames counted and timed."""
    import json

    import aiohttp

    from facerelight.viewer.state import ViewState

    state = ViewState().to_dict()
    state["draft"] = draft
    latencies: list[float] = []
    render_ms: list[float] = []
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(url + "ws") as ws:
            t0 = time.perf_counter()

            sent = {"last": -1}

            async def sender() -> None:
                i = 0
                while time.perf_counter() - t0 < seconds:
                    state["lights"][0]["azimuth"] = 60.0 * np.sin(2 * np.pi * (i * STEP_MS / 1000))
                    now = (time.perf_counter() - t0) * 1000.0
                    await ws.send_str(
                        json.dumps({"type": "state", "seq": i, "t": now, "state": state})
                    )
                    sent["last"] = i
                    i += 1
                    await asyncio.sleep(STEP_MS / 1000)

            task = asyncio.create_task(sender())
            meta: dict[str, Any] = {}
            # Until the frame of the last state sent has come (newest wins: the
            # server draws it, skipping the states it had no time for).
            answered = -1
            receiving: Any = None
            while not (task.done() and answered == sent["last"]):
                if receiving is None:
                    receiving = asyncio.ensure_future(ws.receive())
                waits = {receiving} if task.done() else {receiving, task}
                done, _ = await asyncio.wait(waits, timeout=30, return_when="FIRST_COMPLETED")
                if not done:
                    raise TimeoutError("no frame from the server for 30 s")
                if receiving not in done:
                    continue
                msg, receiving = receiving.result(), None
                if msg.type == aiohttp.WSMsgType.TEXT:
                    meta = json.loads(msg.data)
                elif msg.type == aiohttp.WSMsgType.BINARY:
                    answered = int(meta["seq"])
                    now = (time.perf_counter() - t0) * 1000.0
                    if now <= seconds * 1000.0:
                        latencies.append(now - meta["t"])
                        render_ms.append(meta["ms"])
                else:
                    raise RuntimeError(f"the socket closed: {msg.type}")
            await task
    return {
        "fps": len(latencies) / seconds,
        "latency_median_ms": statistics.median(latencies),
        "render_median_ms": statistics.median(render_ms),
    }


def measure_socket(viewer: Viewer, seconds: float, rounds: int) -> dict[str, Any]:
    """The server alone (no browser on the CPUs): draft and full drags
    alternated, `rounds` of each."""
    out: dict[str, list[float]] = {}
    with ViewerThread(viewer) as server:
        for _ in range(rounds):
            for draft in (True, False):
                r = asyncio.run(_socket_drag(server.url, seconds, draft))
                for k, v in r.items():
                    out.setdefault(f"socket_{k}_{'draft' if draft else 'full'}_runs", []).append(v)
    medians = {k[: -len("_runs")]: statistics.median(v) for k, v in out.items()}
    return {**out, **medians}


def measure_animate(runs: int) -> dict[str, Any]:
    face = acquire_sample().face
    times = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(runs):
            t = time.perf_counter()
            animate(face, Path(d) / f"orbit{i}.mp4", orbit_light=True, frames=120, fps=30,
                    size=(SIZE, SIZE), progress=False)  # fmt: skip
            times.append(time.perf_counter() - t)
    return {"animate_120_seconds": times, "animate_120_median_s": statistics.median(times)}


def _runs(values: list[float]) -> str:
    return ", ".join(f"{v:.1f}" for v in values)


def markdown(r: dict[str, Any]) -> str:
    m = r["machine"]
    spans = r["drag_seconds_draft_runs"] + r["drag_seconds_full_runs"]
    runs = ", ".join(f"{t:.2f}" for t in r["animate_120_seconds"])
    return f"""# The live view and animate

The bundled capture at {SIZE}x{SIZE}, two shadowed lights, headless
Chromium on the same machine ({m["cpus"]} cores, {r["adapter"]}; load
average {m["load_average_1min"]:.2f} at the start, {r["load_average_1min_end"]:.2f} at the
end: the machine is shared, and frame times grow with the load), commit {m["commit"]}.

While dragging, the page asks by default for draft frames (the `fast`
preset's shadows: 1024² maps, one bilinear tap; the drag's last position is
drawn again in full); the second column has that off (2048² maps, 3x3 PCF).
{r["rounds"]} drags of each kind, alternated; the medians, and each drag's in brackets. Each
drag asks for {r["drag_asked_s"]:g} s of {STEP_MS} ms pointer steps; the driver stretches them under
load (the drags took {min(spans):.1f} to {max(spans):.1f} s); frames are counted in each drag's span.

| while a light is dragged | draft frames (default) | full frames |
|---|---|---|
| frames shown a second (each drag) | {r["fps_during_drag_draft"]:.1f} ({_runs(r["fps_during_drag_draft_runs"])}) | {r["fps_during_drag_full"]:.1f} ({_runs(r["fps_during_drag_full_runs"])}) |
| control change to frame on screen: median / 90th percentile (medians over the drags) | {r["latency_drag_median_ms_draft"]:.1f} / {r["latency_drag_p90_ms_draft"]:.1f} ms | {r["latency_drag_median_ms_full"]:.1f} / {r["latency_drag_p90_ms_full"]:.1f} ms |
| the server's render of a frame, median | {r["render_drag_median_ms_draft"]:.1f} ms | {r["render_drag_median_ms_full"]:.1f} ms |

The server alone, its frames read by a client in Python instead of the
browser (so the CPUs are the engine's, the encoder's and the socket's):
states sent every {STEP_MS} ms for {r["drag_asked_s"]:g} s, {r["rounds"]} rounds of each kind alternated,
medians.

| the server alone | draft frames | full frames |
|---|---|---|
| frames received a second (each drag) | {r["socket_fps_draft"]:.1f} ({_runs(r["socket_fps_draft_runs"])}) | {r["socket_fps_full"]:.1f} ({_runs(r["socket_fps_full_runs"])}) |
| state sent to frame received, median | {r["socket_latency_median_ms_draft"]:.1f} ms | {r["socket_latency_median_ms_full"]:.1f} ms |
| the render of a frame, median | {r["socket_render_median_ms_draft"]:.1f} ms | {r["socket_render_median_ms_full"]:.1f} ms |

| | measured |
|---|---|
| control change to frame on screen, single changes ({r["single_changes"]}): median / 90th percentile | {r["latency_single_median_ms"]:.1f} / {r["latency_single_p90_ms"]:.1f} ms |
| `animate`, 120 frames of the orbit, MP4: median of {len(r["animate_120_seconds"])} runs | {r["animate_120_median_s"]:.2f} s (runs {runs}) |
| console errors in the page | {r["console_errors"]} |
"""  # noqa: E501


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--drag", type=float, default=5.0, help="seconds of dragging (default 5)")
    p.add_argument(
        "--rounds", type=int, default=3, help="drags of each kind, alternated (default 3)"
    )
    p.add_argument("--changes", type=int, default=30, help="single changes timed (default 30)")
    p.add_argument("--runs", type=int, default=3, help="animate runs (default 3)")
    p.add_argument("--screenshot", type=Path, help="save the page's screenshot here (PNG)")
    p.add_argument("--out", type=Path, help="folder for viewer.json / viewer.md")
    args = p.parse_args(argv)
    result: dict[str, Any] = {"machine": machine(), "adapter": adapter_name()}
    result.update(measure_view(args.drag, args.changes, args.screenshot, args.rounds))
    result.update(measure_socket(Viewer(acquire_sample().face, size=(SIZE, SIZE)), args.drag,
                                 args.rounds))  # fmt: skip
    result.update(measure_animate(args.runs))
    # The machine is shared: the load at the end says whether it changed meanwhile.
    result["load_average_1min_end"] = os.getloadavg()[0]
    text = markdown(result)
    print(text)
    if args.out is not None:
        write("viewer", result, text, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
