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
