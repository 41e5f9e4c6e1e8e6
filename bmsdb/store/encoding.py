"""Exact, compact storage of AMC channel values.

AMC files print short decimals (CMU: six significant digits, ``-2.43511e-015``).
The float64 parsed from such a number is the double nearest to ``m·10^e`` for a
small integer mantissa ``m``, and IEEE division and multiplication are correctly
rounded, so ``m / 10^-e`` (or ``m · 10^e``) gives back the very same double when
``m`` and the power of ten are exact doubles. Integers shuffle and gzip to about a
third of the float64 bytes. Every value is checked after encoding; the few that
do not come back bit for bit (1e-30, 17-digit text, a parser that rounded
differently) are kept aside as float64 exceptions (−0.0 has an exponent code of its
own), and an array where they are
common is left to be stored as float64.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: |m| < 10^15 < 2^53, so every mantissa is an exact double.
MAX_DIGITS = 15
#: 10^0 .. 10^22 are the powers of ten that are exact doubles.
_POW10 = 10.0 ** np.arange(23)
#: More exceptions than this fraction of the values: not worth encoding.
MAX_EXCEPTION_FRACTION = 0.01
#: The exponent that marks −0.0 (mantissa 0): BVH exporters print "-0.000000" for
#: whole channels, which as exceptions sent short clips' values to float64 (clip
#: format 5; earlier files never hold it, so they decode as before).
NEGATIVE_ZERO = np.int8(127)


@dataclass(frozen=True)
class DecimalArray:
    """``values`` as ``mantissa · 10^exponent``, except at the flat indices
    ``exception_index``, which hold ``exception_value``."""

    mantissa: np.ndarray
    exponent: np.ndarray
    exception_index: np.ndarray
    exception_value: np.ndarray


def encode_decimal(values: np.ndarray) -> DecimalArray | None:
    """The decimal form of ``values``, from which ``decode_decimal`` gives them
    back bit for bit; None when too few values have one. Shortest mantissa
    first (smaller integers compress better); the search is compiled
    (:mod:`bmsdb._decimal_kernel`)."""
    from .._decimal_kernel import decimal_codes
    v = np.ascontiguousarray(values, dtype=np.float64)
    if not np.isfinite(v).all():
        return None
    flat = v.ravel()
    magnitude = np.zeros(flat.shape, np.int64)
    nonzero = flat != 0
    magnitude[nonzero] = np.floor(np.log10(np.abs(flat[nonzero]))).astype(np.int64)
    mantissa, exponent, pending = decimal_codes(flat, magnitude, _POW10, MAX_DIGITS,
                                                int(NEGATIVE_ZERO))
    if pending.size > MAX_EXCEPTION_FRACTION * flat.size:
        return None
    return DecimalArray(mantissa.astype(_smallest_int(mantissa)).reshape(v.shape),
                        exponent.astype(np.int8).reshape(v.shape),
                        pending.astype(np.int64), flat[pending].copy())


def decode_decimal(mantissa: np.ndarray, exponent: np.ndarray,
                   exception_index: np.ndarray | None = None,
                   exception_value: np.ndarray | None = None) -> np.ndarray:
    """float64 values from the parts of a :class:`DecimalArray`."""
    exponent = np.asarray(exponent, np.int64)
    out = _decode(np.asarray(mantissa, np.float64), exponent)
    out[exponent == NEGATIVE_ZERO] = -0.0
    if exception_index is not None and len(exception_index):
        out.reshape(-1)[np.asarray(exception_index, np.int64)] = exception_value
    return out


def _decode(m: np.ndarray, e: np.ndarray) -> np.ndarray:
    scale = _POW10[np.clip(np.abs(e), 0, 22)]
    return np.where(e < 0, m / scale, m * scale)


def _smallest_int(a: np.ndarray):
    biggest = int(np.abs(a).max()) if a.size else 0
    return np.int32 if biggest < 2 ** 31 else np.int64
