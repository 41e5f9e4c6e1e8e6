"""The SQL catalogue: engine, sessions, and the queries the archive needs.

SQLite runs in WAL mode (set once, when the file is made; it persists) so a
reader sees the last committed state while one writer works; every connection
turns foreign keys on and waits for a busy database instead of failing at once.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import re
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Iterator
from urllib.parse import quote

from sqlalchemy import (create_engine, event, exists, false, func, insert, or_, select,
                        true as true_)
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, OperationalError, SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from ..errors import NotFoundError, ParameterError, StoreError
from .models import ArchiveInfo, Clip, MotifLabel, Segment, Skeleton, Subject

#: Seconds a connection waits for another writer before giving up (SQLite).
BUSY_TIMEOUT_S = 60
#: SQLite connections kept open (cheap: a file handle and a page cache each).
SQLITE_POOL = 24

#: Conditions one listing takes (SQLite's expression depth is 1000).
MAX_WHERE = 100
#: Rows one page of a listing may hold.
MAX_PAGE = 1000
#: ``--where`` keys that are catalogue columns; any other key is a metadata key.
WHERE_COLUMNS = {
    "id": (Clip.id, int), "name": (Clip.name, str), "clip": (Clip.name, str),
    "fps": (Clip.fps, float), "frames": (Clip.frames, int),
    "duration": (Clip.duration, float), "source": (Clip.source_path, str),
    "subject": (Subject.name, str), "skeleton": (Skeleton.name, str),
    "format": (Clip.format, str), "rig": (Skeleton.rig, str),
}


def make_engine(url: str) -> Engine:
    """An engine for a catalogue URL, SQLite set up for concurrent use."""
    try:
        parsed = make_url(url)
    except ArgumentError:
        raise StoreError(f"not a database URL: {url!r}") from None
    parsed = _with_installed_driver(parsed)
    try:
        if parsed.get_backend_name() == "sqlite":
            parsed = _read_only_sqlite(parsed)
            # a pool as large as a server's threads: past the default 5 (+10 overflow)
            # every request opened and closed a connection of its own
            engine = create_engine(parsed, connect_args={"timeout": BUSY_TIMEOUT_S},
                                   pool_size=SQLITE_POOL, max_overflow=SQLITE_POOL)
            event.listen(engine, "connect", _sqlite_on_connect)
        else:
            engine = create_engine(parsed, pool_pre_ping=True)
    except (NoSuchModuleError, ModuleNotFoundError, ImportError) as exc:
        raise StoreError(f"no database driver for {parsed.drivername!r} ({exc}); for "
                         "PostgreSQL install bmsdb[postgres]") from None
    return engine


def _with_installed_driver(url):
    """A bare ``postgresql://`` URL means psycopg 3 to SQLAlchemy 2.1 and psycopg2
    to 2.0; use whichever of the two is installed."""
    if url.drivername != "postgresql":
        return url
    for module, driver in (("psycopg", "postgresql+psycopg"), ("psycopg2", "postgresql+psycopg2")):
        if importlib.util.find_spec(module) is not None:
            return url.set(drivername=driver)
    return url


def _read_only_sqlite(url):
    """A SQLite file in a folder this process cannot write (a read-only archive:
    permissions, or a read-only mount) opened read-only, so it can still be read.
    WAL mode needs a writable -shm file beside the database: when the -wal and
    -shm files are there (a writer left them) SQLite reads them read-only;
    when not, nobody can be writing through this folder, and ``immutable``
    tells SQLite so (it then takes no locks)."""
    path = url.database
    if not path or path == ":memory:" or path.startswith("file:") or not os.path.isfile(path):
        return url
    folder = os.path.dirname(os.path.abspath(path))
    if os.access(path, os.W_OK) and os.access(folder, os.W_OK):
        return url
    has_wal = os.path.exists(path + "-wal") and os.path.exists(path + "-shm")
    mode = "mode=ro" if has_wal else "mode=ro&immutable=1"
    return url.set(database=f"file:{quote(os.path.abspath(path))}?{mode}",
                   query={**url.query, "uri": "true"})


def _is_read_only(url) -> bool:
    return bool(url.database) and url.database.startswith("file:") and "mode=ro" in url.database


def _sqlite_on_connect(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA foreign_keys=ON")
    # NORMAL is durable across application crashes in WAL mode; a power cut may
    # lose the last commits, never corrupt the file.
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.close()


def enable_wal(engine: Engine) -> None:
    if engine.dialect.name == "sqlite" and not _is_read_only(engine.url):
        with engine.connect() as conn:
            mode = conn.exec_driver_sql("PRAGMA journal_mode=WAL").scalar()
        if str(mode).lower() != "wal":
            raise StoreError(f"SQLite would not use WAL mode (got {mode!r})",
                             file=engine.url.database)


def describe_url(url: str) -> str:
    """The URL with any password hidden, for messages and ``show``."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


