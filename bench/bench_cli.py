"""CLI start-up: ``bmsdb --help``, ``bmsdb info CLIP`` and ``bmsdb ls`` side by
side with ``python -c pass`` (the interpreter's own start), warm disk.

    .venv/bin/python bench/bench_cli.py [--runs 15] [--warmup 3]

Each command runs --warmup times unmeasured, then --runs times, one after the
other; prints the median and 90th percentile of each and how much each adds to
``python -c pass`` (the goal: within 0.3 s). ``ls`` lists an archive of the
bundled fixtures made in a temporary folder.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures" / "cmu"
#: The bmsdb script beside this interpreter (the one `pip install` made), else the module.
SCRIPT = Path(sys.executable).parent / "bmsdb"
BMSDB = [os.fspath(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "bmsdb_cli"]


def seconds_of(argv: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   check=True)
    return time.perf_counter() - started


def measure(argv: list[str], runs: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        seconds_of(argv)
    return sorted(seconds_of(argv) for _ in range(runs))


def p90(values: list[float]) -> float:
    return values[min(len(values) - 1, int(round(0.9 * (len(values) - 1))))]


def make_archive(folder: Path) -> Path:
    store = folder / "archive"
    subprocess.run(BMSDB + ["--store", os.fspath(store), "init"], check=True,
                   stdout=subprocess.DEVNULL)
    subprocess.run(BMSDB + ["--store", os.fspath(store), "ingest", os.fspath(FIXTURES),
                            "--meta", os.fspath(FIXTURES / "cmu-mocap-index.tsv")],
                   check=True, stdout=subprocess.DEVNULL)
    return store


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as tmp:
        store = make_archive(Path(tmp))
        cases = {
            "python -c pass": [sys.executable, "-c", "pass"],
            "bmsdb --help": BMSDB + ["--help"],
            "bmsdb info 07_01.amc": BMSDB + ["info", os.fspath(FIXTURES / "07_01.amc")],
            "bmsdb ls": BMSDB + ["--store", os.fspath(store), "ls"],
        }
        results = {name: measure(argv, args.runs, args.warmup) for name, argv in cases.items()}
    base = statistics.median(results["python -c pass"])
    print(f"CLI start-up, {args.runs} runs each after {args.warmup} warm-up runs "
          f"({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}):")
    print(f"{'command':<24}{'median s':>10}{'p90 s':>9}{'+ over python':>15}")
    for name, values in results.items():
        median = statistics.median(values)
        extra = "" if name == "python -c pass" else f"{median - base:+.3f}"
        print(f"{name:<24}{median:>10.3f}{p90(values):>9.3f}{extra:>15}")


if __name__ == "__main__":
    main()
