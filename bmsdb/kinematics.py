"""Kinematics over AMC channel values: bone rotations, quaternions, forward
kinematics and the mirror image (pure array code; shapes in each docstring).

N frames, B bones of the skeleton (``skeleton.names``, root at 0), C channels
(the AMC layout), J joints of a joint set.
"""
from __future__ import annotations

import numpy as np

from .errors import ParameterError, SkeletonError
from .rotations import (SAGITTAL, canonical_sign, euler_to_quaternion, mirror_quaternion,
                        quaternion_conjugate, quaternion_multiply, quaternion_to_matrix,
                        remove_heading)
from .skeleton import ROTATION_DOFS, Skeleton

ROOT_MODES = ("heading-free", "full", "none")


def _columns(layout):
    col = 0
    for name, dofs in layout:
        yield name, dofs, col
        col += len(dofs)


def local_quaternions(skeleton: Skeleton, values: np.ndarray, layout,
                      angle_unit: str = "deg") -> np.ndarray:
    """Parent-relative bone rotations ``L = C·M·Cᵀ`` as unit quaternions, w >= 0.

    values: (N, C) AMC values -> (N, B, 4); bones without rotation dofs get the
    identity. ``M`` applies the dof rotations in the order the dofs are listed.
    Composed from half-angle quaternions, so no extraction step can lose 180°;
    conjugating by C is ``(w, C·v)``, the vector part turned into the rest frame.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    scale = np.pi / 180.0 if angle_unit == "deg" else 1.0
    # Bones whose dofs are a subsequence of rx, ry, rz (all CMU bones) share one
    # compiled Rz·Ry·Rx; a missing dof is a zero angle, i.e. the identity.
    xyz_cols, xyz_bones, other = [], [], []
    for name, dofs, col in _columns(layout):
        rot = [(k, d) for k, d in enumerate(dofs) if d in ROTATION_DOFS]
        if not rot:
            continue
        axes = [d for _, d in rot]
        if axes == sorted(axes):
            cols = [-1, -1, -1]
            for k, d in rot:
                cols["xyz".index(d[1])] = col + k
            xyz_cols.append(cols)
            xyz_bones.append(skeleton.index[name])
        else:
            other.append((skeleton.index[name], [col + k for k, _ in rot],
                          "".join(d[1] for _, d in rot)))
    out = np.zeros((n, len(skeleton.names), 4))
    out[..., 0] = 1.0
    if xyz_bones:
        from ._quat_kernel import compose_xyz
        compose_xyz(np.ascontiguousarray(values), np.array(xyz_cols, dtype=np.int64),
                    np.array(xyz_bones, dtype=np.int64), skeleton.axis_matrices, scale, out)
    if other:
        m = np.zeros((n, len(other), 4))
        for j, (b, cols, order) in enumerate(other):
            m[:, j] = euler_to_quaternion(values[:, cols] * scale, order)
        idx = [b for b, _, _ in other]
        c = skeleton.axis_matrices[idx]
        out[:, idx, 0] = m[..., 0]
        for i in range(3):  # conjugating by C is (w, C·v)
            out[:, idx, 1 + i] = (c[:, i, 0] * m[..., 1] + c[:, i, 1] * m[..., 2]
                                  + c[:, i, 2] * m[..., 3])
        negative = out[..., 0] < 0
        out[negative] *= -1.0
    return out


def root_translation(skeleton: Skeleton, values: np.ndarray, layout) -> np.ndarray:
    """Root translation in metres. values: (N, C) -> (N, 3)."""
    values = np.asarray(values, dtype=np.float64)
    out = np.zeros((values.shape[0], 3))
    for name, dofs, col in _columns(layout):
        if name == "root":
            for k, d in enumerate(dofs):
                if d in ("tx", "ty", "tz"):
                    out[:, "xyz".index(d[1])] = values[:, col + k]
    return out * skeleton.metres_per_unit


def forward_kinematics(skeleton: Skeleton, local_q: np.ndarray,
                       translation_m: np.ndarray) -> np.ndarray:
    """Bone end positions in metres (root: its translation).

    local_q: (N, B, 4), translation_m: (N, 3) -> (N, B, 3).
    ``W_root = L_root``, ``W_k = W_parent·L_k``, ``end_k = end_parent + W_k·offset_k``.
    """
    local = quaternion_to_matrix(local_q)
    n, b = local_q.shape[:2]
    world = np.empty((n, b, 3, 3))
    pos = np.empty((n, b, 3))
    world[:, 0] = local[:, 0]
    pos[:, 0] = translation_m
    offsets = skeleton.offsets
    for k in range(1, b):
        p = skeleton.parents[k]
        world[:, k] = world[:, p] @ local[:, k]
        pos[:, k] = pos[:, p] + world[:, k] @ offsets[k]
    return pos


def states(skeleton: Skeleton, local_q: np.ndarray, joints="paper",
           root: str = "heading-free") -> tuple[np.ndarray, tuple[str, ...]]:
    """The state Ψ(t): quaternions of a joint set.

    local_q: (N, B, 4) -> ((N, J, 4), joint names). ``root``: ``heading-free``
    drops the root's twist about the vertical axis, ``full`` keeps it (the
    paper), ``none`` leaves the root out.
    """
    if root not in ROOT_MODES:
        raise ParameterError(f"unknown root mode {root!r}; choose one of {', '.join(ROOT_MODES)}")
    names = skeleton.joint_set(joints)
    if root == "none":
        names = tuple(n for n in names if n != "root")
        if not names:
            raise ParameterError("the joint set is only the root, and root mode is 'none'")
    q = local_q[:, [skeleton.index[n] for n in names]]
    if root == "heading-free" and "root" in names:
        q = q.copy()
        r = names.index("root")
        q[:, r] = canonical_sign(remove_heading(q[:, r]))
    return q, names


def mirror_permutation(skeleton: Skeleton, names) -> np.ndarray:
    """Index array p with ``mirrored[:, j] = reflect(states[:, p[j]])``: each joint
    takes its left/right twin's rotation. Raises when a twin is not in the set."""
    index = {n: k for k, n in enumerate(names)}
    perm = []
    for n in names:
        twin = skeleton.twin(n)
        if twin not in index:
            raise ParameterError(f"joint set has {n!r} but not its twin {twin!r}; "
                                 "a mirror image needs both")
        perm.append(index[twin])
    return np.array(perm, dtype=np.intp)


