"""What the simulated bench publishes, batch by batch, as plain values.

The sim node and the bag writer both cut a campaign's streams with
:class:`Batcher` into :class:`Frame` objects, one per batch period, and only
then turn them into messages (rclpy in sim_node, rosbags in bag), so a bag
holds exactly what the node would have published.

A frame holds, for one batch period [b P, (b + 1) P):
- the encoder and force rows of that period (stamps t0 + index / rate);
- at the dashboard rate (100 Hz default, one per batch): the slider's
  joint state, position = the last good encoder sample, velocity = the
  least-squares slope of the good samples since the previous joint state,
  stamped with its last sample;
- the wrenches as the force bridge publishes them: the sample of largest
  magnitude of each window of 1 / dashboard rate seconds
  (:class:`legdrop_daq.force.peaks.PeakKeeper`; every sample at 1000 Hz);
- once per diagnostics period (1 s): the simulator's status.

No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from legdrop_daq.contract import FLAGS, INDEX, STAMP, VALUE
from legdrop_daq.force.peaks import PeakKeeper

DIAGNOSTICS_PERIOD_S = 1.0


@dataclass(frozen=True)
class JointSample:
    stamp_s: float
    position_m: float
    velocity_mps: float


@dataclass(frozen=True)
class WrenchSample:
    stamp_s: float
    force_n: float


@dataclass(frozen=True)
class Status:
    """A /diagnostics status: level 0 OK, 1 WARN, 2 ERROR."""

    stamp_s: float
    level: int
    message: str
    values: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Frame:
    batch: int
    t_end_s: float  # campaign time at which the batch is complete
    encoder: np.ndarray
    force: np.ndarray
    joint_state: JointSample | None
    wrenches: tuple[WrenchSample, ...]
    status: Status | None


class Batcher:
    """Cuts streams (rows with campaign-time stamps, appended in order) into frames.

    ``status(t_campaign)`` gives the (level, message, values) of a
    diagnostics status at that campaign time.
    """

    def __init__(
        self,
        encoder_rate_hz: float,
        force_rate_hz: float,
        batch_period_s: float,
        *,
        t0: float = 0.0,
        dashboard_rate_hz: float = 100.0,
        status: Callable[[float], tuple[int, str, dict[str, object]]] | None = None,
    ) -> None:
        if dashboard_rate_hz < 0 or not math.isfinite(dashboard_rate_hz):
            raise ValueError(f"dashboard rate must be >= 0, got {dashboard_rate_hz}")
        self.rates = (encoder_rate_hz, force_rate_hz)
        self.period = batch_period_s
        self.t0 = t0
        self.every = (
            0
            if dashboard_rate_hz == 0
            else max(1, round(1.0 / (dashboard_rate_hz * batch_period_s)))
        )
        self._peaks = (
            PeakKeeper(dashboard_rate_hz, force_rate_hz) if dashboard_rate_hz > 0 else None
        )
        self.status = status
        self._rows: list[list[np.ndarray]] = [[], []]
        self._buffer: list[np.ndarray] = [np.empty((0, 4)), np.empty((0, 4))]
        self._batch = 0
        self._dash: list[list[np.ndarray]] = [[], []]
        self._next_status = DIAGNOSTICS_PERIOD_S

    def push(self, encoder_rows: np.ndarray, force_rows: np.ndarray) -> None:
        for k, rows in enumerate((encoder_rows, force_rows)):
            if len(rows):
                self._buffer[k] = np.concatenate((self._buffer[k], rows))

    def _bounds(self, batch: int, k: int) -> tuple[int, int]:
        rate = self.rates[k]
        return (
            math.ceil(batch * self.period * rate - 1e-6),
            math.ceil((batch + 1) * self.period * rate - 1e-6),
        )

    def frames(self) -> list[Frame]:
        """The frames whose samples have all been pushed (and not returned before)."""
        out = []
        while True:
            b = self._batch
            bounds = [self._bounds(b, k) for k in (0, 1)]
            ready = all(
                len(self._buffer[k]) and self._buffer[k][-1, INDEX] >= bounds[k][1] - 1
                for k in (0, 1)
            )
            if not ready:
                return out
            tables = []
            for k in (0, 1):
                buf = self._buffer[k]
                first = int(buf[0, INDEX])
                stop = bounds[k][1] - first
                rows = buf[:stop].copy()
                self._buffer[k] = buf[stop:]
                rows[:, STAMP] = self.t0 + rows[:, INDEX] / self.rates[k]
                tables.append(rows)
            out.append(self._frame(b, tables[0], tables[1]))
            self._batch += 1

    def _frame(self, b: int, encoder: np.ndarray, force: np.ndarray) -> Frame:
        t_end = (b + 1) * self.period
        joint = None
        if self.every:
            self._dash[0].append(encoder)
            if (b + 1) % self.every == 0:
                joint = joint_sample(np.concatenate(self._dash[0]))
                self._dash = [[], []]
        wrenches: tuple[WrenchSample, ...] = ()
        if self._peaks is not None:
            wrenches = tuple(WrenchSample(t, f) for t, f in self._peaks.add(force))
        status = None
        if self.status is not None and t_end >= self._next_status - 1e-9:
            level, message, values = self.status(t_end)
            stamp = self.t0 + t_end
            status = Status(stamp, level, message, tuple((k, str(v)) for k, v in values.items()))
            while self._next_status <= t_end + 1e-9:
                self._next_status += DIAGNOSTICS_PERIOD_S
        return Frame(b, t_end, encoder, force, joint, wrenches, status)


def joint_sample(rows: np.ndarray) -> JointSample | None:
    """Position (last good sample) and velocity (least-squares slope) of encoder rows."""
    good = rows[(rows[:, FLAGS] == 0) & np.isfinite(rows[:, VALUE])]
    if not len(good):
        return None
    t, y = good[:, STAMP], good[:, VALUE]
    velocity = 0.0
    if len(good) >= 2:
        tc = t - t.mean()
        velocity = float(np.dot(tc, y - y.mean()) / np.dot(tc, tc))
    return JointSample(float(t[-1]), float(y[-1]), velocity)
