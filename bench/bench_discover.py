"""Discovery benchmark (issue 15): recurring phrases across an archive, with 1 and
2 workers, beside stumpy's non-normalised AB-join as the anchor.

    nice .venv/bin/python bench/bench_discover.py [--cmu ../shared/mocap/cmu] [--shared-clips 34]
        [--bandai /work/data/bandai --bandai-clips 100 [--bandai-pick first|spread]]
        [--variants-frames 100000] [--sections shared,bandai,variants]
        [--workers 1,2] [--anchor-pairs 6] [--anchor-dims 130] [--anchor-repeat 2]
        [--no-malloc-trim] [--json out.json]

Sections, each with a size option so that it can be run at a size that finishes:

1. ``shared``: the shared CMU clips (34 AMC files).
2. ``bandai`` (with ``--bandai FOLDER``, the Bandai-Namco Research Motion
   dataset's BVH files, CC BY-NC, read where they lie and never copied into the
   project): the first K clips (``--bandai-clips``; ``--bandai-pick spread``
   takes K spread evenly over the sorted list instead), extrapolated to the
   whole archive of the spectra-scale issue (every BVH under the folder plus the
   shared CMU clips, about 450,000 frames; its rows counted from the headers).
3. ``variants``: a random sample of ``--variants-frames`` frames of the clips of
   the variants archive ``bench/bench_query.py`` builds for 1,000,000 frames
   (its ``variants`` of the shared clips, its seed and order, whole rounds),
   extrapolated to 1,000,000 frames. A random sample of the clips keeps the
   share of (window, place) pairs that are copies of each other, which a prefix
   would not.

Each measurement runs in a fresh child process (the states handed over in an
.npz), so its peak memory is its own: ``resource.getrusage`` maxrss of the
process and of its children (the Dask workers; the largest one). Timed:
``compute_matches`` (all ordered clip pairs; 1 worker: in the process, BLAS
pinned to one thread as each Dask worker is; 2 workers: a Dask LocalCluster via
``workers=2``, the cluster's start and stop included) and ``families_of``
(always serial); numba compilation is done before timing. Discovery's cost
grows with the square of the rows: extrapolations scale the measured cost per
(moving window, place) pair by (rows / rows measured)², assuming the sample's
pruning holds at full size; they are not measurements. ``--no-malloc-trim`` is
a diagnosis: Dask starts its workers with ``MALLOC_TRIM_THRESHOLD_`` set, which
turns off glibc's dynamic mmap threshold, so every large temporary array is
mapped and faulted in afresh; the option takes it out of the workers'
environment to show what that costs.

``--rate`` is the rate windows are matched at (default 15 Hz; 30 is the rate of
earlier runs), members are then set at 30 Hz.

Anchor: ``stumpy.aamp(T_A, m, T_B, ignore_trivial=False)`` with m = the window
(16 rows at 15 Hz, 31 at 30 Hz) on the series discovery matches on, embedded (``bmsdb.spectra.metrics.embed``,
10 per slot = 130 dims) of a random sample of ordered clip pairs, for the four
relations (mirrored: the embedding of the mirrored states; reversed: the target
series reversed). stumpy's ``maamp`` has no ``T_B``, so aamp runs once per
embedding dimension and the cost is summed (``--anchor-dims`` below 130 times a
subset and scales it up, said in the output). stumpy does not search tempos
(ours searches 0.8-1.25), nor does it give the matches a threshold or families:
it is a lower bound on what an AB-join costs. Its time is scaled to every ordered
pair by the pairs' (subsequence count × subsequence count).

Goals (issue 15): 1,000,000 frames under 10 minutes on 2 cores; at least 50×
faster than the anchor scaled; 2 workers at least 1.7× faster than 1.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import bmsdb  # noqa: E402
from bmsdb.discovery import DEFAULT_RATE, DiscoveryParams, compute_matches, families_of  # noqa: E402
from bmsdb.kinematics import mirror_states  # noqa: E402
from bmsdb.motifs import analysis_frames  # noqa: E402
from bmsdb.poses import ANALYSIS_FPS, SLOT_TWINS, pose_states  # noqa: E402
from bmsdb.spectra.metrics import embed  # noqa: E402

GOAL_1M_SECONDS = 600.0
GOAL_ANCHOR_RATIO = 50.0
GOAL_SPEEDUP = 1.7
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


# ---- the data -----------------------------------------------------------------------
def shared_states(cmu: Path, count: int | None) -> tuple[dict, dict]:
    sheet = bmsdb.read_metadata_sheet(cmu / "cmu-mocap-index.tsv")
    paths = sorted(cmu.glob("*.amc"))[:count]
    states = {k: pose_states(bmsdb.read_clip(p, meta=sheet)) for k, p in enumerate(paths, start=1)}
    frames = sum(_amc_frames(p) for p in paths)
    return states, {"clips": len(states), "frames": frames, "source": os.fspath(cmu)}


def _amc_frames(path: Path) -> int:
    return sum(1 for line in path.read_text().splitlines() if line.strip().isdigit())


def bvh_header(path: Path) -> tuple[int, float]:
    """(frames, fps) from a BVH file's MOTION header, without parsing the rest."""
    frames = fps = None
    with open(path, "r", errors="replace") as f:
        for line in f:
            if line.startswith("Frames:"):
                frames = int(line.split(":")[1])
            elif line.startswith("Frame Time:"):
                fps = 1.0 / float(line.split(":")[1])
                break
    if frames is None or fps is None:
        raise ValueError(f"{path}: no MOTION header")
    return frames, fps


