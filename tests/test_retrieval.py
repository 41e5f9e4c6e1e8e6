"""Motifs and indexes kept with an archive: stored on ingest, listed, queried,
removed, rebuilt; a stale index is noticed. On SQLite and on PostgreSQL."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from bmsdb.archive import Archive
from bmsdb.errors import ParameterError, StoreError
from bmsdb.index import PoseIndex, split_id
from bmsdb.retrieval import clips_with_motif, like_query, motif_query, phrase_query
from bmsdb.store.models import Descriptor, MotifLabel, Segment
from bmsdb_cli.main import main
from conftest import FIXTURES
from test_archive_support import BMSDB, SHEET, db_url, pg_url  # noqa: F401

CLIPS = ("07_01", "09_06", "60_10")


def copy_clips(target):
    """The fixture clips, and the walk's mirror image as 07_90."""
    import bmsdb
    target.mkdir()
    for name in CLIPS:
        (target / f"{name}.amc").write_bytes((FIXTURES / f"{name}.amc").read_bytes())
        subject = name.split("_")[0]
        (target / f"{subject}.asf").write_bytes((FIXTURES / f"{subject}.asf").read_bytes())
    bmsdb.read_clip(FIXTURES / "07_01.amc").mirrored().write_amc(target / "07_90.amc")
    return target


@pytest.fixture
def archive(tmp_path, db_url):  # noqa: F811
    with Archive.init(tmp_path / "archive", db_url=db_url) as a:
        report = a.ingest([copy_clips(tmp_path / "in")], meta=SHEET)
        assert report.ok and len(report.ingested) == 4 and not report.warnings
        yield a


def catalogue_rows(archive):
    with archive.catalogue.session() as s:
        return {r.id: r.name for r in archive.catalogue.list_clips()}, \
            s.query(Segment).count(), s.query(MotifLabel).count(), s.query(Descriptor).count()


def test_ingest_stores_motifs_and_builds_the_index(archive):
    clips, segments, labels, descriptors = catalogue_rows(archive)
    assert segments >= 4 and labels >= 1 and descriptors == segments + 4
    walks = {w["clip"] for w in clips_with_motif(archive, "anti_phase")}
    assert walks >= {"07_01", "07_90"} and "60_10" not in walks   # gait is; salsa is not
    hits = motif_query(archive, "anti_phase")
    assert [h["score"] for h in hits] == sorted((h["score"] for h in hits), reverse=True)
    assert all(0 < h["score"] <= 1 for h in hits)
    status = archive.index_status()
    assert status["exists"] and not status["stale"] and status["clips"] == 4
    # faiss ids are catalogue ids
    pose = PoseIndex.open(archive.index_folder)
    import faiss
    ids = faiss.vector_to_array(pose.index.id_map) if hasattr(pose.index, "id_map") else None
    assert set(np.unique(split_id(ids)[0])) == set(clips)
    assert set(pose.entries) == set(clips)


def test_a_motif_query_places_each_label_in_its_clips_segments_in_a_few_statements(archive):
    """Each hit's segment is the label's place among its clip's segments, as a
    lookup clip by clip finds it, and the statements sent do not grow with the
    clips (a query a clip was 0.6 s of ``ls --motif`` on 1,458 real clips)."""
    from sqlalchemy import event
    from bmsdb.store.motif_rows import labels_of_motif, segments_of
    statements = []

    def count(conn, cursor, statement, *rest):
        statements.append(statement)

    for motif in ("path_repetition", "stillness", "anti_phase"):
        statements.clear()
        event.listen(archive.catalogue.engine, "before_cursor_execute", count)
        try:
            hits = motif_query(archive, motif)
        finally:
            event.remove(archive.catalogue.engine, "before_cursor_execute", count)
        with archive.catalogue.session() as session:
            expected = []
            for label, name, _ in labels_of_motif(session, motif):
                ids = [seg.id for seg in segments_of(session, label.clip_id)]
                expected.append((name, ids.index(label.segment_id) if label.segment_id in ids else None))
        assert [(h["clip"], h["segment"]) for h in hits] == expected, motif
        assert any(place is not None for _, place in expected)
        if len({name for name, _ in expected}) >= 2:
            assert len(statements) <= 3, statements


def test_phrase_query_over_the_archive(archive):
    # hits within 20° and apart (the K best, whatever their distance, is the
    # default now: the far ones are other phrases, not this test's subject)
    hits = phrase_query(archive, "07_01", 20, 85, reflected=True, tempo=(0.8, 1.25),
                        max_deg=20.0, spacing=None)
    # the walk's mirror holds the phrase mirrored exactly, in its very place
    assert hits[0].clip == "07_90" and abs(hits[0].start - 20) <= 4 and hits[0].score > 0.9999
    assert all(abs(((h.start - 20) / 130) % 1 - 0.5) < 0.15 for h in hits if h.clip == "07_01")
    plain = phrase_query(archive, "07_01", 20, 85, max_deg=20.0, spacing=None)
    assert all(h.clip != "07_90" or abs(((h.start - 20) / 130) % 1 - 0.5) < 0.15 for h in plain)
    with pytest.raises(ParameterError):
        phrase_query(archive, "07_01", 300, 400)          # past the end of the clip


