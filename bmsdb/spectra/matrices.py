"""Similarity matrices Z (and Z_AB) and anti-similarity matrices Z* (and Z*_AB),
computed directly or in tiles, and the reductions that never hold N×N.

Pure array code. A state sequence is (N, J, 4) unit quaternions; ``twins`` (J,) is
the mirror permutation (``bmsdb.kinematics.mirror_permutation``); B defaults to A.

    Z_ij  = 1 − D(A_i, B_j)          Z*_ij = 1 − D(A_i, B*_j)

with D the weighted mean joint distance of the metric (``paper`` or ``chordal``,
see :mod:`.metrics`). Values are raw: rounding can put them ~1e-7 (float32) or
~1e-15 (float64) outside [0, 1]; nothing is clipped or forced.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator

import numpy as np

from ..errors import ParameterError
from ..kinematics import mirror_states
from . import kernels
from .metrics import check_metric, check_pair, check_states, check_twins, embed, normalized_weights

#: Default tile side (frames) of the tiled path.
DEFAULT_TILE = 1024
_DTYPES = (np.float32, np.float64)


def _check_dtype(dtype) -> np.dtype:
    dt = np.dtype(dtype)
    if dt.type not in _DTYPES:
        raise ParameterError(f"spectra are float32 or float64, not {dt}")
    return dt


# the mirror's sign on each quaternion component, (w, x, y, z) -> (w, x, −y, −z)
_MIRROR_SIGNS = np.array([1.0, 1.0, -1.0, -1.0])


def _mirrored(q: np.ndarray, twins: np.ndarray) -> np.ndarray:
    """``kinematics.mirror_states`` in q's own dtype (float32 stays float32, so a
    long clip's mirror costs half the memory). (N, J, 4) -> (N, J, 4)."""
    return q[:, twins] * _MIRROR_SIGNS.astype(q.dtype)


class _Sides:
    """A and the sides B (and B*) prepared once for any number of blocks:
    quaternions transposed to (J, 4, N) for the paper kernel, or embeddings for
    the chordal product. Holds O(N·J) values, never a block."""

    def __init__(self, qa, qb, twins, metric, weights, dtype, mirror: bool, plain: bool = True):
        check_metric(metric)
        self.metric = metric
        self.dtype = _check_dtype(dtype)
        qa, qb = check_pair(qa, qb)
        n_joints = qa.shape[1]
        self.w = normalized_weights(weights, n_joints)
        if mirror and twins is None:
            raise ParameterError("Z* needs the mirror permutation (twins) of the joints")
        qb = np.asarray(qb, dtype=self.dtype)
        sides = [qb] if plain else []
        if mirror:
            sides.append(_mirrored(qb, check_twins(twins, n_joints)))
        self.shape = (qa.shape[0], qb.shape[0])
        self.count = len(sides)
        if metric == "paper":
            self.a = np.ascontiguousarray(qa, dtype=self.dtype)
            self.b = [np.ascontiguousarray(side.transpose(1, 2, 0)) for side in sides]
            self.wk = self.w.astype(self.dtype)
        else:
            # B gets its own embedding even when it is A: numpy's special case for
            # E·Eᵀ (syrk, then a symmetrising copy) ran slower here than a plain product
            self.a = embed(qa, self.w, dtype=self.dtype)
            self.b = [embed(side, self.w, dtype=self.dtype) for side in sides]

    def block(self, rows: slice, cols: slice) -> np.ndarray:
        """The spectra of A[rows] against each side's [cols]: (S, rows, cols)."""
        n_rows = len(range(*rows.indices(self.shape[0])))
        n_cols = len(range(*cols.indices(self.shape[1])))
        out = np.empty((self.count, n_rows, n_cols), dtype=self.dtype)
        if self.metric == "paper":
            sides = np.stack([b[..., cols] for b in self.b])  # (S, J, 4, cols), contiguous
            kernels.paper_similarity(self.a[rows], sides, self.wk, out)
        else:
            a = self.a[rows]
            for s, b in enumerate(self.b):
                np.matmul(a, b[cols].T, out=out[s])
        return out


def similarity(qa, qb=None, *, metric: str = "paper", weights=None,
               dtype=np.float64) -> np.ndarray:
    """Z (B omitted) or the cross-spectrum Z_AB: (Na, J, 4), (Nb, J, 4) -> (Na, Nb).

    ``Z_ij = Σ wₖ sₖ / Σw`` with ``sₖ = |aₖ·bₖ|`` (paper) or ``(aₖ·bₖ)²`` (chordal).
    ``dtype`` float64 (default) or float32 (half the memory, twice the speed, ~1e-7).
    """
    sides = _Sides(qa, qb, None, metric, weights, dtype, mirror=False)
    return sides.block(slice(None), slice(None))[0]


