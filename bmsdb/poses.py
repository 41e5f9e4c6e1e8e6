"""The poses the index holds and the phrase queries compare: each clip's state
at about ``ANALYSIS_FPS`` on a footing common to every rig (pure; a clip in,
arrays out).

Rotations are not comparable across rigs: each rig has its own joint frames and
zero pose (a CMU femur and an iClone thigh doing the same thing differ by up to
160°). Where the body's segments point is: on the same trial captured as CMU
AMC and as iClone BVH, the segment directions below agree within 0.3–3.6° on
average. So the pose index holds, per frame, :data:`POSE_SLOTS`:

* ``pelvis``: the pelvis frame (left = left hip − right hip, up = toward the
  chest, forward = left × up), heading removed;
* ``chest``: the shoulder line and the torso's up, in the pelvis's heading
  frame, so a twist of the upper body shows;
* ``head`` and each limb segment (hip→knee, knee→ankle, ankle→toes,
  shoulder→elbow, elbow→wrist): the segment's direction in the pelvis's heading
  frame, as the shortest rotation from its direction in a T-pose.

Joint centres come from the roles (an Acclaim bone starts at its parent's end),
posed on the skeleton made left/right symmetric (so a mirrored copy is exactly
the mirror, whatever the rig's own asymmetry).
Each slot is a unit quaternion, so Z, the chordal embedding and faiss work as
on joint rotations, and the mirror is the same rule: twins swapped,
``(w, x, y, z) → (w, x, −y, −z)``. What this footing assumes: roles are found
(names, a rig file); proportions do not matter (only directions); the twist of
a limb about its own axis is not seen; Y is up. A slot whose roles a rig lacks
is the identity in every frame.

Within one rig, spectra use the joint rotations themselves (``clip.states``).

Phrase queries read these states *locally* (:func:`local_poses`): each limb
segment and the head as a swing in the frame of the body part it hangs from
(thigh in the pelvis, shin in the thigh, foot in the shin, upper arm and head
in the chest, forearm in the upper arm), as joint rotations are parent-relative.
The heading frame sees a whole arm move when the trunk twists or leans; the
local reading sees the elbow bend and the shoulder lift. The pelvis and chest
frames are first *levelled* (turned about their left axis, the hip or shoulder
line, until their up is as near the vertical as that line allows): their pitch
is where a rig puts its spine joints (CMU and iClone differ by a constant 3.5°
at the pelvis, 10.8° at the chest, where the hip and shoulder lines agree
within 0.2°), so read in unlevelled frames the limbs of two rigs would differ
by 5–16°; in levelled ones by what they differ as stored (0.6–2°). A pure
function of the stored states, so the index keeps what it stores.
"""
from __future__ import annotations

import numpy as np

from .errors import ParameterError
from .kinematics import forward_kinematics, joint_centres
from .rotations import (canonical_sign, heading_twist, matrix_to_quaternion,
                        quaternion_conjugate, quaternion_to_matrix, remove_heading)
from .motifs import analysis_frames

ANALYSIS_FPS = 30.0
#: (slot, from role, to role); the pelvis and chest are frames, the rest directions
_SEGMENTS = (
    ("head", "neck", "head"),
    ("left_thigh", "left_hip", "left_knee"), ("right_thigh", "right_hip", "right_knee"),
    ("left_shin", "left_knee", "left_ankle"), ("right_shin", "right_knee", "right_ankle"),
    ("left_foot", "left_ankle", "left_toes"), ("right_foot", "right_ankle", "right_toes"),
    ("left_upper_arm", "left_shoulder", "left_elbow"),
    ("right_upper_arm", "right_shoulder", "right_elbow"),
    ("left_forearm", "left_elbow", "left_wrist"), ("right_forearm", "right_elbow", "right_wrist"),
)
#: each segment's direction in a T-pose facing +Z (+X the left); mirror-symmetric
_REST_DIRECTIONS = {"head": (0, 1, 0), "thigh": (0, -1, 0), "shin": (0, -1, 0),
                    "foot": (0, 0, 1), "upper_arm": (1, 0, 0), "forearm": (1, 0, 0)}
POSE_SLOTS: tuple[str, ...] = ("pelvis", "chest") + tuple(s for s, _, _ in _SEGMENTS)


def _slot_twin(slot: str) -> str:
    for a, b in (("left_", "right_"), ("right_", "left_")):
        if slot.startswith(a):
            return b + slot[len(a):]
    return slot


