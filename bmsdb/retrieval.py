"""Motifs and retrieval over an archive: what ingest stores beside each clip, the
indexes kept in ``<archive>/index/``, and the queries.

The catalogue is the truth; the indexes are caches. Each index records the
catalogue checksum (every clip id and payload hash) it was built from, so
``status`` can say when it is out of date, and ``rebuild`` makes it anew from
the clip files and the stored descriptors. The faiss ids are catalogue ids:
``clip_id << 24 | frame`` for poses, segment and clip ids for descriptors.
"""
from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import numpy as np
from sqlalchemy import delete, select

from .errors import BmsdbError, FormatVersionError, ParameterError, StoreError
from .index import ANALYSIS_FPS, INDEX_JOINTS, INDEX_ROOT, DescriptorIndex, PoseIndex, choose_factory
from .kinematics import mirror_permutation
from .motifs import DESCRIPTOR_SIZE, MOTIFS, MotifResult, analyse_clip, analysis_frames
from .query import (DEFAULT_MAX_DEG, DEFAULT_TEMPO, DEFAULT_VARIANT, NATURAL_SPACING, Hit,
                    make_phrase, search_phrase)
from .store.catalogue import checksum_of
from .store.models import Clip as ClipRow
from .store.models import Descriptor, MotifLabel, Segment

Progress = Callable[[int, int, str], None]
INDEX_DIR = "index"
DESCRIPTOR_KIND = "motif-v1"


# ---- what ingest computes for each clip (in the worker) -----------------------------
def clip_analysis(clip) -> dict:
    """Motifs and index states of one clip: plain data a worker can send back."""
    result = analyse_clip(clip)
    states, _ = clip.states(INDEX_JOINTS, INDEX_ROOT)
    idx = analysis_frames(clip.frames, clip.fps, ANALYSIS_FPS)
    return {"motifs": result, "index_states": states[idx].astype(np.float32)}


def store_motifs(session, clip_id: int, result: MotifResult) -> None:
    """Replace a clip's segments, motif labels and descriptors in the catalogue
    (the caller commits). Each label is attached to the segment holding its start."""
    for table in (MotifLabel, Descriptor, Segment):
        session.execute(delete(table).where(table.clip_id == clip_id))
    segments = []
    for (a, b), vector in zip(result.segments, result.segment_descriptors):
        row = Segment(clip_id=clip_id, start_frame=int(a), end_frame=int(b))
        session.add(row)
        segments.append(row)
    session.flush()
    for row, vector in zip(segments, result.segment_descriptors):
        session.add(Descriptor(clip_id=clip_id, segment_id=row.id, kind=DESCRIPTOR_KIND,
                               vector=np.asarray(vector, np.float32).tobytes()))
    session.add(Descriptor(clip_id=clip_id, segment_id=None, kind=DESCRIPTOR_KIND,
                           vector=np.asarray(result.clip_descriptor, np.float32).tobytes()))
    for f in result.findings:
        seg = next((s for s in segments if s.start_frame <= f.start < s.end_frame), None)
        session.add(MotifLabel(clip_id=clip_id, segment_id=None if seg is None else seg.id,
                               motif=f.motif, start_frame=int(f.start), end_frame=int(f.end),
                               score=float(f.score), partner_start=f.partner_start,
                               partner_end=f.partner_end, period=f.period))


# ---- the indexes ------------------------------------------------------------------
def index_folder(archive) -> Path:
    return Path(archive.root) / INDEX_DIR


@contextmanager
def index_lock(archive):
    """One writer of the index files at a time (two ingests may run at once)."""
    folder = index_folder(archive)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fh = open(folder / ".lock", "a+")
    except OSError as exc:  # e.g. a read-only archive
        raise StoreError(f"cannot lock the index: {exc.strerror}", file=os.fspath(folder)) from None
    with fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _index_writer_active(archive) -> bool:
    """Whether an index writer holds the lock now (then its temp files are live)."""
    try:
        fd = os.open(index_folder(archive) / ".lock", os.O_RDONLY)
    except OSError:
        return False  # no lock file: nobody ever wrote an index here
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases the probe's lock


def index_temp_files(archive) -> list[Path]:
    """Files an index save left under temporary names (``*.tmp-PID``): debris
    when no index writer is at work."""
    folder = index_folder(archive)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if ".tmp-" in p.name)


def _descriptor_indexes(archive) -> dict[str, DescriptorIndex]:
    folder = index_folder(archive)
    return {kind: DescriptorIndex.open(folder, kind, DESCRIPTOR_SIZE) for kind in ("segments", "clips")}


