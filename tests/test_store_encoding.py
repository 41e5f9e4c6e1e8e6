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


def _same_coding(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return all(x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
               for x, y in zip((a.mantissa, a.exponent, a.exception_index, a.exception_value),
                               (b.mantissa, b.exponent, b.exception_index, b.exception_value)))


def test_the_compiled_search_codes_real_values_as_the_numpy_form_did(fixtures_dir):
    """Every value of real AMC and BVH clips (both shared rigs, Bandai's −0.0
    channels): the same mantissas, exponents and exceptions as the numpy search."""
    from test_io_bvh import SHARED_BVH
    import naive_decimal
    paths = [fixtures_dir / f"{name}.amc" for name in ("05_11", "07_01", "09_06")]
    paths += [fixtures_dir.parent / "bvh" / "002_01.bvh"]
    paths += sorted((SHARED_BVH / "bandai").glob("*.bvh"))[:3] + sorted((SHARED_BVH / "iclone").glob("*.bvh"))[:2]
    for path in paths:
        values = bmsdb.read_clip(path).motion.values
        assert _same_coding(encode_decimal(values), naive_decimal.encode_decimal(values)), path


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                          st.tuples(st.integers(-10 ** 15, 10 ** 15), st.integers(-40, 30)).map(
                              lambda p: float(f"{p[0]}e{p[1]}")),
                          st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e300, 0.1, -999999.5])),
                min_size=0, max_size=80))
def test_the_compiled_search_codes_any_values_as_the_numpy_form_did(values):
    """Short decimals, any doubles (most of them exceptions), the extremes: value
    by value the same code, or the same exception."""
    import naive_decimal
    from bmsdb._decimal_kernel import decimal_codes
    from bmsdb.store.encoding import _POW10, MAX_DIGITS, NEGATIVE_ZERO
    flat = np.array(values, dtype=np.float64)
    magnitude = np.zeros(flat.shape, np.int64)
    nonzero = flat != 0
    magnitude[nonzero] = np.floor(np.log10(np.abs(flat[nonzero]))).astype(np.int64)
    got = decimal_codes(flat, magnitude, _POW10, MAX_DIGITS, int(NEGATIVE_ZERO))
    for a, b in zip(got, naive_decimal.search(flat)):
        assert a.tobytes() == b.astype(np.int64).tobytes()
    assert _same_coding(encode_decimal(flat), naive_decimal.encode_decimal(flat))
