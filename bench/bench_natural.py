"""Natural repeats: phrase queries, segmentation and motifs on human-labelled takes.

    .venv/bin/python bench/bench_natural.py [../shared/annotations/mocap6] [--cmu ...]
        [--only retrieval|segmentation|motifs ...]

The takes are CMU 13_29, 13_30, 13_31 (twelve exercises labelled per 0.1 s by
people; bouts.json). Reports, in one run:

* precision@10 of same-exercise hits for the middle 2 s of every labelled bout
  (whose middle 2 s fits in it) against an archive of the three takes, missing
  hits counted as misses, and the same over hits in the other takes only; for
  each matching variant of bmsdb.query and, beside them, the baselines: a
  sliding mean of Z over the query window, stumpy.match (z-normalised and not)
  on the embedded series, and subsequence DTW from dtaidistance; with latency;
* boundary precision, recall and F at ±1 s and ±2 s (mir_eval.segment.detection)
  of bmsdb.segmentation, beside the old single-scale segmentation of the motifs;
* per bout, the motifs detect_motifs reports against those its spectrum shows,
  read by the slow reference tests/naive_motif_truth.py (lag profiles of Z and
  Z* written out cell by cell: a cycle T, Z*'s band at T/2 against Z there).

Goals (issue 18): motif F1 >= 0.85; boundary F@1s >= 0.85; precision@10 >= 0.8
and >= 0.7 across takes, ahead of every baseline.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import bmsdb  # noqa: E402
from bmsdb.index import PoseIndex  # noqa: E402
from bmsdb.kinematics import mirror_permutation  # noqa: E402
from bmsdb.motifs import MOTIFS, MotifParams, analysis_frames, detect_motifs  # noqa: E402
from bmsdb.poses import POSE_SLOTS, SLOT_TWINS, direction_states  # noqa: E402
from bmsdb.query import DEFAULT_FOOTING, NATURAL_SPACING, make_phrase, search_phrase  # noqa: E402
from bmsdb.segmentation import segment  # noqa: E402
from bmsdb.spectra import bilateral_spectra, equivalent_angle, rapidity  # noqa: E402
from bmsdb.spectra.metrics import embed  # noqa: E402
import naive_motif_truth  # noqa: E402  (the slow reference of what a bout's spectrum shows)

RATE = 30.0
TOP = 10
PHRASE_S = 2.0


# ---- the labelled takes ----------------------------------------------------------------
def load_takes(mocap6: Path, cmu: Path):
    doc = json.loads((mocap6 / "bouts.json").read_text())
    takes = []
    for seq in doc["sequences"]:
        clip = bmsdb.read_clip(cmu / f"{seq['name']}.amc", fps=doc["fps"])
        q, names = clip.states()
        idx = analysis_frames(clip.frames, clip.fps, RATE)
        takes.append({"name": seq["name"], "clip": clip, "states": q, "idx": idx,
                      "poses": direction_states(clip), "bouts": seq["bouts"], "names": names})
    return takes


def label_at(take, frame):
    return next((b["label"] for b in take["bouts"] if b["start"] <= frame < b["end"]), None)


def queries_of(takes):
    """(take index, bout, source start, source end): the middle 2 s of each bout it fits."""
    out = []
    for k, t in enumerate(takes):
        fps = t["clip"].fps
        for b in t["bouts"]:
            if b["end"] - b["start"] < (PHRASE_S + 0.2) * fps:
                continue
            centre = (b["start"] + b["end"]) // 2
            half = int(PHRASE_S * fps / 2)
            out.append((k, b, centre - half, centre + half))
    return out


# ---- retrieval -------------------------------------------------------------------------
def precision(hits, takes, query, across):
    """hits: [(take index, source start, source end)] best first."""
    k, bout, _, _ = query
    if across:
        hits = [h for h in hits if h[0] != k]
    good = sum(label_at(takes[t], (s + e) // 2) == bout["label"] for t, s, e in hits[:TOP])
    return good / TOP


def spaced(candidates, query, takes, length, spacing=NATURAL_SPACING, top=4 * TOP):
    """Baselines' matches -> hits as bmsdb keeps them: best first, starts at least
    spacing·length apart in a take, the query's own place left out.
    candidates: [(distance, take index, source start, source end)]."""
    k, _, qs, qe = query
    kept = []
    for d, t, s, e in sorted(candidates):
        if t == k and s < qe and qs < e:
            continue
        if any(t == u and abs(s - a) < spacing * length for u, a, _ in kept):
            continue
        kept.append((t, s, e))
        if len(kept) == top:
            break
    return kept


def bmsdb_method(index, takes, key="states", **options):
    def run(query):
        k, _, s, e = query
        t = takes[k]
        phrase = make_phrase(t[key], t["clip"].fps, s, e, index.twins, top=4 * TOP,
                             own_clip=k + 1, **options)
        return [(h.clip_id - 1, h.start, h.end) for h in search_phrase(phrase, index, exact=True)]
    return run


def series_of(takes):
    """The archive as one embedded series at the analysis rate, with where each row is."""
    rows = [(k, int(i)) for k, t in enumerate(takes) for i in t["idx"]]
    series = np.concatenate([embed(t["states"][t["idx"]]) for t in takes])
    return series, rows


def query_series(takes, query):
    k, _, s, e = query
    t = takes[k]
    frames = s + np.rint(np.arange(int(PHRASE_S * RATE) + 1) * t["clip"].fps / RATE).astype(int)
    return embed(t["states"][np.minimum(frames, e - 1)])


def _to_hits(starts, dists, m, rows, query, takes):
    cands = []
    for a, d in zip(starts, dists):
        b = a + m - 1
        if b >= len(rows) or rows[a][0] != rows[b][0]:
            continue   # runs across two takes
        cands.append((float(d), rows[a][0], rows[a][1], rows[b][1] + 1))
    return spaced(cands, query, takes, PHRASE_S * takes[query[0]]["clip"].fps)


def sliding_mean_of_z(takes):
    """Mean of the paper Z between the query's samples and the frames of a window
    sliding over the archive, tempo 1: the plainest reading of the cross-spectrum."""
    states = np.concatenate([t["states"][t["idx"]] for t in takes]).astype(np.float64)
    _, rows = series_of(takes)

    def run(query):
        k, _, s, e = query
        t = takes[k]
        frames = s + np.rint(np.arange(int(PHRASE_S * RATE) + 1) * t["clip"].fps / RATE).astype(int)
        q = t["states"][np.minimum(frames, e - 1)].astype(np.float64)
        z = np.abs(np.einsum("mjc,gjc->mgj", q, states)).mean(axis=2)     # (M, G)
        m = q.shape[0]
        profile = np.array([np.mean(z[np.arange(m), g + np.arange(m)]) for g in range(len(rows) - m + 1)])
        return _to_hits(np.arange(profile.size), 1 - profile, m, rows, query, takes)
    return run


def stumpy_method(takes, normalize):
    import stumpy
    series, rows = series_of(takes)

    def run(query):
        q = query_series(takes, query)
        found = stumpy.match(q.T.astype(np.float64), series.T.astype(np.float64),
                             max_matches=200, normalize=normalize)
        return _to_hits(found[:, 1].astype(int), found[:, 0], q.shape[0], rows, query, takes)
    return run


def dtw_method(takes):
    from dtaidistance.subsequence.dtw import subsequence_alignment
    series, rows = series_of(takes)

    def run(query):
        q = query_series(takes, query)
        matches = subsequence_alignment(q, series, use_c=True).kbest_matches(k=200, overlap=0)
        cands = []
        for mt in matches:
            a, b = int(mt.segment[0]), int(mt.segment[1])
            if rows[a][0] == rows[b][0]:
                cands.append((float(mt.value), rows[a][0], rows[a][1], rows[b][1] + 1))
        return spaced(cands, query, takes, PHRASE_S * takes[query[0]]["clip"].fps)
    return run


def build_index(takes, key="states"):
    """A pose index of the takes: joint rotations (``states``, the paper's joints)
    or the footing the archive indexes (``poses``, bmsdb.poses; the query reads it
    locally or as stored, its ``footing``)."""
    if key == "poses":
        names, twins = POSE_SLOTS, SLOT_TWINS
    else:
        names = takes[0]["names"]
        twins = mirror_permutation(takes[0]["clip"].skeleton, names)
    index = PoseIndex(Path(tempfile.mkdtemp(prefix="bmsdb-natural-")), "Flat", names, twins)
    for k, t in enumerate(takes, start=1):
        index.add_clip(k, t["name"], t[key][t["idx"]].astype(np.float32), t["clip"].fps,
                       t["clip"].frames)
    return index


def retrieval(takes):
    index = build_index(takes)
    footing = build_index(takes, "poses")
    queries = queries_of(takes)
    methods = {
        "bmsdb default: footing read locally, paths 0.8-1.25, 1/4": bmsdb_method(
            footing, takes, "poses", tempo=(0.8, 1.25), max_deg=None, spacing=NATURAL_SPACING,
            footing=DEFAULT_FOOTING),
        "bmsdb band, footing read locally": bmsdb_method(
            footing, takes, "poses", tempo=(0.8, 1.25), max_deg=None, spacing=NATURAL_SPACING,
            variant="band", footing=DEFAULT_FOOTING),
        "bmsdb before: footing as stored (heading frame)": bmsdb_method(
            footing, takes, "poses", tempo=(0.8, 1.25), max_deg=None, spacing=NATURAL_SPACING,
            footing="heading"),
        "bmsdb band, footing as stored": bmsdb_method(
            footing, takes, "poses", tempo=(0.8, 1.25), max_deg=None, spacing=NATURAL_SPACING,
            variant="band", footing="heading"),
        "bmsdb paths 0.8-1.25, spaced 1/4, joint rotations": bmsdb_method(
            index, takes, tempo=(0.8, 1.25), max_deg=None, spacing=NATURAL_SPACING),
        "bmsdb band 0.8-1.25, spaced 1/4": bmsdb_method(index, takes, tempo=(0.8, 1.25), max_deg=None,
                                                        spacing=NATURAL_SPACING, variant="band"),
        "bmsdb paths 1x, spaced 1/4": bmsdb_method(index, takes, tempo=(1, 1), max_deg=None,
                                                   spacing=NATURAL_SPACING),
        "bmsdb paths 0.8-1.25, no overlap": bmsdb_method(index, takes, tempo=(0.8, 1.25), max_deg=None),
        "bmsdb as before (1x, max 20 deg, no overlap)": bmsdb_method(index, takes, tempo=(1, 1),
                                                                      max_deg=20.0),
        "baseline: sliding mean of Z, spaced 1/4": sliding_mean_of_z(takes),
        "baseline: stumpy.match z-normalised": stumpy_method(takes, True),
        "baseline: stumpy.match not normalised": stumpy_method(takes, False),
        "baseline: dtaidistance subsequence DTW": dtw_method(takes),
    }
    print(f"phrase queries: the middle {PHRASE_S:g} s of {len(queries)} labelled bouts, "
          f"against the three takes ({sum(t['idx'].size for t in takes)} poses at {RATE:g} Hz)")
    print(f"  {'method':58s} {'P@10':>6s} {'across':>7s} {'hits':>5s} {'p50 ms':>8s}")
    for name, run in methods.items():
        p, pa, n, times = [], [], [], []
        try:
            run(queries[0])  # warm up (numba, faiss)
        except ImportError as exc:
            print(f"  {name:48s} not installed ({exc.name}); pip install '.[bench]'")
            continue
        for q in queries:
            t0 = time.perf_counter()
            hits = run(q)
            times.append(time.perf_counter() - t0)
            p.append(precision(hits, takes, q, False))
            pa.append(precision(hits, takes, q, True))
            n.append(min(TOP, len(hits)))
        print(f"  {name:58s} {np.mean(p):6.3f} {np.mean(pa):7.3f} {np.mean(n):5.1f} "
              f"{np.median(times) * 1000:8.1f}")


# ---- segmentation ----------------------------------------------------------------------
def spectra_of(take, lo=0, hi=None):
    idx = take["idx"]
    idx = idx[(idx >= lo) & (idx < (hi if hi is not None else take["clip"].frames))]
    twins = mirror_permutation(take["clip"].skeleton, take["names"])
    z, zs = bilateral_spectra(take["states"][idx], twins=twins)
    return equivalent_angle(1 - z), equivalent_angle(1 - zs), idx


def old_segment(z_deg, fps, kernel_s=6.0, min_segment_s=3.0, floor=0.5):
    """The single-scale segmentation bmsdb had before (for comparison)."""
    n = z_deg.shape[0]
    step = max(1, int(round(fps / 10)))
    m = -(-n // step)
    sim = np.pad(1 - np.clip(z_deg, 0, 90) / 90, ((0, m * step - n),) * 2, mode="edge")
    sim = sim.reshape(m, step, m, step).mean(axis=(1, 3))
    half = max(2, int(round(kernel_s / 2 * fps / step)))
    x = np.arange(-half, half) + 0.5
    taper = np.exp(-0.5 * (x / (0.5 * half)) ** 2)
    ker = np.outer(np.sign(x), np.sign(x)) * np.outer(taper, taper)
    ker /= np.abs(ker).sum()
    padded = np.pad(sim, half, mode="reflect")
    curve = np.clip([float((padded[t:t + 2 * half, t:t + 2 * half] * ker).sum()) for t in range(m)], 0, None)
    curve = curve / curve.max()
    gap = int(min_segment_s * fps / step)
    peaks = [t for t in range(1, m - 1) if curve[t] >= floor and curve[t] > curve[t - 1]
             and curve[t] >= curve[t + 1]]
    cuts = []
    for t in sorted(peaks, key=lambda t: -curve[t]):
        if gap <= t <= m - gap and all(abs(t - c) >= gap for c in cuts):
            cuts.append(t)
    return [(0, 0)] + [(min(n - 1, c * step), 0) for c in sorted(cuts)]


def segmentation(takes):
    import mir_eval
    print("segmentation: boundaries against the labels (mir_eval.segment.detection, P/R/F)")
    for name, fn in (("bmsdb.segmentation (phase-free, multi-scale)", segment),
                     ("before: single scale, floor at half the maximum", old_segment)):
        scores = {1: [], 2: []}
        t0 = time.perf_counter()
        for take in takes:
            z, _, idx = spectra_of(take)
            rate = (idx.size - 1) / ((idx[-1] - idx[0]) / take["clip"].fps)
            est = np.array([idx[a] / take["clip"].fps for a, _ in fn(z, rate)[1:]])
            ref = np.array([b["start"] / take["clip"].fps for b in take["bouts"][1:]])
            dur = take["clip"].frames / take["clip"].fps
            ref_iv = np.c_[np.r_[0, ref], np.r_[ref, dur]]
            est_iv = np.c_[np.r_[0, est], np.r_[est, dur]]
            for w in scores:
                scores[w].append(mir_eval.segment.detection(ref_iv, est_iv, window=w, trim=True))
        took = time.perf_counter() - t0
        line = "  ".join(f"±{w} s P {np.mean([s[0] for s in v]):.3f} R {np.mean([s[1] for s in v]):.3f} "
                         f"F {np.mean([s[2] for s in v]):.3f}" for w, v in scores.items())
        print(f"  {name:48s} {line}   ({took * 1000:.0f} ms for the three takes)")


# ---- motifs per bout -------------------------------------------------------------------
def motifs_per_bout(takes):
    p = MotifParams()
    kinds = ("path_repetition", "symmetric", "anti_phase")
    tp = fp = fn = 0
    rows = []
    for take in takes:
        twins = mirror_permutation(take["clip"].skeleton, take["names"])
        for b in take["bouts"]:
            if b["end"] - b["start"] < 2.2 * take["clip"].fps:
                continue
            z, zs, idx = spectra_of(take, b["start"], b["end"])
            rate = RATE
            rap = rapidity(take["states"][idx], rate, unit="deg/s")
            found = {f.motif for f in detect_motifs(z, zs, rap, rate, p)} & set(kinds)
            shown = naive_motif_truth.bout_truth(z, zs, rate)["motifs"]
            tp += len(found & shown)
            fp += len(found - shown)
            fn += len(shown - found)
            rows.append((take["name"], b["label"], sorted(shown), sorted(found)))
    print("motifs per labelled bout (path repetition, symmetric, anti-phase): found by detect_motifs"
          " against shown by the spectrum (the slow reference tests/naive_motif_truth.py)")
    for name, label, shown, found in rows:
        mark = "" if shown == found else "   <- differs"
        print(f"  {name} {label:17s} shown {', '.join(shown) or '-':45s} found {', '.join(found) or '-'}{mark}")
    precision_ = tp / max(1, tp + fp)
    recall = tp / max(1, tp + fn)
    print(f"  precision {precision_:.3f} recall {recall:.3f} F1 "
          f"{2 * precision_ * recall / max(1e-9, precision_ + recall):.3f} over {len(rows)} bouts")
    del twins


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mocap6", nargs="?", default=str(ROOT.parent / "shared" / "annotations" / "mocap6"))
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parts = {"retrieval": retrieval, "segmentation": segmentation, "motifs": motifs_per_bout}
    parser.add_argument("--only", choices=sorted(parts), action="append",
                        help="run only this part (repeatable); all three by default")
    args = parser.parse_args()
    takes = load_takes(Path(args.mocap6), Path(args.cmu))
    for name, run in parts.items():
        if not args.only or name in args.only:
            run(takes)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    main()
