"""BVH in the archive (issue 13): a mixed folder (CMU AMC beside iClone and Bandai BVH)
ingests with its format and rig recorded; ``ls --where format=bvh`` lists the BVH
clips; a phrase of the iClone version of CMU 02_01 finds its place in the AMC
version, and mirrored the other foot's step; archive clips export as BVH; bad BVH
files are reported by file and line beside good ones, and ``strict`` changes
nothing.

The mixed archive is built once for the module (an ingest takes seconds).
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.kinematics import joint_centres
from bmsdb.retrieval import phrase_query
from bmsdb.spectra import clip_gait
from conftest import FIXTURES, SHARED_CMU
from test_archive_support import folder_digest
from test_io_bvh import FIXTURE, SHARED_BVH

CMU_FILES = ("02.asf", "02_01.amc", "02_02.amc", "07.asf", "07_01.amc")
BANDAI_FILES = ("dataset-1_walk_normal_001.bvh", "dataset-1_bow_normal_001.bvh")
AMC_CLIPS = {"02_01", "02_02", "07_01"}
BVH_CLIPS = {"002_01", "dataset-1_walk_normal_001", "dataset-1_bow_normal_001"}


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """(archive, folder): CMU AMC files with their ASF, the iClone fixture and two
    Bandai files in one folder, ingested with CMU's metadata sheet."""
    missing = [p for p in [SHARED_CMU / f for f in CMU_FILES]
               + [SHARED_BVH / "bandai" / f for f in BANDAI_FILES] if not p.is_file()]
    if missing:
        pytest.skip(f"shared files are absent: {', '.join(map(str, missing))}")
    root = tmp_path_factory.mktemp("mixed")
    folder = root / "in"
    folder.mkdir()
    for name in CMU_FILES:
        shutil.copy(SHARED_CMU / name, folder)
    for name in BANDAI_FILES:            # CC BY-NC: copied into tmp only, never the project
        shutil.copy(SHARED_BVH / "bandai" / name, folder)
    shutil.copy(FIXTURE, folder)
    archive = Archive.init(root / "store")
    report = archive.ingest([folder], meta=SHARED_CMU / "cmu-mocap-index.tsv")
    assert report.ok and not report.failed and not report.skipped, report.to_dict()
    assert {c["clip"] for c in report.ingested} == AMC_CLIPS | BVH_CLIPS
    yield archive, folder
    archive.close()


def test_the_catalogue_records_format_and_rig(mixed):
    archive, _ = mixed
    rows = {r["name"]: r for r in archive.list_clips()}
    assert set(rows) == AMC_CLIPS | BVH_CLIPS
    for name in AMC_CLIPS:
        assert (rows[name]["format"], rows[name]["rig"]) == ("amc", "acclaim")
        assert rows[name]["fps"] == 120.0 and rows[name]["metadata"]["description"] == "walk"
    assert (rows["002_01"]["format"], rows["002_01"]["rig"], rows["002_01"]["fps"]) == \
        ("bvh", "iClone CC", 60.0)
    for name in BVH_CLIPS - {"002_01"}:
        assert (rows[name]["format"], rows[name]["rig"], rows[name]["fps"]) == \
            ("bvh", "Bandai-Namco", 30.0)
    shown = archive.describe("dataset-1_walk_normal_001")
    assert shown["format"] == "bvh" and shown["skeleton_format"] == "bvh"
    assert shown["rig"] == "Bandai-Namco" and len(shown["bones"]) == 22
    assert archive.describe("07_01")["skeleton_format"] == "asf"
    assert {r["name"] for r in archive.list_clips([("format", "bvh")])} == BVH_CLIPS
    assert {r["name"] for r in archive.list_clips([("rig", "iClone CC")])} == {"002_01"}


