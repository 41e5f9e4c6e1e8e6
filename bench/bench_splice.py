"""Splice points (plain and into the mirror) for every pair of the shared CMU
walking and dance clips, beside the brute-force double loop motion-graph
builders commonly write: for each frame pair (i, j), one numpy distance of the
two windows (tests/naive_splice.py, ``brute_force_splice_points``).

    .venv/bin/python bench/bench_splice.py [--cmu ../shared/mocap/cmu] [--brute all]

The brute force takes ~30 µs per frame pair, hours for all pairs, so by default
it runs on six pairs (walks, slow walks, two subjects, two dances, a dance
against itself) and its time for all pairs is extrapolated from its rate per frame
pair; on those six both must find the same transitions. ``--brute all`` runs it
on every pair. One core each (NUMBA_NUM_THREADS=1), float64 throughout.

Goal (issue 7): at least 50x faster than the brute force, the same transitions.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import bmsdb  # noqa: E402
from bmsdb.kinematics import mirror_permutation  # noqa: E402
from bmsdb.splice import (DEFAULT_MIN_JUMP_S, DEFAULT_MIN_SEPARATION_S,  # noqa: E402
                          DEFAULT_THRESHOLD_DEG, DEFAULT_WINDOW_S, find_splice_points, frames_of)
from naive_splice import brute_force_splice_points  # noqa: E402

WALKS = ("02_01", "02_02", "05_01", "07_01", "07_02", "07_04", "07_05")
DANCES = ("05_02", "05_03", "05_06", "05_10", "05_11", "18_15", "55_02", "55_12", "55_25",
          "55_27", "60_01", "60_10", "61_01", "61_10", "131_04")
BRUTE_PAIRS = (("07_01", "07_02"), ("02_01", "02_02"), ("07_04", "07_05"), ("02_01", "07_01"),
               ("05_03", "05_11"), ("131_04", "131_04"))


def search_options(a, b, fps):
    """Exactly what clip_splice_points would use for this pair."""
    same = a == b
    return dict(half_window=frames_of(DEFAULT_WINDOW_S, fps, "window") // 2,
                threshold_deg=DEFAULT_THRESHOLD_DEG,
                min_separation=max(1, frames_of(DEFAULT_MIN_SEPARATION_S, fps, "separation")),
                exclude_within=frames_of(DEFAULT_MIN_JUMP_S, fps, "jump") if same else 0,
                mirrored=True)


def cells(na, nb, w):
    """Frame pairs whose windows fit, per side (plain and mirrored: twice)."""
    return 2 * max(0, na - 2 * w) * max(0, nb - 2 * w)


def rows_of(points):
    return list(zip(points.from_frames.tolist(), points.to_frames.tolist(),
                    points.mirrored.tolist(), [round(d, 6) for d in points.distance_deg.tolist()]))


def same_transitions(ours, theirs) -> bool:
    key = lambda r: (round(r[3], 6), r[2], r[0], r[1])  # noqa: E731 (exact ties may swap)
    ours, theirs = sorted(ours, key=key), sorted(theirs, key=key)
    return [r[:3] for r in ours] == [r[:3] for r in theirs] and all(
        abs(x[3] - y[3]) < 1e-5 for x, y in zip(ours, theirs))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--brute", choices=("subset", "all"), default="subset")
    args = parser.parse_args()
    cmu = Path(args.cmu)
    meta = cmu / "cmu-mocap-index.tsv"
    names = [n for n in WALKS + DANCES if (cmu / f"{n}.amc").exists()]
    clips = {n: bmsdb.read_clip(cmu / f"{n}.amc", meta=meta) for n in names}
    states = {}
    for n, c in clips.items():
        q, joints = c.states()
        states[n] = (q, joints, mirror_permutation(c.skeleton, joints))
    pairs = [(a, b) for k, a in enumerate(names) for b in names[k:]
             if clips[a].fps == clips[b].fps]
    total_cells = sum(cells(clips[a].frames, clips[b].frames,
                            search_options(a, b, clips[a].fps)["half_window"]) for a, b in pairs)
    print(f"{len(names)} clips ({sum(c.frames for c in clips.values())} frames), {len(pairs)} "
          f"pairs of one frame rate (each with itself too), {total_cells / 1e6:.1f} M frame "
          f"pairs (plain + mirrored)")
    find_splice_points(states[names[0]][0][:60], states[names[0]][0][:60], twins=states[names[0]][2],
                       **search_options("x", "y", 120.0))  # compile / load the kernels

    ours, ours_time, found = {}, 0.0, [0, 0]
    for a, b in pairs:
        qa, _, twins = states[a]
        t = time.perf_counter()
        points = find_splice_points(qa, states[b][0], twins=twins,
                                    **search_options(a, b, clips[a].fps))
        ours_time += time.perf_counter() - t
        ours[a, b] = rows_of(points)
        found[0] += int((~points.mirrored).sum())
        found[1] += int(points.mirrored.sum())
    print(f"bmsdb.splice: {ours_time:.2f} s for all pairs "
          f"({ours_time / total_cells * 1e9:.0f} ns per frame pair), "
          f"{found[0]} transitions, {found[1]} into mirrors")

    brute_pairs = pairs if args.brute == "all" else [p for p in BRUTE_PAIRS if p in ours]
    if len(brute_pairs) < (len(pairs) if args.brute == "all" else len(BRUTE_PAIRS)):
        print(f"  (only {len(brute_pairs)} of the brute-force pairs are in {cmu})")
    brute_time = brute_cells = our_subset_time = 0.0
    agree = 0
    for a, b in brute_pairs:
        qa, joints, twins = states[a]
        options = search_options(a, b, clips[a].fps)
        t = time.perf_counter()
        theirs = brute_force_splice_points(qa, states[b][0], joints, **options)
        brute_time += time.perf_counter() - t
        t = time.perf_counter()
        find_splice_points(qa, states[b][0], twins=twins, **options)
        our_subset_time += time.perf_counter() - t
        brute_cells += cells(clips[a].frames, clips[b].frames, options["half_window"])
        ok = same_transitions(ours[a, b], theirs)
        agree += ok
        print(f"  brute force {a} x {b}: {len(theirs)} transitions, "
              f"{'the same' if ok else 'DIFFERENT'}")
    rate = brute_time / brute_cells
    print(f"brute force: {brute_time:.1f} s on {len(brute_pairs)} pairs "
          f"({brute_cells / 1e6:.2f} M frame pairs, {rate * 1e6:.1f} µs each); "
          f"bmsdb.splice on the same pairs {our_subset_time:.3f} s: "
          f"{brute_time / our_subset_time:.0f}x")
    estimate = rate * total_cells
    kind = "measured" if args.brute == "all" else "extrapolated at its rate per frame pair"
    print(f"all pairs: brute force {estimate:.0f} s ({estimate / 3600:.1f} h, {kind}), "
          f"bmsdb.splice {ours_time:.1f} s: {estimate / ours_time:.0f}x; "
          f"same transitions on {agree}/{len(brute_pairs)} pairs")
    return 0 if agree == len(brute_pairs) else 1


if __name__ == "__main__":
    sys.exit(main())
