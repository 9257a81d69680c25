"""Smoothing of the sampled signals before integration (DESIGN.md 2).

A centred moving average over ``span`` samples, vectorised with a cumulative
sum. The edge rule is MATLAB ``smooth``'s: near either end the window shrinks
*symmetrically* so that it stays centred on the sample (1, 3, 5, ... samples
at the first, second, third sample), and an even span is taken as the odd
span one below it (``smooth`` does the same). With this rule a straight line
passes through unchanged, at the ends too, so the values at touch-down and
lift-off that the energies are extrapolated from are not biased by the
filter's edge. (MATLAB ``movmean`` instead truncates the window at the ends,
which averages a ramp towards its inside.)

:func:`moving_average_segments` filters pieces of a signal separately, so
that a window never reaches across touch-down or lift-off: the force step at
touch-down is not smeared into the flight before it.

Presets: ``STUDY`` is the original study's spans (35 encoder samples, 4.4 ms
at 8 kHz; 200 force samples, 200 ms at 1 kHz), kept so its bias can be
measured; ``DEFAULT`` is what the analysis uses unless told otherwise (chosen
by measurement, see docs/analysis.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np


class FilterError(ValueError):
    """A filter setting that cannot be used."""


@dataclass(frozen=True)
class FilterSpans:
    """Moving-average spans in samples of each stream (1 = no smoothing)."""

    encoder: int
    force: int

    def __post_init__(self) -> None:
        for name in ("encoder", "force"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise FilterError(f"{name} span must be a whole number >= 1, got {value!r}")


#: The original study's spans.
STUDY = FilterSpans(encoder=35, force=200)
#: The analysis defaults (docs/analysis.md, "Filters, their defaults and the study preset").
DEFAULT = FilterSpans(encoder=9, force=1)

PRESETS = {"study": STUDY, "default": DEFAULT}


def preset(name: str) -> FilterSpans:
    """The spans of a named preset (FilterError for an unknown name)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise FilterError(
            f"unknown filter preset {name!r}; known: {', '.join(sorted(PRESETS))}"
        ) from None


def moving_average(x: np.ndarray, span: int) -> np.ndarray:
    """Centred moving average of ``x`` over ``span`` samples (see module doc).

    Returns a new float64 array of the same length; an empty input gives an
    empty output; span 1 (or 2) returns a copy. NaN propagates through the
    windows that contain it (the stream assembly removes flagged samples
    before, so none should be there).
    """
    if isinstance(span, bool) or not isinstance(span, (int, np.integer)) or span < 1:
        raise FilterError(f"span must be a whole number >= 1, got {span!r}")
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    half = (int(span) - 1) // 2
    if n == 0 or half == 0:
        return x.copy()
    # Offsetting by the first value keeps the cumulative sum small (positions
    # near 0.3 m, stamps never pass through here).
    x0 = x[0]
    cs = np.concatenate(([0.0], np.cumsum(x - x0)))
    k = np.arange(n)
    h = np.minimum(np.minimum(k, n - 1 - k), half)
    return (cs[k + h + 1] - cs[k - h]) / (2 * h + 1) + x0


def moving_average_segments(x: np.ndarray, span: int, bounds: Sequence[int]) -> np.ndarray:
    """:func:`moving_average` of each piece ``x[b_i:b_{i+1}]`` on its own.

    ``bounds`` are the indices where a new piece starts (0 and len(x) may be
    given or not); each piece is filtered with the edge rule above.
    """
    x = np.asarray(x, dtype=np.float64)
    cuts = sorted({0, len(x), *(int(b) for b in bounds if 0 <= b <= len(x))})
    out = np.empty_like(x)
    for a, b in pairwise(cuts):
        out[a:b] = moving_average(x[a:b], span)
    return out
