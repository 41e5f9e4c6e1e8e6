"""Splice points on real CMU walks: against brute-force double loops, at the
right gait phase (and half a stride off into the mirror), distances that a
direct recomputation confirms, bad input, and ``bmsdb splice``."""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import ParameterError, SkeletonError
from bmsdb.kinematics import mirror_permutation
from bmsdb.rotations import heading_angle
from bmsdb.spectra.gait import gait_cycle
from bmsdb.splice import (DEFAULT_WINDOW_S, clip_splice_points, diagonal_window_mean,
                          find_splice_points, local_minima, separated)
from conftest import FIXTURES, SHARED_CMU
from naive_spectra import body_distance, mirror_frame
from naive_splice import brute_force_splice_points, naive_splice_points


def run(*args):
    return subprocess.run([sys.executable, "-m", "bmsdb_cli", *map(str, args)],
                          capture_output=True, text=True)


def as_rows(points):
    return list(zip(points.from_frames.tolist(), points.to_frames.tolist(),
                    points.mirrored.tolist(), points.distance_deg.tolist()))


def assert_same(found, reference, tol_deg=1e-7):
    """The same transitions in the same order, up to the order of exact ties (a
    clip against itself has W symmetric: (i, j) and (j, i) tie in the loops, and
    differ by rounding, ~1e-16, in the library)."""
    def key(r):
        return (round(r[3], 9), r[2], r[0], r[1])
    found, reference = sorted(found, key=key), sorted(reference, key=key)
    assert [r[:3] for r in found] == [r[:3] for r in reference]
    for (_, _, _, d), (_, _, _, e) in zip(found, reference):
        assert abs(d - e) < tol_deg


@pytest.fixture(scope="module")
def walk_states(walk):
    q, names = walk.states()
    return q, names, mirror_permutation(walk.skeleton, names)


# ---- the pieces ------------------------------------------------------------------

def test_diagonal_window_mean_is_the_mean_over_each_diagonal_window():
    d = np.random.default_rng(3).random((90, 150))  # > 64 rows: the running sums restart
    w = 4
    out = diagonal_window_mean(d, w)
    for i in range(d.shape[0]):
        for j in range(d.shape[1]):
            if w <= i < d.shape[0] - w and w <= j < d.shape[1] - w:
                assert abs(out[i, j] - np.mean([d[i + k, j + k] for k in range(-w, w + 1)])) < 1e-12
            else:
                assert np.isnan(out[i, j])
    assert np.all(np.isnan(diagonal_window_mean(d[:5], 3)))  # no room for the window


def test_local_minima_and_separation_follow_their_rules():
    v = np.full((7, 7), 5.0)
    v[2, 2], v[2, 3], v[5, 5], v[0, 3] = 1.0, 1.5, 2.0, 0.0  # (0, 3) is on the edge
    rows, cols = local_minima(v, threshold=3.0)
    assert list(zip(rows.tolist(), cols.tolist())) == [(2, 2), (5, 5)]
    assert list(zip(*local_minima(v, threshold=1.5))) == [(2, 2)]
    assert local_minima(v, threshold=3.0, exclude_within=1)[0].size == 0  # both on i = j
    keep = separated([2, 3, 9], [2, 3, 9], [1.0, 0.5, 2.0], min_separation=2)
    assert keep.tolist() == [1, 2]  # (2, 2) is within 2 frames of the lower (3, 3)
    assert separated([2, 3, 9], [2, 3, 9], [1.0, 0.5, 2.0], 2, top=1).tolist() == [1]


# ---- against brute force -------------------------------------------------------------

@pytest.mark.parametrize("band", [7, 256])
def test_matches_plain_python_loops_over_every_frame_pair(shared_cmu, walk_states, band):
    other = bmsdb.read_clip(shared_cmu / "07_02.amc")
    qa, names, twins = walk_states
    a, b = qa[:100], other.states()[0][150:260]
    options = dict(half_window=5, threshold_deg=18.0, min_separation=8, mirrored=True)
    found = as_rows(find_splice_points(a, b, twins=twins, band=band, **options))
    reference = naive_splice_points(a, b, names, **options)
    assert len(reference) >= 5 and any(r[2] for r in reference) and not all(r[2] for r in reference)
    assert_same(found, reference)


