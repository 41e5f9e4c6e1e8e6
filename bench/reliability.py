"""Reliability figures: readers fuzzed, commands killed, faults injected,
concurrent writers, and the web server under load.

    .venv/bin/python bench/reliability.py [--kills 50] [--load-seconds 30] [--clients 16]
                                          [--pg postgresql://...] [--json bench/out/reliability.json]

Each part runs the machinery of its test (tests/test_fuzz_readers.py,
test_crash_survival.py, test_faults.py, test_concurrent_writers.py,
test_server_load.py), at the sizes given here, in a temporary folder:

* fuzz: every mutation generator of the fuzz test over every real file
  (fixtures and the shared CMU clips), through the ASF and AMC readers; the
  results counted by class (a value, or which error) and by reason.
* kills: ``ingest``, ``rm`` and ``index rebuild`` SIGKILLed at random seeded
  moments, ``check --repair`` after each, the archive checked whole; and each
  command killed at every rename, unlink and commit.
* faults: bit flips and truncations of a clip file (detected by check, or
  harmless); file-size limits at every stage of an ingest.
* concurrent writers: four ingests at once into one PostgreSQL catalogue
  (``--pg`` or $BMSDB_TEST_PG_URL; else two into SQLite), readers beside them.
* server: ``bmsdb serve`` on loopback, ``--clients`` threads for
  ``--load-seconds``, then the hostile requests of the test.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import sys
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, os.fspath(ROOT / "tests"))
sys.path.insert(0, os.fspath(ROOT))

import bmsdb  # noqa: E402
from bmsdb.errors import BmsdbError  # noqa: E402


def fuzz(files_per_kind: int, rounds: int) -> dict:
    import test_fuzz_readers as fz
    from conftest import FIXTURES, SHARED_CMU
    classes, reasons = Counter(), Counter()
    inputs = 0
    started = time.perf_counter()
    amcs = sorted(FIXTURES.glob("*.amc")) + sorted(SHARED_CMU.glob("*.amc"))[:files_per_kind]
    asfs = sorted(FIXTURES.glob("*.asf")) + sorted(SHARED_CMU.glob("*.asf"))[:files_per_kind]
    for round_ in range(rounds):
        for path in amcs + asfs:
            kind = path.suffix[1:].lower()
            rng = random.Random(f"{path.name}-{round_}")
            data = path.read_bytes()
            skeleton = bmsdb.read_asf(bmsdb.find_asf(path)) if kind == "amc" else None
            if kind == "amc" and len(data) > 600_000:   # as the test: 2000 lines are plenty
                data = b"\n".join(data.split(b"\n")[:2000])
            mutated = (fz.truncations(data, rng, 40 if kind == "amc" else 60)
                       + fz.token_mutations(data, rng, 30 if kind == "amc" else 60)
                       + fz.byte_mutations(data, rng))
            for item in mutated:
                result = fz.read_or_refuse(kind, item, skeleton)  # asserts file and line
                fz.check_result(result)
                inputs += 1
                name = type(result).__name__
                classes[f"{kind}: {name}"] += 1
                if isinstance(result, BmsdbError):
                    reasons[f"{kind}: {_reason(result.message)}"] += 1
    return {"inputs": inputs, "files": len(amcs) + len(asfs), "rounds": rounds,
            "seconds": round(time.perf_counter() - started, 1),
            "classes": dict(classes.most_common()), "reasons": len(reasons),
            "top_reasons": dict(reasons.most_common(12))}


def _reason(message: str) -> str:
    """An error message without its particulars (numbers, quoted text)."""
    message = re.sub(r"'[^']*'|\"[^\"]*\"", "'…'", message)
    return re.sub(r"[-+]?\d[\d.,e+-]*", "N", message)[:80]


def kills(work: Path, count: int, seed: int) -> dict:
    import test_crash_survival as cs
    started = time.perf_counter()
    stats = cs.crash_loop(work / "random", kills=count, seed=seed)
    every = cs.every_kill_point(work / "points")
    points = every["points"]
    return {"random_kills": stats.total_kills, "by_command": stats.kills,
            "finished_runs": stats.finished, "repaired": stats.repairs,
            "clips_reported_ingested": stats.reported, "kills_after_changes": stats.mid_work,
            "clips_of_killed_ingests_absent": stats.lost_unreported,
            "kill_points": points, "kill_points_total": sum(points.values()),
            "kill_points_repaired": every["repaired"],
            "seed": seed, "seconds": round(time.perf_counter() - started, 1)}


def faults(work: Path) -> dict:
    import test_faults as tf
    from bmsdb.archive import Archive
    from conftest import FIXTURES
    started = time.perf_counter()
    base = work / "base"
    with Archive.init(base) as archive:
        assert archive.ingest([FIXTURES / "07_01.amc", FIXTURES / "09_06.amc"],
                              meta=tf.SHEET).ok
    import shutil
    store = work / "damaged"
    shutil.copytree(base, store)
    damage = tf.damage_trials(store, trials=600, seed=5)
    stages = tf.full_disk_sweep(base, work / "disk")
    return {"damage": damage, "full_disk": {"limits": len(stages),
                                            "stages": dict(Counter(stages.values()))},
            "seconds": round(time.perf_counter() - started, 1)}


def concurrent(work: Path, pg_base: str | None) -> dict:
    import test_concurrent_writers as cw
    from bmsdb.archive import Archive
    from test_crash_survival import make_variants
    started = time.perf_counter()
    variants = make_variants(work / "in", per_source=8)
    writers = 4 if pg_base else 2
    batches = [variants[k::writers] for k in range(writers)]
    batches[1] = batches[1] + [variants[0]]   # one clip in two batches: lands once
    first = batches[0].pop(0)
    store = work / "archive"
    schema, admin = None, None
    if pg_base:
        from sqlalchemy import text

        from bmsdb.store.catalogue import make_engine
        from test_archive_support import pg_schema_url
        schema = "bmsdb_bench_" + uuid.uuid4().hex[:12]
        admin = make_engine(pg_base)
        with admin.begin() as conn:
            conn.execute(text(f'CREATE SCHEMA "{schema}"'))
        url = pg_schema_url(pg_base, schema)
    else:
        url = None
    try:
        with Archive.init(store, db_url=url) as archive:
            assert archive.ingest([first]).ok
        readers = cw.Readers(store, phrase_clip=first.stem)
        result = cw.run_writers(store, batches, readers)
        landed = cw._ingested(result) + [first.stem]
        cw._check_landed(store, {p.stem for p in variants}, landed, cw._References(variants))
    finally:
        if schema:
            with admin.begin() as conn:
                conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
            admin.dispose()
    return {"catalogue": "postgresql" if pg_base else "sqlite", "writers": writers,
            "clips_landed_once": len(landed), "refusals_then_retried": sum(result["refused"].values()),
            "reads_meanwhile": len(readers.counts), "cli_queries_meanwhile": readers.cli_runs,
            "seconds": round(time.perf_counter() - started, 1)}


def server(work: Path, seconds: float, clients: int) -> dict:
    import test_server_load as sl
    store = work / "archive"
    clips = sl.make_archive(store)
    hostile = 0
    with sl.serve(store) as (host, port, log):
        result = sl.load(host, port, clips, seconds=seconds, clients=clients)
        for path, status in sl.HOSTILE:
            hostile += sl.request(host, port, path)[0] == status
        for query, names in sl.AS_DATA:
            got, _, body = sl.request(host, port, f"/api/clips?{query}")
            hostile += got == 200 and sorted(c["name"] for c in json.loads(body)["clips"]) == names
    summary = result.summary()
    summary.update({"hostile_requests": len(sl.HOSTILE) + len(sl.AS_DATA),
                    "hostile_answered_right": hostile, "errors_sample": result.errors[:5]})
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=50)
    parser.add_argument("--seed", type=int, default=9)
    parser.add_argument("--fuzz-files", type=int, default=12,
                        help="shared CMU files of each kind fuzzed beside the fixtures")
    parser.add_argument("--fuzz-rounds", type=int, default=2)
    parser.add_argument("--load-seconds", type=float, default=30.0)
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--pg", default=os.environ.get("BMSDB_TEST_PG_URL"))
    parser.add_argument("--only", choices=["fuzz", "kills", "faults", "concurrent", "server"],
                        action="append")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    parts = args.only or ["fuzz", "kills", "faults", "concurrent", "server"]
    out = {}
    with tempfile.TemporaryDirectory(prefix="bmsdb-reliability-") as tmp:
        work = Path(tmp)
        if "fuzz" in parts:
            out["fuzz"] = f = fuzz(args.fuzz_files, args.fuzz_rounds)
            print(f"fuzz: {f['inputs']:,} mutated inputs from {f['files']} real files "
                  f"x {f['rounds']} rounds in {f['seconds']} s; no crash")
            for name, n in f["classes"].items():
                print(f"  {name:28s} {n:7,}")
            print(f"  {f['reasons']} distinct error reasons; the commonest:")
            for reason, n in f["top_reasons"].items():
                print(f"    {n:6,}  {reason}")
        if "kills" in parts:
            out["kills"] = k = kills(work / "kills", args.kills, args.seed)
            print(f"kills: {k['random_kills']} random SIGKILLs survived {k['by_command']} "
                  f"(seed {k['seed']}; {k['finished_runs']} ran to their end), each followed by "
                  f"check --repair and a whole archive")
            print(f"  {k['kills_after_changes']} kills after the command had changed something; "
                  f"repaired: {k['repaired']}; clips reported ingested {k['clips_reported_ingested']}, "
                  f"all read back bit-identical; clips of killed ingests absent "
                  f"{k['clips_of_killed_ingests_absent']}")
            print(f"  every kill point: {k['kill_points']} ({k['kill_points_total']} kills), "
                  f"repaired {k['kill_points_repaired']}; {k['seconds']} s")
        if "faults" in parts:
            out["faults"] = fa = faults(work / "faults")
            d = fa["damage"]
            print(f"faults: {d['trials']} damages of a clip file ({d['truncations']} truncations): "
                  f"{d['detected']} detected by check {d['kinds']}, {d['harmless']} harmless "
                  f"(read back bit-identical), 0 wrong reads")
            print(f"  full disk: {fa['full_disk']['limits']} file-size limits, outcome by stage "
                  f"{fa['full_disk']['stages']}; every failure left the archive as it was; "
                  f"{fa['seconds']} s")
        if "concurrent" in parts:
            out["concurrent"] = c = concurrent(work / "concurrent", args.pg)
            print(f"concurrent writers: {c['writers']} ingests at once into one {c['catalogue']} "
                  f"catalogue: {c['clips_landed_once']} clips landed once each "
                  f"({c['refusals_then_retried']} lock refusals, retried); "
                  f"{c['reads_meanwhile']} reads and {c['cli_queries_meanwhile']} CLI queries "
                  f"meanwhile, all answered; {c['seconds']} s")
        if "server" in parts:
            out["server"] = s = server(work / "server", args.load_seconds, args.clients)
            print(f"server: {s['requests']:,} requests from {s['clients']} clients in "
                  f"{s['seconds']} s ({s['per_second']}/s), {s['errors']} errors, "
                  f"p50 {s['p50_ms']} ms, p99 {s['p99_ms']} ms")
            for kind, v in s["by_kind"].items():
                print(f"  {kind:9s} n={v['n']:6,}  p50 {v['p50_ms']:7.1f} ms  p99 {v['p99_ms']:7.1f} ms")
            print(f"  hostile requests: {s['hostile_answered_right']}/{s['hostile_requests']} "
                  "answered with a 4xx or as plain data")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
