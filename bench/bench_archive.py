"""A real archive: the Bandai-Namco Research Motion dataset and the shared CMU
clips, ingested, listed, queried and served, in one run.

    nice .venv/bin/python bench/bench_archive.py --data /work/data/bandai
        [--cmu ../shared/mocap/cmu] [--workers 1,2] [--limit N] [--runs 20] [--json out.json]

``--data`` holds the dataset's BVH files (dataset-1/ and dataset-2/, or any
folders below it): the dataset is CC BY-NC 4.0, so it is read from where it
lies and never copied into the project. Each ``--workers`` count ingests
everything into a fresh archive in a temporary folder (motifs, pose states and
index included: what ``bmsdb ingest`` does). The last archive is then measured:

* size on disk against the source text;
* ``ls``, ``ls --motif``, ``show``, ``query motif``, ``query like`` and a 2 s
  ``query phrase --reflected``: p50/p95 in-process (library calls) and through
  the CLI (a new process each time);
* ``serve``: start-up (process start to the first answer), resident memory
  after start, after the archive page and after clip pages and a query, the
  archive page's first screen and clip page times (over HTTP, as the page asks).
"""
from __future__ import annotations

import argparse
import http.client
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, os.fspath(ROOT))

from bmsdb.archive import Archive, find_motion_files  # noqa: E402
from bmsdb.retrieval import clips_with_motif, like_query, motif_query, phrase_query  # noqa: E402
from bmsdb.web.testing import free_port  # noqa: E402

