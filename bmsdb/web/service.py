"""What the browser shows, made from the archive by library functions and kept in
memory: the service behind the JSON API. Nothing here knows HTTP.

Nothing is computed at start-up: the archive page is pages of the catalogue
(SQL does the filtering, counting and paging), and a clip's pictures, poses and
motif analysis are made when first asked for, then cached (all in memory,
nothing is written to the archive — the server is read-only):

* per clip, a :class:`ClipView`: bone end positions (float32), the states Ψ and
  Ψ* of the paper's joints, the block means of Z and Z* once asked for, and PNGs
  of the square and triangle views per contrast setting. Views share one
  least-recently-used budget of bytes (:data:`DEFAULT_CACHE_BYTES`); an entry is
  keyed by the clip's content hash, so a clip removed and ingested anew is never
  served stale.
* cross-spectrum pictures of two clips, in a smaller budget of their own.
* motif analyses made here when the catalogue holds none for a clip
  (:func:`bmsdb.motifs.analyse_clip`), in a third.
* the pose index, opened once and kept while the index files and the catalogue
  stay as they were (it is read-only between ingests): :class:`PoseIndexHolder`.

Heavy work (phrase queries, spectra, cross-spectra, analyses) runs on a few
threads of a :class:`HeavyPool` (numpy, faiss and the numba kernels release the
GIL, so queries run side by side); past its queue limit, or when a job waits
longer than its timeout, a request is refused with :class:`ServerBusy` (the app
answers 503 with Retry-After) instead of piling up. Light requests (hovers,
poses, pages) never wait for heavy ones.

An optional :meth:`BrowserService.warm` pass (``serve --warm``) fills the
pictures of every clip while the budget lasts, then the missing motif analyses.
"""
from __future__ import annotations

import io
import json
import logging
import os
import threading
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field

import numpy as np
from PIL.PngImagePlugin import PngInfo

from ..archive import _clip_dict as clip_record
from ..discovery import family as stored_family
from ..discovery import family_list, last_run
from ..errors import BmsdbError, NotFoundError, ParameterError
from ..kinematics import mirror_states
from ..motifs import MOTIF_TABLE, MOTIFS, analyse_clip
from ..poses import direction_states
from ..picture import MAX_SIDE, ContrastMap, block_for, render_spectra, states_picture
from ..recurrence import RELATION_TABLE
from ..query import DEFAULT_FOOTING
from ..retrieval import clip_motifs, phrase_query
from ..spectra import block_mean_spectra, clip_states, equivalent_angle, frame_distances
from ..store.symmetry_rows import stored_symmetry
from .cache import ByteBudgetLRU

log = logging.getLogger("bmsdb.web")

#: Pictures and poses kept in memory; with the pose index of ~450,000 frames
#: (~300 MB) the server stays near 500 MB resident.
DEFAULT_CACHE_BYTES = 128 << 20
#: How long a clip's catalogue facts are trusted before they are asked again.
FACTS_TTL_S = 1.0
#: Rows of the archive page per request unless asked otherwise.
DEFAULT_PAGE = 100
#: Heavy jobs waiting beyond those running before requests are refused (503).
DEFAULT_QUEUE_LIMIT = 32
#: Seconds a heavy job may wait and run before its request is answered 503.
DEFAULT_TIMEOUT_S = 20.0
#: Seconds a refused client is told to wait.
RETRY_AFTER_S = 1
#: Contrast settings (θ_max) whose pictures one clip keeps.
PICTURE_VARIANTS = 6
#: Poses in one JSON answer; the page itself takes float32 bytes.
MAX_JSON_POSES = 20_000
#: The warm pass stops filling pictures at this share of the budget.
WARM_SHARE = 0.8
VIEWS = ("triangle", "square")
#: The spectra the browser draws: the paper's joints, metric and root mode.
JOINTS, ROOT, METRIC = "paper", "heading-free", "paper"


@dataclass(frozen=True)
class ClipKey:
    """A clip as the catalogue names it now: the content hash tells versions apart."""

    name: str
    content: str
    fps: float
    frames: int


