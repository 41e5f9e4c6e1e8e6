"""The archive folder: where each file lives, the ``archive.json`` that says what
the folder is, and the locks that keep writers apart.

::

    archive.json        format, format_version, archive_id, catalogue URL, storage options
    catalogue.sqlite    the SQL catalogue, unless archive.json names a PostgreSQL URL
    clips/NAME.h5       one HDF5 file per clip, published by rename
    tmp/                files being written (``*.part``); anything left there is debris
    quarantine/         files ``check --repair`` set aside rather than delete
    locks/              ``write`` (ingest, rm, repair) and ``derived`` (cache writers)

Readers take no lock: clip files are immutable once published, and SQLite in WAL
mode lets readers run beside one writer.
"""
from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import re
import uuid
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from ..errors import NotFoundError, ParameterError, StoreError
from ..versions import check_version, current

CONFIG_NAME = "archive.json"
#: how clip files may keep quaternions (an archive's setting)
QUATERNION_STORAGE = ("float64", "float32", "none")
ARCHIVE_FORMAT = "bmsdb-archive"
ARCHIVE_FORMAT_VERSION = current(ARCHIVE_FORMAT)
SQLITE_NAME = "catalogue.sqlite"
CLIP_SUFFIX = ".h5"
TEMP_SUFFIX = ".part"
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,150}$")


