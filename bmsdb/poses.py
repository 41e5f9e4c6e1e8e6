"""The poses the index holds and the phrase queries compare: each clip's state
at about ``ANALYSIS_FPS``, in a fixed layout of role slots, so clips of every
rig share one index (pure; a clip in, arrays out).

The slots are the ``paper`` joint set by role (:data:`POSE_ROLES`). A role a rig
lacks (Bandai's upper back and upper neck) is the identity in every frame: it
adds nothing to D within the rig, and across rigs it counts as a joint that
never moves (DESIGN.md: Z = 1 − (13/15)·D on such a rig).
"""
from __future__ import annotations

import numpy as np

from .kinematics import states
from .motifs import analysis_frames
from .rig import ROLE_BY_NAME
from .skeleton import ROLE_JOINT_SETS

ANALYSIS_FPS = 30.0
INDEX_JOINTS = "paper"
INDEX_ROOT = "heading-free"
POSE_ROLES: tuple[str, ...] = ROLE_JOINT_SETS[INDEX_JOINTS]


#: The mirror permutation of the slots: each role takes its twin role's rotation.
POSE_TWINS = np.array([POSE_ROLES.index(ROLE_BY_NAME[r].twin) for r in POSE_ROLES], dtype=np.intp)


def role_states(clip, roles=POSE_ROLES, root: str = INDEX_ROOT) -> np.ndarray:
    """States of every frame in role slots: (N, len(roles), 4), float64; a role
    the skeleton lacks is the identity."""
    sk = clip.skeleton
    present = [r for r in roles if r in sk.roles]
    q, names = states(sk, clip.quaternions, [sk.roles[r] for r in present], root)
    out = np.zeros((clip.frames, len(roles), 4))
    out[..., 0] = 1.0
    for k, role in enumerate(present):
        out[:, roles.index(role)] = q[:, names.index(sk.roles[role])]
    return out


def pose_frames(clip) -> np.ndarray:
    """The clip frames the index samples. -> (M,) int."""
    return analysis_frames(clip.frames, clip.fps, ANALYSIS_FPS)


def pose_states(clip) -> np.ndarray:
    """What the pose index stores of a clip: role-slot states at the analysis
    frames, float32. -> (M, len(POSE_ROLES), 4)."""
    return role_states(clip)[pose_frames(clip)].astype(np.float32)


def clip_analysis(clip) -> dict:
    """What ingest computes for each clip, in the worker: its motifs and pose
    states, as data a worker can send back."""
    from .motifs import analyse_clip
    return {"motifs": analyse_clip(clip), "index_states": pose_states(clip)}
