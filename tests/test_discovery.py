"""Discovery on real clips: the fast matches equal the brute-force scan, planted
copies (mirrored, re-timed, reversed, plain) come out as one family, a walk's
strides and mirrored half-strides come out as families, clean non-repeating
phrases give nothing; incremental discovery equals discovery from scratch, and
two Dask workers give what one gives."""
from __future__ import annotations

import io
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.discovery import (DiscoveryParams, compute_matches, discover, families_of, family,
                             family_list, query_blocks)
from bmsdb.errors import ParameterError
from bmsdb.families import MatchTable
from bmsdb.poses import SLOT_TWINS, pose_states
from bmsdb.recurrence import (RELATION_TABLE, RELATIONS, RecurrenceParams, compose_relations,
                              pair_matches, parse_relations, pruning_basis, summarise_clip)
from bmsdb_cli.main import main
from conftest import FIXTURES, SHARED_CMU
from naive_discovery import naive_match_table, naive_pair_matches
from planted_recurrences import COPIES, planted_clips


@pytest.fixture(scope="module")
def planted():
    return planted_clips()


@pytest.fixture(scope="module")
def planted_states(planted):
    return {k: pose_states(clip) for k, (clip, _) in enumerate(planted, start=1)}


@pytest.fixture(scope="module")
def walk_states():
    return pose_states(bmsdb.read_clip(FIXTURES / "07_01.amc"))


def _members(families):
    return [[(m.clip, m.start, m.end, m.relation) for m in f.members] for f in families]


# ---- the matches ---------------------------------------------------------------------
@pytest.mark.parametrize("relations", [None, "mirrored,reversed"])
def test_matches_equal_the_brute_force_scan(walk_states, relations):
    salsa = pose_states(bmsdb.read_clip(FIXTURES / "60_10.amc", fps=60))[:150]
    params = RecurrenceParams(window=13, tempos=(0.8, 1.0, 1.25), max_deg=15,
                              relations=parse_relations(relations))
    codes = set(params.codes.tolist())
    # the pruning's basis and tempo groups change the speed only: a poor basis (2
    # directions) and one group prune less; 3 groups (one a tempo) flag in 16 bits
    bases = {dims: pruning_basis([walk_states, salsa], SLOT_TWINS, dims) for dims in (24, 2)}
    variants = {(24, 2): params, (2, 1): replace(params, tempo_groups=1, basis_dims=2),
                (24, 4): replace(params, tempo_groups=4)}
    found_any = 0
    for a, b, same in ((walk_states, walk_states, True), (walk_states, salsa, False),
                       (salsa, salsa, True), (salsa, walk_states, False)):
        slow = naive_pair_matches(a, b, SLOT_TWINS, 13, params.tempos, codes, params.limit, same)
        want = sorted((i, j, code, tempo) for i, j, _, code, tempo, _ in slow)
        scanned = {}
        for (dims, groups), p in variants.items():
            basis = bases[dims]
            fast = pair_matches(a, summarise_clip(a, SLOT_TWINS, p, basis), b,
                                summarise_clip(b, SLOT_TWINS, p, basis), SLOT_TWINS, p, same)
            got = sorted(zip(fast.window_row.tolist(), fast.place_row.tolist(),
                             fast.relation.tolist(), fast.tempo.tolist()))
            assert got == want
            np.testing.assert_allclose(sorted(fast.distance), sorted(d for *_, d in slow), atol=1e-9)
            assert fast.scanned <= fast.pairs
            scanned[dims, groups] = fast.scanned
        assert scanned[24, 4] <= scanned[24, 2] <= scanned[2, 1]
        found_any += len(fast)
    assert found_any > 50          # the walk repeats itself: the comparison is not of empties


