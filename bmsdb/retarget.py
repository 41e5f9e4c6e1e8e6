"""Retargeting: a clip's movement put on another rig (pure: a clip and a
skeleton in, a clip out), so that clips of different rigs can be joined into
one motion (the motion graph across rigs).

The movement is carried by where the body's segments point, the footing every
rig shares (:mod:`bmsdb.poses`): the pelvis frame (hip line, and toward the
chest), the chest frame (shoulder line, toward the neck) and the directions of
the head, thighs, shins, feet, upper arms and forearms, all found from the
roles. On the target rig, joint by joint from the root down:

* the joint that carries a frame (roles ``root``, ``chest``) takes the rotation
  that puts its rest frame onto the source's;
* the joint that moves a segment (``left_hip`` the thigh, ``left_knee`` the
  shin, ...) takes the shortest turn from where its parent carries the segment
  to where the source's points, so a limb's twist follows its parent's;
* a joint that bends about one axis only (Acclaim's knees and elbows) has the
  joint above it turned about its segment until that axis is square to the
  limb's plane, so the hinge can reach the source's bend;
* every other joint keeps its rest rotation.

Each rotation is then restricted to the joint's own channels (an Acclaim bone
with fewer than three turns cannot take the others) before its children are
placed. The root travels the source's path scaled by the ratio of leg lengths;
the clip is resampled to the target's frame rate by linear interpolation of the
joint centres. Where the target has every channel, segment directions are the
source's exactly; proportions, the twist of a limb about its own axis, hands,
fingers and toes beyond the roles are the target's rest.
"""
from __future__ import annotations

import numpy as np

from .clip import Clip
from .errors import SkeletonError
from .kinematics import (channel_layout, channel_values, forward_kinematics, global_rotations,
                         joint_centres, local_quaternions)
from .motion import Motion
from .poses import body_frame, unit
from .rotations import (axis_rotation_matrix, matrix_to_euler, matrix_to_quaternion,
                        quaternion_to_matrix)
from .skeleton import Skeleton

#: (the joint that moves the segment, the role it points to): the spine's links,
#: then the footing's segments. A joint takes the first that both rigs have.
SEGMENTS = (
    ("spine", "spine_upper"), ("spine_upper", "chest"), ("spine", "chest"),
    ("neck", "head"),
    ("left_hip", "left_knee"), ("right_hip", "right_knee"),
    ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),
    ("left_ankle", "left_toes"), ("right_ankle", "right_toes"),
    ("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"),
    ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"),
)
#: (the joint that carries the frame, (left, right) roles of its side line,
#: (from, to) roles of its up line). The pelvis's up is toward the lowest spine
#: joint that stands apart from the root on both rigs (a CMU lowerback starts at
#: the root), the chest's toward the neck.
FRAMES = (
    ("root", ("left_hip", "right_hip"), ("root", ("spine", "spine_upper", "chest"))),
    ("chest", ("left_shoulder", "right_shoulder"), ("chest", ("neck",))),
)
#: Rest centres closer than this (metres) are one point.
_SAME_POINT_M = 1e-3
#: What the source and the target must both have.
NEEDED_ROLES = ("root", "chest", "left_hip", "right_hip")
#: Below this sine of the bend a hinge's plane is not turned to fully (a straight
#: limb has no plane; the turn fades in up to it).
_PLANE_SINE = np.sin(np.radians(15.0))


def retarget(clip: Clip, target: Skeleton, fps: float | None = None, name: str | None = None) -> Clip:
    """``clip``'s movement on the ``target`` skeleton at ``fps`` (default: the
    clip's own rate). Returns a clip of ``target`` with channel values in degrees
    (M frames, M = round((N − 1)·fps/clip.fps) + 1)."""
    for skeleton, what in ((clip.skeleton, f"clip {clip.name!r}"), (target, "the target rig")):
        missing = [r for r in NEEDED_ROLES if r not in skeleton.roles]
        if missing:
            raise SkeletonError(f"{what} lacks the roles {', '.join(missing)}: name them in a "
                                "rig file (--rig) to retarget", clip=clip.name)
    fps = float(fps or clip.fps)
    centres = _resampled(_role_centres(clip.skeleton, clip.positions), clip.fps, fps)
    source_rest, target_rest = _rest_centres(clip.skeleton), _rest_centres(target)
    local = _target_rotations(target, centres, target_rest, source_rest)
    offsets = np.broadcast_to(target.offsets, local.shape[:2] + (3,)).copy()
    offsets[:, 0] = _root_path(centres, target_rest, source_rest)
    layout = channel_layout(target)
    values = channel_values(target, matrix_to_quaternion(local), offsets, layout, "deg")
    return Clip(name or clip.name, target, Motion(values=values, layout=layout, angle_unit="deg"),
                fps=fps, metadata=clip.metadata)


