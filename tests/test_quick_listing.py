"""``bmsdb ls`` reads a current SQLite catalogue with the standard library's
sqlite3 (bmsdb/store/sqlite_listing.py): its rows must be exactly what the
catalogue's SQLAlchemy query gives, for every kind of condition, and it must
step aside (None) whenever the full path has something to do or to say."""
from __future__ import annotations

import os
import shutil
import sqlite3

import pytest

from bmsdb.archive import Archive
from bmsdb.errors import ParameterError, StoreError
from bmsdb.listing import list_clips
from bmsdb.store import sqlite_listing
from bmsdb.store.catalogue import WHERE_COLUMNS
from bmsdb.store.folder import SQLITE_NAME, ArchiveFolder
from conftest import FIXTURES

BVH_FIXTURES = FIXTURES.parent / "bvh"

CONDITIONS = [
    [], [("name", "07_01")], [("clip", "09_06")], [("subject", "7")], [("subject", "no one")],
    [("fps", "120")], [("fps", "120.0")], [("frames", "316")], [("id", "2")],
    [("duration", "2.6333333333333333")], [("format", "amc")], [("format", "bvh")],
    [("skeleton", "07")], [("rig", "cmu")], [("description", "walk")],
    [("subject_description", "walking")], [("description", "walk"), ("subject", "7")],
    [("description", "walk"), ("subject", "8")], [("no_such_key", "x")],
    [("name", "07_01\x00")], [("key\x00", "x")], [("frames", str(1 << 70))],
    [("id", str(-(1 << 63)))], [("trial", "1")], [("name", "07_01"), ("name", "09_06")],
    [("a.b", "x")], [("ünïcode", "x")], [("description", "")],
    [('say "hi"', "x")], [("$.description", "walk")], [("description", "WALK")],
]


@pytest.fixture(scope="module")
def archive_store(tmp_path_factory):
    store = tmp_path_factory.mktemp("listing") / "archive"
    sources = [FIXTURES / "07_01.amc", FIXTURES / "09_06.amc", FIXTURES / "05_11.amc"]
    sources += sorted(BVH_FIXTURES.glob("*.bvh"))[:1]
    with Archive.init(store) as archive:
        assert archive.ingest(sources, meta=FIXTURES / "cmu-mocap-index.tsv").ok
    return store


def full_path(store, where):
    with Archive.open(store) as archive:
        return archive.list_clips(where)


def quick_path(store, where):
    folder = ArchiveFolder.load(store)
    return sqlite_listing.list_clips(folder.root / SQLITE_NAME, folder.archive_id, where)


def test_the_same_keys_are_columns_in_both_paths():
    assert set(sqlite_listing.COLUMNS) == set(WHERE_COLUMNS)


@pytest.mark.parametrize("where", CONDITIONS, ids=repr)
def test_the_quick_listing_equals_the_catalogues(archive_store, where):
    quick = quick_path(archive_store, where)
    assert quick is not None
    assert quick == full_path(archive_store, where)


def test_the_conditions_select_something_and_rows_carry_their_metadata(archive_store):
    everything = quick_path(archive_store, [])
    assert len(everything) == 4 and {r["format"] for r in everything} == {"amc", "bvh"}
    walk = quick_path(archive_store, [("description", "walk")])
    assert [r["name"] for r in walk] == ["07_01"]
    assert walk[0]["metadata"]["subject_description"] and walk[0]["subject"] == "7"


@pytest.mark.parametrize("where, error", [
    ([("fps", "fast")], "takes a number"), ([("", "x")], "non-empty KEY"),
    ([("name", "x")] * 101, "at most 100"),
])
def test_a_condition_the_catalogue_refuses_is_left_to_it(archive_store, where, error):
    assert quick_path(archive_store, where) is None
    with pytest.raises(ParameterError, match=error):
        list_clips(archive_store, where)


