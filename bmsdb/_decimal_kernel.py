"""The decimal coding's search in a compiled loop (numba): for each value, the
shortest mantissa whose ``m / 10^-e`` (or ``m · 10^e``) gives the value back bit
for bit, as ``bmsdb.store.encoding.encode_decimal``'s numpy form (kept in
``tests/naive_decimal.py``) finds it, digit count by digit count; 5 ms a clip
at ingest, mostly that form's passes over the values still pending."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def decimal_codes(flat, magnitude, pow10, max_digits, negative_zero):  # pragma: no cover
    """flat (M,) float64, magnitude (M,) int64 (⌊log10 |x|⌋, 0 for zeros), pow10
    (23,) the exact powers of ten -> (mantissa (M,) int64, exponent (M,) int64,
    pending (P,) int64): the flat indices no mantissa of up to max_digits digits
    gives back (their mantissa and exponent 0); −0.0 gets exponent negative_zero."""
    n = flat.size
    mantissa = np.zeros(n, np.int64)
    exponent = np.zeros(n, np.int64)
    pending = np.empty(n, np.int64)
    missed = 0
    limit = 10.0 ** max_digits
    bits = flat.view(np.uint64)
    for i in range(n):
        x = flat[i]
        if x == 0.0 and bits[i] >> np.uint64(63):
            exponent[i] = negative_zero
            continue
        found = False
        for digits in range(1, max_digits + 1):
            e = magnitude[i] - (digits - 1)
            scale = pow10[min(abs(e), 22)]
            m = np.rint(x * scale) if e < 0 else np.rint(x / scale)
            if not (abs(e) <= 22 and abs(m) < limit):
                continue
            k = np.int64(m)
            back = np.float64(k) / scale if e < 0 else np.float64(k) * scale
            if back == x:      # −0.0, the one equal value of other bits, is coded above
                mantissa[i] = k
                exponent[i] = e
                found = True
                break
        if not found:
            pending[missed] = i
            missed += 1
    return mantissa, exponent, pending[:missed]