#: The mirror permutation of the slots.
SLOT_TWINS = np.array([POSE_SLOTS.index(_slot_twin(s)) for s in POSE_SLOTS], dtype=np.intp)
INDEX_JOINTS = "paper"
INDEX_ROOT = "heading-free"
def _rest_direction(slot: str) -> np.ndarray:
    kind = slot.split("_", 1)[1] if slot.startswith(("left_", "right_")) else slot
    d = np.array(_REST_DIRECTIONS[kind], dtype=float)
    return d * np.array([-1.0, 1, 1]) if slot.startswith("right_") else d


def _swings(c: np.ndarray, d: np.ndarray, dots: np.ndarray) -> np.ndarray:
    """Shortest rotations taking unit c (S, 3) to unit d (N, S, 3), given the dot
    products d·c (N, S): (N, S, 4). Opposite directions turn about an axis
    perpendicular to c, chosen in the sagittal plane where possible so the
    mirror keeps it. (The cross product written out is what np.cross computes.)"""
    w = 1.0 + dots
    q = np.empty(d.shape[:-1] + (4,))
    q[..., 0] = w
    q[..., 1] = c[:, 1] * d[..., 2] - c[:, 2] * d[..., 1]
    q[..., 2] = c[:, 2] * d[..., 0] - c[:, 0] * d[..., 2]
    q[..., 3] = c[:, 0] * d[..., 1] - c[:, 1] * d[..., 0]
    flat = w < 1e-9
    for s in np.flatnonzero(flat.any(axis=0)):
        q[flat[:, s], s] = np.concatenate([[0.0], _half_turn_axis(c[s])])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _half_turn_axis(c: np.ndarray) -> np.ndarray:
    """The unit axis (3,) a half turn away from unit c (3,) turns about: square to
    c, in the sagittal plane where possible so the mirror keeps it."""
    axis = np.cross(c, [1.0, 0, 0]) if abs(c[0]) < 0.9 else np.cross(c, [0, 1.0, 0])
    return axis / np.linalg.norm(axis)


