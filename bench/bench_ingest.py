"""Ingest every clip of the shared CMU folder into a fresh archive, serially and
with two worker processes, as a user runs it (`bmsdb init` + `bmsdb ingest`).

    .venv/bin/python bench/bench_ingest.py [--repeat 3] [--cmu ../shared/mocap/cmu]
                                           [--quaternions float64 float32 none]

Reports, for each quaternion storage (``init --quaternions``) and worker count:
seconds for the whole command (process start included; best and median of the
repeats), frames per second, and the size of the archive's clip files against the
AMC text. Goal (issue 4): the parallel ingest of the 34 clips well under 10 s on
a 2-core machine, the archive no larger than a third of the text.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BMSDB = [sys.executable, "-c", "import sys; from bmsdb_cli.main import main; sys.exit(main())"]


def bmsdb(store: Path, *args) -> str:
    result = subprocess.run(BMSDB + ["--store", str(store), *map(str, args)],
                            capture_output=True, text=True, cwd=ROOT)
    if result.returncode != 0:
        sys.exit(f"bmsdb {' '.join(map(str, args))} failed:\n{result.stderr}")
    return result.stdout


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def one_run(scratch: Path, cmu: Path, quaternions: str, workers: int) -> dict:
    store = scratch / "archive"
    shutil.rmtree(store, ignore_errors=True)
    bmsdb(store, "init", "--quaternions", quaternions)
    t = time.perf_counter()
    report = json.loads(bmsdb(store, "ingest", cmu, "--meta", cmu / "cmu-mocap-index.tsv",
                              "--workers", workers, "--json"))
    seconds = time.perf_counter() - t
    if not report["ok"] or len(report["ingested"]) != report["files"]:
        sys.exit(f"the ingest did not take every clip: {report['failed']}")
    return {"seconds": seconds, "frames": sum(c["frames"] for c in report["ingested"]),
            "clips": len(report["ingested"]), "clip_bytes": folder_bytes(store / "clips"),
            "archive_bytes": folder_bytes(store)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quaternions", nargs="+", default=["float64", "float32", "none"])
    parser.add_argument("--out", default=str(ROOT / "bench" / "out" / "ingest.json"))
    args = parser.parse_args()
    cmu = Path(args.cmu)
    files = sorted(cmu.glob("*.amc"))
    if not files:
        sys.exit(f"no AMC files in {cmu}")
    text_bytes = sum(f.stat().st_size for f in files)
    print(f"{len(files)} AMC files, {text_bytes / 1e6:.1f} MB of text, "
          f"best and median of {args.repeat} runs each")
    print(f"{'quaternions':>11}  {'workers':>7}  {'best s':>7}  {'median s':>8}  "
          f"{'frames/s':>9}  {'clips/text':>10}  {'all/text':>8}")
    results = []
    with tempfile.TemporaryDirectory(prefix="bmsdb-bench-") as scratch:
        for quaternions in args.quaternions:
            for workers in (1, 2):
                runs = [one_run(Path(scratch), cmu, quaternions, workers)
                        for _ in range(args.repeat)]
                times = sorted(r["seconds"] for r in runs)
                best, median = times[0], times[len(times) // 2]
                row = dict(runs[0], quaternions=quaternions, workers=workers, best_s=best,
                           median_s=median, frames_per_s=runs[0]["frames"] / best,
                           clips_over_text=runs[0]["clip_bytes"] / text_bytes,
                           archive_over_text=runs[0]["archive_bytes"] / text_bytes,
                           text_bytes=text_bytes)
                del row["seconds"]
                results.append(row)
                print(f"{quaternions:>11}  {workers:>7}  {best:7.2f}  {median:8.2f}  "
                      f"{row['frames_per_s']:9.0f}  {row['clips_over_text']:10.3f}  "
                      f"{row['archive_over_text']:8.3f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"(seconds: the whole `bmsdb ingest` command, process start included; "
          f"all/text counts the SQLite catalogue too; written to {out})")


if __name__ == "__main__":
    main()
