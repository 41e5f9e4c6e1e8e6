"""Phrase-query benchmark: an archive of >= 1,000,000 frames, exact and approximate.

    .venv/bin/python bench/bench_query.py [--frames 1000000] [--queries 40] [--cmu ...]

The archive is the shared CMU clips and transformed variants of them — mirrored,
re-timed (0.85x-1.2x) and with small noise (0.5° per channel) — so that it is not
copies of one file. Reports index build time and size, phrase-query latency
(p50, p95) for 2-second phrases (plain and reflected, tempo 0.75-1.33), exact
and approximate, recall@10 of approximate against exact, and, measured beside
it in the same run on the same data, stumpy.match (non-normalised,
multi-dimensional) as the anchor. Goals (issue 6): approximate p50 under 100 ms,
recall@10 >= 0.95, at least 20x faster than the anchor. Issue 14: exact p50 under
100 ms at 1.2 M frames; at 10 M frames approximate p50 under 100 ms, recall@10
>= 0.95, and the index's resident memory (measured in a fresh process that opens
it and runs approximate queries) under 3 GB.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import bmsdb  # noqa: E402
from bmsdb.compose import retime  # noqa: E402
from bmsdb.index import PoseIndex, choose_factory  # noqa: E402
from bmsdb.kinematics import mirror_permutation  # noqa: E402
from bmsdb.motifs import analysis_frames  # noqa: E402
from bmsdb.poses import POSE_SLOTS, SLOT_TWINS, pose_states  # noqa: E402
from bmsdb.query import make_phrase, search_phrase  # noqa: E402
from bmsdb.spectra.metrics import embed  # noqa: E402


def variants(clip, rng):
    """The clip, its mirror, re-timed and noisy versions of both."""
    yield clip
    mirrored = clip.mirrored()
    yield mirrored
    for base in (clip, mirrored):
        tempo = float(rng.uniform(0.85, 1.2))
        yield retime(base, tempo, name=f"{base.name}@{tempo:.2f}")
        noisy = base._with_values(base.motion.values + rng.normal(0, 0.5, base.motion.values.shape),
                                  base.name + "~noise")
        yield noisy


def build_archive(cmu: Path, target_frames: int, rng, footing: str = "heading"):
    """``footing`` heading: joint rotations (paper joints, heading-free); local: the
    pose index's own states (bmsdb.poses), read locally as ``query phrase`` does."""
    sheet = bmsdb.read_metadata_sheet(cmu / "cmu-mocap-index.tsv")
    sources = [bmsdb.read_clip(p, meta=sheet) for p in sorted(cmu.glob("*.amc"))]
    if footing == "local":
        names, twins = POSE_SLOTS, SLOT_TWINS
    else:
        names = sources[0].states()[1]
        twins = mirror_permutation(sources[0].skeleton, names)
    clips, frames, round_ = [], 0, 0
    while frames < target_frames:
        for src in sources:
            for v in variants(src, rng):
                v.name = f"{v.name}#{round_}"
                if footing == "local":
                    sampled = pose_states(v)
                else:
                    sampled = v.states()[0][analysis_frames(v.frames, v.fps, 30.0)]
                clips.append((v.name, v.fps, v.frames, sampled.astype(np.float32)))
                frames += v.frames
        round_ += 1
    return clips, frames, names, twins


def percentile(values, p):
    return float(np.percentile(np.asarray(values) * 1000, p))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--queries", type=int, default=40)
    parser.add_argument("--anchor-queries", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--footing", choices=("heading", "local"), default="heading",
                        help="heading: joint rotations; local: the pose index's footing "
                             "read locally (the default of query phrase)")
    parser.add_argument("--keep", default=None,
                        help="build the index in this folder and keep it (default: a temporary one)")
    parser.add_argument("--reuse", default=None,
                        help="query an index kept by --keep instead of building one")
    parser.add_argument("--memory-of", default=None, help=argparse.SUPPRESS)   # the child run
    args = parser.parse_args()
    if args.memory_of:
        return memory_child(Path(args.memory_of), args.footing)
    rng = np.random.default_rng(args.seed)
    if args.reuse:
        folder = Path(args.reuse)
        index = PoseIndex.open(folder)
        twins = index.twins
        clips = [(e.name, e.fps, e.frames, index.clip_states(c)) for c, e in sorted(index.entries.items())]
        print(f"archive: {len(clips)} clips, {sum(c[2] for c in clips):,} frames, {index.ntotal:,} "
              f"indexed poses at 30 Hz, {index.factory} reused from {folder}")
    else:
        index, clips, twins, folder = build(args, rng)
    report_memory(folder, args.footing)
    measure(args, rng, index, clips, twins)


def build(args, rng):
    t = time.perf_counter()
    clips, frames, names, twins = build_archive(Path(args.cmu), args.frames, rng, args.footing)
    prepare = time.perf_counter() - t
    vectors = sum(c[3].shape[0] for c in clips)
    print(f"archive: {len(clips)} clips, {frames:,} frames ({frames / 120 / 3600:.2f} h at 120 fps), "
          f"{vectors:,} indexed poses at 30 Hz; prepared in {prepare:.1f} s")

    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bmsdb-bench-"))
    factory = choose_factory(vectors)
    t = time.perf_counter()
    index = PoseIndex(folder, factory, names, twins)
    if not index.trained:
        sample = np.concatenate([c[3] for c in clips])[rng.choice(vectors, min(vectors, 100_000),
                                                                   replace=False)]
        index.train(embed(sample, dtype=np.float32))
    index.add_clips((clip_id, name, states, fps, n)
                    for clip_id, (name, fps, n, states) in enumerate(clips, start=1))
    index.save()
    build = time.perf_counter() - t
    size = sum(f.stat().st_size for f in folder.iterdir())
    print(f"index: {factory}, built and saved in {build:.1f} s, {size / 1e6:.0f} MB on disk "
          f"(faiss {(folder / 'pose.faiss').stat().st_size / 1e6:.0f} MB)")

    return index, clips, twins, folder


