"""Keeping an archive's indexes: build, update, status, debris. They are caches
of the catalogue (the truth): each records the catalogue checksum (every clip id
and payload hash) it was built from, so ``status`` can say when it is out of
date and ``rebuild`` makes it anew.

These functions take what they need — the index folder, the catalogue, and a
way to get a clip's pose states — not the archive that composes them.
"""
from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import FormatVersionError, StoreError
from ..motifs import DESCRIPTOR_SIZE
from ..poses import POSE_SLOTS, SLOT_TWINS
from ..store.catalogue import checksum_of
from ..store.motif_rows import payloads, segment_ids, stored_descriptors
from .descriptors import DescriptorIndex
from .pose import PoseIndex, choose_factory

Progress = Callable[[int, int, str], None]
#: pose states of a catalogue row: (M, len(POSE_SLOTS), 4) float32
StatesOf = Callable[[object], np.ndarray]
DESCRIPTOR_KINDS = ("segments", "clips")


@contextmanager
def index_lock(folder: Path):
    """One writer of the index files at a time (two ingests may run at once)."""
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


def index_writer_active(folder: Path) -> bool:
    """Whether an index writer holds the lock now (then its temp files are live)."""
    try:
        fd = os.open(folder / ".lock", os.O_RDONLY)
    except OSError:
        return False  # no lock file: nobody ever wrote an index here
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)  # closing releases the probe's lock


