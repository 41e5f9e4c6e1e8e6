"""The source-neutral motion: channel values per frame, in a skeleton's layout.

A :class:`Motion` keeps the values exactly as the source had them (angles in the
source's unit, translations in its length unit), one column per channel, so a
clip written back reads identically. It knows no file format: ``extras`` holds
what a format's writer needs to give the file back as it was (an AMC's header
comments and ``#!OML:ASF`` line, say), as plain data.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Motion:
    """values: (N, C) float64, columns in ``layout`` order ((joint, channels) per
    joint that has channels); ``angle_unit`` "deg" or "rad"; ``first_frame`` the
    number the source gave its first frame; ``extras`` format-specific plain data."""

    values: np.ndarray
    layout: tuple
    angle_unit: str = "deg"
    first_frame: int = 1
    extras: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return self.values.shape[0]

    def columns(self) -> dict[str, slice]:
        out, col = {}, 0
        for name, dofs in self.layout:
            out[name] = slice(col, col + len(dofs))
            col += len(dofs)
        return out

    def with_values(self, values: np.ndarray) -> "Motion":
        """The same layout and units with other frames (a slice, a mirror, a reversal)."""
        return Motion(values=np.ascontiguousarray(values, dtype=np.float64), layout=self.layout,
                      angle_unit=self.angle_unit, first_frame=1, extras=dict(self.extras))

    # AMC's header fields, kept as extras so the model stays format-free
    @property
    def asf_path(self) -> str | None:
        return self.extras.get("asf_header")

    @property
    def comments(self) -> list[str]:
        return list(self.extras.get("comments", []))
