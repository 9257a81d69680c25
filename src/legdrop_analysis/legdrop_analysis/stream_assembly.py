"""Stream assembly: decoded batches -> one ordered series of good samples.

Plain numpy, no ROS. One :class:`SampleSeries` per batch stream (encoder,
force). Each batch goes through the stream's
:class:`~legdrop_analysis.stream_health.StreamHealth` first, so the analysis
counts gaps, duplicates and late samples exactly as the stream monitor does;
then

- a sample is kept only when its index is above every index seen before
  (duplicates and out-of-order samples are counted there and dropped here);
- a kept sample whose stamp does not increase on the previous kept one is
  dropped as well (counted as ``stamps_not_increasing``): the analysis
  interpolates in time and needs strictly increasing stamps;
- a sample with a flag of the stream's ``unusable_flags`` (a parity error,
  COF, LIN, OCF not ready; a saturated ADC) is excluded from the computation;
  its stamp is remembered so that a drop can say how many it lost. The
  other flags (read late, samples lost before, a field warning) mark samples
  whose value and stamp are right: they are counted by the stream health and
  used;
- every gap is remembered with the stamps on both sides (``health.gap_log``).

The series holds (stamp, value) of good samples in index order. Memory is
bounded by :meth:`SampleSeries.trim`, which the analyser calls with the
oldest stamp it may still need.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from legdrop_analysis.stream_health import Gap, StreamHealth
from legdrop_daq.contract import FLAGS, STAMP, VALUE, BatchStream

#: Flagged-sample stamps remembered per stream (for attaching to drops).
FLAGGED_LOG_LENGTH = 100000


@dataclass(frozen=True)
class Losses:
    """What a stream lost inside a time window: gaps and the samples missing
    in them, samples flagged unusable, and samples that came twice, out of
    order or with a stamp that did not increase (dropped)."""

    gaps: int = 0
    missing: int = 0
    flagged: int = 0
    out_of_order: int = 0

    def __add__(self, other: Losses) -> Losses:
        return Losses(
            self.gaps + other.gaps,
            self.missing + other.missing,
            self.flagged + other.flagged,
            self.out_of_order + other.out_of_order,
        )

    @property
    def whole(self) -> bool:
        return not (self.gaps or self.flagged or self.out_of_order)


class SampleSeries:
    """Good samples of one batch stream, in index order, with their stamps."""

    def __init__(self, stream: BatchStream, capacity: int = 4096, doubt_flags: int = 0) -> None:
        self.stream = stream
        #: flag bits that cast doubt on the samples after one (the encoder's
        #: unwrap flag: its wrap count may have slipped there); their stamps
        #: are kept for :meth:`doubts`
        self.doubt_flags = doubt_flags
        self._doubts: deque[float] = deque(maxlen=FLAGGED_LOG_LENGTH)
        self.health = StreamHealth(stream)
        self._t = np.empty(capacity)
        self._v = np.empty(capacity)
        self._start = 0
        self._stop = 0
        self.dropped_stamps = 0
        self._flagged: deque[float] = deque(maxlen=FLAGGED_LOG_LENGTH)
        self._dropped: deque[float] = deque(maxlen=FLAGGED_LOG_LENGTH)

    # ------------------------------------------------------------------ input

    def add(self, table: np.ndarray) -> int:
        """Take one decoded N x 4 batch; returns the number of good samples kept."""
        fresh = self.health.update(table)
        if not len(table):
            return 0
        if self.health.last_in_order and (
            self._stop == self._start or table[0, STAMP] > self._t[self._stop - 1]
        ):
            # the usual batch: every sample new, none flagged, stamps rising
            # past the newest kept
            n = len(table)
            self._reserve(n)
            self._t[self._stop : self._stop + n] = table[:, STAMP]
            self._v[self._stop : self._stop + n] = table[:, VALUE]
            self._stop += n
            return n
        if not fresh.all():
            self._dropped.extend(table[~fresh, STAMP].tolist())
        rows = table[fresh]
        if self.doubt_flags:
            doubt = (rows[:, FLAGS].astype(np.int64) & self.doubt_flags) != 0
            if doubt.any():
                self._doubts.extend(rows[doubt, STAMP].tolist())
        flagged = (rows[:, FLAGS].astype(np.int64) & self.stream.unusable_flags) != 0
        if flagged.any():
            self._flagged.extend(rows[flagged, STAMP].tolist())
            rows = rows[~flagged]
        if not len(rows):
            return 0
        t = rows[:, STAMP]
        last = self._t[self._stop - 1] if self._stop > self._start else -np.inf
        # Keep a strictly increasing time base (a running maximum test).
        increasing = t > np.maximum.accumulate(np.concatenate(([last], t[:-1])))
        if not increasing.all():
            self.dropped_stamps += int((~increasing).sum())
            self._dropped.extend(rows[~increasing, STAMP].tolist())
            rows = rows[increasing]
            t = rows[:, STAMP]
        n = len(rows)
        self._reserve(n)
        self._t[self._stop : self._stop + n] = t
        self._v[self._stop : self._stop + n] = rows[:, VALUE]
        self._stop += n
        return n

    def _reserve(self, n: int) -> None:
        if self._stop + n <= len(self._t):
            return
        size = self._stop - self._start
        if size + n <= len(self._t) // 2:
            # Enough room once the trimmed head is gone: move the data down.
            self._t[:size] = self._t[self._start : self._stop]
            self._v[:size] = self._v[self._start : self._stop]
        else:
            capacity = max(2 * len(self._t), 2 * (size + n))
            t, v = np.empty(capacity), np.empty(capacity)
            t[:size] = self._t[self._start : self._stop]
            v[:size] = self._v[self._start : self._stop]
            self._t, self._v = t, v
        self._start, self._stop = 0, size

    # ----------------------------------------------------------------- output

    def __len__(self) -> int:
        return self._stop - self._start

    @property
    def t(self) -> np.ndarray:
        """Stamps of the good samples held (a view; do not modify)."""
        return self._t[self._start : self._stop]

    @property
    def v(self) -> np.ndarray:
        """Values of the good samples held (a view; do not modify)."""
        return self._v[self._start : self._stop]

    @property
    def covered_until(self) -> float:
        """Stamp of the newest sample received (good or not); -inf before any."""
        last = self.health.last_stamp
        return -np.inf if last is None else last

    @property
    def last_good_stamp(self) -> float | None:
        return float(self._t[self._stop - 1]) if len(self) else None

    def window(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, values) of the good samples with t0 <= stamp <= t1 (copies)."""
        t = self.t
        i0 = int(np.searchsorted(t, t0, side="left"))
        i1 = int(np.searchsorted(t, t1, side="right"))
        return t[i0:i1].copy(), self.v[i0:i1].copy()

    def doubts(self, t0: float, t1: float) -> np.ndarray:
        """Stamps of the samples with a doubt flag in [t0, t1]."""
        return np.array([s for s in self._doubts if t0 <= s <= t1])

    def losses(self, t0: float, t1: float) -> Losses:
        """Gaps that overlap [t0, t1], flagged and dropped samples inside it."""
        gaps = [g for g in self.health.gap_log if g.stamp_after >= t0 and g.stamp_before <= t1]
        flagged = sum(1 for s in self._flagged if t0 <= s <= t1)
        dropped = sum(1 for s in self._dropped if t0 <= s <= t1)
        return Losses(len(gaps), sum(g.missing for g in gaps), flagged, dropped)

    def gaps_between(self, t0: float, t1: float) -> list[Gap]:
        return [g for g in self.health.gap_log if g.stamp_after >= t0 and g.stamp_before <= t1]

    def trim(self, t_keep: float) -> None:
        """Forget good samples older than ``t_keep`` (and flagged stamps)."""
        cut = int(np.searchsorted(self.t, t_keep, side="left"))
        self._start += cut
        while self._flagged and self._flagged[0] < t_keep:
            self._flagged.popleft()
        while self._dropped and self._dropped[0] < t_keep:
            self._dropped.popleft()
        while self._doubts and self._doubts[0] < t_keep:
            self._doubts.popleft()
