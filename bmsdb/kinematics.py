"""Kinematics over channel values of any rig: joint rotations, quaternions,
forward kinematics, the mirror image and the states Ψ(t) (pure array code;
shapes in each docstring).

N frames, J joints of the skeleton (``skeleton.names``, root at 0), C channels
(the motion's layout), K joints of a joint set.
"""
from __future__ import annotations

import numpy as np

from .errors import ParameterError, SkeletonError
from .rotations import (axis_quaternion, canonical_sign, matrix_to_euler, matrix_to_quaternion,
                        mirror_quaternion, quaternion_conjugate, quaternion_multiply,
                        quaternion_to_matrix, remove_heading)
from .skeleton import ROTATION_CHANNELS, TRANSLATION_CHANNELS, WORLD_SAGITTAL, Skeleton

ROOT_MODES = ("heading-free", "full", "none")
SAGITTAL = WORLD_SAGITTAL


def channel_layout(skeleton: Skeleton) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The channels of a skeleton: (joint, channels) for every joint that has
    any, in skeleton order, root first."""
    return tuple((name, ch) for name, ch in zip(skeleton.names, skeleton.channels) if ch)


def _columns(layout):
    col = 0
    for name, dofs in layout:
        yield name, dofs, col
        col += len(dofs)


def _angle_scale(angle_unit: str) -> float:
    return np.pi / 180.0 if angle_unit == "deg" else 1.0


def local_quaternions(skeleton: Skeleton, values: np.ndarray, layout,
                      angle_unit: str = "deg") -> np.ndarray:
    """Parent-relative joint rotations ``L = C·E·Cᵀ`` as unit quaternions, w >= 0.

    values: (N, C) channel values -> (N, J, 4); joints without rotation channels
    get the identity. ``E`` is the product of the joint's axis rotations in its
    ``rotation_order`` (left to right). Composed from half-angle quaternions, so
    no extraction step can lose 180°; conjugating by C is ``(w, C·v)``.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    scale = _angle_scale(angle_unit)
    # Joints whose product is a subsequence of Rz·Ry·Rx (every Acclaim bone) share
    # one compiled kernel; a missing channel is a zero angle, i.e. the identity.
    xyz_cols, xyz_joints, other = [], [], []
    for name, dofs, col in _columns(layout):
        k = skeleton.index[name]
        rot = {d[1]: col + i for i, d in enumerate(dofs) if d in ROTATION_CHANNELS}
        if not rot:
            continue
        order = skeleton.rotation_orders[k]
        if "".join(sorted(order, reverse=True)) == order:
            xyz_cols.append([rot.get(a, -1) for a in "xyz"])
            xyz_joints.append(k)
        else:
            other.append((k, [rot[a] for a in order], order))
    out = np.zeros((n, len(skeleton.names), 4))
    out[..., 0] = 1.0
    if xyz_joints:
        from ._quat_kernel import compose_xyz
        compose_xyz(np.ascontiguousarray(values), np.array(xyz_cols, dtype=np.int64),
                    np.array(xyz_joints, dtype=np.int64), skeleton.axes, scale, out)
    _compose_other(skeleton, values, scale, other, out)
    _turn_root_into_world(skeleton, out)
    return out


def _turn_root_into_world(skeleton: Skeleton, q: np.ndarray) -> None:
    """A Z-up source's root rotation turned Y-up: ``L_root ← world·L_root`` (in place)."""
    if not np.array_equal(skeleton.world, np.eye(3)):
        w = matrix_to_quaternion(skeleton.world[None])[0]
        q[:, 0] = canonical_sign(quaternion_multiply(w[None], q[:, 0]))


