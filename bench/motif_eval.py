"""Per-motif precision, recall and F1 on the labelled benchmark of motif_truth.py.

    .venv/bin/python bench/motif_eval.py [--bench bench/out/motif-bench] [--cmu ...] [-v]

Builds the benchmark first when its folder has no truth.json. Every item is read
back from its AMC file, so the whole pipeline runs (reader, kinematics, spectra,
motifs). A finding matches a truth entry of the same motif when their extents
(the interval with its partner) overlap with IoU >= 0.5; each truth entry
matches at most one finding. Goal (issue 5): macro-F1 >= 0.9, no motif below 0.8.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import bmsdb  # noqa: E402
from bmsdb.motifs import MOTIFS, analyse_clip  # noqa: E402

IOU = 0.5


def extent(d: dict) -> tuple[int, int]:
    lo, hi = d["start"], d["end"]
    if d.get("partner_start") is not None:
        lo, hi = min(lo, d["partner_start"]), max(hi, d["partner_end"])
    return lo, hi


def iou(a, b) -> float:
    inter = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    union = max(a[1], b[1]) - min(a[0], b[0])
    return inter / union if union else 0.0


def match(found: list[dict], truth: list[dict], unscored=()):
    """(true positives, false positives, false negatives) per motif for one item;
    motifs the item's truth leaves unscored count nothing."""
    tp, fp, fn = {}, {}, {}
    for motif in MOTIFS:
        if motif in unscored:
            tp[motif] = fp[motif] = fn[motif] = 0
            continue
        f = sorted((x for x in found if x["motif"] == motif), key=lambda x: -x["score"])
        t = [x for x in truth if x["motif"] == motif]
        used = set()
        hits = 0
        for x in f:
            best = max(((iou(extent(x), extent(y)), k) for k, y in enumerate(t) if k not in used),
                       default=(0.0, None))
            if best[0] >= IOU:
                used.add(best[1])
                hits += 1
        tp[motif], fp[motif], fn[motif] = hits, len(f) - hits, len(t) - hits
    return tp, fp, fn


def evaluate(bench: Path, verbose: bool = False):
    doc = json.loads((bench / "truth.json").read_text())
    totals = {m: [0, 0, 0] for m in MOTIFS}
    failures = []
    t0 = time.perf_counter()
    for item in doc["items"]:
        clip = bmsdb.read_clip(bench / f"{item['clip']}.amc", fps=item["fps"])
        found = [f.to_dict() for f in analyse_clip(clip).findings]
        tp, fp, fn = match(found, item["truth"], item.get("unscored", ()))
        for m in MOTIFS:
            totals[m][0] += tp[m]
            totals[m][1] += fp[m]
            totals[m][2] += fn[m]
            if fp[m] or fn[m]:
                failures.append((item["clip"], m, fp[m], fn[m], item["recipe"], found))
    seconds = time.perf_counter() - t0
    return totals, failures, seconds, len(doc["items"])


def report(totals, failures, seconds, n_items, verbose):
    print(f"{n_items} items, analysed in {seconds:.1f} s")
    print(f"{'motif':28s} {'TP':>4s} {'FP':>4s} {'FN':>4s} {'prec':>6s} {'recall':>6s} {'F1':>6s}")
    f1s = []
    for m in MOTIFS:
        tp, fp, fn = totals[m]
        prec = tp / (tp + fp) if tp + fp else 1.0
        rec = tp / (tp + fn) if tp + fn else 1.0
        f1 = 2 * prec * rec / (prec + rec) if prec + rec else 0.0
        f1s.append(f1)
        print(f"{m:28s} {tp:4d} {fp:4d} {fn:4d} {prec:6.3f} {rec:6.3f} {f1:6.3f}")
    macro = sum(f1s) / len(f1s)
    print(f"macro-F1 {macro:.3f} (goal >= 0.9), lowest {min(f1s):.3f} (goal >= 0.8)")
    if verbose:
        for clip, m, fp, fn, recipe, found in failures:
            print(f"  {clip}: {m} FP={fp} FN={fn}  [{recipe}]")
            for f in found:
                if f["motif"] == m:
                    print(f"      found {f}")
    return macro, min(f1s)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", default=str(ROOT / "bench" / "out" / "motif-bench"))
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args()
    bench = Path(args.bench)
    if not (bench / "truth.json").exists():
        from motif_truth import build
        build(Path(args.cmu), bench)
    report(*evaluate(bench, args.verbose), args.verbose)


if __name__ == "__main__":
    main()
