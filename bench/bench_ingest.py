"""Ingest the shared clips (CMU ASF/AMC and BVH) into a fresh archive, serially
and with two worker processes, as a user runs it (`bmsdb init` + `bmsdb ingest`).

    .venv/bin/python bench/bench_ingest.py [--repeat 3] [--cmu ../shared/mocap/cmu]
                                           [--bvh ../shared/mocap/bvh/iclone ../shared/mocap/bvh/bandai]
                                           [--quaternions none float32 float64]

Reports, for each quaternion storage (``init --quaternions``) and worker count:
seconds for the whole command (process start included; best and median of the
repeats), frames per second, the clip files against the source text (all of
them, and the largest ratio of one clip file to its own source file, per source
format), and the median time to load a clip (``Archive.load_clip``: quaternions
read, or recomputed from the exact values when not stored). Each clip file holds
its stored spectrum (clip format 3). Goals: issue 4, the parallel ingest of the 34 CMU clips well
under 10 s on 2 cores; issue 14, every clip file with its spectra no larger than
its source text by default.

Run against another checkout (e.g. main before stored spectra) with
``PYTHONPATH`` pointing at a folder holding its ``bmsdb`` and ``bmsdb_cli``.
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BMSDB = [sys.executable, "-c", "import sys; from bmsdb_cli.main import main; sys.exit(main())"]
SHARED = ROOT.parent / "shared" / "mocap"
LOAD_SCRIPT = """
import json, statistics, sys, time
from bmsdb.archive import Archive
with Archive.open(sys.argv[1]) as archive:
    names = [c["name"] for c in archive.list_clips()]
    times = []
    for name in names:
        t = time.perf_counter()
        clip = archive.load_clip(name)
        clip.quaternions
        times.append(time.perf_counter() - t)
