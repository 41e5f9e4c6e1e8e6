"""Where one clip's ingest work goes, stage by stage: the worker's own job
(:func:`bmsdb.archive.prepare_clip_file`) on a sample of files, in this process,
with compiled kernels and BLAS on one thread as in an ingest worker, each stage's
CPU time summed by wrapping it.

    .venv/bin/python bench/bench_ingest_stages.py --data /work/data/bandai [--every 30]

Reports CPU milliseconds a clip for the whole job and for reading, the stored
spectrum, the analysis (motifs, pose states, symmetry) with the motif detectors
inside it, and the HDF5 write. Stages nest, so they do not add up to the whole.
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, os.fspath(ROOT))

import numba  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

import bmsdb.archive as archive_module  # noqa: E402
import bmsdb.motifs as motifs  # noqa: E402
import bmsdb.poses as poses  # noqa: E402
import bmsdb.spectra.stored as stored  # noqa: E402
import bmsdb.store.hdf5 as hdf5  # noqa: E402
import bmsdb.symmetry as symmetry  # noqa: E402
from bench_ingest_phases import timed  # noqa: E402  (the same wrapper, on the CPU clock)

CPU: collections.Counter = collections.Counter()
STAGES = [(archive_module, "read_source", "read"),
          (stored, "clip_stored_spectra", "stored spectrum"),
          (poses, "clip_analysis", "analysis (all)"),
          (motifs, "analyse_clip", "  motifs"),
          (motifs, "diagonal_runs", "    path runs"),
          (motifs, "anti_diagonal_runs", "    palindrome runs"),
          (motifs, "anti_phase", "    anti-phase"),
          (motifs, "segment", "    segmentation"),
          (poses, "pose_states", "  pose states"),
          (symmetry, "clip_gait_figures", "  symmetry"),
          (hdf5, "write_clip_file", "HDF5 write")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a folder of motion files (BVH or AMC)")
    parser.add_argument("--every", type=int, default=30, help="every N-th file of the folder")
    args = parser.parse_args()
    numba.set_num_threads(1)
    threadpool_limits(1)
    files = [p for p in archive_module.find_motion_files([Path(args.data)])][::args.every]
    if not files:
        parser.error(f"no motion files in {args.data}")
    for owner, name, label in STAGES:
        timed(owner, name, label, into=CPU, clock=time.process_time)
    with tempfile.TemporaryDirectory(prefix="bmsdb-stages-") as tmp:
        def job(k: int, path: Path):
            return archive_module.IngestJob(
                path=os.fspath(path), source=os.fspath(path), name=path.stem, fps=None,
                metadata={}, temp_path=os.path.join(tmp, f"{k}.h5"), quaternions="none",
                options={})
        archive_module.prepare_clip_file(job(-1, files[0]))   # kernels loaded, not counted
        CPU.clear()
        started = time.process_time()
        failed = sum(not archive_module.prepare_clip_file(job(k, p))["ok"] for k, p in enumerate(files))
        total = time.process_time() - started
    print(f"{len(files)} clips ({failed} failed): {1e3 * total / len(files):.1f} ms CPU a clip")
    for _, _, label in STAGES:
        print(f"  {label:22s} {1e3 * CPU[label] / len(files):6.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
