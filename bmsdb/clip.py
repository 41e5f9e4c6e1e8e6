"""A clip: one motion on its skeleton, with its frame rate, from any source.

:func:`read_clip` is the public entry point: it picks the reader by the file's
suffix and content (:mod:`bmsdb.io.formats`). A :class:`Clip` is immutable in
spirit: ``mirrored()``, ``reversed()`` and slicing return new clips, and the
derived arrays (quaternions, positions) are computed once, when first asked for.
"""
from __future__ import annotations

import os
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .io.formats import find_asf, format_for, format_named, read_source
from .io.metadata import read_metadata_sheet
from .kinematics import (forward_kinematics, has_joint_translations, joint_translations,
                         local_quaternions, mirror_channel_values, mirror_permutation,
                         mirror_states, root_translation, state_names, states)
from .motion import Motion
from .skeleton import Skeleton

DEFAULT_FPS = 120.0


class Clip:
    """A motion clip.

    Attributes: ``name``, ``skeleton``, ``motion`` (the source's channel values),
    ``fps``, ``source`` (path or None), ``metadata`` (dict of text). Derived, in
    SI units: ``quaternions`` (N, J, 4) parent-relative joint rotations (w first,
    w >= 0, identity for joints that do not rotate), ``translation`` (N, 3) the
    root's, metres, ``positions`` (N, J, 3) joint points in metres (root at
    index 0; an Acclaim bone's point is its end).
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
        """Names of the joints (the file's), in the order of ``quaternions`` and ``positions``."""
        return self.skeleton.names

    @property
    def source_format(self) -> str:
        """The format the skeleton came from (``asf`` for AMC clips, ``bvh``)."""
        return self.skeleton.source_format

    # ---- derived arrays ----------------------------------------------------
    @cached_property
    def quaternions(self) -> np.ndarray:
        return local_quaternions(self.skeleton, self.motion.values, self.motion.layout,
                                 self.motion.angle_unit)

    @cached_property
    def translation(self) -> np.ndarray:
        return root_translation(self.skeleton, self.motion.values, self.motion.layout)

    @cached_property
    def joint_offsets(self) -> np.ndarray | None:
        """(N, J, 3) metres where position channels move joints other than the
        root (BVH rigs), else None (the rest offsets hold)."""
        if not has_joint_translations(self.skeleton):
            return None
        return joint_translations(self.skeleton, self.motion.values, self.motion.layout)

    @cached_property
    def positions(self) -> np.ndarray:
        return forward_kinematics(self.skeleton, self.quaternions, self.translation,
                                  self.joint_offsets)

    def states(self, joints="paper", root: str = "heading-free"):
        """Ψ(t) for a joint set (by role): ((N, K, 4) quaternions, joint names).
        Kept per joint set and root mode, read-only: ingest's spectra, motifs
        and symmetry all ask for them, and a clip's frames never change."""
        key = (joints if isinstance(joints, str) else tuple(joints), root)
        known = self.__dict__.setdefault("_states", {})
        if key not in known:
            names = state_names(self.skeleton, joints, root)
            whole, whole_names = self._whole_states(root)
            q = whole[:, [whole_names.index(n) for n in names]]
            q.flags.writeable = False
            known[key] = (q, names)
        return known[key]

    def _whole_states(self, root: str):
        """The states of every joint a set may name (the rotating ones and the
        root role's), once per treatment of the root: a joint's state does not
        depend on the set around it, so every set is a selection of these (a
        root left out is a column not taken)."""
        treated = "full" if root == "none" else root
        known = self.__dict__.setdefault("_whole_states_by_root", {})
        if root == "none" and known:
            return next(iter(known.values()))
        if treated not in known:
            sk = self.skeleton
            every = tuple(n for n in sk.names if n in sk.rotating or n == sk.roles.get("root"))
            known[treated] = states(self.skeleton, self.quaternions, every, treated)
        return known[treated]

    def mirrored_states(self, joints="paper", root: str = "heading-free"):
        """Ψ*(t), computed at rotation level (works for any skeleton)."""
        q, names = self.states(joints, root)
        return mirror_states(q, mirror_permutation(self.skeleton, names)), names

    # ---- new clips -----------------------------------------------------------
    def _with_values(self, values: np.ndarray, name: str) -> "Clip":
        return Clip(name, self.skeleton, self.motion.with_values(values), self.fps, self.source,
                    self.metadata)

    def mirrored(self) -> "Clip":
        """The mirror image (left and right swapped, reflected through the sagittal
        plane) as channel values of the same skeleton, so it can be written out:
        exact on channels for CMU skeletons, through rotations on other rigs."""
        values = mirror_channel_values(self.skeleton, self.motion.values, self.motion.layout,
                                       self.motion.angle_unit)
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
    def write(self, path, format: str | None = None) -> None:
        """Write the clip in a format (by name, else by the path's suffix)."""
        fmt = format_named(format) if format else format_for(path)
        if fmt.write is None:
            raise ParameterError(f"bmsdb reads {fmt.name} but does not write it")
        fmt.write(path, self)

    def to_amc_text(self) -> str:
        from .io.amc import format_amc
        return format_amc(self.motion)

    def write_amc(self, path) -> None:
        self.write(path, "amc")


def frame_rate_for(name: str, fps: float | None, metadata: dict | None,
                   stated: float | None = None) -> float:
    """The caller's fps, else the sheet's ``framerate`` for this clip, else what
    the file states (BVH), else 120."""
    if fps is not None:
        return float(fps)
    row = (metadata or {}).get(name) or {}
    if row.get("framerate"):
        return float(row["framerate"])
    return float(stated) if stated else DEFAULT_FPS


def read_clip(path, asf=None, fps: float | None = None, meta=None, name: str | None = None,
              **options) -> Clip:
    """Read a clip from a motion file of any format bmsdb knows.

    ``asf``: for AMC, a path or a :class:`Skeleton`, found beside the AMC by CMU
    naming when not given. ``fps``: frame rate; when None, the ``framerate`` of
    the clip's row in ``meta`` (a metadata sheet path or its parsed dict), else
    the file's own (BVH ``Frame Time``), else 120. ``name`` defaults to the file
    stem. Other ``options`` go to the format's reader (BVH: ``unit``, ``up``,
    ``rig``). Raises :class:`~bmsdb.errors.BmsdbError` subclasses.
    """
    path = os.fspath(path)
    read = read_source(path, asf=asf, **options)
    name = name or Path(path).stem
    sheet = read_metadata_sheet(meta) if isinstance(meta, (str, os.PathLike)) else meta
    row = dict((sheet or {}).get(name) or {})
    return Clip(name, read.skeleton, read.motion, frame_rate_for(name, fps, sheet, read.fps),
                source=path, metadata=row)


#: Metadata sheets a command looks for beside a motion file when no frame rate is given.
SHEETS_BESIDE = ("cmu-mocap-index.tsv", "metadata.tsv")


def sheet_beside(path) -> Path | None:
    """The first of SHEETS_BESIDE in the file's folder, if any."""
    folder = Path(path).parent
    return next((folder / n for n in SHEETS_BESIDE if (folder / n).is_file()), None)


def read_clip_with_sheet(path, *, asf=None, fps: float | None = None, meta=None,
                         **options) -> Clip:
    """What the commands use: without ``fps`` or ``meta``, a metadata sheet beside
    the file (SHEETS_BESIDE, e.g. CMU's index) gives the frame rate."""
    if fps is None and meta is None and os.path.exists(os.fspath(path)):
        meta = sheet_beside(path)
    return read_clip(path, asf=asf, fps=fps, meta=meta, **options)


def clip_summary(clip: Clip) -> dict:
    """What ``bmsdb info`` shows, as plain data."""
    sk = clip.skeleton
    return {"clip": clip.name, "frames": clip.frames, "fps": clip.fps,
            "duration_s": round(clip.duration, 6), "height_m": round(sk.height, 4),
            "skeleton": sk.name, "format": sk.source_format, "rig": sk.rig,
            "unit": sk.unit, "up": sk.up, "source": clip.source,
            "joints": list(sk.rotating), "bones": list(sk.names),
            "roles": dict(sk.roles)}


__all__ = ["Clip", "read_clip", "read_clip_with_sheet", "find_asf", "frame_rate_for",
           "sheet_beside", "clip_summary", "DEFAULT_FPS"]
