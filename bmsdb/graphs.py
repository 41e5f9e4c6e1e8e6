"""Motion graphs of motion files and archive clips: loading a graph's clips
from wherever they live, building a graph file, walking one to a new motion.
The maths is :mod:`bmsdb.motion_graph`; this layer finds the clips."""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from .archive import Archive
from .resolve import load_clip, names_a_file
from .clip import Clip, read_clip
from .errors import BmsdbError, NotFoundError
from .io.formats import format_for
from .motion_graph import (ClipRecord, MotionGraph, _asf_beside, build_motion_graph,
                           check_compatible, load_graph, record_of, save_graph, walk)
from .retarget import retarget
from .splice import same_skeleton


def load_clips(refs, *, store=None, fps: float | None = None) -> tuple[list[Clip], list[ClipRecord]]:
    """Clips for a graph: motion files or archive names; no refs means every clip
    of the archive at ``store``. Clips of another rig than the first are
    retargeted onto the first's skeleton, at its frame rate."""
    clips, records = _load_sources(refs, store=store, fps=fps)
    return on_first_rig(clips, records)


def on_first_rig(clips: list[Clip], records: list[ClipRecord]) -> tuple[list[Clip], list[ClipRecord]]:
    """Every clip on the first clip's rig: one with other joints or channels is
    retargeted onto it (at the first's frame rate), its record saying so."""
    first = clips[0]
    out_clips, out_records = [first], [records[0]]
    for clip, record in zip(clips[1:], records[1:]):
        if not same_skeleton(first, clip):
            source = {"fps": clip.fps, "frames": clip.frames}
            clip = retarget(clip, first.skeleton, fps=first.fps)
            record = replace(record, fps=clip.fps, frames=clip.frames, retargeted_from=source)
        out_clips.append(clip)
        out_records.append(record)
    return out_clips, out_records


def _load_sources(refs, *, store=None, fps: float | None = None):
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
    """The clip a graph records as it was read (before any retargeting), checked
    against the frame count it was built with. An archive clip is looked up in
    the recorded archive, else in ``store`` (an archive that moved)."""
    source = record.retargeted_from or {"fps": record.fps, "frames": record.frames}
    if record.path is not None:
        if not os.path.exists(record.path):
            raise NotFoundError("the graph's clip file is gone", file=record.path,
                                clip=record.name)
        clip = read_clip(record.path, asf=record.asf, fps=source["fps"], name=record.name)
    else:
        where = next((w for w in (record.archive, store) if w and Archive.exists(w)), None)
        if where is None:
            raise NotFoundError(f"the graph's clip {record.name!r} was in the archive at "
                                f"{record.archive}, which is not there", clip=record.name)
        with Archive.open(where) as archive:
            clip = archive.load_clip(record.name)
        clip.fps = source["fps"]
    if clip.frames != source["frames"]:
        raise BmsdbError(f"the clip has {clip.frames} frames, the graph was built on "
                         f"{source['frames']}: rebuild the graph", clip=record.name)
    return clip


def load_graph_clips(graph: MotionGraph, store=None) -> list[Clip]:
    """A graph's clips as it was built on them: read, and retargeted where its
    records say so."""
    clips = [load_record(r, store=store) for r in graph.clips]
    for k, record in enumerate(graph.clips):
        if record.retargeted_from is not None:
            clips[k] = retarget(clips[k], clips[0].skeleton, fps=record.fps)
            if clips[k].frames != record.frames:  # another bmsdb's retargeting
                raise BmsdbError(f"retargeted, the clip has {clips[k].frames} frames, the graph "
                                 f"was built on {record.frames}: rebuild the graph",
                                 clip=record.name)
    for c in clips[1:]:
        check_compatible(clips[0], c)
    return clips


def graph_walk(graph_path, seconds: float, out, *, seed: int | None = None,
               store=None) -> dict:
    """Load a graph and its clips, walk it, write the walk in the format ``out``'s
    suffix names (.amc, .bvh), else in the clips' own; an AMC gets the
    skeleton's ASF beside it, as ``<stem>.asf``, when there is none, so bmsdb
    finds it."""
    graph = load_graph(graph_path)
    clips = load_graph_clips(graph, store=store)
    clip, segments = walk(graph, clips, seconds, seed=seed, name=Path(os.fspath(out)).stem)
    written = _walk_format(out, clip)
    clip.write(out, written)
    asf = _asf_beside(graph.clips[0].asf, out) if written == "amc" else None
    return {"out": os.fspath(out), "format": written,
            "amc": os.fspath(out) if written == "amc" else None,
            "asf": asf, "frames": clip.frames, "fps": clip.fps,
            "seconds": round(clip.duration, 6), "seed": seed,
            "skeleton": graph.clips[0].name,
            "segments": [{"clip": graph.clips[s.clip].name, "mirrored": s.mirrored,
                          "start": s.start, "end": s.end} for s in segments],
            "transitions": len(segments) - 1,
            "mirrored_segments": sum(s.mirrored for s in segments)}


def _walk_format(out, clip: Clip) -> str:
    """The format ``out``'s suffix names, else the clip's own (AMC for Acclaim)."""
    if Path(os.fspath(out)).suffix:
        return format_for(out).name
    return "amc" if clip.source_format == "asf" else clip.source_format


def build_graph_file(refs, out, *, store=None, fps: float | None = None, progress=None,
                     **options) -> MotionGraph:
    """Load clips (paths, archive names, or the whole archive), build their graph,
    save it to ``out``. ``options`` go to :func:`build_motion_graph`."""
    clips, records = load_clips(refs, store=store, fps=fps)
    graph = build_motion_graph(clips, records, progress=progress, **options)
    save_graph(graph, out)
    return graph
