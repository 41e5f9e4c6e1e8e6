"""Live analysis of a performance as it happens (the paper's §5.2): a stream of
frames -> states -> the rolling bilateral spectrum -> motif events, and, with an
archive, the phrase just danced matched against the archive's pose index.

Pieces, each usable alone:

* :class:`LiveSession` takes takes and frames (:meth:`~LiveSession.start_take`,
  :meth:`~LiveSession.push`, :meth:`~LiveSession.end_take`) and calls
  ``on_event(dict)`` with JSON-ready events (:data:`EVENT_KINDS`). Frames are
  decimated to about ``analysis_fps`` (every k-th frame, k = round(fps/30)).
* :class:`FrameQueue` sits between a reader (socket, stdin, replay) and the
  session: when the analysis falls behind by more than ``max_backlog_s`` the
  oldest analysis frames are dropped and a ``dropped`` event says how many.
* :func:`run_stream` (BVH lines or bytes through a queue into a session),
  :func:`replay` (a clip at its real rate or ``speed``× faster),
  :func:`listen_tcp` (BVH over TCP, one take per connection or header, the
  listener waiting for the next connection).

Events (seconds of the take's stream time; intervals end-exclusive):
``{"t", "event": "begin"|"update"|"end", "take", "motif", "interval", "partner",
"period", "score"}``; ``{"t", "event": "match", "take", "interval", "clip",
"at", "reflected", "score", "distance_deg"}``; ``{"t", "event": "error", "line",
"message"}``; ``{"t", "event": "dropped", "frames"}``; ``{"t", "event": "take",
"take", "state": "begin"|"end", ...}``. The library never prints.
"""
from __future__ import annotations

import math
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError
from .io.bvh_stream import BvhStreamParser, FrameLine, StreamError, TakeEnd, TakeStart, paced
from .kinematics import (channel_layout, forward_kinematics, local_quaternions,
                         mirror_permutation, root_translation, state_frames, states)
from .live_spectra import LiveMotifs, RollingSpectrum, degrees
from .motifs import MotifParams
from .rotations import (canonical_sign, matrix_to_quaternion, quaternion_conjugate,
                        quaternion_multiply, remove_heading)

EVENT_KINDS = ("begin", "end", "update", "match", "error", "dropped", "take")
DEFAULT_WINDOW_S = 60.0
DEFAULT_PHRASE_S = 2.0


@dataclass
class LiveOptions:
    """How a session analyses: rates and lengths in seconds."""

    analysis_fps: float = 30.0
    window_s: float = DEFAULT_WINDOW_S
    joints: str = "paper"
    root: str = "heading-free"
    params: MotifParams = field(default_factory=MotifParams)
    phrase_s: float = DEFAULT_PHRASE_S      # the sliding phrase matched against the archive
    match_every_s: float = 0.5
    max_deg: float | None = None            # the angle bound of a match (None: the query's)
    settle_s: float = 1.0                   # BVH: frames that decide the up axis and rig
    unit: str | None = None                 # BVH read options
    up: str | None = None
    rig: object = None
    frame_callback_every: int = 1           # on_frame every k-th analysis frame

    def __post_init__(self):
        for name in ("analysis_fps", "window_s", "phrase_s", "match_every_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"live option {name} must be positive, got {value!r}")


class StateConverter:
    """:func:`bmsdb.kinematics.states` for one frame at a time, with what depends
    only on the skeleton (the state frames, the root role's chain of joints)
    worked out once per take: the same states (up to the sign of each
    quaternion, which no metric sees), at a fraction of the cost per frame."""

    def __init__(self, skeleton, joints="paper", root: str = "heading-free"):
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (1, len(skeleton.names), 1))
        _, self.names = states(skeleton, identity, joints, root)   # validates, names the set
        self.root = root
        self.idx = np.array([skeleton.index[n] for n in self.names], dtype=np.intp)
        root_joint = skeleton.roles.get("root", skeleton.names[0])
        self.r = self.names.index(root_joint) if root_joint in self.names else None
        self.chain = None
        if self.r is not None and skeleton.index[root_joint] != 0:
            k, chain = skeleton.index[root_joint], []
            while k >= 0:                   # the root role's world rotation: W = L_0·…·L_k
                chain.append(k)
                k = int(skeleton.parents[k])
            self.chain = chain[::-1]
        frames = state_frames(skeleton)
        self.left = self.right = None
        if frames is not None:
            a = matrix_to_quaternion(frames)
            self.left = np.array([(1.0, 0.0, 0.0, 0.0) if i == self.r else
                                  quaternion_conjugate(a[skeleton.parents[k]])
                                  for i, k in enumerate(self.idx)])
            self.right = a[self.idx]

    def __call__(self, local_q: np.ndarray) -> np.ndarray:
        """(N, J, 4) local rotations -> (N, K, 4) states."""
        q = local_q[:, self.idx]
        if self.chain is not None:
            world = local_q[:, self.chain[0]]
            for k in self.chain[1:]:
                world = quaternion_multiply(world, local_q[:, k])
            q[:, self.r] = world
        if self.left is not None:
            q = canonical_sign(quaternion_multiply(quaternion_multiply(self.left[None], q),
                                                   self.right[None]))
        if self.root == "heading-free" and self.r is not None:
            q[:, self.r] = canonical_sign(remove_heading(q[:, self.r]))
        return q


