"""Phrase queries on real clips: exact mode equals the brute-force scan, planted
mirrors (re-timed too) and plain copies are found by the right query."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import bmsdb
from bmsdb.compose import concatenate, retime
from bmsdb.errors import ParameterError
from bmsdb.index import PoseIndex
from bmsdb.kinematics import mirror_permutation
from bmsdb.motifs import analysis_frames
from bmsdb.query import make_phrase, parse_tempo, search_phrase, tempo_grid
from conftest import FIXTURES, LEVEL_WALKS, SHARED_CMU
from naive_query import brute_force_hits


def build_index(tmp_path, clips, factory="Flat"):
    q, names = clips[0].states()
    twins = mirror_permutation(clips[0].skeleton, names)
    index = PoseIndex(tmp_path / "index", factory, names, twins)
    if factory != "Flat":
        sample = np.concatenate([c.states()[0][analysis_frames(c.frames, c.fps, 30)] for c in clips])
        from bmsdb.spectra.metrics import embed
        index.train(embed(sample, dtype=np.float32))
    for clip_id, clip in enumerate(clips, start=1):
        states, _ = clip.states()
        index.add_clip(clip_id, clip.name, states[analysis_frames(clip.frames, clip.fps, 30)]
                       .astype(np.float32), clip.fps, clip.frames)
    return index, twins


@pytest.fixture(scope="module")
def planted():
    """Real clips with a salsa phrase planted mirrored (at 0.8x, 1x, 1.25x) and
    another planted plainly, between stretches of other real motion."""
    salsa = bmsdb.read_clip(FIXTURES / "60_10.amc", fps=60)
    phrase_a = salsa.slice(300, 420)     # 2 s, planted mirrored
    phrase_b = salsa.slice(700, 820)     # 2 s, planted plainly
    filler = [salsa.slice(0, 240), salsa.slice(480, 660), salsa.slice(900, 1100)]
    clips = [salsa.slice(0, 1197)]
    clips[0].name = "salsa"
    layout = [("m1", phrase_a.mirrored(), 0), ("m2", retime(phrase_a.mirrored(), 0.8), 1),
              ("m3", retime(phrase_a.mirrored(), 1.25), 2), ("p1", phrase_b, 0),
              ("p2", phrase_b, 2)]
    where = {}
    for name, piece, k in layout:
        before = filler[k]
        clip = concatenate([before, piece, filler[(k + 1) % 3]], name=name)
        clips.append(clip)
        where[name] = (before.frames, before.frames + piece.frames)
    return clips, where


def test_exact_mode_equals_the_brute_force_scan(tmp_path, planted):
    clips, _ = planted
    index, twins = build_index(tmp_path, clips)
    states, _ = clips[0].states()
    for reflected, reversed_, tempo in ((False, False, (1, 1)), (True, False, (0.75, 1.33)),
                                        (False, True, (1, 1)), (True, True, (0.9, 1.1))):
        phrase = make_phrase(states, clips[0].fps, 300, 420, twins, reflected=reflected,
                             reversed=reversed_, tempo=tempo, max_deg=30, top=20, own_clip=1)
        fast = [h.to_dict() for h in search_phrase(phrase, index, exact=True)]
        slow = [h.to_dict() for h in brute_force_hits(phrase, index)]
        assert fast == slow and fast, (reflected, reversed_)


def test_planted_mirrors_and_copies_are_found_by_the_right_query(tmp_path, planted):
    clips, where = planted
    index, twins = build_index(tmp_path, clips)
    states, _ = clips[0].states()
    names = {k + 1: c.name for k, c in enumerate(clips)}

    def query(start, end, reflected):
        phrase = make_phrase(states, clips[0].fps, start, end, twins, reflected=reflected,
                             tempo=(0.75, 1.33), top=10, own_clip=1)
        return search_phrase(phrase, index, exact=True)

    mirrors = query(300, 420, reflected=True)
    found = {h.clip for h in mirrors}
    assert {"m1", "m2", "m3"} <= found
    for h in mirrors:
        if h.clip in ("m1", "m2", "m3"):
            lo, hi = where[h.clip]
            assert abs(h.start - lo) <= 3 and abs(h.end - hi) <= 4
    tempo = {h.clip: h.tempo for h in mirrors}
    assert abs(tempo["m2"] - 0.8) < 0.03 and abs(tempo["m3"] - 1.25) < 0.04
    assert mirrors[0].clip in ("m1", "m2", "m3")
    plain = query(700, 820, reflected=False)
    assert {"p1", "p2"} <= {h.clip for h in plain} and plain[0].clip in ("p1", "p2")
    assert not {"p1", "p2"} & {h.clip for h in mirrors[:3]}
    assert not {"m1", "m2", "m3"} & {h.clip for h in plain[:2]}
    # the query's own place is never a hit
    assert not any(h.clip_id == 1 and h.start < 420 and 300 < h.end for h in mirrors + plain)


def test_approximate_mode_finds_the_planted_mirrors(tmp_path, planted):
    clips, _ = planted
    index, twins = build_index(tmp_path, clips, factory="IVF16,Flat")
    index.nprobe = 4
    states, _ = clips[0].states()
    phrase = make_phrase(states, clips[0].fps, 300, 420, twins, reflected=True,
                         tempo=(0.75, 1.33), top=10, own_clip=1)
    approx = {h.clip for h in search_phrase(phrase, index, exact=False)}
    assert {"m1", "m2", "m3"} <= approx


@pytest.mark.skipif(not SHARED_CMU.is_dir(), reason="shared CMU folder is absent")
def test_a_reflected_step_finds_the_other_foot(tmp_path):
    walks = [bmsdb.read_clip(SHARED_CMU / f"{n}.amc") for n in LEVEL_WALKS]
    index, twins = build_index(tmp_path, walks)
    w = walks[LEVEL_WALKS.index("07_01")]
    states, _ = w.states()
    stride = 130                                           # 07_01: 1.08 s
    phrase = make_phrase(states, w.fps, 20, 20 + stride // 2, twins, reflected=True, top=10,
                         own_clip=LEVEL_WALKS.index("07_01") + 1)
    hits = search_phrase(phrase, index, exact=True)
    own = [h for h in hits if h.clip == "07_01"]
    # the other foot steps half a stride later (or earlier), never on the same foot
    assert own and all(abs(((h.start - 20) / stride) % 1.0 - 0.5) < 0.12 for h in own)
    assert len({h.clip for h in hits}) >= 3                 # other walkers too
    plain = search_phrase(make_phrase(states, w.fps, 20, 20 + stride // 2, twins, top=10,
                                      own_clip=phrase.own_clip), index)
    own_plain = [h for h in plain if h.clip == "07_01"]
    assert own_plain and all(abs(((h.start - 20) / stride + 0.5) % 1.0 - 0.5) < 0.12
                             for h in own_plain)


def test_parameters():
    assert parse_tempo("0.75-1.33") == (0.75, 1.33) and parse_tempo("1") == (1.0, 1.0)
    grid = tempo_grid(0.75, 1.33, 2.0)
    assert grid[0] == pytest.approx(0.75) and grid[-1] == pytest.approx(1.33)
    with pytest.raises(ParameterError):
        parse_tempo("fast")
    with pytest.raises(ParameterError):
        tempo_grid(1.5, 1.0, 2.0)
    states = np.tile(np.array([1.0, 0, 0, 0]), (100, 15, 1))
    with pytest.raises(ParameterError):
        make_phrase(states, 120, 50, 40, np.arange(15))
    with pytest.raises(ParameterError):
        make_phrase(states, 120, 0, 2, np.arange(15))


def test_every_variant_without_a_limit_equals_the_brute_force_scan(tmp_path, planted):
    """No distance filter (the K best whatever their distance), the band variant,
    hits spaced by a fraction of the phrase: still what a scan of every path gives."""
    clips, _ = planted
    index, twins = build_index(tmp_path, clips)
    states, _ = clips[0].states()
    for variant, reflected, reversed_, spacing in (("band", False, False, None),
                                                   ("band", True, True, 0.25),
                                                   ("paths", True, False, 0.25),
                                                   ("paths", False, True, None)):
        phrase = make_phrase(states, clips[0].fps, 300, 420, twins, reflected=reflected,
                             reversed=reversed_, tempo=(0.8, 1.25), max_deg=None, top=12,
                             own_clip=1, variant=variant, spacing=spacing)
        fast = search_phrase(phrase, index, exact=True)
        slow = brute_force_hits(phrase, index)
        assert [h.to_dict() for h in fast] == [h.to_dict() for h in slow], (variant, reflected)
        assert len(fast) == 12 and all(0 <= h.confidence <= 1 for h in fast)
        assert [h.confidence for h in fast] == sorted((h.confidence for h in fast), reverse=True)


def test_band_keeps_planted_copies_exact(tmp_path, planted):
    """A mirrored copy at 0.8x and 1.25x is at distance ~0 for the band variant
    too, and found first; a tempo 1-1 band is the plain path."""
    clips, where = planted
    index, twins = build_index(tmp_path, clips)
    states, _ = clips[0].states()
    phrase = make_phrase(states, clips[0].fps, 300, 420, twins, reflected=True, tempo=(0.75, 1.33),
                         max_deg=None, top=5, own_clip=1, variant="band")
    hits = search_phrase(phrase, index)
    assert {h.clip for h in hits[:3]} == {"m1", "m2", "m3"}
    assert all(h.distance_deg < 6 and h.confidence > 0.8 for h in hits[:3])
    for h in hits[:3]:
        lo, hi = where[h.clip]
        assert abs(h.start - lo) <= 3 and abs(h.end - hi) <= 6
    one = [make_phrase(states, clips[0].fps, 700, 820, twins, tempo=(1, 1), max_deg=None,
                       own_clip=1, variant=v) for v in ("band", "paths")]
    band, path = (search_phrase(p, index) for p in one)
    assert [h.to_dict() for h in band] == [h.to_dict() for h in path]


def test_an_answer_is_never_empty(tmp_path, planted):
    clips, _ = planted
    index, twins = build_index(tmp_path, clips[:2])
    states, _ = clips[0].states()
    # two clips (34 s) hold ten repeats of a 2 s phrase spaced a quarter of it apart
    phrase = make_phrase(states, clips[0].fps, 300, 420, twins, max_deg=None, top=10, own_clip=1,
                         spacing=0.25)
    assert len(search_phrase(phrase, index)) == 10
    assert len(search_phrase(phrase, index, exact=False)) == 10
    # whatever the distance: the worst kept hit is far from the query, yet returned
    assert search_phrase(phrase, index)[-1].distance_deg > 20
    with pytest.raises(ParameterError):
        make_phrase(states, clips[0].fps, 300, 420, twins, variant="magic")


# ---- the local reading of the pose footing (issue 18) ------------------------------------
def footing_index(tmp_path, clips, factory="Flat"):
    """An index of the clips' poses on the common footing, as an archive keeps it."""
    from bmsdb.poses import POSE_SLOTS, SLOT_TWINS, direction_states, pose_states
    index = PoseIndex(tmp_path / "footing", factory, POSE_SLOTS, SLOT_TWINS)
    if factory != "Flat":
        from bmsdb.spectra.metrics import embed
        index.train(embed(np.concatenate([pose_states(c) for c in clips]), dtype=np.float32))
    for clip_id, clip in enumerate(clips, start=1):
        index.add_clip(clip_id, clip.name, pose_states(clip), clip.fps, clip.frames)
    return index, direction_states(clips[0])


