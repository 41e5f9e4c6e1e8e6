"""Natural repeats, on human-labelled exercise takes (CMU 13_29, 13_30, 13_31;
labels from ../shared/annotations/mocap6): phrase queries return the K best and
find the same exercise in the other takes; segmentation finds where the
exercise changes, and equals its slow reference."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.motifs import analysis_frames
from bmsdb.retrieval import phrase_query
from bmsdb.segmentation import segment
from bmsdb.spectra import equivalent_angle, similarity
from conftest import ROOT, SHARED_CMU
import naive_segmentation

MOCAP6 = Path(os.environ.get("BMSDB_SHARED_MOCAP6", ROOT.parent / "shared" / "annotations" / "mocap6"))
TAKES = ("13_29", "13_30", "13_31")
pytestmark = pytest.mark.skipif(
    not (MOCAP6 / "bouts.json").exists() or not all((SHARED_CMU / f"{t}.amc").exists() for t in TAKES),
    reason="the labelled exercise takes (shared/annotations/mocap6 and CMU 13_29-13_31) are absent")


def bouts():
    doc = json.loads((MOCAP6 / "bouts.json").read_text())
    return {s["name"]: s["bouts"] for s in doc["sequences"]}


def label_at(take_bouts, frame):
    return next((b["label"] for b in take_bouts if b["start"] <= frame < b["end"]), None)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    source = tmp_path_factory.mktemp("takes")
    shutil.copy(SHARED_CMU / "13.asf", source / "13.asf")
    for take in TAKES:
        shutil.copy(SHARED_CMU / f"{take}.amc", source / f"{take}.amc")
    with Archive.init(tmp_path_factory.mktemp("natural") / "archive") as a:
        report = a.ingest([source])
        assert report.ok and len(report.ingested) == 3
        yield a


def middle(bout, seconds=2.0, fps=120):
    centre = (bout["start"] + bout["end"]) // 2
    return centre - int(seconds * fps / 2), centre + int(seconds * fps / 2)


def test_every_long_bout_returns_ten_hits(archive):
    for take, take_bouts in bouts().items():
        for b in take_bouts:
            if b["end"] - b["start"] < 4 * 120:
                continue
            hits = phrase_query(archive, take, *middle(b), top=10)
            assert len(hits) == 10, (take, b)
            assert [h.distance for h in hits] == sorted(h.distance for h in hits)
            assert all(0 <= h.confidence <= 1 for h in hits)


@pytest.mark.parametrize("exercise", ["Jog", "JumpJack", "Squat", "KneeRaise"])
def test_an_exercise_finds_its_own_kind_first_in_the_other_takes(archive, exercise):
    labelled = bouts()
    queried = 0
    for take, take_bouts in labelled.items():
        for b in take_bouts:
            if b["label"] != exercise or b["end"] - b["start"] < 2.2 * 120:   # the 2 s fit
                continue
            hits = phrase_query(archive, take, *middle(b), top=40)
            other = [h for h in hits if h.clip != take]
            assert other, (take, b)
            first = other[0]
            assert label_at(labelled[first.clip], (first.start + first.end) // 2) == exercise, \
                (take, b, first)
            queried += 1
    assert queried >= 2


def test_phrase_queries_find_the_same_exercise(archive):
    """Issue 18's retrieval goal, read as bench/bench_natural.py reads it: the middle
    2 s of every bout it fits, precision@10 of same-exercise hits (missing hits
    count as misses), over the archive and over the other takes only. With the
    default reading (the footing read locally) 0.806 and 0.769 when written (as
    stored: 0.700 and 0.663; the sliding mean of Z, the best baseline, 0.656)."""
    labelled = bouts()
    p, across = [], []
    for take, take_bouts in labelled.items():
        for b in take_bouts:
            if b["end"] - b["start"] < 2.2 * 120:
                continue
            hits = phrase_query(archive, take, *middle(b), top=40)
            same = [label_at(labelled[h.clip], (h.start + h.end) // 2) == b["label"] for h in hits]
            p.append(sum(same[:10]) / 10)
            other = [s for s, h in zip(same, hits) if h.clip != take]
            across.append(sum(other[:10]) / 10)
    assert len(p) == 16
    assert np.mean(p) >= 0.79 and np.mean(across) >= 0.74, (np.mean(p), np.mean(across))


def take_spectrum(take):
    clip = bmsdb.read_clip(SHARED_CMU / f"{take}.amc")
    q, _ = clip.states()
    idx = analysis_frames(clip.frames, clip.fps, 30.0)
    rate = (idx.size - 1) / ((clip.frames - 1) / clip.fps)
    return equivalent_angle(1.0 - similarity(q[idx])), idx, rate


def test_segmentation_equals_its_slow_reference():
    z, _, rate = take_spectrum("13_30")
    assert segment(z, rate) == naive_segmentation.segment(z.tolist(), rate)


@pytest.fixture(scope="module")
def found_boundaries():
    """{take: (boundaries segmentation found, labelled ones)}, seconds, ends left out."""
    out = {}
    for take, take_bouts in bouts().items():
        z, idx, rate = take_spectrum(take)
        cuts = np.array([idx[a] / 120 for a, _ in segment(z, rate)[1:]])
        out[take] = cuts, [b["start"] / 120 for b in take_bouts[1:]]
    return out


def matched(cuts, truth, window):
    """Labelled boundaries with a found one within ``window`` s, each found one used once."""
    used, hits = set(), 0
    for t in truth:
        near = [k for k, c in enumerate(cuts) if abs(c - t) <= window and k not in used]
        if near:
            used.add(min(near, key=lambda k: abs(cuts[k] - t)))
            hits += 1
    return hits


def test_segmentation_finds_where_the_exercise_changes(found_boundaries):
    """Boundaries within 2 s of the labelled ones, near the ends too (13_30's
    jumping jacks end 1.8 s in); pooled over the three takes, F >= 0.85."""
    hits = labelled = found = 0
    for cuts, truth in found_boundaries.values():
        hits += matched(cuts, truth, 2)
        labelled += len(truth)
        found += cuts.size
    precision, recall = hits / found, hits / labelled
    assert 2 * precision * recall / (precision + recall) >= 0.85, (precision, recall)


def test_segmentation_places_boundaries_within_a_second(found_boundaries):
    """Issue 18's goal, read as bench/bench_natural.py reads it (mir_eval's boundary
    detection, ±1 s, F per take then averaged): >= 0.85 (0.889 when written: every
    boundary of 13_29 and 13_30 within 1 s, 13_31's bouts after standing and its
    1.8 s of twisting missed, nothing found that is not labelled)."""
    scores = []
    for cuts, truth in found_boundaries.values():
        hits = matched(cuts, truth, 1)
        p, r = hits / max(1, cuts.size), hits / len(truth)
        scores.append(2 * p * r / (p + r) if hits else 0.0)
    assert np.mean(scores) >= 0.85, scores
