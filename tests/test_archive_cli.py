"""The archive commands as a user runs them: output, JSON, exit codes, bad input,
--strict, and all of the shared CMU clips."""
from __future__ import annotations

import json
import shutil

import pytest

import bmsdb
from bmsdb_cli.main import main
from conftest import FIXTURES
from test_archive_support import (SHEET, copy_fixtures, damage_line, folder_digest, run_cli,
                                  same_bits)


@pytest.fixture
def cli(capsys):
    def run(*args):
        code = main([str(a) for a in args])
        out, err = capsys.readouterr()
        return code, out, err
    return run


@pytest.fixture
def store(tmp_path, cli):
    root = tmp_path / "archive"
    code, out, _ = cli("--store", root, "init", "--json")
    assert code == 0 and json.loads(out)["schema_revision"] == "0004"
    return root


@pytest.fixture
def damaged(tmp_path):
    """Real clips damaged four ways, with the line each error must name."""
    folder = copy_fixtures(tmp_path / "damaged", clips=())
    for subject in ("05", "07", "09"):
        shutil.copy(FIXTURES / f"{subject}.asf", folder)
    return {
        damage_line(FIXTURES / "05_11.amc", folder / "05_91.amc", 199, lambda _: None):
            (198, "truncated"),  # the last line left
        damage_line(FIXTURES / "07_01.amc", folder / "07_91.amc", 10,
                    lambda s: s.rsplit(" ", 1)[0] + "\n"): (10, "needs 3 values, got 2"),
        damage_line(FIXTURES / "09_06.amc", folder / "09_92.amc", 20,
                    lambda s: "lfemurx" + s[s.index(" "):]): (20, "not in the skeleton"),
        damage_line(FIXTURES / "07_01.amc", folder / "07_93.amc", 30,
                    lambda s: s.rsplit(" ", 1)[0] + " nan\n"): (30, "not a finite number"),
    }


def test_the_commands_together(cli, store, tmp_path):
    clips = copy_fixtures(tmp_path / "in")
    code, out, _ = cli("--store", store, "ingest", clips, "--meta", SHEET, "--json")
    report = json.loads(out)
    assert code == 0 and report["ok"] and [c["clip"] for c in report["ingested"]] == [
        "05_11", "07_01", "09_06"]

    code, out, _ = cli("--store", store, "ls", "--json")
    rows = json.loads(out)
    assert code == 0 and [r["name"] for r in rows] == ["05_11", "07_01", "09_06"]
    code, out, _ = cli("--store", store, "ls", "--where", "subject=9")
    assert code == 0 and "09_06" in out and "07_01" not in out and "run" in out
    code, out, _ = cli("--store", store, "ls", "--where", "description=walk", "--json")
    assert [r["name"] for r in json.loads(out)] == ["07_01"]

    code, out, _ = cli("--store", store, "show", "07_01", "--json")
    shown = json.loads(out)
    assert code == 0 and shown["frames"] == 316 and shown["metadata"]["description"] == "walk"
    code, out, _ = cli("--store", store, "show", "07_01")
    assert "metadata.description" in out and "clips/07_01.h5" in out

    # every CLIP argument takes an archive clip name
    code, out, _ = cli("--store", store, "info", "09_06", "--json")
    assert code == 0 and json.loads(out)["frames"] == 141

    exported = tmp_path / "walk.amc"
    code, _, err = cli("--store", store, "export", "07_01", "-o", exported, "--mirrored")
    assert code == 0 and "316 frames" in err
    mirrored = bmsdb.read_clip(exported, asf=FIXTURES / "07.asf")
    assert same_bits(mirrored.motion.values,
                     bmsdb.read_clip(FIXTURES / "07_01.amc").mirrored().motion.values)

    code, _, err = cli("--store", store, "rm", "09_06")
    assert code == 0 and "removed 09_06" in err
    code, out, _ = cli("--store", store, "check", "--json")
    assert code == 0 and json.loads(out) | {"problems": []} == json.loads(out)
    assert json.loads(out)["clips"] == 2


