"""The SQL catalogue, as SQLAlchemy 2 typed ORM models.

Ids are stable integers: they are never reused after a delete (AUTOINCREMENT on
SQLite, sequences on PostgreSQL), because the faiss index uses the SQL id as its
own. Frame intervals are half-open, ``[start_frame, end_frame)``, 0-based.
Changing a model needs a migration in ``migrations/versions`` (the migration test
fails on any drift between the two).
"""
from __future__ import annotations

from datetime import datetime
from typing import Any, Optional

from sqlalchemy import (JSON, BigInteger, CheckConstraint, DateTime, Float, ForeignKey,
                        Integer, LargeBinary, MetaData, String, Text)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: Constraint names fixed by convention, so migrations can name what they drop.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

#: JSON documents: JSONB on PostgreSQL (indexable, compared by value), JSON elsewhere.
JSONDocument = JSON().with_variant(JSONB(), "postgresql")
#: 64-bit ids (faiss ids are int64); SQLite's INTEGER PRIMARY KEY is already 64-bit and
#: only that exact type gives AUTOINCREMENT there.
Id64 = BigInteger().with_variant(Integer(), "sqlite")
SHA256 = String(64)
STABLE_IDS = {"sqlite_autoincrement": True}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class ArchiveInfo(Base):
    """Key/value facts about the archive; ``archive_id`` ties a catalogue to the
    one folder whose files it describes (a shared PostgreSQL database must not
    be taken for another archive's)."""

    __tablename__ = "archive_info"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class Subject(Base):
    __tablename__ = "subjects"
    __table_args__ = STABLE_IDS

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(255), unique=True)
    description: Mapped[Optional[str]] = mapped_column(Text)


class Skeleton(Base):
    """A skeleton (its source text: an ASF file, a BVH HIERARCHY), stored once
    however many clips use it."""

    __tablename__ = "skeletons"
    __table_args__ = STABLE_IDS

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(255))
    content_sha256: Mapped[str] = mapped_column(SHA256, unique=True)
    #: the column kept its first name, from when only ASF text was stored
    source_text: Mapped[str] = mapped_column("asf_text", Text, deferred=True)
    bone_names: Mapped[list] = mapped_column(JSONDocument)
    format: Mapped[str] = mapped_column(String(16), server_default="asf")
    rig: Mapped[str] = mapped_column(String(255), server_default="")


class Clip(Base):
    __tablename__ = "clips"
    __table_args__ = (CheckConstraint("frames > 0", name="frames_positive"),
                      CheckConstraint("fps > 0", name="fps_positive"),
                      STABLE_IDS)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(255), unique=True)
    #: sha256 of the motion file's bytes: ingesting the same file again is a no-op.
    content_sha256: Mapped[str] = mapped_column(SHA256, index=True)
    #: sha256 of the arrays and header in the HDF5 file (``check`` recomputes it).
    payload_sha256: Mapped[str] = mapped_column(SHA256)
    fps: Mapped[float] = mapped_column(Float)
    frames: Mapped[int] = mapped_column(Integer)
    duration: Mapped[float] = mapped_column(Float)
    source_path: Mapped[Optional[str]] = mapped_column(Text)
    #: The HDF5 file, relative to the archive folder.
    h5_path: Mapped[str] = mapped_column(String(1024), unique=True)
    subject_id: Mapped[Optional[int]] = mapped_column(
        ForeignKey("subjects.id", ondelete="SET NULL"), index=True)
    skeleton_id: Mapped[int] = mapped_column(ForeignKey("skeletons.id"), index=True)
    #: Free-form metadata (the metadata sheet's columns), text values.
    extra: Mapped[dict[str, Any]] = mapped_column("metadata", JSONDocument)
    ingested_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    #: the motion file's format (amc, bvh)
    format: Mapped[str] = mapped_column(String(16), server_default="amc", index=True)

    subject: Mapped[Optional[Subject]] = relationship(lazy="joined")
    skeleton: Mapped[Skeleton] = relationship(lazy="joined")