def mirror_states(q: np.ndarray, permutation: np.ndarray) -> np.ndarray:
    """The mirror image Ψ*: swap twins, reflect each rotation through the sagittal
    plane ``(w, x, y, z) -> (w, x, −y, −z)``. q: (N, J, 4) -> (N, J, 4)."""
    return mirror_quaternion(q[:, permutation])


def mirror_positions(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Mirrored positions with names swapped: ``P*[k] = S·P[twin(k)]``. (N, B, 3)."""
    return positions[:, skeleton.twin_index] @ SAGITTAL


def mirror_values(skeleton: Skeleton, values: np.ndarray, layout) -> np.ndarray:
    """The mirror image on AMC channels: swap l/r bone columns, negate ry and rz
    (and the root's tx). Exact only for skeletons whose twin axes satisfy
    ``C_r = S·C_l·S`` (all CMU skeletons); refuses others. (N, C) -> (N, C)."""
    if not skeleton.channel_mirror_exact():
        worst = max(skeleton.mirror_asymmetry().items(), key=lambda kv: kv[1])
        raise SkeletonError(
            f"skeleton {skeleton.name!r} is not left/right symmetric in its axes "
            f"(bone {worst[0]} differs by {worst[1]:.3g}); mirror its states "
            "with mirror_states instead of its AMC channels")
    values = np.asarray(values, dtype=np.float64)
    cols = {name: (dofs, col) for name, dofs, col in _columns(layout)}
    out = np.empty_like(values)
    for name, (dofs, col) in cols.items():
        twin_dofs, twin_col = cols[skeleton.twin(name)]
        for k, d in enumerate(dofs):
            src = values[:, twin_col + k]
            flip = d in ("ry", "rz") or (name == "root" and d == "tx")
            out[:, col + k] = -src if flip else src
    return out