def measure(args, rng, index, clips, twins):
    """Exact and approximate queries of 2-second phrases from random places of random
    clips, recall, and the anchor."""
    vectors = index.states.shape[0]
    queries = []
    while len(queries) < args.queries:
        clip_id = int(rng.integers(1, len(clips) + 1))
        entry = index.entries[clip_id]
        states = index.clip_states(clip_id)
        if states.shape[0] < 90:
            continue
        s = int(rng.integers(0, states.shape[0] - 61))
        queries.append((clip_id, states, s, bool(len(queries) % 2)))
    exact_t, approx_t, recalls = [], [], []
    for clip_id, states, s, reflected in queries:
        phrase = make_phrase(states, 30.0, s, s + 61, twins, reflected=reflected,
                             tempo=(0.75, 1.33), top=10, own_clip=clip_id,
                             footing=args.footing)
        phrase = _own_frames_in_source(phrase, index, clip_id, s)
        t = time.perf_counter()
        exact = search_phrase(phrase, index, exact=True)
        exact_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        approx = search_phrase(phrase, index, exact=False)
        approx_t.append(time.perf_counter() - t)
        if exact:
            got = sum(any(a.clip_id == e.clip_id and a.start < e.end and e.start < a.end
                          for a in approx) for e in exact)
            recalls.append(got / len(exact))
    print(f"phrase queries (2 s, tempo 0.75-1.33, half reflected), {len(queries)} each:")
    print(f"  exact:       p50 {percentile(exact_t, 50):7.1f} ms   p95 {percentile(exact_t, 95):7.1f} ms")
    print(f"  approximate: p50 {percentile(approx_t, 50):7.1f} ms   p95 {percentile(approx_t, 95):7.1f} ms"
          f"   (nprobe {index.nprobe})")
    print(f"  recall@10 of approximate against exact: {np.mean(recalls):.3f} over {len(recalls)} queries")

    anchor = stumpy_anchor(clips, queries[: args.anchor_queries], twins) if args.anchor_queries else None
    if anchor is not None:
        print(f"anchor stumpy.match (non-normalised, {clips[0][3].shape[1] * 10}-dim embedding "
              f"series of {vectors:,} samples): {anchor * 1000:.0f} ms per plain 1x query")
        print(f"  approximate p50 is {anchor / np.median(approx_t):.0f}x faster "
              f"(goal >= 20x); exact p50 {anchor / np.median(exact_t):.0f}x")


def report_memory(folder: Path, footing: str) -> None:
    """The index's resident memory in a fresh process: after it is opened as
    ``query phrase`` opens it, and after approximate queries (which read the
    states with the footing and fault in faiss's lists)."""
    import json
    import subprocess
    run = subprocess.run([sys.executable, __file__, "--memory-of", str(folder), "--footing", footing],
                         capture_output=True, text=True)
    if run.returncode != 0:
        print(f"memory: the child run failed: {run.stderr.strip().splitlines()[-1:]}")
        return
    m = json.loads(run.stdout.strip().splitlines()[-1])
    print(f"memory of the index in a fresh process (psutil; the interpreter and imports "
          f"{m['base_rss']:.0f} MB RSS): after open RSS {m['open_rss']:.0f} MB, USS "
          f"{m['open_uss']:.0f} MB; after {m['queries']} approximate queries RSS "
          f"{m['query_rss']:.0f} MB, USS {m['query_uss']:.0f} MB (goal < 3 GB)")


def memory_child(folder: Path, footing: str) -> None:
    import json
    import psutil
    me = psutil.Process()

    def mb():
        info = me.memory_full_info()
        return info.rss / 2**20, info.uss / 2**20
    base, _ = mb()
    index = PoseIndex.open(folder)
    open_rss, open_uss = mb()
    rng = np.random.default_rng(7)
    ids = sorted(index.entries)
    done = 0
    while done < 10:
        clip_id = ids[int(rng.integers(len(ids)))]
        states = index.clip_states(clip_id)
        if states.shape[0] < 90:
            continue
        s = int(rng.integers(0, states.shape[0] - 61))
        phrase = make_phrase(states, 30.0, s, s + 61, index.twins, reflected=bool(done % 2),
                             tempo=(0.75, 1.33), top=10, own_clip=clip_id, footing=footing)
        search_phrase(phrase, index, exact=False)
        done += 1
    query_rss, query_uss = mb()
    print(json.dumps({"base_rss": base, "open_rss": open_rss, "open_uss": open_uss,
                      "query_rss": query_rss, "query_uss": query_uss, "queries": done}))


def _own_frames_in_source(phrase, index, clip_id, s):
    from dataclasses import replace
    entry = index.entries[clip_id]
    idx = analysis_frames(entry.frames, entry.fps, 30.0)
    return replace(phrase, own_frames=(int(idx[s]), int(idx[min(s + 60, idx.size - 1)]) + 1))


def stumpy_anchor(clips, queries, twins):
    """stumpy.match of the query's embedding sequence against the whole archive's
    (clips concatenated), no z-normalisation: one plain, tempo-1 search per query."""
    try:
        import stumpy
    except ImportError:
        print("anchor: stumpy is not installed (pip install '.[bench]')")
        return None
    series = np.concatenate([embed(c[3]) for c in clips]).T.astype(np.float64)   # (d, n)
    times = []
    for clip_id, states, s, _ in queries:
        q = embed(states[s:s + 61]).T.astype(np.float64)
        t = time.perf_counter()
        stumpy.match(q, series, max_matches=10, normalize=False)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    main()
