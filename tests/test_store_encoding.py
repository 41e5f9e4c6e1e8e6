"""The exact decimal encoding of AMC values: bit for bit, or not at all."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bmsdb
from bmsdb.store.encoding import decode_decimal, encode_decimal
from test_archive_support import same_bits


def roundtrip(values):
    encoded = encode_decimal(values)
    if encoded is None:
        return None
    return decode_decimal(encoded.mantissa, encoded.exponent, encoded.exception_index,
                          encoded.exception_value)


def test_real_clip_values_come_back_bit_for_bit(fixtures_dir):
    for name in ("05_11", "07_01", "09_06"):
        values = bmsdb.read_clip(fixtures_dir / f"{name}.amc").motion.values
        encoded = encode_decimal(values)
        assert encoded is not None
        assert encoded.mantissa.dtype == np.int32  # six significant digits fit
        assert same_bits(roundtrip(values), values)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(-999_999, 999_999), st.integers(-30, 12)),
                min_size=1, max_size=60))
def test_short_decimals_round_trip(pairs):
    # what an AMC writer prints: "%g"-style text, parsed by Python
    values = np.array([float(f"{m}e{e}") for m, e in pairs])
    back = roundtrip(values)
    if back is not None:
        assert same_bits(back, values)
    else:  # only when too many are out of the exact range
        assert sum(abs(e) > 16 for _, e in pairs) > 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=40))
def test_any_float_comes_back_exact_or_is_refused(floats):
    values = np.array(floats)
    back = roundtrip(values)
    assert back is None or same_bits(back, values)


def test_rare_values_are_kept_as_exceptions():
    values = np.full(1000, 12.5)
    values[7] = -3.10601e-18  # 10**-23 is no exact double: an exception
    encoded = encode_decimal(values)
    assert list(encoded.exception_index) == [7]
    assert same_bits(roundtrip(values), values)


def test_negative_zero_has_a_code_and_nan_is_refused():
    values = np.array([-0.0, 1.0, 0.0, -0.0, -2.5])
    encoded = encode_decimal(values)
    assert encoded is not None and len(encoded.exception_index) == 0
    assert same_bits(roundtrip(values), values)
    assert np.signbit(roundtrip(values)).tolist() == [True, False, False, True, True]
    assert encode_decimal(np.array([np.nan, 1.0])) is None
    assert roundtrip(np.zeros((0, 3))).shape == (0, 3)


def test_a_bvh_whose_channels_print_minus_zero_is_coded_exactly():
    """Bandai-Namco files print whole channels as "-0.000000": the values keep
    their decimal coding (not float64) and come back bit for bit."""
    from test_io_bvh import SHARED_BVH
    path = SHARED_BVH / "bandai" / "dataset-1_bow_normal_001.bvh"
    if not path.is_file():
        pytest.skip(f"shared BVH file {path} is absent")
    values = bmsdb.read_clip(path).motion.values
    assert ((values == 0) & np.signbit(values)).sum() > 100
    encoded = encode_decimal(values)
    assert encoded is not None
    kept = encoded.exception_value
    assert not ((kept == 0) & np.signbit(kept)).any()   # none of them an exception
    assert same_bits(roundtrip(values), values)