class _Take:
    """One take in analysis: skeleton, decimation, the rolling spectrum and detectors."""

    def __init__(self, number, skeleton, fps, name, options: LiveOptions, layout, angle_unit):
        self.number, self.skeleton, self.fps, self.name = number, skeleton, float(fps), name
        self.layout, self.angle_unit = layout, angle_unit
        self.step = max(1, int(round(self.fps / options.analysis_fps)))
        self.rate = self.fps / self.step
        self.window = max(2, int(round(options.window_s * self.rate)))
        self.to_states = StateConverter(skeleton, options.joints, options.root)
        names = self.names = self.to_states.names
        self.twins = mirror_permutation(skeleton, names)
        self.spectrum = RollingSpectrum(self.twins, self.window, keep_matrix=False)
        self.motifs = LiveMotifs(self.rate, self.window, options.params)
        # the source frame of each analysis frame still in reach of an event (frames
        # the queue dropped leave gaps: the spectrum has none, the stream time has)
        self.source = np.zeros(self.motifs.ring, np.int64)
        self.frames = 0                   # source frames seen
        self.analysed = 0                 # analysis frames in the spectrum
        self.phrase_len = max(4, int(round(options.phrase_s * self.rate)))
        self.recent = deque(maxlen=self.phrase_len)   # (analysis frame, source values)
        self.last_match = -10 ** 9

    def source_frame(self, g: int) -> int:
        return int(self.source[g % self.source.size])

    def seconds(self, g: int) -> float:
        """Stream time of analysis frame g."""
        return round(self.source_frame(g) / self.fps, 4)

    def duration(self, frames: float) -> float:
        return round(float(frames) * self.step / self.fps, 4)

    def interval(self, a: int, b: int) -> list[float]:
        """Analysis frames [a, b) -> seconds [start, end), as offline maps them:
        source frames [source(a), source(b − 1) + 1)."""
        return [self.seconds(a), round((self.source_frame(b - 1) + 1) / self.fps, 4)]


_WARM = threading.Event()


def warm_kernels() -> None:
    """Load the compiled kernels a frame needs (seconds on a cold start), once per
    process, before any frame is waiting: a source thread's frames would otherwise
    pile up behind the first one and be dropped."""
    if _WARM.is_set():
        return
    from .skeleton import Skeleton
    tiny = Skeleton(name="warm", names=("root", "bone"), parents=np.array([-1, 0]),
                    offsets=np.zeros((2, 3)), channels=(("tx", "ty", "tz", "rz", "ry", "rx"),
                                                        ("rz", "ry", "rx")),
                    rotation_orders=("zyx", "zyx"), end_sites=np.zeros((2, 3)),
                    metres_per_unit=1.0)
    local_quaternions(tiny, np.zeros((1, 9)), channel_layout(tiny))
    RollingSpectrum(np.arange(2), 2).push(np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))
    _WARM.set()