def test_a_clip_against_itself_skips_the_identity_axis_like_the_loops(walk_states):
    q, names, twins = walk_states
    part = q[::2]  # at 60 fps: more than two strides in few frames
    options = dict(half_window=3, threshold_deg=14.0, min_separation=6, exclude_within=15,
                   mirrored=True, top=12)
    found = as_rows(find_splice_points(part, part, twins=twins, band=33, **options))
    reference = naive_splice_points(part, part, names, **options)
    assert len(reference) == 12 and any(not r[2] for r in reference)
    assert all(abs(i - j) >= 15 for i, j, m, _ in found if not m)
    assert_same(found, reference)


def test_matches_the_numpy_double_loop_with_the_default_window(walk, walk_states):
    q, names, twins = walk_states
    a, b = q[:150], q[110:260]  # b is the walk shifted by 110 frames
    half = round(DEFAULT_WINDOW_S * walk.fps) // 2
    options = dict(half_window=half, threshold_deg=15.0, min_separation=24, mirrored=True)
    found = as_rows(find_splice_points(a, b, twins=twins, **options))
    reference = brute_force_splice_points(a, b, names, **options)
    assert len(reference) >= 3
    assert_same(found, reference)


# ---- gait phase ------------------------------------------------------------------------

def foot_phase(clip) -> np.ndarray:
    """Gait phase in turns, from the feet alone: the left foot's lead over the right
    along the walking direction, as the angle of (lead, −its rate)."""
    p = clip.positions
    k = clip.skeleton.index
    h = heading_angle(clip.quaternions[:, 0])
    forward = np.stack([np.sin(h), np.zeros_like(h), np.cos(h)], axis=1)
    lead = np.einsum("nc,nc->n", p[:, k["lfoot"]] - p[:, k["rfoot"]], forward)
    lead -= lead.mean()
    rate = np.gradient(lead)
    return np.arctan2(-rate / rate.std(), lead / lead.std()) / (2 * np.pi)


def turns_apart(x) -> float:
    return float((x + 0.5) % 1.0 - 0.5)


def test_walk_into_walk_at_the_same_phase_and_into_the_mirror_half_a_stride_off(shared_cmu):
    a = bmsdb.read_clip(shared_cmu / "07_01.amc")
    b = bmsdb.read_clip(shared_cmu / "07_02.amc")
    found = clip_splice_points(a, b, mirrored=True)
    plain = [t for t in found if not t.mirrored]
    flipped = [t for t in found if t.mirrored]
    assert len(plain) >= 5 and len(flipped) >= 5
    pa, pb = foot_phase(a), foot_phase(b)
    for t in plain:
        assert abs(turns_apart(pb[t.to_frame] - pa[t.from_frame])) < 0.08, t
    for t in flipped:
        assert abs(turns_apart(pb[t.to_frame] - pa[t.from_frame] - 0.5)) < 0.08, t
    assert plain[0].distance_deg < 5.0 < flipped[0].distance_deg  # the subject is not symmetric


def test_walk_into_itself_shifted_lands_a_whole_stride_or_half_a_stride_off(walk, walk_states):
    q, names, twins = walk_states
    stride = gait_cycle(q, walk.fps, twins=twins).stride
    assert 120 < stride < 140
    shift = 60
    a, b = walk.slice(0, 200), walk.slice(shift, walk.frames)
    found = clip_splice_points(a, b, mirrored=True)
    assert {t.mirrored for t in found} == {False, True}
    for t in found:
        lag = t.to_frame + shift - t.from_frame  # in frames of the original walk
        expected = stride / 2 if t.mirrored else 0.0
        off = (lag - expected + stride / 2) % stride - stride / 2
        assert abs(off) < 0.08 * stride, (t, lag)


def test_reported_distance_is_the_window_mean_recomputed_directly(walk):
    a, b = walk.slice(0, 170), walk.slice(100, 316)
    found = clip_splice_points(a, b, mirrored=True, top=6)
    qa, names = a.states()
    qb, _ = b.states()
    fa, fb = qa.tolist(), qb.tolist()
    half = round(DEFAULT_WINDOW_S * walk.fps) // 2
    weights = [1.0] * len(names)
    for t in found:
        total = 0.0
        for k in range(-half, half + 1):
            other = fb[t.to_frame + k]
            if t.mirrored:
                other = mirror_frame(other, names)
            total += body_distance(fa[t.from_frame + k], other, weights, "paper")
        angle = math.degrees(2 * math.acos(1 - total / (2 * half + 1)))
        assert abs(angle - t.distance_deg) < 1e-7


