"""BVH (Biovision hierarchy) reader and writer: bytes <-> a plain :class:`BvhDocument`.

The document keeps the file's content as written: joint names, OFFSETs and
CHANNELS in file order, the frame values in file units and degrees, one
column per channel, and ``Frame Time`` as written. What the channels mean
(rotation order, position channels replacing the OFFSET, units) is left to
the layer that turns the document into a skeleton and a clip.

Reading has two paths with one result: a compiled scan of the frame lines that
checks the counts the header promised (:mod:`bmsdb.io._bvh_scan`), and a plain
line-by-line reading of the MOTION section that runs whenever the scan sees
anything unusual and names the exact line of any error.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import BvhError, ParameterError
from ._text import first_control_byte, read_bytes

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")

#: Frame rates that capture systems and video use; 1/frame_time within 0.1 %
#: of one of them is taken to be it (a file's 0.016667 is 60 fps, not 59.9988).
KNOWN_FRAME_RATES = (12.0, 15.0, 24000 / 1001, 24.0, 25.0, 30000 / 1001, 30.0, 48.0, 50.0,
                     60000 / 1001, 60.0, 72.0, 90.0, 96.0, 100.0, 120000 / 1001, 120.0,
                     144.0, 180.0, 200.0, 240.0, 250.0, 300.0, 360.0, 480.0, 500.0, 960.0,
                     1000.0)

_NUMBER = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
_FRAME_TIME = re.compile(r"Frame\s+Time:")
#: Tokens off the compiled scanner's exact fast path (over 15 significant
#: digits, huge exponents, junk) that Python converts before the plain path takes
#: over: enough for a whole file of 17-digit values (what bmsdb writes when it
#: mirrors a clip) up to about 8 MB of them, a bounded 8 MB of offsets to remember.
_MAX_SLOW_TOKENS = 1_000_000


@dataclass(frozen=True)
class BvhJoint:
    """One ROOT or JOINT block. ``line`` is where its keyword stands in the file;
    it is left out of comparisons (the same joint written elsewhere is equal)."""

    name: str
    parent: int                                  # index into joints, -1 for the ROOT
    offset: tuple[float, float, float]           # OFFSET in file units
    channels: tuple[str, ...]                    # as written, e.g. ("Zrotation", "Xrotation")
    end_site: tuple[float, float, float] | None  # OFFSET of its End Site, if any
    line: int = field(compare=False)             # 1-based line of its ROOT/JOINT keyword


@dataclass(eq=False)
class BvhDocument:
    """A BVH file's content. values: (N, C) float64, columns in joint order then
    each joint's channel order; frame_time in seconds as written;
    hierarchy_text the file's HIERARCHY section verbatim (its own line endings),
    from the HIERARCHY keyword to just before MOTION."""

    joints: tuple[BvhJoint, ...]
    frame_time: float
    values: np.ndarray
    hierarchy_text: str = ""

    @property
    def frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        """1 / frame_time, not rounded (see :func:`known_frame_rate`)."""
        return 1.0 / self.frame_time

    @property
    def channel_count(self) -> int:
        return sum(len(j.channels) for j in self.joints)

    def channel_columns(self) -> tuple[slice, ...]:
        """The columns of ``values`` that hold each joint's channels, one slice per joint."""
        out, col = [], 0
        for joint in self.joints:
            out.append(slice(col, col + len(joint.channels)))
            col += len(joint.channels)
        return tuple(out)

    def joint_index(self, name: str) -> int:
        for k, joint in enumerate(self.joints):
            if joint.name == name:
                return k
        raise KeyError(name)


def known_frame_rate(frame_time: float) -> float:
    """1/frame_time, snapped to a known rate (24, 25, 30, 60, 120, ...) when within 0.1 %."""
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise ParameterError(f"frame time must be a positive number, got {frame_time!r}")
    rate = 1.0 / frame_time
    nearest = min(KNOWN_FRAME_RATES, key=lambda known: abs(rate - known) / known)
    return nearest if abs(rate - nearest) <= 1e-3 * nearest else rate


# ---- reading -------------------------------------------------------------------
def read_bvh(path) -> BvhDocument:
    """Read a BVH file; :class:`BvhError` names file and line."""
    path = os.fspath(path)
    return parse_bvh(read_bytes(path, "BVH", BvhError), path=path)