def edited_copy(archive_store, folder, *statements: str):
    """A copy of the archive whose catalogue has had these SQL statements run."""
    shutil.copytree(archive_store, folder)
    conn = sqlite3.connect(folder / SQLITE_NAME)
    with conn:
        for statement in statements:
            conn.execute(statement)
    conn.close()
    return folder


def test_an_older_catalogue_is_left_to_the_archive_which_migrates_it(archive_store, tmp_path):
    # 0004 only added tables: without them, and marked 0003, the catalogue is as a
    # real 0003 one (alembic would otherwise create them again)
    store = edited_copy(archive_store, tmp_path / "old",
                        "UPDATE alembic_version SET version_num = '0003'",
                        *(f"DROP TABLE {t}" for t in ("family_members", "families",
                                                      "discovery_runs")))
    assert quick_path(store, []) is None
    assert list_clips(store, []) == full_path(archive_store, [])
    assert quick_path(store, []) is not None   # migrated to the head: quick again


def test_another_archives_catalogue_is_refused_by_the_archive(archive_store, tmp_path):
    store = edited_copy(archive_store, tmp_path / "other",
                        "UPDATE archive_info SET value = 'someone-else' WHERE key = 'archive_id'")
    assert quick_path(store, []) is None
    with pytest.raises(StoreError, match="belongs to archive someone-else"):
        list_clips(store, [])


def test_a_folder_this_process_may_not_write_is_left_to_the_full_path(archive_store,
                                                                      monkeypatch):
    """(The full path opens such a SQLite file read-only or immutable.)"""
    monkeypatch.setattr(sqlite_listing.os, "access", lambda path, mode: False)
    assert quick_path(archive_store, []) is None


def test_a_damaged_catalogue_is_explained_by_the_full_path(archive_store, tmp_path):
    store = tmp_path / "damaged"
    shutil.copytree(archive_store, store)
    for debris in store.glob(SQLITE_NAME + "-*"):
        debris.unlink()
    (store / SQLITE_NAME).write_bytes(b"not a database at all" * 100)
    assert quick_path(store, []) is None
    with pytest.raises(StoreError):
        list_clips(store, [])


@pytest.mark.parametrize("where", [[], [("format", "amc")], [("name", "07_01")],
                                   [("description", "walk")], [("subject", "no one")]])
def test_the_quick_motif_listing_equals_the_catalogues(archive_store, where, monkeypatch):
    """``ls --motif`` read with sqlite3 (each label's segment placed by a window
    function) gives the rows the ORM's motif query and listing give, for every
    motif; a motif with labels is answered without opening the archive."""
    from bmsdb.listing import list_clips_with_motif
    from bmsdb.motifs import MOTIFS
    from bmsdb.retrieval import clips_with_motif
    folder = ArchiveFolder.load(archive_store)
    answered, placed = 0, 0
    for motif in MOTIFS:
        with Archive.open(archive_store) as archive:
            rows = archive.list_clips(where)
            having = {e["clip"]: e for e in clips_with_motif(archive, motif)}
        expected = [dict(r, motif=motif, motif_segments=having[r["name"]]["segments"],
                         motif_count=having[r["name"]]["count"],
                         motif_best_score=having[r["name"]]["best_score"])
                    for r in rows if r["name"] in having]
        labels = sqlite_listing.motif_labels(folder.root / SQLITE_NAME, folder.archive_id, motif)
        assert (labels is not None) and (bool(labels) == bool(having))
        with monkeypatch.context() as m:
            if labels:
                m.setattr(Archive, "open", lambda *a, **k: pytest.fail("the archive was opened"))
                answered += 1
            got = list_clips_with_motif(archive_store, motif, where)
        assert got == expected, motif
        placed += sum(len(r["motif_segments"]) for r in got)
    assert answered >= 3
    if not where:
        assert placed >= 3


def test_an_unknown_motif_is_refused_by_the_full_path(archive_store):
    from bmsdb.listing import list_clips_with_motif
    with pytest.raises(ParameterError, match="unknown motif"):
        list_clips_with_motif(archive_store, "moonwalk")
