"""Benchmark of the spectra layer on a 10,000-frame state sequence of real CMU
motion (clips concatenated), paper joints, heading-free root.

Measures Z + Z* with each metric and dtype, beside

  (a) the straightforward numpy implementation: per joint one (N, 4)·(4, N)
      product, |·| and a weighted sum, for Z and again for Z* (float64) — the
      fastest of the obvious numpy forms (the literal broadcast over (N, N, 4)
      is slower still and needs 3.2 GB a joint);
  (b) two bare float32 matrix products of the chordal embedding's shape,
      (N, 10·J)·(10·J, N): the practical limit for Z + Z*.

Goals: chordal Z + Z* within 2× of (b); paper metric at least 10× faster than
(a); peak memory (tracemalloc) at most 3× the two output arrays.

    .venv/bin/python bench/bench_spectra.py            # about a minute, (a) included
    .venv/bin/python bench/bench_spectra.py --quick    # without (a)
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import bmsdb  # noqa: E402
from bmsdb import spectra as sp  # noqa: E402
from bmsdb.kinematics import mirror_permutation, mirror_states  # noqa: E402
from bmsdb.picture import states_picture  # noqa: E402

SHARED = ROOT.parent / "shared" / "mocap" / "cmu"
CLIPS = ("13_29", "55_27", "05_01", "07_02", "13_30")


def real_states(frames: int):
    """Paper-joint states of real clips one after another, cut to ``frames``."""
    folder = SHARED if SHARED.is_dir() else ROOT / "fixtures" / "cmu"
    names = CLIPS if SHARED.is_dir() else ("07_01", "09_06", "05_11")
    parts, total, skeleton, joint_names = [], 0, None, None
    while total < frames:
        for name in names:
            clip = bmsdb.read_clip(folder / f"{name}.amc")
            q, joint_names = clip.states("paper", "heading-free")
            parts.append(q)
            skeleton = clip.skeleton
            total += len(q)
    q = np.ascontiguousarray(np.concatenate(parts)[:frames])
    return q, mirror_permutation(skeleton, joint_names), str(folder)


def timed(fn, repeat: int):
    """Best wall time of ``repeat`` runs, and the tracemalloc peak of the first."""
    best, peak, result = float("inf"), None, None
    for k in range(repeat):
        result = None
        if k == 0:
            tracemalloc.start()
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
        if k == 0:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    return best, peak, result


def numpy_per_joint(qa, qb, weights):
    """(a): Z = Σ_j w_j·|qa_j·qb_jᵀ| / Σw, one product per joint."""
    z = np.zeros((len(qa), len(qb)))
    w = weights / weights.sum()
    for j in range(qa.shape[1]):
        z += w[j] * np.abs(qa[:, j] @ qb[:, j].T)
    return z


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="skip the numpy baseline (a)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    q, twins, source = real_states(args.frames)
    n, j = q.shape[:2]
    qm = mirror_states(q, twins)
    weights = np.ones(j)
    sp.bilateral_spectra(q[:300], twins=twins)                      # compile outside timing
    sp.bilateral_spectra(q[:300], twins=twins, dtype=np.float32)
    rows = []

    def record(name, seconds, peak, out_bytes, note=""):
        rows.append({"what": name, "seconds": round(seconds, 3),
                     "peak_MB": None if peak is None else round(peak / 1e6, 1),
                     "peak_over_output": None if peak is None else round(peak / out_bytes, 2),
                     "note": note})

    results = {}
    for metric in ("paper", "chordal"):
        for dtype in (np.float32, np.float64):
            out_bytes = 2 * n * n * np.dtype(dtype).itemsize
            sec, peak, (z, zs) = timed(lambda: sp.bilateral_spectra(
                q, twins=twins, metric=metric, dtype=dtype), args.repeat)
            results[(metric, np.dtype(dtype).name)] = (sec, z[:200, :200].copy(),
                                                      zs[:200, :200].copy())
            record(f"{metric} Z+Z* {np.dtype(dtype).name}", sec, peak, out_bytes)
            del z, zs

    # (b) two bare float32 products of the embedding's shape
    rng = np.random.default_rng(0)
    e = rng.random((n, 10 * j), dtype=np.float32)
    f = rng.random((n, 10 * j), dtype=np.float32)
    g = rng.random((n, 10 * j), dtype=np.float32)
    bare, peak, out = timed(lambda: (e @ f.T, e @ g.T), args.repeat)
    del out
    record(f"(b) bare float32 ({n},{10 * j})·({10 * j},{n}) ×2", bare, peak, 2 * n * n * 4)

    baseline = None
    if not args.quick:
        baseline, peak, (za, zsa) = timed(lambda: (numpy_per_joint(q, q, weights),
                                                   numpy_per_joint(q, qm, weights)), 1)
        record("(a) numpy per joint, float64", baseline, peak, 2 * n * n * 8)
        _, z32, zs32 = results[("paper", "float32")]
        err = max(np.abs(za[:200, :200] - z32).max(), np.abs(zsa[:200, :200] - zs32).max())
        rows[-1]["note"] = f"max |paper float32 - (a)| = {err:.1e}"
        del za, zsa

    sec, peak, pic = timed(lambda: states_picture(q, twins=twins, fps=120.0), 1)
    record("picture (tiles, block means)", sec, peak, 2 * n * n * 4,
           f"block {pic.metadata['block']}, {pic.metadata['pixels']} px")

    chordal32 = results[("chordal", "float32")][0]
    paper32, paper64 = results[("paper", "float32")][0], results[("paper", "float64")][0]
    goals = {
        "chordal float32 / bare products (goal <= 2)": round(chordal32 / bare, 2),
        "paper float32 speed-up over (a) (goal >= 10)":
            None if baseline is None else round(baseline / paper32, 1),
        "paper float64 speed-up over (a) (goal >= 10)":
            None if baseline is None else round(baseline / paper64, 1),
        "worst peak / outputs, direct spectra (goal <= 3)":
            max(r["peak_over_output"] for r in rows[:4]),
    }
    env = {"frames": n, "joints": j, "source": source, "cpus": os.cpu_count(),
           "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
           "numpy": np.__version__}
    if args.json:
        print(json.dumps({"env": env, "rows": rows, "goals": goals}, indent=2))
        return 0
    print(f"spectra benchmark: {n} frames × {j} joints of real CMU motion ({source}), "
          f"{env['cpus']} CPUs, OPENBLAS_CORETYPE={env['OPENBLAS_CORETYPE']}")
    width = max(len(r["what"]) for r in rows)
    print(f"{'':{width}}  {'seconds':>8}  {'peak MB':>8}  {'peak/out':>8}")
    for r in rows:
        peak = "-" if r["peak_MB"] is None else f"{r['peak_MB']:.1f}"
        ratio = "-" if r["peak_over_output"] is None else f"{r['peak_over_output']:.2f}"
        print(f"{r['what']:{width}}  {r['seconds']:8.3f}  {peak:>8}  {ratio:>8}  {r['note']}")
    for k, v in goals.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
