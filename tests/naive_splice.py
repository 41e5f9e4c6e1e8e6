"""Slow, obvious references for splice points, written from the definition in
``bmsdb.splice`` without its helpers:

* :func:`naive_splice_points`: plain Python loops over every frame pair and
  every window offset, with its own metric and mirror (from naive_spectra);
* :func:`brute_force_splice_points`: the double loop motion-graph builders
  commonly write, one numpy window distance per (i, j) pair (the benchmark's
  baseline, fast enough to run on whole walks).

Both return ``[(from_frame, to_frame, mirrored, distance_deg), ...]`` lowest
first, the same rule as the library: 3×3 local minima with every neighbour
defined, under the threshold, then greedy separation, lowest first.
"""
from __future__ import annotations

import math

import numpy as np

from naive_spectra import body_distance, mirror_frame, twin_name


def _angle_deg(d: float) -> float:
    return math.degrees(2.0 * math.acos(1.0 - min(max(d, 0.0), 1.0)))


def _threshold_distance(threshold_deg: float) -> float:
    return 1.0 - math.cos(math.radians(threshold_deg) / 2.0)


def naive_window_distance(a, b, i, j, w, weights) -> float:
    """Mean of D(a[i+k], b[j+k]) over k = −w..w; a, b lists of frames."""
    total = 0.0
    for k in range(-w, w + 1):
        total += body_distance(a[i + k], b[j + k], weights, "paper")
    return total / (2 * w + 1)


def _minima(window, na, nb, threshold, exclude_within):
    """[(value, i, j)] of 3×3 minima; window[i][j] is None where undefined."""
    def defined(i, j):
        return (0 <= i < na and 0 <= j < nb and window[i][j] is not None
                and abs(i - j) >= exclude_within)

    out = []
    for i in range(na):
        for j in range(nb):
            if not defined(i, j) or window[i][j] > threshold:
                continue
            v = window[i][j]
            if all(defined(i + di, j + dj) and window[i + di][j + dj] >= v
                   for di in (-1, 0, 1) for dj in (-1, 0, 1)):
                out.append((v, i, j))
    return out


def _greedy(candidates, min_separation, top):
    kept = []
    for v, i, j in sorted(candidates):
        if top is not None and len(kept) >= top:
            break
        if all(not (abs(i - ki) < min_separation and abs(j - kj) < min_separation)
               for _, ki, kj in kept):
            kept.append((v, i, j))
    return kept


def _search(window_of, na, nb, w, threshold_deg, min_separation, exclude_within, top):
    window = [[window_of(i, j) if (w <= i < na - w and w <= j < nb - w) else None
               for j in range(nb)] for i in range(na)]
    found = _minima(window, na, nb, _threshold_distance(threshold_deg), exclude_within)
    return _greedy(found, min_separation, top)


def _merge(plain, mirrored, top):
    rows = [(v, False, i, j) for v, i, j in plain] + [(v, True, i, j) for v, i, j in mirrored]
    rows.sort()
    rows = rows if top is None else rows[:top]
    return [(i, j, m, _angle_deg(v)) for v, m, i, j in rows]


def naive_splice_points(qa, qb, names, *, half_window, threshold_deg, min_separation,
                        mirrored=False, exclude_within=0, top=None):
    """Everything in Python loops: qa, qb (N, J, 4) arrays; names the J joints."""
    a = np.asarray(qa, dtype=float).tolist()
    b = np.asarray(qb, dtype=float).tolist()
    weights = [1.0] * len(names)
    w = half_window
    plain = _search(lambda i, j: naive_window_distance(a, b, i, j, w, weights), len(a), len(b),
                    w, threshold_deg, min_separation, exclude_within, top)
    flipped = []
    if mirrored:
        bm = [mirror_frame(frame, names) for frame in b]
        flipped = _search(lambda i, j: naive_window_distance(a, bm, i, j, w, weights),
                          len(a), len(bm), w, threshold_deg, min_separation, 0, top)
    return _merge(plain, flipped, top)


def numpy_mirror(q, names):
    """Ψ* of (N, J, 4) states by names, in numpy (the baseline's own mirror)."""
    perm = [names.index(twin_name(n, names)) for n in names]
    out = np.array(q, dtype=float)[:, perm]
    out[..., 2:] *= -1.0
    return out


def brute_force_splice_points(qa, qb, names, *, half_window, threshold_deg, min_separation,
                              mirrored=False, exclude_within=0, top=None):
    """The common double loop: for each (i, j), one numpy distance of the two windows."""
    qa = np.asarray(qa, dtype=float)
    w = half_window

    def table(qb_side):
        na, nb = len(qa), len(qb_side)

        def window_of(i, j):
            dots = np.abs(np.sum(qa[i - w:i + w + 1] * qb_side[j - w:j + w + 1], axis=-1))
            return float(np.mean(1.0 - np.mean(dots, axis=1)))
        return window_of, na, nb

    qb = np.asarray(qb, dtype=float)
    window_of, na, nb = table(qb)
    plain = _search(window_of, na, nb, w, threshold_deg, min_separation, exclude_within, top)
    flipped = []
    if mirrored:
        window_of, na, nb = table(numpy_mirror(qb, list(names)))
        flipped = _search(window_of, na, nb, w, threshold_deg, min_separation, 0, top)
    return _merge(plain, flipped, top)
