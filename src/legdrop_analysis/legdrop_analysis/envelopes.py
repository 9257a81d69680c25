"""Envelopes of repeated trials: mean +- std of the filtered curves on a
common grid (DESIGN.md 2).

- :func:`envelope`: curves y_i(x) with increasing x, interpolated linearly
  onto a grid inside the range that every curve covers;
- :func:`time_envelope`: force against time since touch-down;
- :func:`loop_envelope`: a work loop's two branches separately, force
  against compression on the loading branch (0 .. the smallest maximum
  compression) and on the unloading branch (from the largest lift-off
  compression up to the smallest maximum), since a loop is not a function
  of compression.

Plain numpy, no ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.work_loop import WorkLoop


@dataclass(frozen=True)
class Envelope:
    """mean +- std (ddof = 1; 0 for one curve) of ``n`` curves at ``grid``."""

    grid: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    n: int


def envelope(curves: Sequence[tuple[np.ndarray, np.ndarray]], points: int = 200) -> Envelope:
    """Envelope of curves (x, y) on ``points`` grid points over their common x range."""
    if not curves:
        raise ValueError("no curves for an envelope")
    lo = max(float(np.min(x)) for x, _ in curves)
    hi = min(float(np.max(x)) for x, _ in curves)
    if not hi > lo:
        raise ValueError("the curves have no common range")
    grid = np.linspace(lo, hi, points)
    values = np.array([np.interp(grid, *_increasing(x, y)) for x, y in curves])
    std = values.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros(points)
    return Envelope(grid, values.mean(axis=0), std, len(curves))


def _increasing(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    return x[order], y[order]


def time_envelope(loops: Sequence[WorkLoop], points: int = 200) -> Envelope:
    """Force against time since touch-down."""
    return envelope([(lp.t - lp.t_touch_down, lp.force_n) for lp in loops], points)


def loop_envelope(loops: Sequence[WorkLoop], points: int = 100) -> tuple[Envelope, Envelope]:
    """(loading, unloading) envelopes of force against compression."""
    loading, unloading = [], []
    for lp in loops:
        k = int(np.argmax(lp.compression_m))
        c, f = lp.compression_m, lp.force_n
        # Each branch made monotonic in c by its running extreme (noise-free
        # in practice: the loop is filtered).
        cl = np.maximum.accumulate(c[: k + 1])
        cu = np.minimum.accumulate(c[k:])
        loading.append((cl, f[: k + 1]))
        unloading.append((cu, f[k:]))
    return envelope(loading, points), envelope(unloading, points)