@pytest.mark.parametrize("rate", [30.0, 15.0, 10.0])
def test_families_equal_those_of_the_brute_force_scan(planted_states, walk_states, rate):
    states = {k: planted_states[k] for k in (1, 4, 6)}
    states[9] = walk_states
    dp = DiscoveryParams(min_length=0.6, rate=rate)
    params = dp.recurrence()
    matched = dp.matched_states(states)
    fast, pairs, scanned = compute_matches(matched, SLOT_TWINS, params,
                                           [(a, b) for a in states for b in states])
    # the reference matches every step-th row too: that is what the rate means
    slow = naive_match_table({c: s[::int(30 / rate)] for c, s in states.items()}, SLOT_TWINS,
                             params.window, params.tempos, set(params.codes.tolist()), params.limit)
    assert len(fast) == len(slow) > 0
    assert 0 < scanned < pairs         # the pruning pruned, and left work to the scan
    got = families_of(fast, states, SLOT_TWINS, dp)
    want = families_of(slow, states, SLOT_TWINS, dp)
    assert len(got) == len(want) >= 2
    for g, w in zip(_members(got), _members(want)):
        assert [(c, r) for c, _, _, r in g] == [(c, r) for c, _, _, r in w]
        for (_, s1, e1, _), (_, s2, e2, _) in zip(g, w):
            assert abs(s1 - s2) <= 1 and abs(e1 - e2) <= 1     # one analysis step


# ---- what families say ---------------------------------------------------------------------
def test_planted_copies_are_one_family(planted, planted_states):
    params = DiscoveryParams()
    rp = params.recurrence()
    table, _, _ = compute_matches(params.matched_states(planted_states), SLOT_TWINS, rp,
                                  [(a, b) for a in planted_states for b in planted_states])
    families = families_of(table, planted_states, SLOT_TWINS, params)
    names = {k: clip.name for k, (clip, _) in enumerate(planted, start=1)}
    where = {clip.name: span for clip, span in planted}
    holding = [f for f in families if {names[m.clip] for m in f.members} >= set(COPIES)]
    assert len(holding) == 1
    fam = holding[0]
    first = names[fam.seed.clip]
    for m in fam.members:
        name = names[m.clip]
        # relation to the first member: planted relation of this copy composed with the first's
        want = compose_relations(RELATIONS[COPIES[name][0]].code, RELATIONS[COPIES[first][0]].code)
        assert m.relation == want, (name, m.relation)
        assert m.tempo == pytest.approx(COPIES[name][1] / COPIES[first][1], rel=0.06)
        # the member covers the planted copy to within two analysis steps at either end
        lo, hi = (x / 2 for x in where[name])       # 60 fps source, 30 fps analysis
        assert abs(m.start - lo) <= 2 and abs(m.end - hi) <= 2 + 2 * (COPIES[name][1] != 1), name
    assert fam.members[1].distance < 0.01


def test_a_walk_gives_its_strides_and_mirrored_half_strides(walk_states):
    dp = DiscoveryParams(min_length=0.4)
    states = {1: walk_states}
    table, _, _ = compute_matches(dp.matched_states(states), SLOT_TWINS, dp.recurrence(), [(1, 1)])
    families = families_of(table, states, SLOT_TWINS, dp)
    assert families
    fam = max(families, key=lambda f: len(f.members))
    plain = sorted(m.start for m in fam.members if m.relation == 0)
    mirrored = sorted(m.start for m in fam.members if m.relation == 2)
    assert len(plain) >= 2 and mirrored
    stride = np.diff(plain)
    assert np.all((stride > 25) & (stride < 45))        # a stride is ~1.1 s at 30 rows/s
    # each mirrored member sits about half a stride from a plain one: the other foot
    half = min(abs(m - p) for m in mirrored for p in plain)
    assert 0.3 * stride.mean() < half < 0.7 * stride.mean()


def test_clean_non_repeating_phrases_give_nothing(shared_cmu):
    pieces = []
    for name, fps, start in (("05_11", 120, 200), ("60_10", 60, 100), ("09_06", 120, 0),
                             ("13_29", 120, 2000), ("49_08", 120, 100), ("55_02", 120, 300)):
        states = pose_states(bmsdb.read_clip(shared_cmu / f"{name}.amc", fps=fps))
        row = start * 30 // fps
        pieces.append(states[row:row + 36])
    clean = {1: np.concatenate(pieces)}
    dp = DiscoveryParams()
    table, pairs, _ = compute_matches(dp.matched_states(clean), SLOT_TWINS, dp.recurrence(), [(1, 1)])
    assert pairs > 0 and len(table) == 0
    assert families_of(table, clean, SLOT_TWINS, dp) == []


def test_a_clip_shorter_than_a_window_matches_nothing_and_is_no_error(walk_states):
    dp = DiscoveryParams()
    states = {1: walk_states, 2: walk_states[:3 * dp.recurrence().window - 6]}
    table, pairs, _ = compute_matches(dp.matched_states(states), SLOT_TWINS, dp.recurrence(),
                                      [(a, b) for a in states for b in states])
    assert len(table) > 0 and not np.isin(2, table.query_clip)


