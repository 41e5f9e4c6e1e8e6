"""Compiled passes of exact phrase search (numba): a lower bound per path start
for every tempo at once, from a few anchor samples, and the per-path bounds of
the starts that survive it (:mod:`bmsdb.query` states and proves the bounds;
these kernels only evaluate them).

Arrays: ``sim`` (M, R) float32 or float64, similarities of every sample to R
gathered rows; a start's rows are contiguous in ``sim`` from its column ``col``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

START_BLOCK = 4096   # starts per parallel work item of the coarse pass


@njit(fastmath=True, cache=True, nogil=True)
def _max_shift(src, dst, span, n):  # pragma: no cover - compiled
    for i in range(n):
        dst[i] = max(src[i], src[i + span])


@njit(fastmath=True, cache=True, nogil=True)
def _window_max(x, width, one, two, out):  # pragma: no cover - compiled
    """out[i] = max(x[i:i + width]) for i in [0, out.size), out.size ≤ x.size − width + 1,
    by doubling (log₂ width passes that vectorise); one, two scratch of x's size."""
    n = x.shape[0]
    src = x
    span = 1
    flip = 0
    while 2 * span <= width:
        dst = one if flip == 0 else two
        _max_shift(src, dst, span, n - span)
        n -= span
        src = dst
        flip ^= 1
        span *= 2
    _max_shift(src, out, width - span, out.shape[0])


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def start_floors(sim, first, lo, hi, delta, slack, n_starts, out):  # pragma: no cover - compiled
    """out[g] = Σ_m max(0, ℓ_a(g) − delta[m])² for g in [0, n_starts), summed in
    float64 over the samples m = first[a] .. first[a + 1] − 1 of each anchor a, with
    ℓ_a(g) = √max(0, 1 − max(sim[a, g + lo[a] .. g + hi[a]]) − slack): windows past
    the last row are cut there. sim (A, G) the anchors' similarities with every row
    (never below −1: a row past the last reads as −1, which no window's max keeps)."""
    n_anchors, n_rows = sim.shape
    n_blocks = (n_starts + START_BLOCK - 1) // START_BLOCK
    for blk in prange(n_blocks):
        g0 = np.int64(blk) * START_BLOCK
        count = min(n_starts, g0 + START_BLOCK) - g0
        acc = np.zeros(count)
        top = np.empty(count, sim.dtype)
        ell = np.empty(count)
        for a in range(n_anchors):
            width = hi[a] - lo[a] + 1
            seg = np.full(count + width - 1, -1.0, sim.dtype)
            stop = min(seg.shape[0], n_rows - g0 - lo[a])
            seg[:stop] = sim[a, g0 + lo[a]:g0 + lo[a] + stop]
            _window_max(seg, width, np.empty_like(seg), np.empty_like(seg), top)
            for i in range(count):
                ell[i] = math.sqrt(max(0.0, 1.0 - np.float64(top[i]) - slack))
            for m in range(first[a], first[a + 1]):
                d = delta[m]
                for i in range(count):
                    v = max(ell[i] - d, 0.0)
                    acc[i] += v * v
        out[g0:g0 + count] = acc


@njit(cache=True, nogil=True)
def path_sums(sim, col, pos, out):  # pragma: no cover - compiled
    """out[s, t] = Σ_m sim[m, col[s] + pos[t, m]] (float64) for each start s and tempo t."""
    n_samples = pos.shape[1]
    for s in range(col.shape[0]):
        c = col[s]
        for t in range(pos.shape[0]):
            total = 0.0
            for m in range(n_samples):
                total += sim[m, c + pos[t, m]]
            out[s, t] = total


@njit(cache=True, nogil=True)
def band_sums(sim, col, lo, hi, out):  # pragma: no cover - compiled
    """out[s] = Σ_m max(sim[m, col[s] + lo[m] .. col[s] + hi[m]]) (float64)."""
    for s in range(col.shape[0]):
        c = col[s]
        total = 0.0
        for m in range(lo.shape[0]):
            best = sim[m, c + lo[m]]
            for p in range(lo[m] + 1, hi[m] + 1):
                best = max(best, sim[m, c + p])
            total += best
        out[s] = total


@njit(cache=True, nogil=True)
def path_distances(samples, states, starts, pos, out):  # pragma: no cover - compiled
    """out[k] = 1 − mean_m Σ_j w·|samples[m, j]·states[starts[k] + pos[k, m], j]|, w = 1/J:
    the mean paper distance along K paths, in float64 whatever the states' dtype.
    samples (M, J, 4) float64, states (G, J, 4), starts (K,), pos (K, M)."""
    n_samples, n_joints = samples.shape[0], samples.shape[1]
    w = 1.0 / n_joints
    for k in range(starts.shape[0]):
        total = 0.0
        for m in range(n_samples):
            r = starts[k] + pos[k, m]
            s = 0.0
            for j in range(n_joints):
                d = (samples[m, j, 0] * np.float64(states[r, j, 0])
                     + samples[m, j, 1] * np.float64(states[r, j, 1])
                     + samples[m, j, 2] * np.float64(states[r, j, 2])
                     + samples[m, j, 3] * np.float64(states[r, j, 3]))
                s += w * abs(d)
            total += s
        out[k] = 1.0 - total / n_samples
