"""The BVH frame scanner: one pass over the MOTION bytes, compiled with numba.

Numbers are converted with the AMC scanner's exact Clinger fast path
(:func:`bmsdb.io._amc_scan._fast_number`), so a value is the very double that
``float(token)`` gives; tokens off that path are listed for Python to convert.
The scanner knows how many frames and channels the header promised and stops
at the first line that does not fit; :mod:`bmsdb.io.bvh` then reads the
section again line by line to name the exact problem.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from . import _amc_scan
from ._amc_scan import _POW10, _fast_number
from .._kernel_cache import renew_stale

# this module's kernels compile _amc_scan's into them, which numba's cache does not see
renew_stale(__file__, _amc_scan.__file__)

__all__ = ["scan_bvh_frames", "_POW10", "FITS", "DOES_NOT_FIT"]

FITS = 0
DOES_NOT_FIT = 1


@njit(cache=True, nogil=True)
def scan_bvh_frames(buf, n_frames, n_channels, max_slow, pow10):  # pragma: no cover - compiled
    """Scan frame lines of exactly n_channels numbers each, n_frames of them.

    buf: (n,) uint8, the bytes after the ``Frame Time`` line, holding no control
    byte but tab, LF and CR (the reader refuses the others first), so every byte
    up to 32 separates tokens and only LF ends a line. Blank lines are skipped.
    Returns (status, values, slow_at, n_slow): values is (n_frames·n_channels,)
    float64 in file order; a token off the fast path is NaN there and its byte
    offset is in slow_at[:n_slow], in file order. status is DOES_NOT_FIT when a
    line holds another count of tokens, when there are more or fewer frame lines
    than n_frames, or when more than max_slow tokens are off the fast path.
    """
    n = buf.shape[0]
    values = np.empty(n_frames * n_channels, np.float64)
    slow_at = np.empty(max_slow, np.int64)
    n_slow = 0
    frame = 0
    on_line = 0          # tokens seen on the current line
    k = 0                # next slot in values
    i = 0
    while i < n:
        c = buf[i]
        if c == 10:
            if on_line:
                if on_line != n_channels:
                    return DOES_NOT_FIT, values, slow_at, n_slow
                frame += 1
                on_line = 0
            i += 1
            continue
        if c <= 32:
            i += 1
            continue
        t0 = i
        i += 1
        while i < n and buf[i] > 32:
            i += 1
        if frame >= n_frames or on_line >= n_channels:
            return DOES_NOT_FIT, values, slow_at, n_slow
        ok, value = _fast_number(buf, t0, i, pow10)
        if not ok:
            if n_slow >= max_slow:
                return DOES_NOT_FIT, values, slow_at, n_slow
            slow_at[n_slow] = t0
            n_slow += 1
            value = np.nan
        values[k] = value
        k += 1
        on_line += 1
    if on_line:
        if on_line != n_channels:
            return DOES_NOT_FIT, values, slow_at, n_slow
        frame += 1
    if frame != n_frames:
        return DOES_NOT_FIT, values, slow_at, n_slow
    return FITS, values, slow_at, n_slow
