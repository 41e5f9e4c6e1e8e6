"""CLI start-up: ``bmsdb --help``, ``bmsdb info CLIP`` and ``bmsdb ls`` side by
side with ``python -c pass`` (the interpreter's own start), warm disk.

    .venv/bin/python bench/bench_cli.py [--runs 15] [--warmup 3]

Each command runs --warmup times unmeasured, then --runs times, one after the
other; prints the median and 90th percentile of each and how much each adds to
``python -c pass`` (the goal: within 0.3 s), in wall-clock seconds and in CPU
seconds (user + system, which other jobs on the machine disturb less). ``ls``
lists an archive of the bundled fixtures made in a temporary folder. The
commands run with bytecode caching on, whatever PYTHONDONTWRITEBYTECODE says,
as from an installed wheel (pip compiles it): the warm-up runs write
bmsdb's ``__pycache__``.
"""
from __future__ import annotations

import argparse
import os
import resource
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


#: the environment of every run: bytecode caching on (see the docstring)
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def seconds_of(argv: list[str]) -> tuple[float, float]:
    """(wall-clock, CPU) seconds of one run."""
    started, cpu = time.perf_counter(), cpu_seconds()
    subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   check=True, env=ENV)
    return time.perf_counter() - started, cpu_seconds() - cpu


def measure(argv: list[str], runs: int, warmup: int) -> tuple[list[float], list[float]]:
    """Sorted wall-clock and sorted CPU seconds of ``runs`` runs."""
    for _ in range(warmup):
        seconds_of(argv)
    wall, cpu = zip(*(seconds_of(argv) for _ in range(runs)))
    return sorted(wall), sorted(cpu)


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
    base = [statistics.median(v) for v in results["python -c pass"]]
    print(f"CLI start-up, {args.runs} runs each after {args.warmup} warm-up runs "
          f"({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}):")
    print(f"{'command':<24}{'median s':>10}{'p90 s':>9}{'+ python':>10}"
          f"{'CPU s':>9}{'+ python':>10}")
    for name, (wall, cpu) in results.items():
        extra = ["", ""] if name == "python -c pass" else \
            [f"{statistics.median(v) - b:+.3f}" for v, b in zip((wall, cpu), base)]
        print(f"{name:<24}{statistics.median(wall):>10.3f}{p90(wall):>9.3f}{extra[0]:>10}"
              f"{statistics.median(cpu):>9.3f}{extra[1]:>10}")


if __name__ == "__main__":
    main()
