"""The archive library: ingest, read back, query, remove, export, derived data,
check and repair, with the catalogue on SQLite and on PostgreSQL."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from sqlalchemy import delete

import bmsdb
from bmsdb.archive import Archive
from bmsdb.resolve import load_clip
from bmsdb.errors import FormatVersionError, NotFoundError, ParameterError, StoreError
from bmsdb.store import migrate
from bmsdb.store.models import Clip as ClipRow
from conftest import FIXTURES
from test_archive_support import (FIXTURE_CLIPS, SHEET, copy_fixtures, db_url,  # noqa: F401
                                  distinct_copies, folder_digest, pg_url, same_bits)


@pytest.fixture
def archive(tmp_path, db_url):  # noqa: F811
    with Archive.init(tmp_path / "archive", db_url=db_url) as a:
        yield a


@pytest.fixture
def clips_in(tmp_path):
    """The three fixture clips and their ASFs, copied (fixtures/cmu may hold more)."""
    return copy_fixtures(tmp_path / "in")


@pytest.fixture
def filled(archive, clips_in):
    report = archive.ingest([clips_in], meta=SHEET)
    assert report.ok and len(report.ingested) == 3
    return archive


def expected_metadata(name: str) -> dict:
    row = bmsdb.read_metadata_sheet(SHEET)[name]
    return {k: v for k, v in row.items() if k not in ("trial_id", "framerate")}


def test_ingest_reads_back_bit_identical(filled, fixtures_dir):
    for name in FIXTURE_CLIPS:
        original = bmsdb.read_clip(fixtures_dir / f"{name}.amc", meta=SHEET)
        back = filled.load_clip(name)
        assert same_bits(back.motion.values, original.motion.values)
        assert same_bits(back.quaternions, original.quaternions)
        assert same_bits(back.translation, original.translation)
        assert back.motion.layout == original.motion.layout
        assert back.fps == original.fps and back.frames == original.frames
        assert back.skeleton.names == original.skeleton.names
        assert back.metadata == expected_metadata(name)
        assert back.to_amc_text() == original.to_amc_text()


def test_catalogue_rows(filled):
    rows = filled.list_clips()
    assert [r["name"] for r in rows] == sorted(FIXTURE_CLIPS)  # input order, stable ids
    assert [r["id"] for r in rows] == [1, 2, 3]
    walk = next(r for r in rows if r["name"] == "07_01")
    assert walk["subject"] == "7" and walk["fps"] == 120.0 and walk["frames"] == 316
    assert walk["skeleton"] == "07" and walk["metadata"]["description"] == "walk"
    assert abs(walk["duration_s"] - 316 / 120) < 1e-6
    shown = filled.describe("07_01")
    assert shown["h5_path"] == "clips/07_01.h5" and len(shown["bones"]) == 31
    assert len(shown["content_sha256"]) == 64 and shown["quaternions"] == "none"
    assert shown["ingested_at"].endswith("+00:00")


def test_reingesting_the_same_content_is_a_no_op(filled, clips_in):
    before = folder_digest(filled.root / "clips"), filled.list_clips()
    report = filled.ingest([clips_in], meta=SHEET)
    assert report.ok and not report.ingested and len(report.skipped) == 3
    assert (folder_digest(filled.root / "clips"), filled.list_clips()) == before


def test_where_takes_columns_and_metadata_as_plain_data(filled):
    names = lambda where: [r["name"] for r in filled.list_clips(where)]  # noqa: E731
    assert names([("subject", "7")]) == ["07_01"]
    assert names([("fps", "120"), ("description", "run")]) == ["09_06"]
    assert names([("frames", "591")]) == ["05_11"]
    assert names([("name", "05_11' OR '1'='1")]) == []  # a value, never SQL
    assert names([("description", "x' OR 1=1 --")]) == []
    assert names([("no such key", "walk")]) == []
    with pytest.raises(ParameterError):
        filled.list_clips([("fps", "fast")])


def test_frame_rate_from_the_sheet_or_the_caller(archive, tmp_path, fixtures_dir):
    sheet = tmp_path / "sheet.tsv"
    sheet.write_text("trial_id\tframerate\tnote\n07_01\t60\tslow one\n")
    report = archive.ingest([fixtures_dir / "07_01.amc", fixtures_dir / "09_06.amc"],
                            meta=sheet)
    assert report.ok
    rows = {r["name"]: r for r in archive.list_clips()}
    assert rows["07_01"]["fps"] == 60.0 and rows["07_01"]["metadata"] == {"note": "slow one"}
    assert rows["09_06"]["fps"] == 120.0 and rows["09_06"]["metadata"] == {}
    archive.remove("09_06")
    assert archive.ingest([fixtures_dir / "09_06.amc"], fps=30).ok
    assert archive.load_clip("09_06").fps == 30.0
    for bad in (0, -1, float("nan")):
        with pytest.raises(ParameterError):
            archive.ingest([fixtures_dir / "05_11.amc"], fps=bad)


def test_removed_ids_are_never_reused(filled, fixtures_dir):
    path = filled.clip_path("09_06")
    assert filled.remove("09_06")["id"] == 3 and not path.exists()
    with pytest.raises(NotFoundError):
        filled.load_clip("09_06")
    with pytest.raises(NotFoundError):
        filled.remove("09_06")
    filled.ingest([fixtures_dir / "09_06.amc"])
    assert filled.list_clips([("name", "09_06")])[0]["id"] == 4
    assert filled.check().ok


def test_names_and_contents_are_unique(filled, tmp_path, fixtures_dir):
    other = tmp_path / "other" / "07_01.amc"  # same name, different motion
    other.parent.mkdir()
    shutil.copy(fixtures_dir / "07.asf", other.parent)
    other.write_bytes(b"# changed\n" + (fixtures_dir / "07_01.amc").read_bytes())
    twin = tmp_path / "other" / "07_77.amc"  # same bytes, other name
    shutil.copy(fixtures_dir / "07_01.amc", twin)
    report = filled.ingest([other, twin])
    assert [f["file"] for f in report.failed] == [str(other)]
    assert "already archived" in report.failed[0]["message"]
    assert report.skipped[0]["file"] == str(twin) and "07_01" in report.skipped[0]["reason"]
    assert len(filled.list_clips()) == 3


def test_export_writes_the_clip_and_its_mirror(filled, tmp_path, fixtures_dir):
    original = bmsdb.read_clip(fixtures_dir / "07_01.amc")
    out = tmp_path / "out.amc"
    filled.export("07_01", out)
    assert same_bits(bmsdb.read_clip(out, asf=fixtures_dir / "07.asf").motion.values,
                     original.motion.values)
    filled.export("07_01", out, mirrored=True)
    assert same_bits(bmsdb.read_clip(out, asf=fixtures_dir / "07.asf").motion.values,
                     original.mirrored().motion.values)


def test_load_clip_by_name_through_the_clip_api(filled):
    clip = load_clip("09_06", store=filled.root)
    assert clip.name == "09_06" and clip.frames == 141
    with pytest.raises(NotFoundError):
        load_clip("nonesuch", store=filled.root)


def test_derived_data_through_the_archive(filled):
    clip = filled.load_clip("07_01")
    params = {"joints": "paper", "tile": 512}
    assert filled.get_derived(clip, "motifs", params) is None
    filled.put_derived(clip, "motifs", params, {"intervals": np.arange(6).reshape(3, 2)})
    assert filled.get_derived("07_01", "motifs", params)["intervals"].tolist() == [
        [0, 1], [2, 3], [4, 5]]
    assert [d["kind"] for d in filled.describe("07_01")["derived"]] == ["motifs"]
    assert filled.check().ok  # derived data is not part of the payload
    filled.remove("07_01")
    with pytest.raises(NotFoundError):
        filled.get_derived("07_01", "motifs", params)


def test_check_finds_and_repairs_what_is_safe(filled):
    root = filled.root
    # a row whose file is gone
    filled.clip_path("05_11").unlink()
    # a file whose row is gone (an ingest that died between rename and commit)
    with filled.catalogue.session() as s:
        s.execute(delete(ClipRow).where(ClipRow.name == "09_06"))
        s.commit()
    # a stray file under a name it does not hold, and debris in tmp/
    shutil.copy(root / "clips" / "07_01.h5", root / "clips" / "stray.h5")
    (root / "tmp" / "clip-dead.h5.part").write_bytes(b"half a file")

    report = filled.check()
    kinds = sorted(p.kind for p in report.problems)
    # the index was built from the catalogue before the damage: it is stale too
    assert kinds == ["missing-file", "orphan-file", "orphan-file", "stale-index", "temp-file"]
    assert not report.ok and report.verified == 1

    repaired = filled.check(repair=True)
    actions = {p.path: p.action for p in repaired.problems if p.kind != "missing-motifs"}
    assert repaired.ok
    # the adopted clip lost its motif rows with its catalogue row: analysed again
    assert [(p.kind, p.clip) for p in repaired.problems if p.kind == "missing-motifs"] == [
        ("missing-motifs", "09_06")]
    assert actions["clips/05_11.h5"] == "dropped the catalogue row"
    assert actions["clips/09_06.h5"].startswith("adopted")
    assert actions["clips/stray.h5"].startswith("quarantined")
    assert actions["tmp/clip-dead.h5.part"] == "deleted"
    assert (root / "quarantine" / "stray.h5").exists()
    assert filled.check().ok and not filled.check().problems
    assert [r["name"] for r in filled.list_clips()] == ["07_01", "09_06"]
    adopted = filled.list_clips([("name", "09_06")])[0]
    assert adopted["subject"] == "9" and adopted["metadata"] == expected_metadata("09_06")


def test_check_reports_damaged_files_and_leaves_them(filled):
    import h5py
    with h5py.File(filled.clip_path("07_01"), "r+") as h5:
        h5["motion/mantissa"][0, 0] += 1
    report = filled.check(repair=True)
    assert [(p.kind, p.clip, p.repaired) for p in report.problems] == [
        ("unreadable", "07_01", False)]
    assert "payload hash" in report.problems[0].detail and not report.ok


def test_a_batch_whose_commit_fails_commits_its_other_clips_one_by_one(
        archive, tmp_path, monkeypatch):
    """Finished clips are committed together; when that transaction fails, each
    clip is committed alone, so only the clip at fault is reported failed."""
    from bmsdb.archive import IngestReport, prepare_clip_file
    copies = distinct_copies("09_06", tmp_path / "copies", 3)
    report = IngestReport(files=3)
    jobs = archive._plan(copies, None, {}, {}, report)
    batch = [(job, prepare_clip_file(job)) for job in jobs]
    real_add = type(archive.catalogue).add_clips
    tried = []

    def refuses_the_second(self, session, rows):
        tried.append([row["name"] for row in rows])
        if copies[1].stem in tried[-1]:
            raise StoreError("refused for the test", clip=copies[1].stem)
        return real_add(self, session, rows)

    monkeypatch.setattr(type(archive.catalogue), "add_clips", refuses_the_second)
    archive._commit_each(batch, report)
    names = [p.stem for p in copies]
    assert tried == [names] + [[n] for n in names]     # the batch, then each clip alone
    assert [c["clip"] for c in report.ingested] == [names[0], names[2]]
    assert [f["clip"] for f in report.failed] == [names[1]]
    assert sorted(r["name"] for r in archive.list_clips()) == [names[0], names[2]]
    assert not list(archive.folder.temp_dir.iterdir())   # no file of the batch left aside
    assert not (archive.root / archive.folder.clip_relpath(names[1])).exists()
    monkeypatch.setattr(type(archive.catalogue), "add_clips", real_add)
    archive._update_index(report)
    assert archive.check().ok


def test_crash_between_publishing_and_committing_leaves_an_adoptable_file(
        archive, tmp_path, monkeypatch):
    copies = distinct_copies("09_06", tmp_path / "copies", 4)
    real_add = type(archive.catalogue).add_clips
    calls = []

    def dies_on_third(self, session, rows):     # one worker: a clip a commit
        calls.extend(row["name"] for row in rows)
        if len(calls) == 3:
            raise KeyboardInterrupt  # the process dies here: file published, no commit
        return real_add(self, session, rows)

    monkeypatch.setattr(type(archive.catalogue), "add_clips", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        archive.ingest(copies)
    monkeypatch.setattr(type(archive.catalogue), "add_clips", real_add)
    assert len(archive.list_clips()) == 2
    report = archive.check()
    assert {p.kind for p in report.problems} >= {"orphan-file"}
    assert archive.check(repair=True).ok
    assert len(archive.list_clips()) == 3
    again = archive.ingest(copies)
    assert again.ok and len(again.ingested) == 1 and len(again.skipped) == 3
    assert sorted(r["name"] for r in archive.list_clips()) == [p.stem for p in copies]
    assert archive.check().ok


def test_a_writer_excludes_another(filled, clips_in):
    with filled.folder.write_lock("test"):
        with pytest.raises(StoreError, match="another bmsdb process"):
            filled.ingest([clips_in])
        assert filled.check().writer_active
        with pytest.raises(StoreError):
            filled.check(repair=True)


def test_opening_refuses_what_it_cannot_read(tmp_path, fixtures_dir):
    with pytest.raises(NotFoundError):
        Archive.open(tmp_path / "nothing")
    root = tmp_path / "a"
    Archive.init(root).close()
    config = json.loads((root / "archive.json").read_text())
    (root / "archive.json").write_text(json.dumps(dict(config, format_version=99)))
    with pytest.raises(FormatVersionError):
        Archive.open(root)
    (root / "archive.json").write_text(json.dumps(config))
    with Archive.open(root) as a:
        with a.catalogue.engine.begin() as conn:
            conn.exec_driver_sql("UPDATE alembic_version SET version_num = '9999'")
    with pytest.raises(FormatVersionError, match="newer"):
        Archive.open(root)


def test_a_shared_catalogue_belongs_to_one_archive(tmp_path, pg_url):  # noqa: F811
    Archive.init(tmp_path / "first", db_url=pg_url).close()
    with pytest.raises(StoreError, match="another archive"):
        Archive.init(tmp_path / "second", db_url=pg_url)
    assert not (tmp_path / "second" / "archive.json").exists()
    with Archive.init(tmp_path / "first", db_url=pg_url) as again:  # idempotent
        assert again.info()["schema_revision"] == migrate.head_revision()


def test_init_is_idempotent_and_records_its_settings(tmp_path):
    root = tmp_path / "a"
    with Archive.init(root, quaternions="none") as a:
        assert a.info()["quaternions"] == "none"
    with Archive.init(root) as a:
        assert a.info()["quaternions"] == "none" and a.info()["clips"] == 0
    with pytest.raises(StoreError):
        Archive.init(root, db_url="postgresql://nobody@127.0.0.1:1/none")
    assert json.loads((root / "archive.json").read_text())["catalogue"] is None


def test_a_torn_index_of_an_archive_without_clips_is_repaired(tmp_path):
    """A killed `rm` of the last clip can leave index files that disagree while no
    clip is left: check reports it, repair removes the index, status answers."""
    import numpy as np
    with Archive.init(tmp_path / "a") as archive:
        assert archive.ingest([FIXTURES / "09_06.amc"]).ok
        archive.remove("09_06")
        folder = archive.index_folder
        states = np.load(folder / "pose-states.npy")
        np.save(folder / "pose-states.npy", np.zeros((states.shape[0] + 3,) + states.shape[1:],
                                                     states.dtype))
        found = archive.check()
        assert [p.kind for p in found.problems] == ["stale-index"], found.problems
        repaired = archive.check(repair=True)
        assert repaired.problems[0].action and archive.check().ok
        assert archive.index_status()["exists"] is False


def test_index_status_reads_the_metadata_not_the_index(tmp_path, monkeypatch):
    """A status (what a server asks before every query) must not read the faiss
    file or the states: opening them whole left the server hundreds of MB of heap."""
    import faiss
    with Archive.init(tmp_path / "a") as archive:
        assert archive.ingest([FIXTURES / "09_06.amc", FIXTURES / "07_01.amc"]).ok
        reads = []
        real_read, real_load = faiss.read_index, np.load
        monkeypatch.setattr(faiss, "read_index", lambda *a, **k: reads.append(a[0]) or real_read(*a, **k))
        monkeypatch.setattr(np, "load", lambda *a, **k: reads.append(a[0]) or real_load(*a, **k))
        status = archive.index_status()
        assert status["exists"] and not status["stale"] and status["clips"] == 2
        assert status["ntotal"] > 0 and reads == []
        # the health check behind `check` still opens the files (mapped) to see them whole
        assert archive.check().ok and reads


def test_describe_reads_no_motion(filled, monkeypatch):
    from bmsdb.store import hdf5
    name = filled.list_clips()[0]["name"]
    monkeypatch.setattr(hdf5.ClipFile, "read_motion", lambda self: pytest.fail("motion read"))
    record = filled.describe(name)
    assert record["angle_unit"] in ("deg", "rad") and record["bones"]


def test_describe_reads_a_clip_file_once_until_the_file_changes(tmp_path, monkeypatch):
    """A server asks for the same record over and over: the file's headers are read
    once, and again when the file is replaced (a derived entry added)."""
    from bmsdb.store import hdf5
    opened = []
    real_init = hdf5.ClipFile.__init__
    monkeypatch.setattr(hdf5.ClipFile, "__init__",
                        lambda self, path: opened.append(path) or real_init(self, path))
    with Archive.init(tmp_path / "a") as archive:
        assert archive.ingest([FIXTURES / "09_06.amc"]).ok
        opened.clear()
        first = archive.describe("09_06")
        assert archive.describe("09_06") == first and len(opened) == 1
        archive.put_derived("09_06", "motifs", {"k": 1}, {"intervals": np.arange(4).reshape(2, 2)})
        opened.clear()
        again = archive.describe("09_06")
        assert len(opened) == 1 and len(again["derived"]) == len(first["derived"]) + 1
