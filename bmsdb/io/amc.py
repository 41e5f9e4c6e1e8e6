"""Acclaim AMC motion reader and writer.

A :class:`Motion` keeps the AMC values exactly as the file had them (angles in
the file's unit, translation in ASF length units), one column per channel in
the skeleton's channel layout, so a clip written back reads identically.

Reading has two paths with one result: a compiled scan for the common case
(every frame lists the same bones in the same order, as CMU files do), checked
for structure with array operations, and a plain line-by-line parser that takes
any bone order and finds the exact line of any error. Whenever the fast path
sees anything unusual it hands over to the plain one. Files smaller than
:data:`FAST_SCAN_MIN_BYTES` are read by the plain parser alone: it reads them
in less time than importing numba takes (so ``bmsdb info`` starts at once).
"""
from __future__ import annotations

import math
import os
import re
import sys

import numpy as np

from ..errors import AmcError
from ..kinematics import channel_layout
from ..motion import Motion
from ..skeleton import Skeleton
from ._text import decode_text, first_control_byte, read_bytes

_HEADER_FLAGS = {":fully-specified", ":degrees", ":radians"}
#: read_amc scans files of this size and more with the compiled scanner (the
#: plain parser reads 1 MB in about 0.1 s; importing numba takes 0.3-0.5 s).
FAST_SCAN_MIN_BYTES = 1 << 20


def read_amc(path, skeleton: Skeleton) -> Motion:
    """Read an AMC file against its skeleton; :class:`AmcError` names file and line."""
    path = os.fspath(path)
    data = read_bytes(path, "AMC", AmcError)
    return parse_amc(data, skeleton, path=path)


