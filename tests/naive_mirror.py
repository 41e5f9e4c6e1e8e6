"""A slow, obvious reference for BVH rigs and their mirror, written from the BVH
README (../shared/mocap/bvh/README.md) without bmsdb's readers or kinematics:
a token-by-token BVH reader, forward kinematics one joint and one frame at a
time, and the mirror by per-joint reflections M_j.

Conventions: the channel order is the order of multiplication (``Zrotation
Xrotation Yrotation`` is Rz·Rx·Ry, column vectors); position channels replace
the OFFSET (Bandai; iClone's root channel is a pure translation either way).
Lengths stay in the file's units.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SAGITTAL = np.diag([-1.0, 1.0, 1.0])


@dataclass
class NaiveBvh:
    names: list = field(default_factory=list)
    parents: list = field(default_factory=list)
    offsets: list = field(default_factory=list)
    end_sites: list = field(default_factory=list)
    channels: list = field(default_factory=list)
    frames: np.ndarray | None = None
    frame_time: float = 0.0


def read_bvh(path) -> NaiveBvh:
    tokens = open(path).read().split()
    bvh = NaiveBvh()
    stack: list[int] = []
    i = 0
    in_end = False
    while tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            bvh.names.append(tokens[i + 1])
            bvh.parents.append(stack[-1] if stack else -1)
            bvh.offsets.append([0.0, 0.0, 0.0])
            bvh.end_sites.append([0.0, 0.0, 0.0])
            bvh.channels.append([])
            i += 2
        elif t == "End":
            in_end = True
            i += 2
        elif t == "{":
            stack.append(-2 if in_end else len(bvh.names) - 1)
            i += 1
        elif t == "}":
            if stack.pop() == -2:
                in_end = False
            i += 1
        elif t == "OFFSET":
            xyz = [float(v) for v in tokens[i + 1:i + 4]]
            if in_end:
                bvh.end_sites[stack[-2]] = xyz
            else:
                bvh.offsets[stack[-1]] = xyz
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            bvh.channels[stack[-1]] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            i += 1
    n_frames = int(tokens[i + 2])
    bvh.frame_time = float(tokens[i + 5])
    values = np.array([float(v) for v in tokens[i + 6:]])
    bvh.frames = values.reshape(n_frames, -1)
    return bvh


def _axis_matrix(axis: str, degrees: float) -> np.ndarray:
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def local_motion(bvh: NaiveBvh, step: int = 1):
    """Per frame (every ``step``-th) and joint the local rotation matrix and local
    translation (the position channels where the joint has them, else its OFFSET):
    ((N, J, 3, 3), (N, J, 3), (J,) bool has-position-channels)."""
    frames = bvh.frames[::step]
    n, j = len(frames), len(bvh.names)
    rot = np.zeros((n, j, 3, 3))
    trans = np.zeros((n, j, 3))
    has_pos = np.zeros(j, bool)
    for f in range(n):
        col = 0
        for k in range(j):
            r = np.eye(3)
            t = list(bvh.offsets[k])
            for ch in bvh.channels[k]:
                v = frames[f, col]
                col += 1
                if ch.endswith("rotation"):
                    r = r @ _axis_matrix(ch[0].upper(), v)
                else:
                    t["XYZ".index(ch[0].upper())] = v
                    has_pos[k] = True
            rot[f, k] = r
            trans[f, k] = t
    return rot, trans, has_pos


def forward(parents, rot, trans):
    """Global frames and joint positions, one joint at a time.
    (N, J, 3, 3), (N, J, 3) -> ((N, J, 3, 3), (N, J, 3))."""
    n, j = trans.shape[:2]
    glob = np.zeros_like(rot)
    pos = np.zeros_like(trans)
    for f in range(n):
        for k in range(j):
            p = parents[k]
            if p < 0:
                glob[f, k] = rot[f, k]
                pos[f, k] = trans[f, k]
            else:
                glob[f, k] = glob[f, p] @ rot[f, k]
                pos[f, k] = pos[f, p] + glob[f, p] @ trans[f, k]
    return glob, pos


def mirror_motion(parents, twins, reflections, rot, trans, has_pos):
    """The mirror by per-joint reflections (BVH README): L*_j = M_pᵀ·L_twin·M_j,
    root S_w·R·M_root; position channels t*_j = M_pᵀ·t_twin, the root's S_w·t;
    a joint without position channels keeps its own OFFSET."""
    n, j = trans.shape[:2]
    rot_m = np.zeros_like(rot)
    trans_m = np.array(trans, copy=True)
    for k in range(j):
        t = twins[k]
        p = parents[k]
        left = SAGITTAL if p < 0 else reflections[p].T
        for f in range(n):
            rot_m[f, k] = left @ rot[f, t] @ reflections[k]
            if has_pos[k]:
                trans_m[f, k] = left @ trans[f, t]
    return rot_m, trans_m


def mirror_bound(parents, twins, reflections, offsets, has_pos):
    """Per joint the sum along its chain of ‖M_p·o_j − o_twin(j)‖ over joints whose
    translation is their OFFSET (position channels are mirrored exactly)."""
    j = len(parents)
    out = np.zeros(j)
    for k in range(j):
        p = parents[k]
        if p < 0:
            continue
        own = 0.0 if has_pos[k] else float(np.linalg.norm(
            reflections[p] @ np.asarray(offsets[k]) - np.asarray(offsets[twins[k]])))
        out[k] = out[p] + own
    return out


def quaternion(m) -> np.ndarray:
    """One rotation matrix to a unit quaternion (w, x, y, z), w >= 0, by the
    largest of the four squared components (stable at 180°)."""
    m = np.asarray(m, float)
    squares = [1 + m[0, 0] + m[1, 1] + m[2, 2], 1 + m[0, 0] - m[1, 1] - m[2, 2],
               1 - m[0, 0] + m[1, 1] - m[2, 2], 1 - m[0, 0] - m[1, 1] + m[2, 2]]
    i = int(np.argmax(squares))
    r = math.sqrt(squares[i]) / 2
    if i == 0:
        q = [r, (m[2, 1] - m[1, 2]) / (4 * r), (m[0, 2] - m[2, 0]) / (4 * r), (m[1, 0] - m[0, 1]) / (4 * r)]
    elif i == 1:
        q = [(m[2, 1] - m[1, 2]) / (4 * r), r, (m[0, 1] + m[1, 0]) / (4 * r), (m[0, 2] + m[2, 0]) / (4 * r)]
    elif i == 2:
        q = [(m[0, 2] - m[2, 0]) / (4 * r), (m[0, 1] + m[1, 0]) / (4 * r), r, (m[1, 2] + m[2, 1]) / (4 * r)]
    else:
        q = [(m[1, 0] - m[0, 1]) / (4 * r), (m[0, 2] + m[2, 0]) / (4 * r), (m[1, 2] + m[2, 1]) / (4 * r), r]
    q = np.array(q)
    return q if q[0] >= 0 else -q


def without_heading(m) -> np.ndarray:
    """A global rotation with its twist about +Y removed (swing-twist), as a matrix:
    the heading is the angle of the rotated forward axis about Y."""
    q = quaternion(m)
    w, y = q[0], q[2]
    norm = math.hypot(w, y)
    h = 2 * math.atan2(y, w) if norm > 1e-12 else 0.0
    c, s = math.cos(h), math.sin(h)
    twist = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return twist.T @ m


def paper_states(joints, root, root_frame, glob, rot):
    """Per frame the paper's state: the root joint's global rotation times its
    canonical frame A with the heading removed, every other joint its local
    rotation. -> (N, len(joints), 4)."""
    out = np.zeros((len(glob), len(joints), 4))
    for f in range(len(glob)):
        for i, k in enumerate(joints):
            m = without_heading(glob[f, k] @ root_frame) if k == root else rot[f, k]
            out[f, i] = quaternion(m)
    return out


def spectra(q, q_star):
    """Z and Z* with the paper metric 1 − |q·p|, averaged over joints. (N, J, 4) ×2
    -> two (N, N)."""
    z = np.abs(np.einsum("ijc,kjc->ikj", q, q)).mean(axis=2)
    zs = np.abs(np.einsum("ijc,kjc->ikj", q, q_star)).mean(axis=2)
    return z, zs


def lag_mean(m, lag: int) -> float:
    """Mean of M[i, i+lag] and M[i+lag, i]."""
    n = len(m)
    values = [m[i, i + lag] for i in range(n - lag)] + [m[i + lag, i] for i in range(n - lag)]
    return float(np.mean(values))


def period(signal) -> float:
    """The period of a signal from its autocorrelation: the highest peak after the
    first zero crossing, refined by a parabola."""
    x = np.asarray(signal, float) - np.mean(signal)
    n = len(x)
    ac = np.array([np.dot(x[:n - k], x[k:]) / (n - k) for k in range(n // 2)])
    start = int(np.argmax(ac < 0))
    k = start + int(np.argmax(ac[start:]))
    a, b, c = ac[k - 1], ac[k], ac[k + 1]
    return k + 0.5 * (a - c) / (a - 2 * b + c)
