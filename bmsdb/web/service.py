"""What the browser shows, made from the archive by library functions and kept in
memory: the service behind the JSON API. Nothing here knows HTTP.

Caching (all in memory, nothing is written to the archive — the server is read-only):

* per clip, a :class:`ClipView`: bone end positions (float32), the states Ψ and
  Ψ* of the paper's joints, the block means of Z and Z* once asked for, and PNGs
  of the square and triangle views per contrast setting. Views share one
  least-recently-used budget of bytes (:data:`DEFAULT_CACHE_BYTES`); an entry is
  keyed by the clip's content hash, so a clip removed and ingested anew is never
  served stale.
* cross-spectrum pictures of two clips, in a smaller budget of their own.
* motif analyses made here when the catalogue holds none for a clip
  (:func:`bmsdb.motifs.analyse_clip`), in a third.

A :meth:`BrowserService.warm` pass (the server runs it in a background thread at
start) fills the pictures and positions of every clip while the budget lasts,
then the missing motif analyses, one step at a time; a request from the page
waits at most for the step under way (:class:`ComputeGate`).
"""
from __future__ import annotations

import io
import json
import logging
import threading
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from PIL.PngImagePlugin import PngInfo

from ..errors import BmsdbError, NotFoundError, ParameterError
from ..kinematics import mirror_states
from ..motifs import MOTIFS, analyse_clip
from ..picture import MAX_SIDE, ContrastMap, block_for, render_spectra, states_picture
from ..retrieval import clip_motifs, motif_query, phrase_query
from ..spectra import block_mean_spectra, clip_states, equivalent_angle, frame_distances
from .cache import ByteBudgetLRU

log = logging.getLogger("bmsdb.web")

DEFAULT_CACHE_BYTES = 512 << 20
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


