"""The numpy form of the decimal coding's search that ``bmsdb/_decimal_kernel.py``
replaced: digit count by digit count over the values still pending, each
candidate mantissa decoded and compared bit for bit. The compiled search must
give the same mantissas, exponents and exceptions."""
from __future__ import annotations

import numpy as np

from bmsdb.store.encoding import (_POW10, MAX_DIGITS, MAX_EXCEPTION_FRACTION, NEGATIVE_ZERO,
                                  DecimalArray, _decode, _smallest_int)


def encode_decimal(values: np.ndarray) -> DecimalArray | None:
    """The decimal form of ``values``, from which ``decode_decimal`` gives them
    back bit for bit; None when too few values have one."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    if not np.isfinite(v).all():
        return None
    flat = v.ravel()
    mantissa, exponent, pending = search(flat)
    if pending.size > MAX_EXCEPTION_FRACTION * flat.size:
        return None
    return DecimalArray(mantissa.astype(_smallest_int(mantissa)).reshape(v.shape),
                        exponent.astype(np.int8).reshape(v.shape),
                        pending.astype(np.int64), flat[pending].copy())


def search(flat: np.ndarray):
    """(M,) finite float64 -> mantissa (M,), exponent (M,), pending (P,) int64."""
    magnitude = np.zeros(flat.shape, np.int64)
    nonzero = flat != 0
    magnitude[nonzero] = np.floor(np.log10(np.abs(flat[nonzero]))).astype(np.int64)
    mantissa = np.zeros(flat.shape, np.int64)
    exponent = np.zeros(flat.shape, np.int64)
    negative_zero = (flat == 0) & np.signbit(flat)
    exponent[negative_zero] = NEGATIVE_ZERO
    pending = np.flatnonzero(~negative_zero)
    # Shortest mantissa first: smaller integers compress better.
    for digits in range(1, MAX_DIGITS + 1):
        if pending.size == 0:
            break
        e = magnitude[pending] - (digits - 1)
        m = _mantissa_at(flat[pending], e)
        in_range = _exact(m, e)
        # Compare through the integer that is stored: -0.0 becomes 0 there.
        m = np.where(in_range, m, 0).astype(np.int64)
        back = _decode(m.astype(np.float64), e)
        exact = in_range & (back.view(np.uint64) == flat[pending].view(np.uint64))
        mantissa[pending[exact]] = m[exact]
        exponent[pending[exact]] = e[exact]
        pending = pending[~exact]
    return mantissa, exponent, pending


def _mantissa_at(x: np.ndarray, e: np.ndarray) -> np.ndarray:
    scale = _POW10[np.clip(np.abs(e), 0, 22)]
    with np.errstate(over="ignore", invalid="ignore"):
        return np.round(np.where(e < 0, x * scale, x / scale))


def _exact(m: np.ndarray, e: np.ndarray) -> np.ndarray:
    return (np.abs(e) <= 22) & (np.abs(m) < 10.0 ** MAX_DIGITS)