def _stored_descriptors(session, clip_ids=None):
    query = select(Descriptor).where(Descriptor.kind == DESCRIPTOR_KIND)
    if clip_ids is not None:
        query = query.where(Descriptor.clip_id.in_(list(clip_ids)))
    for row in session.scalars(query):
        kind, id_ = ("segments", row.segment_id) if row.segment_id is not None else ("clips", row.clip_id)
        yield kind, id_, np.frombuffer(row.vector, dtype=np.float32)


def rebuild_index(archive, progress: Progress | None = None, factory: str | None = None) -> dict:
    """Build every index anew from the clip files and the stored descriptors."""
    with index_lock(archive):
        _rebuild(archive, progress, factory)
    return index_status(archive)


def _rebuild(archive, progress, factory, known: dict | None = None) -> None:
    """Build the indexes; ``known``: index states already computed (by an ingest's
    workers), id -> (name, fps, frames, states), so those clips are not read again."""
    rows = archive.catalogue.list_clips()
    known = known or {}
    states = {}
    for k, row in enumerate(rows):
        if row.id in known:
            states[row.id] = (row, known[row.id][3])
        else:
            clip = archive.load_clip(row.name)
            q, _ = clip.states(INDEX_JOINTS, INDEX_ROOT)
            states[row.id] = (row, q[analysis_frames(clip.frames, clip.fps, ANALYSIS_FPS)]
                              .astype(np.float32))
        if progress:
            progress(k + 1, len(rows), row.name)
    pose = _new_pose_index(archive, [s for _, s in states.values()], factory)
    for clip_id, (row, s) in states.items():
        pose.add_clip(clip_id, row.name, s, row.fps, row.frames)
    descriptors = {kind: DescriptorIndex(index_folder(archive), kind, DESCRIPTOR_SIZE)
                   for kind in ("segments", "clips")}
    with archive.catalogue.session() as session:
        for kind, id_, vector in _stored_descriptors(session):
            descriptors[kind].add([id_], vector[None])
    # the checksum of the rows indexed, not of the catalogue now: a clip an
    # ingest committed meanwhile makes the index stale, so that ingest adds it
    pose.checksum = checksum_of((row.id, row.payload_sha256) for row in rows)
    for d in descriptors.values():
        d.save()
    pose.save()


def twins_by_name(names) -> np.ndarray:
    """The mirror permutation of a joint set from CMU names (l… ↔ r…)."""
    index = {n: k for k, n in enumerate(names)}
    return np.array([index.get({"l": "r", "r": "l"}.get(n[0], n[0]) + n[1:], k)
                     for k, n in enumerate(names)], dtype=np.intp)


def _new_pose_index(archive, samples: list, factory: str | None) -> PoseIndex:
    from .skeleton import JOINT_SETS
    from .spectra.metrics import embed
    names = JOINT_SETS[INDEX_JOINTS]
    total = sum(s.shape[0] for s in samples)
    pose = PoseIndex(index_folder(archive), factory or choose_factory(total), names,
                     twins_by_name(names))
    if not pose.trained:
        sample = np.concatenate(samples)
        pick = np.random.default_rng(0).choice(sample.shape[0], min(sample.shape[0], 100_000),
                                               replace=False)
        pose.train(embed(sample[pick], dtype=np.float32))
    return pose


def update_index(archive, added: dict[int, tuple], removed=()) -> None:
    """Add clips (id -> (name, fps, frames, index states)) and drop others; build
    the index when there is none. Saves atomically; should it fail, the index is
    only stale, which ``status`` reports and ``rebuild`` mends."""
    with index_lock(archive):
        folder = index_folder(archive)
        if not PoseIndex.exists(folder):
            _rebuild(archive, None, None, known=added)
            return
        pose = PoseIndex.open(folder)
        catalogue = archive.catalogue.checksum()
        if pose.checksum == catalogue:
            return  # another writer already brought it up to date
        descriptors = _descriptor_indexes(archive)
        gone = set(removed) | set(added)
        with archive.catalogue.session() as session:
            for clip_id in gone:
                pose.remove_clip(clip_id)
            descriptors["segments"].remove(_segment_ids(pose, descriptors["segments"], session, gone))
            descriptors["clips"].remove(gone)
            for clip_id, (name, fps, frames, states) in added.items():
                pose.add_clip(clip_id, name, states, fps, frames)
            for kind, id_, vector in _stored_descriptors(session, added):
                descriptors[kind].add([id_], vector[None])
        pose.checksum = catalogue
        for d in descriptors.values():
            d.save()
        pose.save()


