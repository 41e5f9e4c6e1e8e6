"""Do the catalogue and the clip files agree? And, asked to, make them agree.

Problems found, and what ``repair`` does with each (only what loses nothing
that was committed):

==================  ===============================================  ==========================
kind                meaning                                          repair
==================  ===============================================  ==========================
``temp-file``       debris of an interrupted write in ``tmp/``       deleted
``missing-file``    a catalogue row whose HDF5 file is gone          row dropped
``orphan-file``     an HDF5 file no row describes (an ingest died    adopted when it verifies
                    between publishing the file and committing)      and its name is free,
                                                                     else quarantined
``unreadable``      a row's file cannot be read or fails its hash    none: re-ingest it
``mismatch``        a row and its file disagree (hash, name, fps)    none: re-ingest it
==================  ===============================================  ==========================
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field

from sqlalchemy import delete, select

from ..errors import BmsdbError
from .catalogue import Catalogue
from .folder import ArchiveFolder
from .hdf5 import ClipFile
from .models import Clip


@dataclass
class Problem:
    kind: str
    path: str
    detail: str
    clip: str | None = None
    action: str | None = None  # what repair did; None when nothing was done

    @property
    def repaired(self) -> bool:
        return self.action is not None


@dataclass
class CheckReport:
    clips: int = 0
    files: int = 0
    verified: int = 0
    writer_active: bool = False
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when nothing is left wrong (every problem found was repaired)."""
        return all(p.repaired for p in self.problems)

    def to_dict(self) -> dict:
        return {"ok": self.ok, "clips": self.clips, "files": self.files,
                "verified": self.verified, "writer_active": self.writer_active,
                "problems": [dict(asdict(p), repaired=p.repaired) for p in self.problems]}


def check_archive(folder: ArchiveFolder, catalogue: Catalogue, repair: bool = False,
                  progress=None) -> CheckReport:
    """Compare rows and files, verify every file's payload hash, and with
    ``repair`` fix what is safe. The caller holds the write and derived locks
    when repairing."""
    report = CheckReport()
    report.writer_active = False if repair else folder.writer_active()
    with catalogue.session() as session:
        rows = list(session.scalars(select(Clip).order_by(Clip.id)))
    files = {folder.relpath_of(p): p for p in folder.clip_files()}
    report.clips, report.files = len(rows), len(files)
    total = len(rows) + len(files)

    for done, row in enumerate(rows, start=1):
        path = files.pop(row.h5_path, None)
        if path is None:
            problem = Problem("missing-file", row.h5_path, "the catalogue row has no HDF5 file",
                              clip=row.name)
            if repair:
                with catalogue.session() as s:
                    s.execute(delete(Clip).where(Clip.id == row.id))
                    s.commit()
                problem.action = "dropped the catalogue row"
            report.problems.append(problem)
        else:
            problem = _verify_row(row, path)
            if problem is None:
                report.verified += 1
            else:
                report.problems.append(problem)
        if progress:
            progress(done, total, row.h5_path)

    names = {row.name for row in rows}
    for done, (relpath, path) in enumerate(sorted(files.items()), start=len(rows) + 1):
        problem = Problem("orphan-file", relpath, "an HDF5 file with no catalogue row")
        if repair:
            _repair_orphan(folder, catalogue, relpath, path, names, problem)
        report.problems.append(problem)
        if progress:
            progress(done, total, relpath)

    if not report.writer_active:  # otherwise temp files may be a live writer's
        for path in folder.temp_files():
            problem = Problem("temp-file", _rel(folder, path),
                              "left by an interrupted write")
            if repair:
                _remove(path)
                problem.action = "deleted"
            report.problems.append(problem)
    return report


def _verify_row(row: Clip, path) -> Problem | None:
    try:
        with ClipFile(path) as f:
            motion = f.read_motion()
            differences = [what for what, same in (
                ("name", f.name == row.name),
                ("payload hash", f.recorded_payload_sha256 == row.payload_sha256),
                ("content hash", f.content_sha256 == row.content_sha256),
                ("fps", f.fps == row.fps), ("frames", f.frames == row.frames)) if not same]
            if differences:
                return Problem("mismatch", row.h5_path, "the file and its row differ in "
                               + ", ".join(differences) + "; re-ingest the clip", clip=row.name)
            f.verify(motion)
    except BmsdbError as exc:
        return Problem("unreadable", row.h5_path, f"{exc.message}; re-ingest the clip",
                       clip=row.name)
    return None


def _repair_orphan(folder, catalogue: Catalogue, relpath, path, names, problem) -> None:
    try:
        with ClipFile(path) as f:
            f.verify()
            name = f.name
            problem.clip = name
            if name in names or folder.clip_relpath(name) != relpath:
                raise _Quarantine(f"its name {name!r} is taken or does not match the file name")
            with catalogue.session() as s:
                if catalogue.clips_by_content(s, f.content_sha256):
                    raise _Quarantine("the same source content is already archived")
                skeleton = catalogue.skeleton_for(s, f.skeleton_name, f.skeleton_text,
                                                  f.skeleton_sha256, f.joint_names,
                                                  f.skeleton_format,
                                                  f.read_options.get("rig_name", ""))
                catalogue.add_clip(s, name=name, content_sha256=f.content_sha256,
                                   payload_sha256=f.recorded_payload_sha256, fps=f.fps,
                                   frames=f.frames, source=f.source, h5_path=relpath,
                                   metadata=f.metadata, skeleton=skeleton,
                                   format=f.source_format)
                s.commit()
        names.add(name)
        problem.action = "adopted: catalogue row added from the file"
    except (BmsdbError, _Quarantine) as exc:
        target = folder.quarantine(path)
        problem.detail += f" ({exc.message if isinstance(exc, BmsdbError) else exc})"
        problem.action = f"quarantined to {_rel(folder, target)}"


class _Quarantine(Exception):
    pass


def _rel(folder: ArchiveFolder, path) -> str:
    try:
        return folder.relpath_of(path)
    except ValueError:
        return os.fspath(path)


def _remove(path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