def _compose_other(skeleton, values, scale, other, out) -> None:
    """The joints of other orders, those of one order composed together (a rig
    such as Bandai-Namco's has 20 joints of one order: three products, not 60)."""
    n = values.shape[0]
    by_order: dict[str, list] = {}
    for k, cols, order in other:
        by_order.setdefault(order, []).append((k, cols))
    for order, joints in by_order.items():
        ks = [k for k, _ in joints]
        cols = np.array([c for _, c in joints])           # (G, len(order))
        e = np.zeros((n, len(ks), 4))
        e[..., 0] = 1.0
        for i, axis in enumerate(order):  # the product left to right
            e = quaternion_multiply(e, axis_quaternion(axis, values[:, cols[:, i]] * scale))
        c = skeleton.axes[ks]                               # (G, 3, 3)
        q = np.concatenate([e[..., :1], np.einsum("gij,ngj->ngi", c, e[..., 1:])], axis=-1)
        q[q[..., 0] < 0] *= -1.0  # conjugating by C is (w, C·v); w >= 0
        out[:, ks] = q


def joint_translations(skeleton: Skeleton, values: np.ndarray, layout) -> np.ndarray:
    """Each joint's offset in metres per frame: its rest offset, replaced by its
    position channels where it has any (BVH rigs put them on any joint; the
    root's are its trajectory). values: (N, C) -> (N, J, 3)."""
    values = np.asarray(values, dtype=np.float64)
    out = np.broadcast_to(skeleton.offsets, (values.shape[0],) + skeleton.offsets.shape).copy()
    for name, dofs, col in _columns(layout):
        k = skeleton.index[name]
        for i, d in enumerate(dofs):
            if d in TRANSLATION_CHANNELS:
                out[:, k, "xyz".index(d[1])] = values[:, col + i] * skeleton.metres_per_unit
    return out


def root_translation(skeleton: Skeleton, values: np.ndarray, layout) -> np.ndarray:
    """The file root's translation in metres. values: (N, C) -> (N, 3)."""
    values = np.asarray(values, dtype=np.float64)
    out = np.zeros((values.shape[0], 3))
    for name, dofs, col in _columns(layout):
        if skeleton.index[name] == 0:
            for k, d in enumerate(dofs):
                if d in TRANSLATION_CHANNELS:
                    out[:, "xyz".index(d[1])] = values[:, col + k]
    return (out * skeleton.metres_per_unit) @ skeleton.world.T


def has_joint_translations(skeleton: Skeleton) -> bool:
    """Whether any joint but the root carries position channels."""
    return any(c in TRANSLATION_CHANNELS for ch in skeleton.channels[1:] for c in ch)


def global_rotations(skeleton: Skeleton, local_q: np.ndarray) -> np.ndarray:
    """World rotation matrices ``W_k = W_parent·L_k``. (N, J, 4) -> (N, J, 3, 3)."""
    local = quaternion_to_matrix(local_q)
    world = np.empty_like(local)
    world[:, 0] = local[:, 0]
    for k in range(1, local.shape[1]):
        world[:, k] = world[:, skeleton.parents[k]] @ local[:, k]
    return world


def forward_kinematics(skeleton: Skeleton, local_q: np.ndarray, translation_m: np.ndarray,
                       joint_offsets: np.ndarray | None = None) -> np.ndarray:
    """Joint points in metres (the root: its translation).

    local_q: (N, J, 4), translation_m: (N, 3) the root's, joint_offsets: (N, J, 3)
    per-frame offsets where position channels move joints (default: the rest
    offsets) -> (N, J, 3). ``W_root = L_root``, ``W_k = W_parent·L_k``,
    ``p_k = p_parent + W·offset_k`` with W the parent's frame (BVH) or the
    joint's own (Acclaim), as ``skeleton.offset_frame`` says.
    """
    world = global_rotations(skeleton, local_q)
    n, j = local_q.shape[:2]
    pos = np.empty((n, j, 3))
    pos[:, 0] = translation_m
    own = skeleton.offset_frame == "own"
    for k in range(1, j):
        p = skeleton.parents[k]
        frame = world[:, k] if own else world[:, p]
        if joint_offsets is None:
            pos[:, k] = pos[:, p] + frame @ skeleton.offsets[k]
        else:
            pos[:, k] = pos[:, p] + np.einsum("nab,nb->na", frame, joint_offsets[:, k])
    return pos


