"""The catalogue's motif rows: segments, motif labels and descriptors of each
clip, written by ingest and read by queries and the index (all their SQL)."""
from __future__ import annotations

from typing import Iterator

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from .models import Clip, Descriptor, MotifLabel, Segment

#: Which motif descriptors the rows hold (bumped when descriptors change shape).
DESCRIPTOR_KIND = "motif-v1"
#: ids in one ``IN (...)``: well under SQLite's and PostgreSQL's limits on bound parameters
IN_CHUNK = 900


def store_motifs(session: Session, clip_id: int, result, new: bool = False) -> None:
    """Replace a clip's segments, motif labels and descriptors (the caller commits).
    ``result`` is a :class:`bmsdb.motifs.MotifResult`; ``new``: the clip's row was
    just added, so there is nothing to replace. Each label is attached to the
    segment holding its start."""
    if not new:
        for table in (MotifLabel, Descriptor, Segment):
            session.execute(delete(table).where(table.clip_id == clip_id))
    store_new_motifs(session, [(clip_id, result)])


def store_new_motifs(session: Session, clips) -> None:
    """The motif rows of clips just added, ``[(clip id, MotifResult)]``, in one
    bulk insert per table (an ORM object each cost more than the clip's HDF5
    write, and a statement per clip most of an ingest's commits), in the order
    that gives the ids as clip by clip."""
    clips = list(clips)
    spans = [(clip_id, int(a), int(b)) for clip_id, result in clips for a, b in result.segments]
    ids = []
    if spans:
        ids = list(session.scalars(
            insert(Segment).returning(Segment.id, sort_by_parameter_order=True),
            [{"clip_id": c, "start_frame": a, "end_frame": b} for c, a, b in spans]))
    vectors, labels, k = [], [], 0
    for clip_id, result in clips:
        mine = list(zip(ids[k:k + len(result.segments)], spans[k:k + len(result.segments)]))
        k += len(result.segments)
        vectors.extend({"clip_id": clip_id, "segment_id": id_, "kind": DESCRIPTOR_KIND,
                        "vector": np.asarray(vector, np.float32).tobytes()}
                       for (id_, _), vector in zip(mine, result.segment_descriptors))
        vectors.append({"clip_id": clip_id, "segment_id": None, "kind": DESCRIPTOR_KIND,
                        "vector": np.asarray(result.clip_descriptor, np.float32).tobytes()})
        for f in result.findings:
            seg = next((id_ for id_, (_, a, b) in mine if a <= f.start < b), None)
            labels.append({"clip_id": clip_id, "segment_id": seg, "motif": f.motif,
                           "start_frame": int(f.start), "end_frame": int(f.end),
                           "score": float(f.score), "partner_start": f.partner_start,
                           "partner_end": f.partner_end, "period": f.period})
    if vectors:
        session.execute(insert(Descriptor), vectors)
    if labels:
        session.execute(insert(MotifLabel), labels)


def stored_descriptors(session: Session, clip_ids=None) -> Iterator[tuple[str, int, np.ndarray]]:
    """(kind "segments" | "clips", row id, vector) of the stored descriptors."""
    query = select(Descriptor).where(Descriptor.kind == DESCRIPTOR_KIND)
    if clip_ids is not None:
        query = query.where(Descriptor.clip_id.in_(list(clip_ids)))
    for row in session.scalars(query):
        kind, id_ = (("segments", row.segment_id) if row.segment_id is not None
                     else ("clips", row.clip_id))
        yield kind, id_, np.frombuffer(row.vector, dtype=np.float32)


def analysed_clip_ids(session: Session) -> set[int]:
    """Clips that have stored motifs (their clip descriptor exists)."""
    return set(session.scalars(select(Descriptor.clip_id).where(Descriptor.segment_id.is_(None))))


def segment_ids(session: Session, clip_ids=None) -> set[int]:
    """Segment row ids, of some clips or of all."""
    query = select(Segment.id)
    if clip_ids is not None:
        query = query.where(Segment.clip_id.in_(list(clip_ids)))
    return set(session.scalars(query))


def segments_of(session: Session, clip_id: int) -> list[Segment]:
    return list(session.scalars(select(Segment).where(Segment.clip_id == clip_id)
                                .order_by(Segment.start_frame, Segment.id)))


def segment_positions(session: Session, clip_ids) -> dict[int, dict[int, int]]:
    """{clip id: {segment row id: its place in the clip, as segments_of orders
    them}} for many clips in a few queries: a query a clip was 0.6 s of
    ``ls --motif`` on 1,458 clips."""
    ids = sorted(set(clip_ids))
    out: dict[int, dict[int, int]] = {i: {} for i in ids}
    for k in range(0, len(ids), IN_CHUNK):
        query = (select(Segment.clip_id, Segment.id).where(Segment.clip_id.in_(ids[k:k + IN_CHUNK]))
                 .order_by(Segment.clip_id, Segment.start_frame, Segment.id))
        for clip_id, segment_id in session.execute(query):
            out[clip_id][segment_id] = len(out[clip_id])
    return out


def labels_of(session: Session, clip_id: int) -> list[MotifLabel]:
    return list(session.scalars(select(MotifLabel).where(MotifLabel.clip_id == clip_id)
                                .order_by(MotifLabel.start_frame, MotifLabel.motif)))


def labels_of_motif(session: Session, motif: str, min_score: float = 0.0,
                    limit: int | None = None):
    """(label, clip name, clip fps) of one motif, best first."""
    query = (select(MotifLabel, Clip.name, Clip.fps).join(Clip, Clip.id == MotifLabel.clip_id)
             .where(MotifLabel.motif == motif, MotifLabel.score >= min_score)
             .order_by(MotifLabel.score.desc(), Clip.name, MotifLabel.start_frame))
    if limit:
        query = query.limit(limit)
    return session.execute(query)


def payloads(session: Session) -> dict[int, str]:
    """{clip id: payload sha256} of every clip."""
    return {i: p for i, p in session.execute(select(Clip.id, Clip.payload_sha256))}