def parse_bvh(data: bytes | str, path: str = "<bvh>") -> BvhDocument:
    """Parse BVH bytes (or text). ``path`` is only used in error messages."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    if not data.strip():
        raise BvhError("empty file: not a BVH file", file=path, line=1)
    bad = first_control_byte(data)
    if bad is not None:
        raise BvhError(f"binary data (byte 0x{data[bad]:02x} at offset {bad}): not a BVH "
                       "text file", file=path, line=data.count(b"\n", 0, bad) + 1)
    header = _Header(data, path)
    values = _fast_frames(data, header)
    if values is None:
        values = _plain_frames(data, header)
    return BvhDocument(joints=header.joints, frame_time=header.frame_time, values=values,
                       hierarchy_text=header.hierarchy_text)


class _Header:
    """Reads HIERARCHY, MOTION, ``Frames:`` and ``Frame Time:``; afterwards
    ``body_offset``/``body_line`` say where the frame lines start."""

    def __init__(self, data: bytes, path: str):
        self.data, self.path = data, path
        self.offset, self.line_no = 0, 0
        self.name_lines: dict[str, int] = {}
        if data.startswith(b"\xef\xbb\xbf"):     # a UTF-8 byte order mark
            self.offset = 3
        self.joints = self._hierarchy()
        self.frame_count, self.frames_line = self._frames()
        self.frame_time = self._frame_time()
        self.body_offset, self.body_line = self.offset, self.line_no + 1
        self.channel_count = sum(len(j.channels) for j in self.joints)

    def error(self, message: str, line: int | None = None) -> BvhError:
        return BvhError(message, file=self.path, line=line or max(self.line_no, 1))

    def next_line(self) -> tuple[int, str, list[str]] | None:
        """(start offset, text, tokens) of the next non-blank line, or None at the end."""
        data = self.data
        while self.offset < len(data):
            start = self.offset
            end = data.find(b"\n", start)
            end = len(data) if end < 0 else end
            self.offset, self.line_no = end + 1, self.line_no + 1
            raw = data[start:end]
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise self.error(f"byte 0x{raw[exc.start]:02x} is not UTF-8 text: "
                                 "not a BVH text file") from None
            tokens = text.split()
            if tokens:
                return start, text, tokens
        return None

    # -- HIERARCHY ---------------------------------------------------------------
    def _hierarchy(self) -> tuple[BvhJoint, ...]:
        first = self.next_line()
        if first is None:
            raise self.error("empty file: not a BVH file")
        if first[2][0] != "HIERARCHY":
            raise self.error(f"expected HIERARCHY, got {first[1].strip()[:40]!r}: not a BVH file")
        if len(first[2]) > 1:
            raise self.error("HIERARCHY stands alone on its line")
        hierarchy_start = first[0]
        joints: list[dict] = []
        stack: list[dict] = []      # open blocks, innermost last
        waiting: dict | None = None  # a block whose "{" has not come yet
        while True:
            got = self.next_line()
            if got is None:
                if stack or waiting:
                    block = waiting or stack[-1]
                    raise self.error(f"the file ends inside {block['what']} "
                                     f"(line {block['line']}): "
                                     "a '}' is missing and there is no MOTION section")
                raise self.error("no MOTION section: the file ends after the HIERARCHY")
            start, text, tokens = got
            key = tokens[0]
            if waiting is not None:
                if key != "{":
                    raise self.error(f"expected '{{' to open {waiting['what']} of line "
                                     f"{waiting['line']}, got {text.strip()[:40]!r}")
                if len(tokens) > 1:
                    raise self.error("'{' stands alone on its line")
                stack.append(waiting)
                waiting = None
            elif key in ("ROOT", "JOINT", "End"):
                block, opens_here = (self._open_end_site(tokens, stack) if key == "End" else
                                     self._open_joint(key, tokens, joints, stack))
                if opens_here:
                    stack.append(block)
                else:
                    waiting = block
            elif key == "OFFSET":
                self._offset(tokens, stack)
            elif key == "CHANNELS":
                self._channels(tokens, stack)
            elif key == "}":
                if len(tokens) > 1:
                    raise self.error("'}' stands alone on its line")
                if not stack:
                    raise self.error("unbalanced braces: '}' closes nothing")
                self._close(stack.pop())
            elif key == "{":
                raise self.error("unbalanced braces: '{' opens nothing (no ROOT, JOINT or "
                                 "End Site before it)")
            elif key == "MOTION":
                if stack:
                    raise self.error(f"unbalanced braces: MOTION while {stack[-1]['what']} of "
                                     f"line {stack[-1]['line']} is still open (a '}}' is missing)")
                if not joints:
                    raise self.error("the HIERARCHY has no ROOT")
                if len(tokens) > 1:
                    raise self.error("MOTION stands alone on its line")
                self.hierarchy_text = self.data[hierarchy_start:start].decode("utf-8")
                return tuple(BvhJoint(name=j["name"], parent=j["parent"], offset=j["offset"],
                                      channels=j["channels"], end_site=j["end_site"],
                                      line=j["line"]) for j in joints)
            else:
                raise self.error(f"unexpected {key[:40]!r} in the HIERARCHY")

    def _open_joint(self, key, tokens, joints, stack) -> tuple[dict, bool]:
        opens_here = tokens[-1] == "{" and len(tokens) > 2
        name = " ".join(tokens[1:-1] if opens_here else tokens[1:])
        if not name:
            raise self.error(f"{key} needs a joint name")
        if key == "ROOT":
            if joints:
                raise self.error(f"a second ROOT {name[:40]!r}: one skeleton per file")
            parent = -1
        else:
            if not joints:
                raise self.error(f"JOINT {name[:40]!r} before the ROOT")
            if not stack or stack[-1]["kind"] != "joint":
                raise self.error(f"JOINT {name[:40]!r} outside a joint's braces")
            self._ready_for_children(stack[-1])
            parent = stack[-1]["index"]
        if name in self.name_lines:
            raise self.error(f"duplicate joint name {name[:40]!r} "
                             f"(first on line {self.name_lines[name]})")
        self.name_lines[name] = self.line_no
        joint = {"kind": "joint", "what": f"{key} {name[:40]!r}", "name": name, "parent": parent,
                 "offset": None, "channels": None, "end_site": None, "line": self.line_no,
                 "index": len(joints)}
        joints.append(joint)
        return joint, opens_here

    def _open_end_site(self, tokens, stack) -> tuple[dict, bool]:
        opens_here = len(tokens) == 3 and tokens[2] == "{"
        if tokens[1:2] != ["Site"] or len(tokens) > 2 + opens_here:
            raise self.error(f"expected 'End Site', got {' '.join(tokens)[:40]!r}")
        if not stack or stack[-1]["kind"] != "joint":
            raise self.error("End Site outside a joint's braces")
        owner = stack[-1]
        self._ready_for_children(owner)
        if owner["end_site"] is not None:
            raise self.error(f"{owner['what']} has a second End Site")
        owner["end_site"] = "open"
        site = {"kind": "end", "what": f"the End Site of {owner['what']}", "owner": owner,
                "offset": None, "line": self.line_no}
        return site, opens_here

    def _ready_for_children(self, joint: dict) -> None:
        """A child JOINT or End Site follows its parent's OFFSET and CHANNELS."""
        if joint["offset"] is None:
            raise self.error(f"{joint['what']} (line {joint['line']}) has no OFFSET line")
        if joint["channels"] is None:
            raise self.error(f"{joint['what']} (line {joint['line']}) has no CHANNELS line")

    def _offset(self, tokens, stack) -> None:
        if not stack:
            raise self.error("OFFSET outside a joint's braces")
        block = stack[-1]
        if block["offset"] is not None:
            raise self.error(f"{block['what']} has a second OFFSET")
        if len(tokens) != 4:
            raise self.error(f"OFFSET needs 3 numbers, got {len(tokens) - 1}")
        block["offset"] = tuple(self.number(t, f"{block['what']} OFFSET") for t in tokens[1:])

    def _channels(self, tokens, stack) -> None:
        if not stack:
            raise self.error("CHANNELS outside a joint's braces")
        block = stack[-1]
        if block["kind"] != "joint":
            raise self.error("an End Site has no CHANNELS")
        if block["channels"] is not None:
            raise self.error(f"{block['what']} has a second CHANNELS line")
        if len(tokens) < 2 or not tokens[1].isascii() or not tokens[1].isdigit():
            raise self.error(f"CHANNELS needs a count of 0 to 6, got "
                             f"{tokens[1][:40] if len(tokens) > 1 else 'nothing'!r}")
        count, names = int(tokens[1]), tokens[2:]
        if count > 6:
            raise self.error(f"CHANNELS count {count} is more than 6")
        if count != len(names):
            raise self.error(f"CHANNELS says {count} but names {len(names)}")
        for name in names:
            if name not in CHANNEL_NAMES:
                raise self.error(f"unknown channel name {name[:40]!r} (BVH has "
                                 f"{', '.join(CHANNEL_NAMES)})")
        if len(set(names)) != len(names):
            twice = next(n for n in names if names.count(n) > 1)
            raise self.error(f"channel {twice} appears twice")
        block["channels"] = tuple(names)

    def _close(self, block: dict) -> None:
        if block["offset"] is None:
            raise self.error(f"{block['what']} (line {block['line']}) has no OFFSET line")
        if block["kind"] == "end":
            block["owner"]["end_site"] = block["offset"]
        elif block["channels"] is None:
            raise self.error(f"{block['what']} (line {block['line']}) has no CHANNELS line")

    # -- MOTION ------------------------------------------------------------------
    def _frames(self) -> tuple[int, int]:
        got = self.next_line()
        if got is None or not got[1].lstrip().startswith("Frames:"):
            raise self.error("MOTION needs a 'Frames:' line next" if got else
                             "the file ends after MOTION: no 'Frames:' line")
        count = got[1].lstrip()[len("Frames:"):].strip()
        if not (count.isascii() and count.isdigit()):
            raise self.error(f"Frames: {count[:40]!r} is not a whole number")
        return int(count), self.line_no

    def _frame_time(self) -> float:
        got = self.next_line()
        match = _FRAME_TIME.match(got[1].lstrip()) if got else None
        if match is None:
            raise self.error("'Frames:' needs a 'Frame Time:' line next" if got else
                             "the file ends before its 'Frame Time:' line")
        rest = got[1].lstrip()[match.end():].split()
        if len(rest) != 1:
            raise self.error(f"Frame Time needs one number, got {len(rest)}")
        seconds = self.number(rest[0], "Frame Time")
        if seconds <= 0:
            raise self.error(f"Frame Time must be positive, got {rest[0][:40]}")
        return seconds

    def number(self, token: str, what: str) -> float:
        return _number(token.encode("utf-8", "surrogateescape"), self.path, self.line_no, what)