class Catalogue:
    """Sessions and queries over one catalogue database."""

    def __init__(self, url: str):
        self.url = url
        self.engine = make_engine(url)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)

    def close(self) -> None:
        self.engine.dispose()

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session whose database errors become :class:`StoreError`; the caller
        commits."""
        session = self._sessions()
        try:
            yield session
        except OperationalError as exc:
            session.rollback()
            raise StoreError(f"catalogue database error: {exc.orig}") from None
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()

    # ---- archive identity ----------------------------------------------------
    def get_info(self, key: str) -> str | None:
        with self.session() as s:
            row = s.get(ArchiveInfo, key)
            return None if row is None else row.value

    def set_info(self, key: str, value: str) -> None:
        with self.session() as s:
            s.merge(ArchiveInfo(key=key, value=value))
            s.commit()

    # ---- lookups -----------------------------------------------------------------
    @staticmethod
    def clip_by_name(session: Session, name: str) -> Clip | None:
        if "\x00" in name:  # no clip is named so (a file name cannot hold NUL), and
            return None      # PostgreSQL's driver refuses the string with a ValueError
        return session.scalars(select(Clip).where(Clip.name == name)).one_or_none()

    @staticmethod
    def clips_by_content(session: Session, content_sha256: str) -> list[Clip]:
        return list(session.scalars(select(Clip).where(Clip.content_sha256 == content_sha256)))

    def require_clip(self, session: Session, name: str) -> Clip:
        clip = self.clip_by_name(session, name)
        if clip is None:
            raise NotFoundError(f"no clip named {name!r} in the archive", clip=name)
        return clip

    def clip_facts(self, name: str):
        """(id, name, content sha256, fps, frames) of a clip, without its joined
        rows (what a server asks on every request); NotFoundError if none."""
        found = None
        if "\x00" not in name:
            with self.session() as s:
                found = s.execute(select(Clip.id, Clip.name, Clip.content_sha256, Clip.fps, Clip.frames)
                                  .where(Clip.name == name)).one_or_none()
        if found is None:
            raise NotFoundError(f"no clip named {name!r} in the archive", clip=name)
        return found

    def known_contents(self) -> dict[str, str]:
        """{content sha256: clip name} of every clip."""
        with self.session() as s:
            return {h: n for h, n in s.execute(select(Clip.content_sha256, Clip.name))}

    @staticmethod
    def skeleton_for(session: Session, name: str, text: str, sha256: str,
                     bone_names, format: str = "asf", rig: str = "") -> Skeleton:
        """The skeleton row for this source text, added when new."""
        row = session.scalars(select(Skeleton).where(Skeleton.content_sha256 == sha256)
                              ).one_or_none()
        if row is None:
            row = Skeleton(name=name, content_sha256=sha256, source_text=text,
                           bone_names=list(bone_names), format=format, rig=rig)
            session.add(row)
            session.flush()
        return row

    @staticmethod
    def subject_for(session: Session, name: str | None, description: str | None) -> Subject | None:
        if not name:
            return None
        row = session.scalars(select(Subject).where(Subject.name == name)).one_or_none()
        if row is None:
            row = Subject(name=name, description=description or None)
            session.add(row)
            session.flush()
        elif description and not row.description:
            row.description = description
        return row

    def add_clip(self, session: Session, *, name: str, content_sha256: str,
                 payload_sha256: str, fps: float, frames: int, source: str | None,
                 h5_path: str, metadata: dict, skeleton: Skeleton,
                 format: str = "amc") -> int:
        """Add a clip row (and its subject, when new); its id. The caller commits."""
        return self.add_clips(session, [dict(
            name=name, content_sha256=content_sha256, payload_sha256=payload_sha256, fps=fps,
            frames=frames, source=source, h5_path=h5_path, metadata=metadata,
            skeleton=skeleton, format=format)])[0]

    def add_clips(self, session: Session, clips: list[dict]) -> list[int]:
        """Add clip rows, each given as :meth:`add_clip`'s arguments, in one
        statement (an ORM object and flush a clip was most of an ingest's commit
        time); their ids in order. Subjects new to the catalogue are added."""
        subjects: dict = {}
        rows = []
        now = datetime.now(timezone.utc)
        for c in clips:
            key = subject_of(c["name"], c["metadata"])   # (name, description)
            if key not in subjects:
                subjects[key] = self.subject_for(session, *key)
            subject = subjects[key]
            rows.append({"name": c["name"], "content_sha256": c["content_sha256"],
                         "payload_sha256": c["payload_sha256"], "fps": float(c["fps"]),
                         "frames": int(c["frames"]), "duration": c["frames"] / c["fps"],
                         "source_path": c["source"], "h5_path": c["h5_path"],
                         "subject_id": None if subject is None else subject.id,
                         "skeleton_id": c["skeleton"].id, "extra": dict(c["metadata"]),
                         "ingested_at": now, "format": c.get("format", "amc")})
        if not rows:
            return []
        return list(session.scalars(insert(Clip).returning(Clip.id, sort_by_parameter_order=True),
                                    rows))

    # ---- listing -------------------------------------------------------------------
    def list_clips(self, where: list[tuple[str, str]] | None = None) -> list[Clip]:
        """Clips in id order, filtered by ``(key, value)`` pairs (all must hold).
        A key is a column (``WHERE_COLUMNS``) or else a metadata key; values are
        plain data, bound as parameters, never SQL text."""
        if len(where or ()) > MAX_WHERE:  # SQLite refuses deep expressions: say so first
            raise ParameterError(f"at most {MAX_WHERE} --where conditions, got {len(where)}")
        query = select(Clip).outerjoin(Clip.subject).join(Clip.skeleton).order_by(Clip.id)
        for key, value in where or []:
            query = query.where(self._condition(key, value))
        with self.session() as s:
            return list(s.scalars(query).unique())

    @staticmethod
    def _condition(key: str, value: str):
        if "\x00" in key or "\x00" in value:
            # plain data that matches nothing: PostgreSQL stores no NUL in text or
            # JSON, its driver refuses such strings, and SQLite's JSON paths fail on them
            return false()
        if key in WHERE_COLUMNS:
            column, kind = WHERE_COLUMNS[key]
            try:
                typed = kind(value)
            except ValueError:
                raise ParameterError(f"--where {key}={value!r}: {key} takes a number") from None
            if kind is int and not -(1 << 63) <= typed < (1 << 63):
                return false()  # no row holds it (and SQLite's driver would overflow)
            return column == typed
        if not key:
            raise ParameterError("--where needs KEY=VALUE with a non-empty KEY")
        return Clip.extra[key].as_string() == value

    # ---- pages of a listing (the browser's archive page) ---------------------------
    def page_clips(self, where: list[tuple[str, str]] | None = None, *, text: str | None = None,
                   motif: str | None = None, limit: int = 100, offset: int = 0,
                   after: str | None = None) -> "ClipPage":
        """One page of the clips that pass every filter, in name order, and how many
        pass: ``where`` as :meth:`list_clips`; ``text`` a case-insensitive search of
        names and metadata values (plain text: ``%`` and ``_`` are no wildcards);
        ``motif`` clips with a stored label of that motif. Paging by ``offset`` or,
        cheaper deep into a long list, by ``after`` (the last name of the page before)."""
        if not 1 <= limit <= MAX_PAGE:
            raise ParameterError(f"limit must be between 1 and {MAX_PAGE}, got {limit}")
        if offset < 0:
            raise ParameterError(f"offset must be at least 0, got {offset}")
        if len(where or ()) > MAX_WHERE:
            raise ParameterError(f"at most {MAX_WHERE} --where conditions, got {len(where)}")
        conditions = [self._condition(key, value) for key, value in where or []]
        if text:
            conditions.append(self._text_condition(text))
        if motif:
            conditions.append(exists().where(MotifLabel.clip_id == Clip.id, MotifLabel.motif == motif,
                                             MotifLabel.score >= 0.0))
        ids = select(Clip.id).outerjoin(Clip.subject).join(Clip.skeleton).where(*conditions)
        query = select(Clip).where(Clip.id.in_(ids)).order_by(Clip.name)
        if after is not None:
            query = query.where(Clip.name > after)
        with self.session() as s:
            count = s.scalar(select(func.count()).select_from(ids.subquery())) or 0
            rows = list(s.scalars(query.limit(limit).offset(offset)).unique())
            total = s.scalar(select(func.count()).select_from(Clip)) or 0
        return ClipPage(rows, count, total)

    def _text_condition(self, text: str):
        """Name or some metadata value holds ``text``, any case (ASCII case on SQLite)."""
        if "\x00" in text:
            return false()
        pattern = f"%{_escape_like(text.lower())}%"
        named = func.lower(Clip.name).like(pattern, escape="\\")
        dialect = self.engine.dialect.name
        if dialect == "sqlite":
            values = func.json_each(Clip.extra).table_valued("value").alias("meta_values")
        elif dialect == "postgresql":
            values = func.jsonb_each_text(Clip.extra).table_valued("key", "value").alias("meta_values")
        else:
            return named
        inside = exists().select_from(values).where(
            func.lower(values.c.value).like(pattern, escape="\\"))
        return or_(named, inside)

    def motif_summaries(self, clip_ids) -> dict[int, list[tuple[str, int, float]]]:
        """Per clip: (motif, how many labels, best score) of its stored labels."""
        if not clip_ids:
            return {}
        query = (select(MotifLabel.clip_id, MotifLabel.motif, func.count(), func.max(MotifLabel.score))
                 .where(MotifLabel.clip_id.in_(list(clip_ids)), MotifLabel.score >= 0.0)
                 .group_by(MotifLabel.clip_id, MotifLabel.motif))
        out: dict[int, list] = {}
        with self.session() as s:
            for clip_id, motif, count, best in s.execute(query):
                out.setdefault(clip_id, []).append((motif, int(count), float(best)))
        return out

    def segmented(self, clip_ids=None) -> set[int]:
        """Of these clips (or all), those with stored segments: analysed at ingest."""
        query = select(Segment.clip_id).distinct()
        if clip_ids is not None:
            query = query.where(Segment.clip_id.in_(list(clip_ids)))
        with self.session() as s:
            return set(s.scalars(query))

    def metadata_values(self, per_key: int = 60) -> dict[str, list[str]]:
        """Every metadata key with (up to ``per_key`` of) its values, sorted."""
        dialect = self.engine.dialect.name
        with self.session() as s:
            if dialect in ("sqlite", "postgresql"):
                each = func.json_each if dialect == "sqlite" else func.jsonb_each_text
                pairs = each(Clip.extra).table_valued("key", "value").alias("meta_pairs")
                found = s.execute(select(pairs.c.key, pairs.c.value).select_from(Clip).join(
                    pairs, true_()).distinct())
            else:
                found = ((k, v) for extra in s.scalars(select(Clip.extra)) for k, v in (extra or {}).items())
            keys: dict[str, set] = {}
            for key, value in found:
                keys.setdefault(str(key), set()).add(str(value))
        return {k: sorted(v)[:per_key] for k, v in sorted(keys.items())}

    def stamp(self) -> tuple[int, int]:
        """(clips, highest id): changes whenever a clip comes or goes (ids are never reused)."""
        with self.session() as s:
            count, top = s.execute(select(func.count(), func.max(Clip.id)).select_from(Clip)).one()
        return int(count or 0), int(top or 0)

    def count_clips(self) -> int:
        with self.session() as s:
            return s.scalar(select(func.count()).select_from(Clip)) or 0

    def checksum(self) -> str:
        """A hash of every clip's id and payload: what an index was built from."""
        with self.session() as s:
            return checksum_of(s.execute(select(Clip.id, Clip.payload_sha256).order_by(Clip.id)))


