"""Motif detection on real clips: each family found where it was planted,
negatives clean, the right roles under mirroring and time reversal."""
from __future__ import annotations

import sys

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import ParameterError
from bmsdb.motifs import (DESCRIPTOR_SIZE, MOTIFS, MotifParams, analyse_clip, detect_motifs,
                          segment)
from conftest import FIXTURES, ROOT, SHARED_CMU

sys.path.insert(0, str(ROOT / "bench"))
from motif_truth import jumping_jack_bouts, phrase_items  # noqa: E402


def iou(a, b):
    inter = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    return inter / (max(a[1], b[1]) - min(a[0], b[0]))


@pytest.fixture(scope="module")
def salsa():
    return bmsdb.read_clip(FIXTURES / "60_10.amc", meta=FIXTURES / "cmu-mocap-index.tsv")


@pytest.fixture(scope="module")
def planted(salsa):
    """Composed items from the salsa fixture, each with its exact truth."""
    items = phrase_items(salsa, "p", np.random.default_rng(0))
    assert len(items) >= 9, "the salsa fixture yields screened phrases"
    return {name.split("_")[-1]: (clip, truth) for name, clip, truth, _ in items}


def found_extents(result, motif):
    return [f.extent for f in result.findings if f.motif == motif]


@pytest.mark.parametrize("kind", ["mirror", "reverse", "mirrev", "repeat", "hold", "state", "rstate"])
def test_each_planted_family_is_found(planted, kind, tmp_path):
    clip, truth = planted[kind]
    # through the whole pipeline: write a real AMC, read it back
    path = tmp_path / "60_99.amc"
    clip.write_amc(path)
    clip = bmsdb.read_clip(path, asf=FIXTURES / "60.asf", fps=clip.fps)
    result = analyse_clip(clip)
    for t in truth:
        want = (min(t["start"], t["partner_start"] or t["start"]),
                max(t["end"], t["partner_end"] or t["end"]))
        assert any(iou(e, want) >= 0.5 for e in found_extents(result, t["motif"])), \
            (kind, t, [f.to_dict() for f in result.findings])
    # and nothing else: the truth is exact by construction
    assert {f.motif for f in result.findings} == {t["motif"] for t in truth}


@pytest.mark.parametrize("kind", ["single", "filler"])
def test_single_phrases_are_clean(planted, kind):
    clip, truth = planted[kind]
    assert truth == [] and analyse_clip(clip).findings == []


def test_walk_is_anti_phase_with_its_stride(walk):
    result = analyse_clip(walk)
    anti = [f for f in result.findings if f.motif == "anti_phase"]
    assert len(anti) == 1 and iou(anti[0].extent, (0, walk.frames)) > 0.8
    assert 1.0 < anti[0].period / walk.fps < 1.2        # 07_01: a stride of ~1.08 s
    assert {f.motif for f in result.findings} <= {"anti_phase", "path_repetition"}
    assert "symmetric" not in {f.motif for f in result.findings}


def test_mirror_keeps_every_finding(planted):
    """Z and Z* of the mirror equal those of the clip, so do the findings."""
    for kind in ("mirror", "mirrev", "rstate"):
        clip, _ = planted[kind]
        plain = [f.to_dict() for f in analyse_clip(clip).findings]
        mirrored = [f.to_dict() for f in analyse_clip(clip.mirrored()).findings]
        assert mirrored == plain


def test_time_reversal_reverses_intervals(planted, walk):
    for clip in (planted["mirror"][0], planted["reverse"][0], planted["state"][0], walk):
        n = clip.frames
        fwd = analyse_clip(clip).findings
        back = analyse_clip(clip.reversed()).findings
        assert sorted(f.motif for f in fwd) == sorted(f.motif for f in back)
        for f in fwd:
            lo, hi = f.extent
            match = [b for b in back if b.motif == f.motif and iou(b.extent, (n - hi, n - lo)) > 0.8]
            assert match, (f, back)


@pytest.mark.skipif(not (SHARED_CMU / "13_29.amc").exists(), reason="shared CMU folder is absent")
def test_exercise_take_segments_and_jumping_jacks():
    take = bmsdb.read_clip(SHARED_CMU / "13_29.amc")
    result = analyse_clip(take)
    assert 4 <= len(result.segments) <= 10
    starts = [a for a, _ in result.segments]
    assert starts[0] == 0 and result.segments[-1][1] == take.frames
    jacks = jumping_jack_bouts(take)[0]                        # about 0 .. 4.4 s
    assert any(abs(a - jacks[1]) < 0.6 * take.fps for a in starts[1:])
    assert not any(jacks[0] + take.fps < a < jacks[1] - take.fps for a in starts)
    sym = [f for f in result.findings if f.motif == "symmetric"]
    assert any(iou((f.start, f.end), jacks) > 0.7 for f in sym)
    assert result.segment_descriptors.shape == (len(result.segments), DESCRIPTOR_SIZE)


