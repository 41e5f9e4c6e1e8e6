"""The archive commands: init, ingest, ls, show, rm, export, check.

Each parses its options, calls one :class:`bmsdb.archive.Archive` method and
renders the result as a table (people) or ``--json`` (scripts).
"""
from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import List, Optional

import click
import typer

from bmsdb.archive import Archive
from bmsdb.errors import BmsdbError, IntegrityError, ParameterError
from bmsdb.store.hdf5 import QUATERNION_STORAGE

from ..main import store_of
from ..output import print_fields, print_json, print_table

JSON_OPTION = typer.Option(False, "--json", help="Print JSON.")


class IngestFailed(BmsdbError):
    """Some files of an ingest failed (each was listed on stderr)."""

    exit_code = 1


def register(app: typer.Typer) -> None:
    app.command("init")(init)
    app.command("ingest")(ingest)
    app.command("ls")(ls)
    app.command("show")(show)
    app.command("rm")(rm)
    app.command("export")(export)
    app.command("check")(check)


def init(ctx: typer.Context,
         db: Optional[str] = typer.Option(
             None, "--db", help="Catalogue database URL, e.g. postgresql://user@host/db "
                                "(default: SQLite inside the archive folder)."),
         quaternions: str = typer.Option(
             "float64", "--quaternions",
             help=f"How clip files keep quaternions: {', '.join(QUATERNION_STORAGE)} "
                  "(none: recomputed exactly from the AMC values; smallest archive)."),
         json: bool = JSON_OPTION):
    """Create the archive (--store DIR, default ./bmsdb-archive) and migrate its catalogue."""
    with Archive.init(store_of(ctx), db_url=db, quaternions=quaternions) as archive:
        info = archive.info()
    if json:
        print_json(info)
    else:
        print_fields(list(info.items()))


def ingest(ctx: typer.Context,
           paths: List[str] = typer.Argument(..., help="AMC files and folders (searched "
                                                       "recursively for *.amc)."),
           asf: Optional[str] = typer.Option(None, "--asf", help="One ASF for every clip "
                                             "(default: found beside each AMC by CMU naming)."),
           fps: Optional[float] = typer.Option(None, "--fps", help="One frame rate for every "
                                               "clip (default: the sheet's framerate, else 120)."),
           meta: Optional[str] = typer.Option(None, "--meta", help="Metadata sheet (TSV, CMU "
                                              "index format: trial_id, framerate, ...)."),
           workers: int = typer.Option(1, "--workers", min=1, help="Worker processes."),
           dask: Optional[str] = typer.Option(None, "--dask", help="Run the workers on this "
                                              "Dask scheduler (address, e.g. tcp://host:8786)."),
           strict: bool = typer.Option(False, "--strict", help="All or nothing: any bad "
                                       "file leaves the archive as it was."),
           json: bool = JSON_OPTION):
    """Ingest AMC clips into the archive; exit 1 when any file failed."""
    with Archive.open(store_of(ctx)) as archive, _dask_executor(dask) as (executor, slots), \
            _progress_bar("ingest") as progress:
        report = archive.ingest(paths, asf=asf, fps=fps, meta=meta,
                                workers=slots or workers, executor=executor, strict=strict,
                                progress=progress)
    for f in report.failed:
        where = f["file"] if f["line"] is None else f"{f['file']}:{f['line']}"
        typer.echo(f"bmsdb: failed: {where}: {f['message']}", err=True)
    for warning in report.warnings:  # e.g. the index was not updated: say so, also in a table
        typer.echo(f"bmsdb: warning: {warning}", err=True)
    if json:
        print_json(report.to_dict())
    else:
        summary = (f"ingested {len(report.ingested)}, skipped {len(report.skipped)} "
                   f"(already archived), failed {len(report.failed)}")
        if not report.committed:
            summary += "; --strict: nothing was ingested"
        typer.echo(summary)
    if not report.ok:
        raise IngestFailed(f"{len(report.failed)} of {report.files} files failed"
                           + ("; --strict: nothing was ingested" if not report.committed else ""))