def _number(token: bytes, path: str, line: int, what: str) -> float:
    """A decimal number as float() reads it; a BvhError otherwise (also for NaN and inf)."""
    if _NUMBER.match(token):
        value = float(token)
        if math.isfinite(value):
            return value
    text = token[:40].decode("utf-8", "replace")
    if _NUMBER.match(token) or text.strip("+-").lower() in ("nan", "inf", "infinity"):
        raise BvhError(f"{what}: {text!r} is not a finite number", file=path, line=line)
    raise BvhError(f"{what}: {text!r} is not a number", file=path, line=line)


# ---- frames: the compiled scan ---------------------------------------------------
def _fast_frames(data: bytes, header: _Header) -> np.ndarray | None:
    """The frame values when every line fits what the header promised, else None."""
    from ._bvh_scan import _POW10, FITS, scan_bvh_frames

    frames, channels = header.frame_count, header.channel_count
    body = len(data) - header.body_offset
    if channels == 0 or frames * channels > body // 2 + 1:
        return None         # no values to count lines by, or too few bytes for them
    buf = np.frombuffer(data, dtype=np.uint8, offset=header.body_offset)
    status, values, slow_at, n_slow = scan_bvh_frames(
        buf, frames, channels, min(frames * channels, _MAX_SLOW_TOKENS), _POW10)
    if status != FITS:
        return None
    slots = np.flatnonzero(np.isnan(values)) if n_slow else ()
    for slot, at in zip(slots, slow_at[:n_slow]):
        token = bytes(buf[at:at + 400]).split(None, 1)[0]
        if not _NUMBER.match(token) or not math.isfinite(value := float(token)):
            return None
        values[slot] = value
    return values.reshape(frames, channels)