def _segment_ids(pose, index, session, clip_ids) -> set:
    """Segment descriptor ids of clips, including those whose rows are gone."""
    if not clip_ids:
        return set()
    alive = set(session.scalars(select(Segment.id).where(Segment.clip_id.in_(list(clip_ids)))))
    known = set(index.ids().tolist())
    live_segments = set(session.scalars(select(Segment.id)))
    return alive | (known - live_segments)


def index_status(archive) -> dict:
    """Whether the pose index exists, agrees with the catalogue, and what it is."""
    folder = index_folder(archive)
    catalogue = archive.catalogue.checksum()
    if not PoseIndex.exists(folder):
        return {"exists": False, "stale": True, "factory": None, "ntotal": 0, "clips": 0,
                "reason": "no index; run 'bmsdb index rebuild'"}
    pose = PoseIndex.open(folder)
    ids = {r.id for r in archive.catalogue.list_clips()}
    stale_reason = None
    if set(pose.entries) != ids:
        stale_reason = (f"the index holds {len(pose.entries)} clips, the catalogue {len(ids)}")
    elif pose.checksum != catalogue:
        stale_reason = "clips changed since the index was built"
    return {"exists": True, "stale": stale_reason is not None, "reason": stale_reason,
            "factory": pose.factory, "ntotal": pose.ntotal, "clips": len(pose.entries),
            "folder": os.fspath(folder)}


def open_pose_index(archive) -> PoseIndex:
    status = index_status(archive)
    if not status["exists"]:
        raise StoreError("the archive has no pose index yet; run 'bmsdb index rebuild'",
                         file=os.fspath(index_folder(archive)))
    pose = PoseIndex.open(index_folder(archive))
    if status["stale"] and not _behind_by_additions(archive, pose):
        raise StoreError(f"the pose index is out of date ({status['reason']}); "
                         "run 'bmsdb index rebuild'", file=os.fspath(index_folder(archive)))
    return pose


def _behind_by_additions(archive, pose: PoseIndex) -> bool:
    """Whether every clip the index holds is in the catalogue with the payload it
    was indexed with, i.e. the index only lacks clips committed since: what an
    ingest at work leaves until its end. Such an index answers queries (without
    the newest clips) instead of refusing them for the whole ingest."""
    with archive.catalogue.session() as session:
        now = {i: p for i, p in session.execute(select(ClipRow.id, ClipRow.payload_sha256))}
    if not set(pose.entries) <= set(now):
        return False
    return checksum_of((i, now[i]) for i in sorted(pose.entries)) == pose.checksum


# ---- queries ------------------------------------------------------------------------
def phrase_query(archive, clip: str, start: int, end: int, *, reflected=False, reversed=False,
                 tempo=DEFAULT_TEMPO, top: int = 10, exact: bool | None = None,
                 max_deg: float | None = DEFAULT_MAX_DEG, fps: float | None = None,
                 variant: str = DEFAULT_VARIANT, spacing: float | None = NATURAL_SPACING
                 ) -> list[Hit]:
    """The ``top`` best hits for frames [start, end) of a clip (an archive name or
    an AMC path), whatever their distance unless ``max_deg`` filters them; each
    with its distance and a confidence. ``tempo`` (low, high): repeats danced
    that much faster or slower, (1, 1) for the same tempo only; ``variant`` and
    ``spacing``: see :mod:`bmsdb.query`. ``exact`` None: exact for flat indexes,
    approximate for IVF ones."""
    from .clip import load_clip
    index = open_pose_index(archive)
    with archive.catalogue.session() as session:
        row = archive.catalogue.clip_by_name(session, clip)
        own = None if row is None else row.id
    source = archive.load_clip(clip) if own is not None else load_clip(clip, fps=fps)
    states, _ = source.states(INDEX_JOINTS, INDEX_ROOT)
    phrase = make_phrase(states, source.fps, start, end, index.twins, reflected=reflected,
                         reversed=reversed, tempo=tempo, max_deg=max_deg, top=top, own_clip=own,
                         variant=variant, spacing=spacing)
    return search_phrase(phrase, index, exact=index.factory == "Flat" if exact is None else exact)


