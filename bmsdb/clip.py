"""A clip: one AMC motion on its ASF skeleton, with its frame rate.

:func:`read_clip` is the public entry point. A :class:`Clip` is immutable in
spirit: ``mirrored()``, ``reversed()`` and slicing return new clips, and the
derived arrays (quaternions, positions) are computed once, when first asked for.
"""
from __future__ import annotations

import os
import re
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import NotFoundError, ParameterError
from .io.amc import Motion, format_amc, read_amc, write_amc
from .io.asf import read_asf
from .io.metadata import read_metadata_sheet
from .kinematics import (forward_kinematics, local_quaternions, mirror_permutation,
                         mirror_states, mirror_values, root_translation, states)
from .skeleton import Skeleton

DEFAULT_FPS = 120.0


class Clip:
    """A motion clip.

    Attributes: ``name``, ``skeleton``, ``motion`` (the AMC values), ``fps``,
    ``source`` (path or None), ``metadata`` (dict of text). Derived, in SI units:
    ``quaternions`` (N, B, 4) parent-relative bone rotations (w first, w >= 0,
    identity for bones that do not rotate), ``translation`` (N, 3) metres,
    ``positions`` (N, B, 3) bone end positions in metres (root at index 0).
    """

    def __init__(self, name: str, skeleton: Skeleton, motion: Motion, fps: float = DEFAULT_FPS,
                 source: str | None = None, metadata: dict | None = None):
        if not (np.isfinite(fps) and fps > 0):
            raise ParameterError(f"frame rate must be a positive number, got {fps!r}", clip=name)
        self.name = name
        self.skeleton = skeleton
        self.motion = motion
        self.fps = float(fps)
        self.source = source
        self.metadata = dict(metadata or {})

    def __repr__(self) -> str:
        return (f"Clip({self.name!r}, frames={self.frames}, fps={self.fps:g}, "
                f"skeleton={self.skeleton.name!r})")

    # ---- sizes -------------------------------------------------------------
    @property
    def frames(self) -> int:
        return self.motion.frames

    def __len__(self) -> int:
        return self.frames

    @property
    def duration(self) -> float:
        """Seconds: frames / fps."""
        return self.frames / self.fps

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the bones, in the order of ``quaternions`` and ``positions``."""
        return self.skeleton.names

    # ---- derived arrays ----------------------------------------------------
    @cached_property
    def quaternions(self) -> np.ndarray:
        return local_quaternions(self.skeleton, self.motion.values, self.motion.layout,
                                 self.motion.angle_unit)

    @cached_property
    def translation(self) -> np.ndarray:
        return root_translation(self.skeleton, self.motion.values, self.motion.layout)

    @cached_property
    def positions(self) -> np.ndarray:
        return forward_kinematics(self.skeleton, self.quaternions, self.translation)

    def states(self, joints="paper", root: str = "heading-free"):
        """Ψ(t) for a joint set: ((N, J, 4) quaternions, joint names)."""
        return states(self.skeleton, self.quaternions, joints, root)

    def mirrored_states(self, joints="paper", root: str = "heading-free"):
        """Ψ*(t), computed at rotation level (works for any skeleton)."""
        q, names = self.states(joints, root)
        return mirror_states(q, mirror_permutation(self.skeleton, names)), names

    # ---- new clips -----------------------------------------------------------
    def _with_values(self, values: np.ndarray, name: str) -> "Clip":
        motion = Motion(values=np.ascontiguousarray(values), layout=self.motion.layout,
                        angle_unit=self.motion.angle_unit, first_frame=1,
                        asf_path=self.motion.asf_path)
        return Clip(name, self.skeleton, motion, self.fps, self.source, self.metadata)

    def mirrored(self) -> "Clip":
        """The mirror image (left and right swapped, reflected through the sagittal
        plane) as AMC channels, so it can be written out. Exact for CMU skeletons."""
        values = mirror_values(self.skeleton, self.motion.values, self.motion.layout)
        return self._with_values(values, self.name + "~mirror")

    def reversed(self) -> "Clip":
        """The clip played backwards."""
        return self._with_values(self.motion.values[::-1], self.name + "~reversed")

    def slice(self, start: int | None = None, stop: int | None = None) -> "Clip":
        """Frames [start, stop), 0-based, like a Python slice (negative counts from the end)."""
        begin, end, _ = slice(start, stop).indices(self.frames)
        if end <= begin:
            raise ParameterError(f"empty slice [{start}, {stop}) of {self.frames} frames",
                                 clip=self.name)
        return self._with_values(self.motion.values[begin:end], f"{self.name}[{begin}:{end}]")

    def __getitem__(self, item) -> "Clip":
        if not isinstance(item, slice) or item.step not in (None, 1):
            raise ParameterError("clips slice by frame ranges, clip[start:stop]", clip=self.name)
        return self.slice(item.start, item.stop)

    # ---- output ------------------------------------------------------------
    def to_amc_text(self) -> str:
        return format_amc(self.motion)

    def write_amc(self, path) -> None:
        write_amc(path, self.motion)


_SKELETONS: dict = {}


def cached_skeleton(asf_path) -> Skeleton:
    """read_asf, remembered by (path, size, mtime): an archive reads many clips
    of one subject, and skeletons are immutable."""
    path = os.path.abspath(os.fspath(asf_path))
    try:
        st = os.stat(path)
    except OSError:
        return read_asf(path)  # raises the proper error
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _SKELETONS:
        if len(_SKELETONS) > 256:
            _SKELETONS.clear()
        _SKELETONS[key] = read_asf(path)
    return _SKELETONS[key]


_SUBJECT = re.compile(r"^(\d+)_")


def find_asf(amc_path) -> Path:
    """The ASF beside an AMC by CMU naming: ``07_01.amc`` -> ``07.asf``."""
    amc = Path(amc_path)
    m = _SUBJECT.match(amc.stem)
    candidates = []
    if m:
        subject = m.group(1)
        candidates += [subject, subject.lstrip("0") or "0", subject.zfill(2)]
    candidates.append(amc.stem)
    folder = amc.parent
    try:
        listing = {p.name.lower(): p for p in folder.iterdir() if p.suffix.lower() == ".asf"}
    except OSError:
        listing = {}
    for stem in dict.fromkeys(candidates):
        if (stem + ".asf") in listing:
            return listing[stem + ".asf"]
    looked = ", ".join(f"{c}.asf" for c in dict.fromkeys(candidates))
    raise NotFoundError(f"no skeleton for this AMC: looked for {looked} beside it; "
                        "name one with --asf", file=os.fspath(amc))


def frame_rate_for(name: str, fps: float | None, metadata: dict | None) -> float:
    """The caller's fps, else the sheet's ``framerate`` for this clip, else 120."""
    if fps is not None:
        return float(fps)
    row = (metadata or {}).get(name) or {}
    if row.get("framerate"):
        return float(row["framerate"])
    return DEFAULT_FPS


def read_clip(amc_path, asf=None, fps: float | None = None, meta=None,
              name: str | None = None) -> Clip:
    """Read a clip from an AMC file.

    ``asf``: a path or a :class:`Skeleton`; found beside the AMC by CMU naming when
    not given. ``fps``: frame rate; when None, the ``framerate`` of the clip's row
    in ``meta`` (a metadata sheet path or its parsed dict), else 120. ``name``
    defaults to the file stem. Raises :class:`~bmsdb.errors.BmsdbError` subclasses.
    """
    amc_path = os.fspath(amc_path)
    if not os.path.exists(amc_path):
        raise NotFoundError("no such AMC file", file=amc_path)
    name = name or Path(amc_path).stem
    if isinstance(asf, Skeleton):
        skeleton = asf
    else:
        skeleton = cached_skeleton(asf if asf is not None else find_asf(amc_path))
    sheet = read_metadata_sheet(meta) if isinstance(meta, (str, os.PathLike)) else meta
    motion = read_amc(amc_path, skeleton)
    row = dict((sheet or {}).get(name) or {})
    return Clip(name, skeleton, motion, frame_rate_for(name, fps, sheet), source=amc_path,
                metadata=row)


#: Metadata sheets a command looks for beside an AMC when no frame rate is given.
SHEETS_BESIDE = ("cmu-mocap-index.tsv", "metadata.tsv")


def sheet_beside(amc_path) -> Path | None:
    """The first of SHEETS_BESIDE in the AMC's folder, if any."""
    folder = Path(amc_path).parent
    return next((folder / n for n in SHEETS_BESIDE if (folder / n).is_file()), None)