def test_the_local_reading_equals_its_slow_reference_and_commutes_with_the_mirror(planted):
    import naive_local_poses
    from bmsdb.kinematics import mirror_states
    from bmsdb.poses import POSE_SLOTS, SLOT_TWINS, direction_states, local_poses
    clips, _ = planted
    states = direction_states(clips[0])[::9]
    # a limb pointing opposite its rest direction in its parent's frame (the flat case)
    odd = np.tile([1.0, 0, 0, 0], (2, len(POSE_SLOTS), 1))
    odd[0, POSE_SLOTS.index("left_upper_arm")] = [0, 0, 0, 1]
    odd[1, POSE_SLOTS.index("right_shin")] = [0, 1, 0, 0]
    for s in (states, odd):
        np.testing.assert_allclose(local_poses(s), naive_local_poses.local_poses(s), atol=1e-12)
    np.testing.assert_allclose(local_poses(mirror_states(states, SLOT_TWINS)),
                               mirror_states(local_poses(states), SLOT_TWINS), atol=1e-12)
    f32 = local_poses(states.astype(np.float32))
    assert f32.dtype == np.float32 and np.abs(f32 - local_poses(states)).max() < 1e-6
    with pytest.raises(ParameterError):
        local_poses(states[:, :5])


def test_exact_mode_read_locally_equals_the_brute_force_scan(tmp_path, planted):
    clips, _ = planted
    index, states = footing_index(tmp_path, clips)
    for variant, reflected, reversed_, tempo, spacing in (
            ("paths", False, False, (1, 1), None), ("paths", True, False, (0.75, 1.33), 0.25),
            ("paths", False, True, (0.8, 1.25), 0.25), ("band", True, True, (0.9, 1.1), None)):
        phrase = make_phrase(states, clips[0].fps, 300, 420, index.twins, reflected=reflected,
                             reversed=reversed_, tempo=tempo, max_deg=None, top=12, own_clip=1,
                             variant=variant, spacing=spacing, footing="local")
        fast = [h.to_dict() for h in search_phrase(phrase, index, exact=True)]
        slow = [h.to_dict() for h in brute_force_hits(phrase, index)]
        assert fast == slow and len(fast) == 12, (variant, reflected, reversed_)