# ---- distributed ----------------------------------------------------------------------------
def split_blocks(pairs: list[tuple[int, int]], sizes: dict[int, int], count: int) -> list[list]:
    """Ordered clip pairs in ``count`` blocks of about equal cost (rows × rows),
    biggest pairs first, each to the block with least so far: blocks whose
    tables interleave, unlike discovery's own (``query_blocks``)."""
    order = sorted(pairs, key=lambda p: (-sizes[p[0]] * sizes[p[1]], p))
    blocks = [[] for _ in range(max(1, min(count, len(order))))]
    load = [0] * len(blocks)
    for p in order:
        k = int(np.argmin(load))
        blocks[k].append(p)
        load[k] += sizes[p[0]] * sizes[p[1]]
    return [b for b in blocks if b]


def test_the_split_does_not_change_the_matches(planted_states):
    rp = DiscoveryParams().recurrence()
    pairs = [(a, b) for a in planted_states for b in planted_states]
    whole, _, _ = compute_matches(planted_states, SLOT_TWINS, rp, pairs)
    sizes = {c: s.shape[0] for c, s in planted_states.items()}
    blocks = split_blocks(pairs, sizes, 5)
    assert sorted(p for b in blocks for p in b) == sorted(pairs) and len(blocks) == 5
    from bmsdb.discovery import run_block
    basis = pruning_basis(planted_states.values(), SLOT_TWINS, rp.basis_dims)
    summaries = {c: summarise_clip(s, SLOT_TWINS, rp, basis) for c, s in planted_states.items()}
    parts = MatchTable.concat([run_block(b, planted_states, summaries, SLOT_TWINS, rp)[0]
                               for b in reversed(blocks)])
    for f in MatchTable.FIELDS:
        np.testing.assert_array_equal(getattr(parts, f), getattr(whole, f))


def test_query_blocks_hold_every_pair_once_whole_query_clips_biggest_first():
    rng = np.random.default_rng(3)
    sizes = {c: int(rng.integers(20, 500)) for c in range(1, 120)}
    pairs = [(a, b) for a in sizes for b in sizes if (a + b) % 3]     # not all pairs
    for workers in (1, 2, 5):
        blocks = query_blocks(pairs, sizes, workers)
        assert sorted(p for b in blocks for p in b) == sorted(pairs)
        owner = {}
        for k, block in enumerate(blocks):
            assert block == sorted(block)
            for a, _ in block:
                assert owner.setdefault(a, k) == k          # a query clip's pairs in one block
        cost = [sum(sizes[a] * sizes[b] for a, b in block) for block in blocks]
        assert max(cost) == cost[0] and cost[-1] < cost[0] / 4   # big blocks first, small last
    assert query_blocks([], sizes, 2) == []


def _lexsorted(table):
    """The canonical order the plain way: six keys, most significant last."""
    return table.take(np.lexsort((table.relation, table.place_row, table.place_clip,
                                  np.round(table.distance, 12), table.window_row, table.query_clip)))


@pytest.mark.parametrize("big_ids", [False, True])
def test_the_canonical_order_equals_a_plain_six_key_sort(big_ids):
    """Packed keys (or, with clip ids too big to pack, the six keys), the check that
    skips sorting a table in order, and concat's joining of sorted pieces without a
    sort all give the plain lexsort's order."""
    rng = np.random.default_rng(5 + big_ids)
    n = 5000
    clips = rng.integers(1, 6, n) + ((1 << 40) if big_ids else 0)
    distance = np.round(rng.random(n) * 0.05, 3)         # many ties, broken by place
    table = MatchTable(clips, rng.integers(0, 40, n), rng.integers(1, 6, n), rng.integers(0, 1 << 31, n),
                       rng.integers(1, 9, n), rng.integers(0, 4, n), rng.random(n) + 0.5, distance)
    assert len(table._order_keys()) == (6 if big_ids else 3)     # packed where they fit
    want = _lexsorted(table)
    got = table.sorted()
    assert not table.is_sorted() and got.is_sorted() and got.sorted() is got

    def same(a, b):
        return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in MatchTable.FIELDS)
    assert same(got, want)
    by_clip = [want.take(np.flatnonzero(want.query_clip == c)) for c in np.unique(clips)]
    assert same(MatchTable.concat(by_clip[::-1]), want)       # pieces of distinct query clips
    halves = [table.take(np.arange(0, n, 2)), table.take(np.arange(1, n, 2))]
    assert same(MatchTable.concat(halves), want)               # interleaving pieces: sorted
    swapped = want.take(np.r_[1, 0, np.arange(2, n)])
    assert not swapped.is_sorted() and same(swapped.sorted(), want)