class LiveSession:
    """Stream -> states -> rolling spectrum -> events (module docstring).

    ``on_event(dict)`` receives every event; ``on_frame(dict)`` (optional, for
    pages) each analysis frame's rows in degrees and joint positions;
    ``archive``: an open :class:`~bmsdb.archive.Archive` whose pose index the
    sliding phrase is matched against."""

    def __init__(self, on_event, *, options: LiveOptions | None = None, archive=None,
                 on_frame=None):
        warm_kernels()
        self.on_event = on_event
        self.on_frame = on_frame
        self.options = options or LiveOptions()
        self.take: _Take | None = None
        self.takes = 0
        self.index = archive.open_pose_index() if archive is not None else None
        self._pending_bvh: tuple | None = None      # (document, fps, name, [values])

    # ---- takes ---------------------------------------------------------------------
    def start_take(self, skeleton, fps: float, name: str | None = None, *, layout=None,
                   angle_unit: str = "deg") -> None:
        """A new take on ``skeleton`` at ``fps`` (the open one ends first)."""
        if self.take is not None or self._pending_bvh is not None:
            self.end_take("new take")
        self.takes += 1
        layout = layout if layout is not None else channel_layout(skeleton)
        take = _Take(self.takes, skeleton, fps, name or f"take {self.takes}", self.options,
                     layout, angle_unit)
        self.take = take
        self._emit({"t": 0.0, "event": "take", "take": take.number, "state": "begin",
                    "name": take.name, "fps": take.fps, "analysis_fps": round(take.rate, 6),
                    "window_s": round(take.window / take.rate, 3), "joints": list(take.names)})
        if self.on_frame is not None:
            self.on_frame({"kind": "take", "take": take.number, "name": take.name,
                           "fps": take.fps, "rate": take.rate, "window": take.window,
                           "parents": skeleton.parents.tolist(),
                           "bones": list(skeleton.names)})

    def start_bvh_take(self, document, fps: float, name: str | None = None) -> None:
        """A take whose skeleton comes from a streamed BVH header: its first
        ``settle_s`` of frames decide the up axis and the rig's ties (as reading
        the file does), then the frames are analysed from the first."""
        if self.take is not None or self._pending_bvh is not None:
            self.end_take("new take")
        self._pending_bvh = (document, float(fps), name, [])

    def _settle(self) -> None:
        from .io.bvh_model import motion_of_document, skeleton_of_document
        document, fps, name, rows = self._pending_bvh
        self._pending_bvh = None
        values = np.array([r for r, _ in rows]).reshape(len(rows), document.channel_count)
        doc = type(document)(joints=document.joints, frame_time=document.frame_time,
                             values=values, hierarchy_text=document.hierarchy_text)
        o = self.options
        plain, _ = skeleton_of_document(doc, name or "stream", unit=o.unit, up="y", rig=o.rig)
        skeleton, _ = skeleton_of_document(doc, name or "stream", unit=o.unit, up=o.up,
                                           rig=o.rig, motion=motion_of_document(doc, plain))
        self.start_take(skeleton, fps, name)
        for row, index in rows:
            self.push(row, index)

    def end_take(self, reason: str = "end", frames: int | None = None) -> None:
        """The take is over (``frames``: how many the source sent, when it knows):
        open motifs end, a ``take`` end event."""
        if self._pending_bvh is not None:
            if not self._pending_bvh[3]:
                self._pending_bvh = None
                return
            self._settle()
        take = self.take
        if take is None:
            return
        if frames is not None:
            take.frames = max(take.frames, int(frames))
        t = take.seconds(max(0, take.analysed - 1)) if take.analysed else 0.0
        for e in take.motifs.finish():
            self._emit(self._motif_event(take, e, t))
        self._emit({"t": round(take.frames / take.fps, 4), "event": "take", "take": take.number,
                    "state": "end", "reason": reason, "frames": take.frames,
                    "analysed": take.analysed})
        self.take = None

    # ---- frames ----------------------------------------------------------------------
    def push(self, values, index: int | None = None) -> None:
        """One source frame's channel values (C,) of the open take; ``index`` its
        0-based frame in the take (default: the next). Frames between analysis
        frames may be left out (a reader that decimates, a queue that dropped)."""
        values = np.asarray(values, dtype=np.float64)
        if self._pending_bvh is not None:
            document, fps, _, rows = self._pending_bvh
            rows.append((values, index))
            if len(rows) >= max(1, int(round(self.options.settle_s * fps / self._step(fps)))):
                self._settle()
            return
        take = self.take
        if take is None:
            raise ParameterError("a frame without a take: start_take first")
        k = take.frames if index is None else int(index)
        take.frames = max(take.frames, k + 1)
        if k % take.step == 0:
            self.analyse(values, source_frame=k)

    def _step(self, fps: float) -> int:
        return max(1, int(round(fps / self.options.analysis_fps)))

    def analyse(self, values: np.ndarray, source_frame: int | None = None) -> None:
        """One analysis frame: a row of Z and Z*, the detectors, a phrase match."""
        take = self.take
        lq = local_quaternions(take.skeleton, values[None], take.layout, take.angle_unit)
        q = take.to_states(lq)
        z, zs = take.spectrum.push(q[0])
        z_deg, zs_deg = degrees(z), degrees(zs)
        g = take.analysed
        take.analysed += 1
        take.source[g % take.source.size] = (g * take.step if source_frame is None
                                             else source_frame)
        t = take.seconds(g)
        for e in take.motifs.step(z_deg, zs_deg):
            self._emit(self._motif_event(take, e, t))
        take.recent.append(values)
        if self.index is not None:
            self._match(take, g, t)
        if self.on_frame is not None and g % self.options.frame_callback_every == 0:
            positions = forward_kinematics(take.skeleton, lq,
                                           root_translation(take.skeleton, values[None],
                                                            take.layout))[0]
            self.on_frame({"kind": "frame", "take": take.number, "frame": g, "t": t,
                           "z_deg": z_deg, "zs_deg": zs_deg, "positions": positions})

    def _motif_event(self, take: _Take, event, t: float) -> dict:
        e = event.finding
        out = {"t": t, "event": event.kind, "take": take.number, "motif": e.motif,
               "interval": take.interval(e.start, e.end),
               "partner": None if e.partner_start is None else take.interval(e.partner_start,
                                                                           e.partner_end),
               "period": None if e.period is None else take.duration(e.period),
               "score": e.score}
        out.update(e.extra)
        return out

    # ---- the archive -----------------------------------------------------------------------
    def _match(self, take: _Take, g: int, t: float) -> None:
        every = max(1, int(round(self.options.match_every_s * take.rate)))
        if len(take.recent) < take.phrase_len or g - take.last_match < every:
            return
        take.last_match = g
        for hit in self.phrase_matches(take):
            entry = self.index.entries.get(hit.clip_id)
            fps = entry.fps if entry is not None else take.fps
            self._emit({"t": t, "event": "match", "take": take.number,
                        "interval": [take.seconds(g - take.phrase_len + 1), t],
                        "clip": hit.clip, "at": [round(hit.start / fps, 4), round(hit.end / fps, 4)],
                        "reflected": hit.reflected, "score": round(hit.score, 6),
                        "distance_deg": hit.to_dict()["distance_deg"]})

    def phrase_matches(self, take: _Take) -> list:
        """The best plain and the best mirrored match of the last ``phrase_s`` in the
        archive, each only when within the angle bound."""
        from .clip import Clip
        from .motion import Motion
        from .poses import direction_states
        from .query import DEFAULT_MAX_DEG, make_phrase, search_phrase

        values = np.array(take.recent)
        motion = Motion(values=values, layout=take.layout, angle_unit=take.angle_unit)
        clip = Clip("live phrase", take.skeleton, motion, take.rate)
        poses = direction_states(clip)
        hits = []
        for reflected in (False, True):
            phrase = make_phrase(poses, take.rate, 0, len(values), self.index.twins,
                                 reflected=reflected, top=1,
                                 max_deg=self.options.max_deg or DEFAULT_MAX_DEG)
            hits += search_phrase(phrase, self.index, exact=self.index.factory == "Flat")[:1]
        return hits

    # ---- events -------------------------------------------------------------------------
    def _now(self) -> float:
        take = self.take
        return 0.0 if take is None or not take.analysed else take.seconds(take.analysed - 1)

    def error(self, line: int | None, message: str) -> None:
        t = self._now()
        self._emit({"t": t, "event": "error", "line": line, "message": message})

    def dropped(self, count: int) -> None:
        t = self._now()
        self._emit({"t": t, "event": "dropped", "frames": int(count),
                    "message": f"the analysis fell behind: {count} analysis frames dropped"})

    def _emit(self, event: dict) -> None:
        self.on_event(event)