@dataclass(frozen=True)
class Rendered:
    """An encoded picture and what it shows (box, block, frames, contrast...)."""

    png: bytes
    metadata: dict

    @property
    def nbytes(self) -> int:
        return len(self.png) + 4096


@dataclass
class ClipView:
    """Everything the clip page needs of one clip, computed once."""

    key: ClipKey
    bones: tuple[str, ...]
    parents: np.ndarray          # (B,) index of each bone's parent, −1 for the root
    bone_twins: np.ndarray       # (B,) each bone's left/right twin (itself on the midline)
    positions: np.ndarray        # (N, B, 3) float32 bone ends, metres, Y up
    joints: tuple[str, ...]
    twins: np.ndarray            # (J,) mirror permutation of the joints
    weights: np.ndarray          # (J,) normalised
    states: np.ndarray           # (N, J, 4) Ψ
    mirrored: np.ndarray         # (N, J, 4) Ψ*
    block: int                   # frames per pixel of the pictures
    means: tuple | None = None   # block means (Z, Z*), float32
    pictures: OrderedDict = field(default_factory=OrderedDict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def name(self) -> str:
        return self.key.name

    @property
    def frames(self) -> int:
        return self.positions.shape[0]

    @property
    def fps(self) -> float:
        return self.key.fps

    @property
    def nbytes(self) -> int:
        arrays = [self.positions, self.states, self.mirrored] + list(self.means or ())
        return sum(a.nbytes for a in arrays) + sum(p.nbytes for p in self.pictures.values())


class ServerBusy(BmsdbError):
    """Too much heavy work waiting, or a job that waited and ran past its timeout:
    ask again in ``retry_after`` seconds (the app answers 503 with Retry-After)."""

    def __init__(self, message: str, retry_after: int = RETRY_AFTER_S):
        self.retry_after = retry_after
        super().__init__(message)


class HeavyPool:
    """Heavy computations on ``workers`` threads, at most ``queue_limit`` more
    waiting; ``run`` waits at most ``timeout`` seconds for the answer. A job past
    the timeout is cancelled when it has not started (one running finishes, its
    answer dropped); either refusal is :class:`ServerBusy`."""

    def __init__(self, workers: int | None = None, queue_limit: int = DEFAULT_QUEUE_LIMIT,
                 timeout: float = DEFAULT_TIMEOUT_S):
        self.workers = workers or max(1, min(4, os.cpu_count() or 1))
        self.queue_limit = queue_limit
        self.timeout = timeout
        self._executor = ThreadPoolExecutor(self.workers, thread_name_prefix="bmsdb-heavy")
        self._slots = threading.BoundedSemaphore(self.workers + queue_limit)
        self._lock = threading.Lock()
        self.stats = {"done": 0, "refused": 0, "timed_out": 0, "in_flight": 0}

    def run(self, fn, *args, **kwargs):
        if not self._slots.acquire(blocking=False):
            self._count("refused")
            raise ServerBusy(f"the server is busy ({self.workers} heavy jobs running, "
                             f"{self.queue_limit} waiting); try again shortly")
        self._count("in_flight")
        try:
            future = self._executor.submit(fn, *args, **kwargs)
        except BaseException:
            self._release()
            raise
        future.add_done_callback(lambda _: self._release())
        try:
            result = future.result(timeout=self.timeout)
        except FutureTimeout:
            future.cancel()
            self._count("timed_out")
            raise ServerBusy(f"the request took longer than {self.timeout:g} s; the server is "
                             "busy, try again shortly") from None
        self._count("done")
        return result

    def _release(self) -> None:
        self._count("in_flight", -1)
        self._slots.release()

    def _count(self, what: str, by: int = 1) -> None:
        with self._lock:
            self.stats[what] += by

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)


