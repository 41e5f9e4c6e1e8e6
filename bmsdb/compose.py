"""Composing clips at the level of AMC channels: concatenation with a continuous
root path, holding a pose. Used to build motif ground truth and, later, motion
graph walks. Clips in, clip out; nothing is read or written here.
"""
from __future__ import annotations

import numpy as np

from .clip import Clip
from .errors import ParameterError
from .motion import Motion


def _translation_columns(clip: Clip) -> dict[str, int]:
    cols = {}
    col = 0
    for name, dofs in clip.motion.layout:
        for k, d in enumerate(dofs):
            if name == "root" and d in ("tx", "tz"):
                cols[d] = col + k
        col += len(dofs)
    return cols


def concatenate(parts: list[Clip], name: str = "composed", continuous_root: bool = True) -> Clip:
    """Play clips one after another on the first clip's skeleton.

    With ``continuous_root`` each part's horizontal root path (tx, tz) is shifted
    to start where the previous part ended, so the root does not jump; its height
    and all rotations are kept exactly. All parts need the same channel layout.
    """
    if not parts:
        raise ParameterError("nothing to concatenate")
    first = parts[0]
    for p in parts[1:]:
        if p.motion.layout != first.motion.layout or p.motion.angle_unit != first.motion.angle_unit:
            raise ParameterError(f"clip {p.name!r} has other channels than {first.name!r}",
                                 clip=p.name)
        if p.fps != first.fps:
            raise ParameterError(f"clip {p.name!r} runs at {p.fps:g} fps, {first.name!r} at "
                                 f"{first.fps:g}", clip=p.name)
    cols = _translation_columns(first)
    blocks = []
    for part in parts:
        values = part.motion.values.copy()
        if continuous_root and blocks:
            for c in cols.values():
                values[:, c] += blocks[-1][-1, c] - values[0, c]
        blocks.append(values)
    motion = Motion(values=np.concatenate(blocks), layout=first.motion.layout,
                    angle_unit=first.motion.angle_unit, extras=dict(first.motion.extras))
    return Clip(name, first.skeleton, motion, first.fps, None, {})


def hold(clip: Clip, frame: int, frames: int, name: str | None = None) -> Clip:
    """A clip of ``frames`` copies of one frame of ``clip`` (a held pose)."""
    if not 0 <= frame < clip.frames or frames < 1:
        raise ParameterError(f"cannot hold frame {frame} for {frames} frames", clip=clip.name)
    values = np.repeat(clip.motion.values[frame:frame + 1], frames, axis=0)
    motion = Motion(values=values, layout=clip.motion.layout, angle_unit=clip.motion.angle_unit,
                    extras=dict(clip.motion.extras))
    return Clip(name or f"{clip.name}@{frame}x{frames}", clip.skeleton, motion, clip.fps)


def retime(clip: Clip, tempo: float, name: str | None = None) -> Clip:
    """The clip played ``tempo`` times as fast (0.8: slower and longer), resampled
    at its own frame rate. Angle channels are unwrapped before linear
    interpolation so a wrap from +180° to −180° does not sweep through 0°."""
    if not (np.isfinite(tempo) and 0.1 <= tempo <= 10):
        raise ParameterError(f"tempo must be between 0.1 and 10, got {tempo!r}", clip=clip.name)
    values = clip.motion.values
    n = values.shape[0]
    count = max(2, int(round((n - 1) / tempo)) + 1)
    t = np.linspace(0, n - 1, count)
    turn = 360.0 if clip.motion.angle_unit == "deg" else 2 * np.pi
    out = np.empty((count, values.shape[1]))
    col = 0
    for name_, dofs in clip.motion.layout:
        for k, d in enumerate(dofs):
            v = values[:, col + k]
            if d.startswith("r"):
                v = np.unwrap(v, period=turn)
            out[:, col + k] = np.interp(t, np.arange(n), v)
        col += len(dofs)
    motion = Motion(values=out, layout=clip.motion.layout, angle_unit=clip.motion.angle_unit,
                    extras=dict(clip.motion.extras))
    return Clip(name or f"{clip.name}@{tempo:g}x", clip.skeleton, motion, clip.fps)
