"""Compiled run detection of the motif detectors (numba): the runs of a
diagonal's 3-frame centred moving average under a limit, exactly as
``bmsdb.motifs._runs(bmsdb.motifs._smooth(x, 3) < limit)`` finds them (the same
sums in the same order, so the same bits: ``np.convolve`` adds a window's values
left to right, and an edge averages the part of the window that exists); and
the path and palindrome detectors' walk over every candidate diagonal with it,
each run's mean summed as numpy sums (``bmsdb._pairwise``)."""
from __future__ import annotations

import numpy as np
from numba import njit

from . import _pairwise
from ._pairwise import numpy_sum
from ._kernel_cache import renew_stale

# this module's kernels compile _pairwise's into them, which numba's cache does not see
renew_stale(__file__, _pairwise.__file__)


@njit(cache=True, nogil=True)
def smoothed_runs(x, limit):  # pragma: no cover - compiled
    """x (M,) float64 -> (R, 2) int64, [start, end) of each run where the
    3-frame moving average of x is under limit."""
    m = x.size
    out = np.empty((m // 2 + 1, 2), np.int64)
    runs = 0
    start = -1
    for t in range(m):
        if m == 1:
            s = x[0]
        elif t == 0:
            s = (x[0] + x[1]) / 2.0
        elif t == m - 1:
            s = (x[m - 2] + x[m - 1]) / 2.0
        else:
            s = ((x[t - 1] + x[t]) + x[t + 1]) / 3.0
        if s < limit:
            if start < 0:
                start = t
        elif start >= 0:
            out[runs, 0] = start
            out[runs, 1] = t
            runs += 1
            start = -1
    if start >= 0:
        out[runs, 0] = start
        out[runs, 1] = m
        runs += 1
    return out[:runs]


@njit(cache=True, nogil=True)
def windowed_lag_profiles(angle, starts, window, max_lag):  # pragma: no cover - compiled
    """angle (N, N) float64, starts (K,) int64 -> (K, max_lag + 1): the mean of
    angle[i, i + lag] over i in [s, s + window − lag) for each start s, from a
    running sum along each diagonal added left to right (as ``np.cumsum`` adds)."""
    n = angle.shape[0]
    out = np.empty((starts.size, max_lag + 1))
    sums = np.empty(n + 1)
    for lag in range(max_lag + 1):
        sums[0] = 0.0
        acc = 0.0
        for i in range(n - lag):
            acc = acc + angle[i, i + lag] if i else angle[0, lag]
            sums[i + 1] = acc
        count = window - lag
        for k in range(starts.size):
            out[k, lag] = (sums[starts[k] + count] - sums[starts[k]]) / count
    return out


@njit(cache=True, nogil=True)
def _grown(table, means, used):  # pragma: no cover - compiled
    if used < table.shape[0]:
        return table, means
    bigger = np.empty((2 * table.shape[0], 3), np.int64)
    bigger[:used] = table[:used]
    wider = np.empty(2 * table.shape[0])
    wider[:used] = means[:used]
    return bigger, wider


@njit(cache=True, nogil=True)
def _walk_buffers(n):  # pragma: no cover - compiled
    """A diagonal's values (n,), and a first table of runs and their means."""
    return np.empty(n), np.empty((16, 3), np.int64), np.empty(16)


@njit(cache=True, nogil=True)
def diagonal_run_table(angle, lags, limit, min_len):  # pragma: no cover - compiled
    """angle (N, N) float64, lags (L,) int64 -> ((R, 3) int64 of (lag, start,
    end), (R,) float64 means): along each off-diagonal angle[i, i + lag], the
    runs of at least min_len frames where its 3-frame moving average is under
    limit, with the mean angle over each run as ``np.mean`` gives it."""
    n = angle.shape[0]
    values, table, means = _walk_buffers(n)
    used = 0
    for lag in lags:
        m = n - lag
        for i in range(m):
            values[i] = angle[i, i + lag]
        runs = smoothed_runs(values[:m], limit)
        for r in range(runs.shape[0]):
            a, b = runs[r, 0], runs[r, 1]
            if b - a >= min_len:
                table, means = _grown(table, means, used)
                table[used, 0], table[used, 1], table[used, 2] = lag, a, b
                means[used] = numpy_sum(values, a, b - a) / (b - a)
                used += 1
    return table[:used], means[:used]


@njit(cache=True, nogil=True)
def anti_diagonal_run_table(angle, ks, limit, min_len, reach):  # pragma: no cover - compiled
    """angle (N, N) float64, ks (K,) int64 -> ((R, 3) int64 of (k, i_lo, i_hi),
    (R,) float64 means): along each anti-diagonal i + j = k, over its pairs with
    i < j from the lowest i, the runs of at least min_len pairs where the 3-pair
    moving average is under limit and whose inner end comes within 2·reach
    frames of the identity axis, with each run's mean as ``np.mean`` gives it."""
    n = angle.shape[0]
    values, table, means = _walk_buffers(n)
    used = 0
    for k in ks:
        i0 = max(0, k - (n - 1))
        count = (k + 1) // 2 - i0
        if count < min_len:
            continue
        for s in range(count):
            values[s] = angle[i0 + s, k - i0 - s]
        runs = smoothed_runs(values[:count], limit)
        for r in range(runs.shape[0]):
            a, b = runs[r, 0], runs[r, 1]
            gap = (k - (i0 + b - 1)) - (i0 + b - 1)
            if b - a >= min_len and gap <= 2 * reach:
                table, means = _grown(table, means, used)
                table[used, 0], table[used, 1], table[used, 2] = k, i0 + a, i0 + b
                means[used] = numpy_sum(values, a, b - a) / (b - a)
                used += 1
    return table[:used], means[:used]


@njit(cache=True, nogil=True)
def near_axis_minima(angle, count):  # pragma: no cover - compiled
    """angle (N, N) float64 -> (2N,): for each anti-diagonal k = i + j the least
    angle[i, j] over its pairs with j − i in 1..2·count (NaN if one is NaN, as
    np.minimum has it; inf where there is none)."""
    n = angle.shape[0]
    out = np.full(2 * n, np.inf)
    for gap in range(1, 2 * count + 1):
        for i in range(n - gap):
            k = 2 * i + gap
            v = angle[i, i + gap]
            if v != v:
                out[k] = v
            elif v < out[k]:
                out[k] = v
    return out


@njit(cache=True, nogil=True)
def isolated_spots(rows, cols, n, radius, most):  # pragma: no cover - compiled
    """Candidate cells (rows, cols) (K,) int64, best first -> the positions of
    those kept: each cell not within ``radius`` (a square) of a cell kept
    before it, among the first ``most`` candidates."""
    taken = np.zeros((n, n), np.bool_)
    kept = np.empty(min(rows.size, most), np.int64)
    used = 0
    for k in range(min(rows.size, most)):
        a, b = rows[k], cols[k]
        if taken[a, b]:
            continue
        kept[used] = k
        used += 1
        for r in range(max(0, a - radius), min(n, a + radius + 1)):
            for c in range(max(0, b - radius), min(n, b + radius + 1)):
                taken[r, c] = True
    return kept[:used]