class PoseIndexHolder:
    """The archive's pose index, opened once and kept: it is read-only between
    ingests. Opened anew when its files change (an ingest or rebuild saved it) or
    the catalogue's clips change (so a stale index is refused as on the command
    line); the embeddings an exact scan reads are computed once per opening."""

    def __init__(self, archive):
        self.archive = archive
        self._lock = threading.Lock()
        self._index = None
        self._stamp = None
        self.openings = 0

    def _current_stamp(self):
        try:
            st = (self.archive.index_folder / "pose.json").stat()
            files = (st.st_mtime_ns, st.st_size, st.st_ino)
        except OSError:
            files = None
        # clips come and go with new ids (never reused), and a clip's payload never
        # changes under its id: (count, highest id) tells what the whole checksum
        # told, without reading every row on every query
        return files, self.archive.catalogue.stamp()

    def get(self):
        stamp = self._current_stamp()
        with self._lock:
            if self._index is None or stamp != self._stamp:
                self._index = None
                # mapped: the server only reads it (StoreError when missing or stale)
                index = self.archive.open_pose_index(mapped=True)
                if index.factory == "Flat":
                    index.embeddings()   # what every exact scan reads: once, here
                    index.read_as(DEFAULT_FOOTING)   # and what phrase queries compare
                self._index, self._stamp = index, stamp
                self.openings += 1
            return self._index


class OncePerKey:
    """Locks by key, so a value is built once however many ask for it at once,
    and builds of different keys run side by side."""

    def __init__(self):
        self._lock = threading.Lock()
        self._locks: dict = {}

    def lock(self, key) -> threading.Lock:
        with self._lock:
            if len(self._locks) > 4096:
                self._locks = {k: v for k, v in self._locks.items() if v.locked()}
            return self._locks.setdefault(key, threading.Lock())


#: The smallest BVH hierarchy (a clip file keeps its rig's as text), for
#: :func:`_prepare_clip_readers`.
TINY_BVH = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition "
            "Zposition Zrotation Xrotation Yrotation\n  End Site\n  {\n    OFFSET 0 1 0\n  }\n}\n")


def _prepare_clip_readers() -> None:
    """The clip page's readers, loaded on tiny inputs and no file: h5py and the
    clip file's module, a rig's parser, the stored spectra's decoder (compiled)
    and the PNG encoder. Loading them at the first clip visit was ~100 ms of it."""
    from PIL import Image

    from ..io.formats import format_named
    from ..store import hdf5, planar  # noqa: F401  (hdf5: h5py and the clip file's reader)
    format_named("bvh").skeleton_from_text(TINY_BVH, "prepare")
    planar.decode_symmetric(planar.encode_symmetric(np.eye(3, dtype=np.uint16)))
    Image.new("RGB", (2, 2)).save(io.BytesIO(), format="PNG", compress_level=1)


def encode_png(picture) -> bytes:
    """The picture as PNG with its metadata as text (key ``bmsdb``), quickly:
    zlib level 1 is ~5× faster than the default and ~2% larger here."""
    info = PngInfo()
    info.add_text("bmsdb", json.dumps(picture.metadata, sort_keys=True))
    info.add_text("Description", picture.metadata.get("contrast_text", ""))
    info.add_text("Software", "bmsdb")
    buf = io.BytesIO()
    picture.image.save(buf, format="PNG", pnginfo=info, compress_level=1)
    return buf.getvalue()


def _picture_metadata(picture, png: bytes) -> dict:
    meta = {k: v for k, v in picture.metadata.items() if k != "joint_names"}
    meta.update({"width": picture.image.width, "height": picture.image.height,
                 "png_bytes": len(png)})
    return meta


def _check_frame(value: int, frames: int, what: str, clip: str) -> int:
    if not 0 <= value < frames:
        raise ParameterError(f"{what} = {value} is outside the clip's frames 0..{frames - 1}",
                             clip=clip)
    return value


def _public(row: dict) -> dict:
    """A catalogue row without the server's own file paths."""
    return {k: v for k, v in row.items() if k not in ("source", "h5_path")}


def _summary_of(stored: list[tuple[str, int, float]]) -> list[dict]:
    """Motif labels of a clip from the catalogue's (motif, count, best score)."""
    found = {m: {"motif": m, "count": n, "best_score": round(best, 4)} for m, n, best in stored}
    return [found[m] for m in MOTIFS if m in found]


def _summary(motifs: list[dict]) -> list[dict]:
    """Motif labels of a clip: each motif once, with its count and best score."""
    out: dict[str, dict] = {}
    for m in motifs:
        entry = out.setdefault(m["motif"], {"motif": m["motif"], "count": 0, "best_score": 0.0})
        entry["count"] += 1
        entry["best_score"] = max(entry["best_score"], float(m["score"]))
    return [out[m] for m in MOTIFS if m in out]


