"""Compiled run detection of the motif detectors (numba): the runs of a
diagonal's 3-frame centred moving average under a limit, exactly as
``bmsdb.motifs._runs(bmsdb.motifs._smooth(x, 3) < limit)`` finds them (the same
sums in the same order, so the same bits: ``np.convolve`` adds a window's values
left to right, and an edge averages the part of the window that exists)."""
from __future__ import annotations

import numpy as np
from numba import njit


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