# ---- the source -------------------------------------------------------------------
def _role_centres(skeleton: Skeleton, positions: np.ndarray) -> dict[str, np.ndarray]:
    """{role: (N, 3) where its joint turns}."""
    centres = joint_centres(skeleton, positions)
    return {role: centres[:, skeleton.index[joint]] for role, joint in skeleton.roles.items()}


def _resampled(centres: dict[str, np.ndarray], rate: float, fps: float) -> dict[str, np.ndarray]:
    n = len(next(iter(centres.values())))
    if fps == rate or n == 1:
        return centres
    m = int(round((n - 1) * fps / rate)) + 1
    at = np.minimum(np.arange(m) * (rate / fps), n - 1)
    lo = np.floor(at).astype(int)
    hi = np.minimum(lo + 1, n - 1)
    w = (at - lo)[:, None]
    return {role: c[lo] * (1 - w) + c[hi] * w for role, c in centres.items()}


def _root_path(centres, target_rest, source_rest) -> np.ndarray:
    """The target file root's position (M, 3): the source's root centre scaled by
    the ratio of leg lengths, less the target's rest offset from its file root
    (at the origin) to its root role."""
    scale = _leg_length(target_rest) / _leg_length(source_rest)
    return scale * centres["root"] - target_rest["root"]


def _leg_length(rest: dict[str, np.ndarray]) -> float:
    """Hip to knee to ankle at rest, both sides' mean (else the rest pose's height)."""
    legs = [np.linalg.norm(rest[f"{s}_hip"] - rest[f"{s}_knee"])
            + np.linalg.norm(rest[f"{s}_knee"] - rest[f"{s}_ankle"])
            for s in ("left", "right") if all(f"{s}_{r}" in rest for r in ("hip", "knee", "ankle"))]
    if legs:
        return float(np.mean(legs))
    return float(np.ptp(np.stack(list(rest.values()))[:, 1])) or 1.0


def _rest_centres(skeleton: Skeleton) -> dict[str, np.ndarray]:
    """{role: (3,)} at the rest (zero) pose, in the model's Y-up world."""
    positions = forward_kinematics(skeleton, _rest_quaternions(skeleton)[None], np.zeros((1, 3)))
    return {r: c[0] for r, c in _role_centres(skeleton, positions).items()}


def _rest_quaternions(skeleton: Skeleton) -> np.ndarray:
    """(J, 4) the rotations of the zero pose (the root's turns a Z-up rig Y-up)."""
    layout = channel_layout(skeleton)
    zeros = np.zeros((1, sum(len(d) for _, d in layout)))
    return local_quaternions(skeleton, zeros, layout)[0]


# ---- the target ---------------------------------------------------------------------
def _target_rotations(target: Skeleton, centres: dict[str, np.ndarray],
                      rest: dict[str, np.ndarray], source_rest: dict[str, np.ndarray]) -> np.ndarray:
    """(M, J, 3, 3) parent-relative rotations of the target, root first."""
    m = len(centres["root"])
    rest_q = _rest_quaternions(target)
    rest_local = quaternion_to_matrix(rest_q)
    rest_world = global_rotations(target, rest_q[None])[0]
    aims = _aims(target, centres, rest, rest_world, source_rest)
    hinge_below = _hinges_below(target)
    local = np.broadcast_to(rest_local, (m,) + rest_local.shape).copy()
    world = np.empty_like(local)
    for k in range(len(target.names)):
        parent = world[:, target.parents[k]] if k else np.broadcast_to(np.eye(3), (m, 3, 3))
        default = parent @ rest_local[k]
        aim = aims.get(k)
        if aim is None:
            wanted = default
        elif aim[0] == "frame":
            wanted = aim[1]
        else:
            _, rest_vector, direction = aim
            wanted = _swing(default @ rest_vector, direction) @ default
            if k in hinge_below:
                wanted = _turn_to_plane(wanted, direction, *hinge_below[k], aims)
        local[:, k] = _restricted(target, k, np.swapaxes(parent, 1, 2) @ wanted)
        world[:, k] = parent @ local[:, k]
    return local