class Segment(Base):
    __tablename__ = "segments"
    __table_args__ = (CheckConstraint("end_frame > start_frame", name="nonempty"), STABLE_IDS)

    id: Mapped[int] = mapped_column(Id64, primary_key=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    start_frame: Mapped[int] = mapped_column(Integer)
    end_frame: Mapped[int] = mapped_column(Integer)


class MotifLabel(Base):
    """A motif found in a clip (or one of its segments): the interval, its score,
    and for repetitions the partner interval and the period (frames)."""

    __tablename__ = "motif_labels"
    __table_args__ = (CheckConstraint("end_frame > start_frame", name="nonempty"), STABLE_IDS)

    id: Mapped[int] = mapped_column(Id64, primary_key=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    segment_id: Mapped[Optional[int]] = mapped_column(
        ForeignKey("segments.id", ondelete="CASCADE"), index=True)
    motif: Mapped[str] = mapped_column(String(64), index=True)
    start_frame: Mapped[int] = mapped_column(Integer)
    end_frame: Mapped[int] = mapped_column(Integer)
    score: Mapped[Optional[float]] = mapped_column(Float)
    partner_start: Mapped[Optional[int]] = mapped_column(Integer)
    partner_end: Mapped[Optional[int]] = mapped_column(Integer)
    period: Mapped[Optional[float]] = mapped_column(Float)


class Descriptor(Base):
    """A feature vector of a clip or segment; its id is its faiss id. ``vector``
    holds little-endian float32 values."""

    __tablename__ = "descriptors"
    __table_args__ = STABLE_IDS

    id: Mapped[int] = mapped_column(Id64, primary_key=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    segment_id: Mapped[Optional[int]] = mapped_column(
        ForeignKey("segments.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(64), index=True)
    vector: Mapped[bytes] = mapped_column(LargeBinary)


class SymmetryFigures(Base):
    """A gait clip's symmetry figures (:mod:`bmsdb.symmetry`), stored on ingest:
    ``symmetry`` the legs' index (what ``ls --sort symmetry`` orders by),
    ``document`` the whole report JSON."""

    __tablename__ = "symmetry"

    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"),
                                         primary_key=True)
    symmetry: Mapped[Optional[float]] = mapped_column(Float)
    document: Mapped[dict[str, Any]] = mapped_column(JSONDocument)


class DiscoveryRun(Base):
    """The last ``bmsdb discover``: its parameters (what ingest and rm reuse to keep
    the families up to date) and what it measured."""

    __tablename__ = "discovery_runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    parameters: Mapped[dict[str, Any]] = mapped_column(JSONDocument)
    figures: Mapped[dict[str, Any]] = mapped_column(JSONDocument)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))


class Family(Base):
    """A phrase that recurs (:mod:`bmsdb.families`): its members in order, the
    first being the phrase the others are related to."""

    __tablename__ = "families"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("discovery_runs.id", ondelete="CASCADE"),
                                        index=True)
    size: Mapped[int] = mapped_column(Integer)
    length_s: Mapped[float] = mapped_column(Float)
    relations: Mapped[list] = mapped_column(JSONDocument)
    members: Mapped[list["FamilyMember"]] = relationship(
        order_by="FamilyMember.position", cascade="all, delete-orphan", passive_deletes=True)


class FamilyMember(Base):
    """One copy of a family's phrase: where it is, and how it relates to the first."""

    __tablename__ = "family_members"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    family_id: Mapped[int] = mapped_column(ForeignKey("families.id", ondelete="CASCADE"), index=True)
    clip_id: Mapped[int] = mapped_column(ForeignKey("clips.id", ondelete="CASCADE"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    start_frame: Mapped[int] = mapped_column(Integer)
    end_frame: Mapped[int] = mapped_column(Integer)
    relation: Mapped[str] = mapped_column(String(32), index=True)
    tempo: Mapped[float] = mapped_column(Float)
    distance_deg: Mapped[float] = mapped_column(Float)
