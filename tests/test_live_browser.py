"""The live page in a real headless browser: a clip replays into a session
whose hub feeds the page over a WebSocket; the rolling spectrum grows and a
motif event appears in the log (Debian's Chromium through Selenium, as
tests/test_web_browser.py drives it)."""
from __future__ import annotations

import threading

import pytest

import bmsdb
from bmsdb.live import LiveSession, replay
from bmsdb.web.live import LiveHub, create_live_app
from bmsdb.web.testing import background_server, chromium_missing, headless_chromium
from conftest import FIXTURES, ROOT
from test_web_browser import wait_for

missing = chromium_missing()
pytestmark = pytest.mark.skipif(missing is not None, reason=f"no headless browser: {missing}")


def lit_pixels(driver) -> int:
    return driver.execute_script(
        "const c = document.getElementById('spectrum');"
        "const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
        "let n = 0; for (let k = 0; k < d.length; k += 4) if (d[k] || d[k + 1]) n++; return n;")


def test_the_live_page_grows_its_spectrum_and_logs_an_event():
    walk = bmsdb.read_clip(FIXTURES / "07_01.amc")
    hub = LiveHub()
    session = LiveSession(hub.on_event, on_frame=hub.on_frame)
    go = threading.Event()

    def play():
        go.wait(60)
        replay(walk, session, speed=0.5, max_backlog_s=None)   # slow enough to watch it grow

    worker = threading.Thread(target=play, daemon=True)
    with background_server(create_live_app(hub, on_startup=worker.start)) as url, \
            headless_chromium(1200, 900) as driver:
        driver.get(url + "/live")
        wait_for(driver, "document.getElementById('status').textContent.startsWith('connected')",
                 what="the socket")
        go.set()
        wait_for(driver, "live.frames >= 10", what="ten rows")
        early_rows, early_pixels = driver.execute_script("return live.frames;"), lit_pixels(driver)
        wait_for(driver, "document.querySelector('#log li[data-motif=\"anti_phase\"]')",
                 what="the anti-phase event")
        assert driver.execute_script("return live.frames;") > early_rows
        assert lit_pixels(driver) > early_pixels > 0         # the triangle grew
        texts = [li.text for li in driver.find_elements("css selector",
                                                        '#log li[data-motif="anti_phase"]')]
        assert any("begin anti phase 0.00–" in t for t in texts), texts
        assert driver.execute_script(
            "return document.getElementById('figure').getContext('2d')"
            ".getImageData(0, 0, 340, 420).data.some(v => v > 0);")
        (ROOT / "test-artifacts").mkdir(exist_ok=True)
        driver.save_screenshot(str(ROOT / "test-artifacts" / "web-live.png"))
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert not errors, errors
    worker.join(30)
    assert hub.state()["frames"] == -(-walk.frames // 4)
