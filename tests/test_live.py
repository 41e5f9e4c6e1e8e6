"""Live analysis on real clips: the rolling spectrum equals the offline one of
the same window, and motif events come at the first prefix the offline
detectors find them in, with their intervals (within one analysis step)."""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest

import bmsdb
from bmsdb.errors import ParameterError
from bmsdb.kinematics import mirror_permutation
from bmsdb.live import FrameQueue, LiveSession, StateConverter, _Row, replay
from bmsdb.live_spectra import RollingSpectrum
from bmsdb.motifs import analyse_clip
from bmsdb.spectra import bilateral_spectra
from conftest import FIXTURES, ROOT
from test_motifs import salsa  # noqa: F401  (the fixture: 60_10 at its sheet's rate)

sys.path.insert(0, str(ROOT / "bench"))
from motif_truth import phrase_items  # noqa: E402

BVH = FIXTURES.parent / "bvh" / "002_01.bvh"


@pytest.fixture(scope="module")
def planted(salsa):
    items = phrase_items(salsa, "p", np.random.default_rng(0))
    return {name.split("_")[-1]: clip for name, clip, _, _ in items}


def replayed(clip) -> list[dict]:
    events = []
    replay(clip, LiveSession(events.append), speed=math.inf, max_backlog_s=None)
    return events


def step_of(clip) -> int:
    return max(1, int(round(clip.fps / 30.0)))


# ---- the rolling spectrum ---------------------------------------------------------------
@pytest.mark.parametrize("path", [FIXTURES / "07_01.amc", FIXTURES / "05_11.amc", BVH])
def test_rows_equal_the_offline_spectrum_of_the_same_window(path):
    clip = bmsdb.read_clip(path)
    q, names = clip.states()
    twins = mirror_permutation(clip.skeleton, names)
    frames = np.arange(0, clip.frames, step_of(clip))
    window = 40                                    # short, so the ring wraps many times
    rolling = RollingSpectrum(twins, window)
    for k, i in enumerate(frames):
        z, zs = rolling.push(q[i])
        span = frames[max(0, k - window + 1):k + 1]
        Z, Zs = bilateral_spectra(q[span], twins=twins)
        assert z.shape == (len(span),)
        np.testing.assert_allclose(z, Z[-1], atol=1e-6, rtol=0)
        np.testing.assert_allclose(zs, Zs[-1], atol=1e-6, rtol=0)
    Z_now, Zs_now = rolling.matrices()
    np.testing.assert_allclose(Z_now, Z, atol=1e-6, rtol=0)
    np.testing.assert_allclose(Zs_now, Zs, atol=1e-6, rtol=0)


def test_the_rolling_spectrum_refuses_what_it_cannot_do(walk):
    q, names = walk.states()
    twins = mirror_permutation(walk.skeleton, names)
    with pytest.raises(ParameterError):
        RollingSpectrum(twins, 1)
    weights = np.ones(len(names))
    weights[names.index("lfemur")] = 2.0
    with pytest.raises(ParameterError, match="twin"):
        RollingSpectrum(twins, 10, weights=weights)
    with pytest.raises(ParameterError, match="shape"):
        RollingSpectrum(twins, 10).push(q[0, :3])


@pytest.mark.parametrize("path", [FIXTURES / "07_01.amc", BVH,
                                  ROOT.parent / "shared" / "mocap" / "bvh" / "bandai"
                                  / "dataset-1_walk_normal_001.bvh"])
@pytest.mark.parametrize("root", ["heading-free", "full", "none"])
def test_frame_by_frame_states_are_the_clips_states(path, root):
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared)")
    clip = bmsdb.read_clip(path)
    want, names = clip.states("paper", root)
    convert = StateConverter(clip.skeleton, "paper", root)
    got = np.concatenate([convert(clip.quaternions[k:k + 1]) for k in range(clip.frames)])
    assert convert.names == names
    # the same rotations: |q·p| = 1 (the sign of a quaternion is no part of a state)
    np.testing.assert_allclose(np.abs(np.sum(want * got, axis=-1)), 1.0, atol=1e-12)


# ---- events against the offline detectors of the same prefix -----------------------------------
def offline_at(clip, event) -> list:
    """Offline findings of the prefix the live event was made from, in seconds."""
    step = step_of(clip)   # the prefix's analysis frames are then the stream's
    frames = int(round(event["t"] * clip.fps)) + 1         # analysis frame at t, inclusive
    assert (frames - 1) % step == 0
    result = analyse_clip(clip[:frames])
    return [(f.motif, f.start / clip.fps, f.end / clip.fps,
             None if f.partner_start is None else f.partner_start / clip.fps)
            for f in result.findings]


def check_begin(clip, events, motif):
    """The first begin of ``motif``: offline finds it in that prefix, with the same
    interval within one analysis step, and not in the prefix two steps shorter (at most
    one step late: the live detector judges a diagonal value once the next one is in,
    the offline one judges the last value of a prefix on its own)."""
    begin = next(e for e in events if e["event"] == "begin" and e["motif"] == motif)
    tolerance = step_of(clip) / clip.fps + 1e-4   # events give seconds to 4 decimals
    found = [f for f in offline_at(clip, begin) if f[0] == motif]
    assert found, (begin, offline_at(clip, begin))
    best = min(found, key=lambda f: abs(f[1] - begin["interval"][0]))
    assert abs(best[1] - begin["interval"][0]) <= tolerance, (begin, best)
    assert abs(best[2] - begin["interval"][1]) <= tolerance, (begin, best)
    if begin["partner"] is not None:
        assert abs(best[3] - begin["partner"][0]) <= tolerance, (begin, best)
    earlier = dict(begin, t=begin["t"] - 2 * step_of(clip) / clip.fps)
    assert motif not in {f[0] for f in offline_at(clip, earlier)}, "the event came late"
    return begin


