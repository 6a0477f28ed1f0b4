"""The live view in a real browser (headless Chromium): a face is drawn,
dragging a light on the image changes the frame within a second, the lights
file saved from the page loads, a bad value is shown in the page, and the
console stays free of errors."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By

import facerelight as fr
from browser import CANVAS_MEAN, chromium, wait_for
from facerelight.live import light_direction
from facerelight.viewer.server import Viewer, ViewerThread

SIZE = 256


@pytest.fixture(scope="module")
def downloads(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def page(sample_face: fr.RelightableFace, downloads: Path) -> Iterator[Any]:
    with ViewerThread(Viewer(sample_face, size=(SIZE, SIZE))) as server:
        driver = chromium(downloads)
        try:
            driver.get(server.url)
            wait_for(
                lambda: driver.execute_script("return window.viewer.stats.frames"), 30, "a frame"
            )
            yield driver
        finally:
            driver.quit()


def _stats(driver: Any) -> dict[str, Any]:
    return dict(driver.execute_script("return window.viewer.stats"))


def test_a_face_is_drawn(page: Any) -> None:
    face = page.execute_script(CANVAS_MEAN, SIZE // 2 - 32, SIZE // 2 - 32, SIZE // 2 + 32,
                               SIZE // 2 + 32)  # fmt: skip
    corner = page.execute_script(CANVAS_MEAN, 0, 0, 16, 16)
    assert face > 30 and corner < 5
    assert page.find_element(By.ID, "plan").text.count("lighting") >= 1
    assert "ms" in page.find_element(By.ID, "ms").text


def test_dragging_a_light_changes_the_frame_within_a_second(page: Any) -> None:
    left = (0, 0, SIZE // 2, SIZE)
    right = (SIZE // 2, 0, SIZE, SIZE)
    canvas = page.find_element(By.ID, "frame")
    chain = ActionChains(page, duration=10)
    # Drag the first light to the image's far right (the face's +x side).
    chain.move_to_element_with_offset(canvas, -SIZE // 2 + 20, 0).click_and_hold()
    chain.move_by_offset(SIZE // 2, 0).move_by_offset(SIZE // 2 - 30, 0).release()
    chain.perform()
    moved = time.perf_counter()
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 1.0,
             "the frame of the drag's last position")  # fmt: skip
    assert time.perf_counter() - moved < 1.0
    light = page.execute_script("return window.viewer.state.lights[0]")
    assert light["azimuth"] > 45
    # Drafts while the pointer moved; the frame left on screen is the full one.
    stats = _stats(page)
    assert stats["drafts"] > 0 and stats["lastDraft"] is False
    assert "draft" not in page.find_element(By.ID, "ms").text
    # The first light (the brighter) now lights the image's right half more.
    assert page.execute_script(CANVAS_MEAN, *right) > page.execute_script(CANVAS_MEAN, *left)
    # And back to the left.
    chain = ActionChains(page, duration=10)
    chain.move_to_element_with_offset(canvas, SIZE // 2 - 20, 0).click_and_hold()
    chain.move_by_offset(-SIZE + 30, 0).release().perform()
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 1.0, "frame")
    assert page.execute_script(CANVAS_MEAN, *left) > page.execute_script(CANVAS_MEAN, *right)


def test_the_saved_lights_file_loads(page: Any, downloads: Path) -> None:
    page.execute_script("window.viewer.setDirection(0, -60, 25)")
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 5, "frame")
    page.find_element(By.ID, "save-lights").click()
    path = downloads / "lights.json"
    wait_for(lambda: path.is_file() and path.stat().st_size > 0, 10, "the download")
    lights, _ = fr.load_lights(path)
    state = page.execute_script("return window.viewer.state")
    assert len(lights) == len(state["lights"])
    assert lights[0].direction == pytest.approx(light_direction(-60, 25), abs=1e-6)
    assert lights[0].power == pytest.approx(state["lights"][0]["power"])


def test_a_bad_value_is_shown_in_the_page_and_the_server_goes_on(page: Any) -> None:
    page.execute_script("window.viewer.state.lights[0].power = -3; window.viewer.send()")
    error = page.find_element(By.ID, "error")
    wait_for(lambda: error.is_displayed(), 5, "the error message")
    assert "power" in error.text
    page.execute_script("window.viewer.state.lights[0].power = 1; window.viewer.send()")
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 5, "frame")
    assert not error.is_displayed()


def test_the_page_controls_work(page: Any) -> None:
    page.find_element(By.ID, "add-light").click()
    assert page.execute_script("return window.viewer.state.lights.length") == 3
    page.find_element(By.ID, "per-vertex").click()
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 5, "frame")
    assert "per-vertex" in page.find_element(By.ID, "plan").text
    page.find_element(By.ID, "per-vertex").click()
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 5, "frame")
    assert "per-pixel" in page.find_element(By.ID, "plan").text
    page.find_element(By.CSS_SELECTOR, '#lights li[data-i="2"] .remove').click()
    assert page.execute_script("return window.viewer.state.lights.length") == 2


def test_a_slider_moved_draws_drafts_then_the_full_frame(page: Any) -> None:
    slider = page.find_element(By.ID, "exposure")
    before = _stats(page)["drafts"]
    ActionChains(page, duration=20).click_and_hold(slider).move_by_offset(30, 0).move_by_offset(
        10, 0
    ).release().perform()
    sent = page.execute_script("return window.viewer.seq")
    wait_for(lambda: page.execute_script("return window.viewer.shown") >= sent, 5, "frame")
    stats = _stats(page)
    assert stats["drafts"] > before and stats["lastDraft"] is False
    assert page.execute_script("return window.viewer.state.exposure") > 0


def test_no_console_errors(page: Any) -> None:
    # Last, after everything above ran in this page.
    severe = [e for e in page.get_log("browser") if e["level"] == "SEVERE"]
    assert severe == []
    assert _stats(page)["frames"] > 3


# A page of another origin (another port of this machine) that tries the
# view's socket: what any web page open in the browser could do.
OTHER_PAGE = """<!doctype html><title>another site</title><script>
window.result = "pending";
const ws = new WebSocket("ws://127.0.0.1:%d/ws");
ws.onopen = () => { window.result = "open"; };
ws.onerror = () => { if (window.result === "pending") window.result = "refused"; };
</script>"""


def test_a_page_of_another_origin_cannot_open_the_socket(sample_face: fr.RelightableFace) -> None:
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
    from urllib.parse import urlsplit

    with ViewerThread(Viewer(sample_face, size=(64, 64))) as server:
        body = (OTHER_PAGE % urlsplit(server.url).port).encode()

        class Other(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:
                pass

        other = ThreadingHTTPServer(("127.0.0.1", 0), Other)
        threading.Thread(target=other.serve_forever, daemon=True).start()
        driver = chromium()
        try:
            driver.get(f"http://127.0.0.1:{other.server_address[1]}/")
            result = wait_for(
                lambda: (
                    driver.execute_script("return window.result") != "pending"
                    and driver.execute_script("return window.result")
                ),
                10,
                "the socket's answer",
            )
            assert result == "refused"
            # The view's own page, in the same browser, still has its socket.
            driver.get(server.url)
            wait_for(
                lambda: driver.execute_script("return window.viewer.stats.frames"), 30, "a frame"
            )
        finally:
            driver.quit()
            other.shutdown()
            other.server_close()