def unit(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) scaled to length 1 (zero ones left as they are)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def body_frame(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) with columns left, up, forward from two
    directions (N, 3) (up orthogonalised to left)."""
    left = unit(left)
    up = unit(up - np.sum(up * left, axis=1, keepdims=True) * left)
    return np.stack([left, up, np.cross(left, up)], axis=-1)


def direction_states(clip) -> np.ndarray:
    """The clip's poses on the common footing (module docstring), every frame:
    (N, len(POSE_SLOTS), 4) float64; slots the rig cannot fill are the identity."""
    sk = clip.skeleton
    # on the skeleton made left/right symmetric, so that a mirrored copy's poses
    # are the mirror of the original's exactly, whatever the rig's own asymmetry
    symmetric = sk.symmetrized()
    centres = joint_centres(symmetric, forward_kinematics(symmetric, clip.quaternions,
                                                          clip.translation))
    have = lambda *roles: all(r in sk.roles for r in roles)  # noqa: E731
    at = lambda role: centres[:, sk.index[sk.roles[role]]]  # noqa: E731
    out = np.zeros((clip.frames, len(POSE_SLOTS), 4))
    out[..., 0] = 1.0
    if not have("left_hip", "right_hip", "root", "chest"):
        return out
    pelvis = body_frame(at("left_hip") - at("right_hip"), at("chest") - at("root"))
    q_pelvis = matrix_to_quaternion(pelvis)
    heading = heading_twist(q_pelvis)
    out[:, 0] = canonical_sign(remove_heading(q_pelvis))
    to_body = quaternion_to_matrix(quaternion_conjugate(heading))  # world -> heading frame
    if have("left_shoulder", "right_shoulder", "neck"):
        chest = body_frame(at("left_shoulder") - at("right_shoulder"), at("neck") - at("chest"))
        out[:, 1] = canonical_sign(matrix_to_quaternion(to_body @ chest))
    present = [(k, slot, a, b) for k, (slot, a, b) in enumerate(_SEGMENTS, start=2) if have(a, b)]
    if present:     # every segment's swing at once (one at a time was 3 ms a clip)
        rest = np.array([_rest_direction(slot) for _, slot, _, _ in present])
        ds = [unit(np.einsum("nij,nj->ni", to_body, at(b) - at(a))) for _, _, a, b in present]
        dots = np.stack([d @ c for d, c in zip(ds, rest)], axis=1)
        out[:, [k for k, _, _, _ in present]] = canonical_sign(_swings(rest, np.stack(ds, axis=1), dots))
    return out


#: how phrase queries read the states: as stored (every segment in the pelvis's
#: heading frame) or each segment in the frame of the part it hangs from
FOOTINGS = ("heading", "local")
#: segment kind -> the kind whose frame it is read in (the pelvis and chest are frames)
_HANGS_FROM = {"head": "chest", "thigh": "pelvis", "shin": "thigh", "foot": "shin",
               "upper_arm": "chest", "forearm": "upper_arm"}


def _local_plan():
    """(level, order, parent, rest, flat) of the compiled reading: the trunk frames
    to level, the segments, parents first, with the slot whose frame each is read in."""
    order, parent, rest, flat = [], [], [], []
    for kind in ("head", "thigh", "shin", "foot", "upper_arm", "forearm"):
        for side in ("",) if kind == "head" else ("left_", "right_"):
            up = _HANGS_FROM[kind]
            order.append(POSE_SLOTS.index(side + kind))
            parent.append(POSE_SLOTS.index(up if up in ("pelvis", "chest") else side + up))
            r = _rest_direction(side + kind)
            rest.append(r)
            flat.append(_half_turn_axis(r))   # as _swings
    level = np.array([POSE_SLOTS.index("pelvis"), POSE_SLOTS.index("chest")], np.intp)
    return (level, np.array(order, np.intp), np.array(parent, np.intp),
            np.array(rest, np.float64), np.array(flat, np.float64))


_PLAN = None


def local_poses(states: np.ndarray) -> np.ndarray:
    """States on the footing (N, len(POSE_SLOTS), 4), as stored, to the local
    reading (module docstring): the pelvis and chest as they are; each segment
    the shortest rotation from its T-pose direction to its direction in the
    frame of the part it hangs from: the levelled pelvis or chest frame, or the
    parent segment's frame, which is its parent's turned by its own local swing
    (so a frame's twist about its segment is not seen, as on the footing). Frame by frame, and it commutes with the
    mirror: a reflected or reversed query reads as its source does.
    -> (N, len(POSE_SLOTS), 4) in the states' float dtype (float64 otherwise), w >= 0."""
    global _PLAN
    from ._pose_kernel import local_poses as kernel
    q = np.asarray(states)
    if q.ndim != 3 or q.shape[1:] != (len(POSE_SLOTS), 4):
        raise ParameterError(f"states of shape {q.shape} are not the footing's "
                         f"(N, {len(POSE_SLOTS)}, 4)")
    if q.dtype not in (np.float32, np.float64):
        q = q.astype(np.float64)
    q = np.ascontiguousarray(q)
    if _PLAN is None:
        _PLAN = _local_plan()
    out = np.empty_like(q)
    kernel(q, *_PLAN, out)
    return out


def read_footing(states: np.ndarray, footing: str) -> np.ndarray:
    """The states (N, len(POSE_SLOTS), 4) as a phrase query with this footing
    compares them (:data:`FOOTINGS`)."""
    if footing == "heading":
        return np.asarray(states)
    if footing == "local":
        return local_poses(states)
    raise ParameterError(f"unknown footing {footing!r}; choose one of {', '.join(FOOTINGS)}")


def pose_frames(clip) -> np.ndarray:
    """The clip frames the index samples. -> (M,) int."""
    return analysis_frames(clip.frames, clip.fps, ANALYSIS_FPS)


def pose_states(clip) -> np.ndarray:
    """What the pose index stores of a clip: its poses on the common footing at
    the analysis frames, float32. -> (M, len(POSE_SLOTS), 4)."""
    return direction_states(clip)[pose_frames(clip)].astype(np.float32)


def clip_analysis(clip, spectra=None) -> dict:
    """What ingest computes for each clip, in the worker: its motifs, pose
    states and, for a gait, its symmetry figures (else None), as data a worker
    can send back. ``spectra``: the clip's stored spectrum, which the motifs are
    then read from (as the clip page and ``bmsdb motifs`` on an archive clip read
    them) instead of computing Z and Z* a second time."""
    from .motifs import analyse_clip
    from .symmetry import clip_gait_figures
    return {"motifs": analyse_clip(clip, spectra=spectra), "index_states": pose_states(clip),
            "symmetry": clip_gait_figures(clip)}