def load_clip(ref, *, asf=None, fps: float | None = None, meta=None, store=None) -> Clip:
    """A clip from an AMC path, or else by name from the archive at ``store``.

    What the commands use: without ``fps`` or ``meta``, a metadata sheet beside
    the AMC (SHEETS_BESIDE, e.g. CMU's index) gives the frame rate."""
    path = os.fspath(ref)
    if os.path.exists(path) or path.lower().endswith(".amc") or store is None:
        if fps is None and meta is None and os.path.exists(path):
            meta = sheet_beside(path)
        return read_clip(path, asf=asf, fps=fps, meta=meta)
    try:
        from .archive import Archive
    except ImportError:  # pragma: no cover - the archive layer is part of bmsdb
        raise NotFoundError("no such AMC file", file=path) from None
    if not Archive.exists(store):
        raise NotFoundError(f"no AMC file {path!r}, and no archive at {store!r} to look it up in")
    with Archive.open(store) as archive:
        clip = archive.load_clip(path)
    if fps is not None:
        clip.fps = float(fps)
    return clip


def clip_summary(clip: Clip) -> dict:
    """What ``bmsdb info`` shows, as plain data."""
    return {"clip": clip.name, "frames": clip.frames, "fps": clip.fps,
            "duration_s": round(clip.duration, 6), "height_m": round(clip.skeleton.height, 4),
            "skeleton": clip.skeleton.name, "source": clip.source,
            "joints": list(clip.skeleton.rotating), "bones": list(clip.skeleton.names)}