def test_bad_files_are_reported_and_the_good_ones_land(cli, store, tmp_path, damaged):
    good = copy_fixtures(tmp_path / "good")
    code, out, err = cli("--store", store, "ingest", good, *damaged, "--json")
    report = json.loads(out)
    assert code == 1 and not report["ok"] and len(report["ingested"]) == 3
    failed = {f["file"]: f for f in report["failed"]}
    assert set(failed) == {str(p) for p in damaged}
    for path, (line, reason) in damaged.items():
        assert failed[str(path)]["line"] == line and reason in failed[str(path)]["message"]
        assert f"{path}:{line}: " in err  # file, line, reason on stderr
    code, out, _ = cli("--store", store, "ls", "--json")
    assert sorted(r["name"] for r in json.loads(out)) == ["05_11", "07_01", "09_06"]
    assert cli("--store", store, "check")[0] == 0


def test_strict_leaves_the_archive_byte_for_byte(cli, store, tmp_path, damaged):
    assert cli("--store", store, "ingest", FIXTURES / "07_01.amc")[0] == 0
    before = folder_digest(store)
    good = copy_fixtures(tmp_path / "good", clips=("05_11", "09_06"))
    bad = next(iter(damaged))
    code, out, err = cli("--store", store, "ingest", good, bad, "--strict")
    assert code == 1 and "nothing was ingested" in out and f"{bad}:198" in err
    assert "1 of 3 files failed" in err
    assert folder_digest(store) == before
    code, out, _ = cli("--store", store, "ingest", good, "--strict", "--json")
    assert code == 0 and len(json.loads(out)["ingested"]) == 2


def test_nothing_to_ingest_is_a_clear_error(cli, store, tmp_path):
    (tmp_path / "empty").mkdir()
    code, _, err = cli("--store", store, "ingest", tmp_path / "empty")
    assert code == 3 and "no motion files (*.amc" in err
    code, _, err = cli("--store", store, "ingest", tmp_path / "absent")
    assert code == 3 and "no such file or folder" in err


def test_a_clip_without_its_skeleton_is_reported(cli, store, tmp_path):
    lonely = tmp_path / "lonely" / "07_01.amc"
    lonely.parent.mkdir()
    shutil.copy(FIXTURES / "07_01.amc", lonely)
    code, _, err = cli("--store", store, "ingest", lonely)
    assert code == 1 and "no skeleton for this AMC" in err
    assert cli("--store", store, "ingest", lonely, "--asf", FIXTURES / "07.asf")[0] == 0


def test_usage_errors(cli, store, tmp_path, monkeypatch):
    assert cli("--store", store, "ls", "--where", "subject")[0] == 2
    assert cli("--store", tmp_path / "other", "init", "--quaternions", "float16")[0] == 2
    assert not (tmp_path / "other" / "archive.json").exists()
    assert cli("--store", store, "show", "nonesuch")[0] == 3
    assert cli("--store", tmp_path / "none", "ls")[0] == 3
    monkeypatch.setenv("BMSDB_STORE", str(store))
    code, out, _ = cli("ls", "--json")
    assert code == 0 and json.loads(out) == []


def test_check_exit_codes_and_repair_output(cli, store, tmp_path):
    assert cli("--store", store, "ingest", copy_fixtures(tmp_path / "in"))[0] == 0
    (store / "clips" / "09_06.h5").unlink()
    (store / "tmp" / "clip-x.h5.part").write_bytes(b"")
    code, out, _ = cli("--store", store, "check")
    assert code == 4 and "NOT consistent" in out and "missing-file" in out
    code, out, _ = cli("--store", store, "check", "--repair")
    assert code == 0 and "dropped the catalogue row" in out and "deleted" in out
    assert cli("--store", store, "check")[0] == 0


@pytest.mark.slow
def test_all_shared_clips_ingest_with_the_cmu_index(tmp_path, shared_cmu):
    store = tmp_path / "archive"
    run_cli("init", store=store, check=True)
    run_cli("ingest", shared_cmu, "--meta", shared_cmu / "cmu-mocap-index.tsv",
            "--workers", "2", store=store, check=True)
    rows = json.loads(run_cli("ls", "--json", store=store, check=True).stdout)
    assert len(rows) == 34 == len(list(shared_cmu.glob("*.amc")))
    for row in rows:
        assert row["fps"] == (60.0 if row["name"].split("_")[0] in ("60", "61") else 120.0)
    from bmsdb.archive import Archive
    with Archive.open(store) as archive:
        for name in ("60_01", "13_29"):
            original = bmsdb.read_clip(shared_cmu / f"{name}.amc",
                                       meta=shared_cmu / "cmu-mocap-index.tsv")
            back = archive.load_clip(name)
            assert same_bits(back.motion.values, original.motion.values)
            assert same_bits(back.quaternions, original.quaternions)
            assert back.fps == original.fps
        assert archive.check().ok
