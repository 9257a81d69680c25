"""Peak-keeping decimation of the force for legdrop/force/wrench (DESIGN.md 4).

A dashboard at 100 Hz that shows the latest sample (or a mean) of a 1 kHz
force misses the impact: the peak lasts a few milliseconds. Here the force
samples are cut into windows of ``1 / rate_hz`` seconds by their stamps
(window k holds the stamps in [k / rate_hz, (k + 1) / rate_hz)), and each
window gives its sample of largest magnitude, with that sample's own stamp.
So every peak of the force reaches the dashboard, at its time, and a
plotted wrench never lies about how hard the leg hit.

At ``rate_hz`` >= the force's sample rate every sample is passed on.
Saturated samples count like any other (a peak at the rail is still the
largest value there is); samples whose value is not finite are skipped.

The force bridge node and the simulator (legdrop_sim.publication) both use
:class:`PeakKeeper`, so the emulated bench's wrench is the bench's. Plain
numpy, no ROS.
"""

from __future__ import annotations

import math

import numpy as np

from legdrop_daq.contract import FORCE, STAMP, VALUE

#: (stamp_s, force_n) of one dashboard sample.
Peak = tuple[float, float]


class PeakKeeper:
    """The sample of largest magnitude per window of stamps (see the module doc)."""

    def __init__(self, rate_hz: float, sample_rate_hz: float = FORCE.rate_hz) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"dashboard rate must be > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.every_sample = rate_hz >= sample_rate_hz
        self._window: int | None = None  # number of the open window
        self._best: Peak | None = None

    def add(self, rows: np.ndarray) -> list[Peak]:
        """Take force rows (N x 4, stamp order); the peaks of the windows they close."""
        out: list[Peak] = []
        # (a loop in Python: batches are ten samples, where numpy's calls cost more)
        for t, f in zip(rows[:, STAMP].tolist(), rows[:, VALUE].tolist(), strict=True):
            if not (math.isfinite(t) and math.isfinite(f)):
                continue
            if self.every_sample:
                out.append((t, f))
                continue
            window = math.floor(t * self.rate_hz)
            if window != self._window:
                if self._best is not None:
                    out.append(self._best)
                self._best, self._window = None, window
            if self._best is None or abs(f) > abs(self._best[1]):
                self._best = (t, f)
        return out

    def flush(self, before_s: float = math.inf) -> list[Peak]:
        """The open window's peak if the window ends at or before ``before_s``
        (the stream paused: do not hold the last peak back)."""
        if self._best is None or self._window is None:
            return []
        if (self._window + 1) / self.rate_hz > before_s:
            return []
        best, self._best = self._best, None
        return [best]
