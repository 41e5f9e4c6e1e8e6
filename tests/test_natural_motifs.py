"""Motifs on natural repeats (issue 18): on the human-labelled exercise takes
(CMU 13_29-13_31, labels in ../shared/annotations/mocap6) the alternating
exercises are anti-phase and the symmetric ones are not, read first by the slow
reference (tests/naive_motif_truth.py), then found by bmsdb.motifs."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import bmsdb
from bmsdb.kinematics import mirror_permutation
from bmsdb.motifs import MotifParams, analyse_clip, analysis_frames, detect_motifs
from bmsdb.spectra import bilateral_spectra, equivalent_angle, rapidity
from conftest import ROOT, SHARED_CMU
import naive_motif_truth

MOCAP6 = Path(os.environ.get("BMSDB_SHARED_MOCAP6", ROOT.parent / "shared" / "annotations" / "mocap6"))
TAKES = ("13_29", "13_30", "13_31")
pytestmark = pytest.mark.skipif(
    not (MOCAP6 / "bouts.json").exists() or not all((SHARED_CMU / f"{t}.amc").exists() for t in TAKES),
    reason="the labelled exercise takes (shared/annotations/mocap6 and CMU 13_29-13_31) are absent")

SCORED = {"path_repetition", "symmetric", "anti_phase"}
ALTERNATING = {"Jog", "KneeRaise", "Twist", "ToeTouchOneHand"}
SYMMETRIC = {"JumpJack", "Squat", "ArmCircle", "ToeTouchTwoHands"}


@pytest.fixture(scope="module")
def bouts():
    """Every labelled bout of at least 2.2 s: (take, label, start, end, clip)."""
    doc = json.loads((MOCAP6 / "bouts.json").read_text())
    out = []
    for seq in doc["sequences"]:
        clip = bmsdb.read_clip(SHARED_CMU / f"{seq['name']}.amc", fps=doc["fps"])
        out += [(seq["name"], b["label"], b["start"], b["end"], clip) for b in seq["bouts"]
                if b["end"] - b["start"] >= 2.2 * clip.fps]
    return out


@pytest.fixture(scope="module")
def readings(bouts):
    """Per bout: the reference's reading and what detect_motifs finds on the
    bout's own spectra (as bench/bench_natural.py scores them)."""
    out = {}
    for take, label, start, end, clip in bouts:
        z, zs = naive_motif_truth.bout_spectra(clip, start, end)
        truth = naive_motif_truth.bout_truth(z, zs)
        q, names = clip.states("paper")
        idx = analysis_frames(clip.frames, clip.fps, 30.0)
        idx = idx[(idx >= start) & (idx < end)]
        fz, fzs = bilateral_spectra(q[idx], twins=mirror_permutation(clip.skeleton, names))
        fz, fzs = equivalent_angle(1 - fz), equivalent_angle(1 - fzs)
        rate = (idx.size - 1) / ((idx[-1] - idx[0]) / clip.fps)
        found = detect_motifs(fz, fzs, rapidity(q[idx], rate, unit="deg/s"), rate, MotifParams())
        out[(take, start)] = (label, truth, {f.motif for f in found} & SCORED)
    return out


def test_the_reference_reads_alternation_and_symmetry_as_the_labels_say(readings):
    """The truth table, per bout: alternating exercises long enough to hold a
    cycle are anti-phase and not symmetric; symmetric ones the other way round."""
    for (take, start), (label, truth, _) in readings.items():
        shown = truth["motifs"]
        if label in SYMMETRIC:
            assert shown == {"symmetric", "path_repetition"}, (take, label, truth)
            assert truth["contrast"] < 0          # Z* no nearer than Z at T/2
        elif label in ALTERNATING and truth["cycle_s"] is not None:
            assert "anti_phase" in shown and "symmetric" not in shown, (take, label, truth)
            assert truth["contrast"] > 1.5
    counted = [v[0] for v in readings.values() if "anti_phase" in v[1]["motifs"]]
    assert {"Jog", "KneeRaise", "Twist", "ToeTouchOneHand"} <= set(counted)


def test_anti_phase_on_knee_raises_toe_touches_and_twists_not_on_jacks_or_squats(readings):
    found = {}
    for (take, start), (label, _, motifs) in readings.items():
        found.setdefault(label, []).append((take, "anti_phase" in motifs))
    assert dict(found["KneeRaise"])["13_29"] and dict(found["KneeRaise"])["13_30"]
    assert dict(found["ToeTouchOneHand"])["13_29"]
    assert all(dict(found["Twist"])[t] for t in ("13_29", "13_30"))
    assert all(dict(found["Jog"]).values())
    for label in ("JumpJack", "Squat", "ArmCircle"):
        assert found[label] and not any(anti for _, anti in found[label]), label


def test_detected_motifs_agree_with_the_reference_per_bout(readings):
    """Per-bout F1 of the three scored motifs (bench_natural's figure), no
    anti-phase the reference does not see, and no path repetition where a strong
    anti-phase explains it."""
    tp = fp = fn = 0
    for (take, start), (label, truth, motifs) in readings.items():
        shown = truth["motifs"]
        tp, fp, fn = tp + len(motifs & shown), fp + len(motifs - shown), fn + len(shown - motifs)
        assert "anti_phase" not in motifs - shown, (take, label)
        if "anti_phase" in motifs & shown and "path_repetition" not in shown:
            assert "path_repetition" not in motifs, (take, label)   # the band explains the path
    f1 = 2 * tp / (2 * tp + fp + fn)
    assert f1 >= 0.9, (tp, fp, fn)


def test_whole_takes_find_anti_phase_over_the_knee_raises_and_not_over_jacks(bouts):
    """analyse_clip on the whole take (windows spanning bout boundaries)."""
    clips = {take: clip for take, _, _, _, clip in bouts}
    results = {take: analyse_clip(clip) for take, clip in clips.items() if take in ("13_29", "13_30")}
    for take, label, start, end, _ in bouts:
        if take not in results:
            continue
        anti = [f for f in results[take].findings if f.motif == "anti_phase"]
        covered = np.zeros(end - start, bool)
        for f in anti:
            covered[max(0, f.start - start):max(0, min(end, f.end) - start)] = True
        if label == "KneeRaise":
            assert covered.mean() > 0.8, (take, label, covered.mean())
        if label in ("JumpJack", "Squat", "ArmCircle"):
            assert covered.mean() < 0.2, (take, label, covered.mean())
