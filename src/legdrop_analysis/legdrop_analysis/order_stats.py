"""The median of a 1-D array, as np.median gives it, for the analysis's hot paths.

The analysis takes robust spreads (medians of absolute deviations) several
times for every contact: of the force in the flight before it, of the lag
fit's residuals, of the force's third differences. :func:`median` is
np.median's value for a 1-D array of floats, to the bit (a partition at the
middle, the mean of the two middle values for an even count, NaN when a
value is NaN), without the generality that costs np.median most of its time
on a few hundred values.

Plain numpy, no ROS.
"""

from __future__ import annotations

import math

import numpy as np


def median(values: np.ndarray) -> float:
    """np.median(values) of a 1-D array (NaN for an empty one or one holding NaN)."""
    x = np.asarray(values, dtype=np.float64)
    n = len(x)
    if n == 0:
        return math.nan
    k = n // 2
    # (partitioned at the end too: the largest value there, NaN if any)
    part = np.partition(x, (k - 1, k, n - 1) if n % 2 == 0 else (k, n - 1))
    if math.isnan(part[-1]):
        return math.nan
    if n % 2:
        return float(part[k])
    return float((part[k - 1] + part[k]) / 2.0)