def test_planted_mirrors_read_locally_stay_exact(tmp_path, planted, monkeypatch):
    import bmsdb.query as query
    """Mirrored copies at 0.8x, 1x, 1.25x: near 0 on the local reading too (what
    is left is the index's ~30 Hz rows falling between the samples), found first,
    in place; approximately too (an IVF index, candidate clips read
    row by row)."""
    clips, where = planted
    index, states = footing_index(tmp_path, clips)
    phrase = make_phrase(states, clips[0].fps, 300, 420, index.twins, reflected=True,
                         tempo=(0.75, 1.33), max_deg=None, top=5, own_clip=1, footing="local")
    hits = search_phrase(phrase, index)
    assert {h.clip for h in hits[:3]} == {"m1", "m2", "m3"}
    for h in hits[:3]:
        lo, hi = where[h.clip]
        assert abs(h.start - lo) <= 3 and abs(h.end - hi) <= 4 and h.distance_deg < 6
    ivf, _ = footing_index(tmp_path / "ivf", clips, factory="IVF16,Flat")
    ivf.nprobe = 4
    approx = []
    for read_all in (1.0, 0.0):     # candidate clips' rows read alone, or the whole index
        monkeypatch.setattr(query, "READ_ALL", read_all)
        approx.append([h.to_dict() for h in search_phrase(phrase, ivf, exact=False)])
        ivf._read = None
    assert approx[0] == approx[1]
    assert {"m1", "m2", "m3"} <= {h["clip"] for h in approx[0]}


