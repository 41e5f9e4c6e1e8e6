"""Benchmark of the symmetry report (bmsdb.symmetry, bmsdb.report).

1. The report of a 10 s walk at 120 fps (1,200 frames): whole strides of CMU
   05_01 repeated to 10 s (the seams fall at the same phase of the stride).
   Times the figures (JSON) and the whole HTML page; goal < 1 s.
2. The figures per clip as ingest computes them, over every shared clip
   (CMU AMC and BVH): the cost ingest adds.
3. With an archive folder: ``bmsdb symmetry --archive``'s table from the stored
   figures, in process and as the command; goal < 1 min.

    .venv/bin/python bench/bench_symmetry.py [ARCHIVE_FOLDER] [--shared DIR]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def ten_second_walk(shared: Path):
    import bmsdb
    from bmsdb.symmetry import clip_symmetry
    clip = bmsdb.read_clip(shared / "cmu" / "05_01.amc")
    result = clip_symmetry(clip)
    stride = int(round(result.stride * result.step))
    strides = clip.frames // stride
    one = clip.motion.values[:strides * stride]
    values = np.concatenate([one] * (-(-1200 // len(one))))[:1200].copy()
    return clip._with_values(values, "05_01x10s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("archive", nargs="?", help="an archive folder for the table")
    parser.add_argument("--shared", default=str(ROOT.parent / "shared" / "mocap"))
    args = parser.parse_args()
    shared = Path(args.shared)
    import bmsdb
    from bmsdb.report import symmetry_html
    from bmsdb.symmetry import clip_gait_figures, clip_symmetry

    walk = ten_second_walk(shared)
    clip_symmetry(walk)   # warm (numba kernels of the lag profiles)
    figures = best_of(lambda: clip_symmetry(walk).to_dict())
    page = best_of(lambda: symmetry_html(walk, clip_symmetry(walk)))
    doc = clip_symmetry(walk).to_dict()
    legs = next(p for p in doc["parts"] if p["part"] == "legs")
    print(f"10 s walk ({walk.frames} frames at {walk.fps:g} fps, {doc['cycles']} strides, "
          f"legs {legs['symmetry']:.2f} at phase {legs['phase']:.3f}):")
    print(f"  figures (JSON)   {figures * 1000:7.0f} ms")
    print(f"  HTML report      {page * 1000:7.0f} ms   (goal < 1000 ms)")

    files = sorted((shared / "cmu").glob("*.amc")) + sorted((shared / "bvh").rglob("*.bvh"))
    total, gaits, frames = 0.0, 0, 0
    for path in files:
        clip = bmsdb.read_clip(path)
        t = time.perf_counter()
        gaits += clip_gait_figures(clip) is not None
        total += time.perf_counter() - t
        frames += clip.frames
    print(f"ingest's figures over {len(files)} shared clips ({frames:,} frames, {gaits} gaits): "
          f"{total:.1f} s, {total / len(files) * 1000:.0f} ms a clip")

    if args.archive:
        from bmsdb.archive import Archive
        from bmsdb.store.symmetry_rows import stored_symmetry

        def table():
            with Archive.open(args.archive) as archive, archive.catalogue.session() as s:
                return stored_symmetry(s)
        stored = table()
        in_process = best_of(table)
        t = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "bmsdb_cli", "symmetry", "--archive"],
                              capture_output=True, text=True,
                              env=dict(os.environ, BMSDB_STORE=args.archive))
        command = time.perf_counter() - t
        assert done.returncode == 0, done.stderr
        with Archive.open(args.archive) as archive:
            clips = len(archive.list_clips())
        print(f"archive {args.archive}: {clips} clips, {len(stored)} walks; table in process "
              f"{in_process * 1000:.0f} ms, `bmsdb symmetry --archive` {command:.2f} s "
              "(goal < 60 s)")


if __name__ == "__main__":
    main()