print(json.dumps({"median_load_s": statistics.median(times), "max_load_s": max(times)}))
"""


def bmsdb(store: Path, *args) -> str:
    # run outside the checkout, so that PYTHONPATH (another checkout) wins over ./bmsdb
    result = subprocess.run(BMSDB + ["--store", str(store), *map(str, args)],
                            capture_output=True, text=True, cwd=store.parent)
    if result.returncode != 0:
        sys.exit(f"bmsdb {' '.join(map(str, args))} failed:\n{result.stderr}")
    return result.stdout


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def clip_ratios(store: Path, sources: dict[str, Path]) -> dict:
    """Per source format: clip file bytes over source bytes, in all and at worst."""
    out = {}
    for h5 in (store / "clips").glob("*.h5"):
        source = sources[h5.stem]
        kind = source.suffix.lstrip(".")
        row = out.setdefault(kind, {"clip_bytes": 0, "text_bytes": 0, "worst": 0.0,
                                    "worst_clip": ""})
        size, text = h5.stat().st_size, source.stat().st_size
        row["clip_bytes"] += size
        row["text_bytes"] += text
        if size / text > row["worst"]:
            row["worst"], row["worst_clip"] = size / text, h5.stem
    for row in out.values():
        row["ratio"] = row["clip_bytes"] / row["text_bytes"]
    return out


def one_run(scratch: Path, groups: list[tuple[Path, list]], quaternions: str, workers: int) -> dict:
    store = scratch / "archive"
    shutil.rmtree(store, ignore_errors=True)
    bmsdb(store, "init", "--quaternions", quaternions)
    seconds, frames, clips = 0.0, 0, 0
    for folder, meta in groups:
        t = time.perf_counter()
        report = json.loads(bmsdb(store, "ingest", folder, *meta, "--workers", workers, "--json"))
        seconds += time.perf_counter() - t
        if not report["ok"] or len(report["ingested"]) != report["files"]:
            sys.exit(f"the ingest did not take every clip: {report['failed']}")
        frames += sum(c["frames"] for c in report["ingested"])
        clips += len(report["ingested"])
    loaded = subprocess.run([sys.executable, "-c", LOAD_SCRIPT, str(store)], capture_output=True,
                            text=True, cwd=scratch, check=True)
    return {"seconds": seconds, "frames": frames, "clips": clips,
            "clip_bytes": folder_bytes(store / "clips"), "archive_bytes": folder_bytes(store),
            "store": store, **json.loads(loaded.stdout)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(SHARED / "cmu"))
    parser.add_argument("--bvh", nargs="*", default=[str(SHARED / "bvh" / "iclone"),
                                                      str(SHARED / "bvh" / "bandai")])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quaternions", nargs="+", default=["none", "float32", "float64"])
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--out", default=str(ROOT / "bench" / "out" / "ingest.json"))
    args = parser.parse_args()
    cmu = Path(args.cmu)
    groups = [(cmu, ["--meta", cmu / "cmu-mocap-index.tsv"])] + [(Path(b), []) for b in args.bvh]
    sources = {p.stem: p for folder, _ in groups for p in sorted(folder.iterdir())
               if p.suffix.lower() in (".amc", ".bvh")}
    if not sources:
        sys.exit("no AMC or BVH files found")
    text_bytes = sum(p.stat().st_size for p in sources.values())
    which = subprocess.run([sys.executable, "-c", "import bmsdb.versions as v; print(v.__file__, "
                            "v.FORMAT_VERSIONS['bmsdb-clip'])"], capture_output=True, text=True,
                           cwd=tempfile.gettempdir(), check=True).stdout.split()
    print(f"{len(sources)} files ({', '.join(str(f) for f, _ in groups)}), "
          f"{text_bytes / 1e6:.1f} MB of text, best and median of {args.repeat} runs each; "
          f"bmsdb {Path(which[0]).parent.parent}, clip format {which[1]}")
    print(f"{'quaternions':>11}  {'workers':>7}  {'best s':>7}  {'median s':>8}  "
          f"{'frames/s':>9}  {'clips/text':>10}  {'amc':>5}  {'worst':>5}  {'bvh':>5}  "
          f"{'worst':>5}  {'load ms':>7}")
    results = []
    with tempfile.TemporaryDirectory(prefix="bmsdb-bench-") as scratch:
        for quaternions in args.quaternions:
            for workers in args.workers:
                runs = [one_run(Path(scratch), groups, quaternions, workers)
                        for _ in range(args.repeat)]
                ratios = clip_ratios(runs[0]["store"], sources)
                times = sorted(r["seconds"] for r in runs)
                best, median = times[0], times[len(times) // 2]
                row = dict(runs[0], quaternions=quaternions, workers=workers, best_s=best,
                           median_s=median, frames_per_s=runs[0]["frames"] / best,
                           clips_over_text=runs[0]["clip_bytes"] / text_bytes,
                           archive_over_text=runs[0]["archive_bytes"] / text_bytes,
                           text_bytes=text_bytes, by_format=ratios,
                           median_load_s=statistics.median(r["median_load_s"] for r in runs))
                del row["seconds"], row["store"]
                results.append(row)
                amc, bvh = ratios.get("amc", {}), ratios.get("bvh", {})
                print(f"{quaternions:>11}  {workers:>7}  {best:7.2f}  {median:8.2f}  "
                      f"{row['frames_per_s']:9.0f}  {row['clips_over_text']:10.3f}  "
                      f"{amc.get('ratio', 0):5.2f}  {amc.get('worst', 0):5.2f}  "
                      f"{bvh.get('ratio', 0):5.2f}  {bvh.get('worst', 0):5.2f}  "
                      f"{1000 * row['median_load_s']:7.1f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print("(seconds: the whole `bmsdb ingest` commands, process start included; amc/bvh: "
          "clip files over their source text, worst: the largest one clip file over its own "
          f"file; load: median Archive.load_clip; written to {out})")


if __name__ == "__main__":
    main()