@dataclass
class ClipPage:
    """One page of a filtered listing: its rows, how many clips pass the filters,
    and how many the catalogue holds."""

    rows: list
    count: int
    total: int


def _escape_like(text: str) -> str:
    return text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")


def checksum_of(clips) -> str:
    """:meth:`Catalogue.checksum` of (id, payload sha256) pairs in id order."""
    h = hashlib.sha256()
    for clip_id, payload in clips:
        h.update(f"{clip_id}:{payload}\n".encode())
    return h.hexdigest()


_CMU_SUBJECT = re.compile(r"^0*(\d+)_")


def subject_of(name: str, metadata: dict) -> tuple[str | None, str | None]:
    """(subject, description) of a clip: the sheet's ``subject`` column, else the
    CMU naming (``07_01`` is subject 7, as CMU's index writes it)."""
    subject = str(metadata.get("subject") or "").strip()
    if not subject:
        m = _CMU_SUBJECT.match(name)
        subject = m.group(1) if m else ""
    description = str(metadata.get("subject_description") or "").strip() or None
    return (subject or None), description


def database_error(exc: SQLAlchemyError) -> StoreError:
    orig = getattr(exc, "orig", None)
    return StoreError(f"catalogue database error: {orig or exc}")


__all__ = ["Catalogue", "ClipPage", "MAX_PAGE", "checksum_of", "make_engine", "enable_wal", "describe_url", "WHERE_COLUMNS",
           "database_error", "subject_of"]
