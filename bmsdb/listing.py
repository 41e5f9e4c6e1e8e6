"""The archive's clip listing for commands that must answer at once (``bmsdb
ls``): straight from a SQLite catalogue when it is plainly current, else
through :class:`bmsdb.archive.Archive` (which migrates, refuses or explains).
Both give the same rows; this module only avoids importing SQLAlchemy, the ORM
and the numerics when they are not needed."""
from __future__ import annotations

from .store import sqlite_listing
from .store.folder import SQLITE_NAME, ArchiveFolder


def list_clips(store, where: list[tuple[str, str]] | None = None) -> list[dict]:
    """:meth:`Archive.list_clips` of the archive at ``store``."""
    folder = ArchiveFolder.load(store)
    if not folder.config.get("catalogue"):  # SQLite in the folder
        rows = sqlite_listing.list_clips(folder.root / SQLITE_NAME, folder.archive_id, where)
        if rows is not None:
            return rows
    from .archive import Archive
    with Archive.open(store) as archive:
        return archive.list_clips(where)