# ---- between a reader and the session --------------------------------------------------------
class FrameQueue:
    """Items from a reader thread to the analysis, bounded: beyond ``max_frames``
    waiting frames the oldest frame is dropped (takes, ends and errors never are)
    and counted. ``put`` never blocks; ``get`` waits."""

    def __init__(self, max_frames: int | None):
        self.max_frames = None if max_frames is None else max(1, int(max_frames))
        self._items: deque = deque()
        self._frames = 0
        self._dropped = 0
        self._closed = False
        self._cv = threading.Condition()

    def put(self, item) -> None:
        with self._cv:
            self._items.append(item)
            if isinstance(item, (FrameLine, _Row)):
                self._frames += 1
                if self.max_frames is not None and self._frames > self.max_frames:
                    self._drop_oldest_frame()
            self._cv.notify()

    def _drop_oldest_frame(self) -> None:
        for k, old in enumerate(self._items):
            if isinstance(old, (FrameLine, _Row)):
                del self._items[k]
                self._frames -= 1
                self._dropped += 1
                return

    def empty(self) -> bool:
        with self._cv:
            return not self._items

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()

    def get(self, timeout: float | None = None):
        """(item, frames dropped since the last get) — item None once closed and empty."""
        with self._cv:
            while not self._items and not self._closed:
                if not self._cv.wait(timeout):
                    return None, 0
            dropped, self._dropped = self._dropped, 0
            if not self._items:
                return None, dropped
            item = self._items.popleft()
            if isinstance(item, (FrameLine, _Row)):
                self._frames -= 1
            return item, dropped


