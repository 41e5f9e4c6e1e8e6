"""The archive: HDF5 clip files and the SQL catalogue (later the index), composed.

::

    archive = Archive.init("bmsdb-archive")                # or Archive.open(...)
    report = archive.ingest(["mocap/"], meta="cmu-mocap-index.tsv", workers=2)
    clip = archive.load_clip("07_01")                      # exactly as ingested
    archive.put_derived(clip, "spectrum-summary", {"joints": "paper"}, {"band": band})

Ingest runs in two roles. Workers (processes, or any
``concurrent.futures.Executor`` such as a Dask client's) read a motion file (any
format of :mod:`bmsdb.io.formats`),
compute the quaternions and write a complete HDF5 file under a temporary name.
The driver alone touches the catalogue: for each finished file, in input order,
it renames the file into ``clips/`` and then commits its row. A crash between the
two leaves a file without a row, which ``check --repair`` adopts, and never a row
without its file.
"""
from __future__ import annotations

import hashlib
import math
import multiprocessing
import os
import time
from collections import deque
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import timezone
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

from sqlalchemy import delete, select
from sqlalchemy.exc import SQLAlchemyError

from .versions import __version__
from .clip import Clip, frame_rate_for
from .resolve import load_clip  # noqa: F401  (bmsdb.archive.load_clip, as before)
from .errors import BmsdbError, NotFoundError, ParameterError, ParseError, StoreError
from .io._text import read_bytes
from .io.formats import motion_suffixes, read_source
from .io.metadata import ID_COLUMNS, read_metadata_sheet
from .store import migrate
from .store.catalogue import Catalogue, database_error, describe_url, enable_wal
from .store.folder import ArchiveFolder
from .store.models import Clip as ClipRow
from .store.motif_rows import analysed_clip_ids, store_motifs, store_new_motifs
from .store.symmetry_rows import store_new_symmetry

if TYPE_CHECKING:  # annotations only: the check is imported where it runs
    from .store.check import CheckReport

#: progress(done, total, item): called by long operations after each step.
Progress = Callable[[int, int, str], None]
CREATED_BY = f"bmsdb {__version__}"
INDEX_DIR = "index"
#: Sheet columns that are not kept as metadata: the id, and the frame rate (a column).
_NOT_METADATA = {"framerate"}
#: Finished clips committed in one transaction (one directory fsync, one commit):
#: a commit each cost about as much as a clip's whole HDF5 write.
MAX_COMMIT_BATCH = 32
#: With workers, results are gathered for up to this long before a commit: they
#: come back one by one, and a commit of one clip cost a directory fsync and a
#: transaction of its own (most batches held one clip).
COMMIT_EVERY_S = 0.5


# ---- ingest: what one file needs, what it gave -----------------------------
@dataclass(frozen=True)
class IngestJob:
    """One motion file to convert (sent to a worker process, so plain data only).
    ``fps`` None: the file's own rate (BVH), else 120; ``options`` go to the
    format's reader (``asf`` for AMC; ``unit``, ``up``, ``rig`` for BVH)."""

    path: str
    source: str  # the absolute path, recorded as provenance
    name: str
    fps: float | None
    metadata: dict
    temp_path: str
    quaternions: str
    options: dict = field(default_factory=dict)


@dataclass
class IngestReport:
    """What an ingest did. ``committed`` is False when ``strict`` refused the batch
    (then nothing in the archive changed)."""

    files: int = 0
    ingested: list[dict] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    failed: list[dict] = field(default_factory=list)
    strict: bool = False
    committed: bool = True
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed

    def to_dict(self) -> dict:
        return {"ok": self.ok, "committed": self.committed, "strict": self.strict,
                "files": self.files, "ingested": self.ingested, "skipped": self.skipped,
                "failed": self.failed, "warnings": self.warnings}


def failure(file, exc: BaseException, clip: str | None = None) -> dict:
    """A failed file as plain data: file, line, reason."""
    if isinstance(exc, BmsdbError):
        return {"file": os.fspath(file), "line": exc.line, "clip": exc.clip or clip,
                "error": type(exc).__name__, "message": exc.message}
    return {"file": os.fspath(file), "line": None, "clip": clip,
            "error": type(exc).__name__, "message": f"internal error: {exc}"}


