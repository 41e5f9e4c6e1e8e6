"""The pose index: one chordal embedding per analysis frame, in faiss.

Frames are indexed at about ``ANALYSIS_FPS`` (evenly spaced, first and last
included). The faiss id of a frame is ``clip_id << 24 | k``: the catalogue id of
its clip and the frame's analysis index k, so ids always agree with the
catalogue. Beside the faiss file the index keeps the frames' states (float32),
so hits can be verified with the exact paper metric without opening HDF5.

Inner product over the embedding is ``1 − D_chordal``, and the mirror image is a
fixed signed permutation of the embedding, so a reflected query costs what a
plain one costs. Exact mode searches everything (a flat index, or an IVF index
probed in every list); approximate mode probes ``nprobe`` lists.

Layout of the index folder (written under temporary names, then renamed):
``pose.faiss``, ``pose-states.npy`` (M, J, 4) float32, ``pose.json`` (format
name and version, factory string, joint names, clip table).
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError, StoreError
from ..versions import check_version, current
from ..poses import ANALYSIS_FPS, INDEX_JOINTS, INDEX_ROOT  # noqa: F401  (one time base)

FORMAT = "bmsdb-pose-index"
FORMAT_VERSION = current(FORMAT)
FRAME_BITS = 24
#: Up to this many frames the exact flat index is fast enough for any query.
FLAT_LIMIT = 200_000
DEFAULT_NPROBE = 24


def frame_id(clip_id: int, k) -> np.ndarray:
    """faiss id of analysis frame(s) k of a clip."""
    return (np.int64(clip_id) << FRAME_BITS) | np.asarray(k, dtype=np.int64)


def split_id(ids) -> tuple[np.ndarray, np.ndarray]:
    """(clip ids, analysis frame indices) of faiss ids."""
    ids = np.asarray(ids, dtype=np.int64)
    return ids >> FRAME_BITS, ids & ((1 << FRAME_BITS) - 1)


def choose_factory(n_vectors: int) -> str:
    """``Flat`` for small archives, ``IVF{nlist},Flat`` (nlist ≈ 4√n) for large."""
    if n_vectors <= FLAT_LIMIT:
        return "Flat"
    nlist = int(2 ** round(np.log2(4 * np.sqrt(n_vectors))))
    return f"IVF{nlist},Flat"


def write_index(index, path) -> None:
    """A faiss index to a file, written by Python: faiss's own writer reports a
    failed final flush (a full disk) only on stderr and leaves a truncated file,
    where this raises OSError."""
    import faiss
    data = faiss.serialize_index(index)
    with open(path, "wb") as fh:
        fh.write(memoryview(data))


@dataclass
class ClipEntry:
    """Where one clip's analysis frames sit in the index."""

    clip_id: int
    name: str
    fps: float
    frames: int
    offset: int          # first row in the states array
    count: int           # analysis frames


