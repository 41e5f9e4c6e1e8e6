"""Compiled kernels for the paper metric (numba).

``1 − |q·p|`` has no matrix-product form (the ``|·|`` sits inside the joint sum),
so it gets a blocked kernel: rows of A in parallel blocks, columns of B in blocks
that stay in cache while a row block uses them, two rows of A per pass so each
loaded column of B serves twice, and an inner loop over columns that LLVM
vectorises. Three details keep it vectorised: B is laid out (J, 4, M) so the
inner loop reads contiguous columns from a single base array; the inner loop
runs over unsigned indices (numba's wraparound test for a possibly negative
signed index defeats the vectoriser); and no more than two output rows are
written per loop (each more adds run-time alias checks, and past LLVM's limit
of eight it gives up).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange, uint64

ROW_BLOCK = 64       # rows of A per parallel work item
COLUMN_BLOCK = 1024  # columns of B kept in cache: J·4·1024 values (240 KB at J = 15, f32)


@njit(fastmath=True, cache=True, nogil=True)
def _add_abs_dots(row, b, k, j0, j1, a0, a1, a2, a3, wk):  # pragma: no cover - compiled
    """row[j] += wk·|a·b[k, :, j]| for j in [j0, j1)."""
    for j in range(uint64(j0), uint64(j1)):
        row[j] += wk * abs(a0 * b[k, 0, j] + a1 * b[k, 1, j] + a2 * b[k, 2, j] + a3 * b[k, 3, j])


@njit(fastmath=True, cache=True, nogil=True)
def add_abs_dots_two_rows(row0, row1, b, k, j0, j1, a00, a01, a02, a03,
                           a10, a11, a12, a13, wk):  # pragma: no cover - compiled
    """The same for two rows of A at once, sharing each load of b."""
    for j in range(uint64(j0), uint64(j1)):
        x0, x1, x2, x3 = b[k, 0, j], b[k, 1, j], b[k, 2, j], b[k, 3, j]
        row0[j] += wk * abs(a00 * x0 + a01 * x1 + a02 * x2 + a03 * x3)
        row1[j] += wk * abs(a10 * x0 + a11 * x1 + a12 * x2 + a13 * x3)


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def paper_similarity(a, sides, w, out):  # pragma: no cover - compiled
    """out[s, i, j] = Σ_k w[k]·|a[i, k]·sides[s, k, :, j]|, the paper metric's Z.

    a (N, J, 4) C-contiguous; sides (S, J, 4, M): B and, for Z*, the mirrored B,
    transposed; w (J,) normalised; out (S, N, M), written whole. One dtype throughout
    (float32 accumulates in float32: error ~1e-7). Each value sums its joints in
    order k = 0..J−1 whatever the blocking, so tiles reproduce the direct result.
    """
    n = a.shape[0]
    n_sides, m = sides.shape[0], sides.shape[3]
    n_row_blocks = (n + ROW_BLOCK - 1) // ROW_BLOCK
    for rb in prange(n_row_blocks):
        i0 = rb * ROW_BLOCK
        i1 = min(n, i0 + ROW_BLOCK)
        for j0 in range(0, m, COLUMN_BLOCK):
            j1 = min(m, j0 + COLUMN_BLOCK)
            for s in range(n_sides):
                _column_block(a[i0:i1], sides[s], w, out[s, i0:i1], j0, j1)


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def lag_similarity_sums(a, b, w, max_lag, squared, out):  # pragma: no cover - compiled
    """out[k] = Σ_i sim(a[i], b[i + k]) for k = 0..max_lag: sums along the k-th
    upper diagonal of the similarity of A and B, without the matrix.
    sim = Σ_j w[j]·|a·b| (paper) or Σ_j w[j]·(a·b)² (``squared``, chordal).
    a, b (J, 4, N) float64 (frames last, so the loop over frames reads
    contiguous values and vectorises); out (max_lag + 1,) float64."""
    n_joints, n = a.shape[0], a.shape[2]
    for k in prange(max_lag + 1):
        total = 0.0
        for j in range(n_joints):
            a0, a1, a2, a3 = a[j, 0], a[j, 1], a[j, 2], a[j, 3]
            b0, b1, b2, b3 = b[j, 0, k:], b[j, 1, k:], b[j, 2, k:], b[j, 3, k:]
            s = 0.0
            if squared:
                for i in range(uint64(n - k)):
                    d = a0[i] * b0[i] + a1[i] * b1[i] + a2[i] * b2[i] + a3[i] * b3[i]
                    s += d * d
            else:
                for i in range(uint64(n - k)):
                    s += abs(a0[i] * b0[i] + a1[i] * b1[i] + a2[i] * b2[i] + a3[i] * b3[i])
            total += w[j] * s
        out[k] = total


@njit(fastmath=True, cache=True, nogil=True)
def _column_block(a, b, w, out, j0, j1):  # pragma: no cover - compiled
    """out[:, j0:j1] of :func:`paper_similarity` (one row block and side) and of
    :func:`paper_similarity_by_columns`, two rows of A per pass."""
    n, n_joints = a.shape[0], a.shape[1]
    i = 0
    while i + 1 < n:
        row0, row1 = out[i], out[i + 1]
        row0[j0:j1] = 0.0
        row1[j0:j1] = 0.0
        for k in range(n_joints):
            add_abs_dots_two_rows(row0, row1, b, k, j0, j1,
                                   a[i, k, 0], a[i, k, 1], a[i, k, 2], a[i, k, 3],
                                   a[i + 1, k, 0], a[i + 1, k, 1], a[i + 1, k, 2],
                                   a[i + 1, k, 3], w[k])
        i += 2
    if i < n:
        row = out[i]
        row[j0:j1] = 0.0
        for k in range(n_joints):
            _add_abs_dots(row, b, k, j0, j1, a[i, k, 0], a[i, k, 1], a[i, k, 2], a[i, k, 3], w[k])


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def paper_similarity_by_columns(a, b, w, out):  # pragma: no cover - compiled
    """out[i, j] = Σ_k w[k]·|a[i, k]·b[k, :, j]|, as :func:`paper_similarity` with one
    side, for few rows of A (a phrase's samples) against many columns of B (an
    archive's rows): columns in parallel blocks, so every core works whatever N.
    a (N, J, 4), b (J, 4, M), w (J,), out (N, M), one dtype; joints summed in order."""
    m = b.shape[2]
    for cb in prange((m + COLUMN_BLOCK - 1) // COLUMN_BLOCK):
        j0 = np.int64(cb) * COLUMN_BLOCK
        _column_block(a, b, w, out, j0, min(m, j0 + COLUMN_BLOCK))


@njit(fastmath=True, cache=True, nogil=True)
def paper_similarity_few_columns(a, b, w, out):  # pragma: no cover - compiled
    """:func:`paper_similarity_by_columns` in one thread, for a few thousand columns
    (starting threads would cost more than it saves)."""
    m = b.shape[2]
    for j0 in range(0, m, COLUMN_BLOCK):
        _column_block(a, b, w, out, j0, min(m, j0 + COLUMN_BLOCK))