class BrowserService:
    """Clip listings, pictures, poses, distances, motifs and queries for the page.
    Thread-safe: the web server calls it from many threads."""

    def __init__(self, archive, *, cache_bytes: int = DEFAULT_CACHE_BYTES,
                 max_side: int = MAX_SIDE, pool: HeavyPool | None = None):
        self.archive = archive
        self.max_side = max_side
        self.views: ByteBudgetLRU[ClipView] = ByteBudgetLRU(cache_bytes, lambda v: v.nbytes)
        self.crosses: ByteBudgetLRU[Rendered] = ByteBudgetLRU(cache_bytes // 8, lambda p: p.nbytes)
        self.analyses: ByteBudgetLRU[dict] = ByteBudgetLRU(
            max(cache_bytes // 64, 1 << 20), lambda m: 200 * (len(m["motifs"]) + len(m["segments"])) + 500)
        self.directions: ByteBudgetLRU[np.ndarray] = ByteBudgetLRU(cache_bytes // 8, lambda a: a.nbytes)
        self.pool = pool or HeavyPool()
        self.pose_index = PoseIndexHolder(archive)
        self._building = OncePerKey()
        self._metadata_keys: tuple | None = None   # (catalogue stamp, keys)
        self._facts: dict[str, tuple[ClipKey, float]] = {}   # name -> (key, when asked)
        self.warm_state = {"state": "off", "done": 0, "total": 0, "prepared": False}

    def close(self) -> None:
        self.pool.close()

    # ---- clips by name (the catalogue is the only way in) ------------------------
    def key(self, name: str) -> ClipKey:
        """The catalogue's clip of this name; NotFoundError if there is none. Names
        are looked up, never used as paths. An answer is kept for ``FACTS_TTL_S``:
        every request asks, and under load each catalogue round trip waited its
        turn for the GIL (half the server's samples were in SQL); a clip removed
        meanwhile is then refused by its file's lookup instead."""
        if not isinstance(name, str) or not name or len(name) > 256:
            raise NotFoundError(f"no clip named {name!r} in the archive")
        now = time.monotonic()
        known = self._facts.get(name)
        if known is not None and now - known[1] < FACTS_TTL_S:
            return known[0]
        row = self.archive.catalogue.clip_facts(name)
        key = ClipKey(row.name, row.content_sha256, float(row.fps), int(row.frames))
        if len(self._facts) > 10_000:
            self._facts.clear()
        self._facts[name] = (key, now)
        return key

    def view(self, name: str) -> ClipView:
        key = self.key(name)
        view = self.views.get(key)
        if view is None:
            with self._building.lock(("view", key)):
                view = self.views.get(key) or self.views.put(key, self._build_view(key))
        return view

    def _load(self, key: ClipKey):
        return self.archive.load_clip(key.name)   # h5py serialises its own calls

    def _build_view(self, key: ClipKey) -> ClipView:
        clip = self._load(key)
        s = clip_states(clip, joints=JOINTS, root=ROOT)
        sk = clip.skeleton
        return ClipView(key=key, bones=tuple(sk.names), parents=np.asarray(sk.parents),
                        bone_twins=np.asarray(sk.twin_index),
                        positions=np.ascontiguousarray(clip.positions, dtype=np.float32),
                        joints=tuple(s.names), twins=s.twins, weights=s.weights,
                        states=s.a, mirrored=mirror_states(s.a, s.twins),
                        block=block_for(clip.frames, self.max_side))

    # ---- the archive page -----------------------------------------------------------
    def list_clips(self, *, motif: str | None = None, q: str | None = None,
                   where: list[tuple[str, str]] | None = None, limit: int = DEFAULT_PAGE,
                   offset: int = 0, after: str | None = None) -> dict:
        """One page of clips with metadata, duration and motif labels, filtered by
        motif (a stored label), metadata (``where`` key=value pairs, all must
        hold) and a search text over names and metadata values (any case): the
        catalogue filters, counts and pages (``limit``/``offset``, or ``after``
        the last name of the page before); nothing here reads a clip file."""
        if motif and motif not in MOTIFS:
            raise ParameterError(f"unknown motif {motif!r}; choose one of {', '.join(MOTIFS)}")
        catalogue = self.archive.catalogue
        page = catalogue.page_clips(where, text=(q or "").strip() or None, motif=motif or None,
                                    limit=limit, offset=offset, after=after)
        labels = self._motif_labels(page.rows)
        clips = [{**_public(clip_record(row)), "motifs": labels[row.id],
                  "motifs_pending": labels[row.id] is None and self.warm_state["state"] == "running"}
                 for row in page.rows]
        return {"clips": clips, "count": page.count, "total": page.total,
                "offset": offset, "limit": limit,
                "next_offset": offset + len(clips) if offset + len(clips) < page.count else None,
                "unanalysed": sum(1 for c in clips if c["motifs"] is None),
                "pending": sum(1 for c in clips if c["motifs_pending"]),
                "motifs": list(MOTIFS), "metadata_keys": self.metadata_keys()}

    def metadata_keys(self) -> dict:
        """For the page's filter: each metadata key with its values (the
        catalogue's, kept until a clip comes or goes)."""
        catalogue = self.archive.catalogue
        stamp = catalogue.stamp()
        cached = self._metadata_keys
        if cached is None or cached[0] != stamp:
            cached = self._metadata_keys = (stamp, catalogue.metadata_values())
        return cached[1]

    def _motif_labels(self, rows) -> dict[int, list | None]:
        """Motif summary per clip of a page: the catalogue's, else an analysis made
        here; None while neither exists (the clip page makes one when opened)."""
        catalogue = self.archive.catalogue
        ids = [row.id for row in rows]
        stored = catalogue.motif_summaries(ids)
        segmented = catalogue.segmented(ids)
        out = {}
        for row in rows:
            if row.id in stored:
                out[row.id] = _summary_of(stored[row.id])
                continue
            key = ClipKey(row.name, row.content_sha256, float(row.fps), int(row.frames))
            cached = self.analyses.get(key)
            if cached is not None:
                out[row.id] = _summary(cached["motifs"])
            else:  # analysed at ingest with nothing found, or not analysed yet
                out[row.id] = [] if row.id in segmented else None
        return out

    # ---- one clip --------------------------------------------------------------------
    def describe(self, name: str) -> dict:
        """The catalogue's record of a clip, its skeleton for drawing, and how
        its pictures are decimated."""
        view = self.view(name)
        info = _public(self.archive.describe(name))
        with self.archive.catalogue.session() as s:  # a gait's symmetry figures, or None
            info["symmetry"] = stored_symmetry(s, [name]).get(name)
        info["families"] = self.clip_families(name)   # None: no discovery run yet
        info.update({
            "skeleton_bones": list(view.bones), "parents": view.parents.tolist(),
            "bone_twins": view.bone_twins.tolist(), "joints": list(view.joints),
            "block": view.block, "views": list(VIEWS),
            "units": "metres; Y up, +Z forward, +X the subject's left (CMU)"})
        return info

    def spectrum(self, name: str, view_kind: str = "triangle",
                 theta_max: float | None = None) -> Rendered:
        """The bilateral spectrum picture of a clip (paper metric and joints,
        heading-free root), block means shared by both views."""
        if view_kind not in VIEWS:
            raise ParameterError(f"unknown view {view_kind!r}; choose one of {', '.join(VIEWS)}")
        contrast = ContrastMap(METRIC, 30.0 if theta_max is None else theta_max)
        view = self.view(name)
        variant = (view_kind, contrast.theta_max)
        with view.lock:
            found = view.pictures.get(variant)
            if found is None:
                found = self._render(view, view_kind, contrast)
                view.pictures[variant] = found
                while len(view.pictures) > 2 * PICTURE_VARIANTS:
                    view.pictures.popitem(last=False)
            else:
                view.pictures.move_to_end(variant)
        self.views.touch()
        return found

    def _render(self, view: ClipView, view_kind: str, contrast: ContrastMap) -> Rendered:
        if view.means is None:   # the clip file's stored coarse level, when it has one
            from ..store.hdf5 import read_stored_spectra
            with self._building.lock(("spectra", view.name)):  # h5py serialises its own calls
                stored = read_stored_spectra(self.archive.clip_path(view.name))
            if stored is not None:
                view.means, view.block = stored.coarse_spectra(), stored.block
        if view.means is None:
            view.means = self.pool.run(block_mean_spectra, view.states, None, twins=view.twins,
                                       block=view.block, metric=METRIC, weights=view.weights,
                                       dtype=np.float32)
        z, zs = view.means
        title = (f"{view.name}: Z red, Z* cyan; {METRIC} metric, {JOINTS} joints "
                 f"({len(view.joints)}), root {ROOT}")
        picture = render_spectra(z, zs, view=view_kind, fps=view.fps, block=view.block,
                                 frames=(view.frames, view.frames), contrast=contrast,
                                 title=title, info={"clip": view.name, "vs": None,
                                                    "metric": METRIC, "joints": JOINTS,
                                                    "root": ROOT})
        png = encode_png(picture)
        return Rendered(png, _picture_metadata(picture, png))

    def poses(self, name: str, start: int | None = None, end: int | None = None,
              step: int = 1, max_poses: int | None = None) -> tuple[ClipView, np.ndarray, range]:
        """Bone end positions of frames range(start, end, step): (view, (n, B, 3), frames).
        ``max_poses``: widen the step until at most that many poses come back."""
        view = self.view(name)
        start = 0 if start is None else start
        end = view.frames if end is None else end
        if not 0 <= start < end <= view.frames:
            raise ParameterError(f"frames [{start}, {end}) are outside the clip's 0..{view.frames}",
                                 clip=name)
        if step < 1:
            raise ParameterError(f"step must be at least 1, got {step}", clip=name)
        if max_poses is not None:
            if max_poses < 1:
                raise ParameterError(f"max must be at least 1, got {max_poses}", clip=name)
            step = max(step, -(-(end - start) // max_poses))
        frames = range(start, end, step)
        return view, view.positions[start:end:step], frames

    def distance(self, name: str, i: int, j: int, vs: str | None = None) -> dict:
        """Z_ij and Z*_ij of frames i (of the clip) and j (of ``vs``, default the
        clip itself), with their equivalent angles: one row of each spectrum."""
        a = self.view(name)
        b = a if vs is None or vs == name else self.view(vs)
        _check_frame(i, a.frames, "i", name)
        _check_frame(j, b.frames, "j", b.name)
        if a.joints != b.joints:
            raise ParameterError(f"clips {name!r} and {b.name!r} have different joint sets")
        qi = a.states[i:i + 1]
        d = float(frame_distances(qi, b.states[j:j + 1], metric=METRIC, weights=a.weights)[0])
        ds = float(frame_distances(qi, b.mirrored[j:j + 1], metric=METRIC, weights=a.weights)[0])
        return {"clip": name, "vs": b.name, "i": i, "j": j,
                "t_i": round(i / a.fps, 4), "t_j": round(j / b.fps, 4),
                "z": 1.0 - d, "z_star": 1.0 - ds,
                "theta_deg": round(float(equivalent_angle(d, METRIC)), 3),
                "theta_star_deg": round(float(equivalent_angle(ds, METRIC)), 3),
                "metric": METRIC}

    def motifs(self, name: str) -> dict:
        """Segments and motifs of a clip: the catalogue's, else an analysis made
        here (kept in memory); ``source`` says which."""
        key = self.key(name)
        try:
            stored = clip_motifs(self.archive, name)
        except NotFoundError:
            raise
        except Exception as exc:  # an older catalogue: analyse instead
            log.warning("stored motifs of %s unreadable: %s", name, exc)
            stored = None
        if stored and stored["segments"]:
            return {**stored, "source": "catalogue"}
        cached = self.analyses.get(key)
        if cached is None:
            with self._building.lock(("analysis", key)):
                cached = self.analyses.get(key)
                if cached is None:
                    found = self.pool.run(lambda: analyse_clip(self._load(key)).to_dict())
                    cached = self.analyses.put(key, {**found, "source": "analysis"})
        return cached

    @staticmethod
    def motif_table() -> dict:
        """The motif vocabulary the page draws with: name, colour, help, descriptor slots."""
        return {"motifs": [{"name": k.name, "colour": k.colour, "help": k.help,
                            "descriptor_slots": list(k.descriptor_slots)} for k in MOTIF_TABLE]}

    # ---- families (found by ``bmsdb discover``, read from the catalogue) ----------------
    @staticmethod
    def relation_table() -> dict:
        """The relations of a family member to its first member, as the page names,
        explains and draws them (one table in the library: bmsdb.recurrence)."""
        return {"relations": [{"code": r.code, "name": r.name, "mirrored": r.mirrored,
                               "reversed": r.reversed, "help": r.help} for r in RELATION_TABLE]}

    def families(self, *, min_members: int = 2, relation: str | None = None,
                 clip: str | None = None) -> dict:
        """The stored families, biggest first, filtered as ``bmsdb families ls``
        filters them, with the run that found them (None: discovery never ran)."""
        if min_members < 1:
            raise ParameterError(f"min_members must be at least 1, got {min_members}")
        if clip is not None:
            clip = self.key(clip).name   # an unknown clip is a 404, not an empty list
        found = family_list(self.archive, min_members, relation, clip)
        return {"families": found, "count": len(found), "run": last_run(self.archive),
                "filters": {"min_members": min_members, "relation": relation, "clip": clip}}

    def family(self, family_id: int) -> dict:
        """One stored family with all its members; NotFoundError for an unknown id."""
        if not 0 < family_id < 2 ** 63:   # what the catalogue's ids can be
            raise NotFoundError(f"no family {family_id}")
        try:
            return stored_family(self.archive, family_id)
        except ParameterError as exc:
            raise NotFoundError(str(exc)) from None

    def clip_families(self, name: str) -> list[dict] | None:
        """The families a clip has members in, each with the clip's own members
        (``here``); None when discovery has never run on the archive."""
        name = self.key(name).name
        if last_run(self.archive) is None:
            return None
        out = []
        for fam in family_list(self.archive, 1, None, name):
            here = [{**m, "index": k} for k, m in enumerate(fam["members"]) if m["clip"] == name]
            out.append({"id": fam["id"], "size": fam["size"], "length_s": fam["length_s"],
                        "relations": fam["relations"], "first": fam["members"][0], "here": here})
        return out

    # ---- queries ---------------------------------------------------------------------
    def phrase(self, name: str, start: int, end: int, *, reflected: bool = False,
               reversed: bool = False, tempo=(0.8, 1.25), top: int = 10) -> dict:
        """Repeats of frames [start, end) of a clip across the archive."""
        key = self.key(name)  # a name the catalogue knows: never a path to read
        if not 0 <= start < end <= key.frames:
            raise ParameterError(f"phrase frames [{start}, {end}) are outside the clip's "
                                 f"0..{key.frames}", clip=name)
        if not 1 <= top <= 100:
            raise ParameterError(f"top must be between 1 and 100, got {top}")
        index = self.pose_index.get()
        hits = self.pool.run(lambda: phrase_query(
            self.archive, key.name, start, end, reflected=reflected, reversed=reversed,
            tempo=tempo, top=top, index=index, states=(self._directions(key), key.fps)))
        rows = []
        for hit in hits:
            row = {**hit.to_dict(), "confidence": round(hit.confidence, 4)}
            rate = index.entries[hit.clip_id].fps   # the index's record: no lookup per hit
            row.update({"start_s": round(row["start"] / rate, 3), "end_s": round(row["end"] / rate, 3)})
            rows.append(row)
        return {"query": {"clip": key.name, "start": start, "end": end,
                          "start_s": round(start / key.fps, 3), "end_s": round(end / key.fps, 3),
                          "reflected": reflected, "reversed": reversed,
                          "tempo": list(tempo), "top": top},
                "hits": rows}

    def _directions(self, key: ClipKey) -> np.ndarray:
        """The clip's pose-index footing (:func:`bmsdb.poses.direction_states`), kept."""
        found = self.directions.get(key)
        if found is None:
            with self._building.lock(("directions", key)):
                found = self.directions.get(key)   # (an array: no truth value)
                if found is None:
                    found = self.directions.put(key, direction_states(self._load(key)))
        return found

    def cross(self, a: str, b: str, theta_max: float | None = None) -> Rendered:
        """The cross-spectrum picture of clip a (rows) against clip b (columns):
        Z_AB red, Z*_AB (a against the mirror of b) cyan; square view."""
        contrast = ContrastMap(METRIC, 30.0 if theta_max is None else theta_max)
        va, vb = self.view(a), self.view(b)
        if va.joints != vb.joints:
            raise ParameterError(f"clips {a!r} and {b!r} have different joint sets")
        cache_key = (va.key, vb.key, contrast.theta_max)
        found = self.crosses.get(cache_key)
        if found is None:
            picture = self.pool.run(
                states_picture,
                va.states, vb.states, twins=va.twins, fps=va.fps, vs_fps=vb.fps,
                view="square", metric=METRIC, weights=va.weights,
                theta_max=contrast.theta_max, max_side=self.max_side,
                title=f"{a} vs {b}: Z_AB red, Z*_AB cyan; {METRIC} metric, {JOINTS} joints",
                info={"clip": a, "vs": b, "metric": METRIC, "joints": JOINTS, "root": ROOT})
            png = encode_png(picture)
            found = self.crosses.put(cache_key, Rendered(png, _picture_metadata(picture, png)))
        return found

    # ---- getting ready: code, not data ---------------------------------------------------
    def prepare(self) -> None:
        """What the server does in the background at start: load the compiled
        kernels (numba's cache) on a few synthetic frames and open the pose index,
        so the first requests do not pay for them. Reads no clip file."""
        self.warm_state = {**self.warm_state, "prepared": False}
        rng = np.random.default_rng(0)
        q = rng.normal(size=(48, 15, 4))
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        twins = np.arange(15)
        block_mean_spectra(q, None, twins=twins, block=4, metric=METRIC, dtype=np.float32)
        block_mean_spectra(q, q[:20], twins=twins, block=4, metric=METRIC, dtype=np.float32)
        frame_distances(q[:1], q[1:2], metric=METRIC)
        _prepare_clip_readers()
        try:
            self.pose_index.get()
        except BmsdbError as exc:   # no index yet: queries will say so
            log.warning("pose index: %s", exc)
        self.warm_state["prepared"] = True

    # ---- the warm pass (opt-in) and state ------------------------------------------------
    def warm(self, stop: threading.Event | None = None) -> None:
        """Fill the caches: pictures of every clip while the budget lasts, then
        the motif analyses the catalogue lacks (``serve --warm``; reads every
        clip, so off by default)."""
        stop = stop or threading.Event()
        names = [row["name"] for row in self.archive.list_clips()]
        self.warm_state = {**self.warm_state, "state": "running", "done": 0, "total": 2 * len(names)}
        for name in names:
            if stop.is_set():
                return
            if self.views.nbytes < WARM_SHARE * self.views.max_bytes:
                self._warm_one(lambda: [self.spectrum(name, v) for v in VIEWS], name)
            self.warm_state["done"] += 1
        for name in names:
            if stop.is_set():
                return
            self._warm_one(lambda: self.motifs(name), name)
            self.warm_state["done"] += 1
        self.warm_state["state"] = "done"

    @staticmethod
    def _warm_one(job, name: str) -> None:
        try:
            job()
        except BmsdbError as exc:  # a damaged clip: the page will say so when asked
            log.warning("warming %s: %s", name, exc)

    def status(self) -> dict:
        return {"clips": self.archive.catalogue.count_clips(), "warm": dict(self.warm_state),
                "heavy": {"workers": self.pool.workers, "queue_limit": self.pool.queue_limit,
                          "timeout_s": self.pool.timeout, **self.pool.stats},
                "pose_index_openings": self.pose_index.openings,
                "cache": {"clips": len(self.views), "bytes": self.views.nbytes,
                          "max_bytes": self.views.max_bytes, "crosses": len(self.crosses),
                          "analyses": len(self.analyses)}}