def test_ls_where_format_lists_only_the_bvh_clips(mixed, capsys):
    from bmsdb_cli.main import main
    archive, _ = mixed
    for value, expected in (("bvh", BVH_CLIPS), ("amc", AMC_CLIPS)):
        assert main(["--store", str(archive.root), "ls", "--where", f"format={value}",
                     "--json"]) == 0
        assert {r["name"] for r in json.loads(capsys.readouterr().out)} == expected
    assert main(["--store", str(archive.root), "ls", "--where", "format=bvh"]) == 0
    table = capsys.readouterr().out
    assert "002_01" in table and "dataset-1_bow_normal_001" in table and "07_01" not in table


def test_archive_clips_read_back_as_ingested(mixed):
    archive, folder = mixed
    for name in ("002_01", "dataset-1_walk_normal_001"):
        stored, read = archive.load_clip(name), bmsdb.read_clip(folder / f"{name}.bvh")
        assert np.array_equal(stored.motion.values, read.motion.values)
        np.testing.assert_allclose(stored.positions, read.positions, rtol=0, atol=1e-12)
        assert stored.skeleton.rig == read.skeleton.rig
        assert np.array_equal(stored.skeleton.reflections, read.skeleton.reflections)
        np.testing.assert_allclose(stored.mirrored().positions, read.mirrored().positions,
                                   rtol=0, atol=1e-12)


# ---- a phrase in the BVH version of 02_01 finds its place in the AMC version -------------
PHRASE_STARTS = (20, 50, 80)      # BVH frames (60 fps); 40 frames each, about a stride
PHRASE_FRAMES = 40
NEAR = 6                          # AMC frames (120 fps): 0.05 s


def _amc_place(bvh_frame: int) -> int:
    return 2 * bvh_frame + 1      # BVH frame i is AMC frame 2i+1


@pytest.mark.parametrize("start", PHRASE_STARTS)
def test_a_bvh_phrase_finds_its_place_in_the_amc_version(mixed, start):
    """Among the top 3 of the archive (measured: ranks 2–3, behind the BVH clip's
    own next stride, AMC hits within 2 frames)."""
    archive, _ = mixed
    hits = phrase_query(archive, "002_01", start, start + PHRASE_FRAMES, top=5)
    place = _amc_place(start)
    found = [h for h in hits[:3] if h.clip == "02_01" and abs(h.start - place) <= NEAR]
    assert found, [(h.clip, h.start, round(h.score, 4)) for h in hits]
    assert not found[0].reflected and found[0].score > 0.99


@pytest.mark.parametrize("start", PHRASE_STARTS)
def test_a_mirrored_bvh_phrase_finds_the_other_foots_step(mixed, start):
    """Reflected, the place is half a stride away (either way) in the AMC version:
    the same movement on the other foot (measured: rank 1–3, to the frame; at start 50
    another walker, 07_01, scores 0.0001 above it)."""
    archive, _ = mixed
    half = clip_gait(archive.load_clip("02_01")).stride / 2          # AMC frames
    hits = phrase_query(archive, "002_01", start, start + PHRASE_FRAMES, reflected=True, top=5)
    places = [_amc_place(start) + side * half for side in (-1, 1)]
    found = [h for h in hits[:3] if h.clip == "02_01" and h.reflected
             and min(abs(h.start - p) for p in places) <= NEAR]
    assert found, ([(h.clip, h.start, round(h.score, 4)) for h in hits], places)
    # the unmirrored place is not what the mirrored phrase finds
    assert all(abs(h.start - _amc_place(start)) > NEAR for h in found)


