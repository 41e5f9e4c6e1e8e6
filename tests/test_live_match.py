"""Live analysis against an archive: the phrase just danced (the last 2 s,
sliding) is matched against the archive's pose index, plainly and mirrored."""
from __future__ import annotations

import math
import shutil

import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.live import LiveSession, replay
from conftest import FIXTURES


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    """The bundled walk and its mirror image (written as a real AMC file)."""
    folder = tmp_path_factory.mktemp("live-archive")
    src = folder / "src"
    src.mkdir()
    for name in ("07_01.amc", "07.asf", "09_06.amc", "09.asf"):
        shutil.copy(FIXTURES / name, src / name)
    bmsdb.read_clip(FIXTURES / "07_01.amc").mirrored().write_amc(src / "07_90.amc")
    with Archive.init(folder / "archive") as a:
        report = a.ingest([src])
        assert report.ok, report.failed
    with Archive.open(folder / "archive") as a:
        yield a


def test_a_replayed_walk_finds_itself_and_its_mirror_in_the_archive(archive):
    walk = bmsdb.read_clip(FIXTURES / "07_01.amc")
    events = []
    replay(walk, LiveSession(events.append, archive=archive), speed=math.inf,
           max_backlog_s=None)
    matches = [e for e in events if e["event"] == "match"]
    assert matches, "no match event in a replay of an archived clip"
    times = [e["t"] for e in matches]
    assert times == sorted(times) and times[0] >= 2.0 - 1 / 30 - 1e-9  # a 2 s phrase first
    plain = [e for e in matches if not e.get("reflected")]
    mirrored = [e for e in matches if e.get("reflected")]
    assert plain and mirrored, matches[:3]
    # the phrase just danced is in the archive twice: itself, and mirrored in 07_90
    assert {e["clip"] for e in plain} <= {"07_01", "07_90", "09_06"}
    assert any(e["clip"] == "07_90" for e in mirrored), mirrored[:3]
    for e in matches:
        assert set(e) >= {"t", "event", "take", "interval", "clip", "score"}, e