# ---- frames: the plain path ------------------------------------------------------
def _plain_frames(data: bytes, header: _Header) -> np.ndarray:
    """Line by line; raises the BvhError of the first line that is wrong."""
    frames, channels, path = header.frame_count, header.channel_count, header.path
    lines = data[header.body_offset:].split(b"\n")
    last = next((k for k in range(len(lines) - 1, -1, -1) if not lines[k].isspace()
                 and lines[k]), -1)
    rows: list[np.ndarray] = []
    labels = None
    for k, raw in enumerate(lines):
        tokens = raw.split()
        if not tokens:
            continue
        line = header.body_line + k
        if len(rows) == frames:
            raise BvhError(f"more frame lines than 'Frames: {frames}' (line {header.frames_line}) "
                           "says", file=path, line=line)
        if len(tokens) != channels:
            if k == last and len(tokens) < channels:
                raise BvhError(f"truncated: the last frame has {len(tokens)} of {channels} values",
                               file=path, line=line)
            more = "too many" if len(tokens) > channels else "too few"
            raise BvhError(f"frame {len(rows) + 1} has {len(tokens)} values, the channels "
                           f"need {channels} ({more})", file=path, line=line)
        labels = labels or _column_labels(header.joints)
        rows.append(np.array([_number(t, path, line, f"frame {len(rows) + 1}, {labels[c]}")
                              for c, t in enumerate(tokens)], dtype=np.float64))
    if len(rows) < frames:
        where = f"the last on line {header.body_line + last}" if rows else "none"
        raise BvhError(f"'Frames: {frames}' but the file has {len(rows)} frame lines ({where})",
                       file=path, line=header.frames_line)
    return np.array(rows, dtype=np.float64).reshape(frames, channels)