def test_two_dask_workers_give_what_one_gives(planted_states):
    pytest.importorskip("dask.distributed")
    rp = DiscoveryParams().recurrence()
    pairs = [(a, b) for a in planted_states for b in planted_states]
    one, n1, s1 = compute_matches(planted_states, SLOT_TWINS, rp, pairs, workers=1)
    two, n2, s2 = compute_matches(planted_states, SLOT_TWINS, rp, pairs, workers=2)
    assert (n1, s1) == (n2, s2) and len(one) > 0
    for f in MatchTable.FIELDS:
        np.testing.assert_array_equal(getattr(one, f), getattr(two, f))


# ---- the archive ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sources(planted, tmp_path_factory):
    folder = tmp_path_factory.mktemp("planted")
    for clip, _ in planted:
        clip.write(folder / f"{clip.name}.amc")
    shutil.copy(FIXTURES / "60.asf", folder / "60.asf")
    return folder


def _ingest(archive, sources, names):
    report = archive.ingest([sources / f"{n}.amc" for n in names], asf=sources / "60.asf", fps=60)
    assert report.ok and not report.warnings, report.to_dict()


def _strip(families):
    return [[(m["clip"], m["start"], m["end"], m["relation"], round(m["tempo"], 4))
             for m in f["members"]] for f in families]


def test_incremental_discovery_and_removal_equal_discovery_from_scratch(tmp_path, sources):
    names = list(COPIES)
    archive = Archive.init(tmp_path / "archive")
    _ingest(archive, sources, names[:4])
    figures = discover(archive, DiscoveryParams())
    assert figures["clips"] == 4 and figures["families"] >= 1
    _ingest(archive, sources, names[4:])       # ingest keeps the families current
    incremental = family_list(archive)
    assert {m["clip"] for f in incremental for m in f["members"]} >= set(names)
    discover(archive, DiscoveryParams())
    assert _strip(family_list(archive)) == _strip(incremental)
    out = archive.remove("mirror")
    assert out["families"] == "updated"
    after = family_list(archive)
    assert all(m["clip"] != "mirror" for f in after for m in f["members"])
    discover(archive, DiscoveryParams())
    assert _strip(family_list(archive)) == _strip(after)
    archive.close()


def test_a_damaged_or_newer_match_table_is_refused_by_name(tmp_path, sources):
    """A match table that is not one, or from a newer bmsdb: incremental discovery
    says which file and why and changes nothing; ingest still ingests and says the
    families were not updated."""
    from bmsdb.errors import FormatVersionError, StoreError
    from bmsdb.store.match_file import match_path
    archive = Archive.init(tmp_path / "archive")
    _ingest(archive, sources, ["origin", "plain"])
    discover(archive, DiscoveryParams())
    before = family_list(archive)
    path = match_path(archive.root)
    good = path.read_bytes()
    path.write_bytes(b"\x00junk" * 100)
    with pytest.raises(StoreError, match="unreadable match table") as err:
        discover(archive, incremental=True)
    assert str(path) in str(err.value)
    with np.load(io.BytesIO(good)) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    np.savez(path, meta=np.array(json.dumps({**meta, "format_version": 99})), **arrays)
    with pytest.raises(FormatVersionError, match="upgrade bmsdb") as err:
        discover(archive, incremental=True)
    assert str(path) in str(err.value)
    assert family_list(archive) == before
    report = archive.ingest([sources / "mirror.amc"], asf=sources / "60.asf", fps=60)
    assert report.ok and any("families were not updated" in w for w in report.warnings)
    assert family_list(archive) == before
    archive.close()


def test_incremental_refuses_other_parameters(tmp_path, sources):
    archive = Archive.init(tmp_path / "archive")
    _ingest(archive, sources, ["origin", "plain"])
    discover(archive, DiscoveryParams())
    with pytest.raises(ParameterError, match="other parameters"):
        discover(archive, DiscoveryParams(max_deg=10), incremental=True)
    archive.close()


