"""Where an ingest's wall time goes: the archive of ``bench_archive.py`` (the
Bandai-Namco BVH files and the shared CMU clips) ingested once, with the
driver's phases timed by wrapping the archive's own steps.

    nice .venv/bin/python bench/bench_ingest_phases.py --data /work/data/bandai
        [--cmu ../shared/mocap/cmu] [--workers 2] [--limit N] [--worker-cpu] [--keep DIR]

Reports the total (``Archive.init`` + ``ingest``, what ``bench_archive.py``
calls ingest) and, inside it: the plan (hashing every file), the time to the
first finished clip (the worker pool's start), the commits (files renamed,
rows written), the whole pool loop, and the pose index at the end (training,
adding, saving). ``--worker-cpu`` runs the workers in a pool of this script's
own that also times each clip in the worker (wall and CPU), so the per-clip
work can be told from waiting for a core.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, os.fspath(ROOT))   # a copy of another checkout measures that one

import bmsdb.archive as archive_module  # noqa: E402
from bmsdb.index import maintenance  # noqa: E402
from bmsdb.index import pose  # noqa: E402

PHASES: dict[str, float] = {}


def timed(owner, name: str, phase: str, into: dict | None = None,
          clock=time.perf_counter) -> None:
    """Wrap owner.name so its time by ``clock`` (wall by default) adds up under
    ``phase`` in ``into`` (PHASES by default)."""
    real = getattr(owner, name)
    totals = PHASES if into is None else into

    def wrapper(*args, **kwargs):
        started = clock()
        try:
            return real(*args, **kwargs)
        finally:
            totals[phase] = totals.get(phase, 0.0) + clock() - started
    setattr(owner, name, wrapper)


def time_in_worker() -> None:
    """Pool initializer: each clip's wall and CPU time, sent back in its result."""
    if hasattr(archive_module, "_start_worker"):  # an older checkout has none
        archive_module._start_worker()
    real = archive_module.prepare_clip_file

    def prepare(job):
        wall, cpu = time.perf_counter(), time.process_time()
        result = real(job)
        result["_worker_s"] = (time.perf_counter() - wall, time.process_time() - cpu)
        return result
    archive_module.prepare_clip_file = prepare


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--cmu", default=os.fspath(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int)
    parser.add_argument("--worker-cpu", action="store_true")
    parser.add_argument("--keep", help="ingest into this new folder and keep it (for serve figures)")
    args = parser.parse_args()
    cmu = Path(args.cmu)
    bvh = sorted(p for p in archive_module.find_motion_files([Path(args.data)])
                 if p.suffix.lower() == ".bvh")[:args.limit]
    files = sorted(cmu.glob("*.amc")) + bvh
    for owner, name, phase in [(archive_module.Archive, "_plan", "plan (hash every file)"),
                               (archive_module.Archive, "_commit", "commits (driver)"),
                               (archive_module.Archive, "_update_index", "index, at the end"),
                               (maintenance, "_new_pose_index", "  index training"),
                               (pose.PoseIndex, "add_clips" if hasattr(pose.PoseIndex, "add_clips")
                                else "add_clip", "  index adding"),
                               (pose.PoseIndex, "save", "  index saving")]:
        timed(owner, name, phase)
    real_in_order = archive_module._in_order
    worker_times = []

    def in_order(*a, **k):
        started = time.perf_counter()
        for batch in real_in_order(*a, **k):
            PHASES.setdefault("first clip back (pool start)", time.perf_counter() - started)
            items = batch if isinstance(batch, list) else [batch]  # older: one at a time
            worker_times.extend(r["_worker_s"] for _, r in items if "_worker_s" in r)
            yield batch
        PHASES["pool loop (workers and commits)"] = time.perf_counter() - started
    archive_module._in_order = in_order
    executor = None
    if args.worker_cpu:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["bmsdb.archive", "bmsdb.poses", "bmsdb.io._amc_scan"])
        executor = ProcessPoolExecutor(args.workers, mp_context=context,
                                       initializer=time_in_worker)
    with tempfile.TemporaryDirectory(prefix="bmsdb-phases-", dir=os.environ.get("TMPDIR")) as tmp:
        store = Path(args.keep) if args.keep else Path(tmp) / "archive"
        started = time.perf_counter()
        with archive_module.Archive.init(store) as archive:
            report = archive.ingest(files, meta=cmu / "cmu-mocap-index.tsv",
                                    workers=args.workers, executor=executor)
        total = time.perf_counter() - started
    if executor is not None:
        executor.shutdown()
    frames = sum(r["frames"] for r in report.ingested)
    print(f"{len(report.ingested)} clips, {frames:,} frames, {len(report.failed)} failed, "
          f"{args.workers} workers: {total:.1f} s = {frames / total:,.0f} frames/s")
    for phase, seconds in PHASES.items():
        print(f"  {phase:34s} {seconds:7.1f} s")
    if worker_times:
        wall = sum(w for w, _ in worker_times)
        cpu = sum(c for _, c in worker_times)
        print(f"  per clip in a worker: {1e3 * wall / len(worker_times):.0f} ms wall, "
              f"{1e3 * cpu / len(worker_times):.0f} ms CPU ({len(worker_times)} clips)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
