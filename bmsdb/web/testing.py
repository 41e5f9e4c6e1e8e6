"""Helpers for the browser tests and the web benchmark: the server in a thread
on a free loopback port, and Debian's headless Chromium driven by Selenium."""
from __future__ import annotations

import os
import shutil
import socket
import tempfile
import threading
import time
from contextlib import contextmanager

CHROMIUM = os.environ.get("BMSDB_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("BMSDB_CHROMEDRIVER", "/usr/bin/chromedriver")
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--hide-scrollbars")


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@contextmanager
def background_server(app, host: str = "127.0.0.1", port: int | None = None,
                      timeout: float = 20.0):
    """Run ``app`` with uvicorn in a daemon thread; yields the base URL."""
    import uvicorn

    port = port or free_port(host)
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning",
                                           access_log=False, lifespan="on"))
    thread = threading.Thread(target=server.run, name="bmsdb-serve", daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError(f"the web server did not start on {host}:{port}")
        time.sleep(0.02)
    try:
        yield f"http://{host}:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout)


def chromium_missing() -> str | None:
    """Why the browser cannot be had here, or None when it can."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install 'bmsdb[test]')"
    for path, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.path.exists(path):
            return f"{path} is missing (apt-get install -y {package})"
    return None


@contextmanager
def headless_chromium(width: int = 1400, height: int = 1000):
    """A Selenium driver of Debian's Chromium, headless, with a fresh profile."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_AVOID_STATS", "true")  # Selenium's own usage report: off
    profile = tempfile.mkdtemp(prefix="bmsdb-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    options.add_argument(f"--window-size={width},{height}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})  # console errors, for tests
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


#: What the generated clips are made of: (fixture clip, what it shows).
GENERATED_SOURCES = (("07_01", "walk"), ("09_06", "run"), ("05_11", "dance"), ("60_10", "salsa"))


def generated_clips(fixtures, out, count: int = 300, seed: int = 0) -> list[str]:
    """``count`` small AMC clips made from the real CMU fixture clips in
    ``fixtures`` (slices of 40-120 frames, some mirrored, re-timed, or two
    slices played one after the other with :mod:`bmsdb.compose`), written to
    ``out`` with the subjects' ASF files and a metadata sheet ``sheet.tsv``
    (description, kind, subject). Returns the clip names, ``SS_NNN`` in CMU naming."""
    import numpy as np

    from ..compose import concatenate, retime
    from ..clip import read_clip
    from pathlib import Path

    fixtures, out = Path(fixtures), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    sources = {}
    for name, what in GENERATED_SOURCES:
        subject = name.split("_")[0]
        asf = fixtures / f"{subject}.asf"
        (out / asf.name).write_bytes(asf.read_bytes())
        sources[name] = (read_clip(fixtures / f"{name}.amc", asf=asf), what, subject)
    lines = ["trial_id\tsubject\ttrial\tdescription\tkind"]
    names = []
    for k in range(count):
        source, what, subject = sources[GENERATED_SOURCES[k % len(GENERATED_SOURCES)][0]]
        length = int(rng.integers(40, 121))
        start = int(rng.integers(0, source.frames - length))
        clip = source[start:start + length]
        kind = ("slice", "mirrored", "retimed", "composed")[int(rng.integers(0, 4))]
        if kind == "mirrored":
            clip = clip.mirrored()
        elif kind == "retimed":
            clip = retime(clip, float(rng.uniform(0.8, 1.25)))
        elif kind == "composed":
            other = int(rng.integers(0, source.frames - length))
            clip = concatenate([clip, source[other:other + length]])
        name = f"{subject}_{k + 100:03d}"
        clip.write(out / f"{name}.amc", "amc")
        lines.append(f"{name}\t{int(subject)}\t{k + 100}\t{what} {kind} {k}\t{kind}")
        names.append(name)
    (out / "sheet.tsv").write_text("\n".join(lines) + "\n")
    return names


def wait_for(driver, script, timeout: float = 30.0, what: str | None = None):
    """Poll a JS expression in the page until it is truthy; its value."""
    deadline = time.monotonic() + timeout
    while True:
        value = driver.execute_script(f"return ({script});")
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what or script}")
        time.sleep(0.05)
