"""Lossless coding of a stored spectrum's uint16 codes before gzip (clip format 5).

A band ``b[i, k]`` holds ``X[i, i + k]`` of a smooth matrix X (Z or Z*, whose
values change little from one pair of frames to the next), ``NO_PAIR`` where
``i + k`` reaches the last row. It is stored as the residual of the planar
predictor in matrix coordinates, X[i, j] ≈ X[i−1, j] + X[i, j−1] − X[i−1, j−1],
which in band coordinates is

    r[i, k] = d[i, k] − d[i−1, k+1],   d[i, k] = b[i, k] − b[i, k−1]

(d of a column before the first, of a row before the first, and of the lag past
the band are 0). All arithmetic is modulo 2**16 (uint16 wrapping), so the coding
is exact whatever the values; each residual is zig-zag mapped (0, −1, 1, −2 ->
0, 1, 2, 3) so that small ones of either sign have a zero high byte, which
HDF5's shuffle filter and gzip then find. Cells past the end are stored as 0 and
restored as ``NO_PAIR`` from the shape. Columns from ``far_from`` on may be kept
in units of ``far_factor`` codes (the band past ``exact_lags``, whose codes are
multiples of it: :class:`bmsdb.spectra.stored.SpectraParams.far_step_deg`).

A symmetric matrix (the coarse level) is stored as its upper band, the same way.

Measured on the 63 s Bandai-Namco dance (README "Stored spectra"): Z and Z* bands
2.46 -> 1.60 MB at gzip level 4 (6.1 bits per cell of entropy left at the exact
lags, against 9.2 for the best single neighbour and 7.2 for LOCO-I's median
predictor), the coarse level 0.24 -> 0.10 MB. ``tests/naive_planar.py`` is a
plain-Python reference of the decoder.
"""
from __future__ import annotations

import numpy as np

from ..spectra.stored import NO_PAIR   # the code of a band cell past the clip's end


def zigzag(r: np.ndarray) -> np.ndarray:
    """uint16 residuals read as int16 -> uint16, small magnitudes small."""
    s = r.astype(np.uint16, copy=False).view(np.int16).astype(np.int32)
    return ((s << 1) ^ (s >> 15)).astype(np.uint16)


def unzigzag(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=np.uint16)
    sign = z & np.uint16(1)
    np.negative(sign, out=sign)                    # 0 or 0xFFFF
    return (z >> np.uint16(1)) ^ sign


def past_end(shape) -> np.ndarray:
    """True where a band cell (i, k) of an (M, W) band lies past the last row."""
    m, w = shape
    return np.arange(m)[:, None] + np.arange(w)[None, :] >= m


def encode_band(codes: np.ndarray, far_from: int | None = None, far_factor: int = 1) -> np.ndarray:
    """An (M, W) band of uint16 codes -> (M, W) uint16 zig-zag planar residuals.
    ValueError unless exactly the cells past the end hold NO_PAIR and the columns
    from ``far_from`` are multiples of ``far_factor``."""
    b = np.array(codes, dtype=np.uint16)
    if b.ndim != 2:
        raise ValueError("a band is two-dimensional")
    end = past_end(b.shape)
    if not np.array_equal(b == NO_PAIR, end):
        raise ValueError("the band's NO_PAIR cells are not those past the clip's end")
    b[end] = 0
    if far_factor != 1:
        far = b[:, far_from:]
        if np.any(far % far_factor):
            raise ValueError(f"the far lags are not multiples of {far_factor} codes")
        far //= far_factor
    d = np.diff(b, axis=1, prepend=np.uint16(0))          # wraps modulo 2**16
    r = d.copy()
    r[1:, :-1] -= d[:-1, 1:]
    r[end] = 0
    return zigzag(r)


def decode_band(residuals: np.ndarray, far_from: int | None = None, far_factor: int = 1
                ) -> np.ndarray:
    """The inverse of :func:`encode_band`: (M, W) uint16 codes, NO_PAIR past the end
    (compiled: :mod:`bmsdb._planar_kernel`)."""
    from .._planar_kernel import decode_band as compiled
    r = np.ascontiguousarray(residuals, dtype=np.uint16)
    if r.ndim != 2:
        raise ValueError("a band is two-dimensional")
    start = r.shape[1] if far_from is None or far_factor == 1 else int(far_from)
    return compiled(r, start, int(far_factor), int(NO_PAIR))


def upper_band(matrix: np.ndarray) -> np.ndarray:
    """A square matrix's upper triangle as a band: ``out[i, k] = A[i, i + k]``,
    NO_PAIR past the end."""
    a = np.asarray(matrix)
    p = a.shape[0]
    i, k = np.arange(p)[:, None], np.arange(p)[None, :]
    out = a[i, np.minimum(i + k, p - 1)].astype(np.uint16)
    out[i + k >= p] = NO_PAIR
    return out


def encode_symmetric(matrix: np.ndarray) -> np.ndarray:
    """A symmetric (P, P) uint16 matrix with no NO_PAIR -> its upper band coded
    (:func:`encode_band`). ValueError when it is not symmetric."""
    a = np.asarray(matrix, dtype=np.uint16)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or not np.array_equal(a, a.T):
        raise ValueError("not a symmetric square matrix")
    if np.any(a == NO_PAIR):
        raise ValueError("a symmetric matrix to code holds NO_PAIR")
    return encode_band(upper_band(a))


def decode_symmetric(residuals: np.ndarray) -> np.ndarray:
    b = decode_band(residuals)
    p = b.shape[0]
    i, k = np.nonzero(~past_end(b.shape))
    out = np.empty((p, p), np.uint16)
    out[i, i + k] = b[i, k]
    out[i + k, i] = b[i, k]
    return out