def index_temp_files(folder: Path) -> list[Path]:
    """Files an index save left under temporary names (``*.tmp-PID``): debris
    when no index writer is at work."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if ".tmp-" in p.name)


def remove_index(folder: Path) -> None:
    """Delete every index file (under the lock): what an archive without clips
    keeps of a damaged index."""
    with index_lock(folder):
        for path in folder.iterdir():
            if path.name.startswith(("pose", "descriptors-")):
                path.unlink(missing_ok=True)


def descriptor_indexes(folder: Path) -> dict[str, DescriptorIndex]:
    return {kind: DescriptorIndex.open(folder, kind, DESCRIPTOR_SIZE) for kind in DESCRIPTOR_KINDS}


def rebuild(folder: Path, catalogue, states_of: StatesOf, progress: Progress | None = None,
            factory: str | None = None, known: dict | None = None) -> None:
    """Build every index anew, under the lock. ``known``: pose states already
    computed (by an ingest's workers), id -> (name, fps, frames, states), so those
    clips are not read again."""
    with index_lock(folder):
        _rebuild(folder, catalogue, states_of, progress, factory, known)


def _rebuild(folder, catalogue, states_of, progress, factory, known=None) -> None:
    rows = catalogue.list_clips()
    known = known or {}
    states = {}
    for k, row in enumerate(rows):
        states[row.id] = (row, known[row.id][3] if row.id in known else states_of(row))
        if progress:
            progress(k + 1, len(rows), row.name)
    pose = _new_pose_index(folder, [s for _, s in states.values()], factory)
    pose.add_clips((clip_id, row.name, s, row.fps, row.frames)
                   for clip_id, (row, s) in states.items())
    descriptors = {kind: DescriptorIndex(folder, kind, DESCRIPTOR_SIZE) for kind in DESCRIPTOR_KINDS}
    with catalogue.session() as session:
        for kind, id_, vector in stored_descriptors(session):
            descriptors[kind].add([id_], vector[None])
    # the checksum of the rows indexed, not of the catalogue now: a clip an
    # ingest committed meanwhile makes the index stale, so that ingest adds it
    pose.checksum = checksum_of((row.id, row.payload_sha256) for row in rows)
    for d in descriptors.values():
        d.save()
    pose.save()


def _new_pose_index(folder, samples: list, factory: str | None) -> PoseIndex:
    from ..spectra.metrics import embed
    total = sum(s.shape[0] for s in samples)
    pose = PoseIndex(folder, factory or choose_factory(total), POSE_SLOTS, SLOT_TWINS)
    if not pose.trained:
        sample = np.concatenate(samples)
        pick = np.random.default_rng(0).choice(sample.shape[0], min(sample.shape[0], 100_000),
                                               replace=False)
        pose.train(embed(sample[pick], dtype=np.float32))
    return pose


def update(folder: Path, catalogue, states_of: StatesOf, added: dict[int, tuple],
           removed=()) -> None:
    """Add clips (id -> (name, fps, frames, pose states)) and drop others; build
    the index when there is none. Saves atomically; should it fail, the index is
    only stale, which ``status`` reports and ``rebuild`` mends."""
    with index_lock(folder):
        if not PoseIndex.exists(folder):
            _rebuild(folder, catalogue, states_of, None, None, known=added)
            return
        pose = PoseIndex.open(folder)
        now = catalogue.checksum()
        if pose.checksum == now:
            return  # another writer already brought it up to date
        descriptors = descriptor_indexes(folder)
        gone = set(removed) | set(added)
        with catalogue.session() as session:
            for clip_id in gone:
                pose.remove_clip(clip_id)
            descriptors["segments"].remove(_segments_of_gone(descriptors["segments"], session, gone))
            descriptors["clips"].remove(gone)
            pose.add_clips((clip_id, name, states, fps, frames)
                           for clip_id, (name, fps, frames, states) in added.items())
            for kind, id_, vector in stored_descriptors(session, added):
                descriptors[kind].add([id_], vector[None])
        pose.checksum = now
        for d in descriptors.values():
            d.save()
        pose.save()


def _segments_of_gone(index: DescriptorIndex, session, clip_ids) -> set:
    """Segment descriptor ids of clips, including those whose rows are gone."""
    if not clip_ids:
        return set()
    known = set(index.ids().tolist())
    return segment_ids(session, clip_ids) | (known - segment_ids(session))


def status(folder: Path, catalogue) -> dict:
    """Whether the pose index exists, agrees with the catalogue, and what it is."""
    now = catalogue.checksum()
    if not PoseIndex.exists(folder):
        return {"exists": False, "stale": True, "factory": None, "ntotal": 0, "clips": 0,
                "reason": "no index; run 'bmsdb index rebuild'"}
    # the metadata only: opening the index read its whole faiss file and states,
    # which a server's heap then kept (250 MB at 431,000 poses)
    meta, entries = PoseIndex.read_metadata(folder)
    factory, checksum = meta["factory"], str(meta.get("checksum", ""))
    ids = {r.id for r in catalogue.list_clips()}
    stale_reason = None
    if set(entries) != ids:
        stale_reason = f"the index holds {len(entries)} clips, the catalogue {len(ids)}"
    elif checksum != now:
        stale_reason = "clips changed since the index was built"
    return {"exists": True, "stale": stale_reason is not None, "reason": stale_reason,
            "factory": factory, "ntotal": sum(e.count for e in entries.values()), "clips": len(entries),
            "folder": os.fspath(folder)}


def open_pose_index(folder: Path, catalogue, mapped: bool = False) -> PoseIndex:
    """The pose index for queries; refused when stale, unless it only lacks clips
    committed since it was saved. ``mapped``: see :meth:`PoseIndex.open`."""
    state = status(folder, catalogue)
    if not state["exists"]:
        raise StoreError("the archive has no pose index yet; run 'bmsdb index rebuild'",
                         file=os.fspath(folder))
    pose = PoseIndex.open(folder, mapped=mapped)
    if state["stale"] and not _behind_by_additions(catalogue, pose):
        raise StoreError(f"the pose index is out of date ({state['reason']}); "
                         "run 'bmsdb index rebuild'", file=os.fspath(folder))
    return pose


def _behind_by_additions(catalogue, pose: PoseIndex) -> bool:
    """Whether every clip the index holds is in the catalogue with the payload it
    was indexed with, i.e. the index only lacks clips committed since: what an
    ingest at work leaves until its end. Such an index answers queries (without
    the newest clips) instead of refusing them for the whole ingest."""
    with catalogue.session() as session:
        now = payloads(session)
    if not set(pose.entries) <= set(now):
        return False
    return checksum_of((i, now[i]) for i in sorted(pose.entries)) == pose.checksum


def health(folder: Path, catalogue) -> dict:
    """:func:`status`, and also stale when the index files cannot be read or
    disagree (a save that died between renames) or the descriptor indexes miss or
    keep what the catalogue does not: a cache to rebuild, not an error. A newer
    format is still refused (FormatVersionError)."""
    try:
        state = status(folder, catalogue)
        if state["stale"]:
            return state
        PoseIndex.open(folder, mapped=True)   # the files whole and agreeing (mapped: cheap)
        with catalogue.session() as session:
            stored = {kind: set() for kind in DESCRIPTOR_KINDS}
            for kind, id_, _ in stored_descriptors(session):
                stored[kind].add(int(id_))
        indexes = descriptor_indexes(folder)
        for kind, ids in stored.items():
            if set(indexes[kind].ids().tolist()) != ids:
                return {**state, "stale": True,
                        "reason": f"the {kind} descriptor index disagrees with the catalogue"}
        return state
    except FormatVersionError:
        raise
    except StoreError as exc:
        return {"exists": True, "stale": True, "reason": f"the index is damaged ({exc.message})"}
