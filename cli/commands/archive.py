"""The archive commands: ingest, ls, show, rm, export, check (``init`` is in
:mod:`.init`, as its help needs the clip file's storage kinds).

Each parses its options, calls one :class:`bmsdb.archive.Archive` method and
renders the result as a table (people) or ``--json`` (scripts). The library is
imported when a command runs, so that ``bmsdb ls`` starts quickly.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import List, Optional

import typer

from ..main import store_of
from ..options import RIG_OPTION, UNIT_OPTION, UP_OPTION, read_options
from ..output import JSON_OPTION, print_fields, print_json, print_table
from ..progress import progress_bar


def register(app: typer.Typer) -> None:
    app.command("ingest")(ingest)
    app.command("ls")(ls)
    app.command("show")(show)
    app.command("rm")(rm)
    app.command("export")(export)
    app.command("check")(check)


def _open(ctx: typer.Context):
    from bmsdb.archive import Archive
    return Archive.open(store_of(ctx))


def ingest(ctx: typer.Context,
           paths: List[str] = typer.Argument(..., help="Motion files (AMC, BVH) and folders "
                                                       "(searched recursively for *.amc, *.bvh)."),
           asf: Optional[str] = typer.Option(None, "--asf", help="One ASF for every clip "
                                             "(default: found beside each AMC by CMU naming)."),
           fps: Optional[float] = typer.Option(None, "--fps", help="One frame rate for every "
                                               "clip (default: the sheet's framerate, else the "
                                               "file's own (BVH), else 120)."),
           meta: Optional[str] = typer.Option(None, "--meta", help="Metadata sheet (TSV, CMU "
                                              "index format: trial_id, framerate, ...)."),
           workers: int = typer.Option(1, "--workers", min=1, help="Worker processes."),
           dask: Optional[str] = typer.Option(None, "--dask", help="Run the workers on this "
                                              "Dask scheduler (address, e.g. tcp://host:8786)."),
           strict: bool = typer.Option(False, "--strict", help="All or nothing: any bad "
                                       "file leaves the archive as it was."),
           unit: Optional[str] = UNIT_OPTION, up: Optional[str] = UP_OPTION,
           rig: Optional[str] = RIG_OPTION,
           json: bool = JSON_OPTION):
    """Ingest motion files (AMC beside BVH, any rig) into the archive; exit 1 when any
    file failed."""
    with _open(ctx) as archive, _dask_executor(dask) as (executor, slots), \
            progress_bar("ingest", quiet=json) as progress:
        report = archive.ingest(paths, asf=asf, fps=fps, meta=meta,
                                workers=slots or workers, executor=executor, strict=strict,
                                progress=progress, **read_options(unit, up, rig))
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
        from bmsdb.errors import BmsdbError   # exit 1: some files failed, each listed above
        raise BmsdbError(f"{len(report.failed)} of {report.files} files failed"
                         + ("; --strict: nothing was ingested" if not report.committed else ""))


def ls(ctx: typer.Context,
       where: List[str] = typer.Option([], "--where", help="KEY=VALUE: a column (name, "
                                       "subject, fps, frames, duration, skeleton, format, "
                                       "rig) or a metadata key; repeat to combine."),
       format: Optional[str] = typer.Option(None, "--format", metavar="FORMAT",
                                            help="Only clips read from this format (amc, bvh)."),
       motif: Optional[str] = typer.Option(None, "--motif", metavar="NAME",
                                           help="Only clips with this motif (e.g. anti_phase), "
                                                "with the segments that have it."),
       sort: Optional[str] = typer.Option(None, "--sort", metavar="symmetry",
                                          help="symmetry: only the walks, least symmetric "
                                               "legs first (bmsdb symmetry)."),
       json: bool = JSON_OPTION):
    """List the clips in the archive."""
    conditions = _parse_where(where) + ([("format", format)] if format else [])
    if motif is None:
        from bmsdb.listing import list_clips   # the quick path: no SQLAlchemy when it can
        rows = list_clips(store_of(ctx), conditions)
    else:
        from bmsdb.listing import list_clips_with_motif   # likewise
        rows = list_clips_with_motif(store_of(ctx), motif, conditions)
    if sort is not None:
        with _open(ctx) as archive:
            rows = _by_symmetry(archive, rows, sort)
    if json:
        print_json(rows)
        return
    if motif is not None:
        print_table([{"name": r["name"], "frames": r["frames"], "fps": r["fps"],
                      "segments": r["motif_segments"], "found": r["motif_count"],
                      "best_score": r["motif_best_score"]} for r in rows])
        return
    print_table([{"id": r["id"], "name": r["name"], "format": r["format"],
                  "subject": r["subject"], "frames": r["frames"], "fps": r["fps"],
                  "duration_s": r["duration_s"],
                  **({"symmetry": r["symmetry"]} if sort else {}),
                  "description": r["metadata"].get("description")} for r in rows])


def _by_symmetry(archive, rows: list[dict], sort: str) -> list[dict]:
    """The gait clips of ``rows`` with their legs' symmetry, least symmetric first."""
    if sort != "symmetry":
        raise typer.BadParameter(f"--sort takes symmetry, not {sort!r}")
    from bmsdb.store.symmetry_rows import stored_symmetry
    with archive.catalogue.session() as s:
        figures = stored_symmetry(s)   # every gait clip: rows may be the whole archive
    legs = {n: next((p["symmetry"] for p in d["parts"] if p["part"] == "legs"), None)
            for n, d in figures.items()}
    kept = [dict(r, symmetry=legs[r["name"]]) for r in rows if r["name"] in figures]
    return sorted(kept, key=lambda r: (r["symmetry"] is None, r["symmetry"] or 0.0))


def show(ctx: typer.Context, clip: str = typer.Argument(..., help="Clip name."),
         json: bool = JSON_OPTION):
    """Everything the archive knows about one clip."""
    with _open(ctx) as archive:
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
    with _open(ctx) as archive:
        done = archive.remove(clip)
    typer.echo(f"removed {done['clip']} (id {done['id']}, {done['h5_path']})", err=True)


def export(ctx: typer.Context, clip: str = typer.Argument(..., help="Clip name."),
           out: str = typer.Option(..., "-o", "--out", help="File to write."),
           format: Optional[str] = typer.Option(None, "--format", metavar="FORMAT",
                                                help="amc or bvh (default: the output's "
                                                     "suffix, else the clip's own format)."),
           mirrored: bool = typer.Option(False, "--mirrored", help="Write the mirror image.")):
    """Write an archived clip back out: in its own format exactly as ingested, or
    converted (an AMC clip as BVH poses the same)."""
    with _open(ctx) as archive:
        written = archive.export(clip, out, mirrored=mirrored, format=format)
    typer.echo(f"wrote {out} ({written.frames} frames of {written.name})", err=True)


def check(ctx: typer.Context,
          repair: bool = typer.Option(False, "--repair", help="Fix what is safe to fix "
                                      "and say what was done."),
          json: bool = JSON_OPTION):
    """Check that catalogue and clip files agree; exit 4 when something is left wrong."""
    with _open(ctx) as archive, progress_bar("check", quiet=json) as progress:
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
        from bmsdb.errors import IntegrityError
        left = sum(not p.repaired for p in report.problems)
        raise IntegrityError(f"the archive is not consistent: {left} problem"
                             f"{'s' * (left != 1)} left (listed above)")


def _parse_where(items: list[str]) -> list[tuple[str, str]]:
    from bmsdb.errors import ParameterError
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
    from bmsdb.errors import ParameterError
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