def parse_amc(data: bytes | str, skeleton: Skeleton, path: str = "<amc>",
              fast: bool | None = None) -> Motion:
    """Parse AMC bytes (or text). ``path`` is only used in error messages;
    ``fast``: use the compiled scan (same result); None: for files of
    ``FAST_SCAN_MIN_BYTES`` and more, or any file once numba is loaded (an
    ingest has loaded it: the plain parser then only costs time)."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    if fast is None:
        fast = len(data) >= FAST_SCAN_MIN_BYTES or "numba" in sys.modules
    bad = first_control_byte(data)
    if bad is not None:
        decode_text(data, path, "AMC", AmcError)  # raises with the line
    header, body_offset, body_line = _parse_header(data, path)
    layout = channel_layout(skeleton)
    motion = _fast_body(data, body_offset, body_line, layout, path) if fast else None
    if motion is None:
        text = decode_text(data[body_offset:], path, "AMC", AmcError)
        motion = _regular_body(text, layout) or _plain_body(text, body_line, layout, skeleton, path)
    values, first = motion
    extras = {"comments": header["comments"]}
    if header["asf"]:
        extras["asf_header"] = header["asf"]
    return Motion(values=values, layout=layout, angle_unit=header["angle"],
                  first_frame=first, extras=extras)


_NOT_SPACE = re.compile(rb"\S")


def _parse_header(data: bytes, path: str):
    header = {"angle": "deg", "asf": None, "comments": []}
    offset, line = 0, 0
    n = len(data)
    while offset < n:
        text_at = _NOT_SPACE.search(data, offset)   # a run of blank lines at once
        blank = n if text_at is None else data.rfind(b"\n", offset, text_at.start()) + 1
        if blank > offset:
            # a last line of spaces without its newline is a line too
            line += data.count(b"\n", offset, blank) + (blank == n and data[-1:] != b"\n")
            offset = blank
            continue
        end = data.find(b"\n", offset)
        end = n if end < 0 else end
        raw = data[offset:end].strip()
        if raw and not raw.startswith((b"#", b":")):
            break
        text = raw.decode("utf-8", "replace")
        if text.startswith("#"):
            if text.upper().startswith("#!OML:ASF"):
                header["asf"] = text[len("#!OML:ASF"):].strip() or None
            else:
                header["comments"].append(text)
        elif text:
            flag = text.split()[0].lower()
            if flag not in _HEADER_FLAGS:
                raise AmcError(f"unknown header keyword {text.split()[0][:40]!r}",
                               file=path, line=line + 1)
            if flag == ":radians":
                header["angle"] = "rad"
            elif flag == ":degrees":
                header["angle"] = "deg"
        offset, line = end + 1, line + 1
    if offset >= n:
        what = "empty file" if not data.strip() else "no frames"
        raise AmcError(f"{what}: not an AMC motion", file=path, line=max(line, 1))
    return header, offset, line


# ---- the fast path ---------------------------------------------------------
def _fast_body(data: bytes, offset: int, first_line: int, layout, path):
    from ._amc_scan import _POW10, names_repeat, scan_amc_body

    buf = np.frombuffer(data, dtype=np.uint8, offset=offset)
    (line_no, name_start, name_end, n_values, first_value, values, value_at,
     n_lines) = scan_amc_body(buf, _POW10)
    line_no, name_start, name_end = line_no[:n_lines], name_start[:n_lines], name_end[:n_lines]
    n_values, first_value = n_values[:n_lines], first_value[:n_lines]
    per_frame = len(layout) + 1
    if n_lines == 0 or n_lines % per_frame:
        return None
    n_frames = n_lines // per_frame
    is_frame = name_start < 0
    pattern = np.zeros(per_frame, bool)
    pattern[0] = True
    if not np.array_equal(is_frame, np.tile(pattern, n_frames)):
        return None
    # Template order: the first frame's bone order, which need not be the layout's.
    first_names = [bytes(buf[name_start[k]:name_end[k]]).decode("ascii", "replace")
                   for k in range(1, per_frame)]
    dofs = dict(layout)
    if sorted(first_names) != sorted(dofs):
        return None
    slow = np.flatnonzero(np.isnan(values))
    for index in slow[:1000]:  # long mantissas, huge exponents, nan, junk
        start = int(value_at[index])
        token = bytes(buf[start:start + 400]).split(None, 1)[0]
        try:
            values[index] = float(token)
        except ValueError:
            return None
    if len(slow) > 1000 or not np.isfinite(values).all():
        return None
    expected_counts = np.array([1] + [len(dofs[n]) for n in first_names])
    if not np.array_equal(n_values, np.tile(expected_counts, n_frames)):
        return None
    if not names_repeat(buf, name_start, name_end, per_frame, n_frames):
        return None
    frame_numbers = values[first_value[is_frame]]
    first = frame_numbers[0]
    if first != int(first) or not np.array_equal(
            frame_numbers, first + np.arange(n_frames, dtype=np.float64)):
        return None
    value_index = first_value[~is_frame].reshape(n_frames, per_frame - 1)
    counts = expected_counts[1:]
    # columns of the layout, gathered from the file's per-frame order
    position = {name: k for k, name in enumerate(first_names)}
    gather = []
    for name, bone_dofs in layout:
        k = position[name]
        gather.append(value_index[:, k][:, None] + np.arange(counts[k]))
    out = values[np.concatenate(gather, axis=1)]
    return out, int(first)


# ---- the plain path ----------------------------------------------------------
def _regular_body(text: str, layout):
    """The body when it is regular, as every file CMU wrote is: each frame
    numbered in sequence, then the same bones in the same order, each with its
    count of finite numbers. Read with one split per line and one conversion
    per bone, a few times faster than the plain parser; None when the body is
    not regular (the plain parser then reads it, or names the line at fault)."""
    rows = [line.split(None, 1) for line in text.splitlines() if not line.isspace() and line]
    if not rows or len(rows[0]) != 1 or not rows[0][0].isdigit():
        return None
    dofs = dict(layout)
    # a regular frame holds one line per bone: look no further than that for the next frame
    k = next((i for i, r in enumerate(rows[1:len(dofs) + 2], start=1) if r[0][:1].isdigit()),
             len(rows) if len(rows) <= len(dofs) + 1 else None)   # one frame: all of it
    if k is None:
        return None
    bones = [r[0] for r in rows[1:k]]
    if len(rows) % k or sorted(bones) != sorted(dofs) or len(set(bones)) != len(bones):
        return None
    n = len(rows) // k
    first = int(rows[0][0])
    if [r[0] for r in rows[0::k]] != [str(first + f) for f in range(n)] \
            or any(len(r) != 1 for r in rows[0::k]):
        return None
    columns = {}
    for j, bone in enumerate(bones, start=1):
        these = rows[j::k]
        if any(r[0] != bone or len(r) != 2 for r in these):
            return None
        try:
            values = np.array(" ".join(r[1] for r in these).split(), dtype=np.float64)
        except ValueError:
            return None
        if values.size != n * len(dofs[bone]):
            return None
        columns[bone] = values.reshape(n, len(dofs[bone]))
    values = np.concatenate([columns[name] for name, _ in layout], axis=1)
    if not np.all(np.isfinite(values)):
        return None
    return values, first


def _plain_body(text: str, first_line: int, layout, skeleton: Skeleton, path: str):
    dofs = dict(layout)
    order = [name for name, _ in layout]
    frames: list[dict[str, list[float]]] = []
    frame_lines: list[int] = []
    first_number = None
    current: dict[str, list[float]] | None = None

    def close_frame(at_line: int, truncated: bool):
        missing = [n for n in order if n not in current]
        if missing:
            what = "truncated: the last frame" if truncated else f"frame {first_number + len(frames) - 1}"
            raise AmcError(f"{what} lacks bone{'s' if len(missing) > 1 else ''} "
                           f"{', '.join(missing[:6])}", file=path, line=at_line)

    line_no = first_line
    for line_no, raw in enumerate(text.splitlines(), start=first_line + 1):
        tokens = raw.split()
        if not tokens:
            continue
        head = tokens[0]
        if head[0].isdigit() or (head[0] in "+-" and head[1:2].isdigit()):
            if len(tokens) != 1:
                raise AmcError(f"a frame line holds one frame number, got {raw.strip()[:60]!r}",
                               file=path, line=line_no)
            try:
                number = int(head)
            except ValueError:
                raise AmcError(f"frame number {head[:40]!r} is not an integer",
                               file=path, line=line_no) from None
            if current is not None:
                close_frame(line_no - 1, truncated=False)
            expected = number if first_number is None else first_number + len(frames)
            if number != expected:
                raise AmcError(f"frame number {number} out of sequence (expected {expected})",
                               file=path, line=line_no)
            if first_number is None:
                first_number = number
            current = {}
            frames.append(current)
            frame_lines.append(line_no)
            continue
        if current is None:
            raise AmcError(f"bone line before the first frame number: {raw.strip()[:60]!r}",
                           file=path, line=line_no)
        name = head
        if name not in dofs:
            if name in skeleton.index:
                raise AmcError(f"bone {name!r} has no degrees of freedom in the ASF",
                               file=path, line=line_no)
            raise AmcError(f"bone {name[:40]!r} is not in the skeleton ASF",
                           file=path, line=line_no)
        if name in current:
            raise AmcError(f"bone {name!r} appears twice in one frame", file=path, line=line_no)
        want = len(dofs[name])
        if len(tokens) - 1 != want:
            raise AmcError(f"bone {name!r} needs {want} value{'s' * (want != 1)}, "
                           f"got {len(tokens) - 1}", file=path, line=line_no)
        row = []
        for token in tokens[1:]:
            try:
                value = float(token)
            except ValueError:
                raise AmcError(f"bone {name!r}: {token[:40]!r} is not a number",
                               file=path, line=line_no) from None
            if not math.isfinite(value):
                raise AmcError(f"bone {name!r}: {token[:40]!r} is not a finite number",
                               file=path, line=line_no)
            row.append(value)
        current[name] = row
    if not frames:
        raise AmcError("no frames: not an AMC motion", file=path, line=line_no)
    close_frame(line_no, truncated=True)
    values = np.array([[v for name in order for v in frame[name]] for frame in frames],
                      dtype=np.float64)
    return values.reshape(len(frames), -1), first_number


# ---- writing -----------------------------------------------------------------
def format_amc(motion: Motion, asf_path: str | None = None) -> str:
    """AMC text for a motion; ``repr`` of each float, so reading it back is exact."""
    out = [f"#!OML:ASF {asf_path or motion.asf_path or 'unknown.asf'}",
           ":FULLY-SPECIFIED", ":RADIANS" if motion.angle_unit == "rad" else ":DEGREES"]
    columns = motion.columns()
    names = [name for name, _ in motion.layout]
    rows = motion.values.tolist()
    for f, row in enumerate(rows):
        out.append(str(motion.first_frame + f))
        for name in names:
            s = columns[name]
            out.append(name + " " + " ".join(repr(v) for v in row[s]))
    return "\n".join(out) + "\n"


def write_amc(path, motion: Motion, asf_path: str | None = None) -> None:
    """Write an AMC file atomically (temporary name, then rename)."""
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", newline="\n") as fh:
            fh.write(format_amc(motion, asf_path))
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise AmcError(f"cannot write AMC file: {exc.strerror}", file=path) from None