def test_cli_discover_and_families(tmp_path, sources, capsys):
    store = str(tmp_path / "archive")
    assert main(["--store", store, "init"]) == 0
    assert main(["--store", store, "ingest", "--asf", str(sources / "60.asf"), "--fps", "60",
                 *[str(sources / f"{n}.amc") for n in COPIES]]) == 0
    capsys.readouterr()
    assert main(["--store", store, "discover", "--relations", "plain,mirrored,reversed",
                 "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["clips"] == len(COPIES) and figures["families"] >= 1
    assert 0 <= figures["pruned"] < 1
    assert main(["--store", store, "families", "ls", "--min-members", str(len(COPIES)),
                 "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed and all(f["size"] >= len(COPIES) for f in listed)
    assert main(["--store", store, "families", "ls", "--relation", "mirrored"]) == 0
    table = capsys.readouterr().out
    assert "mirrored" in table and str(listed[0]["id"]) in table
    assert main(["--store", store, "families", "show", str(listed[0]["id"]), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown == listed[0]
    assert {m["clip"] for m in shown["members"]} >= set(COPIES)
    assert shown["members"][0]["relation"] == "plain" and shown["members"][0]["distance_deg"] == 0
    with Archive.open(store) as archive:
        assert family(archive, shown["id"])["size"] == shown["size"]
    # errors: one line, non-zero, nothing changed
    assert main(["--store", store, "families", "show", "999"]) == 2
    assert "no family 999" in capsys.readouterr().err
    assert main(["--store", store, "discover", "--relations", "sideways"]) == 2
    assert "unknown relation 'sideways'" in capsys.readouterr().err
    assert main(["--store", store, "discover", "--tempo", "2-0.5"]) == 2
    capsys.readouterr()
    assert main(["--store", store, "families", "ls", "--json"]) == 0
    # the refused runs left the stored families as they were
    assert [f for f in json.loads(capsys.readouterr().out) if f["size"] >= len(COPIES)] == listed


def test_parameters_and_tables():
    assert [r.code for r in RELATION_TABLE] == [0, 1, 2, 3]
    for r in RELATION_TABLE:           # the code is what composition relies on
        assert r.code == 2 * r.mirrored + r.reversed
    assert compose_relations(RELATIONS["mirrored"].code, RELATIONS["reversed"].code) == \
        RELATIONS["mirrored-reversed"].code
    assert parse_relations("reversed, plain") == ("plain", "reversed")
    with pytest.raises(ParameterError):
        DiscoveryParams(min_length=0.05)
    with pytest.raises(ParameterError):
        DiscoveryParams(max_deg=200)
    with pytest.raises(ParameterError):
        RecurrenceParams(window=2)
    with pytest.raises(ParameterError, match="divided by a whole number"):
        DiscoveryParams(rate=12)
    assert DiscoveryParams(rate=10).step == 3 and DiscoveryParams(rate=10).recurrence().window == 11
    with pytest.raises(ParameterError, match="--rate 30"):
        DiscoveryParams(min_length=0.25, rate=10)
    assert DiscoveryParams(min_length=0.25, rate=30).recurrence().window == 8
    assert DiscoveryParams.from_dict(DiscoveryParams().to_dict()) == DiscoveryParams()


def test_a_match_table_of_format_1_is_read_as_matched_at_30_hz(tmp_path, sources):
    """Format 1 (before the rate was a parameter) had rows at 30 Hz and no rate in its
    parameters: incremental discovery goes on at 30 Hz and gives what a 30 Hz run from
    scratch gives."""
    from bmsdb.discovery import last_run
    from bmsdb.store.match_file import match_path
    archive = Archive.init(tmp_path / "archive")
    _ingest(archive, sources, ["origin", "plain", "mirror"])
    discover(archive, DiscoveryParams(rate=30.0))
    path = match_path(archive.root)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    old = {k: v for k, v in meta["parameters"].items() if k != "rate"}
    np.savez(path, meta=np.array(json.dumps({**meta, "format_version": 1, "parameters": old})),
             **arrays)
    _ingest(archive, sources, ["backwards"])          # incremental, from the format-1 table
    incremental = family_list(archive)
    assert last_run(archive)["parameters"]["rate"] == 30.0
    assert {m["clip"] for f in incremental for m in f["members"]} >= {"origin", "backwards"}
    discover(archive, DiscoveryParams(rate=30.0))
    assert _strip(family_list(archive)) == _strip(incremental)
    archive.close()