def rows_of(frames: int, fps: float) -> int:
    return int(analysis_frames(frames, fps, ANALYSIS_FPS).size)


def bandai_states(folder: Path, count: int, pick: str, cmu_rows: int, cmu_frames: int):
    from bmsdb.archive import find_motion_files
    bvh = sorted(p for p in find_motion_files([folder]) if p.suffix.lower() == ".bvh")
    if not bvh:
        raise SystemExit(f"no BVH files under {folder}")
    headers = [bvh_header(p) for p in bvh]
    if pick == "spread":
        chosen = sorted({int(k) for k in np.linspace(0, len(bvh) - 1, min(count, len(bvh)))})
    else:
        chosen = list(range(min(count, len(bvh))))
    states, failed, frames = {}, 0, 0
    for k in chosen:
        try:
            states[len(states) + 1] = pose_states(bmsdb.read_clip(bvh[k]))
            frames += headers[k][0]
        except Exception:  # noqa: BLE001 - a file the reader refuses is counted, not fatal
            failed += 1
    full_rows = sum(rows_of(f, r) for f, r in headers) + cmu_rows
    full_frames = sum(f for f, _ in headers) + cmu_frames
    return states, {"clips": len(states), "failed": failed, "frames": frames, "pick": pick,
                    "source": os.fspath(folder), "archive_bvh_files": len(bvh),
                    "full_rows": full_rows, "full_frames": full_frames,
                    "full_what": f"all {len(bvh)} BVH files + the shared CMU clips"}


def variants_states(cmu: Path, frames: int, target: int, seed: int):
    """A random sample of about ``frames`` frames of the clips of bench_query's variants
    archive for ``target`` frames (its builder's variants, seed and order)."""
    from bench_query import variants
    sheet = bmsdb.read_metadata_sheet(cmu / "cmu-mocap-index.tsv")
    sources = [bmsdb.read_clip(p, meta=sheet) for p in sorted(cmu.glob("*.amc"))]

    def slots():   # what build_archive(cmu, target, default_rng(seed)) holds, in its order
        rng, total, round_ = np.random.default_rng(seed), 0, 0
        while total < target:
            for src in sources:
                for v in variants(src, rng):
                    v.name = f"{v.name}#{round_}"
                    total += v.frames
                    yield v
            round_ += 1

    sizes = [(v.frames, v.fps) for v in slots()]
    order = np.random.default_rng(seed + 1).permutation(len(sizes))
    chosen, got = set(), 0
    for k in order:
        if got >= frames:
            break
        chosen.add(int(k))
        got += sizes[k][0]
    states = {}
    for k, v in enumerate(slots()):
        if k in chosen:
            states[len(states) + 1] = pose_states(v)
    return states, {"clips": len(states), "frames": got, "seed": seed,
                    "archive_clips": len(sizes), "archive_frames": sum(f for f, _ in sizes),
                    "archive_rows": sum(rows_of(f, r) for f, r in sizes),
                    "full_frames": target,
                    "full_what": f"{target:,} frames of variants (rows in proportion to frames)"}


