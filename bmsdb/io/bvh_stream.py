"""BVH as motion-capture tools stream it: a HIERARCHY header, then one frame
line at a time (Axis Studio and other BVH broadcasters), read incrementally.

:class:`BvhStreamParser` takes the stream line by line (or in byte chunks, cut
anywhere) and gives items in order:

* :class:`TakeStart` — a header was read (with bmsdb's own header parser,
  :mod:`bmsdb.io.bvh`) and the first frame line fits it. ``Frames:`` may be 0
  or missing (an open-ended take); ``Frame Time:`` is needed unless the parser
  was given a frame rate.
* :class:`FrameLine` — one frame's values, (C,) float64, in file units and degrees.
* :class:`StreamError` — a line that cannot be read; the stream goes on. A
  header that does not parse, or whose channel count the first frame line does
  not match, refuses the take: the lines up to the next HIERARCHY are skipped.
* :class:`TakeEnd` — a new HIERARCHY, the promised ``Frames:`` count reached,
  or the end of the stream (:meth:`BvhStreamParser.close`).

Line numbers are the stream's (1-based, counting every line since the parser
was made). :func:`paced` plays any frame array at its real rate, or faster.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import BvhError, ParameterError
from .bvh import _FRAME_TIME, BvhDocument, _Header, _number, known_frame_rate

#: A header longer than this is not a header (a runaway or hostile stream).
MAX_HEADER_LINES = 20_000
#: A line longer than this (bytes) is dropped with an error.
MAX_LINE_BYTES = 1 << 20


@dataclass(frozen=True)
class TakeStart:
    take: int                 # 1, 2, ... in the stream
    document: BvhDocument     # the header's joints and frame time, no frames
    fps: float                # 1 / frame time (snapped to a known rate), or the parser's fps
    frames: int               # what 'Frames:' promised (0: open-ended)
    line: int                 # the line of its HIERARCHY


@dataclass(frozen=True)
class FrameLine:
    take: int
    index: int                # 0-based frame of the take
    values: np.ndarray        # (C,) float64
    line: int


@dataclass(frozen=True)
class StreamError:
    line: int
    message: str
    take: int | None = None

    def to_dict(self) -> dict:
        return {"line": self.line, "message": self.message, "take": self.take}


@dataclass(frozen=True)
class TakeEnd:
    take: int
    frames: int               # frame lines read
    reason: str               # "header" (a new one), "frames" (as promised), "end"


class BvhStreamParser:
    """Incremental reader of a BVH stream (module docstring). ``source`` names the
    stream in messages; ``fps`` stands in for a missing ``Frame Time:``."""

    def __init__(self, source: str = "<stream>", fps: float | None = None):
        self.source = source
        self.fps = fps
        self.line = 0
        self.take = 0
        self._state = "idle"       # idle | junk | header | pending | frames | refused
        self._header: list[str] = []
        self._header_line = 0
        self._pending: tuple | None = None
        self._frames = 0
        self._partial = b""

    # ---- input -------------------------------------------------------------------
    def feed(self, chunk: bytes) -> list:
        """Bytes as they arrive (cut anywhere) -> items of the complete lines."""
        out = []
        data = self._partial + chunk
        lines = data.split(b"\n")
        self._partial = lines.pop()
        if len(self._partial) > MAX_LINE_BYTES:
            self.line += 1
            out.append(StreamError(self.line, f"a line of over {MAX_LINE_BYTES} bytes: dropped",
                                   self._current_take()))
            self._partial = b""
        for raw in lines:
            out += self.feed_raw_line(raw)
        return out

    def feed_raw_line(self, raw: bytes) -> list:
        """One line as bytes (without its newline)."""
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            self.line += 1
            return [StreamError(self.line, f"byte 0x{raw[exc.start]:02x} is not UTF-8 text",
                                self._current_take())]
        return self.feed_line(text)

    def feed_line(self, text: str) -> list:
        """One line of text (a trailing newline or carriage return is ignored)."""
        self.line += 1
        tokens = text.split()
        if not tokens:
            return []
        if tokens[0] == "HIERARCHY":
            out = self._end("header") if self._state in ("frames",) else []
            if self._state in ("header", "pending"):
                out.append(StreamError(self._header_line, "a header without frames (a new "
                                       "HIERARCHY came first): dropped"))
            self._state, self._header, self._header_line = "header", [text], self.line
            return out
        if self._state == "idle":
            self._state = "junk"
            return [StreamError(self.line, f"expected HIERARCHY, got {text.strip()[:40]!r}: "
                                "skipping to the next HIERARCHY")]
        if self._state in ("junk", "refused"):
            return []
        if self._state == "header":
            return self._header_line_in(text, tokens)
        return self._frame(tokens)

    def close(self) -> list:
        """The stream ended (a disconnect): the open take ends."""
        out = []
        if self._partial.strip():
            out += self.feed_raw_line(self._partial)
        self._partial = b""
        if self._state == "frames":
            out += self._end("end")
        elif self._state in ("header", "pending"):
            out.append(StreamError(self._header_line, "the stream ended inside a header, "
                                   "before any frame"))
        self._state = "idle"
        return out

    # ---- the header ---------------------------------------------------------------
    def _header_line_in(self, text: str, tokens: list[str]) -> list:
        self._header.append(text)
        if len(self._header) > MAX_HEADER_LINES:
            self._state = "refused"
            return [StreamError(self._header_line, f"a header of over {MAX_HEADER_LINES} lines: "
                                "take refused")]
        after_motion = "MOTION" in (h.strip() for h in self._header[:-1])
        stripped = text.strip()
        if after_motion and _FRAME_TIME.match(stripped):
            return self._read_header()
        if after_motion and self.fps and _looks_numeric(tokens[0]):
            self._header.pop()
            self._header.append(f"Frame Time: {1.0 / self.fps!r}")
            out = self._read_header()
            return out + (self._frame(tokens) if self._state == "pending" else [])
        if after_motion and not stripped.startswith("Frames:") and _looks_numeric(tokens[0]):
            self._state = "refused"
            return [StreamError(self.line, "the header has no 'Frame Time:' line (give the "
                                "frame rate): take refused")]
        return []

    def _read_header(self) -> list:
        lines = list(self._header)
        motion = next(k for k, h in enumerate(lines) if h.strip() == "MOTION")
        inserted = not lines[motion + 1].strip().startswith("Frames:")
        if inserted:              # broadcasters may leave 'Frames:' out
            lines.insert(motion + 1, "Frames: 0")
        data = ("\n".join(lines) + "\n").encode("utf-8")
        try:
            header = _Header(data, self.source)
        except BvhError as exc:
            line = exc.line or 1
            if inserted and line > motion + 1:
                line -= 1
            self._state = "refused"
            return [StreamError(self._header_line + line - 1,
                                f"{exc.message}: take refused")]
        doc = BvhDocument(joints=header.joints, frame_time=header.frame_time,
                          values=np.zeros((0, header.channel_count)),
                          hierarchy_text=header.hierarchy_text)
        self._pending = (doc, header.frame_count)
        self._state = "pending"
        return []

    # ---- frames ---------------------------------------------------------------------
    def _frame(self, tokens: list[str]) -> list:
        out = []
        doc, promised = self._pending
        channels = doc.channel_count
        if len(tokens) != channels:
            if self._state == "pending":
                self._state = "refused"
                return [StreamError(self.line, f"the header has {channels} channels but the "
                                    f"first frame line has {len(tokens)} values: the header "
                                    "does not match the frames; take refused")]
            more = "too many" if len(tokens) > channels else "too few"
            return [StreamError(self.line, f"frame line with {len(tokens)} values, the "
                                f"channels need {channels} ({more}): skipped", self.take)]
        values = _values(tokens)
        if values is None:
            try:
                for c, t in enumerate(tokens):
                    _number(t.encode("utf-8", "surrogateescape"), self.source, self.line,
                            f"value {c + 1}")
            except BvhError as exc:
                take = self.take if self._state == "frames" else None
                return [StreamError(self.line, f"{exc.message}: frame line skipped", take)]
        if self._state == "pending":
            self.take += 1
            self._frames = 0
            self._state = "frames"
            out.append(TakeStart(self.take, doc, known_frame_rate(doc.frame_time), promised,
                                 self._header_line))
        out.append(FrameLine(self.take, self._frames, values, self.line))
        self._frames += 1
        if promised and self._frames == promised:
            out += self._end("frames")
        return out

    def _end(self, reason: str) -> list:
        self._state = "idle"
        return [TakeEnd(self.take, self._frames, reason)]

    def _current_take(self) -> int | None:
        return self.take if self._state == "frames" else None


def _looks_numeric(token: str) -> bool:
    return token[:1].isdigit() or token[:1] in "+-."


def _values(tokens: list[str]) -> np.ndarray | None:
    """The tokens as finite float64, or None if any is not a finite number."""
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        return None
    if not np.all(np.isfinite(values)):
        return None
    return values


def read_stream(lines, source: str = "<stream>", fps: float | None = None):
    """Items of an iterable of text lines (a file, stdin), the end included."""
    parser = BvhStreamParser(source, fps)
    for text in lines:
        yield from parser.feed_line(text)
    yield from parser.close()


def paced(values, fps: float, speed: float = 1.0, *, clock=time.monotonic, sleep=time.sleep):
    """Rows of ``values`` (N, C) at their real rate times ``speed`` (inf: at once):
    yields (frame index, row) no earlier than start + index / (fps·speed)."""
    if not (speed > 0):
        raise ParameterError(f"speed must be positive, got {speed!r}")
    start = clock()
    rate = fps * speed
    for k, row in enumerate(values):
        if math.isfinite(rate):
            wait = start + k / rate - clock()
            if wait > 0:
                sleep(wait)
        yield k, row


__all__ = ["BvhStreamParser", "TakeStart", "FrameLine", "StreamError", "TakeEnd",
           "read_stream", "paced"]