def test_the_local_reading_needs_the_footing(tmp_path, planted):
    clips, _ = planted
    index, twins = build_index(tmp_path, clips[:2])          # joint rotations
    states, _ = clips[0].states()
    phrase = make_phrase(states, clips[0].fps, 300, 420, twins, footing="local")
    with pytest.raises(ParameterError):
        search_phrase(phrase, index)
    with pytest.raises(ParameterError):
        make_phrase(states, clips[0].fps, 300, 420, twins, footing="sideways")


# ---- exact mode's cascade of bounds ---------------------------------------------------------
CASCADE_CASES = (  # variant, reflected, reversed, tempo range, spacing, footing
    ("paths", False, False, (1, 1), None, "heading"),
    ("paths", True, False, (0.75, 1.33), None, "heading"),
    ("paths", False, True, (0.8, 1.25), 0.25, "heading"),
    ("band", True, True, (0.9, 1.1), None, "heading"),
    ("paths", True, True, (0.75, 1.33), 0.25, "local"),
    ("band", False, False, (0.8, 1.25), None, "local"),
)


def _cascade_phrase(clips, index, states, case, top=12):
    variant, reflected, reversed_, tempo, spacing, footing = case
    return make_phrase(states, clips[0].fps, 300, 420, index.twins, reflected=reflected,
                       reversed=reversed_, tempo=tempo, max_deg=None, top=top, own_clip=1,
                       variant=variant, spacing=spacing, footing=footing)


def test_the_references_table_is_the_distance_written_out_pair_by_pair(planted):
    from naive_query import distance_table, paper_distance
    clips, _ = planted
    samples, frames = clips[0].states()[0][300:340:4], clips[3].states()[0][::7]
    table = distance_table(samples, frames)
    assert table.shape == (len(samples), len(frames)) and table.max() > 0.01
    for m, f in np.random.default_rng(0).integers(0, table.shape, size=(40, 2)):
        assert table[m, f] == pytest.approx(paper_distance(samples[m], frames[f]), abs=1e-14)


