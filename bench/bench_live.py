"""Live analysis under load: a 10-minute stream made by looping real CMU clips
(subject 7's walks, 120 fps), replayed at 10× real time through the same queue
a TCP or stdin stream goes through (``bmsdb.live.run_items``), with a 60 s window.

Reports: sustained source frames per second (and × real time), frames dropped,
per-analysis-frame latency p50/p99 (wall and CPU of the thread), event delay (from
the arrival of the frame that completed the evidence to the event), and resident
memory sampled over the stream. Beside it, the anchor: ``stumpy.stumpi`` (an
incremental matrix profile) updated frame by frame on the embedded series
(its first principal component; stumpi is one-dimensional) with the same window.

    .venv/bin/python bench/bench_live.py [--minutes 10] [--speed 10] [--window 60]

Goals (issue 16): ≥ 10× real time at 120 fps on one core with a 60 s window;
p99 < 5 ms per frame; memory flat over the stream.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")       # one core, as the goal says
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import bmsdb  # noqa: E402
from bmsdb.compose import concatenate  # noqa: E402
from bmsdb.live import LiveOptions, LiveSession, clip_items, run_items  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "mocap" / "cmu"
FIXTURES = ROOT / "fixtures" / "cmu"


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def long_stream(minutes: float):
    """Subject 7's clips (all 120 fps, one skeleton) looped to ``minutes``."""
    folder = SHARED if (SHARED / "07_01.amc").exists() else FIXTURES
    parts = [bmsdb.read_clip(p, asf=folder / "07.asf", fps=120.0)
             for p in sorted(folder.glob("07_*.amc"))]
    total = minutes * 60 * 120
    loop, frames = [], 0
    while frames < total:
        for p in parts:
            loop.append(p)
            frames += p.frames
    clip = concatenate(loop, name="07 looped")
    return clip[:int(total)], [p.name for p in parts]


def percentiles(values, qs=(50, 99)):
    return [float(np.percentile(values, q)) for q in qs] if len(values) else [float("nan")] * len(qs)


def bench_live(clip, speed: float, window_s: float) -> dict:
    # everything the bench records is preallocated, so the memory samples are the library's
    arrivals = np.full(clip.frames, np.nan)
    latencies, cpu = np.zeros(clip.frames), np.zeros(clip.frames)
    delays = np.zeros(clip.frames)
    count = {"analysed": 0, "events": 0, "delays": 0, "dropped": 0, "begins": 0}
    motifs, memory = set(), []
    minute = int(60 * clip.fps)

    def on_event(e):
        count["events"] += 1
        if e["event"] == "dropped":
            count["dropped"] += e["frames"]
        elif e["event"] in ("begin", "update", "end"):
            count["begins"] += e["event"] == "begin"
            motifs.add(e["motif"])
            frame = int(round(e["t"] * clip.fps))
            if 0 <= frame < clip.frames and np.isfinite(arrivals[frame]):
                delays[count["delays"]] = time.monotonic() - arrivals[frame]
                count["delays"] += 1

    session = LiveSession(on_event, options=LiveOptions(window_s=window_s))
    analyse = session.analyse

    def timed(values, source_frame=None):
        t0, c0 = time.perf_counter(), time.thread_time()
        analyse(values, source_frame)
        k = count["analysed"]
        latencies[k] = time.perf_counter() - t0
        cpu[k] = time.thread_time() - c0
        count["analysed"] += 1
        if source_frame is not None and source_frame // minute != (source_frame - 4) // minute:
            memory.append(rss_mb())              # each minute of stream

    session.analyse = timed

    def stamped(items):
        for item in items:
            index = getattr(item, "index", None)
            if index is not None and index < clip.frames:
                arrivals[index] = time.monotonic()
            yield item

    memory.append(rss_mb())
    start = time.monotonic()
    run_items(stamped(clip_items(clip, speed)), session, max_backlog_s=1.0)
    wall = time.monotonic() - start
    n = count["analysed"]
    return {"frames": clip.frames, "wall_s": wall, "fps": clip.frames / wall,
            "x_real_time": clip.frames / clip.fps / wall, "dropped": count["dropped"],
            "analysed": n, "latency_ms": [1e3 * v for v in percentiles(latencies[:n])],
            "cpu_ms": [1e3 * v for v in percentiles(cpu[:n])],
            "delay_ms": [1e3 * v for v in percentiles(delays[:count["delays"]])],
            "events": count["events"], "begins": count["begins"], "motifs": sorted(motifs),
            "memory_mb": memory}


def bench_stumpi(clip, window_s: float, updates: int) -> dict:
    """stumpy.stumpi on the embedded series' first principal component, one
    analysis frame at a time, egress on so it keeps the same window."""
    import stumpy
    from bmsdb.spectra import embed

    q, _ = clip.states()
    series = embed(q[::4])
    window = int(window_s * 30)
    centred = series[:window] - series[:window].mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    x = (series - series[:window].mean(axis=0)) @ axis
    m = 22                                        # min_path_s at 30 Hz: the phrase length
    t0 = time.perf_counter()
    profile = stumpy.stumpi(x[:window], m, egress=True)
    setup = time.perf_counter() - t0
    times = []
    for value in x[window:window + updates]:
        t0 = time.perf_counter()
        profile.update(value)
        times.append(time.perf_counter() - t0)
    return {"updates": len(times), "setup_s": setup,
            "latency_ms": [1e3 * v for v in percentiles(times)],
            "updates_per_s": len(times) / max(1e-9, sum(times))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--speed", type=float, default=10.0)
    parser.add_argument("--window", type=float, default=60.0)
    parser.add_argument("--stumpi-updates", type=int, default=2000)
    parser.add_argument("--no-stumpi", action="store_true")
    args = parser.parse_args(argv)
    clip, names = long_stream(args.minutes)
    print(f"stream: {clip.frames} frames at {clip.fps:g} fps ({clip.frames / clip.fps / 60:.1f} min), "
          f"looping {', '.join(names)}; window {args.window:g} s; replay at {args.speed:g}x")
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    r = bench_live(clip, args.speed, args.window)
    print(f"bmsdb live: {r['fps']:.0f} source frames/s sustained = {r['x_real_time']:.1f}x real time "
          f"({r['wall_s']:.1f} s wall), {r['analysed']} analysis frames, {r['dropped']} dropped")
    print(f"  per analysis frame: wall p50 {r['latency_ms'][0]:.2f} ms, p99 {r['latency_ms'][1]:.2f} ms; "
          f"CPU p50 {r['cpu_ms'][0]:.2f} ms, p99 {r['cpu_ms'][1]:.2f} ms")
    print(f"  event delay (frame in -> event out): p50 {r['delay_ms'][0]:.1f} ms, "
          f"p99 {r['delay_ms'][1]:.1f} ms over {r['events']} events ({r['begins']} begins: "
          f"{', '.join(r['motifs'])})")
    print("  resident memory (MB) at start and each stream minute: "
          + " ".join(f"{m:.0f}" for m in r["memory_mb"]))
    if args.no_stumpi:
        return 0
    try:
        s = bench_stumpi(clip, args.window, args.stumpi_updates)
    except ImportError:
        print("stumpy.stumpi: not installed (pip install 'bmsdb[bench]')")
        return 0
    print(f"stumpy.stumpi (anchor, 1-D, m = 22, window {args.window:g} s, egress): "
          f"{s['updates']} updates, p50 {s['latency_ms'][0]:.2f} ms, p99 {s['latency_ms'][1]:.2f} ms, "
          f"{s['updates_per_s']:.0f} updates/s (setup {s['setup_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
