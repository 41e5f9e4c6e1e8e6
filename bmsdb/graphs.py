"""Motion graphs of motion files and archive clips: loading a graph's clips
from wherever they live, building a graph file, walking one to a new motion.
The maths is :mod:`bmsdb.motion_graph`; this layer finds the clips."""
from __future__ import annotations

import os
from pathlib import Path

from .archive import Archive
from .resolve import load_clip, names_a_file
from .clip import Clip, read_clip
from .errors import BmsdbError, NotFoundError
from .motion_graph import (ClipRecord, MotionGraph, _asf_beside, build_motion_graph,
                           check_compatible, load_graph, record_of, save_graph, walk)


def load_clips(refs, *, store=None, fps: float | None = None) -> tuple[list[Clip], list[ClipRecord]]:
    """Clips for a graph: AMC paths or archive names; no refs means every clip of
    the archive at ``store``."""
    refs = list(refs)
    if not refs:
        if not Archive.exists(store):
            raise NotFoundError(f"no clips named, and no archive at {store!r} to take them from")
        with Archive.open(store) as archive:
            names = [row["name"] for row in archive.list_clips()]
            if not names:
                raise NotFoundError("the archive holds no clips", file=store)
            clips = [archive.load_clip(n) for n in names]
        if fps is not None:
            for c in clips:
                c.fps = float(fps)
        return clips, [record_of(c, archive=store) for c in clips]
    clips, records = [], []
    for ref in refs:
        clip = load_clip(ref, fps=fps, store=store)
        from_file = names_a_file(ref, store)
        clips.append(clip)
        records.append(record_of(clip, archive=None if from_file else store))
    return clips, records


def load_record(record: ClipRecord, store=None) -> Clip:
    """The clip a graph records, checked against the frame count it was built with.
    An archive clip is looked up in the recorded archive, else in ``store`` (an
    archive that moved)."""
    if record.path is not None:
        if not os.path.exists(record.path):
            raise NotFoundError("the graph's clip file is gone", file=record.path,
                                clip=record.name)
        clip = read_clip(record.path, asf=record.asf, fps=record.fps, name=record.name)
    else:
        where = next((w for w in (record.archive, store) if w and Archive.exists(w)), None)
        if where is None:
            raise NotFoundError(f"the graph's clip {record.name!r} was in the archive at "
                                f"{record.archive}, which is not there", clip=record.name)
        with Archive.open(where) as archive:
            clip = archive.load_clip(record.name)
        clip.fps = record.fps
    if clip.frames != record.frames:
        raise BmsdbError(f"the clip has {clip.frames} frames, the graph was built on "
                         f"{record.frames}: rebuild the graph", clip=record.name)
    return clip


def graph_walk(graph_path, seconds: float, out, *, seed: int | None = None,
               store=None) -> dict:
    """Load a graph and its clips, walk it, write the AMC (and the skeleton's ASF
    beside it, as ``<stem>.asf``, when there is none, so bmsdb finds it)."""
    graph = load_graph(graph_path)
    clips = [load_record(r, store=store) for r in graph.clips]
    for c in clips[1:]:
        check_compatible(clips[0], c)
    clip, segments = walk(graph, clips, seconds, seed=seed, name=Path(os.fspath(out)).stem)
    clip.write_amc(out)
    asf = _asf_beside(graph.clips[0].asf, out)
    return {"amc": os.fspath(out), "asf": asf, "frames": clip.frames, "fps": clip.fps,
            "seconds": round(clip.duration, 6), "seed": seed,
            "skeleton": graph.clips[0].name,
            "segments": [{"clip": graph.clips[s.clip].name, "mirrored": s.mirrored,
                          "start": s.start, "end": s.end} for s in segments],
            "transitions": len(segments) - 1,
            "mirrored_segments": sum(s.mirrored for s in segments)}


def build_graph_file(refs, out, *, store=None, fps: float | None = None, progress=None,
                     **options) -> MotionGraph:
    """Load clips (paths, archive names, or the whole archive), build their graph,
    save it to ``out``. ``options`` go to :func:`build_motion_graph`."""
    clips, records = load_clips(refs, store=store, fps=fps)
    graph = build_motion_graph(clips, records, progress=progress, **options)
    save_graph(graph, out)
    return graph