def _aims(target, centres, rest, rest_world, source_rest) -> dict:
    """{joint index: ("frame", (M, 3, 3) its world rotation) or ("segment", its
    segment in its own frame at rest (3,), the source's direction (M, 3))}."""
    def apart(a, b):  # a segment on both rigs
        return all(a in c and b in c and np.linalg.norm(c[a] - c[b]) > _SAME_POINT_M
                   for c in (rest, source_rest))

    aims: dict = {}
    for role, (left, right), (low, ups) in FRAMES:
        high = next((u for u in ups if apart(low, u)), None)
        if high is not None and role in target.roles and apart(left, right):
            k = target.index[target.roles[role]]
            source = body_frame(centres[left] - centres[right], centres[high] - centres[low])
            at_rest = body_frame((rest[left] - rest[right])[None], (rest[high] - rest[low])[None])[0]
            aims.setdefault(k, ("frame", source @ at_rest.T @ rest_world[k]))
    for role, towards in SEGMENTS:
        if role in target.roles and apart(role, towards):
            k = target.index[target.roles[role]]
            vector = rest_world[k].T @ unit(rest[towards] - rest[role])
            aims.setdefault(k, ("segment", vector, unit(centres[towards] - centres[role])))
    return aims


def _hinges_below(target: Skeleton) -> dict[int, tuple[int, np.ndarray]]:
    """{joint moving an upper segment: (the joint below it that turns about one
    axis only, that axis in the lower joint's frame)} (Acclaim knees, elbows)."""
    out = {}
    for upper, lower in (("hip", "knee"), ("shoulder", "elbow")):
        for side in ("left", "right"):
            a, b = f"{side}_{upper}", f"{side}_{lower}"
            if a in target.roles and b in target.roles:
                k = target.index[target.roles[b]]
                order = target.rotation_orders[k]
                if len(order) == 1:
                    axis = target.axes[k] @ np.eye(3)["xyz".index(order)]
                    out[target.index[target.roles[a]]] = (k, axis)
    return out


def _turn_to_plane(upper, direction, lower_joint, axis, aims) -> np.ndarray:
    """``upper`` turned about its segment ``direction`` so that the hinge axis below
    it (carried by ``upper``) stands square to the plane of the two segments."""
    below = aims.get(lower_joint)
    if below is None or below[0] != "segment":
        return upper
    normal = np.cross(direction, below[2])
    sine = np.linalg.norm(normal, axis=1)
    normal = unit(normal)
    hinge = upper @ axis
    hinge = unit(hinge - np.sum(hinge * direction, axis=1, keepdims=True) * direction)
    angle = np.arctan2(np.sum(direction * np.cross(hinge, normal), axis=1),
                       np.sum(hinge * normal, axis=1))
    # the hinge bends one way or the other: take the smaller turn, faded in with the bend
    angle = np.where(angle > np.pi / 2, angle - np.pi, np.where(angle < -np.pi / 2, angle + np.pi, angle))
    angle *= np.minimum(1.0, sine / _PLANE_SINE)
    return _about(direction, angle) @ upper


def _restricted(skeleton: Skeleton, k: int, local: np.ndarray) -> np.ndarray:
    """The rotation the joint's own channels can make nearest to ``local`` (its
    Euler angles with the missing axes' dropped). (M, 3, 3) -> (M, 3, 3)."""
    order = skeleton.rotation_orders[k]
    if len(order) == 3:
        return local
    if not order:
        return np.broadcast_to(np.eye(3), local.shape).copy() if k else local
    c = skeleton.axes[k]
    full = order + "".join(a for a in "xyz" if a not in order)
    angles = matrix_to_euler(c.T[None] @ local @ c[None], full)
    e = np.broadcast_to(np.eye(3), local.shape).copy()
    for i, axis in enumerate(order):  # the product left to right
        e = e @ axis_rotation_matrix(axis, angles[:, i])
    return c[None] @ e @ c.T[None]


# ---- small geometry -------------------------------------------------------------------
def _about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations about unit axes (M, 3) by angles (M,): (M, 3, 3) (Rodrigues)."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    zero = np.zeros_like(x)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                  np.stack([-y, x, zero], -1)], -2)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3)[None] + s * k + (1 - c) * (k @ k)


def _swing(c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The shortest rotations taking unit vectors c (M, 3) to d (M, 3): (M, 3, 3);
    opposite ones turn half a turn about an axis square to c."""
    c, d = unit(c), unit(d)
    axis = np.cross(c, d)
    sine = np.linalg.norm(axis, axis=1)
    cosine = np.sum(c * d, axis=1)
    opposite = (sine < 1e-9) & (cosine < 0)
    if np.any(opposite):
        other = np.where(np.abs(c[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        axis[opposite] = np.cross(c, other)[opposite]
    return _about(unit(axis), np.arctan2(sine, cosine))