class PoseIndex:
    """faiss over pose embeddings of an archive's clips (see the module docstring)."""

    def __init__(self, folder, factory: str, joint_names: tuple[str, ...], twins: np.ndarray,
                 index=None, states: np.ndarray | None = None, entries=None,
                 checksum: str = ""):
        import faiss  # noqa: F401  (only here and below: the index package knows faiss)
        self.folder = Path(folder)
        self.factory = factory
        self.joint_names = tuple(joint_names)
        self.twins = np.asarray(twins, dtype=np.intp)
        self.dim = 10 * len(self.joint_names)
        self.index = index if index is not None else self._empty_index(factory)
        self.states = states if states is not None else np.zeros((0, len(joint_names), 4), np.float32)
        self.entries: dict[int, ClipEntry] = dict(entries or {})
        self.checksum = checksum
        self.nprobe = DEFAULT_NPROBE

    # ---- construction ------------------------------------------------------
    def _empty_index(self, factory: str):
        import faiss
        if factory == "Flat":
            return faiss.IndexIDMap2(faiss.IndexFlatIP(self.dim))
        index = faiss.index_factory(self.dim, factory, faiss.METRIC_INNER_PRODUCT)
        return index

    @property
    def trained(self) -> bool:
        return bool(self.index.is_trained)

    def train(self, sample: np.ndarray) -> None:
        """Train an IVF index on a sample of embeddings (needs ≥ 39 per list)."""
        if not self.trained:
            self.index.train(np.ascontiguousarray(sample, dtype=np.float32))

    def add_clip(self, clip_id: int, name: str, states: np.ndarray, fps: float, frames: int) -> int:
        """Add a clip's analysis-frame states (M, J, 4). Returns M."""
        return self.add_clips([(clip_id, name, states, fps, frames)])

    def add_clips(self, clips) -> int:
        """Add clips, (clip id, name, states (M, J, 4), fps, frames) each, in one
        faiss call and one copy of the states: clip by clip, the states array was
        copied whole for every clip (quadratic in an archive of thousands). The
        index ends as adding them one by one leaves it. Returns the frames added."""
        from ..spectra.metrics import embed
        clips = list(clips)
        for clip_id, name, states, _, _ in clips:
            if states.shape[1:] != (len(self.joint_names), 4):
                raise ParameterError(f"clip {name!r} states have shape {states.shape}; the "
                                     f"index holds {len(self.joint_names)} joints", clip=name)
            if not self.trained:
                raise StoreError("the pose index is not trained yet; rebuild it", clip=name)
        if len({c[0] for c in clips}) != len(clips):
            raise ParameterError("a clip is added twice to the pose index")
        for clip_id, *_ in clips:
            if clip_id in self.entries:
                self.remove_clip(clip_id)
        if not clips:
            return 0
        offset = self.states.shape[0]
        ids = []
        for clip_id, name, states, fps, frames in clips:
            m = states.shape[0]
            self.entries[clip_id] = ClipEntry(int(clip_id), name, float(fps), int(frames),
                                              offset, m)
            ids.append(frame_id(clip_id, np.arange(m)))
            offset += m
        added = np.concatenate([np.asarray(c[2], np.float32) for c in clips])
        self.index.add_with_ids(embed(added, dtype=np.float32), np.concatenate(ids))
        self.states = np.concatenate([self.states, added])
        self._read = self._columns = None
        return int(added.shape[0])


    def remove_clip(self, clip_id: int) -> int:
        """Remove a clip's frames; returns how many faiss removed."""
        import faiss
        entry = self.entries.pop(int(clip_id), None)
        lo = int(frame_id(clip_id, 0))
        removed = self.index.remove_ids(faiss.IDSelectorRange(lo, lo + (1 << FRAME_BITS)))
        if entry is not None:  # compact the states; ids do not move, offsets do
            keep = np.ones(self.states.shape[0], bool)
            keep[entry.offset:entry.offset + entry.count] = False
            self.states = self.states[keep]
            self._read = self._columns = None
            for e in self.entries.values():
                if e.offset > entry.offset:
                    e.offset -= entry.count
        return int(removed)

    # ---- reading ---------------------------------------------------------------
    @property
    def ntotal(self) -> int:
        return int(self.index.ntotal)

    def embeddings(self) -> np.ndarray:
        """Embeddings of every stored frame, (M, 10·J) float32, in states order
        (computed once and kept: exact scans read them all)."""
        from ..spectra.metrics import embed
        if getattr(self, "_embeddings", None) is None or self._embeddings.shape[0] != self.states.shape[0]:
            self._embeddings = embed(self.states, dtype=np.float32) if self.states.shape[0] else \
                np.zeros((0, self.dim), np.float32)
        return self._embeddings

    def read_as(self, footing: str, rows=None) -> np.ndarray:
        """The stored states (or those of ``rows``) as a phrase query with this
        footing compares them (:data:`bmsdb.poses.FOOTINGS`): ``heading`` as
        stored, ``local`` each segment in the frame of the part it hangs from,
        computed once for the whole index and kept (exact scans read it all), or
        for the given rows only. -> float32 (R, J, 4)."""
        from ..poses import POSE_SLOTS, read_footing
        if footing == "heading":
            return self.states if rows is None else self.states[rows]
        if self.joint_names != POSE_SLOTS:
            raise ParameterError(f"the {footing!r} footing reads the poses of bmsdb.poses; this "
                                 "index holds other joints (read it with footing 'heading')")
        kept = getattr(self, "_read", None)
        if kept is not None and (kept[0] != footing or kept[1].shape[0] != self.states.shape[0]):
            kept = None
        if rows is not None:  # the kept reading when there is one (a server's, once warm)
            if kept is not None:
                return kept[1][rows]
            return read_footing(np.asarray(self.states[rows], np.float32), footing)
        if kept is None:
            kept = self._read = (footing, read_footing(np.asarray(self.states, np.float32), footing))
        return kept[1]

    def columns_as(self, footing: str) -> np.ndarray:
        """The states read with a footing (:meth:`read_as`), laid out (J, 4, M)
        float32 for the paper kernel (each joint component contiguous over rows),
        computed once and kept beside the reading: an exact phrase search reads
        them all at every query."""
        kept = getattr(self, "_columns", None)
        if kept is None or kept[0] != footing or kept[1].shape[2] != self.states.shape[0]:
            read = np.asarray(self.read_as(footing), np.float32)
            kept = self._columns = (footing, np.ascontiguousarray(read.transpose(1, 2, 0)))
        return kept[1]

    def row_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For every row of the states array: its clip id, the row where its clip
        starts and the row where it ends."""
        kept = getattr(self, "_tables", None)
        if kept is not None and kept[0] == self._layout():
            return kept[1]
        clip_of = np.empty(self.states.shape[0], np.int64)
        start_of = np.empty(self.states.shape[0], np.int64)
        end_of = np.empty(self.states.shape[0], np.int64)
        for e in self.entries.values():
            clip_of[e.offset:e.offset + e.count] = e.clip_id
            start_of[e.offset:e.offset + e.count] = e.offset
            end_of[e.offset:e.offset + e.count] = e.offset + e.count
        self._tables = (self._layout(), (clip_of, start_of, end_of))
        return clip_of, start_of, end_of

    def _layout(self) -> tuple:
        """What the row tables depend on: the clip table (ids, offsets, counts)."""
        return (self.states.shape[0],) + tuple((e.clip_id, e.offset, e.count)
                                                for e in self.entries.values())

    def rows_of(self, ids) -> np.ndarray:
        """Rows in the states array of faiss ids (−1 where a clip is unknown)."""
        clips, frames = split_id(ids)
        offsets = np.array([self.entries[int(c)].offset if int(c) in self.entries else -1
                            for c in clips], dtype=np.int64)
        return np.where(offsets >= 0, offsets + frames, -1)

    def clip_states(self, clip_id: int) -> np.ndarray:
        e = self.entries[int(clip_id)]
        return self.states[e.offset:e.offset + e.count]

    def _set_probe(self, exact: bool) -> None:
        import faiss
        ivf = faiss.try_extract_index_ivf(self.index) if self.factory != "Flat" else None
        if ivf is not None:
            ivf.nprobe = ivf.nlist if exact else min(self.nprobe, ivf.nlist)

    def search(self, vectors: np.ndarray, k: int, exact: bool = False):
        """Top-k inner products: (scores (n, k), ids (n, k)); missing ids are −1."""
        self._set_probe(exact)
        k = max(1, min(k, max(1, self.ntotal)))
        return self.index.search(np.ascontiguousarray(vectors, dtype=np.float32), k)

    # ---- files -----------------------------------------------------------------
    def save(self) -> None:
        """Write the three files under temporary names, then rename each."""
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = f".tmp-{os.getpid()}"
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "factory": self.factory,
                "joints": list(self.joint_names), "twins": self.twins.tolist(),
                "analysis_fps": ANALYSIS_FPS, "root": INDEX_ROOT, "checksum": self.checksum,
                "ntotal": self.ntotal, "clips": [asdict(e) for e in self.entries.values()]}
        paths = {"pose.faiss": None, "pose-states.npy": None, "pose.json": None}
        try:
            write_index(self.index, self.folder / ("pose.faiss" + tmp))
            with open(self.folder / ("pose-states.npy" + tmp), "wb") as fh:
                np.save(fh, self.states)
            (self.folder / ("pose.json" + tmp)).write_text(json.dumps(meta))
            for name in paths:  # the json last: it names what the others hold
                os.replace(self.folder / (name + tmp), self.folder / name)
        except (OSError, RuntimeError) as exc:  # faiss reports a failed write as RuntimeError
            for name in paths:
                (self.folder / (name + tmp)).unlink(missing_ok=True)
            raise StoreError(f"cannot write the pose index: {getattr(exc, 'strerror', None) or exc}",
                             file=str(self.folder)) from None

    @classmethod
    def exists(cls, folder) -> bool:
        return (Path(folder) / "pose.json").exists()

    @staticmethod
    def read_metadata(folder) -> tuple[dict, dict[int, ClipEntry]]:
        """``pose.json`` checked for format and version, and its clip table: (the
        metadata, {clip id: ClipEntry}), without the faiss file or the states
        (what a status needs)."""
        meta_path = Path(folder) / "pose.json"
        try:
            meta = json.loads(meta_path.read_text())
        except FileNotFoundError:
            raise StoreError("no pose index; run 'bmsdb index rebuild'", file=str(folder)) from None
        except (OSError, ValueError) as exc:
            raise StoreError(f"unreadable pose index metadata: {exc}", file=str(meta_path)) from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise StoreError("not a bmsdb pose index", file=str(meta_path))
        check_version(FORMAT, meta.get("format_version"), str(meta_path))
        try:
            entries = {int(c["clip_id"]): ClipEntry(**c) for c in meta["clips"]}
            meta["factory"] = str(meta["factory"])   # every reader needs it
        except (KeyError, TypeError, ValueError) as exc:
            raise StoreError(f"unreadable pose index metadata: {exc!r}", file=str(meta_path)) from None
        return meta, entries

    @classmethod
    def open(cls, folder, mapped: bool = False) -> "PoseIndex":
        """``mapped``: for a reader that never writes it (the server): the states and
        an IVF index's lists are memory-mapped from their files, so only what
        queries touch is resident, and those pages are the page cache's to drop.
        (A writer replaces the files by renaming, so a mapping stays whole.)"""
        import faiss
        folder = Path(folder)
        meta_path = folder / "pose.json"
        meta, entries = cls.read_metadata(folder)
        try:
            ivf = mapped and meta.get("factory", "Flat") != "Flat"
            index = faiss.read_index(str(folder / "pose.faiss"), faiss.IO_FLAG_MMAP if ivf else 0)
            states = np.load(folder / "pose-states.npy", mmap_mode="r" if mapped else None)
        except (RuntimeError, OSError, ValueError) as exc:
            raise StoreError(f"unreadable pose index: {exc}", file=str(folder)) from None
        try:
            out = cls(folder, meta["factory"], tuple(meta["joints"]), np.array(meta["twins"]),
                      index, states, entries, meta.get("checksum", ""))
        except (KeyError, TypeError, ValueError) as exc:
            raise StoreError(f"unreadable pose index metadata: {exc!r}", file=str(meta_path)) from None
        # The three files are renamed one by one: a save that died in between
        # leaves them disagreeing (in size, or in the kind of faiss index).
        if out.ntotal != sum(e.count for e in entries.values()) or \
                states.shape[0] != out.ntotal or \
                type(index) is not type(out._empty_index(out.factory)):
            raise StoreError("the pose index files disagree with each other; rebuild it",
                             file=str(folder))
        return out
