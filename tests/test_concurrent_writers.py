"""Writers at once: two ingests into one SQLite archive, four into one PostgreSQL
catalogue, with ``index rebuild`` and readers (``ls``, ``query phrase``) running
beside them. Writers of the clip set take the archive's write lock, which
refuses at once rather than waiting: a refused ingest says so in one line and
leaves nothing behind; run again, it lands. In the end every clip is in the
archive exactly once, bit-identical, and check finds nothing wrong."""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

from bmsdb.archive import Archive
from conftest import ROOT
from test_archive_support import pg_url  # noqa: F401  (the fixture)
from test_crash_survival import BMSDB, _References, assert_whole, make_variants

REFUSED = "another bmsdb process is writing this archive"
#: ``index rebuild`` runs started beside the writers, one after another (each is
#: a process of several CPU-seconds; more of them only slow the writers down)
MAX_REBUILDS = 3


def start(store: Path, *args) -> subprocess.Popen:
    return subprocess.Popen(BMSDB + ["--store", str(store), *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(process: subprocess.Popen, timeout: float = 120) -> tuple[int, str, str]:
    out, err = process.communicate(timeout=timeout)
    assert "Traceback" not in err, err
    return process.returncode, out, err


def outcome_of(code: int, out: str, err: str):
    """An ingest's report, or None when the write lock refused it (cleanly)."""
    if code == 4 and REFUSED in err:
        assert err.strip().splitlines() == [err.strip().splitlines()[-1]], err  # one line
        assert err.strip().startswith("bmsdb: error: "), err
        return None
    assert code == 0, err
    return json.loads(out)


class Readers:
    """Queries run while the writers work: in-process listing, and the CLI's
    ``ls`` and ``query phrase`` as subprocesses; every one must succeed."""

    def __init__(self, store: Path, phrase_clip: str | None):
        self.store, self.phrase_clip = store, phrase_clip
        self.counts: list[int] = []
        self.cli_runs = 0
        self.cli: list[subprocess.Popen] = []

    def poll(self, archive: Archive) -> None:
        self.counts.append(len(archive.list_clips()))
        self.cli = [p for p in self.cli if not self._done(p)]
        if not self.cli:
            self.cli = [start(self.store, "ls", "--json")]
            if self.phrase_clip:
                self.cli.append(start(self.store, "query", "phrase", self.phrase_clip,
                                      "--start", "0", "--end", "30", "--json"))

    def _done(self, process: subprocess.Popen) -> bool:
        if process.poll() is None:
            return False
        code, out, err = finish(process)
        assert code == 0, err   # also between an ingest's commits and its index update
        json.loads(out)
        self.cli_runs += 1
        return True

    def close(self) -> None:
        for p in self.cli:
            p.wait()
            self._done(p)


def run_writers(store: Path, batches: list[list[Path]], readers: Readers,
                rebuilds: bool = True, deadline_s: float = 150) -> dict:
    """Start one ingest per batch at once (plus ``index rebuild`` runs); run each
    refused ingest again once a writer has finished, as a user would; poll
    readers meanwhile."""
    pending = {k: start(store, "ingest", *batch, "--json") for k, batch in enumerate(batches)}
    rebuild = start(store, "index", "rebuild", "--json") if rebuilds else None
    refused = {k: 0 for k in pending}
    rebuilds_run = 0
    waiting: list[int] = []
    reports = {}
    deadline = time.monotonic() + deadline_s
    with Archive.open(store) as archive:
        while pending or waiting:
            assert time.monotonic() < deadline, f"writers still running: {list(pending)}"
            readers.poll(archive)
            for k, process in list(pending.items()):
                if process.poll() is None:
                    continue
                report = outcome_of(*finish(process))
                del pending[k]
                if report is None:
                    refused[k] += 1
                    waiting.append(k)
                else:
                    reports[k] = report
            if waiting and not pending:   # the writer is done: the next may go
                k = waiting.pop(0)
                pending[k] = start(store, "ingest", *batches[k], "--json")
            if rebuild is not None and rebuild.poll() is not None:
                code, _, err = finish(rebuild)
                assert code == 0, err
                rebuilds_run += 1
                again = (pending or waiting) and rebuilds_run < MAX_REBUILDS
                rebuild = start(store, "index", "rebuild", "--json") if again else None
            time.sleep(0.05)
        if rebuild is not None:
            assert finish(rebuild)[0] == 0
    readers.close()
    return {"reports": reports, "refused": refused, "rebuilds": rebuilds_run}


def _check_landed(store: Path, expected: set[str], ingested: list[str], references) -> None:
    assert sorted(ingested) == sorted(expected), ingested   # each once, by one writer
    # nothing corrupt, nothing half-present, index agrees; each clip exactly once
    names = assert_whole(store, references, "after the writers")
    assert sorted(names) == sorted(expected)


def _ingested(result) -> list[str]:
    return [c["clip"] for r in result["reports"].values() for c in r["ingested"]]


def test_two_ingests_at_once_into_one_sqlite_archive(tmp_path):
    variants = make_variants(tmp_path / "in", per_source=5)
    first, shared = variants[0], variants[-1]
    # two batches with a clip in both: it must land once, the other skips it
    batches = [variants[1:5] + [shared], variants[5:9] + [shared]]
    references = _References(variants)
    store = tmp_path / "archive"
    with Archive.init(store) as archive:   # a first clip, so phrase queries have one
        assert archive.ingest([first]).ok
    readers = Readers(store, phrase_clip=first.stem)
    result = run_writers(store, batches, readers)
    print(f"sqlite: refused {result['refused']}, reader counts {readers.counts[:3]}..."
          f"{readers.counts[-3:]}, CLI reads {readers.cli_runs}, rebuilds {result['rebuilds']}")
    _check_landed(store, {p.stem for p in variants}, _ingested(result) + [first.stem], references)
    skipped = [s["clip"] for r in result["reports"].values() for s in r["skipped"]]
    assert skipped == [shared.stem]
    assert readers.counts == sorted(readers.counts) and readers.cli_runs >= 2


def test_four_ingests_into_one_postgresql_catalogue(tmp_path, pg_url):  # noqa: F811
    variants = make_variants(tmp_path / "in", per_source=6)
    batches = [variants[k::4] for k in range(4)]          # 3 clips each, all distinct
    batches[1] = batches[1] + [variants[0]]               # and one clip twice
    references = _References(variants)
    store = tmp_path / "archive"
    with Archive.init(store, db_url=pg_url) as archive:   # a first clip, so queries have one
        assert archive.ingest([variants[0]]).ok
    batches[0] = batches[0][1:]
    readers = Readers(store, phrase_clip=variants[0].stem)
    result = run_writers(store, batches, readers)
    print(f"postgresql: refused {result['refused']}, reader counts {readers.counts[:3]}..."
          f"{readers.counts[-3:]}, CLI reads {readers.cli_runs}, rebuilds {result['rebuilds']}")
    _check_landed(store, {p.stem for p in variants}, _ingested(result) + [variants[0].stem],
                  references)
    assert readers.counts == sorted(readers.counts) and readers.counts[-1] == len(variants)
    assert any(1 < n < len(variants) for n in readers.counts), "no read happened mid-ingest"
    assert readers.cli_runs >= 2


def test_an_index_rebuild_while_an_ingest_commits_leaves_the_index_fresh(tmp_path):
    """Deterministically, the interleaving the loops above reach only by luck:
    the rebuild has read the catalogue when an ingest commits a clip, then the
    ingest waits for the index lock while the rebuild saves. The ingest must
    still add its clip (it once took the rebuilt index for up to date)."""
    variants = make_variants(tmp_path / "in", per_source=2)
    store = tmp_path / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest(variants[:2]).ok
    late = {}

    def progress(done, total, name):
        if late:
            return
        late["ingest"] = start(store, "ingest", variants[2])
        deadline = time.monotonic() + 60
        while archive.catalogue.count_clips() < 3:   # committed; next it waits for the lock
            assert time.monotonic() < deadline and late["ingest"].poll() is None
            time.sleep(0.02)
        time.sleep(0.3)

    with Archive.open(store) as archive:
        archive.rebuild_index(progress=progress)
        code, _, err = finish(late["ingest"])
        assert code == 0, err
        status = archive.index_status()
        assert not status["stale"] and status["clips"] == 3, status
    assert_whole(store, _References(variants), "after the rebuild and the ingest")


def test_a_phrase_query_during_an_ingest_is_answered_from_the_index_so_far(tmp_path):
    """Between an ingest's first commit and its index update (at its end) the
    index lacks the new clips: queries are answered without them, not refused."""
    variants = make_variants(tmp_path / "in", per_source=2)
    store = tmp_path / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest(variants[:1]).ok
    answers = []

    def progress(done, total, name):   # after each commit of the ingest below
        answers.append(finish(start(store, "query", "phrase", variants[0].stem, "--start", "0",
                                    "--end", "30", "--json")))

    with Archive.open(store) as archive:
        assert archive.ingest(variants[1:], progress=progress).ok
    assert len(answers) == 3
    for code, out, err in answers:
        assert code == 0, err
        hits = {h["clip"] for h in json.loads(out)["hits"]}
        assert hits <= {variants[0].stem}, hits   # only what the index held then
    # once the ingest is done, the same query finds the copies too
    code, out, err = finish(start(store, "query", "phrase", variants[0].stem, "--start", "0",
                                  "--end", "30", "--json"))
    assert code == 0 and variants[1].stem in {h["clip"] for h in json.loads(out)["hits"]}
