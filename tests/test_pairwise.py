"""The compiled kernels' copy of numpy's summation gives numpy's bits: every
length up to a few blocks of 128, lengths about the halving points, strided and
signed-zero values."""
from __future__ import annotations

import numpy as np
import pytest

from bmsdb._pairwise import numpy_sum

LENGTHS = list(range(0, 300)) + [383, 384, 385, 1000, 1024, 4097, 7200, 8192, 8193, 14400, 100003]


@pytest.mark.parametrize("n", LENGTHS)
def test_numpy_sum_is_np_sum_to_the_bit(n):
    rng = np.random.default_rng(n)
    for _ in range(3):
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-6, 6, n)
        assert np.float64(numpy_sum(a, 0, n)).tobytes() == np.sum(a).tobytes()
        if n > 10:      # an inner span, as the kernels sum part of a buffer
            assert numpy_sum(a, 3, n - 7) == np.sum(a[3:n - 4])


def test_numpy_sum_of_negative_zeros_is_positive_zero_as_in_numpy():
    for n in (1, 7, 8, 200):
        a = np.full(n, -0.0)
        assert np.float64(numpy_sum(a, 0, n)).tobytes() == np.sum(a).tobytes()
