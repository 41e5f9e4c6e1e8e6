"""A slow, obvious reference for the spectra: one pair of frames at a time, in
plain Python loops, written from DESIGN.md §3 without the library's helpers
(its own mirror by bone names, its own weights, its own metric)."""
from __future__ import annotations

import numpy as np


def twin_name(name: str, names) -> str:
    """lfemur <-> rfemur; a bone without a twin in the set is its own."""
    if len(name) > 1 and name[0] in "lr":
        other = ("r" if name[0] == "l" else "l") + name[1:]
        if other in names:
            return other
    return name


def mirror_frame(frame, names):
    """Ψ*: each joint takes its twin's rotation, reflected (w, x, y, z) -> (w, x, −y, −z)."""
    where = {n: k for k, n in enumerate(names)}
    out = []
    for n in names:
        w, x, y, z = frame[where[twin_name(n, names)]]
        out.append((w, x, -y, -z))
    return out


def joint_distance(q, p, metric: str) -> float:
    dot = q[0] * p[0] + q[1] * p[1] + q[2] * p[2] + q[3] * p[3]
    if metric == "paper":
        return 1.0 - abs(dot)
    return 1.0 - dot * dot


def body_distance(frame_a, frame_b, weights, metric: str) -> float:
    total = 0.0
    weight_sum = 0.0
    for q, p, w in zip(frame_a, frame_b, weights):
        total += w * joint_distance(q, p, metric)
        weight_sum += w
    return total / weight_sum


def naive_spectra(qa, qb, names, weights=None, metric: str = "paper"):
    """(Z_AB, Z*_AB) as float64 arrays; qa, qb (N, J, 4) arrays, names the J joints."""
    a = np.asarray(qa, dtype=float).tolist()
    b = np.asarray(qb, dtype=float).tolist()
    weights = [1.0] * len(names) if weights is None else [float(w) for w in weights]
    b_mirror = [mirror_frame(frame, names) for frame in b]
    z = [[1.0 - body_distance(fa, fb, weights, metric) for fb in b] for fa in a]
    zs = [[1.0 - body_distance(fa, fm, weights, metric) for fm in b_mirror] for fa in a]
    return np.array(z), np.array(zs)


def naive_lag_profile(matrix, lag: int) -> float:
    """Mean of M[i, i+lag] and M[i+lag, i] over all i."""
    n = len(matrix)
    values = [matrix[i][i + lag] for i in range(n - lag)] + \
             [matrix[i + lag][i] for i in range(n - lag)]
    return sum(values) / len(values)
