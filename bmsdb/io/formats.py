"""The one table of motion formats bmsdb reads and writes, and the entry point
that picks a reader by suffix and content.

A reader turns a file into a :class:`SourceRead`: the neutral skeleton and
motion, the frame rate the file states (None where the format has none), the
text the skeleton is rebuilt from (kept in the archive, hashed), and the motion
file's bytes. A new format is one more row of :data:`FORMATS`.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..errors import AmcError, NotFoundError, ParameterError
from ..motion import Motion
from ..skeleton import Skeleton
from ._text import decode_text, read_bytes


@dataclass
class SourceRead:
    """What a reader gives: ``skeleton``, ``motion``, ``fps`` (as the file says, or
    None), ``skeleton_format`` and ``skeleton_text`` (what rebuilds the skeleton),
    ``content`` (the motion file's bytes) and ``options`` (how it was read:
    unit, up axis, rig — recorded so the archive reads it back the same way)."""

    skeleton: Skeleton
    motion: Motion
    fps: float | None
    skeleton_format: str
    skeleton_text: str
    content: bytes
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MotionFormat:
    """One format: its name, file suffixes, how to recognise its bytes, how to read
    a file (path, options -> SourceRead), how to rebuild a skeleton from stored
    text, and how to write a clip."""

    name: str
    suffixes: tuple[str, ...]
    description: str
    sniff: Callable[[bytes], bool]
    read: Callable[..., SourceRead]
    skeleton_from_text: Callable[..., Skeleton]
    write: Callable[..., None] | None = None


# ---- Acclaim ASF + AMC -----------------------------------------------------------------
_SUBJECT = re.compile(r"^(\d+)_")
_SKELETONS: dict = {}


def find_asf(amc_path) -> Path:
    """The ASF beside an AMC by CMU naming: ``07_01.amc`` -> ``07.asf``."""
    amc = Path(amc_path)
    m = _SUBJECT.match(amc.stem)
    candidates = []
    if m:
        subject = m.group(1)
        candidates += [subject, subject.lstrip("0") or "0", subject.zfill(2)]
    candidates.append(amc.stem)
    try:
        listing = {p.name.lower(): p for p in amc.parent.iterdir() if p.suffix.lower() == ".asf"}
    except OSError:
        listing = {}
    for stem in dict.fromkeys(candidates):
        if (stem + ".asf") in listing:
            return listing[stem + ".asf"]
    looked = ", ".join(f"{c}.asf" for c in dict.fromkeys(candidates))
    raise NotFoundError(f"no skeleton for this AMC: looked for {looked} beside it; "
                        "name one with --asf", file=os.fspath(amc))


def _asf_skeleton(asf_path) -> tuple[Skeleton, str]:
    """(skeleton, ASF text), remembered by (path, size, mtime): an archive reads
    many clips of one subject, and skeletons are immutable."""
    from ..errors import AsfError
    from .asf import parse_asf
    path = os.path.abspath(os.fspath(asf_path))
    try:
        st = os.stat(path)
    except OSError:
        raise NotFoundError("no such ASF file", file=os.fspath(asf_path)) from None
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _SKELETONS:
        text = decode_text(read_bytes(path, "ASF", AsfError), path, "ASF", AsfError)
        if len(_SKELETONS) > 256:
            _SKELETONS.clear()
        _SKELETONS[key] = (parse_asf(text, path=path, name=Path(path).stem), text)
    return _SKELETONS[key]


def _read_amc_source(path: str, *, asf=None, **ignored) -> SourceRead:
    """An AMC file on its ASF skeleton (``asf``: a path or a Skeleton; found
    beside the file by CMU naming when not given). BVH options are ignored."""
    from .amc import parse_amc
    if isinstance(asf, Skeleton):
        skeleton, text = asf, ""
    else:
        skeleton, text = _asf_skeleton(asf if asf is not None else find_asf(path))
    data = read_bytes(path, "AMC", AmcError)
    motion = parse_amc(data, skeleton, path=path)
    return SourceRead(skeleton, motion, None, "asf", text, data)


def _asf_from_text(text: str, name: str, **ignored) -> Skeleton:
    from .asf import parse_asf
    return parse_asf(text, path=f"<stored skeleton {name}>", name=name)


def _write_amc(path, clip, **ignored) -> None:
    if clip.source_format != "asf":  # nothing could read it back: no ASF says its bones
        raise ParameterError(f"AMC needs an Acclaim skeleton (ASF); clip {clip.name!r} is on "
                             f"a {clip.source_format.upper()} rig: write it as .bvh",
                             file=os.fspath(path))
    from .amc import write_amc
    write_amc(path, clip.motion)


def _looks_like_amc(head: bytes) -> bool:
    text = head.lstrip()
    return text[:1] in (b"#", b":") or text[:1].isdigit()


# ---- BVH -------------------------------------------------------------------------------
def _read_bvh_source(path: str, **options) -> SourceRead:
    from .bvh_model import read_bvh_source
    return read_bvh_source(path, **options)


def _bvh_from_text(text: str, name: str, **options) -> Skeleton:
    from .bvh_model import bvh_skeleton_from_text
    return bvh_skeleton_from_text(text, name, **options)


def _write_bvh(path, clip, **ignored) -> None:
    from .bvh_model import write_bvh_clip
    write_bvh_clip(path, clip)


def _looks_like_bvh(head: bytes) -> bool:
    return head.lstrip().upper().startswith(b"HIERARCHY")


# ---- the table -----------------------------------------------------------------------
FORMATS: tuple[MotionFormat, ...] = (
    MotionFormat("amc", (".amc",), "Acclaim AMC motion (with its ASF skeleton)",
                 _looks_like_amc, _read_amc_source, _asf_from_text, _write_amc),
    MotionFormat("bvh", (".bvh",), "Biovision BVH (any rig)",
                 _looks_like_bvh, _read_bvh_source, _bvh_from_text, _write_bvh),
)


def format_named(name: str) -> MotionFormat:
    for f in FORMATS:
        if f.name == name:
            return f
    raise ParameterError(f"unknown format {name!r}; bmsdb knows {known_formats()}")


def known_formats() -> str:
    return ", ".join(f"{f.name} ({'/'.join(f.suffixes)})" for f in FORMATS)


def motion_suffixes() -> tuple[str, ...]:
    return tuple(s for f in FORMATS for s in f.suffixes)


def format_for(path) -> MotionFormat:
    """The format of a motion file: by its suffix, else by its first bytes."""
    suffix = Path(path).suffix.lower()
    for f in FORMATS:
        if suffix in f.suffixes:
            return f
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
    except OSError:
        head = b""
    for f in FORMATS:
        if head and f.sniff(head):
            return f
    raise ParameterError(f"not a motion file bmsdb reads (it knows {known_formats()})",
                         file=os.fspath(path))


def read_source(path, **options) -> SourceRead:
    """Read a motion file with the reader its suffix or content names."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise NotFoundError("no such motion file", file=path)
    if os.path.isdir(path):
        raise ParameterError("is a folder, not a motion file", file=path)
    return format_for(path).read(path, **options)
