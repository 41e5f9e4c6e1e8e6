"""Foote's novelty in a compiled loop (numba), to the bit of the numpy form it
replaced (kept as the reference in ``tests/naive_novelty.py``): at each block the
kernel's cells inside the matrix are taken row by row, as boolean indexing takes
them, and each side's weighted values and weights are summed in numpy's order.
The numpy form cost 15 ms a clip at ingest, mostly its per-block calls."""
from __future__ import annotations

import numpy as np
from numba import njit

from . import _pairwise
from ._pairwise import numpy_sum
from ._kernel_cache import renew_stale

# this module's kernels compile _pairwise's into them, which numba's cache does not see
renew_stale(__file__, _pairwise.__file__)


@njit(cache=True, nogil=True)
def foote_novelty(sim, kernel):  # pragma: no cover - compiled
    """sim (m, m) float64, kernel (2h, 2h) float64 (Foote's, + on the diagonal
    blocks, no zero cell) -> (m,): at each block t, the kernel centred on (t, t)
    and cut at the edges; the weighted mean of sim where the kernel is positive
    minus that where it is negative, or 0 where either is empty or below 0.
    Cells of sim that are NaN count as outside."""
    m = sim.shape[0]
    size = kernel.shape[0]
    half = size // 2
    out = np.zeros(m)
    within = np.empty(size * size)
    within_w = np.empty(size * size)
    across = np.empty(size * size)
    across_w = np.empty(size * size)
    for t in range(m):
        p = 0
        q = 0
        for r in range(size):
            i = t - half + r
            if i < 0 or i >= m:
                continue
            for c in range(size):
                j = t - half + c
                if j < 0 or j >= m:
                    continue
                x = sim[i, j]
                if x != x:
                    continue
                k = kernel[r, c]
                w = abs(k)
                if k > 0:
                    within[p] = x * w
                    within_w[p] = w
                    p += 1
                else:
                    across[q] = x * w
                    across_w[q] = w
                    q += 1
        if p == 0 or q == 0:
            continue
        d = numpy_sum(within, 0, p) / numpy_sum(within_w, 0, p) \
            - numpy_sum(across, 0, q) / numpy_sum(across_w, 0, q)
        if d > 0.0:
            out[t] = d
    return out