# ---- one measurement, in a child process ------------------------------------------------
def save_states(states: dict, path: Path) -> None:
    np.savez(path, **{f"c{k}": v for k, v in states.items()})


def load_states(path: Path) -> dict:
    with np.load(path) as z:
        return {int(k[1:]): z[k] for k in z.files}


def table_digest(table) -> str:
    h = hashlib.sha1()
    for f in table.FIELDS:
        a = getattr(table, f)
        h.update(np.round(a, 12).tobytes() if a.dtype.kind == "f" else a.astype(np.int64).tobytes())
    return h.hexdigest()[:12]


def dask_worker_environ() -> dict:
    import dask
    import distributed  # noqa: F401 - loads its configuration
    return dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))


def child(npz: Path, workers: int, out: Path, no_malloc_trim: bool, rate: float) -> int:
    if workers > 1 and no_malloc_trim:
        import dask
        env = dask_worker_environ()
        env.pop("MALLOC_TRIM_THRESHOLD_", None)
        dask.config.set({"distributed.nanny.pre-spawn-environ": env})
    states = load_states(npz)
    params = DiscoveryParams(rate=rate)
    rp = params.recurrence()
    ids = sorted(states)
    pairs = [(a, b) for a in ids for b in ids]
    # compile (or load numba's cache) outside the timing
    first = max(ids, key=lambda c: states[c].shape[0])
    warm = {1: states[first][:300]}
    t, _, _ = compute_matches(params.matched_states(warm), SLOT_TWINS, rp, [(1, 1)])
    families_of(t, warm, SLOT_TWINS, params)
    if workers > 1:
        import dask.distributed  # noqa: F401 - the import is not part of the work
    cpu0, load0 = _cpu_seconds(), os.getloadavg()[0]
    t0 = time.perf_counter()
    table, window_pairs, scanned = compute_matches(params.matched_states(states), SLOT_TWINS, rp,
                                                   pairs, workers=workers)
    t1 = time.perf_counter()
    families = families_of(table, states, SLOT_TWINS, params)
    t2 = time.perf_counter()
    cpu = _cpu_seconds() - cpu0
    self_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    overhead = None
    if workers > 1:   # what starting and stopping the cluster costs, measured apart
        from dask.distributed import Client

        from bmsdb.discovery import local_cluster
        s = time.perf_counter()
        cluster = local_cluster(workers)
        client = Client(cluster)
        client.close()
        cluster.close()
        overhead = time.perf_counter() - s
    result = {"workers": workers, "clips": len(ids), "rows": int(sum(s.shape[0] for s in states.values())),
              "ordered_pairs": len(pairs), "window_pairs": int(window_pairs), "scanned": int(scanned),
              "pruned": 1.0 - scanned / window_pairs if window_pairs else 0.0,
              "matches": len(table), "families": len(families),
              "members": int(sum(len(f.members) for f in families)),
              "matches_s": t1 - t0, "families_s": t2 - t1, "seconds": t2 - t0,
              "cluster_overhead_s": overhead, "cpu_s": cpu, "cores_used": cpu / (t2 - t0),
              "load_average": [load0, os.getloadavg()[0]], "maxrss_self_mb": self_mb,
              "maxrss_children_mb": child_mb, "digest": table_digest(table),
              "threads": {v: os.environ.get(v) for v in THREAD_VARS}, "rate": rate,
              "family_members": [[[m.clip, m.start, m.end, m.relation, m.tempo] for m in f.members]
                                 for f in families]}
    out.write_text(json.dumps(result))
    return 0


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its children that have ended (the Dask workers)."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def measure(states: dict, workers: int, tmp: Path, no_malloc_trim: bool = False,
            rate: float = DEFAULT_RATE) -> dict:
    npz = tmp / "states.npz"
    if not npz.exists():
        save_states(states, npz)
    out = tmp / f"result-{workers}-{rate:g}.json"
    env = dict(os.environ)
    if workers == 1:
        env.update({v: "1" for v in THREAD_VARS})
    subprocess.run([sys.executable, __file__, "--child", os.fspath(npz), "--child-workers", str(workers),
                    "--child-out", os.fspath(out), "--child-rate", str(rate)]
                   + (["--no-malloc-trim"] if no_malloc_trim else []),
                   check=True, env=env, cwd=ROOT)
    return json.loads(out.read_text())