# ---- bad input -------------------------------------------------------------------------

def skeleton_without(tmp_path, bone: str):
    """07.asf and 07_01.amc with one leaf bone taken out of both."""
    kept, block = [], None
    for line in (FIXTURES / "07.asf").read_text().splitlines(True):
        if line.strip() == "begin" and block is None:
            block = [line]
        elif block is not None:
            block.append(line)
            if line.strip() == "end":
                if not any(b.split() == ["name", bone] for b in block):
                    kept += block
                block = None
        else:
            kept.append(line)
    head, hierarchy = "".join(kept).split(":hierarchy")
    hierarchy = re.sub(rf"[ \t]+{bone}(?=[ \t]*$)", "", hierarchy, flags=re.M)
    asf = head + ":hierarchy" + hierarchy
    amc = "".join(line for line in (FIXTURES / "07_01.amc").read_text().splitlines(True)
                  if not line.startswith(bone + " "))
    (tmp_path / "07.asf").write_text(asf)
    (tmp_path / "07_01.amc").write_text(amc)
    return tmp_path / "07_01.amc"


def test_clips_with_different_bones_splice_on_the_common_footing(tmp_path, walk):
    """Two skeletons (here one lacking a thumb) compare where their segments point
    (bmsdb.poses): the same walk joins itself at the same instants; one motion
    on one skeleton (a motion graph's walk) still needs the same bones."""
    from bmsdb.splice import check_compatible
    path = skeleton_without(tmp_path, "lthumb")
    lacking = bmsdb.read_clip(path)
    assert "lthumb" not in lacking.skeleton.names and len(lacking.skeleton.names) == 30
    found = clip_splice_points(walk, lacking, top=20)
    same = [t for t in found if t.from_frame == t.to_frame]
    assert same and min(t.distance_deg for t in same) < 1e-3, found[:5]
    with pytest.raises(SkeletonError, match="lthumb"):
        check_compatible(walk, lacking)
    done = run("splice", FIXTURES / "07_01.amc", path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr


def test_other_frame_rates_and_bad_parameters_are_refused(walk, dance):
    salsa = bmsdb.read_clip(FIXTURES / "60_10.amc", fps=60)
    with pytest.raises(ParameterError, match="frame rates"):
        clip_splice_points(walk, salsa)
    for bad in (dict(threshold_deg=-1.0), dict(threshold_deg=float("nan")), dict(window_s=-0.1),
                dict(top=0), dict(min_separation_s=float("inf"))):
        with pytest.raises(ParameterError):
            clip_splice_points(walk, dance, **bad)
    q = walk.states()[0]
    with pytest.raises(ParameterError, match="mirror permutation"):
        find_splice_points(q, q, half_window=3, threshold_deg=10, min_separation=5, mirrored=True)
    with pytest.raises(ParameterError):
        find_splice_points(q, q[:, :3], half_window=3, threshold_deg=10, min_separation=5)


def test_a_threshold_nothing_meets_finds_nothing(walk, run_clip):
    assert clip_splice_points(walk, run_clip, mirrored=True, threshold_deg=5.0) == []
    done = run("splice", FIXTURES / "07_01.amc", FIXTURES / "09_06.amc", "--threshold", "5")
    assert done.returncode == 0 and "no transitions" in done.stderr


# ---- the command -------------------------------------------------------------------------

def test_splice_command_json_and_table():
    done = run("splice", FIXTURES / "07_01.amc", FIXTURES / "07_01.amc", "--mirrored",
               "--top", "10", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    rows = doc["transitions"]
    assert len(rows) == 10
    assert set(rows[0]) == {"from_clip", "from_frame", "to_clip", "to_frame", "mirrored",
                            "distance_deg"}
    assert all(r["from_clip"] == r["to_clip"] == "07_01" for r in rows)
    assert [r["distance_deg"] for r in rows] == sorted(r["distance_deg"] for r in rows)
    assert any(r["mirrored"] for r in rows) and not all(r["mirrored"] for r in rows)
    half = round(DEFAULT_WINDOW_S * 120) // 2
    assert all(half <= r["from_frame"] < 316 - half for r in rows)
    table = run("splice", FIXTURES / "07_01.amc", FIXTURES / "07_01.amc", "--top", "3")
    assert table.returncode == 0 and "distance_deg" in table.stdout
    assert len(table.stdout.strip().splitlines()) == 4