def test_json_shape(walk):
    doc = analyse_clip(walk).to_dict()
    assert set(doc) == {"clip", "fps", "frames", "segments", "motifs"}
    for m in doc["motifs"]:
        assert set(m) == {"motif", "start", "end", "score", "partner_start", "partner_end", "period"}
        assert m["motif"] in MOTIFS and 0 <= m["score"] <= 1 and 0 <= m["start"] < m["end"] <= walk.frames


def test_descriptors_are_fixed_length_and_tell_kinds_apart(planted, walk):
    a = analyse_clip(planted["mirror"][0]).clip_descriptor
    b = analyse_clip(planted["repeat"][0]).clip_descriptor
    w = analyse_clip(walk).clip_descriptor
    assert a.shape == b.shape == w.shape == (DESCRIPTOR_SIZE,) and a.dtype == np.float32
    reflected = MOTIFS.index("reflected_path_repetition")
    path = MOTIFS.index("path_repetition")
    assert a[2 * reflected] > 0.9 and a[2 * path] == 0
    assert b[2 * path] > 0.9 and b[2 * reflected] == 0


def test_bad_inputs():
    with pytest.raises(ParameterError):
        MotifParams(path_deg=-1)
    with pytest.raises(ParameterError):
        detect_motifs(np.zeros((3, 4)), np.zeros((3, 4)), np.zeros(3), 30)
    with pytest.raises(ParameterError):
        detect_motifs(np.zeros((4, 4)), np.zeros((4, 4)), np.zeros(3), 30)
    assert segment(np.zeros((10, 10)), 30) == [(0, 10)]


def test_the_vectorised_prechecks_equal_the_loops_they_replace():
    """The least angle of every off-diagonal, and of every anti-diagonal's pairs
    nearest the axis, as the per-diagonal loops took them (random and real)."""
    from bmsdb.motifs import _diagonal_minima, _near_axis_minima
    rng = np.random.default_rng(5)
    for n in (1, 2, 7, 70, 131):
        a = rng.random((n, n)) * 40
        a = np.minimum(a, a.T)
        lags = np.arange(0, n)
        assert np.array_equal(_diagonal_minima(a, lags, block=8),
                              [np.diagonal(a, lag).min() for lag in lags])
        for count in (1, 4, 19):
            near = _near_axis_minima(a, count)
            for k in range(2 * n - 1):
                i0 = max(0, k - (n - 1))
                m = (k + 1) // 2 - i0
                d = np.diagonal(a[:, ::-1], (n - 1) - k)[:m]
                expected = d[max(0, m - count):].min() if m > 0 else np.inf
                assert near[k] == expected, (n, count, k)


def test_the_compiled_runs_equal_smoothing_then_runs():
    """The compiled 3-frame runs give what numpy's moving average and run split
    give, on quantised codes with many values at the limit (ties must fall alike)."""
    from bmsdb.motifs import _runs, _smooth, _smoothed_runs
    rng = np.random.default_rng(11)
    for trial in range(3000):
        m, limit = int(rng.integers(1, 200)), float(rng.uniform(1, 20))
        spread = 30.0 if trial % 2 else 0.05
        x = np.round(rng.uniform(limit - spread, limit + spread, m) / 0.01) * 0.01
        assert _smoothed_runs(x, 3, limit) == _runs(_smooth(x, 3) < limit), trial
        view = np.vstack([x, x])[:, ::-1][0]            # a strided view, as np.diagonal gives
        assert _smoothed_runs(view, 3, limit) == _runs(_smooth(view, 3) < limit)
    assert _smoothed_runs(np.array([1.0, 9.0]), 5, 4.0) == _runs(_smooth(np.array([1.0, 9.0]), 5) < 4.0)


def _windowed_lag_profiles_numpy(angle, starts, window, max_lag):
    """The numpy form the compiled profiles replace (running sums by np.cumsum)."""
    starts = np.asarray(starts, dtype=np.intp)
    out = np.empty((starts.size, max_lag + 1))
    for lag in range(max_lag + 1):
        sums = np.concatenate([[0.0], np.cumsum(np.diagonal(angle, lag))])
        count = window - lag
        out[:, lag] = (sums[starts + count] - sums[starts]) / count
    return out


def test_the_compiled_lag_profiles_equal_the_numpy_form_bit_for_bit(fixtures_dir):
    from bmsdb.motifs import windowed_lag_profiles
    from bmsdb.spectra import clip_states, equivalent_angle, similarity
    rng = np.random.default_rng(3)
    clip = bmsdb.read_clip(fixtures_dir / "07_01.amc")
    s = clip_states(clip)
    real = equivalent_angle(1.0 - similarity(s.a[::4], metric="paper", weights=s.weights), "paper")
    for angle in (real, np.round(rng.uniform(0, 40, (90, 90)) / 0.01) * 0.01):
        n = angle.shape[0]
        for window in (15, 30, n):
            starts = list(range(0, n - window + 1, 7)) or [0]
            max_lag = int(window / 1.5)
            assert np.array_equal(windowed_lag_profiles(angle, starts, window, max_lag),
                                  _windowed_lag_profiles_numpy(angle, starts, window, max_lag))