class ComputeGate:
    """One heavy computation at a time (numba's parallel kernels already use every
    core), and the page's requests before the warm pass: a background holder
    waits while any foreground request is waiting or running."""

    def __init__(self):
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._foreground = 0
        self._local = threading.local()

    def mark_background(self) -> None:
        self._local.background = True

    @contextmanager
    def hold(self):
        if getattr(self._local, "background", False):
            with self._background():
                yield
            return
        with self._cond:
            self._foreground += 1
        try:
            with self._lock:
                yield
        finally:
            with self._cond:
                self._foreground -= 1
                self._cond.notify_all()

    @contextmanager
    def _background(self):
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._foreground == 0)
            self._lock.acquire()
            if self._foreground == 0:
                break
            self._lock.release()  # a request came in between: let it go first
        try:
            yield
        finally:
            self._lock.release()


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
                 max_side: int = MAX_SIDE):
        self.archive = archive
        self.max_side = max_side
        self.views: ByteBudgetLRU[ClipView] = ByteBudgetLRU(cache_bytes, lambda v: v.nbytes)
        self.crosses: ByteBudgetLRU[Rendered] = ByteBudgetLRU(cache_bytes // 8, lambda p: p.nbytes)
        self.analyses: ByteBudgetLRU[dict] = ByteBudgetLRU(
            max(cache_bytes // 64, 1 << 20), lambda m: 200 * (len(m["motifs"]) + len(m["segments"])) + 500)
        self.gate = ComputeGate()
        # h5py and the archive's skeleton memo: one reader at a time
        self._archive_lock = threading.RLock()
        self._build_lock = threading.Lock()
        self.warm_state = {"state": "off", "done": 0, "total": 0}

    # ---- clips by name (the catalogue is the only way in) ------------------------
    def key(self, name: str) -> ClipKey:
        """The catalogue's clip of this name; NotFoundError if there is none. Names
        are looked up, never used as paths."""
        if not isinstance(name, str) or not name or len(name) > 256:
            raise NotFoundError(f"no clip named {name!r} in the archive")
        catalogue = self.archive.catalogue
        with catalogue.session() as s:
            row = catalogue.require_clip(s, name)
            return ClipKey(row.name, row.content_sha256, float(row.fps), int(row.frames))

    def view(self, name: str) -> ClipView:
        key = self.key(name)
        view = self.views.get(key)
        if view is None:
            with self._build_lock:
                view = self.views.get(key) or self.views.put(key, self._build_view(key))
        return view

    def _load(self, key: ClipKey):
        with self._archive_lock:
            return self.archive.load_clip(key.name)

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
                   where: list[tuple[str, str]] | None = None) -> dict:
        """Clips with metadata, duration and motif labels, filtered by motif,
        metadata (``where`` key=value pairs, all must hold) and a search text
        over names and metadata values (case-insensitive)."""
        if motif and motif not in MOTIFS:
            raise ParameterError(f"unknown motif {motif!r}; choose one of {', '.join(MOTIFS)}")
        with self._archive_lock:
            everything = self.archive.list_clips()
            rows = self.archive.list_clips(where) if where else everything
        labels = self._motif_labels(rows)
        needle = (q or "").strip().lower()
        clips = []
        for row in rows:
            found = labels[row["name"]]
            entry = {**_public(row), "motifs": found, "motifs_pending": found is None}
            if needle and not self._matches(row, needle):
                continue
            if motif and not any(m["motif"] == motif for m in found or ()):
                continue
            clips.append(entry)
        return {"clips": clips, "count": len(clips), "total": len(everything),
                "pending": sum(1 for r in rows if labels[r["name"]] is None),
                "motifs": list(MOTIFS), "metadata_keys": self._metadata_keys(everything)}

    @staticmethod
    def _matches(row: dict, needle: str) -> bool:
        texts = [row["name"], *(str(v) for v in (row.get("metadata") or {}).values())]
        return any(needle in t.lower() for t in texts)

    @staticmethod
    def _metadata_keys(rows: list[dict], limit: int = 60) -> dict:
        """For the page's filter: each metadata key with (up to ``limit``) values."""
        keys: dict[str, set] = {}
        for row in rows:
            for k, v in (row.get("metadata") or {}).items():
                keys.setdefault(k, set()).add(str(v))
        return {k: sorted(v)[:limit] for k, v in sorted(keys.items())}

    def _motif_labels(self, rows: list[dict]) -> dict[str, list | None]:
        """Motif summary per clip: from the catalogue, else from an analysis made
        here; None while neither exists (the warm pass will make it)."""
        stored: dict[str, list[dict]] = {}
        try:
            for motif in MOTIFS:
                for hit in motif_query(self.archive, motif):
                    stored.setdefault(hit["clip"], []).append(hit)
        except Exception as exc:  # a catalogue without motif tables: analyses only
            log.warning("motif labels from the catalogue failed: %s", exc)
        contents = {name: content for content, name in self.archive.catalogue.known_contents().items()}
        out = {}
        for row in rows:
            name = row["name"]
            if name in stored:
                out[name] = _summary(stored[name])
                continue
            key = ClipKey(name, contents.get(name, ""), float(row["fps"]), int(row["frames"]))
            cached = self.analyses.get(key)
            if cached is not None:
                out[name] = _summary(cached["motifs"])
            else:  # analysed at ingest with nothing found, or not analysed yet
                out[name] = [] if self._has_stored_segments(name) else None
        return out

    def _has_stored_segments(self, name: str) -> bool:
        try:
            return bool(clip_motifs(self.archive, name)["segments"])
        except Exception:
            return False

    # ---- one clip --------------------------------------------------------------------
    def describe(self, name: str) -> dict:
        """The catalogue's record of a clip, its skeleton for drawing, and how
        its pictures are decimated."""
        view = self.view(name)
        with self._archive_lock:
            info = _public(self.archive.describe(name))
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
            with self._archive_lock:
                stored = read_stored_spectra(self.archive.clip_path(view.name))
            if stored is not None:
                view.means, view.block = stored.coarse_spectra(), stored.block
        if view.means is None:
            with self.gate.hold():
                view.means = block_mean_spectra(view.states, None, twins=view.twins,
                                                block=view.block, metric=METRIC,
                                                weights=view.weights, dtype=np.float32)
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
            clip = self._load(key)
            with self.gate.hold():
                cached = self.analyses.get(key) or analyse_clip(clip).to_dict()
            cached = self.analyses.put(key, {**cached, "source": "analysis"})
        return cached

    # ---- queries ---------------------------------------------------------------------
    def phrase(self, name: str, start: int, end: int, *, reflected: bool = False,
               reversed: bool = False, tempo=(1.0, 1.0), top: int = 10) -> dict:
        """Repeats of frames [start, end) of a clip across the archive."""
        key = self.key(name)  # a name the catalogue knows: never a path to read
        if not 0 <= start < end <= key.frames:
            raise ParameterError(f"phrase frames [{start}, {end}) are outside the clip's "
                                 f"0..{key.frames}", clip=name)
        if not 1 <= top <= 100:
            raise ParameterError(f"top must be between 1 and 100, got {top}")
        with self.gate.hold(), self._archive_lock:
            hits = phrase_query(self.archive, key.name, start, end, reflected=reflected,
                                reversed=reversed, tempo=tempo, top=top)
        fps = {}
        rows = []
        for hit in hits:
            row = hit.to_dict()
            rate = fps.get(row["clip"]) or fps.setdefault(row["clip"], self.key(row["clip"]).fps)
            row.update({"start_s": round(row["start"] / rate, 3), "end_s": round(row["end"] / rate, 3)})
            rows.append(row)
        return {"query": {"clip": key.name, "start": start, "end": end,
                          "start_s": round(start / key.fps, 3), "end_s": round(end / key.fps, 3),
                          "reflected": reflected, "reversed": reversed,
                          "tempo": list(tempo), "top": top},
                "hits": rows}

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
            with self.gate.hold():
                picture = states_picture(
                    va.states, vb.states, twins=va.twins, fps=va.fps, vs_fps=vb.fps,
                    view="square", metric=METRIC, weights=va.weights,
                    theta_max=contrast.theta_max, max_side=self.max_side,
                    title=f"{a} vs {b}: Z_AB red, Z*_AB cyan; {METRIC} metric, {JOINTS} joints",
                    info={"clip": a, "vs": b, "metric": METRIC, "joints": JOINTS, "root": ROOT})
            png = encode_png(picture)
            found = self.crosses.put(cache_key, Rendered(png, _picture_metadata(picture, png)))
        return found

    # ---- the warm pass and state -------------------------------------------------------
    def warm(self, stop: threading.Event | None = None) -> None:
        """Fill the caches: pictures of every clip while the budget lasts, then
        the motif analyses the catalogue lacks. Yields to the page's requests."""
        stop = stop or threading.Event()
        self.gate.mark_background()
        with self._archive_lock:
            names = [row["name"] for row in self.archive.list_clips()]
        self.warm_state = {"state": "running", "done": 0, "total": 2 * len(names)}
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
                "cache": {"clips": len(self.views), "bytes": self.views.nbytes,
                          "max_bytes": self.views.max_bytes, "crosses": len(self.crosses),
                          "analyses": len(self.analyses)}}