def test_a_walk_is_anti_phase_as_soon_as_offline_sees_it(walk):
    events = replayed(walk)
    begin = check_begin(walk, events, "anti_phase")
    stride = 1.08                                    # 07_01's, from the offline detector
    assert begin["t"] <= 2 * stride                  # onset within about two strides
    assert 1.0 < begin["period"] < 1.2
    end = next(e for e in events if e["event"] == "end" and e["motif"] == "anti_phase")
    whole = [f for f in analyse_clip(walk).findings if f.motif == "anti_phase"][0]
    assert abs(end["interval"][1] - whole.end / walk.fps) <= 4 / walk.fps
    assert [e["event"] for e in events][0] == "take" and events[-1]["state"] == "end"
    assert [e["t"] for e in events] == sorted(e["t"] for e in events)


def test_a_mirrored_phrase_is_a_reflected_repetition_once_the_copy_is_long_enough(planted):
    clip = planted["mirror"]
    events = replayed(clip)
    begin = check_begin(clip, events, "reflected_path_repetition")
    n = clip.frames // 2                              # P + mirror(P): the copy starts at n
    copy_lasted = begin["t"] - n / clip.fps
    assert 0.75 - 2 / 30 <= copy_lasted <= 0.75 + 2 / 30       # min_path_s of the copy
    assert abs(begin["partner"][0] - n / clip.fps) <= 2 / 30
    assert not [e for e in events if e.get("motif") == "path_repetition"]


def test_a_repeated_phrase_is_a_path_repetition(planted):
    clip = planted["repeat"]
    check_begin(clip, replayed(clip), "path_repetition")


def test_a_held_pose_is_stillness(planted):
    clip = planted["hold"]
    events = replayed(clip)
    check_begin(clip, events, "stillness")
    end = next(e for e in events if e["event"] == "end" and e["motif"] == "stillness")
    offline = [f for f in analyse_clip(clip).findings if f.motif == "stillness"]
    assert len(offline) == 1
    assert abs(end["interval"][0] - offline[0].start / clip.fps) <= 2 / clip.fps
    assert abs(end["interval"][1] - offline[0].end / clip.fps) <= 2 / clip.fps + 1 / 30


@pytest.mark.parametrize("item, motif, other", [
    ("reverse", "palindromic_repetition", "palindromic_anti_phase"),
    ("mirrev", "palindromic_anti_phase", "palindromic_repetition")])
def test_a_phrase_danced_backwards_is_a_palindrome(planted, item, motif, other):
    """P + reverse(P) (on the other side: P + mirror(reverse(P))): a palindrome once
    the reversed half has lasted the minimum phrase length, its interval as
    offline's of that prefix, and at the end as offline's of the whole clip."""
    clip = planted[item]
    events = replayed(clip)
    begin = check_begin(clip, events, motif)
    n = clip.frames // 2
    assert 0.75 - 3 / 30 <= begin["t"] - n / clip.fps <= 0.75 + 2 / 30
    assert abs(begin["centre"] - (n - 0.5) / clip.fps * 30) <= 2          # analysis frames
    end = next(e for e in events if e["event"] == "end" and e["motif"] == motif)
    whole = [f for f in analyse_clip(clip).findings if f.motif == motif]
    assert len(whole) == 1
    assert abs(end["interval"][0] - whole[0].start / clip.fps) <= 2 / 30
    assert abs(end["interval"][1] - whole[0].end / clip.fps) <= 2 / 30
    assert not [e for e in events if e.get("motif") in (other, "path_repetition")]


def test_a_single_phrase_gives_no_motif(planted):
    events = replayed(planted["single"])
    assert not [e for e in events if e.get("motif")]


# ---- falling behind -----------------------------------------------------------------------
def test_the_queue_drops_the_oldest_frames_and_counts_them():
    queue = FrameQueue(3)
    queue.put("take")
    for k in range(6):
        queue.put(_Row(k, np.zeros(1)))
    item, dropped = queue.get()
    assert item == "take" and dropped == 3
    assert [queue.get()[0].index for _ in range(3)] == [3, 4, 5]


def test_a_stream_faster_than_the_analysis_drops_frames_and_says_so(walk):
    events, rows = [], []
    session = LiveSession(events.append, on_frame=rows.append)
    slow = session.analyse

    def analyse_slowly(values, source_frame=None):
        import time
        time.sleep(0.01)
        slow(values, source_frame)

    session.analyse = analyse_slowly
    replay(walk, session, speed=math.inf, max_backlog_s=0.1)   # 3 frames of backlog
    dropped = [e for e in events if e["event"] == "dropped"]
    assert dropped and all(e["frames"] > 0 for e in dropped)
    end = events[-1]
    assert end["event"] == "take" and end["analysed"] + sum(e["frames"] for e in dropped) \
        == -(-walk.frames // 4)
    # the stream time goes on across the gaps: events say when, in the take's seconds
    assert end["frames"] == walk.frames
    times = [r["t"] for r in rows if r["kind"] == "frame"]
    assert len(times) == end["analysed"] and times == sorted(times)
    assert times[-1] == round(4 * ((walk.frames - 1) // 4) / walk.fps, 4)   # the newest kept
