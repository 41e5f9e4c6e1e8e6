"""The obvious reference for bmsdb.poses.local_poses: frame by frame, segment by
segment, with rotation matrices and the rule written out: the trunk frames
levelled (left axis kept, up the vertical made orthogonal to it), each segment
the shortest rotation from its rest direction to its direction seen from the
frame of the part it hangs from."""
from __future__ import annotations

import numpy as np

from bmsdb.poses import POSE_SLOTS
from bmsdb.rotations import matrix_to_quaternion, quaternion_to_matrix

#: what each segment hangs from, and its direction in a T-pose facing +Z (+X the left)
HANGS_FROM = {"head": "chest", "left_thigh": "pelvis", "right_thigh": "pelvis",
              "left_shin": "left_thigh", "right_shin": "right_thigh",
              "left_foot": "left_shin", "right_foot": "right_shin",
              "left_upper_arm": "chest", "right_upper_arm": "chest",
              "left_forearm": "left_upper_arm", "right_forearm": "right_upper_arm"}
REST = {"head": (0, 1, 0), "thigh": (0, -1, 0), "shin": (0, -1, 0), "foot": (0, 0, 1),
        "upper_arm": (1, 0, 0), "forearm": (1, 0, 0)}


def rest(slot):
    kind = slot.split("_", 1)[1] if slot.startswith(("left_", "right_")) else slot
    d = np.array(REST[kind], float)
    return d * [-1, 1, 1] if slot.startswith("right_") else d


def shortest_rotation(a, b):
    """The rotation matrix turning unit a to unit b about a × b (Rodrigues); for
    opposite vectors, a half turn about a × x (or a × y when a is along x)."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        s, c = 0.0, -1.0
        k = axis / np.linalg.norm(axis)
    else:
        k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def levelled(frame):
    """The frame with its left axis and, as its up, the vertical made orthogonal
    to that axis (the frame itself when the left axis is vertical)."""
    left = frame[:, 0]
    up = np.array([0.0, 1.0, 0.0]) - left[1] * left
    if np.linalg.norm(up) < 1e-9:
        return frame
    up /= np.linalg.norm(up)
    return np.stack([left, up, np.cross(left, up)], axis=1)


def local_poses(states):
    """(N, J, 4) stored footing -> (N, J, 4) local reading, w >= 0."""
    out = np.array(states, dtype=np.float64, copy=True)
    for f in range(out.shape[0]):
        frame = {s: levelled(quaternion_to_matrix(np.asarray(states[f, POSE_SLOTS.index(s)], float)))
                 for s in ("pelvis", "chest")}
        for slot in ("head", "left_thigh", "right_thigh", "left_shin", "right_shin", "left_foot",
                     "right_foot", "left_upper_arm", "right_upper_arm", "left_forearm",
                     "right_forearm"):
            k = POSE_SLOTS.index(slot)
            direction = quaternion_to_matrix(np.asarray(states[f, k], float)) @ rest(slot)
            parent = frame[HANGS_FROM[slot]]
            seen = parent.T @ direction
            turn = shortest_rotation(rest(slot), seen / np.linalg.norm(seen))
            frame[slot] = parent @ turn
            q = matrix_to_quaternion(turn)
            out[f, k] = -q if q[0] < 0 else q
    return out
