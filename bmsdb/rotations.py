"""Rotations: Euler angles, matrices and unit quaternions (pure array code).

Conventions (DESIGN.md §2): column vectors, rotations about fixed axes applied in
the order written, so ``"xyz"`` angles ``(a, b, c)`` give ``Rz(c)·Ry(b)·Rx(a)``.
Quaternions are ``(w, x, y, z)``, Hamilton product, and q ≡ −q; functions that
return quaternions pick the sign with ``w >= 0``.
"""
from __future__ import annotations

import numpy as np

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
#: Reflection through the sagittal plane x = 0 (the lateral axis is X in CMU data).
SAGITTAL = np.diag([-1.0, 1.0, 1.0])


def axis_rotation_matrix(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices about one coordinate axis.

    angle_rad: (...,) radians -> (..., 3, 3).
    """
    angle_rad = np.asarray(angle_rad, dtype=np.float64)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.zeros(angle_rad.shape + (3, 3))
    i = _AXIS_INDEX[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., k, j] = s
    out[..., j, k] = -s
    return out


def euler_to_matrix(angles_rad: np.ndarray, order: str) -> np.ndarray:
    """Fixed-axis Euler angles to matrices; the first axis of ``order`` acts first.

    angles_rad: (..., len(order)) -> (..., 3, 3). An empty order gives identities.
    """
    angles_rad = np.asarray(angles_rad, dtype=np.float64)
    shape = angles_rad.shape[:-1]
    out = np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
    for n, axis in enumerate(order.lower()):
        out = axis_rotation_matrix(axis, angles_rad[..., n]) @ out
    return out


def axis_quaternion(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Quaternions of rotations about one coordinate axis. (...,) -> (..., 4)."""
    half = 0.5 * np.asarray(angle_rad, dtype=np.float64)
    out = np.zeros(half.shape + (4,))
    out[..., 0] = np.cos(half)
    out[..., 1 + _AXIS_INDEX[axis]] = np.sin(half)
    return out


def euler_to_quaternion(angles_rad: np.ndarray, order: str) -> np.ndarray:
    """Fixed-axis Euler angles to unit quaternions (not sign-canonicalised).

    angles_rad: (..., len(order)) -> (..., 4).
    """
    angles_rad = np.asarray(angles_rad, dtype=np.float64)
    out = np.zeros(angles_rad.shape[:-1] + (4,))
    out[..., 0] = 1.0
    for n, axis in enumerate(order.lower()):
        out = quaternion_multiply(axis_quaternion(axis, angles_rad[..., n]), out)
    return out


def quaternion_multiply(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Hamilton product q·p. (..., 4), (..., 4) -> (..., 4), broadcasting."""
    q = np.asarray(q, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(q, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(p, -1, 0)
    return np.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ], axis=-1)


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> (w, −x, −y, −z): the inverse of a unit quaternion. (..., 4)."""
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., 1:] *= -1.0
    return out


def canonical_sign(q: np.ndarray) -> np.ndarray:
    """Flip each quaternion so that w >= 0 (ties at w = 0 broken by the first
    non-zero vector component being positive). (..., 4) -> (..., 4)."""
    q = np.array(q, dtype=np.float64, copy=True)
    flip = q[..., 0] < 0
    tie = q[..., 0] == 0
    if np.any(tie):
        v = q[..., 1:]
        first = np.take_along_axis(v, np.argmax(v != 0, axis=-1)[..., None], -1)[..., 0]
        flip |= tie & (first < 0)
    q[flip] *= -1.0
    return q


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions to rotation matrices. (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = np.moveaxis(q, -1, 0)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Rotation matrices to unit quaternions by Shepperd's method, w >= 0.

    Picks the largest of (trace, m00, m11, m22) as the pivot, so the square
    root is never taken of a small number: stable at 180° where the naive
    ``w = sqrt(1 + trace)/2`` loses all precision. (..., 3, 3) -> (..., 4).
    """
    m = np.asarray(m, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    pivots = np.stack([trace, m00, m11, m22], axis=-1)
    choice = np.argmax(pivots, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    for case in range(4):
        sel = choice == case
        if not np.any(sel):
            continue
        a = m[sel]
        if case == 0:
            r = np.sqrt(1.0 + a[:, 0, 0] + a[:, 1, 1] + a[:, 2, 2])
            s = 0.5 / r
            vals = (0.5 * r, (a[:, 2, 1] - a[:, 1, 2]) * s,
                    (a[:, 0, 2] - a[:, 2, 0]) * s, (a[:, 1, 0] - a[:, 0, 1]) * s)
        elif case == 1:
            r = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2])
            s = 0.5 / r
            vals = ((a[:, 2, 1] - a[:, 1, 2]) * s, 0.5 * r,
                    (a[:, 0, 1] + a[:, 1, 0]) * s, (a[:, 0, 2] + a[:, 2, 0]) * s)
        elif case == 2:
            r = np.sqrt(1.0 - a[:, 0, 0] + a[:, 1, 1] - a[:, 2, 2])
            s = 0.5 / r
            vals = ((a[:, 0, 2] - a[:, 2, 0]) * s, (a[:, 0, 1] + a[:, 1, 0]) * s,
                    0.5 * r, (a[:, 1, 2] + a[:, 2, 1]) * s)
        else:
            r = np.sqrt(1.0 - a[:, 0, 0] - a[:, 1, 1] + a[:, 2, 2])
            s = 0.5 / r
            vals = ((a[:, 1, 0] - a[:, 0, 1]) * s, (a[:, 0, 2] + a[:, 2, 0]) * s,
                    (a[:, 1, 2] + a[:, 2, 1]) * s, 0.5 * r)
        q[sel] = np.stack(vals, axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return canonical_sign(q)


def quaternion_angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in radians, in [0, π], of unit quaternions. (..., 4) -> (...,)."""
    w = np.clip(np.abs(np.asarray(q)[..., 0]), 0.0, 1.0)
    return 2.0 * np.arccos(w)


def mirror_quaternion(q: np.ndarray) -> np.ndarray:
    """Reflect rotations through the sagittal plane: ``S·R·S`` with S = diag(−1, 1, 1).

    As a quaternion (w, x, y, z) -> (w, x, −y, −z); this is not the conjugate.
    (..., 4) -> (..., 4).
    """
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., 2:] *= -1.0
    return out


def heading_twist(q: np.ndarray) -> np.ndarray:
    """The twist of q about the vertical axis Y (swing-twist decomposition q = t·s).

    Singular only for a swing of exactly 180° (upside down), where w = y = 0;
    there the heading is taken as zero. (..., 4) -> (..., 4).
    """
    q = np.asarray(q, dtype=np.float64)
    t = np.zeros_like(q)
    t[..., 0] = q[..., 0]
    t[..., 2] = q[..., 2]
    norm = np.linalg.norm(t, axis=-1, keepdims=True)
    degenerate = norm[..., 0] < 1e-12
    t = np.where(norm > 1e-12, t / np.where(norm > 1e-12, norm, 1.0), 0.0)
    t[degenerate, 0] = 1.0
    return t


def remove_heading(q: np.ndarray) -> np.ndarray:
    """The swing of q: q with its twist about Y removed, t⁻¹·q. (..., 4) -> (..., 4)."""
    return quaternion_multiply(quaternion_conjugate(heading_twist(q)), q)


def heading_angle(q: np.ndarray) -> np.ndarray:
    """Heading (twist about +Y) in radians, in (−π, π]. (..., 4) -> (...,)."""
    t = heading_twist(q)
    return 2.0 * np.arctan2(t[..., 2], t[..., 0])


def _permutation_parity(i: int, j: int, k: int) -> float:
    return 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0


def matrix_to_euler(m: np.ndarray, product_order: str) -> np.ndarray:
    """Rotation matrices to Tait–Bryan angles in radians for
    ``R = R_a(α)·R_b(β)·R_c(γ)``, ``product_order`` = "abc" (three distinct axes,
    the product left to right; BVH's ``Zrotation Xrotation Yrotation`` is "zxy").
    At gimbal lock (|β| = 90°) γ is taken as 0. (..., 3, 3) -> (..., 3) (α, β, γ).
    """
    m = np.asarray(m, dtype=np.float64)
    order = product_order.lower()
    if len(order) != 3 or set(order) != set("xyz"):
        raise ValueError(f"a Tait-Bryan order names x, y and z once each, not {product_order!r}")
    i, j, k = (_AXIS_INDEX[a] for a in order)
    s = _permutation_parity(i, j, k)
    sin_b = np.clip(s * m[..., i, k], -1.0, 1.0)
    beta = np.arcsin(sin_b)
    locked = np.abs(sin_b) > 1.0 - 1e-12
    alpha = np.arctan2(-s * m[..., j, k], m[..., k, k])
    gamma = np.arctan2(-s * m[..., i, j], m[..., i, i])
    if np.any(locked):  # only α + γ (or α − γ) is defined: put it all in α
        alpha_locked = np.arctan2(s * m[..., k, j], m[..., j, j])
        alpha = np.where(locked, alpha_locked, alpha)
        gamma = np.where(locked, 0.0, gamma)
    return np.stack([alpha, beta, gamma], axis=-1)
