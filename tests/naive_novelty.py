"""The numpy form of Foote's novelty that ``bmsdb/_novelty_kernel.py`` replaced:
block by block, boolean masks of the kernel's two signs inside the matrix, each
side's weighted mean by numpy's sums. The compiled kernel must give its bits."""
from __future__ import annotations

import numpy as np

from bmsdb.segmentation import checkerboard


def foote_novelty(sim: np.ndarray, half: int) -> np.ndarray:
    m = sim.shape[0]
    kernel = checkerboard(half)
    sign = np.sign(kernel)
    padded = np.full((m + 2 * half, m + 2 * half), np.nan)
    padded[half:half + m, half:half + m] = sim
    out = np.zeros(m)
    for t in range(m):
        block = padded[t:t + 2 * half, t:t + 2 * half]
        inside = ~np.isnan(block)
        plus, minus = inside & (sign > 0), inside & (sign < 0)
        if not plus.any() or not minus.any():
            continue
        w = np.abs(kernel)
        within = (block[plus] * w[plus]).sum() / w[plus].sum()
        across = (block[minus] * w[minus]).sum() / w[minus].sum()
        out[t] = max(0.0, within - across)
    return out