# ---- the worker side ---------------------------------------------------------------
def prepare_clip_file(job: IngestJob) -> dict:
    """Worker: read one motion file, write its complete HDF5 file at
    ``job.temp_path``. Returns plain data (errors too: exceptions do not cross
    processes well)."""
    from .poses import clip_analysis
    from .spectra.stored import clip_stored_spectra
    from .store.hdf5 import sha256_text, write_clip_file
    try:
        read = read_source(job.path, **job.options)
        fps = job.fps if job.fps is not None else (read.fps or frame_rate_for(job.name, None, None))
        clip = Clip(job.name, read.skeleton, read.motion, fps, source=job.source,
                    metadata=job.metadata)
        content = hashlib.sha256(read.content).hexdigest()
        spectra = clip_stored_spectra(clip)
        analysis = clip_analysis(clip, spectra)   # motifs and index states, in the worker too
        payload = write_clip_file(job.temp_path, clip, skeleton_text=read.skeleton_text,
                                  skeleton_format=read.skeleton_format, options=read.options,
                                  content_sha256=content, quaternions=job.quaternions,
                                  created_by=CREATED_BY, spectra=spectra)
    except BaseException as exc:
        _unlink(job.temp_path)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return {"ok": False, "failure": failure(job.path, exc, job.name)}
    sk = read.skeleton
    return {"ok": True, "content_sha256": content, "payload_sha256": payload,
            "fps": clip.fps, "frames": clip.frames, "skeleton_name": sk.name,
            "skeleton_text": read.skeleton_text,
            "skeleton_sha256": sha256_text(read.skeleton_text), "bone_names": list(sk.names),
            "skeleton_format": read.skeleton_format, "rig": sk.rig,
            "format": "amc" if read.skeleton_format == "asf" else read.skeleton_format,
            **analysis}


