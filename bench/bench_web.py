"""Benchmark of the archive in a browser: page load of a long clip, hover and
query latency, measured in headless Chromium (the same browser as the tests).

    .venv/bin/python bench/bench_web.py [--clip 55_27] [--hovers 80] [--json bench/out/web.json]

An archive of the clip (5,003 frames at 120 fps for 55_27) and the four fixture
clips is made in a temporary folder and indexed. Then:

* first: the first server of the process, which also loads numba's compiled
  kernels; cold: a new server with nothing cached; both on a first visit.
* warm: later visits (the server keeps pictures and poses in memory once made;
  `bmsdb serve --warm` makes them for every clip at start-up, by default and in
  this run they are made on a clip's first visit).
* "usable" is when the page has both spectrum pictures decoded and the player
  drawing the first pose (``window.bmsdbTimings``, ms since navigation start).
* hover: the pointer moved over points of the triangle view; "distance" is the
  API call behind each (GET /api/clips/{name}/distance), "hover" the time from
  the pointer event to the distance shown (poses are drawn before the call).
* query: reflected phrase queries from the page (GET /api/query/phrase).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, os.fspath(ROOT))

from bmsdb.archive import Archive  # noqa: E402
from bmsdb.web import open_app  # noqa: E402
from bmsdb.web.testing import background_server, chromium_missing, headless_chromium  # noqa: E402

SHARED = Path(os.environ.get("BMSDB_SHARED_CMU", ROOT.parent / "shared" / "mocap" / "cmu"))
FIXTURES = ROOT / "fixtures" / "cmu"


def build_archive(folder: Path, clip: str) -> Path:
    store = folder / "archive"
    with Archive.init(store) as archive:
        report = archive.ingest([SHARED / f"{clip}.amc", FIXTURES], meta=SHARED / "cmu-mocap-index.tsv")
        if not report.ok:
            raise SystemExit(f"ingest failed: {report.to_dict()['failed']}")
        archive.rebuild_index()
    return store


def wait_for(driver, script: str, timeout: float = 120.0):
    deadline = time.monotonic() + timeout
    while not driver.execute_script(f"return ({script});"):
        if time.monotonic() > deadline:
            raise TimeoutError(script)
        time.sleep(0.01)


def visit(driver, url: str) -> dict:
    driver.get(url)
    wait_for(driver, "document.body.dataset.ready === '1'")
    timings = driver.execute_script("return window.bmsdbTimings")
    resources = driver.execute_script(
        "return performance.getEntriesByType('resource').map(e => [e.name, e.duration, e.transferSize])")
    return {"usable_ms": max(timings["spectrum"], timings["player"]), **timings,
            "requests": {name.split("/api/")[-1]: round(ms, 1) for name, ms, _ in resources if "/api/" in name}}


def hover(driver, count: int) -> dict:
    from selenium.webdriver.common.action_chains import ActionChains
    driver.execute_script("window.bmsdbStats.distance = []; window.bmsdbStats.hover = []; page.pinned = false;")
    img = driver.find_element("id", "tri")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", img)
    frames = driver.execute_script("return page.poses.frames")
    w, h = img.size["width"], img.size["height"]
    for k in range(count):
        i = int((k * 0.37 % 1) * (frames - 1))
        j = min(frames - 1, i + int((k * 0.61 % 1) * (frames - 1 - i)))
        x, y = driver.execute_script(
            "const f = page.figures.tri; const p = pointOf(f, arguments[0], arguments[1]);"
            "return [p[0] * f.img.clientWidth / f.img.naturalWidth, p[1] * f.img.clientHeight / f.img.naturalHeight];",
            i, j)
        ActionChains(driver).move_to_element_with_offset(img, x - w / 2, y - h / 2).perform()
        time.sleep(0.06)  # a person's pointer: the last call has time to come back
    time.sleep(0.3)
    return driver.execute_script("return window.bmsdbStats")


def query(driver, frames: int, fps: float, runs: int) -> list[float]:
    driver.execute_script("window.bmsdbStats.query = []; document.getElementById('q-mode').value = 'reflected';")
    length = int(round(0.5 * fps))
    for k in range(runs):
        start = int((0.1 + 0.8 * k / max(1, runs - 1)) * (frames - length))
        driver.execute_script("setSelection(arguments[0], arguments[1]); runQuery();", start, start + length)
        wait_for(driver, f"window.bmsdbStats.query.length === {k + 1}")
    return driver.execute_script("return window.bmsdbStats.query")


def summary(values: list[float]) -> str:
    values = sorted(values)
    p95 = values[min(len(values) - 1, int(round(0.95 * (len(values) - 1))))]
    return f"median {statistics.median(values):6.1f} ms   p95 {p95:6.1f} ms   max {values[-1]:6.1f} ms   (n={len(values)})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clip", default="55_27")
    parser.add_argument("--hovers", type=int, default=80)
    parser.add_argument("--queries", type=int, default=5)
    parser.add_argument("--visits", type=int, default=3, help="warm visits (median reported)")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    missing = chromium_missing()
    if missing:
        raise SystemExit(f"no headless browser: {missing}")
    with tempfile.TemporaryDirectory() as tmp:
        store = build_archive(Path(tmp), args.clip)
        with Archive.open(store) as archive:
            info = archive.describe(args.clip)
        frames, fps = info["frames"], info["fps"]
        with headless_chromium(1400, 1100) as driver:
            # the first server of the process also loads numba's compiled kernels
            with background_server(open_app(store, warm=False)) as url:
                first = visit(driver, f"{url}/clip/{args.clip}")
            with background_server(open_app(store, warm=False)) as url:
                cold, warm, stats, queries, motifs_ms = measure(driver, url, args, frames, fps)
    report(args, frames, fps, first, cold, warm, stats, queries, motifs_ms)
    return 0


def measure(driver, url, args, frames, fps):
    page = f"{url}/clip/{args.clip}"
    cold = visit(driver, page)
    wait_for(driver, "document.body.dataset.motifs === '1'")
    motifs_ms = driver.execute_script(
        "return performance.getEntriesByType('resource').find(e => e.name.endsWith('/motifs')).duration")
    warm = [visit(driver, page) for _ in range(args.visits)]
    stats = hover(driver, args.hovers)
    queries = query(driver, frames, fps, args.queries)
    return cold, warm, stats, queries, motifs_ms


def report(args, frames, fps, first, cold, warm, stats, queries, motifs_ms):
    warm_usable = statistics.median(v["usable_ms"] for v in warm)
    print(f"clip {args.clip}: {frames} frames at {fps:g} fps; Chromium headless, 127.0.0.1, "
          f"{os.cpu_count()} cores")
    print(f"page usable, first server of the process (+ numba kernels loading): {first['usable_ms']:7.0f} ms")
    print(f"page usable, cold (nothing cached): {cold['usable_ms']:7.0f} ms  "
          f"(spectrum {cold['spectrum']:.0f}, player {cold['player']:.0f})")
    print(f"page usable, warm (cached):         {warm_usable:7.0f} ms  (median of {len(warm)} visits)")
    print(f"  cold requests (ms): " + ", ".join(f"{k} {v:.0f}" for k, v in cold["requests"].items()))
    print(f"  warm requests (ms): " + ", ".join(f"{k} {v:.0f}" for k, v in warm[-1]["requests"].items()))
    print(f"motif timeline, cold (GET motifs: the catalogue's, else analysed): {motifs_ms:.0f} ms")
    print(f"hover, distance API call:         {summary(stats['distance'])}")
    print(f"hover, pointer event to distance: {summary(stats['hover'])}")
    print(f"reflected phrase query (0.5 s):   {summary(queries)}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({
            "clip": args.clip, "frames": frames, "fps": fps, "first": first, "cold": cold, "warm": warm,
            "motifs_cold_ms": motifs_ms, "distance_ms": stats["distance"], "hover_ms": stats["hover"],
            "query_ms": queries}, indent=1))


if __name__ == "__main__":
    raise SystemExit(main())