@dataclass(frozen=True)
class _ClipTake:
    """A take whose skeleton is known (a replayed file)."""

    skeleton: object
    fps: float
    name: str
    layout: tuple
    angle_unit: str


@dataclass(frozen=True)
class _Row:
    index: int
    values: np.ndarray


def dispatch(session: LiveSession, item, dropped: int = 0) -> None:
    """One queue item into the session (``dropped``: frames the queue let go
    before it, reported once it is in)."""
    if isinstance(item, (FrameLine, _Row)):
        if session.take is not None or session._pending_bvh is not None:
            session.push(item.values, item.index)
    elif isinstance(item, TakeStart):
        session.start_bvh_take(item.document, item.fps, f"take {item.take}")
    elif isinstance(item, _ClipTake):
        session.start_take(item.skeleton, item.fps, item.name, layout=item.layout,
                           angle_unit=item.angle_unit)
    elif isinstance(item, TakeEnd):
        session.end_take(item.reason, item.frames)
    elif isinstance(item, StreamError):
        session.error(item.line, item.message)
    if dropped:
        session.dropped(dropped)


class _Decimator:
    """Drops, in the reader thread, the frames the analysis never looks at, so
    the queue's bound counts analysis frames only."""

    def __init__(self, analysis_fps: float):
        self.analysis_fps = analysis_fps
        self.step = 1

    def keep(self, item) -> bool:
        if isinstance(item, (TakeStart, _ClipTake)):
            self.step = max(1, int(round(item.fps / self.analysis_fps)))
        elif isinstance(item, (FrameLine, _Row)):
            return item.index % self.step == 0
        return True


def run_items(items, session: LiveSession, *, max_backlog_s: float = 1.0,
              stop: threading.Event | None = None) -> None:
    """Items (from :class:`~bmsdb.io.bvh_stream.BvhStreamParser`, or a replay) read
    in a thread and analysed in this one, through a :class:`FrameQueue` holding at
    most ``max_backlog_s`` of analysis frames. Returns when the items end (or
    ``stop`` is set); the open take ends."""
    o = session.options
    bounded = max_backlog_s is not None and math.isfinite(max_backlog_s)
    queue = FrameQueue(int(round(max_backlog_s * o.analysis_fps)) if bounded else None)
    decimator = _Decimator(o.analysis_fps)
    failure: list[BaseException] = []

    def read():
        try:
            for item in items:
                if stop is not None and stop.is_set():
                    break
                if decimator.keep(item):
                    queue.put(item)
        except BaseException as exc:  # noqa: BLE001 - raised again in the analysis thread
            failure.append(exc)
        finally:
            queue.close()

    reader = threading.Thread(target=read, name="bmsdb-live-read", daemon=True)
    reader.start()
    while True:
        item, dropped = queue.get(timeout=0.2)
        if item is None and not dropped:
            if not reader.is_alive() and queue.empty():
                break
            if stop is not None and stop.is_set():
                break
            continue
        dispatch(session, item, dropped)
    reader.join(timeout=1.0)
    session.end_take("end")
    if failure:
        raise failure[0]