# ---- the anchor ---------------------------------------------------------------------------
def anchor(states: dict, m: int, pairs: int, dims: int, seed: int, repeat: int) -> dict | None:
    """stumpy.aamp AB-joins, per embedding dimension, on a random sample of ordered
    clip pairs, for the four relations (the best of ``repeat`` runs of each: stumpy's
    threads suffer badly when other processes load the machine); scaled to every
    ordered pair."""
    try:
        import numba
        import stumpy
    except ImportError:
        print("anchor: stumpy is not installed (pip install '.[bench]')")
        return None
    ids = [c for c in sorted(states) if states[c].shape[0] >= m]
    subs = {c: states[c].shape[0] - m + 1 for c in ids}
    rng = np.random.default_rng(seed)
    sample = [(int(a), int(b)) for a, b in zip(rng.choice(ids, pairs), rng.choice(ids, pairs))]
    width = embed(states[ids[0]][:2]).shape[1]
    chosen = np.unique(np.linspace(0, width - 1, min(dims, width)).round().astype(int))
    warnings.simplefilter("ignore", UserWarning)   # self-pairs: "values in P smaller than 1e-6"
    e0 = np.ascontiguousarray(embed(states[ids[0]])[:, 0], dtype=np.float64)
    stumpy.aamp(e0, m, e0, ignore_trivial=False)   # compile outside the timing
    relations = {"plain": 0.0, "reversed": 0.0, "mirrored": 0.0, "mirrored-reversed": 0.0}
    for a, b in sample:
        ea = {False: embed(states[a]), True: embed(mirror_states(states[a].astype(np.float64), SLOT_TWINS))}
        eb = embed(states[b])
        eb = {False: eb, True: eb[::-1]}
        for name in relations:
            mirrored, reversed_ = name.startswith("mirrored"), name.endswith("reversed")
            cols_a = [np.ascontiguousarray(ea[mirrored][:, d], dtype=np.float64) for d in chosen]
            cols_b = [np.ascontiguousarray(eb[reversed_][:, d], dtype=np.float64) for d in chosen]
            best = float("inf")
            for _ in range(max(1, repeat)):
                t = time.perf_counter()
                for ta, tb in zip(cols_a, cols_b):
                    stumpy.aamp(ta, m, tb, ignore_trivial=False)
                best = min(best, time.perf_counter() - t)
            relations[name] += best
    dim_scale = width / chosen.size
    sample_area = sum(subs[a] * subs[b] for a, b in sample)
    total_area = sum(subs.values()) ** 2
    measured = sum(relations.values())
    scaled = measured * dim_scale * total_area / sample_area
    return {"pairs": len(sample), "sample": sample, "repeat": max(1, repeat),
            "dims_timed": int(chosen.size), "dims": width, "m": m,
            "numba_threads": numba.get_num_threads(), "seconds_sample": measured,
            "seconds_by_relation": relations, "sample_area": sample_area, "total_area": total_area,
            "scaled_seconds": scaled, "per_subsequence_pair_ns": 1e9 * scaled / (4 * total_area),
            "per_dimension": "aamp once per embedding dimension, cost summed (maamp has no T_B)"}


