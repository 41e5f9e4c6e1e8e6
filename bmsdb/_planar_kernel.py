"""The planar decoder of stored spectra in a compiled loop (numba): uint16
arithmetic modulo 2**16, so the same codes as the numpy decoder it replaced
(``tests/naive_planar.py`` is the plain-Python reference both are tested
against). Ingest decodes every coded array to check it, and the numpy form's
row-by-row sums cost a short clip 1.5 ms."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def decode_band(residuals, far_from, far_factor, no_pair):  # pragma: no cover - compiled
    """(M, W) uint16 zig-zag planar residuals -> (M, W) uint16 codes: unzigzag,
    d[i, k] = r[i, k] + d[i−1, k+1] (0 past the band and above the first row),
    codes the running sum of d along each row, columns from far_from times
    far_factor, and no_pair where i + k reaches past the last row."""
    m, w = residuals.shape
    out = np.empty((m, w), np.uint16)
    above = np.zeros(w + 1, np.int64)        # d of the row above
    row = np.zeros(w + 1, np.int64)
    for i in range(m):
        total = 0
        for k in range(w):
            z = np.int64(residuals[i, k])
            r = (z >> 1) ^ (0xFFFF if z & 1 else 0)
            d = (r + above[k + 1]) & 0xFFFF
            row[k] = d
            total = (total + d) & 0xFFFF
            if k >= far_from and far_factor != 1:
                out[i, k] = (total * far_factor) & 0xFFFF
            else:
                out[i, k] = total
        for k in range(w):
            above[k] = row[k]
        for k in range(max(0, m - i), w):
            out[i, k] = no_pair
    return out
