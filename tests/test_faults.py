"""Faults from outside: clip files damaged on disk, a full disk during ingest, a
read-only archive, and an archive written by a newer bmsdb. Each gives a clear
one-line error (or, where nothing damaged is read, the right answer), never a
traceback, and never changes what was committed."""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import random
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.errors import BmsdbError
from bmsdb_cli.main import main
from conftest import FIXTURES, ROOT

SHEET = FIXTURES / "cmu-mocap-index.tsv"
PYTHON = [sys.executable, "-c"]
BMSDB = PYTHON + ["import sys; from bmsdb_cli.main import main; sys.exit(main())"]


# ---- helpers ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """An archive of the walk (07_01) and the run (09_06), with metadata and index."""
    store = tmp_path_factory.mktemp("faults") / "base"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES / "07_01.amc", FIXTURES / "09_06.amc"], meta=SHEET).ok
    return store


@pytest.fixture
def store(base, tmp_path) -> Path:
    copy = tmp_path / "archive"
    shutil.copytree(base, copy)
    return copy


def cli(*args) -> tuple[int, str, str]:
    """``bmsdb ARGS`` in this process: (exit code, stdout, stderr). Anything but a
    BmsdbError would escape main() and fail the test with its traceback."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([os.fspath(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def assert_clear_error(code: int, err: str, *mentions: str) -> str:
    """Non-zero, and the last stderr line is one ``bmsdb: error:`` line naming
    what it is about; no Python traceback anywhere."""
    assert code != 0, err
    assert "Traceback" not in err and 'File "' not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("bmsdb: error: "), err
    for text in mentions:
        assert text in err, (text, err)
    return last


def archive_digest(store: Path) -> dict[str, str]:
    """sha256 of every file in the archive, bytes for bytes (the catalogue too),
    but SQLite's -wal and -shm, which any connection may create and a last one
    removes; and the catalogue's rows, which those could otherwise hide."""
    out = {}
    for path in sorted(store.rglob("*")):
        if path.is_file() and not path.name.endswith(("-wal", "-shm")):
            out[path.relative_to(store).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    db = store / "catalogue.sqlite"
    with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as conn:
        dump = "\n".join(conn.iterdump())
    out["catalogue rows"] = hashlib.sha256(dump.encode()).hexdigest()
    return out


def same_clip(a, b) -> bool:
    return all(x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
               for x, y in ((a.motion.values, b.motion.values), (a.quaternions, b.quaternions),
                            (a.translation, b.translation))) and \
        a.metadata == b.metadata and a.fps == b.fps and a.name == b.name


def flip_bit(path: Path, offset: int, bit: int = 3) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 1 << bit
    path.write_bytes(bytes(data))


# ---- damaged clip files -------------------------------------------------------------
def _damage(path: Path, how: str) -> None:
    if how == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:  # one bit of the root translation (inside its first gzip chunk)
        with h5py.File(path, "r") as f:
            chunk = f["translation"].id.get_chunk_info(0)
        flip_bit(path, chunk.byte_offset + chunk.size // 2)


@pytest.mark.parametrize("how", ["truncated", "bit-flipped"])
def test_a_damaged_clip_file_is_named_by_check_and_refused_by_every_command(store, tmp_path, how):
    shown_before = cli("--store", store, "show", "09_06", "--json")
    motifs_before = cli("--store", store, "motifs", "09_06", "--json")
    _damage(store / "clips" / "09_06.h5", how)

    code, out, err = cli("--store", store, "check", "--json")
    report = json.loads(out)
    assert code == 4 and report["verified"] == 1, report
    assert [(p["clip"], p["path"]) for p in report["problems"]] == [("09_06", "clips/09_06.h5")]
    assert report["problems"][0]["kind"] == "unreadable", report

    commands = [["show", "09_06", "--json"], ["export", "09_06", "-o", tmp_path / "out.amc"],
                ["info", "09_06"], ["query", "phrase", "09_06", "--start", "0", "--end", "40"],
                ["spectrum", "09_06", "-o", tmp_path / "out.png"]]
    for args in commands:
        code, out, err = cli("--store", store, *args)
        if how == "bit-flipped" and args[0] == "show":
            # show reads the file's attributes only, which the flip missed: it
            # must then say exactly what it said before, nothing read wrong
            assert (code, out) == shown_before[:2]
            continue
        assert_clear_error(code, err, "clips/09_06.h5")
        assert not (tmp_path / "out.amc").exists() and not (tmp_path / "out.png").exists()
    # motifs come from the catalogue, which the damage did not touch
    assert cli("--store", store, "motifs", "09_06", "--json")[:2] == motifs_before[:2]

    # the damage is contained: the other clip, and queries from it, still work
    assert cli("--store", store, "export", "07_01", "-o", tmp_path / "walk.amc")[0] == 0
    code, out, _ = cli("--store", store, "query", "phrase", "07_01", "--start", "0", "--end", "60",
                       "--json")
    assert code == 0 and json.loads(out)["hits"]
    # repair never deletes a committed clip's file; it says to re-ingest
    code, out, _ = cli("--store", store, "check", "--repair", "--json")
    assert code == 4 and (store / "clips" / "09_06.h5").exists()
    assert "re-ingest" in json.loads(out)["problems"][0]["detail"]


def damage_trials(store: Path, trials: int = 240, seed: int = 11, clip: str = "09_06") -> dict:
    """Damage one clip file at random places (seeded), one damage at a time: a
    bit flip, or every sixth a truncation. Each time, check either names the
    clip, or the damage fell where nothing is read and the clip reads back
    bit-identical; load_clip refuses or returns the exact clip."""
    rng = random.Random(seed)
    counts = {"trials": trials, "detected": 0, "harmless": 0, "truncations": 0,
              "truncations detected": 0, "kinds": {}}
    with Archive.open(store) as archive:
        path = archive.clip_path(clip)
        pristine = path.read_bytes()
        reference = archive.load_clip(clip)
        try:
            for trial in range(trials):
                data = bytearray(pristine)
                truncated = trial % 6 == 0
                if truncated:
                    data = data[: rng.randrange(len(data))]
                else:
                    at = rng.randrange(len(data))
                    data[at] ^= 1 << rng.randrange(8)
                path.write_bytes(bytes(data))
                report = archive.check()
                named = [p for p in report.problems if p.clip == clip]
                assert all(p.clip == clip for p in report.problems), report.problems
                try:
                    loaded = archive.load_clip(clip)
                except BmsdbError as exc:
                    assert exc.file and exc.file.endswith(f"{clip}.h5"), exc
                    loaded = None
                assert loaded is None or same_clip(loaded, reference), f"trial {trial}: wrong data"
                counts["truncations"] += truncated
                if named:
                    counts["detected"] += 1
                    counts["truncations detected"] += truncated
                    for p in named:
                        counts["kinds"][p.kind] = counts["kinds"].get(p.kind, 0) + 1
                else:
                    assert loaded is not None, f"trial {trial}: check missed what load_clip saw"
                    counts["harmless"] += 1
        finally:
            path.write_bytes(pristine)
    return counts


def test_bit_flips_and_truncations_anywhere_are_detected_or_harmless(store):
    counts = damage_trials(store)
    print(f"damaged clip files: {counts}")
    assert counts["truncations detected"] == counts["truncations"] == 40   # every one found
    assert counts["detected"] > 150   # most bytes of a clip file matter


# ---- a full disk ----------------------------------------------------------------------
def _short_clip(folder: Path, frames: int = 12) -> Path:
    """The first frames of the run, under a new name: a clip so small that its
    file is smaller than the catalogue's write-ahead log and the index, so
    file-size limits can fail each stage of an ingest in turn."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(FIXTURES / "09.asf", folder)
    out, seen = [], 0
    for line in (FIXTURES / "09_06.amc").read_text().splitlines(keepends=True):
        if line.strip().isdigit():
            seen += 1
            if seen > frames:
                break
        out.append(line)
    path = folder / "09_77.amc"
    path.write_text("".join(out))
    return path


def _limited(max_bytes: int):
    def preexec():
        # a full disk as the kernel gives it to this process: writes past the
        # limit fail with EFBIG (SIGXFSZ ignored, else it would kill the process)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
    return preexec


def _stage(err: str) -> str:
    """Where an ingest met the full disk, from what it said."""
    failed = " ".join(line for line in err.splitlines() if line.startswith("bmsdb: failed:"))
    if "cannot write clip file" in failed:
        return "clip file"
    if "catalogue database error" in failed:   # the file was written, the commit was not
        return "catalogue commit"
    if "bmsdb: error: catalogue database error" in err:  # before any file: SQLite's -shm
        return "catalogue open"
    return "index" if "the index was not updated" in err else "none"


def full_disk_sweep(base: Path, work: Path) -> dict[int, str]:
    """Ingest a small clip into copies of ``base`` under file-size limits from
    nothing to enough, in 4 KB steps across the sizes of what an ingest writes.
    A failed ingest must leave the archive as it was (before and after check
    --repair); one that succeeded must have the clip, bit-identical, with at
    most the index (a cache) to rebuild. Returns {limit: stage it failed at}."""
    # 80 frames: a clip file (~38 KB) larger than SQLite's 32 KB shared-memory file,
    # so a limit can fail the clip file after the catalogue opened, yet under the index
    # (60 frames were enough before clip format 4 folded the attributes: 42 KB, now 33)
    clip = _short_clip(work / "in", frames=80)
    reference = bmsdb.read_clip(clip)
    scratch = work / "scratch"
    shutil.copytree(base, scratch)
    with Archive.open(scratch) as archive:  # sizes of what the ingest writes
        assert archive.ingest([clip]).ok
    clip_bytes = (scratch / "clips" / "09_77.h5").stat().st_size
    index_bytes = (scratch / "index" / "pose.faiss").stat().st_size
    assert clip_bytes + 8192 < index_bytes, (clip_bytes, index_bytes)
    limits = [0, clip_bytes // 2] + list(range(clip_bytes - 4096, index_bytes + 8192, 4096))
    stages = {}
    for k, limit in enumerate(limits):
        workers = "2" if k == 1 else "1"   # once through a worker process too
        store = work / f"archive-{limit}"
        shutil.copytree(base, store)
        before = archive_digest(store)
        run = subprocess.run(BMSDB + ["--store", store, "ingest", clip, "--workers", workers],
                             capture_output=True, text=True, cwd=ROOT, preexec_fn=_limited(limit))
        context = f"limit {limit} B: exit {run.returncode}: {run.stderr}"
        assert run.returncode in (0, 1, 4), context   # never a crash (-11 was one)
        assert "Traceback" not in run.stderr, context
        stages[limit] = _stage(run.stderr)
        if run.returncode != 0:
            assert_clear_error(run.returncode, run.stderr)
            # nothing of the failed ingest is left: not even in tmp/, no row
            assert archive_digest(store) == before, context
            assert cli("--store", store, "check")[0] == 0, context
            assert cli("--store", store, "check", "--repair")[0] == 0
            assert archive_digest(store) == before, context
        else:   # the clip is in; at most the index (a cache) missed it
            assert stages[limit] in ("index", "none"), context
            code, out, _ = cli("--store", store, "check", "--repair", "--json")
            assert code == 0 and {p["kind"] for p in json.loads(out)["problems"]} <= {"stale-index"}
            assert json.loads(cli("--store", store, "check", "--json")[1])["problems"] == []
            with Archive.open(store) as archive:
                assert same_clip(archive.load_clip("09_77"), reference)
        shutil.rmtree(store)
    return stages


@pytest.mark.slow
def test_a_full_disk_at_each_stage_of_an_ingest_leaves_the_archive_as_it_was(base, tmp_path):
    stages = full_disk_sweep(base, tmp_path)
    first = {}
    for limit, stage in stages.items():
        first.setdefault(stage, limit)
    print(f"full disk: first limit of each stage {first}")
    assert set(first) == {"catalogue open", "clip file", "catalogue commit", "index", "none"}, first


# ---- a read-only archive ------------------------------------------------------------
#: Runs each argv of a JSON list through main() in one process (one start-up)
#: and prints [[code, stdout, stderr], ...]; "load CLIP" loads a clip by Python
#: and prints the sha256 of its arrays.
READ_ONLY_RUNNER = r'''
import contextlib, hashlib, io, json, sys
from bmsdb_cli.main import main
from bmsdb.archive import Archive
results = []
for args in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        if args[0] == "load":
            with Archive.open(args[1]) as archive:
                clip = archive.load_clip(args[2])
            print(hashlib.sha256(clip.motion.values.tobytes() + clip.quaternions.tobytes()).hexdigest())
            code = 0
        else:
            code = main(args)
    results.append([code, out.getvalue(), err.getvalue()])
print(json.dumps(results))
'''


def _read_only_prefix(store: Path, mount: Path) -> tuple[list[str], Path, str]:
    """How to run a process that cannot write ``store``: (command prefix, the
    store path it sees, how). Not root: chmod -R a-w is enough. Root ignores
    file modes, so then the archive is bind-mounted read-only in a mount
    namespace of the child's own (writes fail with EROFS)."""
    subprocess.run(["chmod", "-R", "a-w", os.fspath(store)], check=True)
    if os.geteuid() != 0:
        return [], store, "chmod -R a-w"
    if shutil.which("unshare") is None:
        pytest.skip("running as root without unshare(1): cannot make the archive read-only")
    mount.mkdir()
    script = 'mount --bind "$1" "$2" && mount -o remount,bind,ro "$2" && shift 2 && exec "$@"'
    prefix = ["unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh",
              os.fspath(store), os.fspath(mount)]
    probe = subprocess.run(prefix + ["true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"running as root and cannot bind-mount read-only: {probe.stderr.strip()}")
    return prefix, mount, "chmod -R a-w, and as root a read-only bind mount"


def test_a_read_only_archive_serves_reads_and_refuses_writes(store, tmp_path):
    with Archive.open(store) as archive:
        loaded = archive.load_clip("09_06")
        expected_hash = hashlib.sha256(loaded.motion.values.tobytes()
                                       + loaded.quaternions.tobytes()).hexdigest()
    before = archive_digest(store)
    prefix, seen, how = _read_only_prefix(store, tmp_path / "ro")
    try:
        reads = [["ls", "--json"], ["show", "09_06", "--json"], ["info", "07_01", "--json"],
                 ["export", "07_01", "-o", os.fspath(tmp_path / "walk.amc")],
                 ["query", "phrase", "07_01", "--start", "0", "--end", "60", "--json"],
                 ["index", "status", "--json"], ["check", "--json"], ["motifs", "07_01", "--json"]]
        writes = [["ingest", os.fspath(FIXTURES / "05_11.amc")], ["rm", "09_06"],
                  ["check", "--repair"], ["index", "rebuild"]]
        argv = [["--store", os.fspath(seen)] + a for a in reads + writes]
        argv.append(["load", os.fspath(seen), "09_06"])
        run = subprocess.run(prefix + PYTHON + [READ_ONLY_RUNNER, json.dumps(argv)],
                             capture_output=True, text=True, cwd=ROOT)
        assert run.returncode == 0, run.stderr
        results = json.loads(run.stdout.strip().splitlines()[-1])
    finally:
        subprocess.run(["chmod", "-R", "u+w", os.fspath(store)], check=True)
    print(f"read-only archive ({how})")
    for args, (code, out, err) in zip(reads, results):
        assert code == 0, (how, args, err)
    ls, show = json.loads(results[0][1]), json.loads(results[1][1])
    assert [r["name"] for r in ls] == ["07_01", "09_06"] and show["frames"] == 141
    assert bmsdb.read_clip(tmp_path / "walk.amc", asf=FIXTURES / "07.asf").frames == 316
    assert json.loads(results[4][1])["hits"]
    checked = json.loads(results[6][1])
    assert checked["ok"] and not checked["writer_active"] and checked["verified"] == 2
    for args, (code, out, err) in zip(writes, results[len(reads):]):
        last = assert_clear_error(code, err)
        assert "Read-only file system" in last or "Permission denied" in last, (args, last)
    assert results[-1] == [0, expected_hash + "\n", ""]
    assert archive_digest(store) == before   # and nothing was written


# ---- an archive from a newer bmsdb --------------------------------------------------
def test_newer_format_versions_are_refused_saying_so(base, tmp_path):
    def fresh(name):
        copy = tmp_path / name
        shutil.copytree(base, copy)
        return copy

    # archive.json
    store = fresh("newer-archive")
    config = json.loads((store / "archive.json").read_text())
    (store / "archive.json").write_text(json.dumps({**config, "format_version": 2}))
    for args in (["ls"], ["show", "07_01"], ["ingest", FIXTURES / "05_11.amc"], ["check"]):
        assert_clear_error(*cli("--store", store, *args)[::2],
                           "archive.json", "format_version 2", "upgrade bmsdb")

    # one group of one clip file: that clip is refused, the archive still works
    store = fresh("newer-clip")
    with h5py.File(store / "clips" / "09_06.h5", "r+") as f:
        f["motion"].attrs["format_version"] = 6
    for args in (["show", "09_06"], ["export", "09_06", "-o", tmp_path / "x.amc"],
                 ["info", "09_06"], ["query", "phrase", "09_06", "--start", "0", "--end", "30"]):
        assert_clear_error(*cli("--store", store, *args)[::2],
                           "09_06.h5", "/motion has format_version 6", "upgrade bmsdb")
    code, out, _ = cli("--store", store, "check", "--repair", "--json")
    [problem] = json.loads(out)["problems"]
    assert code == 4 and problem["clip"] == "09_06" and "format_version 6" in problem["detail"]
    assert problem["action"] is None and (store / "clips" / "09_06.h5").exists()
    assert cli("--store", store, "show", "07_01")[0] == 0

    # the pose index: queries refuse it, and repair does not overwrite it
    store = fresh("newer-index")
    meta = json.loads((store / "index" / "pose.json").read_text())
    (store / "index" / "pose.json").write_text(json.dumps({**meta, "format_version": 2}))
    for args in (["query", "phrase", "07_01", "--start", "0", "--end", "60"],
                 ["index", "status"], ["check"], ["check", "--repair"]):
        assert_clear_error(*cli("--store", store, *args)[::2],
                           "pose.json", "format_version 2", "upgrade bmsdb")  # one check, one wording
    assert json.loads((store / "index" / "pose.json").read_text())["format_version"] == 2
    assert cli("--store", store, "ls")[0] == 0

    # the descriptor index and the catalogue schema
    store = fresh("newer-descriptors")
    path = store / "index" / "descriptors-clips.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "format_version": 2}))
    assert_clear_error(*cli("--store", store, "query", "like", "07_01")[::2],
                       "descriptors-clips.json", "format_version 2", "upgrade bmsdb")
    store = fresh("newer-schema")
    with contextlib.closing(sqlite3.connect(store / "catalogue.sqlite")) as conn:
        conn.execute("UPDATE alembic_version SET version_num = 'ffff9999'")
        conn.commit()
    assert_clear_error(*cli("--store", store, "ls")[::2], "revision ffff9999", "upgrade bmsdb")
