"""numpy's pairwise summation in a compiled loop (numba), for kernels that must
give the bits numpy gives: ``np.add.reduce`` over a 1-D float64 array adds it in
blocks of 128 with eight running sums, halving longer arrays at a multiple of 8
(numpy's ``pairwise_sum``), so a plain left-to-right loop differs in the last
bits. Kernels that replace numpy code call this where the numpy code summed.

numba's on-disk cache of a kernel that calls these is not renewed by numba
when this file changes: the modules that call them renew theirs
(:func:`bmsdb._kernel_cache.renew_stale`)."""
from __future__ import annotations

import numpy as np
from numba import njit

BLOCK = 128    # numpy's PW_BLOCKSIZE


@njit(cache=True, nogil=True)
def numpy_sum(a, lo, n):  # pragma: no cover - compiled
    """``np.sum(a[lo:lo + n])`` of a float64 1-D array, to the bit: numpy starts
    a reduction from the identity 0.0 (so a sum of −0.0 is +0.0) and adds the
    pairwise sum of the values."""
    return 0.0 + pairwise_sum(a, lo, n)


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):  # pragma: no cover - compiled
    """numpy's sum of at most BLOCK values: eight running sums, then the rest."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def pairwise_sum(a, lo, n):  # pragma: no cover - compiled
    """numpy's pairwise sum of a[lo:lo + n] (float64, 1-D), its order and bits:
    a span over BLOCK values is halved at a multiple of 8 and its halves' sums
    added. Walked with a stack of its own, not by recursion."""
    if n <= BLOCK:
        return _block_sum(a, lo, n)
    los = np.empty(64, np.int64)
    ns = np.empty(64, np.int64)
    left = np.empty(64)
    stage = np.zeros(64, np.int64)      # 0: start, 1: left half summed
    los[0], ns[0], stage[0] = lo, n, 0
    top = 0
    value = 0.0
    returned = False
    while True:
        if returned:
            if top < 0:
                return value
            if stage[top] == 0:
                left[top] = value
                stage[top] = 1
                half = ns[top] // 2
                half -= half % 8
                top += 1
                los[top], ns[top], stage[top] = los[top - 1] + half, ns[top - 1] - half, 0
                returned = False
            else:
                value = left[top] + value
                top -= 1
            continue
        if ns[top] <= BLOCK:
            value = _block_sum(a, los[top], ns[top])
            top -= 1
            returned = True
            continue
        half = ns[top] // 2
        half -= half % 8
        top += 1
        los[top], ns[top], stage[top] = los[top - 1], half, 0