class _InlineExecutor(Executor):
    """Runs each job on submit, in this process: ingest with one worker."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller via the future
            future.set_exception(exc)
        return future


@contextmanager
def _executor(workers: int, executor: Executor | None):
    if executor is not None:
        yield executor
    elif workers > 1:
        # forkserver: workers start clean (no inherited HDF5 state, locks or
        # database connections) and open their files after starting.
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["bmsdb.archive", "bmsdb.poses", "bmsdb.io._amc_scan"])
        with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                 initializer=_start_worker) as pool:
            yield pool
    else:
        yield _InlineExecutor()


def _start_worker() -> None:
    """One compiled-kernel thread per worker: the workers already fill the cores,
    and a kernel's second thread then mostly spins at its barriers (OpenMP waits
    busily), which cost 12x the CPU of one thread on a state sequence of a clip."""
    import numba
    numba.set_num_threads(1)


def _window(workers: int, executor: Executor | None) -> int:
    """Jobs in flight: enough that no worker idles while the driver commits in
    input order behind a long clip; one when running inline."""
    if executor is not None:
        return 4 * max(1, workers)
    return 8 * workers if workers > 1 else 1


def _in_order(executor: Executor, jobs: list[IngestJob], window: int):
    """Lists of (job, result) in job order, keeping at most ``window`` jobs in
    flight: the next result (waited for) and those after it already finished,
    gathered for up to ``COMMIT_EVERY_S``, so the caller commits them together
    (at most ``MAX_COMMIT_BATCH``). The window is topped up before waiting,
    so workers run while the caller commits, and an inline executor runs each
    job only after the last commit (its lists hold one job)."""
    pending: deque = deque()
    queue = iter(jobs)
    batch: list = []
    since = time.monotonic()
    try:
        while True:
            while len(pending) < max(1, window):
                job = next(queue, None)
                if job is None:
                    break
                pending.append((job, _submit(executor, job)))
            if not pending:
                if batch:
                    yield batch
                return
            batch.append(_result_of(*pending.popleft()))
            while pending and pending[0][1].done() and len(batch) < MAX_COMMIT_BATCH:
                batch.append(_result_of(*pending.popleft()))
            # inline (window 1) each job is committed before the next runs
            if window <= 1 or len(batch) >= MAX_COMMIT_BATCH or not pending or \
                    time.monotonic() - since >= COMMIT_EVERY_S:
                yield batch
                batch, since = [], time.monotonic()
    finally:
        for job, future in pending:  # interrupted: what is not yet done, is debris
            future.cancel()


def _result_of(job: IngestJob, future: Future) -> tuple[IngestJob, dict]:
    try:
        return job, future.result()
    except Exception as exc:  # a worker died, or could not run the job
        _unlink(job.temp_path)
        return job, {"ok": False, "failure": failure(job.path, exc, job.name)}


def _submit(executor: Executor, job: IngestJob) -> Future:
    try:
        return executor.submit(prepare_clip_file, job)
    except Exception as exc:  # a broken pool refuses new work: this job fails
        future: Future = Future()
        future.set_exception(exc)
        return future


# ---- finding the input ---------------------------------------------------------
def find_motion_files(paths: Iterable) -> list[Path]:
    """Motion files named, or found under folders (recursively, every suffix the
    formats table knows — ``*.amc``, ``*.bvh`` — in any case)."""
    suffixes = motion_suffixes()
    found: dict[Path, None] = {}
    given = [Path(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    for path in given:
        if path.is_dir():
            for p in sorted(path.rglob("*")):
                if p.suffix.lower() in suffixes and p.is_file():
                    found.setdefault(p, None)
        elif path.is_file():
            found.setdefault(path, None)
        else:
            raise NotFoundError("no such file or folder", file=path)
    if not found:
        where = ", ".join(os.fspath(p) for p in given) or "(nothing given)"
        kinds = ", ".join(f"*{s}" for s in suffixes)
        raise NotFoundError(f"no motion files ({kinds}) to ingest in {where}")
    return list(found)


find_amc_files = find_motion_files


def _sheet_metadata(name: str, row: dict) -> dict:
    return {k: v for k, v in row.items()
            if k not in _NOT_METADATA and not (k in ID_COLUMNS and v == name)}


# ---- the archive -------------------------------------------------------------------
class Archive:
    """An archive folder and its catalogue. Make one with :meth:`init` or
    :meth:`open`; close it (or use ``with``) to release the database."""

    def __init__(self, folder: ArchiveFolder, catalogue: Catalogue):
        self.folder = folder
        self.catalogue = catalogue
        self._skeletons: dict = {}
        #: what describe reads of a clip file, by (file, mtime, size): a server asks
        #: for the same records over and over, and every file read waits on h5py's lock
        self._file_facts: dict = {}
        self._to_index: dict = {}   # clips committed by this ingest, for the pose index

    # ---- opening ---------------------------------------------------------------
    @classmethod
    def exists(cls, store) -> bool:
        return store is not None and ArchiveFolder.exists(store)

    @classmethod
    def init(cls, store, db_url: str | None = None, quaternions: str = "none") -> "Archive":
        """Create an archive at ``store`` (or bring an existing one's catalogue
        schema up to date). ``db_url`` None: SQLite in the folder; else a
        PostgreSQL URL for a shared catalogue, recorded in ``archive.json``."""
        if ArchiveFolder.exists(store):
            folder = ArchiveFolder.load(store)
            if db_url and db_url != folder.config.get("catalogue"):
                raise StoreError("this archive already has a catalogue at "
                                 f"{describe_url(folder.catalogue_url)}", file=store)
            archive = cls(folder, Catalogue(folder.catalogue_url))
            archive._migrate()
            archive._check_identity()
            return archive
        folder = ArchiveFolder.prepare(store, db_url, quaternions, CREATED_BY)
        catalogue = Catalogue(folder.catalogue_url)
        try:
            archive = cls(folder, catalogue)
            archive._migrate()
            owner = catalogue.get_info("archive_id")
            if owner is not None and db_url is not None:
                raise StoreError(f"the database {describe_url(db_url)} already holds the "
                                 f"catalogue of another archive (id {owner})", file=store)
            if owner is not None:  # our own SQLite file, from an init that died
                folder.config["archive_id"] = owner
            else:
                catalogue.set_info("archive_id", folder.archive_id)
            folder.write_config()
        except BaseException:
            catalogue.close()
            raise
        return archive

    @classmethod
    def open(cls, store) -> "Archive":
        """Open an archive. A catalogue at an older revision this bmsdb knows is
        migrated first when the archive can be written (under its write lock);
        a read-only one is refused with what to run."""
        folder = ArchiveFolder.load(store)
        archive = cls(folder, Catalogue(folder.catalogue_url))
        try:
            archive._upgrade_if_older()
            migrate.require_current(archive.catalogue.engine)
            archive._check_identity()
        except SQLAlchemyError as exc:
            archive.close()
            raise database_error(exc) from None
        except BaseException:
            archive.close()
            raise
        return archive

    def _upgrade_if_older(self) -> None:
        current = migrate.current_revision(self.catalogue.engine)
        if current is None or current == migrate.HEAD_REVISION or not self.folder.writable() \
                or current not in migrate.known_revisions():  # alembic only for an old one
            return
        with self.folder.write_lock("migrate"):
            self._migrate()

    def _migrate(self) -> None:
        try:
            enable_wal(self.catalogue.engine)
            migrate.upgrade(self.catalogue.engine)
        except SQLAlchemyError as exc:
            raise database_error(exc) from None

    def _check_identity(self) -> None:
        owner = self.catalogue.get_info("archive_id")
        if owner != self.folder.archive_id:
            raise StoreError(f"the catalogue at {describe_url(self.catalogue.url)} belongs to "
                             f"archive {owner}, not to this folder's {self.folder.archive_id}",
                             file=self.folder.root)

    def close(self) -> None:
        self.catalogue.close()

    def __enter__(self) -> "Archive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def root(self) -> Path:
        return self.folder.root

    def info(self) -> dict:
        return {"archive": os.fspath(self.root), "archive_id": self.folder.archive_id,
                "catalogue": describe_url(self.catalogue.url),
                "schema_revision": migrate.current_revision(self.catalogue.engine),
                "quaternions": self.folder.quaternions,
                "clips": self.catalogue.count_clips()}

    # ---- ingest ------------------------------------------------------------------
    def ingest(self, paths, *, asf=None, fps: float | None = None, meta=None,
               workers: int = 1, executor: Executor | None = None, strict: bool = False,
               progress: Progress | None = None, **read_options) -> IngestReport:
        """Ingest motion files and folders (AMC beside BVH). ``asf``: one skeleton
        for all AMC files (default: found by CMU naming); ``fps``: one frame rate
        for all (default: the sheet's ``framerate``, else the file's own, else
        120); ``read_options``: for the BVH reader (``unit``, ``up``, ``rig``);
        ``meta``: a metadata sheet (path or parsed) whose other columns become
        metadata. ``workers`` > 1 uses that
        many processes; ``executor`` any Executor instead (e.g. Dask's).
        Files already archived (same bytes) are skipped; bad files are reported
        in the result and the rest ingested, unless ``strict``, which makes the
        batch all or nothing."""
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise ParameterError(f"frame rate must be a positive number, got {fps!r}")
        files = find_motion_files(paths)
        sheet = read_metadata_sheet(meta) if isinstance(meta, (str, os.PathLike)) else meta
        report = IngestReport(files=len(files), strict=strict)
        with self.folder.write_lock("ingest"):
            options = {k: v for k, v in read_options.items() if v is not None}
            if asf is not None:
                options["asf"] = os.fspath(asf)
            jobs = self._plan(files, fps, sheet or {}, options, report)
            done = len(report.skipped) + len(report.failed)
            ready: list[tuple[IngestJob, dict]] = []
            with _executor(workers, executor) as pool:
                for batch in _in_order(pool, jobs, _window(workers, executor)):
                    good = []
                    for job, result in batch:
                        if not result["ok"]:
                            report.failed.append(result["failure"])
                        elif strict:  # held back until every file is known to be good
                            ready.append((job, result))
                        else:
                            good.append((job, result))
                    if good:
                        self._commit_each(good, report)
                    for job, _ in batch:
                        done += 1
                        if progress:
                            progress(done, len(files), job.path)
            if strict:
                self._commit_all_or_nothing(ready, report)
            self._update_index(report)
        return report

    def _update_index(self, report: IngestReport) -> None:
        """Add what this ingest committed to the indexes (a cache: should that fail,
        the index is stale, which ``check`` reports and ``check --repair`` mends)."""
        added, self._to_index = self._to_index, {}
        if not added:
            return
        try:
            self.update_index(added)
        except (BmsdbError, OSError) as exc:
            report.warnings.append(f"the index was not updated ({exc}); "
                                   "run 'bmsdb index rebuild'")
            return
        self._keep_families_current(report.warnings)

    def _keep_families_current(self, warnings: list) -> str | None:
        """When discovery has run, the new or removed clips' families (a derived
        table like the index: should it fail, 'bmsdb discover' makes it again)."""
        from .discovery import keep_families_current
        try:
            return keep_families_current(self)
        except (BmsdbError, OSError) as exc:
            warnings.append(f"the families were not updated ({exc}); run 'bmsdb discover'")
            return "stale"

    def _commit_all_or_nothing(self, ready, report: IngestReport) -> None:
        if report.failed:
            for job, _ in ready:
                _unlink(job.temp_path)
            report.committed = False
        else:
            report.committed = self._commit(ready, report)

    def _plan(self, files, fps, sheet: dict, options: dict,
              report: IngestReport) -> list[IngestJob]:
        """Jobs for the files that are new; the rest go into the report."""
        known = self.catalogue.known_contents()
        with self.catalogue.session() as s:
            names = set(s.scalars(select(ClipRow.name)))
        seen_contents: dict[str, str] = {}
        seen_names: dict[str, str] = {}
        jobs = []
        for path in files:
            name = path.stem
            try:
                content = hashlib.sha256(read_bytes(path, "motion file", ParseError)).hexdigest()
                if content in known or content in seen_contents:
                    report.skipped.append({
                        "file": os.fspath(path), "clip": known.get(content) or name,
                        "reason": f"the same content is already archived as "
                                  f"{known.get(content) or seen_contents[content]!r}"})
                    continue
                if name in names:
                    raise StoreError(f"a different clip named {name!r} is already archived; "
                                     "remove it first (bmsdb rm) to replace it", file=path)
                if name in seen_names:
                    raise StoreError(f"clip name {name!r} also comes from "
                                     f"{seen_names[name]} in this batch", file=path)
                row = dict(sheet.get(name) or {})
                rate = fps if fps is not None else (float(row["framerate"])
                                                    if row.get("framerate") else None)
            except BmsdbError as exc:
                report.failed.append(failure(path, exc, name))
                continue
            seen_contents[content] = name
            seen_names[name] = os.fspath(path)
            jobs.append(IngestJob(path=os.fspath(path), source=os.path.abspath(path),
                                  name=name, fps=rate, metadata=_sheet_metadata(name, row),
                                  temp_path=os.fspath(self.folder.new_temp_path()),
                                  quaternions=self.folder.quaternions, options=options))
        return jobs

    def _commit_each(self, batch: list[tuple[IngestJob, dict]], report: IngestReport) -> None:
        """Commit finished clips, each all or nothing: together in one transaction,
        and should that fail, one by one, so that one clip's failure (a name taken
        meanwhile by another writer) is that clip's alone."""
        if len(batch) > 1 and self._commit(batch, report, retry=True):
            return
        for item in batch:
            self._commit([item], report)

    def _commit(self, batch: list[tuple[IngestJob, dict]], report: IngestReport,
                retry: bool = False) -> bool:
        """Publish the files of ``batch`` and commit their rows in one transaction;
        False (and the batch reported failed) when that failed. Files first: a
        crash in between leaves adoptable files, never rows without files.
        ``retry``: on failure, report nothing and put the files back under their
        temporary names, to be committed again."""
        from .store.folder import fsync_dir
        published: list[tuple[Path, str]] = []
        rows: list[dict] = []
        added: list[dict] = []
        analysed: list[tuple[int, dict]] = []
        try:
            with self.catalogue.session() as s:
                relpaths = [self.folder.clip_relpath(job.name) for job, _ in batch]
                taken = set(s.scalars(select(ClipRow.h5_path).where(ClipRow.h5_path.in_(relpaths))))
                skeletons: dict = {}   # a batch's clips mostly share one rig: one lookup
                for (job, result), relpath in zip(batch, relpaths):
                    if relpath in taken:
                        raise StoreError(f"the file name {relpath} is taken by another clip",
                                         file=job.path, clip=job.name)
                    skeleton = skeletons.get(result["skeleton_sha256"])
                    if skeleton is None:
                        skeleton = skeletons[result["skeleton_sha256"]] = self.catalogue.skeleton_for(
                            s, result["skeleton_name"], result["skeleton_text"],
                            result["skeleton_sha256"], result["bone_names"],
                            result["skeleton_format"], result["rig"])
                    target = self.folder.path_of(relpath)
                    os.replace(job.temp_path, target)
                    published.append((target, job.temp_path))
                    rows.append(dict(
                        name=job.name, content_sha256=result["content_sha256"],
                        payload_sha256=result["payload_sha256"], fps=float(result["fps"]),
                        frames=int(result["frames"]), source=job.source, h5_path=relpath,
                        metadata=job.metadata, skeleton=skeleton, format=result["format"]))
                ids = self.catalogue.add_clips(s, rows)
                for (job, result), row, clip_id in zip(batch, rows, ids):
                    analysed.append((clip_id, result))
                    added.append({"clip": job.name, "id": clip_id, "file": job.path,
                                  "frames": row["frames"], "fps": row["fps"],
                                  "motifs": len(result["motifs"].findings)})
                    self._to_index[clip_id] = (job.name, row["fps"], row["frames"],
                                               result["index_states"])
                # the motif and symmetry rows in the same transaction, a statement each
                store_new_motifs(s, [(i, r["motifs"]) for i, r in analysed])
                store_new_symmetry(s, [(i, r.get("symmetry")) for i, r in analysed])
                for folder in {target.parent for target, _ in published}:
                    fsync_dir(folder)   # the renames are durable before the rows
                s.commit()
        except (BmsdbError, SQLAlchemyError, OSError) as exc:
            for item in added:
                self._to_index.pop(item["id"], None)
            if retry:
                for target, temp in published:  # back to where they were, to commit again
                    os.replace(target, temp)
                return False
            for job, _ in batch:
                _unlink(job.temp_path)
            for target, _ in published:  # never committed: take them back
                _unlink(target)
            if isinstance(exc, SQLAlchemyError):
                exc = database_error(exc)
            elif isinstance(exc, OSError):
                exc = StoreError(f"cannot publish the clip file: {exc.strerror}")
            for job, _ in batch:
                report.failed.append(failure(job.path, exc, job.name))
            return False
        report.ingested.extend(added)
        return True

    # ---- reading --------------------------------------------------------------------
    def _row(self, name: str) -> ClipRow:
        with self.catalogue.session() as s:
            return self.catalogue.require_clip(s, name)

    def clip_path(self, name: str) -> Path:
        """The HDF5 file of a clip."""
        return self.folder.path_of(self._row(name).h5_path)

    def load_clip(self, name: str) -> Clip:
        """A clip exactly as ingested (values, quaternions, translation, metadata),
        after checking its file against the catalogue's hash."""
        from .store.hdf5 import ClipFile
        row = self._row(name)
        path = self.folder.path_of(row.h5_path)
        if not path.is_file():
            raise StoreError("the clip's HDF5 file is missing: run `bmsdb check --repair` "
                             "and ingest it again", file=path, clip=name)
        with ClipFile(path) as f:
            if f.recorded_payload_sha256 != row.payload_sha256:
                raise StoreError("the clip file does not match its catalogue row: "
                                 "run `bmsdb check`", file=path, clip=name)
            skeleton = self._skeletons.get(f.skeleton_sha256)
            if skeleton is None:
                skeleton = self._skeletons[f.skeleton_sha256] = f.read_skeleton()
            return f.to_clip(skeleton=skeleton)

    def list_clips(self, where: list[tuple[str, str]] | None = None) -> list[dict]:
        """Catalogue rows as plain data, filtered by ``(key, value)`` pairs."""
        return [_clip_dict(row) for row in self.catalogue.list_clips(where)]

    def describe(self, name: str) -> dict:
        """Everything the archive knows about a clip (``bmsdb show``)."""
        row = self._row(name)
        out = _clip_dict(row)
        path = self.folder.path_of(row.h5_path)
        out.update({"content_sha256": row.content_sha256, "payload_sha256": row.payload_sha256,
                    "h5_path": row.h5_path, "ingested_at": _utc(row.ingested_at).isoformat(),
                    "h5_bytes": path.stat().st_size if path.is_file() else None})
        if path.is_file():
            out.update(self._facts_of_file(path))
        return out

    def _facts_of_file(self, path: Path) -> dict:
        stat = path.stat()
        key = (os.fspath(path), stat.st_mtime_ns, stat.st_size)
        facts = self._file_facts.get(key)
        if facts is None:
            from .store.hdf5 import ClipFile
            with ClipFile(path) as f:
                facts = {"bones": list(f.joint_names), "angle_unit": f.angle_unit,
                         "skeleton_format": f.skeleton_format,
                         "quaternions": f.quaternion_storage, "derived": f.derived_entries()}
            if len(self._file_facts) >= 512:
                self._file_facts.clear()
            self._file_facts[key] = facts
        return {k: (list(v) if isinstance(v, list) else v) for k, v in facts.items()}

    def export(self, name: str, out, mirrored: bool = False, format: str | None = None) -> Clip:
        """Write a clip (or its mirror image) as a motion file: in ``format`` (by
        name), else the one the path's suffix names, else the clip's own."""
        clip = self.load_clip(name)
        if mirrored:
            clip = clip.mirrored()
        if format is None and not Path(out).suffix:
            format = "amc" if clip.source_format == "asf" else clip.source_format
        clip.write(out, format)
        return clip

    # ---- changing ------------------------------------------------------------------
    def remove(self, name: str) -> dict:
        """Remove a clip: its row, rows that refer to it, and its file."""
        with self.folder.write_lock("rm"), self.folder.derived_lock():
            row = self._row(name)
            path = self.folder.path_of(row.h5_path)
            trash = self.folder.new_temp_path("removed")
            # Move the file aside first: a crash then leaves a row without a file
            # and a temp file, which `check --repair` resolves as this removal.
            had_file = path.is_file()
            if had_file:
                os.replace(path, trash)
            try:
                with self.catalogue.session() as s:
                    s.execute(delete(ClipRow).where(ClipRow.id == row.id))
                    s.commit()
            except BaseException:
                if had_file:
                    os.replace(trash, path)
                raise
            _unlink(trash)
            index, warnings, families = "updated", [], None
            try:
                self.update_index({}, removed=[row.id])
                families = self._keep_families_current(warnings)
            except (BmsdbError, OSError) as exc:
                index = f"stale ({exc}); run 'bmsdb index rebuild'"
        out = {"clip": name, "id": row.id, "h5_path": row.h5_path, "had_file": had_file,
               "index": index}
        if families is not None:
            out["families"] = families if not warnings else warnings[0]
        return out

    def check(self, repair: bool = False, progress: Progress | None = None) -> CheckReport:
        """Whether catalogue and files agree (see :mod:`bmsdb.store.check`);
        ``repair`` fixes what is safe and says what it did."""
        from .store.check import check_archive
        if not repair:
            report = check_archive(self.folder, self.catalogue, repair=False, progress=progress)
            return self._check_derived(report, repair=False)
        with self.folder.write_lock("check --repair"), self.folder.derived_lock():
            report = check_archive(self.folder, self.catalogue, repair=True, progress=progress)
            return self._check_derived(report, repair=True)

    def _check_derived(self, report: CheckReport, repair: bool) -> CheckReport:
        """Add to a check report: clips without stored motifs, index debris, and an
        index that is missing or out of date; with ``repair``, analyse those
        clips and rebuild the index."""
        from .index import maintenance
        from .motifs import analyse_clip
        from .store.check import Problem
        with self.catalogue.session() as session:
            analysed = analysed_clip_ids(session)
        rows = self.catalogue.list_clips()
        for row in rows:
            if row.id in analysed:
                continue
            problem = Problem("missing-motifs", row.h5_path, "the clip has no stored motifs",
                              clip=row.name)
            if repair:
                try:
                    result = analyse_clip(self.load_clip(row.name))
                    with self.catalogue.session() as session:
                        store_motifs(session, row.id, result)
                        session.commit()
                    problem.action = "analysed the clip and stored its motifs"
                except (BmsdbError, OSError) as exc:
                    problem.detail += f"; could not analyse it: {exc}"
            report.problems.append(problem)
        from .store.spectra_check import check_stored_spectra
        check_stored_spectra(self, rows, report, repair)
        self._check_index_debris(report, repair)
        state = maintenance.health(self.index_folder, self.catalogue)
        damaged = state["exists"] and state["stale"] and "damaged" in (state["reason"] or "")
        if state["stale"] and (rows or damaged):
            problem = Problem("stale-index", os.fspath(self.index_folder), state["reason"])
            if repair and rows:
                self.rebuild_index()
                problem.action = "rebuilt the index"
            elif repair:  # no clips left (a killed rm of the last one): no index to keep
                maintenance.remove_index(self.index_folder)
                problem.action = "removed the damaged index of an archive without clips"
            report.problems.append(problem)
        return report

    def _check_index_debris(self, report: CheckReport, repair: bool) -> None:
        """Temp files of an index save that died; deleted under the index lock."""
        from .index import maintenance
        from .store.check import Problem
        folder = self.index_folder
        if repair:
            with maintenance.index_lock(folder):
                for path in maintenance.index_temp_files(folder):
                    path.unlink(missing_ok=True)
                    report.problems.append(Problem("temp-file", self._relative(path),
                                                   "left by an interrupted index save",
                                                   action="deleted"))
        elif not maintenance.index_writer_active(folder):
            for path in maintenance.index_temp_files(folder):
                report.problems.append(Problem("temp-file", self._relative(path),
                                               "left by an interrupted index save"))

    def _relative(self, path: Path) -> str:
        return path.relative_to(self.root).as_posix()

    # ---- the indexes (caches of the catalogue, in <archive>/index/) -----------------
    @property
    def index_folder(self) -> Path:
        return Path(self.root) / INDEX_DIR

    def _pose_states_of(self, row):
        from .poses import pose_states
        return pose_states(self.load_clip(row.name))

    def rebuild_index(self, progress: Progress | None = None, factory: str | None = None) -> dict:
        """Build every index anew from the clip files and the stored descriptors."""
        from .index import maintenance
        maintenance.rebuild(self.index_folder, self.catalogue, self._pose_states_of,
                            progress, factory)
        return self.index_status()

    def update_index(self, added: dict, removed=()) -> None:
        """Add clips (id -> (name, fps, frames, pose states)) to the indexes and
        drop others (a cache: a failure leaves it stale, never wrong)."""
        from .index import maintenance
        maintenance.update(self.index_folder, self.catalogue, self._pose_states_of, added,
                           removed)

    def index_status(self) -> dict:
        from .index import maintenance
        return maintenance.status(self.index_folder, self.catalogue)

    def open_pose_index(self, mapped: bool = False):
        """The pose index for queries (``mapped``: memory-mapped, for readers only)."""
        from .index import maintenance
        return maintenance.open_pose_index(self.index_folder, self.catalogue, mapped)

    def descriptor_indexes(self) -> dict:
        from .index import maintenance
        return maintenance.descriptor_indexes(self.index_folder)

    def index_temp_files(self) -> list[Path]:
        from .index import maintenance
        return maintenance.index_temp_files(self.index_folder)

    # ---- derived data (a cache, keyed by the parameters that made it) -----------
    def put_derived(self, clip, kind: str, params: dict, arrays: dict) -> None:
        """Store arrays derived from a clip (spectra summaries, motif results),
        replacing an entry of the same kind and parameters."""
        name = clip.name if isinstance(clip, Clip) else clip
        with self.folder.derived_lock():
            path = self.clip_path(name)
            from .store.hdf5 import put_derived
            put_derived(path, self.folder.new_temp_path("derived"), kind, params, arrays)

    def get_derived(self, clip, kind: str, params: dict) -> dict | None:
        """The arrays stored by :meth:`put_derived` for these parameters, or None."""
        from .store.hdf5 import ClipFile
        name = clip.name if isinstance(clip, Clip) else clip
        with ClipFile(self.clip_path(name)) as f:
            return f.derived(kind, params)


def _clip_dict(row: ClipRow) -> dict:
    return {"id": row.id, "name": row.name,
            "subject": row.subject.name if row.subject else None,
            "fps": row.fps, "frames": row.frames, "duration_s": round(row.duration, 6),
            "format": row.format, "skeleton": row.skeleton.name, "rig": row.skeleton.rig,
            "source": row.source_path, "metadata": dict(row.extra or {})}


def _utc(moment):
    """SQLite gives back naive datetimes; every stored one is UTC."""
    return moment if moment.tzinfo else moment.replace(tzinfo=timezone.utc)


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


__all__ = ["Archive", "IngestReport", "IngestJob", "find_motion_files", "find_amc_files",
           "prepare_clip_file", "load_clip"]
