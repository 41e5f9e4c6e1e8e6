"""The archive's clip listing for commands that must answer at once (``bmsdb
ls``, ``bmsdb ls --motif``): straight from a SQLite catalogue when it is plainly current, else
through :class:`bmsdb.archive.Archive` (which migrates, refuses or explains).
Both give the same rows; this module only avoids importing SQLAlchemy, the ORM
and the numerics when they are not needed."""
from __future__ import annotations

from .store import sqlite_listing
from .store.folder import SQLITE_NAME, ArchiveFolder


def motif_summary(labels) -> dict[str, dict]:
    """{clip: {clip, count, segments, best_score}} of one motif's labels, given as
    (clip, score, place of its segment or None): how many, in which segments
    (sorted), the best score (rounded to 4 places, as a query shows it)."""
    out: dict[str, dict] = {}
    for clip, score, place in labels:
        entry = out.setdefault(clip, {"clip": clip, "count": 0, "segments": set(), "best_score": 0.0})
        entry["count"] += 1
        entry["best_score"] = max(entry["best_score"], round(score, 4))
        if place is not None:
            entry["segments"].add(place)
    return {clip: {**e, "segments": sorted(e["segments"])} for clip, e in out.items()}


def list_clips_with_motif(store, motif: str,
                          where: list[tuple[str, str]] | None = None) -> list[dict]:
    """``bmsdb ls --motif``: the listing's clips that have the motif, each with
    ``motif``, ``motif_segments``, ``motif_count`` and ``motif_best_score``. A
    motif the catalogue holds no label of (an unknown name is refused there) is
    left to the full path."""
    rows, summary = None, None
    folder = ArchiveFolder.load(store)
    if not folder.config.get("catalogue"):
        database = folder.root / SQLITE_NAME
        labels = sqlite_listing.motif_labels(database, folder.archive_id, motif)
        if labels:
            rows = sqlite_listing.list_clips(database, folder.archive_id, where)
            summary = motif_summary(labels)
    if rows is None:
        from .archive import Archive
        from .retrieval import clips_with_motif
        with Archive.open(store) as archive:
            rows = archive.list_clips(where)
            summary = {entry["clip"]: entry for entry in clips_with_motif(archive, motif)}
    return [dict(r, motif=motif, motif_segments=summary[r["name"]]["segments"],
                 motif_count=summary[r["name"]]["count"],
                 motif_best_score=summary[r["name"]]["best_score"])
            for r in rows if r["name"] in summary]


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