def _column_labels(joints) -> list[str]:
    return [f"{joint.name} {channel}" for joint in joints for channel in joint.channels]


# ---- writing -----------------------------------------------------------------------
def format_bvh(doc: BvhDocument, precision: int | None = None) -> str:
    """BVH text for a document. Values are written with ``repr`` (they read back
    identically) unless ``precision`` gives the digits after the decimal point.
    OFFSETs and Frame Time are always written exactly."""
    _check_document(doc)
    children: list[list[int]] = [[] for _ in doc.joints]
    for k, joint in enumerate(doc.joints):
        if joint.parent >= 0:
            children[joint.parent].append(k)
    out = ["HIERARCHY"]
    # depth first without recursion: ("open", k, depth) writes a joint's head and
    # queues its children, then ("close", k, depth) its End Site and brace
    todo = [("open", 0, 0)]
    while todo:
        step, k, depth = todo.pop()
        joint, pad = doc.joints[k], "\t" * depth
        if step == "open":
            out.append(f"{pad}{'ROOT' if joint.parent < 0 else 'JOINT'} {joint.name}")
            out.append(pad + "{")
            out.append(f"{pad}\tOFFSET {_triple(joint.offset)}")
            out.append(f"{pad}\tCHANNELS {len(joint.channels)} {' '.join(joint.channels)}".rstrip())
            todo.append(("close", k, depth))
            todo.extend(("open", child, depth + 1) for child in reversed(children[k]))
            continue
        if joint.end_site is not None:
            out.extend([f"{pad}\tEnd Site", f"{pad}\t{{",
                        f"{pad}\t\tOFFSET {_triple(joint.end_site)}", f"{pad}\t}}"])
        out.append(pad + "}")
    out += ["MOTION", f"Frames: {doc.frames}", f"Frame Time: {float(doc.frame_time)!r}"]
    number = repr if precision is None else f"{{:.{int(precision)}f}}".format
    out.extend(" ".join(map(number, row)) for row in doc.values.tolist())
    return "\n".join(out) + "\n"


def _triple(xyz) -> str:
    return " ".join(repr(float(v)) for v in xyz)


def _check_document(doc: BvhDocument) -> None:
    """A document the writer can write and the reader will read back the same."""
    joints = doc.joints
    if not joints or joints[0].parent != -1:
        raise ParameterError("a BVH document needs its ROOT first")
    names = set()
    for k, joint in enumerate(joints):
        if k and not 0 <= joint.parent < k:
            raise ParameterError(f"joint {joint.name!r}: its parent must come before it")
        bad = [c for c in joint.channels if c not in CHANNEL_NAMES]
        if bad or len(set(joint.channels)) != len(joint.channels):
            raise ParameterError(f"joint {joint.name!r}: channels {joint.channels} are not "
                                 "distinct BVH channel names")
        if not joint.name or joint.name != " ".join(joint.name.split()) or joint.name in names:
            raise ParameterError(f"joint name {joint.name!r} is empty, repeated or not "
                                 "single-spaced")
        names.add(joint.name)
    # file order is depth first: each joint follows its parent's earlier subtrees
    stack = [0]
    for k in range(1, len(joints)):
        while stack[-1] != joints[k].parent:
            stack.pop()
            if not stack:
                raise ParameterError(f"joint {joints[k].name!r} is out of depth-first order")
        stack.append(k)
    values = np.asarray(doc.values)
    if values.ndim != 2 or values.shape[1] != doc.channel_count:
        raise ParameterError(f"values of shape {values.shape} do not fit "
                             f"{doc.channel_count} channels")
    if not np.isfinite(values).all():
        raise ParameterError("values must be finite")
    if not (math.isfinite(doc.frame_time) and doc.frame_time > 0):
        raise ParameterError(f"frame time must be positive, got {doc.frame_time!r}")


def write_bvh(path, doc: BvhDocument, precision: int | None = None) -> None:
    """Write a BVH file atomically (temporary name, then rename)."""
    path = os.fspath(path)
    text = format_bvh(doc, precision)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise BvhError(f"cannot write BVH file: {exc.strerror}", file=path) from None
