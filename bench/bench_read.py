"""Read + quaternions for every clip in the shared CMU folder, beside the plain
line-by-line reader of tests/plain_reader.py.

    .venv/bin/python bench/bench_read.py [--repeat 5] [--cmu ../shared/mocap/cmu]

Goal (issue 2): at least 5x the plain reader and 150,000 frames/s on one core.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import bmsdb  # noqa: E402
from bmsdb import clip as clip_module  # noqa: E402
from plain_reader import plain_read_amc  # noqa: E402


def ours(files):
    frames = 0
    for f in files:
        clip = bmsdb.read_clip(f)
        clip.quaternions
        frames += clip.frames
    return frames


def plain(files):
    return sum(len(plain_read_amc(f)) for f in files)


def best_of(fn, files, repeat):
    times = []
    for _ in range(repeat):
        clip_module._SKELETONS.clear()  # each run reads its ASFs again
        t = time.perf_counter()
        frames = fn(files)
        times.append(time.perf_counter() - t)
    return frames, min(times), sorted(times)[len(times) // 2]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    files = sorted(Path(args.cmu).glob("*.amc"))
    size = sum(f.stat().st_size for f in files)
    t = time.perf_counter()
    ours(files[:1])  # loads (or compiles, the first time) the numba scanner
    warmup = time.perf_counter() - t
    frames, best, median = best_of(ours, files, args.repeat)
    _, plain_best, plain_median = best_of(plain, files, max(1, args.repeat // 2))
    print(f"{len(files)} AMC files, {frames} frames, {size / 1e6:.1f} MB")
    print(f"first call (numba cache load or compile): {warmup:.2f} s")
    print(f"bmsdb read + quaternions: best {best:.3f} s = {frames / best:,.0f} frames/s "
          f"(median {frames / median:,.0f})")
    print(f"plain line-by-line reader (parse only): best {plain_best:.3f} s = "
          f"{frames / plain_best:,.0f} frames/s")
    print(f"speed-up: {plain_best / best:.1f}x (goal >= 5x); "
          f"goal 150,000 frames/s: {'met' if frames / best >= 150_000 else 'NOT met'}")


if __name__ == "__main__":
    main()