class ArchiveFolder:
    """Paths and settings of one archive folder (no database, no HDF5 reading)."""

    def __init__(self, root, config: dict):
        self.root = Path(root)
        self.config = config

    # ---- creating and opening -------------------------------------------------
    @staticmethod
    def exists(root) -> bool:
        return (Path(root) / CONFIG_NAME).is_file()

    @classmethod
    def prepare(cls, root, catalogue_url: str | None, quaternions: str, created_by: str,
                archive_id: str | None = None) -> "ArchiveFolder":
        """Make the folder and its sub-folders, not yet ``archive.json`` (written
        last, by :meth:`write_config`, once the catalogue is ready).
        ``catalogue_url`` None means SQLite inside the folder."""
        if quaternions not in QUATERNION_STORAGE:
            raise ParameterError(f"quaternion storage must be one of "
                                 f"{', '.join(QUATERNION_STORAGE)}, not {quaternions!r}")
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise StoreError("exists and is not a folder", file=root)
        config = {"format": ARCHIVE_FORMAT, "format_version": ARCHIVE_FORMAT_VERSION,
                  "archive_id": archive_id or uuid.uuid4().hex, "catalogue": catalogue_url,
                  "quaternions": quaternions, "created_by": created_by,
                  "created_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        folder = cls(root, config)
        try:
            for sub in (root, folder.clips_dir, folder.temp_dir, folder.quarantine_dir,
                        folder.locks_dir):
                sub.mkdir(parents=True, exist_ok=True)
            for lock in ("write", "derived"):
                (folder.locks_dir / lock).touch()
        except OSError as exc:
            raise StoreError(f"cannot create the archive folder: {exc.strerror}",
                             file=root) from None
        return folder

    def write_config(self) -> None:
        temp = self.root / f"{CONFIG_NAME}{TEMP_SUFFIX}"
        try:
            temp.write_text(json.dumps(self.config, indent=2) + "\n")
            os.replace(temp, self.config_path)
            fsync_dir(self.root)
        except OSError as exc:
            raise StoreError(f"cannot write the archive settings: {exc.strerror}",
                             file=self.config_path) from None

    @classmethod
    def load(cls, root) -> "ArchiveFolder":
        path = Path(root) / CONFIG_NAME
        if not path.is_file():
            raise NotFoundError(f"no archive here (no {CONFIG_NAME}); create one with "
                                "`bmsdb --store DIR init`", file=root)
        try:
            config = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise StoreError(f"cannot read the archive settings: {exc}", file=path) from None
        if not isinstance(config, dict) or config.get("format") != ARCHIVE_FORMAT:
            raise StoreError("not a bmsdb archive settings file", file=path)
        check_version(ARCHIVE_FORMAT, config.get("format_version"), path)
        return cls(root, config)

    # ---- settings --------------------------------------------------------------
    @property
    def config_path(self) -> Path:
        return self.root / CONFIG_NAME

    @property
    def archive_id(self) -> str:
        return self.config["archive_id"]

    @property
    def quaternions(self) -> str:
        return self.config.get("quaternions", "float64")

    @property
    def catalogue_url(self) -> str:
        """The SQLAlchemy URL of the catalogue (SQLite in the folder by default)."""
        url = self.config.get("catalogue")
        if url:
            return url
        return f"sqlite:///{(self.root / SQLITE_NAME).resolve()}"

    # ---- places ----------------------------------------------------------------
    @property
    def clips_dir(self) -> Path:
        return self.root / "clips"

    @property
    def temp_dir(self) -> Path:
        return self.root / "tmp"

    @property
    def quarantine_dir(self) -> Path:
        return self.root / "quarantine"

    @property
    def locks_dir(self) -> Path:
        return self.root / "locks"

    def clip_relpath(self, name: str) -> str:
        """Where a clip's file goes, relative to the root (what the catalogue keeps)."""
        if _SAFE_NAME.match(name):
            stem = name
        else:  # keep it readable, and distinct from every other name
            digest = hashlib.sha256(name.encode("utf-8")).hexdigest()[:10]
            stem = re.sub(r"[^A-Za-z0-9._-]", "_", name)[:120].lstrip(".") + "-" + digest
        return f"clips/{stem}{CLIP_SUFFIX}"

    def path_of(self, relpath: str) -> Path:
        return self.root / relpath

    def relpath_of(self, path) -> str:
        return Path(path).resolve().relative_to(self.root.resolve()).as_posix()

    def new_temp_path(self, what: str = "clip") -> Path:
        self.temp_dir.mkdir(exist_ok=True)  # a copied archive may lack its empty folders
        return self.temp_dir / f"{what}-{uuid.uuid4().hex}{CLIP_SUFFIX}{TEMP_SUFFIX}"

    def clip_files(self) -> list[Path]:
        if not self.clips_dir.is_dir():
            return []
        return sorted(p for p in self.clips_dir.iterdir() if p.suffix == CLIP_SUFFIX)

    def temp_files(self) -> list[Path]:
        found = sorted(p for p in self.temp_dir.iterdir()) if self.temp_dir.is_dir() else []
        return found + sorted(self.clips_dir.glob(f"*{TEMP_SUFFIX}"))

    def quarantine(self, path) -> Path:
        """Move a file into quarantine/ under a name that does not clash."""
        path = Path(path)
        self.quarantine_dir.mkdir(exist_ok=True)
        target = self.quarantine_dir / path.name
        while target.exists():
            target = self.quarantine_dir / f"{path.stem}-{uuid.uuid4().hex[:8]}{path.suffix}"
        os.replace(path, target)
        return target

    # ---- locks -------------------------------------------------------------------
    @contextmanager
    def write_lock(self, what: str):
        """Exclusive right to change the clip set (ingest, rm, repair); refuses at
        once, rather than waiting, when another process has it."""
        with _flock(self.locks_dir / "write", exclusive=True, wait=False, what=what,
                    root=self.root):
            yield

    def writable(self) -> bool:
        """Whether this process may change the archive folder."""
        return os.access(self.root, os.W_OK) and os.access(self.locks_dir, os.W_OK) \
            if self.locks_dir.exists() else os.access(self.root, os.W_OK)

    def writer_active(self) -> bool:
        """Whether another process holds the write lock right now (probed through
        a read-only descriptor, so a read-only archive has no writer)."""
        try:
            fd = os.open(self.locks_dir / "write", os.O_RDONLY)
        except OSError:
            return False  # no lock file: no writer ever locked it
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return False
        except OSError as exc:
            return exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
        finally:
            os.close(fd)  # closing releases the probe's lock

    @contextmanager
    def derived_lock(self):
        """Serializes writers of cached derived data (each holds it for one file copy)."""
        with _flock(self.locks_dir / "derived", exclusive=True, wait=True, what="derived",
                    root=self.root):
            yield


@contextmanager
def _flock(path: Path, exclusive: bool, wait: bool, what: str, root):
    try:
        path.parent.mkdir(exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise StoreError(f"cannot open the lock file: {exc.strerror}", file=path) from None
    try:
        mode = fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH
        try:
            fcntl.flock(fd, mode if wait else mode | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise StoreError(f"another bmsdb process is writing this archive; {what} "
                                 "needs it to finish first", file=root) from None
            raise StoreError(f"cannot lock the archive: {exc.strerror}", file=path) from None
        yield
    finally:
        os.close(fd)  # closing releases the lock


def fsync_dir(path) -> None:
    """Make a rename in a folder durable."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