# ---- sources ------------------------------------------------------------------------------
def clip_items(clip, speed: float = 1.0, *, clock=time.monotonic, sleep=time.sleep):
    """A clip as a take's items, paced at its frame rate × ``speed`` (inf: at once)."""
    yield _ClipTake(clip.skeleton, clip.fps, clip.name, clip.motion.layout,
                    clip.motion.angle_unit)
    for k, row in paced(clip.motion.values, clip.fps, speed, clock=clock, sleep=sleep):
        yield _Row(k, row)
    yield TakeEnd(0, clip.frames, "end")


def replay(clip, session: LiveSession, speed: float = 1.0, *, max_backlog_s: float = 1.0,
           stop: threading.Event | None = None) -> None:
    """Play a clip (any format, see :func:`bmsdb.read_clip`) into a session."""
    run_items(clip_items(clip, speed), session, max_backlog_s=max_backlog_s, stop=stop)


def text_items(lines, source: str = "<stdin>", fps: float | None = None):
    """Text lines (stdin, a file) as stream items."""
    parser = BvhStreamParser(source, fps)
    for text in lines:
        yield from parser.feed_line(text)
    yield from parser.close()


def socket_items(conn: socket.socket, source: str, fps: float | None = None,
                 stop: threading.Event | None = None):
    """Bytes from a connection as stream items, until it closes (or ``stop``)."""
    parser = BvhStreamParser(source, fps)
    conn.settimeout(0.2)
    while stop is None or not stop.is_set():
        try:
            chunk = conn.recv(1 << 16)
        except socket.timeout:
            continue
        except OSError:
            break
        if not chunk:
            break
        yield from parser.feed(chunk)
    yield from parser.close()


def parse_listen_address(text: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` (or HOST:PORT) -> (host, port)."""
    rest = text[len("tcp://"):] if text.startswith("tcp://") else text
    host, sep, port = rest.rpartition(":")
    if "://" in rest or not sep or not port.isdigit() or not host or int(port) > 65535:
        raise ParameterError(f"listen address {text!r}: give tcp://HOST:PORT, "
                             "e.g. tcp://127.0.0.1:7001")
    return host.strip("[]"), int(port)


def listen_tcp(address: str, session_factory, *, fps: float | None = None,
               max_backlog_s: float = 1.0, stop: threading.Event | None = None,
               on_listening=None, connections: int | None = None) -> None:
    """Accept BVH streams on ``tcp://HOST:PORT``, one connection at a time; each
    connection is analysed by ``session_factory()`` (or one shared session), a
    disconnect ends its take and the listener waits for the next.
    ``on_listening((host, port))`` is called once bound (port 0 picks a free one);
    ``connections`` stops after that many (None: until ``stop``)."""
    host, port = parse_listen_address(address)
    stop = stop or threading.Event()
    with socket.create_server((host, port), reuse_port=False) as server:
        server.settimeout(0.2)
        if on_listening is not None:
            on_listening(server.getsockname()[:2])
        served = 0
        while not stop.is_set() and (connections is None or served < connections):
            try:
                conn, peer = server.accept()
            except socket.timeout:
                continue
            served += 1
            with conn:
                session = session_factory()
                run_items(socket_items(conn, f"tcp://{peer[0]}:{peer[1]}", fps, stop), session,
                          max_backlog_s=max_backlog_s, stop=stop)


__all__ = ["LiveSession", "LiveOptions", "FrameQueue", "EVENT_KINDS", "run_items",
           "replay", "clip_items", "text_items", "socket_items", "listen_tcp",
           "parse_listen_address"]