def motif_query(archive, motif: str, min_score: float = 0.0, limit: int | None = None) -> list[dict]:
    """Labels of one motif, best first, with their clip and segment."""
    if motif not in MOTIFS:
        raise ParameterError(f"unknown motif {motif!r}; choose one of {', '.join(MOTIFS)}")
    with archive.catalogue.session() as session:
        query = (select(MotifLabel, ClipRow.name, ClipRow.fps).join(ClipRow, ClipRow.id == MotifLabel.clip_id)
                 .where(MotifLabel.motif == motif, MotifLabel.score >= min_score)
                 .order_by(MotifLabel.score.desc(), ClipRow.name, MotifLabel.start_frame))
        if limit:
            query = query.limit(limit)
        segments = {}
        out = []
        for label, name, fps in session.execute(query):
            if name not in segments:
                segments[name] = [s.id for s in session.scalars(
                    select(Segment).where(Segment.clip_id == label.clip_id).order_by(Segment.start_frame))]
            seg = segments[name].index(label.segment_id) if label.segment_id in segments[name] else None
            out.append({"clip": name, "segment": seg, "motif": label.motif,
                        "start": label.start_frame, "end": label.end_frame,
                        "start_s": round(label.start_frame / fps, 3), "end_s": round(label.end_frame / fps, 3),
                        "score": round(label.score, 4), "partner_start": label.partner_start,
                        "partner_end": label.partner_end, "period": label.period})
        return out


def clip_motifs(archive, clip: str) -> dict:
    """The stored segments and motifs of one clip, as ``bmsdb motifs --json`` prints them."""
    with archive.catalogue.session() as session:
        row = archive.catalogue.require_clip(session, clip)
        segs = list(session.scalars(select(Segment).where(Segment.clip_id == row.id)
                                    .order_by(Segment.start_frame)))
        labels = list(session.scalars(select(MotifLabel).where(MotifLabel.clip_id == row.id)
                                      .order_by(MotifLabel.start_frame, MotifLabel.motif)))
        return {"clip": row.name, "fps": row.fps, "frames": row.frames,
                "segments": [{"start": s.start_frame, "end": s.end_frame} for s in segs],
                "motifs": [{"motif": l.motif, "start": l.start_frame, "end": l.end_frame,
                            "score": round(l.score, 4), "partner_start": l.partner_start,
                            "partner_end": l.partner_end,
                            "period": None if l.period is None else round(l.period, 3)}
                           for l in labels]}


def clips_with_motif(archive, motif: str) -> list[dict]:
    """For ``ls --motif``: each clip having the motif, with its segments that do."""
    rows: dict[str, dict] = {}
    for hit in motif_query(archive, motif):
        entry = rows.setdefault(hit["clip"], {"clip": hit["clip"], "count": 0, "segments": set(),
                                              "best_score": 0.0})
        entry["count"] += 1
        entry["best_score"] = max(entry["best_score"], hit["score"])
        if hit["segment"] is not None:
            entry["segments"].add(hit["segment"])
    return [{**r, "segments": sorted(r["segments"])} for r in sorted(rows.values(), key=lambda r: r["clip"])]


def like_query(archive, clip: str, segment: int | None = None, top: int = 10) -> list[dict]:
    """Clips (or, with ``segment``, segments) with the nearest motif descriptors."""
    descriptors = _descriptor_indexes(archive)
    with archive.catalogue.session() as session:
        row = archive.catalogue.require_clip(session, clip)
        segs = list(session.scalars(select(Segment).where(Segment.clip_id == row.id)
                                    .order_by(Segment.start_frame)))
        if segment is None:
            kind, own_id = "clips", row.id
        else:
            if not 0 <= segment < len(segs):
                raise ParameterError(f"clip {clip} has segments 0..{len(segs) - 1}, not {segment}",
                                     clip=clip)
            kind, own_id = "segments", segs[segment].id
        index = descriptors[kind]
        if index.ntotal == 0 or own_id not in set(index.ids().tolist()):
            raise StoreError("the descriptor index lacks this clip; run 'bmsdb index rebuild'",
                             clip=clip)
        dist, ids = index.search(index.vector(own_id), top + 1)
        typical = _typical_descriptor_distance(index, own_id)
        out = []
        for d, i in zip(dist, ids):
            if i < 0 or i == own_id:
                continue
            confidence = _like_confidence(float(np.sqrt(d)), typical)
            if kind == "clips":
                other = session.get(ClipRow, int(i))
                out.append({"clip": other.name, "distance": round(float(np.sqrt(d)), 4),
                            "confidence": confidence})
            else:
                seg = session.get(Segment, int(i))
                other = session.get(ClipRow, seg.clip_id)
                order = [s.id for s in session.scalars(select(Segment).where(Segment.clip_id == seg.clip_id)
                                                         .order_by(Segment.start_frame))]
                out.append({"clip": other.name, "segment": order.index(seg.id),
                            "start": seg.start_frame, "end": seg.end_frame,
                            "distance": round(float(np.sqrt(d)), 4), "confidence": confidence})
        return out[:top]


