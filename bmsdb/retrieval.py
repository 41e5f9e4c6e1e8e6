"""Queries over an archive: phrases (the pose index), motifs and motif
descriptors (the catalogue). The archive keeps the indexes; these functions ask
it for what they read."""
from __future__ import annotations

import os
from dataclasses import replace

import numpy as np

from .archive import Archive
from .resolve import load_clip, names_a_file
from .errors import ParameterError, StoreError
from .listing import motif_summary
from .motifs import MOTIFS, analyse_clip
from .poses import direction_states
from .query import (DEFAULT_FOOTING, DEFAULT_MAX_DEG, DEFAULT_TEMPO, DEFAULT_VARIANT,
                    NATURAL_SPACING, Hit, make_phrase, search_phrase)
from .store.models import Clip as ClipRow
from .store.models import Segment
from .store.motif_rows import labels_of, labels_of_motif, segment_positions, segments_of


# ---- queries ------------------------------------------------------------------------
def phrase_query(archive, clip: str, start: int, end: int, *, reflected=False, reversed=False,
                 tempo=DEFAULT_TEMPO, top: int = 10, exact: bool | None = None,
                 max_deg: float | None = DEFAULT_MAX_DEG, fps: float | None = None,
                 variant: str = DEFAULT_VARIANT, spacing: float | None = NATURAL_SPACING,
                 footing: str = DEFAULT_FOOTING, index=None, states=None) -> list[Hit]:
    """The ``top`` best hits for frames [start, end) of a clip (an archive name or
    a motion file), whatever their distance unless ``max_deg`` filters them; each
    with its distance and a confidence. ``tempo`` (low, high): repeats danced
    that much faster or slower, (1, 1) for the same tempo only; ``variant`` and
    ``spacing``: see :mod:`bmsdb.query`. ``exact`` None: exact for flat indexes,
    approximate for IVF ones. Poses compare on the footing every rig shares
    (:mod:`bmsdb.poses`), so a phrase of one rig finds its place on another;
    ``footing`` ``local`` (the default) reads each limb segment in the frame of
    the part it hangs from, ``heading`` as the index stores them.
    ``index``: the archive's pose index already open (a server keeps one), else
    opened here; ``states``: (direction states, fps) of the archive clip, already
    computed."""
    index = archive.open_pose_index() if index is None else index
    with archive.catalogue.session() as session:
        row = archive.catalogue.clip_by_name(session, clip)
        own = None if row is None else row.id
    first = 0
    if states is None or own is None:
        source = archive.load_clip(clip) if own is not None else load_clip(clip, fps=fps)
        if 0 <= start < end <= source.frames:  # the phrase's frames only: poses are per frame
            source, first = source.slice(start, end), start
        states = (direction_states(source), source.fps)
    phrase = make_phrase(states[0], states[1], start - first, end - first, index.twins,
                         reflected=reflected, reversed=reversed, tempo=tempo, max_deg=max_deg,
                         top=top, own_clip=own, variant=variant, spacing=spacing, footing=footing)
    phrase = replace(phrase, own_frames=(start, end))
    return search_phrase(phrase, index, exact=index.factory == "Flat" if exact is None else exact)


def motif_query(archive, motif: str, min_score: float = 0.0, limit: int | None = None) -> list[dict]:
    """Labels of one motif, best first, with their clip and segment."""
    if motif not in MOTIFS:
        raise ParameterError(f"unknown motif {motif!r}; choose one of {', '.join(MOTIFS)}")
    with archive.catalogue.session() as session:
        labels = list(labels_of_motif(session, motif, min_score, limit))
        places = segment_positions(session, {label.clip_id for label, _, _ in labels})
        out = []
        for label, name, fps in labels:
            seg = places[label.clip_id].get(label.segment_id)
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
        segs = segments_of(session, row.id)
        labels = labels_of(session, row.id)
        return {"clip": row.name, "fps": row.fps, "frames": row.frames,
                "segments": [{"start": s.start_frame, "end": s.end_frame} for s in segs],
                "motifs": [{"motif": l.motif, "start": l.start_frame, "end": l.end_frame,
                            "score": round(l.score, 4), "partner_start": l.partner_start,
                            "partner_end": l.partner_end,
                            "period": None if l.period is None else round(l.period, 3)}
                           for l in labels]}


def clips_with_motif(archive, motif: str) -> list[dict]:
    """For ``ls --motif``: each clip having the motif, with its segments that do."""
    summary = motif_summary((h["clip"], h["score"], h["segment"]) for h in motif_query(archive, motif))
    return [summary[clip] for clip in sorted(summary)]


def like_query(archive, clip: str, segment: int | None = None, top: int = 10) -> list[dict]:
    """Clips (or, with ``segment``, segments) with the nearest motif descriptors."""
    descriptors = archive.descriptor_indexes()
    with archive.catalogue.session() as session:
        row = archive.catalogue.require_clip(session, clip)
        segs = segments_of(session, row.id)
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
        typical = _typical_descriptor_distance(index, own_id)
        dist, ids = index.search(index.vector(own_id), top + 1)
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
                order = [s.id for s in segments_of(session, seg.clip_id)]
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


def clip_motif_document(ref, *, asf=None, fps=None, store=None, **options) -> dict:
    """``bmsdb motifs`` as data: the stored result for an archive clip (what
    ingest found), else the analysis of the motion file."""
    if not names_a_file(ref, store) and fps is None and Archive.exists(store):
        with Archive.open(store) as archive:
            return clip_motifs(archive, os.fspath(ref))
    return analyse_clip(load_clip(ref, asf=asf, fps=fps, store=store, **options)).to_dict()
