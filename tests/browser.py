"""Headless Chromium for the live view's tests and benchmark: Debian's
``chromium`` and ``chromedriver``, driven by Selenium; nothing is downloaded
(the driver's path is given, so selenium-manager is never asked)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from selenium import webdriver
from selenium.webdriver.chrome.service import Service

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"


def chromium(downloads: Path | None = None, size: tuple[int, int] = (1100, 720)) -> Any:
    """A headless Chromium session (its console log kept), saving downloads
    in `downloads`."""
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        # Software compositing without a software GL (SwiftShader) under it:
        # less of the CPU the engine shares with the browser here.
        "--disable-gpu",
        "--disable-gpu-compositing",
        f"--window-size={size[0]},{size[1]}",
    ):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    if downloads is not None:
        options.add_experimental_option(
            "prefs",
            {
                "download.default_directory": str(downloads),
                "download.prompt_for_download": False,
            },
        )
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    if downloads is not None:
        driver.execute_cdp_cmd(
            "Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)}
        )
    return driver


def wait_for(check: Callable[[], Any], timeout: float, what: str, step: float = 0.01) -> Any:
    """`check()`'s first truthy value within `timeout` seconds."""
    end = time.perf_counter() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.perf_counter() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


# The mean of the canvas's RGB in a box (x0, y0, x1, y1), read in the page.
CANVAS_MEAN = """
const [x0, y0, x1, y1] = arguments;
const c = document.getElementById('frame');
const d = c.getContext('2d').getImageData(x0, y0, x1 - x0, y1 - y0).data;
let s = 0;
for (let i = 0; i < d.length; i += 4) s += d[i] + d[i + 1] + d[i + 2];
return s / (3 * d.length / 4);
"""