def ls(ctx: typer.Context,
       where: List[str] = typer.Option([], "--where", help="KEY=VALUE: a column (name, "
                                       "subject, fps, frames, duration, skeleton) or a "
                                       "metadata key; repeat to combine."),
       motif: Optional[str] = typer.Option(None, "--motif", metavar="NAME",
                                           help="Only clips with this motif (e.g. anti_phase), "
                                                "with the segments that have it."),
       json: bool = JSON_OPTION):
    """List the clips in the archive."""
    with Archive.open(store_of(ctx)) as archive:
        rows = archive.list_clips(_parse_where(where))
        if motif is not None:
            from bmsdb.retrieval import clips_with_motif
            having = {r["clip"]: r for r in clips_with_motif(archive, motif)}
            rows = [dict(r, motif=motif, motif_segments=having[r["name"]]["segments"],
                         motif_count=having[r["name"]]["count"],
                         motif_best_score=having[r["name"]]["best_score"])
                    for r in rows if r["name"] in having]
    if json:
        print_json(rows)
        return
    if motif is not None:
        print_table([{"name": r["name"], "frames": r["frames"], "fps": r["fps"],
                      "segments": r["motif_segments"], "found": r["motif_count"],
                      "best_score": r["motif_best_score"]} for r in rows])
        return
    print_table([{"id": r["id"], "name": r["name"], "subject": r["subject"],
                  "frames": r["frames"], "fps": r["fps"], "duration_s": r["duration_s"],
                  "description": r["metadata"].get("description")} for r in rows])


def show(ctx: typer.Context, clip: str = typer.Argument(..., help="Clip name."),
         json: bool = JSON_OPTION):
    """Everything the archive knows about one clip."""
    with Archive.open(store_of(ctx)) as archive:
        info = archive.describe(clip)
    if json:
        print_json(info)
        return
    metadata = info.pop("metadata")
    derived = info.pop("derived", [])
    info["bones"] = len(info.get("bones", []))
    print_fields(list(info.items()) + [(f"metadata.{k}", v) for k, v in metadata.items()]
                 + [(f"derived.{d['kind']}", d["params"]) for d in derived])


def rm(ctx: typer.Context, clip: str = typer.Argument(..., help="Clip name.")):
    """Remove a clip from the archive (its row and its HDF5 file)."""
    with Archive.open(store_of(ctx)) as archive:
        done = archive.remove(clip)
    typer.echo(f"removed {done['clip']} (id {done['id']}, {done['h5_path']})", err=True)


def export(ctx: typer.Context, clip: str = typer.Argument(..., help="Clip name."),
           out: str = typer.Option(..., "-o", "--out", help="AMC file to write."),
           mirrored: bool = typer.Option(False, "--mirrored", help="Write the mirror image.")):
    """Write an archived clip back out as an AMC file."""
    with Archive.open(store_of(ctx)) as archive:
        written = archive.export(clip, out, mirrored=mirrored)
    typer.echo(f"wrote {out} ({written.frames} frames of {written.name})", err=True)


def check(ctx: typer.Context,
          repair: bool = typer.Option(False, "--repair", help="Fix what is safe to fix "
                                      "and say what was done."),
          json: bool = JSON_OPTION):
    """Check that catalogue and clip files agree; exit 4 when something is left wrong."""
    with Archive.open(store_of(ctx)) as archive, _progress_bar("check") as progress:
        report = archive.check(repair=repair, progress=progress)
    if json:
        print_json(report.to_dict())
    else:
        if report.problems:
            print_table([{"problem": p.kind, "path": p.path, "clip": p.clip,
                          "detail": p.detail, "done": p.action} for p in report.problems])
        state = "consistent" if report.ok else "NOT consistent"
        typer.echo(f"{state}: {report.clips} clips, {report.files} files, "
                   f"{report.verified} verified, {len(report.problems)} problems"
                   + (f", {sum(p.repaired for p in report.problems)} repaired" if repair else "")
                   + ("; a writer is running, temp files not checked"
                      if report.writer_active else ""))
    if not report.ok:
        left = sum(not p.repaired for p in report.problems)
        raise IntegrityError(f"the archive is not consistent: {left} problem"
                             f"{'s' * (left != 1)} left (listed above)")


def _parse_where(items: list[str]) -> list[tuple[str, str]]:
    pairs = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"--where takes KEY=VALUE, got {item!r}")
        pairs.append((key.strip(), value))
    return pairs


@contextmanager
def _dask_executor(address: str | None):
    """(executor, worker slots) of a Dask scheduler, or (None, None)."""
    if not address:
        yield None, None
        return
    try:
        from dask.distributed import Client
    except ImportError:
        raise ParameterError("--dask needs dask.distributed: pip install 'bmsdb[dask]'") from None
    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise ParameterError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        yield client.get_executor(), max(1, sum(client.nthreads().values()))
    finally:
        client.close()


@contextmanager
def _progress_bar(label: str):
    """A progress callback drawing a bar on stderr (just the label when not a terminal)."""
    state = {"bar": None, "done": 0}

    def progress(done: int, total: int, _item: str) -> None:
        if not sys.stderr.isatty():
            return
        if state["bar"] is None:
            state["bar"] = click.progressbar(length=total, label=label, file=sys.stderr)
            state["bar"].__enter__()
        state["bar"].update(done - state["done"])
        state["done"] = done

    try:
        yield progress
    finally:
        if state["bar"] is not None:
            state["bar"].__exit__(None, None, None)
