"""Device microseconds -> the node's clock, robust to burst delivery.

The Arduino stamps each sample with its own micros(); the host must say
when that was on its own (ROS) clock. USB serial delivers bytes in bursts of
1 to 16 ms, so the time a frame is received is not the time it was taken:
it is an upper bound,

    receive_s >= host(t_dev) + latency,

where ``host(t)`` is the wanted mapping and ``latency`` the least time from
conversion start to the frame's arrival (conversion and the frame's 12 bytes
on the wire; see :func:`legdrop_daq.force.protocol.frame_latency_us`, plus
whatever the USB path adds at least). The crystals of the two clocks differ
(100 ppm for a crystal, up to 0.5 % for the Uno's ceramic resonator), so the
mapping is a line with an offset and a drift:

    host(t) = offset + (1 + drift) * t

Estimate (:class:`ClockMapper`)
-------------------------------
Every chunk that arrives gives one bound: its last sample, at the chunk's
receive time minus the latency. Of the bounds of each block of
``block_s`` device seconds the lowest (the frame delivered soonest) is kept;
over a window of ``window_s`` the drift is the slope of the line that lies
below every kept bound and is closest to them all (the lower convex hull's
edge above the bounds' mean time: the classic linear programme of one-way
clock synchronisation). With that drift, the line passes through the lowest
bound of the last ``offset_s``: the fastest recent delivery. Its error is
how much slower than the fastest possible that delivery was, a few
microseconds with bursts of 16 ms or less.

A bound below the line (a faster delivery than any before) lowers the line
at once.

Stamps
------
Stamps follow the estimate without jumps: each stamp is the last stamp plus
the elapsed device time at the estimated rate, corrected towards the
estimate by at most ``max_slew`` (2 %) of the elapsed time. So stamps are
monotonic and continuous, and once the first burst's error (up to a burst
interval) has been slewed away they follow the estimate.
:attr:`ClockMapper.settled` says when that is.

Settling (tests/test_clock_mapping.py, 1 to 16 ms bursts): with a 100 ppm
crystal the error stays under 0.2 ms from 1 s on (measured: from 0.05 to
0.2 s; p99 30 to 80 us after); with a 0.5 % resonator from 4 s on (the
drift is fitted from 1 s on; measured: 1.5 to 3 s).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

#: A drift is fitted only from this many block bounds spanning this long.
_MIN_FIT_POINTS = 3
_MIN_FIT_SPAN_S = 1.0


class ClockError(ValueError):
    """Device times given to the mapper are not increasing."""


@dataclass(frozen=True)
class ClockEstimate:
    offset_s: float  # host time of device time 0 of this stretch (t_dev_us = 0)
    drift: float  # host seconds per device second - 1


def lower_support_line(u: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """The line y = a + b u below every point that minimises the summed
    vertical distance to them, as (a, b); None for fewer than two distinct u.

    It passes through the edge of the points' lower convex hull that spans
    the mean of u.
    """
    if len(u) < 2 or u[-1] <= u[0]:
        return None
    hull: list[int] = []
    for i in range(len(u)):
        while len(hull) >= 2:
            j, k = hull[-2], hull[-1]
            # Drop k if it lies on or above the segment from j to i.
            if (y[k] - y[j]) * (u[i] - u[j]) >= (y[i] - y[j]) * (u[k] - u[j]):
                hull.pop()
            else:
                break
        hull.append(i)
    mean_u = float(np.mean(u))
    for j, k in itertools.pairwise(hull):
        if u[k] >= mean_u:
            b = (y[k] - y[j]) / (u[k] - u[j])
            return float(y[j] - b * u[j]), float(b)
    j, k = hull[-2], hull[-1]
    b = (y[k] - y[j]) / (u[k] - u[j])
    return float(y[j] - b * u[j]), float(b)


class ClockMapper:
    """Online map of one stretch of device time (monotonic microseconds, see
    :class:`legdrop_daq.force.protocol.FrameUnwrapper`) to host seconds.

    ``stamp(t_dev_us, receive_s)`` takes the device times of the samples of
    one received chunk (increasing) and the chunk's receive time, and
    returns their host stamps. ``reset()`` starts a new stretch (the device
    restarted): the new stamps continue after the old ones.
    """

    def __init__(
        self,
        latency_s: float,
        *,
        block_s: float = 0.5,
        window_s: float = 30.0,
        max_slew: float = 0.02,
        offset_s: float = 10.0,
        max_drift: float = 0.01,
    ) -> None:
        if not 0.0 < max_slew < 0.5:
            raise ValueError(f"clock mapping: max_slew must be in (0, 0.5), got {max_slew}")
        self.latency_s = float(latency_s)
        self.block_s = float(block_s)
        self.window_s = float(window_s)
        self.max_slew = float(max_slew)
        self.offset_s = float(offset_s)
        self.max_drift = float(max_drift)
        self._floor = -np.inf  # stamps of a new stretch come after this
        self.reset()

    def reset(self) -> None:
        """Start a new stretch of device time (stamps stay monotonic)."""
        last = getattr(self, "_last_stamp", None)
        if last is not None:
            self._floor = last
        self._t0_us: int | None = None  # device time of u = 0
        self._blocks: deque[tuple[float, float]] = deque()  # (u, y) lowest of each block
        self._block_end = 0.0
        self._current: tuple[float, float] | None = None
        self._a = 0.0  # estimate: y = a + b u
        self._b = 1.0
        self._fitted = False
        self._last_u: float | None = None
        self._last_stamp: float | None = None
        self._error = np.inf  # estimate - stamps at the last sample
        self.chunks = 0

    # ------------------------------------------------------------------

    @property
    def estimate(self) -> ClockEstimate | None:
        if self._t0_us is None:
            return None
        return ClockEstimate(self._a - self._b * self._t0_us * 1e-6, self._b - 1.0)

    @property
    def settled(self) -> bool:
        """True once the stamps follow the estimate and it has a drift."""
        return self._fitted and abs(self._error) < 1e-6

    def stamp(
        self,
        t_dev_us: np.ndarray,
        receive_s: float,
        arrived: tuple[tuple[int, float], ...] = (),
    ) -> np.ndarray:
        """Host stamps (seconds) of samples taken at device times ``t_dev_us``
        and received, all of them, by ``receive_s``.

        ``arrived``: tighter bounds where they are known, as (k, arrived_s):
        sample k of these was received by arrived_s already (an earlier
        chunk carried it; see ForceBridge.receive)."""
        t = np.asarray(t_dev_us, dtype=np.int64)
        if t.size == 0:
            return np.empty(0)
        if self._t0_us is None:
            self._t0_us = int(t[0])
        u = (t - self._t0_us) * 1e-6
        if np.any(np.diff(u) <= 0) or (self._last_u is not None and u[0] <= self._last_u):
            raise ClockError("clock mapping: device times must increase")
        self.chunks += 1
        bounds = {len(u) - 1: float(receive_s)}
        for i, arrived_s in arrived:
            k = i % len(u)
            bounds[k] = min(bounds.get(k, math.inf), float(arrived_s))
        for k in sorted(bounds):
            self._add_bound(float(u[k]), bounds[k] - self.latency_s)

        ideal = self._a + self._b * u
        if self._last_stamp is None:
            stamps = np.maximum(ideal, self._floor + 1e-6 + (u - u[0]))
        else:
            du = u - self._last_u
            proposed = self._last_stamp + self._b * du
            error = ideal[0] - (self._last_stamp + self._b * du[0])
            reach = self.max_slew * du
            stamps = proposed + np.clip(error, -reach, reach)
        self._last_u = float(u[-1])
        self._last_stamp = float(stamps[-1])
        self._error = float(ideal[-1] - stamps[-1])
        return stamps

    # ------------------------------------------------------------------

    def _add_bound(self, u: float, y: float) -> None:
        if self._current is None:
            self._current = (u, y)
            self._block_end = u + self.block_s
            self._a, self._b = y - u, 1.0
            return
        if u >= self._block_end:
            self._blocks.append(self._current)
            while self._blocks and self._blocks[0][0] < u - self.window_s:
                self._blocks.popleft()
            self._current = (u, y)
            self._block_end = u + self.block_s
            self._fit()
        else:
            cu, cy = self._current
            if y - self._b * u < cy - self._b * cu:
                self._current = (u, y)
        # A bound below the line: the line comes down to it at once.
        below = y - (self._a + self._b * u)
        if below < 0:
            self._a += below

    def _fit(self) -> None:
        points = [*self._blocks, self._current]
        u = np.array([p[0] for p in points])
        y = np.array([p[1] for p in points])
        if len(u) < _MIN_FIT_POINTS or u[-1] - u[0] < _MIN_FIT_SPAN_S:
            return  # too few bounds for a drift (the start, or a long gap)
        line = lower_support_line(u, y)
        if line is None:
            return
        b = 1.0 + float(np.clip(line[1] - 1.0, -self.max_drift, self.max_drift))
        # The drift from the whole window; the offset from the fastest recent
        # delivery, so that the line is right where the next samples are.
        recent = u >= u[-1] - self.offset_s
        self._a, self._b = float(np.min(y[recent] - b * u[recent])), b
        self._fitted = True
