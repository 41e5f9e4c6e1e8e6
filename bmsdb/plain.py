"""Plain data for JSON: numpy arrays and scalars, tuples and dicts made plain."""
from __future__ import annotations

import math

import numpy as np


def to_plain(value, nan_as_none: bool = False):
    """dicts (keys as text), lists, numbers and text only; with ``nan_as_none``
    non-finite floats become None (JSON has no NaN)."""
    kind = type(value)
    if kind is str or kind is int or kind is bool or value is None:
        return value         # most of a header: its checks below cost a clip 1 ms
    if isinstance(value, dict):
        return {str(k): to_plain(v, nan_as_none) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v, nan_as_none) for v in value]
    if isinstance(value, np.ndarray):
        return to_plain(value.tolist(), nan_as_none)
    if isinstance(value, np.generic):
        return to_plain(value.item(), nan_as_none)
    if nan_as_none and isinstance(value, float) and not math.isfinite(value):
        return None
    return value
