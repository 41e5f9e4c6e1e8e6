"""Clip files against their source text (issue 14: every clip file with its
stored spectrum no larger than its source text by default).

    .venv/bin/python bench/bench_size.py                       # the shared clips
    .venv/bin/python bench/bench_size.py --data /work/data/bandai [--workers 1]
    .venv/bin/python bench/bench_size.py --store ARCHIVE      # an archive already made

Ingests the folders given (default: ../shared/mocap/cmu and ../shared/mocap/bvh)
into a fresh archive with ``bmsdb init`` + ``bmsdb ingest`` (or measures
``--store``), then reports per clip its file over its source file, the worst
clips, the clip files over the text in all, the whole archive folder (catalogue
and pose index included) over the text, and where the worst clip's bytes are
(the storage of each dataset).
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "mocap"
BMSDB = [sys.executable, "-c", "import sys; from bmsdb_cli.main import main; sys.exit(main())"]


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def dataset_bytes(path: Path) -> dict[str, int]:
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj.id.get_storage_size())
                     if isinstance(obj, h5py.Dataset) else None)
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def measure(store: Path) -> dict:
    from bmsdb.store.hdf5 import ClipFile
    rows = []
    for h5 in sorted((store / "clips").glob("*.h5")):
        with ClipFile(h5) as f:
            source = Path(f.source or "")
        if not source.is_file():
            continue
        rows.append({"clip": h5.stem, "file": h5.stat().st_size, "text": source.stat().st_size,
                     "format": source.suffix.lstrip(".").lower()})
    for r in rows:
        r["ratio"] = r["file"] / r["text"]
    rows.sort(key=lambda r: -r["ratio"])
    text = sum(r["text"] for r in rows)
    files = sum(r["file"] for r in rows)
    out = {"clips": len(rows), "text_bytes": text, "clip_file_bytes": files,
           "clip_files_over_text": files / text if text else None,
           "archive_folder_bytes": folder_bytes(store),
           "archive_folder_over_text": folder_bytes(store) / text if text else None,
           "over_1": sum(r["ratio"] > 1.0 for r in rows),
           "worst": rows[:10]}
    for kind in sorted({r["format"] for r in rows}):
        sub = [r for r in rows if r["format"] == kind]
        out[f"worst_{kind}"] = sub[0]["ratio"]
        out[f"{kind}_clip_files_over_text"] = (sum(r["file"] for r in sub)
                                               / sum(r["text"] for r in sub))
    if rows:
        out["worst_clip_datasets"] = dataset_bytes(store / "clips" / f"{rows[0]['clip']}.h5")
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", default=[str(SHARED / "cmu"), str(SHARED / "bvh")])
    parser.add_argument("--store", help="measure this archive instead of ingesting")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--meta", default=str(SHARED / "cmu" / "cmu-mocap-index.tsv"))
    parser.add_argument("--out", default=str(ROOT / "bench" / "out" / "size.json"))
    args = parser.parse_args()
    scratch = None
    if args.store:
        store = Path(args.store)
        seconds = None
    else:
        scratch = Path(tempfile.mkdtemp(prefix="bmsdb-size-"))
        store = scratch / "archive"
        subprocess.run(BMSDB + ["--store", str(store), "init"], check=True, capture_output=True)
        extra = ["--meta", args.meta] if Path(args.meta).is_file() else []
        t = time.perf_counter()
        run = subprocess.run(BMSDB + ["--store", str(store), "ingest", *args.data, *extra,
                                      "--workers", str(args.workers)], capture_output=True, text=True)
        seconds = time.perf_counter() - t
        if run.returncode not in (0, 1):
            sys.exit(f"ingest failed:\n{run.stderr}")
    try:
        result = {"data": args.data if not args.store else None, "store": str(store),
                  "ingest_s": seconds, **measure(store)}
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"{result['clips']} clips, text {result['text_bytes'] / 1e6:.2f} MB, clip files "
          f"{result['clip_file_bytes'] / 1e6:.2f} MB = {result['clip_files_over_text']:.3f} x, "
          f"archive folder {result['archive_folder_over_text']:.3f} x, "
          f"{result['over_1']} clip files over 1.0 x")
    for kind in ("amc", "bvh"):
        if f"worst_{kind}" in result:
            print(f"  {kind}: all {result[f'{kind}_clip_files_over_text']:.3f} x, "
                  f"worst {result[f'worst_{kind}']:.3f} x")
    for r in result["worst"][:5]:
        print(f"  {r['clip']}: {r['file'] / 1e6:.3f} MB / {r['text'] / 1e6:.3f} MB = {r['ratio']:.3f} x")
    if result.get("worst_clip_datasets"):
        top = list(result["worst_clip_datasets"].items())[:6]
        print("  worst clip's datasets: " + ", ".join(f"{k} {v / 1e3:.0f} KB" for k, v in top))


if __name__ == "__main__":
    main()
