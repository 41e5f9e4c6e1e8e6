"""The clip listing read straight from a SQLite catalogue with the standard
library's ``sqlite3``, for ``bmsdb ls`` (and a motif's labels for ``ls --motif``):
importing SQLAlchemy and the ORM costs more than the whole answer (0.4 s of a
0.5 s listing here).

It answers only when the catalogue is plainly current: a SQLite file in a
folder this process may write, at :data:`~bmsdb.versions.CATALOGUE_REVISION`,
belonging to the archive that asks. Anything else (an older revision to
migrate, a read-only folder, another archive's catalogue, a condition to
refuse, a damaged file) gives ``None``, and the caller takes the full path,
which migrates, refuses or explains. The rows equal
:meth:`bmsdb.store.catalogue.Catalogue.list_clips` as the archive renders them
(a test compares the two on many conditions).
"""
from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

from ..versions import CATALOGUE_REVISION

#: ``--where`` keys that are columns: key -> (SQL column, Python type). The
#: same keys as the catalogue's WHERE_COLUMNS.
COLUMNS = {
    "id": ("c.id", int), "name": ("c.name", str), "clip": ("c.name", str),
    "fps": ("c.fps", float), "frames": ("c.frames", int),
    "duration": ("c.duration", float), "source": ("c.source_path", str),
    "subject": ("s.name", str), "skeleton": ("k.name", str),
    "format": ("c.format", str), "rig": ("k.rig", str),
}
#: Conditions one listing takes (as the catalogue's MAX_WHERE).
MAX_WHERE = 100

_SELECT = ("SELECT c.id, c.name, s.name, c.fps, c.frames, c.duration, c.format, k.name, "
           "k.rig, c.source_path, c.metadata FROM clips c "
           "LEFT OUTER JOIN subjects s ON s.id = c.subject_id "
           "JOIN skeletons k ON k.id = c.skeleton_id")


# a label's place among its clip's segments, as motif_rows.segment_positions numbers them;
# labels with no score are left out, as labels_of_motif's ``score >= min_score`` leaves them
_MOTIF_LABELS = (
    "WITH places AS (SELECT id, clip_id, ROW_NUMBER() OVER (PARTITION BY clip_id "
    "ORDER BY start_frame, id) - 1 AS place FROM segments) "
    "SELECT c.name, l.score, p.place FROM motif_labels l JOIN clips c ON c.id = l.clip_id "
    "LEFT OUTER JOIN places p ON p.id = l.segment_id AND p.clip_id = l.clip_id "
    "WHERE l.motif = ? AND l.score >= 0.0")


def list_clips(database: Path, archive_id: str,
               where: list[tuple[str, str]] | None = None) -> list[dict] | None:
    """Rows ``{id, name, subject, fps, frames, duration_s, format, skeleton, rig,
    source, metadata}`` in id order, or None when the full path must answer."""
    clauses = _clauses(where or [])
    if clauses is None or not os.access(database.parent, os.W_OK) or not database.is_file():
        return None
    sql, params = clauses
    try:
        with _connect(database) as conn:
            if not _is_current(conn, archive_id):
                return None
            rows = conn.execute(_SELECT + sql + " ORDER BY c.id", params).fetchall()
    except sqlite3.Error:
        return None
    return [{"id": r[0], "name": r[1], "subject": r[2], "fps": r[3], "frames": r[4],
             "duration_s": round(r[5], 6), "format": r[6], "skeleton": r[7], "rig": r[8],
             "source": r[9], "metadata": dict(json.loads(r[10]) or {}) if r[10] else {}}
            for r in rows]


def motif_labels(database: Path, archive_id: str,
                 motif: str) -> list[tuple[str, float, int | None]] | None:
    """(clip name, score, place of its segment or None) of every label of one
    motif, in no order, or None when the full path must answer (as list_clips)."""
    if not os.access(database.parent, os.W_OK) or not database.is_file():
        return None
    try:
        with _connect(database) as conn:
            if not _is_current(conn, archive_id):
                return None
            return conn.execute(_MOTIF_LABELS, (motif,)).fetchall()
    except sqlite3.Error:
        return None


class _connect:
    """A read-only connection, closed on exit (sqlite3's own context manager
    only ends a transaction)."""

    def __init__(self, database: Path):
        self.conn = sqlite3.connect(f"{database.resolve().as_uri()}?mode=ro", uri=True,
                                    timeout=60)

    def __enter__(self) -> sqlite3.Connection:
        return self.conn

    def __exit__(self, *exc) -> None:
        self.conn.close()


def _is_current(conn: sqlite3.Connection, archive_id: str) -> bool:
    revisions = [r[0] for r in conn.execute("SELECT version_num FROM alembic_version")]
    owner = conn.execute("SELECT value FROM archive_info WHERE key = 'archive_id'").fetchall()
    return revisions == [CATALOGUE_REVISION] and owner == [(archive_id,)]


def _clauses(where: list[tuple[str, str]]) -> tuple[str, list] | None:
    """`` WHERE ...`` and its parameters, or None for a condition the catalogue
    refuses (it says why)."""
    if len(where) > MAX_WHERE:
        return None
    sql, params = [], []
    for key, value in where:
        if "\x00" in key or "\x00" in value:
            sql.append("0")  # matches nothing, as in the catalogue
        elif key in COLUMNS:
            column, kind = COLUMNS[key]
            try:
                typed = kind(value)
            except ValueError:
                return None
            if kind is int and not -(1 << 63) <= typed < (1 << 63):
                sql.append("0")
            else:
                sql.append(f"{column} = ?")
                params.append(typed)
        elif not key:
            return None
        else:
            # SQLAlchemy's path for a string key on SQLite: '$."KEY"', unescaped
            sql.append("CAST(json_extract(c.metadata, ?) AS VARCHAR) = ?")
            params += [f'$."{key}"', value]
    return (" WHERE " + " AND ".join(sql) if sql else ""), params