def test_a_mapped_pose_index_answers_as_the_loaded_one(archive):
    """What the server opens (states and an IVF index's lists memory-mapped from
    their files) gives the same searches and phrase hits as the index read whole."""
    archive.rebuild_index(factory="IVF4,Flat")
    loaded = archive.open_pose_index()
    mapped = archive.open_pose_index(mapped=True)
    assert mapped.factory == loaded.factory == "IVF4,Flat"
    assert isinstance(mapped.states, np.memmap) and not isinstance(loaded.states, np.memmap)
    np.testing.assert_array_equal(mapped.states, loaded.states)
    queries = loaded.embeddings()[::40]
    for exact in (True, False):
        d1, i1 = loaded.search(queries, 20, exact=exact)
        d2, i2 = mapped.search(queries, 20, exact=exact)
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_allclose(d1, d2)
    for exact in (True, False):
        a = phrase_query(archive, "07_01", 20, 85, reflected=True, index=loaded, exact=exact)
        b = phrase_query(archive, "07_01", 20, 85, reflected=True, index=mapped, exact=exact)
        assert [(h.clip, h.start, h.end) for h in a] == [(h.clip, h.start, h.end) for h in b]
        assert a and a[0].clip == "07_90"


def test_like_query(archive):
    near = like_query(archive, "07_01", top=3)
    assert [n["clip"] for n in near][0] == "07_90"       # its mirror: the same motifs
    assert near[0]["distance"] < 1e-3 < near[1]["distance"]
    seg = like_query(archive, "60_10", segment=0, top=3)
    assert seg and all("segment" in s for s in seg)
    with pytest.raises(ParameterError):
        like_query(archive, "60_10", segment=99)


def test_index_life_cycle(archive):
    before = archive.index_status()
    archive.remove("09_06")
    after = archive.index_status()
    assert not after["stale"] and after["clips"] == 3 and after["ntotal"] < before["ntotal"]
    assert not clips_with_motif(archive, "anti_phase") or \
        all(w["clip"] != "09_06" for w in clips_with_motif(archive, "anti_phase"))
    # the catalogue changes behind the index's back: noticed, refused, rebuilt
    with archive.catalogue.session() as s:
        from sqlalchemy import delete
        from bmsdb.store.models import Clip
        s.execute(delete(Clip).where(Clip.name == "60_10"))
        s.commit()
    stale = archive.index_status()
    assert stale["stale"] and "3" in stale["reason"] and "2" in stale["reason"]
    with pytest.raises(StoreError, match="out of date"):
        phrase_query(archive, "07_01", 20, 85)
    report = archive.check()
    kinds = {p.kind for p in report.problems}
    assert "stale-index" in kinds and not report.ok
    repaired = archive.check(repair=True)
    # the file whose row went is adopted again, analysed again, and indexed again
    kinds = {p.kind: p for p in repaired.problems}
    assert kinds["orphan-file"].repaired and kinds["missing-motifs"].repaired
    assert kinds["stale-index"].repaired and repaired.ok
    assert not archive.index_status()["stale"] and archive.index_status()["clips"] == 3
    assert archive.check().ok
    fresh = archive.rebuild_index()
    assert fresh["clips"] == 3 and not fresh["stale"]


def test_cli_query_and_index_commands(archive, tmp_path, db_url, capsys):  # noqa: F811
    """As processes on SQLite; on PostgreSQL the same commands run in this process
    (the catalogue differs, the process around the command does not, and each
    process start costs more than a second of imports)."""
    store = str(archive.root)

    def run(*args):
        argv = ["--store", store, *args]
        if db_url is None:
            return subprocess.run(BMSDB + argv, capture_output=True, text=True)
        capsys.readouterr()
        code = main(argv)
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(argv, code, out, err)

    done = run("query", "phrase", "07_01", "--from", "0.2", "--to", "0.7", "--reflected", "--json")
    assert done.returncode == 0, done.stderr
    hits = json.loads(done.stdout)["hits"]
    assert hits and set(hits[0]) == {"clip", "start", "end", "score", "distance_deg",
                                     "reflected", "reversed", "tempo"}
    assert all(h["reflected"] for h in hits)
    stored = run("query", "phrase", "07_01", "--from", "0.2", "--to", "0.7", "--reflected",
                 "--footing", "heading", "--json")
    assert stored.returncode == 0 and json.loads(stored.stdout)["hits"][0]["clip"] == "07_90"
    bad = run("query", "phrase", "07_01", "--from", "0.2", "--to", "0.7", "--footing", "sideways")
    assert bad.returncode != 0 and "footing" in bad.stderr
    motif = json.loads(run("query", "motif", "anti_phase", "--json").stdout)
    assert {"07_01", "07_90"} <= {h["clip"] for h in motif["hits"]}
    listed = json.loads(run("ls", "--motif", "anti_phase", "--json").stdout)
    assert {r["name"] for r in listed} >= {"07_01", "07_90"}
    like = run("query", "like", "07_01", "--json")
    assert like.returncode == 0 and json.loads(like.stdout)["hits"]
    status = run("index", "status", "--json")
    assert status.returncode == 0 and json.loads(status.stdout)["stale"] is False
    rebuilt = run("index", "rebuild", "--json")
    assert rebuilt.returncode == 0 and json.loads(rebuilt.stdout)["clips"] == 4
    stored = json.loads(run("motifs", "07_01", "--json").stdout)
    assert stored["clip"] == "07_01" and any(m["motif"] == "anti_phase" for m in stored["motifs"])
    bad = run("query", "phrase", "07_01", "--start", "10")
    assert bad.returncode == 2 and "--end" in bad.stderr
    png = tmp_path / "cross.png"
    cross = run("cross", "07_01", "09_06", "-o", str(png), "--npz", str(tmp_path / "c.npz"))
    assert cross.returncode == 0 and png.stat().st_size > 1000
    data = np.load(tmp_path / "c.npz")
    assert data["Z"].shape == (316, 141) and data["Zs"].shape == (316, 141)
