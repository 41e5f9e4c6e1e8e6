"""The archive under concurrency and failure: an ingest killed part-way, a reader
beside a writer, and ingest on a Dask cluster."""
from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import time

import pytest

from bmsdb.archive import Archive
from bmsdb_cli.main import main
from conftest import ROOT
from test_archive_support import (BMSDB, SHEET, copy_fixtures, distinct_copies, run_cli,
                                  same_bits)


def committed_clips(store) -> int:
    """Rows committed so far, read as a plain SQLite reader would."""
    db = store / "catalogue.sqlite"
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10) as conn:
        return conn.execute("SELECT count(*) FROM clips").fetchone()[0]


def start_ingest(store, *args) -> subprocess.Popen:
    # A session of its own, so the kill takes the worker processes with it,
    # as when the machine dies.
    return subprocess.Popen(list(BMSDB) + ["--store", str(store), "ingest", *map(str, args)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def wait_for(condition, timeout: float, process: subprocess.Popen):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        if process.poll() is not None:
            return False
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("workers", [1, 2])
def test_an_ingest_killed_part_way_is_repaired_and_completed(tmp_path, capsys, workers):
    store = tmp_path / "archive"
    run_cli("init", store=store, check=True)
    copies = distinct_copies("05_11", tmp_path / "in", 16)
    process = start_ingest(store, tmp_path / "in", "--workers", workers)
    started = wait_for(lambda: committed_clips(store) >= 3, 60, process)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    assert started, "the ingest ended before it could be killed part-way"
    assert committed_clips(store) < len(copies)

    def bmsdb(*args):
        code = main(["--store", str(store), *map(str, args), "--json"])
        return code, json.loads(capsys.readouterr().out)

    code, found = bmsdb("check")
    # an index that missed the killed ingest's last clips is only stale
    assert {p["kind"] for p in found["problems"]} <= {"temp-file", "orphan-file", "stale-index",
                                                       "missing-motifs"}
    assert code == (0 if not found["problems"] else 4)
    code, repaired = bmsdb("check", "--repair")
    assert code == 0 and repaired["ok"], repaired
    code, again = bmsdb("ingest", tmp_path / "in")
    assert code == 0 and again["ok"]
    code, final = bmsdb("check")
    assert code == 0 and final["problems"] == []
    with Archive.open(store) as archive:
        rows = archive.list_clips()
        assert sorted(r["name"] for r in rows) == sorted(p.stem for p in copies)  # once each
        assert sorted(p.name for p in (store / "clips").iterdir()) == sorted(
            f"{p.stem}.h5" for p in copies)
        reference = archive.load_clip(copies[0].stem)
        for row in rows:
            assert same_bits(archive.load_clip(row["name"]).motion.values,
                             reference.motion.values)


def test_a_reader_lists_while_an_ingest_writes(tmp_path):
    store = tmp_path / "archive"
    run_cli("init", store=store, check=True)
    copies = distinct_copies("05_11", tmp_path / "in", 24)
    process = start_ingest(store, tmp_path / "in")
    seen = []
    with Archive.open(store) as reader:
        while process.poll() is None:
            seen.append(len(reader.list_clips()))
            if 0 < seen[-1] < len(copies) and not any(isinstance(s, str) for s in seen):
                listing = run_cli("ls", "--json", store=store)  # the CLI reader too
                assert listing.returncode == 0, listing.stderr
                seen.append(f"ls saw {len(json.loads(listing.stdout))}")
        assert process.wait() == 0, process.stderr.read()
        seen.append(len(reader.list_clips()))
    counts = [s for s in seen if isinstance(s, int)]
    assert counts == sorted(counts) and counts[-1] == len(copies)
    assert any(0 < n < len(copies) for n in counts), "no read happened mid-ingest"
    assert any(isinstance(s, str) for s in seen), "the CLI never read mid-ingest"


def test_dask_ingest_gives_the_same_archive_as_a_serial_one(tmp_path, capsys):
    distributed = pytest.importorskip("dask.distributed")
    clips = copy_fixtures(tmp_path / "in")
    serial = tmp_path / "serial"
    with Archive.init(serial) as archive:
        assert archive.ingest([clips], meta=SHEET).ok
    parallel = tmp_path / "dask"
    Archive.init(parallel).close()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        code = main(["--store", str(parallel), "ingest", str(clips), "--meta", str(SHEET),
                     "--dask", cluster.scheduler_address, "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and len(report["ingested"]) == 3
    with Archive.open(serial) as a, Archive.open(parallel) as b:
        assert a.list_clips() == b.list_clips()
        for row in a.list_clips():
            da, db = a.describe(row["name"]), b.describe(row["name"])
            assert da["payload_sha256"] == db["payload_sha256"]
            assert da["content_sha256"] == db["content_sha256"]
            ca, cb = a.load_clip(row["name"]), b.load_clip(row["name"])
            for x, y in ((ca.motion.values, cb.motion.values),
                         (ca.quaternions, cb.quaternions), (ca.translation, cb.translation)):
                assert same_bits(x, y)
