"""Driving the web page in a headless chromium (selenium): opening a browser, waiting on the page, reading
its DOM and canvas, clicking the map and filling its forms, screenshots (saved under $SCOTT_DT_SCREENSHOTS
when set).  The browser tests (tests/e2e/test_web.py) use these; the page's own names (`twin`, its forms
and lists) are services/web/static's."""

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

CHROME_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--window-size=1500,1250"]


def chromium():
    """A function that opens a new headless chromium under selenium (the test skips without selenium, chromium
    and chromium-driver; on CI, which installs them, it fails)."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        webdriver = None
    binary, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if webdriver is None or None in (binary, driver):
        if os.environ.get("CI"):  # CI installs them (deploy/setup.sh, the test extra): missing must fail
            pytest.fail("the browser test needs selenium, chromium and chromium-driver")
        pytest.skip("needs selenium (pip), chromium and chromium-driver (apt)")

    def open_browser():
        options = webdriver.ChromeOptions()
        options.binary_location = binary
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        for flag in CHROME_FLAGS + [f"--user-data-dir={tempfile.mkdtemp(prefix='scott-web-')}"]:
            options.add_argument(flag)
        return webdriver.Chrome(service=Service(driver), options=options)  # no selenium-manager download

    return open_browser


def until(b, script, timeout, what):
    """Wait for a page condition (a JS expression's value); returns it."""
    deadline = time.monotonic() + timeout
    while True:
        value = b.execute_script(script)
        if value:
            return value
        assert time.monotonic() < deadline, f"the page shows {what} within {timeout:g} s"
        time.sleep(0.1)


def rows(b, selector):
    return b.execute_script(f"return [...document.querySelectorAll({json.dumps(selector)})].map(e => "
                            "({...e.dataset, text: e.innerText}))")


def screenshot(b, name) -> np.ndarray:
    png = b.get_screenshot_as_png()
    if os.environ.get("SCOTT_DT_SCREENSHOTS"):
        out = Path(os.environ["SCOTT_DT_SCREENSHOTS"])
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.png").write_bytes(png)
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


def click_map(b, x, y):
    from selenium.webdriver.common.action_chains import ActionChains

    canvas = b.find_element("id", "map")
    dx, dy = b.execute_script("const c = document.getElementById('map'), [u, v] = twin.frame.px(arguments[0], arguments[1]);"
                              "return [Math.round(u - c.clientWidth / 2), Math.round(v - c.clientHeight / 2)]", x, y)
    ActionChains(b).move_to_element_with_offset(canvas, dx, dy).click().perform()


def set_field(b, selector, value):
    b.execute_script("const e = document.querySelector(arguments[0]); e.value = arguments[1];"
                     "e.dispatchEvent(new Event('change'))", selector, value)


def submit(b, form):
    b.find_element("css selector", f"#{form} button[type=submit]").click()


def job_row(b, job):
    found = [r for r in rows(b, "#jobs li") if r["job"] == job]
    return found[0] if found else None


def count_pixels(b, rgb) -> int:
    """Canvas pixels of exactly that colour."""
    return b.execute_script("""
        const c = document.getElementById('map'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data, [r, g, b] = arguments[0];
        let n = 0;
        for (let k = 0; k < d.length; k += 4) if (d[k] === r && d[k + 1] === g && d[k + 2] === b) n++;
        return n;""", rgb)


def canvas_pixel(b, x, y):
    """The canvas's colour at map point (x, y) (device pixels)."""
    return b.execute_script("""
        const c = document.getElementById('map'), s = c.width / c.clientWidth, [u, v] = twin.frame.px(arguments[0], arguments[1]);
        return [...c.getContext('2d').getImageData(Math.round(u * s), Math.round(v * s), 1, 1).data].slice(0, 3);""", x, y)