def joint_centres(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Where each joint turns: its own point (BVH) or, for a bone that moves its
    own segment (Acclaim), where the bone starts — its parent's end; the root
    its own point. (N, J, 3) -> (N, J, 3)."""
    if skeleton.offset_frame == "parent":
        return positions
    return positions[:, np.maximum(skeleton.parents, 0)]


# ---- the mirror image ------------------------------------------------------------
def _reflection_quaternions(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """n_j = quat(−M_j) per joint and n_parent per joint (the root's parent is the
    world's sagittal plane): (J, 4), (J, 4)."""
    own = matrix_to_quaternion(-skeleton.reflections)
    world = matrix_to_quaternion(-WORLD_SAGITTAL[None])[0]
    parent = np.array([world if p < 0 else own[p] for p in skeleton.parents])
    return own, parent


def mirror_rotations(skeleton: Skeleton, local_q: np.ndarray) -> np.ndarray:
    """The mirror image of local rotations on any rig: twins swapped and each
    reflected, ``L*_j = M_parentᵀ·L_twin(j)·M_j``, in quaternions
    ``q*_j = conj(n_parent)·q_twin(j)·n_j`` with n = quat(−M). (N, J, 4) -> (N, J, 4)."""
    own, parent = _reflection_quaternions(skeleton)
    q = local_q[:, skeleton.twins]
    return canonical_sign(quaternion_multiply(quaternion_multiply(
        quaternion_conjugate(parent)[None], q), own[None]))


def mirror_joint_offsets(skeleton: Skeleton, joint_offsets: np.ndarray) -> np.ndarray:
    """Mirrored per-frame offsets: ``t*_j = M·t_twin(j)`` with M the reflection of
    the frame the offset turns in (the root's translation: the world plane).
    (N, J, 3) -> (N, J, 3)."""
    out = joint_offsets[:, skeleton.twins].copy()
    own = skeleton.offset_frame == "own"
    for k in range(len(skeleton.names)):
        p = skeleton.parents[k]
        m = WORLD_SAGITTAL if k == 0 else (skeleton.reflections[k] if own
                                          else skeleton.reflections[p])
        out[:, k] = out[:, k] @ m  # M is symmetric for self-twins; M_twin = Mᵀ otherwise
    return out


def mirror_positions(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Mirrored positions with names swapped: ``P*[k] = S·P[twin(k)]``. (N, J, 3)."""
    return positions[:, skeleton.twins] @ WORLD_SAGITTAL


def mirror_values(skeleton: Skeleton, values: np.ndarray, layout) -> np.ndarray:
    """The mirror image on channels: swap twins' columns, negate ry and rz (and
    the root's tx). Exact only for skeletons whose twin frames satisfy
    ``C_r = S·C_l·S`` with the reflection S everywhere (all CMU skeletons);
    refuses others (use :func:`mirror_channel_values`). (N, C) -> (N, C)."""
    if not skeleton.channel_mirror_exact():
        worst = max(skeleton.mirror_asymmetry().items(), key=lambda kv: kv[1])
        raise SkeletonError(
            f"skeleton {skeleton.name!r} is not left/right symmetric in its axes "
            f"(joint {worst[0]} differs by {worst[1]:.3g}); mirror its rotations "
            "instead of its channels")
    values = np.asarray(values, dtype=np.float64)
    cols = {name: (dofs, col) for name, dofs, col in _columns(layout)}
    out = np.empty_like(values)
    for name, (dofs, col) in cols.items():
        twin_dofs, twin_col = cols[skeleton.twin(name)]
        for k, d in enumerate(dofs):
            src = values[:, twin_col + k]
            flip = d in ("ry", "rz") or (skeleton.index[name] == 0 and d == "tx")
            out[:, col + k] = -src if flip else src
    return out


def channel_values(skeleton: Skeleton, local_q: np.ndarray, joint_offsets: np.ndarray,
                   layout, angle_unit: str = "deg") -> np.ndarray:
    """Channel values that give these rotations and offsets (the inverse of
    :func:`local_quaternions` and :func:`joint_translations`; the root's offset is
    its translation in the model's world, as :func:`root_translation` gives): each joint's
    ``Cᵀ·L·C`` decomposed in its rotation order. Joints with fewer than three
    rotation channels must rotate only about those axes.
    local_q: (N, J, 4), joint_offsets: (N, J, 3) metres -> (N, C)."""
    n = local_q.shape[0]
    out = np.zeros((n, sum(len(d) for _, d in layout)))
    to_unit = 1.0 / _angle_scale(angle_unit)
    matrices = quaternion_to_matrix(local_q)
    joint_offsets = joint_offsets.copy()
    if not np.array_equal(skeleton.world, np.eye(3)):  # back into the source's world
        matrices[:, 0] = skeleton.world.T[None] @ matrices[:, 0]
        joint_offsets[:, 0] = joint_offsets[:, 0] @ skeleton.world
    for name, dofs, col in _columns(layout):
        k = skeleton.index[name]
        order = skeleton.rotation_orders[k]
        angles = {}
        if order:
            c = skeleton.axes[k]
            e = np.swapaxes(c, -1, -2)[None] @ matrices[:, k] @ c[None]
            full = order + "".join(a for a in "xyz" if a not in order)
            decomposed = matrix_to_euler(e, full)
            angles = {a: decomposed[:, i] for i, a in enumerate(full)}
        for i, d in enumerate(dofs):
            if d in ROTATION_CHANNELS:
                out[:, col + i] = angles[d[1]] * to_unit
            else:
                out[:, col + i] = joint_offsets[:, k, "xyz".index(d[1])] / skeleton.metres_per_unit
    return out


def mirror_channel_values(skeleton: Skeleton, values: np.ndarray, layout,
                          angle_unit: str = "deg") -> np.ndarray:
    """The mirror image of channel values on any rig, through rotations:
    :func:`mirror_values` where it is exact, else mirror the rotations and offsets
    and decompose them again. (N, C) -> (N, C)."""
    if skeleton.channel_mirror_exact():
        return mirror_values(skeleton, values, layout)
    q = mirror_rotations(skeleton, local_quaternions(skeleton, values, layout, angle_unit))
    offsets = joint_translations(skeleton, values, layout)
    offsets[:, 0] = root_translation(skeleton, values, layout)  # in the model's world
    return channel_values(skeleton, q, mirror_joint_offsets(skeleton, offsets), layout,
                          angle_unit)


# ---- states -----------------------------------------------------------------------
def state_frames(skeleton: Skeleton) -> np.ndarray | None:
    """Constant frames A_j (J, 3, 3) in which every joint's mirror is the CMU rule:
    ``M_j = A_twin(j)·S·A_jᵀ``, so states ``A_parentᵀ·L_j·A_j`` mirror by swapping
    twins and ``(w, x, y, z) → (w, x, −y, −z)``. The root role's frame is the rig's
    ``root_frame`` (left, up, forward), so heading removal sees the body's own
    vertical. None when every frame is the identity (Acclaim). Read-only, and
    kept per rig (its reflections, twins and root frame): a frame costs an
    eigendecomposition, and every clip of an archive's rig has the same ones."""
    return _rig_frames(skeleton)[0]


def _rig_frames(skeleton: Skeleton) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The state frames and their quaternions, (J, 3, 3) and (J, 4), or Nones."""
    root = skeleton.index.get(skeleton.roles.get("root", skeleton.names[0]), 0)
    key = (skeleton.reflections.tobytes(), skeleton.twins.tobytes(),
           skeleton.root_frame.tobytes(), root)
    if key not in _STATE_FRAMES:
        if len(_STATE_FRAMES) >= 64:
            _STATE_FRAMES.clear()
        frames = _state_frames(skeleton)
        quats = None if frames is None else matrix_to_quaternion(frames)
        for a in (frames, quats):
            if a is not None:
                a.flags.writeable = False
        _STATE_FRAMES[key] = (frames, quats)
    return _STATE_FRAMES[key]


#: rig (reflections, twins, root frame, root index) -> its state frames, quaternions
_STATE_FRAMES: dict[tuple, tuple] = {}


def _state_frames(skeleton: Skeleton) -> np.ndarray | None:
    """:func:`state_frames`, computed."""
    m = skeleton.reflections
    if np.allclose(m, WORLD_SAGITTAL, atol=1e-12) and np.allclose(skeleton.root_frame, np.eye(3)):
        return None
    frames = np.empty_like(m)
    root = skeleton.index.get(skeleton.roles.get("root", skeleton.names[0]), 0)
    for k, t in enumerate(skeleton.twins):
        if k == root:
            frames[k] = skeleton.root_frame
        elif t == k:
            frames[k] = _frame_of_reflection(m[k])
        elif k < t:
            frames[k] = np.eye(3)
        else:
            frames[k] = m[t] @ WORLD_SAGITTAL
    return frames


def _frame_of_reflection(m: np.ndarray) -> np.ndarray:
    """A rotation A with ``m = A·S·Aᵀ``: its first column is m's −1 eigenvector."""
    if np.allclose(m, WORLD_SAGITTAL, atol=1e-12):
        return np.eye(3)
    w, v = np.linalg.eigh((m + m.T) / 2)
    a = v[:, np.argsort(w)]  # the −1 eigenvector first
    if np.linalg.det(a) < 0:
        a[:, 2] *= -1
    return a


def state_names(skeleton: Skeleton, joints="paper", root: str = "heading-free"
                ) -> tuple[str, ...]:
    """The joints whose states :func:`states` gives for a joint set and root mode."""
    if root not in ROOT_MODES:
        raise ParameterError(f"unknown root mode {root!r}; choose one of {', '.join(ROOT_MODES)}")
    names = skeleton.joint_set(joints)
    if root == "none":
        root_joint = skeleton.roles.get("root", skeleton.names[0])
        names = tuple(n for n in names if n != root_joint)
        if not names:
            raise ParameterError("the joint set is only the root, and root mode is 'none'")
    return names


def states(skeleton: Skeleton, local_q: np.ndarray, joints="paper",
           root: str = "heading-free") -> tuple[np.ndarray, tuple[str, ...]]:
    """The state Ψ(t): quaternions of a joint set, on any rig.

    local_q: (N, J, 4) -> ((N, K, 4), joint names). The root role's state is its
    world rotation; every other joint's is relative to its parent; all are in
    :func:`state_frames`, where the mirror is the same rule on every rig.
    ``root``: ``heading-free`` drops the root's twist about the vertical axis,
    ``full`` keeps it (the paper), ``none`` leaves the root out. Each joint's
    state is computed on its own, so a joint's is the same in any set.
    """
    names = state_names(skeleton, joints, root)
    root_joint = skeleton.roles.get("root", skeleton.names[0])
    idx = [skeleton.index[n] for n in names]
    q = local_q[:, idx]
    frames, a = _rig_frames(skeleton)
    r = names.index(root_joint) if root_joint in names else None
    if r is not None and skeleton.index[root_joint] != 0:
        q = q.copy()
        q[:, r] = matrix_to_quaternion(world_rotation(skeleton, local_q, idx[r]))
    if frames is not None:
        left = np.empty((len(idx), 4))
        for i, k in enumerate(idx):  # the root role's is a world rotation: no parent frame
            left[i] = (1.0, 0.0, 0.0, 0.0) if i == r else quaternion_conjugate(a[skeleton.parents[k]])
        q = canonical_sign(quaternion_multiply(quaternion_multiply(left[None], q), a[idx][None]))
    if root == "heading-free" and r is not None:
        q = q.copy()
        q[:, r] = canonical_sign(remove_heading(q[:, r]))
    return q, names


def world_rotation(skeleton: Skeleton, local_q: np.ndarray, k: int) -> np.ndarray:
    """One joint's world rotation matrices, ``W_k = L_0·…·L_k`` along its chain
    from the root: (N, J, 4) -> (N, 3, 3), the very values
    :func:`global_rotations` gives it (the same products in the same order)."""
    chain = []
    while k >= 0:
        chain.append(k)
        k = int(skeleton.parents[k])
    local = quaternion_to_matrix(local_q[:, chain[::-1]])
    world = local[:, 0]
    for i in range(1, local.shape[1]):
        world = world @ local[:, i]
    return world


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
    """The mirror image Ψ* of states: swap twins, reflect each rotation through the
    sagittal plane ``(w, x, y, z) -> (w, x, −y, −z)``. q: (N, J, 4) -> (N, J, 4)."""
    return mirror_quaternion(q[:, permutation])