def test_the_start_floor_never_exceeds_a_path_from_that_start(tmp_path, planted):
    """The floor of every start (from a few anchors and the triangle inequality of
    √D) lies under the distance of every path from it at every tempo (or band
    choice), each written out from the brute-force scan's table; in float32 (the
    large-archive path) and float64 alike, and not trivially low."""
    import bmsdb.query as query
    from naive_query import band_paths, distance_table, uniform_paths
    from bmsdb.poses import read_footing
    clips, _ = planted
    heading, twins = build_index(tmp_path, clips)
    local, local_states = footing_index(tmp_path, clips)
    for case in CASCADE_CASES:
        index = local if case[-1] == "local" else heading
        states = local_states if case[-1] == "local" else clips[0].states()[0]
        phrase = _cascade_phrase(clips, index, states, case)
        phrase = replace(phrase, samples=read_footing(phrase.samples, phrase.footing))
        entry = index.entries[3]                       # a clip holding the planted mirror
        rows = read_footing(index.clip_states(3), phrase.footing).astype(np.float64)
        table = distance_table(phrase.samples, rows)
        best = {}
        for t0, *_, mean in (band_paths if case[0] == "band" else uniform_paths)(phrase, table):
            best[t0] = min(best.get(t0, np.inf), mean)
        for limit in (0, 10 ** 9):                     # float32 kernel, float64 dense product
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(query, "DENSE_LIMIT", limit)
                sims = query._Similarities(phrase.samples, index, phrase.footing)
                floors = query.start_floors(phrase, sims, query._geometry(phrase))
            got = np.array([floors[entry.offset + t0] for t0 in sorted(best)])
            want = np.array([best[t0] for t0 in sorted(best)])
            assert np.all(got <= want), case
            assert np.median(got) > 0.25 * np.median(want), case      # a floor that prunes


@pytest.fixture(scope="module")
def cascade_reference(tmp_path_factory, planted):
    """Both indexes of the planted clips and the brute-force answer of each case."""
    clips, _ = planted
    heading, _ = build_index(tmp_path_factory.mktemp("heading"), clips)
    local, local_states = footing_index(tmp_path_factory.mktemp("local"), clips)
    phrases, slow = {}, {}
    for case in CASCADE_CASES:
        index = local if case[-1] == "local" else heading
        states = local_states if case[-1] == "local" else clips[0].states()[0]
        phrases[case] = (index, _cascade_phrase(clips, index, states, case))
        slow[case] = [h.to_dict() for h in brute_force_hits(phrases[case][1], index)]
    limited = replace(phrases[CASCADE_CASES[1]][1], max_deg=8.0)
    phrases["limited"] = (heading, limited)
    slow["limited"] = [h.to_dict() for h in brute_force_hits(limited, heading)]
    return phrases, slow


@pytest.mark.parametrize("first, dense", [(32, False), (1, False), (1, True)])
def test_the_cascade_equals_the_brute_force_scan(cascade_reference, monkeypatch, first, dense):
    """Exact mode on the float32 path of large archives, and with one start per
    hit verified first (so the answer comes from the cut's widening steps):
    what a scan of every path in every clip returns, every variant and footing,
    and with a distance filter that leaves fewer than K."""
    import bmsdb.query as query
    phrases, slow = cascade_reference
    if not dense:
        monkeypatch.setattr(query, "DENSE_LIMIT", 0)
    monkeypatch.setattr(query, "FIRST_STARTS_PER_TOP", first)
    for case, (index, phrase) in phrases.items():
        fast = [h.to_dict() for h in search_phrase(phrase, index, exact=True)]
        assert fast == slow[case], case
        assert len(fast) == 12 if case != "limited" else 0 < len(fast) < 12


def test_clips_added_in_one_batch_are_those_added_one_by_one(tmp_path, planted):
    """add_clips grows the states array once: the same rows, clip table and faiss
    answers as clip by clip, a clip already held replaced (its rows gone, later
    clips moved up), and a batch naming a clip twice refused."""
    clips, _ = planted
    one, twins = build_index(tmp_path / "one", clips)
    q, _ = clips[0].states()
    items = [(k, c.name, c.states()[0][analysis_frames(c.frames, c.fps, 30)].astype(np.float32),
              c.fps, c.frames) for k, c in enumerate(clips, start=1)]
    batch = PoseIndex(tmp_path / "batch", "Flat", one.joint_names, twins)
    assert batch.add_clips(items[:2]) == sum(i[2].shape[0] for i in items[:2])
    batch.add_clips(items[2:] + [(1,) + items[0][1:]])          # clip 1 again: replaced
    one.add_clip(*items[0])
    np.testing.assert_array_equal(batch.states, one.states)
    assert {k: vars(e) for k, e in batch.entries.items()} == {k: vars(e) for k, e in one.entries.items()}
    probe = np.ascontiguousarray(one.embeddings()[::97])
    assert np.array_equal(batch.search(probe, 5)[1], one.search(probe, 5)[1])
    with pytest.raises(ParameterError):
        batch.add_clips([items[1], items[1]])