# ---- a section -----------------------------------------------------------------------------
def run_section(name: str, states: dict, info: dict, args, prepare_s: float) -> dict:
    rows = int(sum(s.shape[0] for s in states.values()))
    load = os.getloadavg()[0]
    print(f"\n== {name}: {info['clips']} clips, {info['frames']:,} frames, {rows:,} rows at "
          f"{ANALYSIS_FPS:g} Hz (prepared in {prepare_s:.1f} s; load average {load:.1f})", flush=True)
    runs = {}
    with tempfile.TemporaryDirectory(prefix="bmsdb-discover-", dir=os.environ.get("TMPDIR")) as tmp:
        for w in args.workers:
            runs[w] = measure(states, w, Path(tmp), args.no_malloc_trim, args.rate)
    params = DiscoveryParams(rate=args.rate)
    rp = params.recurrence()
    out = {"section": name, "info": info, "rows": rows, "prepare_s": prepare_s,
           "load_average_start": load, "runs": {str(w): r for w, r in runs.items()}}
    # the anchor joins the series discovery matches on (every step-th row, m = its window)
    out["anchor"] = a = (anchor(params.matched_states(states), rp.window, args.anchor_pairs,
                                args.anchor_dims, args.seed, args.anchor_repeat)
                         if args.anchor_pairs > 0 else None)
    out["load_average_end"] = os.getloadavg()[0]
    _print_runs(runs)
    one, two = runs.get(1), runs.get(2)
    if one and two:
        agree = (one["digest"], one["families"]) == (two["digest"], two["families"])
        out["speedup"] = one["seconds"] / two["seconds"]
        out["speedup_matches"] = one["matches_s"] / two["matches_s"]
        out["workers_agree"] = agree
        print(f"  2 workers vs 1: {out['speedup']:.2f}x on discovery, {out['speedup_matches']:.2f}x on "
              f"matches (goal >= {GOAL_SPEEDUP}x: {_met(out['speedup'] >= GOAL_SPEEDUP)}); "
              f"same matches and families: {'yes' if agree else 'NO'}")
    full_rows = info.get("full_rows")
    if full_rows is None and "full_frames" in info:
        full_rows = rows * info["full_frames"] / info["frames"]
    if full_rows:
        out["extrapolated"] = ex = extrapolate(runs, rows, full_rows)
        print(f"  EXTRAPOLATED (not measured) to {info['full_what']}: {full_rows:,.0f} rows, "
              f"x{ex['factor']:.0f} the window pairs (rows squared), {ex['window_pairs']:.3g} window pairs:")
        for w, e in ex["by_workers"].items():
            print(f"    {w} worker(s): {e['us_per_window_pair']:.3f} us per window pair -> "
                  f"{_duration(e['seconds'])}")
    if a is not None:
        out["anchor_ratio"] = ratios = {w: a["scaled_seconds"] / r["seconds"] for w, r in runs.items()}
        dims = (f"all {a['dims']} dims" if a["dims_timed"] == a["dims"] else
                f"{a['dims_timed']} of {a['dims']} dims timed, scaled x{a['dims'] / a['dims_timed']:.1f}")
        print(f"  anchor stumpy.aamp AB-join, m={a['m']}, {dims} ({a['per_dimension']}), "
              f"{a['numba_threads']} numba threads, 4 relations, no tempo search:")
        print(f"    {a['pairs']} sampled ordered pairs, {a['seconds_sample']:.1f} s (best of {a['repeat']}) "
              f"-> scaled to all {len(states) ** 2:,} ordered pairs: {_duration(a['scaled_seconds'])} "
              f"({a['per_subsequence_pair_ns']:.0f} ns per subsequence pair per relation, all dims)")
        for w, ratio in ratios.items():
            print(f"    anchor scaled / ours ({w} worker{'s' if w > 1 else ''}): {ratio:.1f}x "
                  f"(goal >= {GOAL_ANCHOR_RATIO:g}x: {_met(ratio >= GOAL_ANCHOR_RATIO)})")
    return out