def anti_similarity(qa, qb=None, *, twins, metric: str = "paper", weights=None,
                    dtype=np.float64) -> np.ndarray:
    """Z* (B omitted) or Z*_AB, A against the mirror image of B: -> (Na, Nb)."""
    sides = _Sides(qa, qb, twins, metric, weights, dtype, mirror=True, plain=False)
    return sides.block(slice(None), slice(None))[0]


def bilateral_spectra(qa, qb=None, *, twins, metric: str = "paper", weights=None,
                      dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """(Z, Z*) — or (Z_AB, Z*_AB) — in one pass: -> two (Na, Nb) arrays.

    The two are views of one (2, Na, Nb) block; memory is 2·Na·Nb·itemsize.
    """
    sides = _Sides(qa, qb, twins, metric, weights, dtype, mirror=True)
    both = sides.block(slice(None), slice(None))
    return both[0], both[1]


# ---- tiles ---------------------------------------------------------------------

@dataclass(frozen=True)
class SpectrumTile:
    """One tile: ``Z[rows, cols]`` and ``Zs[rows, cols]`` (None without twins)."""

    rows: slice
    cols: slice
    Z: np.ndarray
    Zs: np.ndarray | None


def spectrum_tiles(qa, qb=None, *, twins=None, metric: str = "paper", weights=None,
                   tile: int = DEFAULT_TILE, dtype=np.float32) -> Iterator[SpectrumTile]:
    """The spectra tile by tile, row-major: at most ``tile × tile`` per array.

    Each tile is fresh (consumers may keep it). Memory: the sides, O(N·J), plus
    one tile, ``(1 or 2)·tile²·itemsize`` (8 MB for two float32 tiles of 1024²),
    plus whatever the consumer keeps. Values equal the direct path's to rounding.
    """
    if not (isinstance(tile, (int, np.integer)) and tile >= 1):
        raise ParameterError(f"tile must be a positive number of frames, got {tile!r}")
    sides = _Sides(qa, qb, twins, metric, weights, dtype, mirror=twins is not None)
    n_rows, n_cols = sides.shape
    for r0 in range(0, n_rows, tile):
        rows = slice(r0, min(n_rows, r0 + tile))
        for c0 in range(0, n_cols, tile):
            cols = slice(c0, min(n_cols, c0 + tile))
            out = sides.block(rows, cols)
            yield SpectrumTile(rows, cols, out[0], out[1] if sides.count > 1 else None)
            del out  # so a consumer that drops the tile frees it before the next one


def _bin_starts(span: slice, block: int) -> tuple[int, int, np.ndarray]:
    """Blocks that frames [span) touch: (first block, last + 1, offsets in the span
    where each block's part starts)."""
    first, last = span.start // block, (span.stop - 1) // block + 1
    starts = np.maximum(np.arange(first, last) * block, span.start) - span.start
    return first, last, starts


def _add_block_sums(acc, values, rows: slice, cols: slice, block: int) -> None:
    """acc[blocks] += sums of values over each block, in float64, a few row blocks
    at a time (a float64 copy of a whole float32 tile would double its memory)."""
    c_first, c_last, c_starts = _bin_starts(cols, block)
    r_first, r_last, r_starts = _bin_starts(rows, block)
    r_ends = np.append(r_starts[1:], rows.stop - rows.start)
    group = max(1, 64 // block)
    for g in range(0, r_starts.size, group):
        lo, hi = r_starts[g], r_ends[min(g + group, r_starts.size) - 1]
        part = np.add.reduceat(values[lo:hi].astype(np.float64), r_starts[g:g + group] - lo,
                               axis=0)
        acc[r_first + g:r_first + g + part.shape[0], c_first:c_last] += np.add.reduceat(
            part, c_starts, axis=1)


def block_counts(n: int, block: int) -> np.ndarray:
    """Frames in each block of ``block`` frames: (ceil(n / block),)."""
    edges = np.minimum(np.arange(0, n + block, block), n)
    return np.diff(edges)[: -(-n // block)]


def block_means(tiles: Iterable[SpectrumTile], shape: tuple[int, int], block: int):
    """Tile-wise reduction to block means: each output cell is the mean of a
    ``block × block`` square (smaller at the far edges).

    tiles: any tiling of a (Na, Nb) spectrum -> (Zbar, Zsbar), each
    (ceil(Na/block), ceil(Nb/block)) float64; Zsbar is None when the tiles have
    no Z*. Memory: the two outputs plus one tile's row sums.
    """
    if not (isinstance(block, (int, np.integer)) and block >= 1):
        raise ParameterError(f"block must be a positive number of frames, got {block!r}")
    n_rows, n_cols = shape
    rows_c, cols_c = block_counts(n_rows, block), block_counts(n_cols, block)
    sums = None
    for t in tiles:
        if sums is None:
            sums = [np.zeros((rows_c.size, cols_c.size)) for _ in
                    range(1 if t.Zs is None else 2)]
        for acc, values in zip(sums, (t.Z, t.Zs)):
            _add_block_sums(acc, values, t.rows, t.cols, block)
        del t, values  # free this tile before the generator makes the next
    if sums is None:
        raise ParameterError("no tiles to reduce")
    for acc in sums:  # in place: a P×P temporary per division would double the memory
        acc /= rows_c[:, None]
        acc /= cols_c[None, :]
    return sums[0], (sums[1] if len(sums) > 1 else None)


def block_mean_spectra(qa, qb=None, *, twins=None, block: int, metric: str = "paper",
                       weights=None, tile: int = DEFAULT_TILE, dtype=np.float32):
    """Decimated (Z, Z*): block means of ``block × block`` frames, computed tile by
    tile (tile side rounded to a multiple of ``block``). -> two
    (ceil(Na/block), ceil(Nb/block)) float64 arrays (Z* None without twins).

    Peak memory beyond the inputs: the outputs 2·P²·8 B (P the output side), the
    sides O(N·J), and one tile 2·T²·itemsize plus its row sums 2·(T²/block)·8 B.
    """
    qa, qb = check_pair(qa, qb)
    tile = max(block, (tile // block) * block)
    tiles = spectrum_tiles(qa, qb, twins=twins, metric=metric, weights=weights,
                           tile=tile, dtype=dtype)
    return block_means(tiles, (qa.shape[0], qb.shape[0]), block)


# ---- lag profiles ----------------------------------------------------------------

def lag_profile(spectrum, max_lag: int | None = None) -> np.ndarray:
    """Mean of a square spectrum along each off-diagonal, upper and lower together:
    ``p[k] = mean(M[i, i+k] and M[i+k, i])``, k = 0..max_lag (default N − 1).
    (N, N) -> (max_lag + 1,). For Z (symmetric) it is the mean of one diagonal."""
    m = np.asarray(spectrum)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ParameterError(f"a lag profile needs a square spectrum, got shape {m.shape}")
    n = m.shape[0]
    max_lag = _check_max_lag(max_lag, n, default=n - 1)
    return np.array([0.5 * (np.diagonal(m, k).mean() + np.diagonal(m, -k).mean())
                     for k in range(max_lag + 1)])


def _check_max_lag(max_lag, n, default):
    if max_lag is None:
        return default
    if not (isinstance(max_lag, (int, np.integer)) and 0 <= max_lag < n):
        raise ParameterError(f"max_lag must be a whole number of frames in [0, {n - 1}], "
                             f"got {max_lag!r}")
    return int(max_lag)


@dataclass(frozen=True)
class LagProfiles:
    """Lag profiles of one clip's spectra: ``z[k]`` the mean of Z along lag k,
    ``zs[k]`` that of Z* (upper and lower diagonal), k = 0..max_lag frames."""

    z: np.ndarray
    zs: np.ndarray | None


def lag_profiles(q, *, twins=None, metric: str = "paper", weights=None,
                 max_lag: int | None = None) -> LagProfiles:
    """The lag profiles of Z and Z* straight from the states, without the matrices:
    O(N·max_lag·J) time, O(N·J) memory. (N, J, 4) -> LagProfiles of (max_lag + 1,).
    ``max_lag`` defaults to N // 2 (every lag then averages at least half the clip)."""
    check_metric(metric)
    q = np.ascontiguousarray(check_states(q), dtype=np.float64)
    n, n_joints = q.shape[:2]
    w = normalized_weights(weights, n_joints)
    max_lag = _check_max_lag(max_lag, n, default=n // 2)
    counts = n - np.arange(max_lag + 1)
    squared = metric == "chordal"

    def frames_last(x):
        return np.ascontiguousarray(x.transpose(1, 2, 0))

    def sums(a, b):
        out = np.empty(max_lag + 1)
        kernels.lag_similarity_sums(a, b, w, max_lag, squared, out)
        return out

    qt = frames_last(q)
    z = sums(qt, qt) / counts
    zs = None
    if twins is not None:
        qm = frames_last(mirror_states(q, check_twins(twins, n_joints)))
        zs = (sums(qt, qm) + sums(qm, qt)) / (2.0 * counts)
    return LagProfiles(z, zs)
