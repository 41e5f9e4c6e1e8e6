"""Compiled local reading of the pose footing (numba): each segment as a swing
in the frame of the part it hangs from, the trunk's frames levelled (:func:`bmsdb.poses.local_poses`, which
states the rule; tests/naive_local_poses.py writes it out with matrices)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def local_poses(q, level, order, parent, rest, flat, out):  # pragma: no cover - compiled
    """q (N, J, 4) as stored; level (L,) the trunk slots whose frames are levelled
    before limbs are read in them; order (S,) segment slots, parents first;
    parent (S,) the slot whose frame each is read in; rest (S, 3) T-pose
    directions; flat (S, 3) the turn axis for a segment pointing opposite its
    rest direction; out (N, J, 4) filled in place (slots not in order copied), w >= 0."""
    n, joints = q.shape[0], q.shape[1]
    frame = np.empty(4 * joints)
    for f in range(n):
        for j in range(joints):
            for c in range(4):
                out[f, j, c] = q[f, j, c]
                frame[4 * j + c] = q[f, j, c]
        for t in range(level.shape[0]):
            # a trunk frame levelled: turned about its own left axis until its up
            # is as near the vertical as that axis allows (R·Rx(φ), φ from R's row y)
            j = level[t]
            w, a, b, c = q[f, j, 0], q[f, j, 1], q[f, j, 2], q[f, j, 3]
            phi = math.atan2(2.0 * (b * c - w * a), 1.0 - 2.0 * (a * a + c * c))
            ch, sh = math.cos(0.5 * phi), math.sin(0.5 * phi)
            frame[4 * j] = w * ch - a * sh
            frame[4 * j + 1] = w * sh + a * ch
            frame[4 * j + 2] = b * ch + c * sh
            frame[4 * j + 3] = c * ch - b * sh
        for s in range(order.shape[0]):
            k = order[s]
            p = parent[s]
            rx, ry, rz = rest[s, 0], rest[s, 1], rest[s, 2]
            # the segment's direction where the stored swing turns it
            w, a, b, c = q[f, k, 0], q[f, k, 1], q[f, k, 2], q[f, k, 3]
            tx, ty, tz = 2.0 * (b * rz - c * ry), 2.0 * (c * rx - a * rz), 2.0 * (a * ry - b * rx)
            dx = rx + w * tx + b * tz - c * ty
            dy = ry + w * ty + c * tx - a * tz
            dz = rz + w * tz + a * ty - b * tx
            # ... seen from the parent's frame (turned by the frame's inverse)
            fw, fx, fy, fz = frame[4 * p], frame[4 * p + 1], frame[4 * p + 2], frame[4 * p + 3]
            a, b, c = -fx, -fy, -fz
            tx, ty, tz = 2.0 * (b * dz - c * dy), 2.0 * (c * dx - a * dz), 2.0 * (a * dy - b * dx)
            lx = dx + fw * tx + b * tz - c * ty
            ly = dy + fw * ty + c * tx - a * tz
            lz = dz + fw * tz + a * ty - b * tx
            norm = math.sqrt(lx * lx + ly * ly + lz * lz)
            if norm > 1e-12:
                lx, ly, lz = lx / norm, ly / norm, lz / norm
            # the shortest rotation from rest to l
            sw = 1.0 + rx * lx + ry * ly + rz * lz
            sx, sy, sz = ry * lz - rz * ly, rz * lx - rx * lz, rx * ly - ry * lx
            if sw < 1e-9:
                sw, sx, sy, sz = 0.0, flat[s, 0], flat[s, 1], flat[s, 2]
            norm = math.sqrt(sw * sw + sx * sx + sy * sy + sz * sz)
            sw, sx, sy, sz = sw / norm, sx / norm, sy / norm, sz / norm
            out[f, k, 0], out[f, k, 1], out[f, k, 2], out[f, k, 3] = sw, sx, sy, sz
            # the segment's own frame: the parent's, turned by the swing
            frame[4 * k] = fw * sw - fx * sx - fy * sy - fz * sz
            frame[4 * k + 1] = fw * sx + fx * sw + fy * sz - fz * sy
            frame[4 * k + 2] = fw * sy - fx * sz + fy * sw + fz * sx
            frame[4 * k + 3] = fw * sz + fx * sy - fy * sx + fz * sw