def _diagonal_runs_numpy(angle, limit, min_len, lags):
    """The per-diagonal numpy walk the compiled path walk replaced (before neighbour
    suppression): np.diagonal, 3-frame moving average, runs, np.mean."""
    from bmsdb.motifs import _runs, _smooth
    found = []
    for lag in lags:
        d = np.diagonal(angle, lag)
        for a, b in _runs(_smooth(d, 3) < limit):
            if b - a >= min_len:
                found.append((lag, a, b, float(d[a:b].mean())))
    return found


def _anti_diagonal_runs_numpy(angle, limit, min_len, reach, ks):
    from bmsdb.motifs import _runs, _smooth
    n = angle.shape[0]
    found = []
    for k in ks:
        i0 = max(0, k - (n - 1))
        count = (k + 1) // 2 - i0
        if count < min_len:
            continue
        d = np.diagonal(angle[:, ::-1], (n - 1) - k)[:count]
        for a, b in _runs(_smooth(d, 3) < limit):
            gap = (k - (i0 + b - 1)) - (i0 + b - 1)
            if b - a >= min_len and gap <= 2 * reach:
                found.append((k, i0 + a, i0 + b, float(d[a:b].mean())))
    return found


def test_the_compiled_diagonal_walks_give_the_numpy_runs_and_means_bit_for_bit(fixtures_dir):
    """Every off- and anti-diagonal of a real Z and Z* and of quantised random
    matrices with values at the limit: the same runs, the same mean bits."""
    from bmsdb._motif_kernel import anti_diagonal_run_table, diagonal_run_table
    from bmsdb.motifs import _run_rows
    from bmsdb.spectra import anti_similarity, clip_states, equivalent_angle, similarity
    rng = np.random.default_rng(8)
    s = clip_states(bmsdb.read_clip(fixtures_dir / "07_01.amc"))
    real = equivalent_angle(1.0 - similarity(s.a[::4], metric="paper", weights=s.weights), "paper")
    mirrored = equivalent_angle(1.0 - anti_similarity(s.a[::4], twins=s.twins, metric="paper",
                                                      weights=s.weights), "paper")
    randoms = [np.round(rng.uniform(0, 12, (n, n)) / 0.01) * 0.01 for n in (1, 2, 9, 140)]
    rows = {"path": 0, "palindrome": 0}
    for angle in (real, mirrored, *randoms):
        n = angle.shape[0]
        for limit, min_len, reach in ((6.0, 4, 3), (12.0, 1, 0), (3.0, 15, 10)):
            lags = np.arange(0, n, dtype=np.int64)
            ks = np.arange(0, 2 * n - 1, dtype=np.int64)
            got = _run_rows(*diagonal_run_table(angle, lags, limit, min_len))
            assert got == _diagonal_runs_numpy(angle, limit, min_len, lags.tolist())
            rows["path"] += len(got)
            got = _run_rows(*anti_diagonal_run_table(angle, ks, limit, min_len, reach))
            assert got == _anti_diagonal_runs_numpy(angle, limit, min_len, reach, ks.tolist())
            rows["palindrome"] += len(got)
    assert min(rows.values()) > 50, rows      # the comparison saw many runs of each kind


def _state_spots_python(angle, limit, gap, radius):
    """The loop the compiled one replaced: candidates best first, each kept
    unless a kept one's square of ``radius`` covers it."""
    n = angle.shape[0]
    if n <= gap:
        return []
    i, j = np.nonzero(np.triu(angle < limit, gap))
    order = np.argsort(angle[i, j], kind="stable")
    kept, taken = [], np.zeros((n, n), bool)
    for k in order[:20000]:
        a, b = int(i[k]), int(j[k])
        if taken[a, b]:
            continue
        kept.append((a, b, float(angle[a, b])))
        taken[max(0, a - radius):a + radius + 1, max(0, b - radius):b + radius + 1] = True
    return kept


def test_the_compiled_state_spots_are_the_loops(fixtures_dir):
    """On a real Z and on quantised random matrices with many ties: the same spots
    in the same order, at radii that reach past the edges."""
    from bmsdb.motifs import state_spots
    from bmsdb.spectra import clip_states, equivalent_angle, similarity
    s = clip_states(bmsdb.read_clip(fixtures_dir / "07_01.amc"))
    real = equivalent_angle(1.0 - similarity(s.a[::4], metric="paper", weights=s.weights), "paper")
    rng = np.random.default_rng(4)
    found = 0
    for angle in (real, np.round(rng.uniform(0, 20, (120, 120)) / 0.5) * 0.5, np.zeros((3, 3))):
        for limit, gap, radius in ((8.0, 10, 4), (15.0, 1, 0), (25.0, 2, 40)):
            got = state_spots(angle, limit, gap, radius)
            assert got == _state_spots_python(angle, limit, gap, radius)
            found += len(got)
    assert found > 100
