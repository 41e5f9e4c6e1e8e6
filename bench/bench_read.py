"""Readers: AMC read + quaternions for every clip in the shared CMU folder, beside
the plain line-by-line reader of tests/plain_reader.py; and read_bvh on every file
in the shared BVH folder, beside bvhio.readAsBvh (the test extra).

    .venv/bin/python bench/bench_read.py [--repeat 5] [--cmu ../shared/mocap/cmu]
        [--bvh ../shared/mocap/bvh] [--only amc|bvh]

Goals: AMC (issue 2) at least 5x the plain reader and 150,000 frames/s on one core;
BVH (issue 13) at least 5x bvhio.readAsBvh and 50 MB/s of BVH text on one core.
"""
from __future__ import annotations

import argparse
import math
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
from bmsdb.io.bvh import read_bvh  # noqa: E402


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


def bench_amc(folder, repeat):
    files = sorted(Path(folder).glob("*.amc"))
    if not files:
        print(f"no AMC files in {folder}: AMC part skipped")
        return
    size = sum(f.stat().st_size for f in files)
    t = time.perf_counter()
    ours(files[:1])  # loads (or compiles, the first time) the numba scanner
    warmup = time.perf_counter() - t
    frames, best, median = best_of(ours, files, repeat)
    _, plain_best, plain_median = best_of(plain, files, max(1, repeat // 2))
    print(f"{len(files)} AMC files, {frames} frames, {size / 1e6:.1f} MB")
    print(f"first call (numba cache load or compile): {warmup:.2f} s")
    print(f"bmsdb read + quaternions: best {best:.3f} s = {frames / best:,.0f} frames/s "
          f"(median {frames / median:,.0f})")
    print(f"plain line-by-line reader (parse only): best {plain_best:.3f} s = "
          f"{frames / plain_best:,.0f} frames/s")
    print(f"speed-up: {plain_best / best:.1f}x (goal >= 5x); "
          f"goal 150,000 frames/s: {'met' if frames / best >= 150_000 else 'NOT met'}")


def best_time(fn, path, repeat) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(path)
        times.append(time.perf_counter() - t)
    return min(times)


def bench_bvh(folder, repeat):
    files = sorted(Path(folder).glob("**/*.bvh"))
    if not files:
        print(f"no BVH files in {folder}: BVH part skipped")
        return
    try:
        import bvhio
    except ImportError:
        bvhio = None
        print("bvhio is not installed (pip install -e '.[test]'): no reference column")
    t = time.perf_counter()
    read_bvh(files[0])  # loads (or compiles, the first time) the numba scanner
    print(f"first call (numba cache load or compile): {time.perf_counter() - t:.2f} s")
    print(f"{'file':<42} {'MB':>6} {'frames':>6} {'read_bvh MB/s':>13} {'frames/s':>10} "
          f"{'bvhio MB/s':>10} {'ratio':>6}")
    total = {"bytes": 0, "frames": 0, "ours": 0.0, "bvhio": 0.0}
    for path in files:
        size, frames = path.stat().st_size, read_bvh(path).frames
        ours_s = best_time(read_bvh, path, repeat)
        theirs_s = best_time(lambda p: bvhio.readAsBvh(str(p)), path, repeat) if bvhio else math.nan
        total["bytes"] += size
        total["frames"] += frames
        total["ours"] += ours_s
        total["bvhio"] += theirs_s
        print(f"{path.parent.name + '/' + path.name:<42} {size / 1e6:6.2f} {frames:6d} "
              f"{size / ours_s / 1e6:13.1f} {frames / ours_s:10,.0f} "
              f"{size / theirs_s / 1e6:10.1f} {theirs_s / ours_s:5.1f}x")
    mb_s = total["bytes"] / total["ours"] / 1e6
    ratio = total["bvhio"] / total["ours"]
    print(f"{'all ' + str(len(files)) + ' files':<42} {total['bytes'] / 1e6:6.2f} "
          f"{total['frames']:6d} {mb_s:13.1f} {total['frames'] / total['ours']:10,.0f} "
          f"{total['bytes'] / total['bvhio'] / 1e6:10.1f} {ratio:5.1f}x")
    print(f"goal >= 5x bvhio.readAsBvh: {'met' if ratio >= 5 else 'NOT met'}; "
          f"goal 50 MB/s: {'met' if mb_s >= 50 else 'NOT met'}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--bvh", default=str(ROOT.parent / "shared" / "mocap" / "bvh"))
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--only", choices=("amc", "bvh"))
    args = parser.parse_args()
    if args.only != "bvh":
        bench_amc(args.cmu, args.repeat)
    if args.only != "amc":
        bench_bvh(args.bvh, args.repeat)


if __name__ == "__main__":
    main()