def extrapolate(runs: dict, rows: int, full_rows: float) -> dict:
    factor = (full_rows / rows) ** 2
    out = {"full_rows": full_rows, "factor": factor, "by_workers": {}}
    for w, r in runs.items():
        fixed = r["cluster_overhead_s"] or 0.0
        work = max(r["matches_s"] - fixed, 1e-9)
        out["window_pairs"] = r["window_pairs"] * factor
        out["by_workers"][w] = {"us_per_window_pair": 1e6 * work / r["window_pairs"],
                                "seconds": fixed + (work + r["families_s"]) * factor}
    return out


def _print_runs(runs: dict) -> None:
    cols = list(runs)
    lines = [
        ("wall time, discovery (s)", lambda r: f"{r['seconds']:.1f}"),
        ("  of which matches (s)", lambda r: f"{r['matches_s']:.1f}"),
        ("  of which families (s)", lambda r: f"{r['families_s']:.1f}"),
        ("  cluster start+stop (s)", lambda r: "-" if r["cluster_overhead_s"] is None
         else f"{r['cluster_overhead_s']:.1f}"),
        ("CPU time (s)", lambda r: f"{r['cpu_s']:.1f}"),
        ("cores busy (CPU / wall)", lambda r: f"{r['cores_used']:.2f}"),
        ("load average before", lambda r: f"{r['load_average'][0]:.1f}"),
        ("window pairs", lambda r: f"{r['window_pairs']:.4g}"),
        ("pruned fraction", lambda r: f"{r['pruned']:.4f}"),
        ("us per window pair", lambda r: f"{1e6 * r['matches_s'] / max(r['window_pairs'], 1):.3f}"),
        ("matches", lambda r: f"{r['matches']:,}"),
        ("families (members)", lambda r: f"{r['families']:,} ({r['members']:,})"),
        ("peak RSS, process (MB)", lambda r: f"{r['maxrss_self_mb']:.0f}"),
        ("peak RSS, a child (MB)", lambda r: f"{r['maxrss_children_mb']:.0f}"),
        ("rows", lambda r: f"{r['rows']:,}"),
    ]
    print(f"  {'':26s}" + "".join(f"{f'{w} worker' + ('s' if w > 1 else ''):>14s}" for w in cols))
    for label, fmt in lines:
        print(f"  {label:26s}" + "".join(f"{fmt(runs[w]):>14s}" for w in cols))


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def goals(sections: list[dict]) -> dict:
    print("\n== goals")
    out = {}
    var = next((s for s in sections if s["section"] == "variants"), None)
    if var and "extrapolated" in var and 2 in var["extrapolated"]["by_workers"]:
        sec = var["extrapolated"]["by_workers"][2]["seconds"]
        out["1M_frames_2_cores_s"] = sec
        print(f"  1,000,000 frames in < 10 min on 2 cores: EXTRAPOLATED {_duration(sec)} from "
              f"{var['info']['frames']:,} frames -> {_met(sec < GOAL_1M_SECONDS)} "
              f"({sec / GOAL_1M_SECONDS:.1f}x the goal)")
    else:
        print("  1,000,000 frames in < 10 min on 2 cores: not measured (needs the variants section "
              "with 2 workers)")
    for s in sections:
        if s.get("anchor_ratio"):
            w = max(s["anchor_ratio"], key=int)
            r = s["anchor_ratio"][w]
            out[f"anchor_ratio_{s['section']}"] = r
            print(f"  >= {GOAL_ANCHOR_RATIO:g}x faster than the anchor scaled ({s['section']}, "
                  f"{w} worker(s)): {r:.1f}x -> {_met(r >= GOAL_ANCHOR_RATIO)}")
    for s in sections:
        if "speedup" in s:
            out[f"speedup_{s['section']}"] = s["speedup"]
            print(f"  2 workers >= {GOAL_SPEEDUP}x faster than 1 ({s['section']}): {s['speedup']:.2f}x "
                  f"-> {_met(s['speedup'] >= GOAL_SPEEDUP)}")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=os.fspath(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--sections", default="shared,bandai,variants")
    parser.add_argument("--shared-clips", type=int, default=None, help="the first N shared clips (all)")
    parser.add_argument("--bandai", help="the Bandai-Namco BVH files (a folder); section 2 runs with it")
    parser.add_argument("--bandai-clips", type=int, default=100)
    parser.add_argument("--bandai-pick", choices=("first", "spread"), default="first")
    parser.add_argument("--variants-frames", type=int, default=100_000)
    parser.add_argument("--variants-target", type=int, default=1_000_000)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--anchor-pairs", type=int, default=6, help="0: no anchor")
    parser.add_argument("--anchor-dims", type=int, default=130)
    parser.add_argument("--anchor-repeat", type=int, default=2, help="best of this many runs")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-malloc-trim", action="store_true",
                        help="diagnosis: take MALLOC_TRIM_THRESHOLD_ out of the environment Dask gives "
                             "its workers (set, it turns off glibc's dynamic mmap threshold)")
    parser.add_argument("--json", help="write the figures here")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--child-workers", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--child-out", help=argparse.SUPPRESS)
    parser.add_argument("--child-rate", type=float, default=DEFAULT_RATE, help=argparse.SUPPRESS)
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE,
                        help=f"the rate windows are matched at (Hz; default {DEFAULT_RATE:g})")
    args = parser.parse_args(argv)
    if args.child:
        return child(Path(args.child), args.child_workers, Path(args.child_out), args.no_malloc_trim,
                     args.child_rate)
    args.workers = [int(w) for w in args.workers.split(",")]
    wanted = [s.strip() for s in args.sections.split(",") if s.strip()]
    cmu = Path(args.cmu)
    rp = DiscoveryParams(rate=args.rate).recurrence()
    print(f"discovery benchmark: window {rp.window} rows ({DiscoveryParams().min_length:g} s at "
          f"{args.rate:g} Hz, members set at {ANALYSIS_FPS:g} Hz), {len(rp.tempos)} tempos {rp.tempos[0]:.2f}-{rp.tempos[-1]:.2f}, "
          f"{len(rp.relations)} relations, {rp.max_deg:g} deg; {os.cpu_count()} CPUs; "
          f"1 worker = this process with BLAS at 1 thread, N workers = a Dask LocalCluster of N "
          f"single-threaded processes", flush=True)
    environ = dask_worker_environ()
    if args.no_malloc_trim:
        environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    print(f"Dask workers' environment (distributed.nanny.pre-spawn-environ): {environ}"
          + (" (--no-malloc-trim)" if args.no_malloc_trim else ""))
    sections = []
    cmu_rows = cmu_frames = None
    if "shared" in wanted:
        t = time.perf_counter()
        states, info = shared_states(cmu, args.shared_clips)
        sections.append(run_section("shared CMU clips", states, info, args, time.perf_counter() - t))
        sections[-1]["section"] = "shared"
        if args.shared_clips is None:
            cmu_rows, cmu_frames = sections[-1]["rows"], info["frames"]
    if "bandai" in wanted and args.bandai:
        t = time.perf_counter()
        if cmu_rows is None:
            s, i = shared_states(cmu, None)
            cmu_rows, cmu_frames = int(sum(x.shape[0] for x in s.values())), i["frames"]
        states, info = bandai_states(Path(args.bandai), args.bandai_clips, args.bandai_pick,
                                     cmu_rows, cmu_frames)
        sections.append(run_section(f"Bandai archive, {info['pick']} {info['clips']} clips",
                                    states, info, args, time.perf_counter() - t))
        sections[-1]["section"] = "bandai"
    if "variants" in wanted:
        t = time.perf_counter()
        states, info = variants_states(cmu, args.variants_frames, args.variants_target, args.seed)
        sections.append(run_section(
            f"variants (bench_query's {info['archive_frames']:,}-frame archive, a random "
            f"{info['clips']} of its {info['archive_clips']} clips)", states, info, args,
            time.perf_counter() - t))
        sections[-1]["section"] = "variants"
    figures = {"sections": sections, "goals": goals(sections), "cpus": os.cpu_count(),
               "dask_worker_environ": environ}
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(figures, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
