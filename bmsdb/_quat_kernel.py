"""Compiled composition of AMC Euler channels into bone quaternions (numba).

For bones whose dofs are a subsequence of rx, ry, rz: q = (w, C·v) with
(w, v) = qz·qy·qx from half angles. One pass, no temporaries; the numpy code
in :mod:`bmsdb.kinematics` is the general path and the reference.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def compose_xyz(values, cols, bones, axis, scale, out):  # pragma: no cover - compiled
    """values (N, C); cols (b, 3) channel per axis or −1; bones (b,) output index;
    axis (B, 3, 3) axis matrices; out (N, B, 4) filled in place, w >= 0."""
    n = values.shape[0]
    for f in range(n):
        for j in range(bones.shape[0]):
            cx = 1.0
            sx = 0.0
            cy = 1.0
            sy = 0.0
            cz = 1.0
            sz = 0.0
            if cols[j, 0] >= 0:
                h = 0.5 * scale * values[f, cols[j, 0]]
                cx = math.cos(h)
                sx = math.sin(h)
            if cols[j, 1] >= 0:
                h = 0.5 * scale * values[f, cols[j, 1]]
                cy = math.cos(h)
                sy = math.sin(h)
            if cols[j, 2] >= 0:
                h = 0.5 * scale * values[f, cols[j, 2]]
                cz = math.cos(h)
                sz = math.sin(h)
            a0 = cy * cx
            a1 = cy * sx
            a2 = cx * sy
            a3 = -sx * sy
            w = cz * a0 - sz * a3
            x = cz * a1 - sz * a2
            y = cz * a2 + sz * a1
            z = cz * a3 + sz * a0
            b = bones[j]
            if w < 0.0:
                w, x, y, z = -w, -x, -y, -z
            out[f, b, 0] = w
            out[f, b, 1] = axis[b, 0, 0] * x + axis[b, 0, 1] * y + axis[b, 0, 2] * z
            out[f, b, 2] = axis[b, 1, 0] * x + axis[b, 1, 1] * y + axis[b, 1, 2] * z
            out[f, b, 3] = axis[b, 2, 0] * x + axis[b, 2, 1] * y + axis[b, 2, 2] * z