SCRIPT = Path(sys.executable).parent / "bmsdb"
BMSDB = [os.fspath(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "bmsdb_cli"]


def sources(data: Path, cmu: Path, limit: int | None) -> list[Path]:
    bvh = sorted(p for p in find_motion_files([data]) if p.suffix.lower() == ".bvh")
    if limit:
        bvh = bvh[:limit]
    return sorted(cmu.glob("*.amc")) + bvh


def ingest(store: Path, files: list[Path], cmu: Path, workers: int) -> dict:
    started = time.perf_counter()
    with Archive.init(store) as archive:
        report = archive.ingest(files, meta=cmu / "cmu-mocap-index.tsv", workers=workers)
        seconds = time.perf_counter() - started
        rows = archive.list_clips()
        status = archive.index_status()
    frames = sum(r["frames"] for r in rows)
    return {"workers": workers, "seconds": round(seconds, 1), "clips": len(rows),
            "failed": len(report.failed), "frames": frames,
            "frames_per_s": round(frames / seconds), "index": status.get("factory"),
            "index_frames": status.get("ntotal"), "index_stale": status.get("stale")}


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def percentiles(times: list[float]) -> dict:
    ms = np.asarray(times) * 1000
    return {"p50_ms": round(float(np.percentile(ms, 50)), 1),
            "p95_ms": round(float(np.percentile(ms, 95)), 1), "n": len(times)}


def timed(job, runs: int) -> dict:
    job()   # the first call loads code and caches: not counted
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        job()
        times.append(time.perf_counter() - t)
    return percentiles(times)


def commands(store: Path, clip: str, fps: float, motif: str, runs: int) -> dict:
    """The six commands, in-process and through the CLI."""
    two_s = int(round(2 * fps))
    with Archive.open(store) as archive:
        index = archive.open_pose_index()
        index.embeddings()
        lib = {
            "ls": lambda: archive.list_clips(),
            "ls --motif": lambda: clips_with_motif(archive, motif),
            "show": lambda: archive.describe(clip),
            "query motif": lambda: motif_query(archive, motif, limit=10),
            "query like": lambda: like_query(archive, clip),
            # the index opened once, as a server keeps it; the CLI opens it every time
            "query phrase --reflected (2 s)": lambda: phrase_query(
                archive, clip, 10, 10 + two_s, reflected=True, index=index),
        }
        in_process = {name: timed(job, runs) for name, job in lib.items()}
    argv = {
        "ls": ["ls"], "ls --motif": ["ls", "--motif", motif], "show": ["show", clip],
        "query motif": ["query", "motif", motif, "--top", "10"],
        "query like": ["query", "like", clip],
        "query phrase --reflected (2 s)": ["query", "phrase", clip, "--start", "10", "--end",
                                           str(10 + two_s), "--reflected"],
    }
    cli = {}
    for name, args in argv.items():
        def run(args=args):
            subprocess.run(BMSDB + ["--store", os.fspath(store)] + args, cwd=ROOT, check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cli[name] = timed(run, max(3, runs // 4))
    return {"in_process": in_process, "cli": cli}


def get(port: int, path: str) -> tuple[int, bytes, float]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    t = time.perf_counter()
    try:
        conn.request("GET", path)
        r = conn.getresponse()
        body = r.read()
        return r.status, body, time.perf_counter() - t
    finally:
        conn.close()


def rss_mb(pid: int) -> float:
    import psutil
    return round(psutil.Process(pid).memory_info().rss / 2**20, 1)


def file_backed_mb(pid: int) -> float:
    """The part of the resident set that maps files (libraries' code, the pose
    index's memory-mapped lists): shared with the page cache, and more or less
    of it mapped as the kernel maps cached neighbours of a page touched, so the
    resident figure moves from run to run by that much (/proc/PID/smaps_rollup)."""
    fields = {}
    with open(f"/proc/{pid}/smaps_rollup") as fh:
        for line in fh:
            key, _, rest = line.partition(":")
            if rest.strip().endswith("kB"):
                fields[key] = int(rest.split()[0])
    return round((fields["Rss"] - fields["Anonymous"] - fields.get("Shmem", 0)) / 1024, 1)


def serve(store: Path, clips: list[str], runs: int) -> dict:
    port = free_port()
    started = time.perf_counter()
    process = subprocess.Popen(BMSDB + ["--store", os.fspath(store), "serve", "--port", str(port)],
                               cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    out = {}
    try:
        while True:
            try:
                if get(port, "/api/status")[0] == 200:
                    break
            except OSError:
                time.sleep(0.02)
            if process.poll() is not None or time.perf_counter() - started > 120:
                raise SystemExit("bmsdb serve did not start")
        out["startup_s"] = round(time.perf_counter() - started, 2)
        out["rss_after_start_mb"] = rss_mb(process.pid)
        first = [get(port, "/")[2] + get(port, "/api/clips?limit=100")[2] for _ in range(runs)]
        out["archive_page_first_screen"] = percentiles(first)
        filtered = [get(port, "/api/clips?limit=100&q=walk&motif=stillness")[2] for _ in range(runs)]
        out["archive_page_filtered"] = percentiles(filtered)
        deep = [get(port, f"/api/clips?limit=100&offset={k * 100}")[2] for k in range(runs)]
        out["archive_page_deeper_pages"] = percentiles(deep)
        out["rss_after_archive_page_mb"] = rss_mb(process.pid)
        cold, warm = [], []
        for name in clips:
            api = f"/api/clips/{name}"
            page = ["/clip/" + name, api, api + "/spectrum.png?view=triangle",
                    api + "/spectrum.png?view=square", api + "/poses?format=f32&max=20000",
                    api + "/motifs"]
            cold.append(sum(get(port, p)[2] for p in page))
            warm.append(sum(get(port, p)[2] for p in page))
        out["clip_page_first_visit"] = percentiles(cold)
        out["clip_page_again"] = percentiles(warm)
        status, body, _ = get(port, "/api/status")
        out["pose_index_prepared"] = json.loads(body)["warm"].get("prepared")
        q = [get(port, f"/api/query/phrase?clip={clips[0]}&start=10&end=70&reflected=true")
             for _ in range(5)]
        assert all(s == 200 for s, _, _ in q), q[0][1][:300]
        out["phrase_over_http"] = percentiles([t for _, _, t in q])
        out["rss_after_clip_pages_and_queries_mb"] = rss_mb(process.pid)
        out["file_backed_after_clip_pages_and_queries_mb"] = file_backed_mb(process.pid)
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=30)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="the Bandai-Namco BVH files (a folder)")
    parser.add_argument("--cmu", default=os.fspath(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--limit", type=int, help="at most this many BVH files (a quick run)")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--json")
    parser.add_argument("--serve-only", metavar="ARCHIVE",
                        help="only the serve figures, on an archive already ingested")
    args = parser.parse_args()
    if args.serve_only:
        return serve_only(Path(args.serve_only), args.runs)
    if not args.data:
        parser.error("--data is needed (or --serve-only ARCHIVE)")
    data, cmu = Path(args.data), Path(args.cmu)
    files = sources(data, cmu, args.limit)
    source_bytes = sum(p.stat().st_size for p in files) + sum(
        p.stat().st_size for p in cmu.glob("*.asf"))
    print(f"sources: {len(files)} files ({sum(p.suffix == '.bvh' for p in files)} BVH), "
          f"{source_bytes / 1e6:.0f} MB of text")
    out = {"files": len(files), "source_bytes": source_bytes, "ingest": []}
    with tempfile.TemporaryDirectory(prefix="bmsdb-archive-", dir=os.environ.get("TMPDIR")) as tmp:
        store = None
        for workers in [int(w) for w in args.workers.split(",")]:
            store = Path(tmp) / f"archive-{workers}"
            r = ingest(store, files, cmu, workers)
            out["ingest"].append(r)
            print(f"ingest, {workers} worker(s): {r['clips']} clips, {r['frames']:,} frames in "
                  f"{r['seconds']} s = {r['frames_per_s']:,} frames/s ({r['failed']} failed); "
                  f"index {r['index']} of {r['index_frames']:,} frames, stale {r['index_stale']}")
        size = folder_bytes(store)
        out["archive_bytes"] = size
        print(f"archive: {size / 1e6:.0f} MB = {size / source_bytes:.2f}x the source text")
        with Archive.open(store) as archive:
            rows = archive.list_clips()
            stored = {m: len(clips_with_motif(archive, m)) for m in ("stillness", "anti_phase")}
        motif = max(stored, key=stored.get)
        bvh = [r for r in rows if r["fps"] <= 60 and r["frames"] > 200]
        clip = bvh[len(bvh) // 2] if bvh else rows[0]
        out["commands"] = c = commands(store, clip["name"], clip["fps"], motif, args.runs)
        print(f"commands on {clip['name']} ({clip['frames']} frames at {clip['fps']:g} fps), "
              f"motif {motif}:")
        for name in c["in_process"]:
            a, b = c["in_process"][name], c["cli"][name]
            print(f"  {name:32s} in-process p50 {a['p50_ms']:7.1f} p95 {a['p95_ms']:7.1f} ms"
                  f"   CLI p50 {b['p50_ms']:7.1f} p95 {b['p95_ms']:7.1f} ms")
        picks = _picks(rows)
        out["serve"] = s = serve(store, picks, args.runs)
        print_serve(s, len(picks))
    if args.json:
        write_json(Path(args.json), out)
    return 0


def print_serve(s: dict, picks: int) -> None:
    print(f"serve: up in {s['startup_s']} s, {s['rss_after_start_mb']} MB resident; "
          f"{s['rss_after_archive_page_mb']} MB after the archive page, "
          f"{s['rss_after_clip_pages_and_queries_mb']} MB after {picks} clip pages and queries "
          f"(of which {s['file_backed_after_clip_pages_and_queries_mb']} MB maps files)")
    for key in ("archive_page_first_screen", "archive_page_filtered", "archive_page_deeper_pages",
                "clip_page_first_visit", "clip_page_again", "phrase_over_http"):
        print(f"  {key:28s} p50 {s[key]['p50_ms']:7.1f} ms  p95 {s[key]['p95_ms']:7.1f} ms")


def _picks(rows: list[dict]) -> list[str]:
    """Eight clips spread over the archive, the longest first (the phrase query
    takes frames 10-70 of the first)."""
    spread = rows[:: max(1, len(rows) // 8)][:8]
    return [r["name"] for r in sorted(spread, key=lambda r: -r["duration_s"])]


def serve_only(store: Path, runs: int) -> int:
    with Archive.open(store) as archive:
        rows = archive.list_clips()
    picks = _picks(rows)
    print(f"archive {store}: {len(rows)} clips")
    print_serve(serve(store, picks, runs), len(picks))
    return 0


def write_json(path: Path, figures: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
