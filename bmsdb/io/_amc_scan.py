"""The AMC body scanner: one pass over the bytes, compiled with numba.

It splits the body into lines and tokens and converts numbers with Clinger's
fast path: a decimal mantissa of at most 15 digits and a power of ten of at
most 22 are both exact in float64, so one multiplication or division rounds
correctly and gives the very double that ``float(token)`` gives. Tokens outside
that path (long mantissas, huge exponents, ``nan``, junk) are listed as *slow*
and converted by Python, so results never depend on which path ran.

The scanner validates nothing about AMC structure; :mod:`bmsdb.io.amc` does.
"""
from __future__ import annotations

import numpy as np
from numba import njit

_POW10 = np.array([10.0 ** k for k in range(23)])


@njit(cache=True, nogil=True)
def scan_amc_body(buf, pow10):  # pragma: no cover - compiled; tested through amc
    """Scan AMC body bytes.

    buf: (n,) uint8. Returns (line_no, name_start, name_end, n_values, first_value,
    values, value_at, n_lines): for each non-blank line k < n_lines its 0-based
    line number in buf, its leading name token [name_start, name_end) (−1 when the
    line starts with a number), how many numeric tokens it has and where they start
    in ``values``. ``value_at`` is each value's byte offset; tokens off the fast
    path are NaN in ``values``, for the caller to convert.
    """
    n = buf.shape[0]
    n_newlines = 0
    for i in range(n):
        if buf[i] == 10:
            n_newlines += 1
    cap_lines = n_newlines + 1
    line_no = np.empty(cap_lines, np.int64)
    name_start = np.empty(cap_lines, np.int64)
    name_end = np.empty(cap_lines, np.int64)
    n_values = np.empty(cap_lines, np.int64)
    first_value = np.empty(cap_lines, np.int64)
    values = np.empty(n // 2 + 1, np.float64)
    value_at = np.empty(n // 2 + 1, np.int64)
    n_vals = 0
    n_lines = 0
    cur_line = 0
    line_open = False     # the current line already has a token
    first_token = True
    i = 0
    while i < n:
        c = buf[i]
        if c == 10:
            if line_open:
                n_lines += 1
            line_open = False
            first_token = True
            cur_line += 1
            i += 1
            continue
        if c == 32 or c == 9 or c == 13 or c == 11 or c == 12:
            i += 1
            continue
        t0 = i
        while i < n:
            c = buf[i]
            if c == 32 or c == 10 or c == 9 or c == 13 or c == 11 or c == 12:
                break
            i += 1
        if not line_open:
            line_open = True
            line_no[n_lines] = cur_line
            name_start[n_lines] = -1
            name_end[n_lines] = -1
            n_values[n_lines] = 0
            first_value[n_lines] = n_vals
        c0 = buf[t0]
        if first_token and ((65 <= c0 <= 90) or (97 <= c0 <= 122) or c0 == 95):
            first_token = False
            name_start[n_lines] = t0
            name_end[n_lines] = i
            continue
        first_token = False
        ok, value = _fast_number(buf, t0, i, pow10)
        values[n_vals] = value if ok else np.nan
        value_at[n_vals] = t0
        n_vals += 1
        n_values[n_lines] += 1
    if line_open:
        n_lines += 1
    return (line_no, name_start, name_end, n_values, first_value, values[:n_vals],
            value_at[:n_vals], n_lines)


@njit(cache=True, nogil=True, inline="always")
def _fast_number(buf, t0, t1, pow10):  # pragma: no cover - compiled
    """(True, value) when buf[t0:t1] is a decimal on Clinger's fast path."""
    k = t0
    negative = False
    c = np.int64(buf[k])
    if c == 45 or c == 43:
        negative = c == 45
        k += 1
    mantissa = np.int64(0)
    digits = 0          # significant digits; leading zeros do not count
    any_digit = False
    frac = 0
    while k < t1:
        c = np.int64(buf[k]) - 48
        if c < 0 or c > 9:
            break
        any_digit = True
        if mantissa != 0 or c != 0:
            mantissa = mantissa * 10 + c
            digits += 1
        k += 1
    if k < t1 and buf[k] == 46:
        k += 1
        while k < t1:
            c = np.int64(buf[k]) - 48
            if c < 0 or c > 9:
                break
            any_digit = True
            frac += 1
            if mantissa != 0 or c != 0:
                mantissa = mantissa * 10 + c
                digits += 1
            k += 1
    # past 15 digits the int64 may have wrapped: Python converts such tokens
    if not any_digit or digits > 15:
        return False, 0.0
    exponent = 0
    if k < t1 and (buf[k] == 101 or buf[k] == 69):
        k += 1
        exp_negative = False
        if k < t1 and (buf[k] == 45 or buf[k] == 43):
            exp_negative = buf[k] == 45
            k += 1
        if k >= t1:
            return False, 0.0
        while k < t1:
            c = np.int64(buf[k]) - 48
            if c < 0 or c > 9:
                break
            if exponent < 100000:
                exponent = exponent * 10 + c
            k += 1
        if exp_negative:
            exponent = -exponent
    if k != t1:
        return False, 0.0
    value = 0.0
    if mantissa != 0:
        e10 = exponent - frac
        if e10 < -22 or e10 > 22:
            return False, 0.0
        if e10 < 0:
            value = mantissa / pow10[-e10]
        else:
            value = mantissa * pow10[e10]
    if negative:
        value = -value
    return True, value


@njit(cache=True, nogil=True)
def names_repeat(buf, name_start, name_end, per_frame, n_frames):  # pragma: no cover
    """True when every frame's name lines spell the first frame's names, in order.
    name_start/name_end: (n_frames·per_frame,), line 0 of each frame is its number."""
    for f in range(1, n_frames):
        for k in range(1, per_frame):
            a = k
            b = f * per_frame + k
            length = name_end[a] - name_start[a]
            if name_end[b] - name_start[b] != length:
                return False
            for m in range(length):
                if buf[name_start[a] + m] != buf[name_start[b] + m]:
                    return False
    return True
