"""legdrop_analysis.order_stats.median against numpy's own np.median."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legdrop_analysis.order_stats import median


@pytest.mark.parametrize("n", [1, 2, 3, 4, 9, 10, 151, 1000])
def test_median_is_numpys_to_the_bit(n):
    rng = np.random.default_rng(n)
    for x in (rng.normal(0.0, 3.0, n), rng.integers(0, 4, n).astype(np.float64)):
        assert median(x) == float(np.median(x))


def test_median_of_nothing_or_of_a_nan_is_nan():
    assert math.isnan(median(np.array([])))
    assert math.isnan(median(np.array([1.0, np.nan, 3.0, 4.0])))
