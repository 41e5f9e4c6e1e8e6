"""Crash survival: ``bmsdb ingest``, ``rm`` and ``index rebuild`` killed with
SIGKILL at random (seeded) moments, ``check --repair`` after every kill, and
the archive checked to be whole each time. A kill at a random moment may miss
(the command ended first) or land before the command changed anything (on a
loaded machine, often during its imports), so once the random moments are
spent, the loop goes on killing at random kill points (see below: after at
least one rename, unlink or commit) until every quota is met: the kills of each
command and those that landed mid-work. The quotas are met by construction,
whatever the machine is doing.

After each repair: every clip a finished command reported ingested reads back
bit-identical to its AMC file; nothing is half-present (no row without its
file, no file without its row, no temp debris, in ``tmp/``, ``clips/`` or the
index folder); and the indexes agree with the catalogue (pose index fresh,
descriptor index ids = catalogue descriptor ids). A clip may be absent after a
repair only if its ingest was killed before reporting it (or its ``rm`` was
killed, or finished).

A second test kills each command at every point where it renames, unlinks or
commits (deterministic kill points, through a small wrapper that counts those
calls), which the random moments reach only by luck.

``BMSDB_CRASH_SEED`` and ``BMSDB_CRASH_KILLS`` change the seed and the number
of kills of the slow sweep (``make test-all``; ``bench/reliability.py`` runs more);
``make test`` kills 10 times.
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import bmsdb
from bmsdb.archive import Archive
from bmsdb.store.motif_rows import DESCRIPTOR_KIND
from bmsdb.store.models import Descriptor
from bmsdb_cli.main import main
from conftest import FIXTURES, ROOT

BMSDB = [sys.executable, "-c", "import sys; from bmsdb_cli.main import main; sys.exit(main())"]
SEED = int(os.environ.get("BMSDB_CRASH_SEED", "9"))
KILLS = int(os.environ.get("BMSDB_CRASH_KILLS", "50"))
#: The sources of the variants: the two smallest real clips (141 and 316 frames).
SOURCES = ("09_06", "07_01")


# ---- inputs --------------------------------------------------------------------------
def make_variants(folder: Path, per_source: int) -> list[Path]:
    """Copies of the small real clips under new CMU names, each made distinct by
    editing one value (the root's x in frame 1), so every copy is its own clip
    with its own numbers, and a mixed-up read would show."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for source in SOURCES:
        subject = source.split("_")[0]
        (folder / f"{subject}.asf").write_bytes((FIXTURES / f"{subject}.asf").read_bytes())
        lines = (FIXTURES / f"{source}.amc").read_text().splitlines(keepends=True)
        at = next(i for i, line in enumerate(lines) if line.startswith("root "))
        tokens = lines[at].split()
        for k in range(per_source):
            tokens_k = list(tokens)
            tokens_k[1] = f"{float(tokens[1]) + (k + 1) * 1e-4:.7f}"
            edited = lines[:at] + [" ".join(tokens_k) + "\n"] + lines[at + 1:]
            path = folder / f"{subject}_{50 + k:02d}.amc"
            path.write_text("".join(edited))
            out.append(path)
    return out


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


class _References(dict):
    """Each variant as bmsdb reads it from its AMC file, read when first needed."""

    def __init__(self, paths):
        super().__init__()
        self.paths = {p.stem: p for p in paths}

    def __missing__(self, name):
        self[name] = bmsdb.read_clip(self.paths[name])
        return self[name]


# ---- what the archive must look like after a repair ----------------------------------
def assert_whole(store: Path, references: dict, context: str) -> list[str]:
    """The archive is consistent and every clip in it reads back bit-identical to
    its AMC file; returns the clip names."""
    with Archive.open(store) as archive:
        report = archive.check()
        assert report.problems == [], (context, [vars(p) for p in report.problems])
        rows = archive.list_clips()
        names = [r["name"] for r in rows]
        assert len(set(names)) == len(names), (context, names)
        on_disk = sorted(p.name for p in (store / "clips").iterdir())
        assert on_disk == sorted(f"{n}.h5" for n in names), (context, on_disk, names)
        assert list((store / "tmp").iterdir()) == [], context
        leftovers = [p.name for p in archive.index_folder.iterdir()
                     if p.name != ".lock" and ".tmp" in p.name]
        assert leftovers == [], (context, "index debris", leftovers)
        status = archive.index_status()
        assert (not names) or (status["exists"] and not status["stale"]), (context, status)
        if names:
            assert status["clips"] == len(names), (context, status)
            _assert_pose_index_matches(archive, context)
            _assert_descriptor_index_matches(archive, context)
        for name in names:
            clip = archive.load_clip(name)
            ref = references[name]
            assert all(same_bits(x, y) for x, y in (
                (clip.motion.values, ref.motion.values), (clip.quaternions, ref.quaternions),
                (clip.translation, ref.translation))), (context, name)
            assert clip.fps == ref.fps and clip.frames == ref.frames, (context, name)
    return names


def _assert_pose_index_matches(archive, context: str) -> None:
    """The pose index holds each clip's states as computed from its file, the
    faiss index is of the kind its metadata says, and holds every frame."""
    import faiss

    from bmsdb.index import PoseIndex
    from bmsdb.poses import pose_states
    from bmsdb.spectra.metrics import embed
    pose = PoseIndex.open(archive.index_folder)
    ivf = faiss.try_extract_index_ivf(pose.index) if pose.factory != "Flat" else None
    assert (pose.factory == "Flat") == isinstance(pose.index, faiss.IndexIDMap2) and \
        (pose.factory == "Flat" or ivf is not None), (context, pose.factory, type(pose.index))
    for row in archive.list_clips():
        clip = archive.load_clip(row["name"])
        expected = pose_states(clip)
        assert same_bits(pose.clip_states(row["id"]), expected), (context, row["name"])
        scores, ids = pose.search(embed(expected, dtype=np.float32), 1, exact=True)
        assert (scores[:, 0] > 1 - 1e-4).all(), (context, row["name"], "frames not in faiss")


def _assert_descriptor_index_matches(archive, context: str) -> None:
    from sqlalchemy import select

    indexes = archive.descriptor_indexes()
    with archive.catalogue.session() as s:
        rows = list(s.execute(select(Descriptor.clip_id, Descriptor.segment_id)
                              .where(Descriptor.kind == DESCRIPTOR_KIND)))
    segments = sorted(seg for _, seg in rows if seg is not None)
    clips = sorted(c for c, seg in rows if seg is None)
    assert sorted(indexes["segments"].ids().tolist()) == segments, (context, "segment ids")
    assert sorted(indexes["clips"].ids().tolist()) == clips, (context, "clip ids")


# ---- running and killing ----------------------------------------------------------------
@dataclass
class Outcome:
    killed: bool
    seconds: float
    code: int | None
    stdout: str
    stderr: str

    def json(self):
        """The JSON the command printed, if it printed all of it before it died."""
        try:
            return json.loads(self.stdout)
        except ValueError:
            return None


def run_and_kill(args: list[str], kill_after: float | None, prefix=BMSDB, env=None) -> Outcome:
    """Run a bmsdb command in a process group of its own; SIGKILL the whole group
    (driver, forkserver, workers) after ``kill_after`` seconds unless it ended."""
    started = time.monotonic()
    process = subprocess.Popen(list(prefix) + args, cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True,
                               env=env)
    try:
        out, err = process.communicate(timeout=kill_after)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        out, err = process.communicate()
    # killed by the timeout here, or by a kill point of the KILL_POINTS wrapper
    killed = process.returncode == -signal.SIGKILL
    return Outcome(killed, time.monotonic() - started, process.returncode, out, err)


def run_to_kill_point(args: list[str], at: int) -> Outcome:
    """Run ``bmsdb ARGS`` through the KILL_POINTS wrapper, killed just before
    its ``at``-th rename, unlink or commit (never if ``at`` is 0)."""
    return run_and_kill(args, None, prefix=[sys.executable, "-c", KILL_POINTS],
                        env={**os.environ, "BMSDB_KILL_AT": str(at)})


def kill_points_of(outcome: Outcome) -> int:
    """How many kill points a finished run of the KILL_POINTS wrapper passed."""
    return int(outcome.stderr.rsplit("kill points: ", 1)[1].split()[0])


def repair(store: Path, context: str) -> dict:
    """``bmsdb check --repair --json`` (in this process: it is what is checked,
    not what is killed); it must leave nothing wrong."""
    import contextlib
    import io
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = main(["--store", str(store), "check", "--repair", "--json"])
    report = json.loads(buffer.getvalue())
    assert code == 0 and report["ok"], (context, report)
    return report


@dataclass
class CrashStats:
    kills: dict = field(default_factory=lambda: {"ingest": 0, "rm": 0, "index rebuild": 0})
    finished: dict = field(default_factory=lambda: {"ingest": 0, "rm": 0, "index rebuild": 0})
    repairs: dict = field(default_factory=dict)   # problem kind -> times repaired
    reported: int = 0        # clips reported ingested by a finished command
    mid_work: int = 0        # kills after the command had changed something
    at_points: int = 0       # kills at a kill point (once the random moments were done)
    lost_unreported: int = 0  # clips of killed ingests absent after the repair

    @property
    def total_kills(self) -> int:
        return sum(self.kills.values())


def crash_loop(workdir: Path, kills: int = KILLS, seed: int = SEED, max_clips: int = 6,
               log=None) -> CrashStats:
    """Kill random commands at random moments until ``kills`` kills happened
    (or ``kills`` commands were run at a moment), then at random kill points
    until there are ``kills`` kills, ``kills // 10`` of each command, and
    ``kills // 10`` that landed mid-work; repair and check the archive after
    each command."""
    rng = random.Random(seed)
    store = workdir / "archive"
    pool = make_variants(workdir / "in", per_source=max(20, kills + 10))
    references = _References(pool)
    fresh = list(pool)
    rng.shuffle(fresh)
    assert Archive.init(store).close() is None

    present: set[str] = set()     # in the archive, as last seen or reported
    stats = CrashStats()
    durations: dict[str, float] = {}
    points: dict[str, int] = {}   # kill points the measured run of each kind passed
    # import and open: kills before this hit nothing (the quicker of two runs)
    startup = min(run_and_kill(["--store", str(store), "index", "status", "--json"], None).seconds
                  for _ in range(2))
    each = max(1, kills // 10)   # and at least this many kills of each command,
    mid_work = max(1, kills // 10)   # and of all kills, after a change
    step = 0
    while stats.total_kills < kills or min(stats.kills.values()) < each \
            or stats.mid_work < mid_work:
        step += 1
        assert step < 6 * kills, f"seed {seed}: too few kills landed ({stats})"
        lacking = [k for k, n in stats.kills.items() if n < each]
        moments_done = stats.total_kills >= kills or step > kills
        weights = [5, 3 if present else 0, 2]
        if moments_done and lacking:     # only the commands still short of kills
            weights = [w if k in lacking else 0 for k, w in zip(stats.kills, weights)]
            if not any(weights):         # rm lacks kills, and there is nothing to remove
                weights[0] = 1
        kind = rng.choices(["ingest", "rm", "index rebuild"], weights=weights)[0]
        if kind == "ingest" and (len(present) >= max_clips or len(fresh) < 3):
            kind = "rm" if present else "index rebuild"
        maybe_absent: set[str] = set()
        if kind == "ingest":
            batch = [fresh.pop() for _ in range(rng.randint(1, 3))]
            again = [p for p in pool if p.stem in present]
            batch += rng.sample(again, min(len(again), rng.randint(0, 1)))  # skipped bytes
            workers = rng.choice(["1", "1", "2"])
            args = ["ingest", *map(str, batch), "--workers", workers, "--json"]
            key = f"ingest-{workers}"
        elif kind == "rm":
            victim = rng.choice(sorted(present))
            args = ["rm", victim]
            key = "rm"
        else:
            args = ["index", "rebuild", "--json"]
            key = "rebuild"
        measured = durations.get(key)
        command = ["--store", str(store)] + args
        if measured is None:
            # The first run of each kind is measured: its time and its kill points.
            outcome, how = run_to_kill_point(command, 0), "measured"
        elif not moments_done:
            # Later ones die at a moment drawn from the last run time of their kind,
            # mostly after the imports (which no kill can hurt).
            delay = rng.uniform(min(0.85 * startup, 0.7 * measured), 1.05 * measured)
            outcome, how = run_and_kill(command, delay), f"at {delay:.2f}s"
        else:
            # Then, while a quota is short, at a kill point after the first (a batch
            # may pass fewer points than the measured one: then it ends).
            at = rng.randint(min(2, points[key]), points[key])
            outcome, how = run_to_kill_point(command, at), f"at point {at}"
        context = f"seed {seed} step {step}: {kind} {args[1:]} killed={outcome.killed} " \
                  f"{how}, after {outcome.seconds:.2f}s"
        if not outcome.killed:
            assert outcome.code == 0, (context, outcome.stderr)
            assert "Traceback" not in outcome.stderr, (context, outcome.stderr)
            durations[key] = outcome.seconds   # the machine's pace, as it is now
            if measured is None:
                points[key] = kill_points_of(outcome)
            stats.finished[kind] += 1
        else:
            stats.kills[kind] += 1
            stats.at_points += how.startswith("at point")
        printed = outcome.json()
        if kind == "ingest":
            if printed is not None:   # it said what it ingested: those must be there
                assert printed["ok"], (context, printed)
                reported = {c["clip"] for c in printed["ingested"]}
                assert reported == {p.stem for p in batch} - present, (context, printed)
                present |= reported
                stats.reported += len(reported)
            else:
                maybe_absent = {p.stem for p in batch} - present
        elif kind == "rm":
            if outcome.killed:
                maybe_absent = {victim}   # removed or not: either is whole
            else:
                present.discard(victim)

        report = repair(store, context)
        for problem in report["problems"]:
            stats.repairs[problem["kind"]] = stats.repairs.get(problem["kind"], 0) + 1
        names = set(assert_whole(store, references, context))
        must = present - maybe_absent
        assert must <= names, (context, "lost", must - names)
        assert names <= present | maybe_absent, (context, "unexpected", names - present)
        if kind == "ingest":
            stats.lost_unreported += len(maybe_absent - names)
        if outcome.killed and (report["problems"] or names != present):
            stats.mid_work += 1
        present = names
        if log:
            log(f"{context}: {len(names)} clips; repaired "
                f"{[p['kind'] for p in report['problems']]}")
    return stats


#: make test kills 10 times; the whole sweep (KILLS) is slow: make test-all, and
#: bench/reliability.py with more.
@pytest.mark.parametrize("kills", [10, pytest.param(KILLS, marks=pytest.mark.slow)],
                         ids=lambda n: f"{n}-kills")
def test_commands_killed_at_random_moments_leave_a_repairable_whole_archive(tmp_path, kills):
    stats = crash_loop(tmp_path, kills=kills,
                       log=print if os.environ.get("BMSDB_CRASH_LOG") else None)
    print(f"crash survival (seed {SEED}, {kills} kills): {stats}")
    assert stats.total_kills >= kills
    # each kind of command was killed, and each also ran to its end
    assert all(stats.kills[k] >= max(1, kills // 10) for k in stats.kills), stats
    assert all(stats.finished[k] >= 1 for k in stats.finished), stats
    # kills landed after the commands had changed something (where exactly, and
    # which repairs that needs, depends on timing; the kill-point test below
    # reaches each kind of repair for certain)
    assert stats.mid_work >= max(1, kills // 10), stats


# ---- every kill point, deterministically ------------------------------------------
#: Runs the CLI with os.replace, os.unlink, Session.commit and Path.write_text
#: counted, and kills the process group just before the BMSDB_KILL_AT-th of
#: them (write_text: after open() truncated the file, before the data is in it).
KILL_POINTS = r'''
import os, signal, sys
from pathlib import Path
import sqlalchemy.orm
at, count = int(os.environ["BMSDB_KILL_AT"]), 0
def event():
    global count
    count += 1
    if count == at:
        os.killpg(0, signal.SIGKILL)
def before(fn):
    def wrapped(*args, **kwargs):
        event()
        return fn(*args, **kwargs)
    return wrapped
os.replace, os.unlink = before(os.replace), before(os.unlink)
sqlalchemy.orm.Session.commit = before(sqlalchemy.orm.Session.commit)
def write_text(self, data, encoding=None, errors=None, newline=None):
    with open(self, "w", encoding=encoding, errors=errors, newline=newline) as fh:
        event()
        return fh.write(data)
Path.write_text = write_text
from bmsdb_cli.main import main
code = main(sys.argv[1:])
print(f"kill points: {count}", file=sys.stderr)
sys.exit(code)
'''


def kill_points(base: Path, work: Path, args: list[str], references, expected,
                repaired: dict) -> int:
    """Kill ``bmsdb ARGS`` at each of its kill points in turn, on a fresh copy
    of the archive at ``base``; repair, check whole, and check the clips are
    one of the ``expected`` sets. Returns how many kill points there were;
    counts the problems repaired by kind into ``repaired``."""
    import shutil
    from concurrent.futures import ThreadPoolExecutor

    def run(at: int):
        store = work / f"kill-{at}"
        shutil.copytree(base, store)
        return store, run_to_kill_point(["--store", str(store)] + args, at)

    # a run that is never killed counts the points and must end as expected
    store, outcome = run(0)
    assert outcome.code == 0, outcome.stderr
    count = kill_points_of(outcome)
    assert set(assert_whole(store, references, f"{args[0]} not killed")) == expected[-1]
    shutil.rmtree(store)
    # the killed runs two at a time (the machine has two cores); their repairs
    # and checks here, one at a time
    with ThreadPoolExecutor(2) as pool:
        for at, (store, outcome) in enumerate(pool.map(run, range(1, count + 1)), start=1):
            context = f"{' '.join(args[:2])} killed at point {at} of {count}"
            assert outcome.code == -signal.SIGKILL, (context, outcome.code, outcome.stderr)
            for problem in repair(store, context)["problems"]:
                repaired[problem["kind"]] = repaired.get(problem["kind"], 0) + 1
            names = set(assert_whole(store, references, context))
            assert names in expected, (context, names, expected)
            shutil.rmtree(store)
    return count


def every_kill_point(workdir: Path) -> dict:
    """ingest, rm and index rebuild, each killed at every one of its kill points
    on a two-clip archive: {"points": {command: kill points}, "repaired":
    {problem kind: times}}."""
    variants = make_variants(workdir / "in", per_source=2)
    references = _References(variants)
    base = workdir / "base"
    with Archive.init(base) as archive:
        assert archive.ingest(variants[:2]).ok
    first, second = {v.stem for v in variants[:2]}, variants[2]
    repaired: dict[str, int] = {}
    points = {
        "ingest": kill_points(base, workdir, ["ingest", str(second), "--json"], references,
                              [first, first | {second.stem}], repaired),
        "rm": kill_points(base, workdir, ["rm", variants[0].stem], references,
                          [first, first - {variants[0].stem}], repaired),
        # another faiss factory, so the rebuilt files differ from the old ones
        "index rebuild": kill_points(base, workdir, ["index", "rebuild", "--factory",
                                                     "IVF2,Flat", "--json"],
                                     references, [first], repaired),
    }
    return {"points": points, "repaired": repaired}


def test_commands_killed_at_every_rename_unlink_and_commit(tmp_path):
    found = every_kill_point(tmp_path)
    print(f"kill points: {found}")
    assert all(n >= 4 for n in found["points"].values()), found
    # between them, the kill points leave every kind of debris repair knows
    assert set(found["repaired"]) == {"temp-file", "orphan-file", "missing-file",
                                      "missing-motifs", "stale-index"}, found