def _typical_descriptor_distance(index, own_id: int) -> float:
    """Median distance from one descriptor to every other in its index."""
    dist, ids = index.search(index.vector(own_id), index.ntotal)
    others = np.sqrt(np.asarray(dist)[(ids >= 0) & (ids != own_id)])
    return float(np.median(others)) if others.size else 0.0


def _like_confidence(distance: float, typical: float) -> float:
    """1 − distance / typical, in [0, 1]: how much nearer than a typical other."""
    return round(float(np.clip(1.0 - distance / typical, 0.0, 1.0)), 4) if typical > 0 else 0.0


# ---- check: motif rows and the index agree with the catalogue ------------------------
def check_derived(archive, report, repair: bool = False):
    """Add to a check report: clips without stored motifs, and an index that is
    missing or out of date; with ``repair``, analyse those clips and rebuild the
    index. Returns the report."""
    from .store.check import Problem
    with archive.catalogue.session() as session:
        analysed = set(session.scalars(select(Descriptor.clip_id).where(Descriptor.segment_id.is_(None))))
        rows = list(session.scalars(select(ClipRow).order_by(ClipRow.id)))
    for row in rows:
        if row.id in analysed:
            continue
        problem = Problem("missing-motifs", row.h5_path, "the clip has no stored motifs",
                          clip=row.name)
        if repair:
            try:
                clip = archive.load_clip(row.name)
                with archive.catalogue.session() as session:
                    store_motifs(session, row.id, analyse_clip(clip))
                    session.commit()
                problem.action = "analysed the clip and stored its motifs"
            except (BmsdbError, OSError) as exc:
                problem.detail += f"; could not analyse it: {exc}"
        report.problems.append(problem)
    _check_index_debris(archive, report, repair)
    status = _index_state(archive)
    if rows and status["stale"]:
        problem = Problem("stale-index", os.fspath(index_folder(archive)), status["reason"])
        if repair:
            rebuild_index(archive)
            problem.action = "rebuilt the index"
        report.problems.append(problem)
    return report


def _check_index_debris(archive, report, repair: bool) -> None:
    """Temp files of an index save that died; deleted under the index lock."""
    from .store.check import Problem
    if repair:
        with index_lock(archive):
            for path in index_temp_files(archive):
                path.unlink(missing_ok=True)
                report.problems.append(Problem("temp-file", _relative(archive, path),
                                               "left by an interrupted index save",
                                               action="deleted"))
    elif not _index_writer_active(archive):
        for path in index_temp_files(archive):
            report.problems.append(Problem("temp-file", _relative(archive, path),
                                           "left by an interrupted index save"))


def _relative(archive, path: Path) -> str:
    return path.relative_to(archive.root).as_posix()


def _index_state(archive) -> dict:
    """index_status, and also stale when the index files cannot be read or disagree
    (a save that died between renames) or the descriptor indexes miss or keep
    what the catalogue does not: a cache to rebuild, not an error. A newer
    format is still refused (FormatVersionError)."""
    try:
        status = index_status(archive)
        if status["stale"]:
            return status
        with archive.catalogue.session() as session:
            stored = {"segments": set(), "clips": set()}
            for kind, id_, _ in _stored_descriptors(session):
                stored[kind].add(int(id_))
        indexes = _descriptor_indexes(archive)
        for kind, ids in stored.items():
            if set(indexes[kind].ids().tolist()) != ids:
                return {**status, "stale": True,
                        "reason": f"the {kind} descriptor index disagrees with the catalogue"}
        return status
    except FormatVersionError:
        raise
    except StoreError as exc:
        return {"exists": True, "stale": True, "reason": f"the index is damaged ({exc.message})"}



def clip_motif_document(ref, *, asf=None, fps=None, store=None) -> dict:
    """``bmsdb motifs`` as data: the stored result for an archive clip (what
    ingest found), else the analysis of the AMC file."""
    from .archive import Archive
    from .clip import load_clip
    if store is not None and not os.path.exists(os.fspath(ref)) and fps is None \
            and Archive.exists(store):
        with Archive.open(store) as archive:
            return clip_motifs(archive, os.fspath(ref))
    return analyse_clip(load_clip(ref, asf=asf, fps=fps, store=store)).to_dict()