# ---- export --------------------------------------------------------------------------
def test_archive_clips_export_as_bvh_and_read_back(mixed, tmp_path):
    archive, folder = mixed
    out = tmp_path / "walk.bvh"
    exported = archive.export("002_01", out, format="bvh")
    again = bmsdb.read_clip(out)
    assert np.array_equal(again.motion.values, exported.motion.values)
    assert again.fps == 60.0 and again.skeleton.rig == "iClone CC"
    # an AMC clip as BVH: its joints where the bones start
    amc_out = tmp_path / "amc-walk"                   # no suffix: the format says
    amc = archive.export("07_01", amc_out, format="bvh")
    assert amc_out.read_bytes().startswith(b"HIERARCHY")
    as_bvh = bmsdb.read_clip(amc_out, fps=120, name="07_01")
    np.testing.assert_allclose(as_bvh.positions, joint_centres(amc.skeleton, amc.positions),
                               rtol=0, atol=1e-6)
    # mirrored, by the suffix
    mirrored_out = tmp_path / "bow-mirror.bvh"
    archive.export("dataset-1_bow_normal_001", mirrored_out, mirrored=True)
    expected = bmsdb.read_clip(folder / "dataset-1_bow_normal_001.bvh").mirrored()
    np.testing.assert_allclose(bmsdb.read_clip(mirrored_out).positions, expected.positions,
                               rtol=0, atol=1e-9)


# ---- bad BVH input at ingest ---------------------------------------------------------
def _frame_lines(lines: list[str]) -> int:
    """Index of the first frame line (after MOTION, Frames:, Frame Time:)."""
    return lines.index("MOTION") + 3


def _bad_files(folder) -> dict:
    """BVH files damaged from the CMU-derived fixture: {path: (line, reason)}."""
    lines = FIXTURE.read_text().split("\n")
    first = _frame_lines(lines)
    out = {}

    def write(name, changed, line, reason):
        (folder / name).write_text("\n".join(changed))
        out[folder / name] = (line, reason)

    cut = lines[:first + 100] + [lines[first + 100][:len(lines[first + 100]) // 2]]
    write("cut.bvh", cut, first + 101, "truncated")
    short = list(lines)
    short[first + 50] = " ".join(short[first + 50].split()[:-1])
    write("short.bvh", short, first + 51, "has 305 values, the channels need 306")
    nan = list(lines)
    values = nan[first + 20].split()
    values[7] = "nan"
    nan[first + 20] = " ".join(values)
    write("nan.bvh", nan, first + 21, "not a finite number")
    promised = list(lines)
    promised[first - 2] = "Frames: 172"
    write("promised.bvh", promised, first - 1, "but the file has 171 frame lines")
    return out


@pytest.fixture
def with_bad_bvh(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(FIXTURES / "07_01.amc", folder)
    shutil.copy(FIXTURES / "07.asf", folder)
    shutil.copy(FIXTURE, folder / "good_walk.bvh")
    return folder, _bad_files(folder)


def test_bad_bvh_files_are_reported_and_the_good_ones_land(tmp_path, with_bad_bvh):
    folder, bad = with_bad_bvh
    with Archive.init(tmp_path / "store") as archive:
        report = archive.ingest([folder])
        assert not report.ok and report.committed
        failed = {f["file"]: f for f in report.failed}
        assert set(failed) == {str(p) for p in bad}
        for path, (line, reason) in bad.items():
            got = failed[str(path)]
            assert got["line"] == line and got["error"] == "BvhError", got
            assert reason in got["message"], got
        assert {c["clip"] for c in report.ingested} == {"07_01", "good_walk"}
        assert {r["name"] for r in archive.list_clips()} == {"07_01", "good_walk"}
        assert archive.check().ok


def test_strict_ingest_of_bad_bvh_changes_nothing(tmp_path, with_bad_bvh):
    folder, bad = with_bad_bvh
    store = tmp_path / "store"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES / "09_06.amc"]).ok
    before = folder_digest(store)
    with Archive.open(store) as archive:
        report = archive.ingest([folder], strict=True)
        assert not report.committed and not report.ingested
        assert {f["file"] for f in report.failed} == {str(p) for p in bad}
        assert [r["name"] for r in archive.list_clips()] == ["09_06"]
    assert folder_digest(store) == before
    # and the good files alone go in
    for path in bad:
        path.unlink()
    with Archive.open(store) as archive:
        report = archive.ingest([folder], strict=True)
        assert report.committed and {c["clip"] for c in report.ingested} == {"07_01", "good_walk"}
