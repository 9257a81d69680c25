"""The force bridge's core: serial bytes -> rows of legdrop/force/samples.

Plain Python and numpy, no ROS: the node (:mod:`legdrop_daq.nodes.force_bridge_node`)
feeds it the bytes its reader thread receives, with their receive time, and
publishes the rows it returns. Tests feed it bytes directly.

Per received chunk:

1. :class:`~legdrop_daq.force.protocol.FrameParser` gives the intact frames;
2. :class:`~legdrop_daq.force.protocol.FrameUnwrapper` gives each sample a
   64-bit index and device time, and the samples lost before it;
3. :class:`~legdrop_daq.force.clock_mapping.ClockMapper` maps device time to the
   node's clock;
4. :class:`~legdrop_daq.force.calibration.ForceCalibration` turns counts into
   newtons; a sample at 0 or 1023 counts is flagged SATURATED, the first
   sample after lost ones SAMPLES_LOST.

Index: the device's sample number, so a gap in it is the number of samples
lost. Where the device restarted (its numbering started again: a reset, as
an Uno does when its port is opened), the number lost is estimated from the
clock (the time between the last sample before and the first after, in
sample periods). The first sample after a gap, after a restart and after
the port was away is flagged SAMPLES_LOST.

Tare: :meth:`ForceBridge.start_tare` takes the mean of the next N samples
(none may be saturated) as the new zero.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from legdrop_daq.contract import ForceFlag
from legdrop_daq.force.calibration import ForceCalibration
from legdrop_daq.force.clock_mapping import ClockMapper
from legdrop_daq.force.protocol import (
    BAUD,
    SAMPLE_PERIOD_US,
    FrameParser,
    FrameUnwrapper,
    frame_latency_us,
)

_PERIOD_S = SAMPLE_PERIOD_US * 1e-6
#: Chunks whose receive times the bridge keeps for the clock's bounds; a call
#: with more is taken in passes of half as many.
_ARRIVALS_KEPT = 256


class TareError(ValueError):
    """A tare could not be done (the message says why)."""


@dataclass
class Tare:
    """A tare in progress: the gross force of ``samples`` samples is averaged."""

    samples: int
    values: list[float] = dataclasses.field(default_factory=list)
    error: str = ""
    zero_n: float | None = None

    @property
    def done(self) -> bool:
        return bool(self.error) or self.zero_n is not None


class ForceBridge:
    """Bytes from the Arduino (with their receive times) -> force sample rows.

    ``latency_s`` is the least time from a sample's conversion start to its
    frame's arrival: by default the conversion and the frame's bytes at
    ``baud`` (:func:`frame_latency_us`) plus ``usb_latency_s``.
    """

    def __init__(
        self,
        calibration: ForceCalibration,
        *,
        baud: int = BAUD,
        usb_latency_s: float = 0.0,
    ) -> None:
        self.calibration = calibration
        self.latency_s = frame_latency_us(baud) * 1e-6 + usb_latency_s
        self.parser = FrameParser()
        self.unwrap = FrameUnwrapper()
        self.clock = ClockMapper(self.latency_s)
        #: (stream offset after a chunk, its receive time) of the recent chunks
        self._arrivals: deque[tuple[int, float]] = deque(maxlen=_ARRIVALS_KEPT)
        self._shift = 0  # published index - unwrapped index
        self._after_gap = False  # the next sample follows an outage of the port
        self._last_index: int | None = None
        self._last_stamp: float | None = None
        self.tare: Tare | None = None
        self.samples = 0
        self.saturated = 0
        self.gaps = 0
        self.estimated_lost = 0
        self.port_outages = 0

    # ------------------------------------------------------------------

    def receive(self, data: bytes, receive_s: float) -> np.ndarray:
        """Rows (N x 4: index, stamp_s, force_n, flags) of the samples that
        ``data``, received at ``receive_s`` (the node's clock), completes.

        The parser confirms a frame only when the bytes after it have come,
        often with the next chunk; the clock's bound for a sample is the
        receive time of the chunk that held its frame's last byte (a burst's
        newest frame would otherwise count as a burst interval late)."""
        return self.receive_chunks(((data, receive_s),))

    def receive_chunks(self, chunks: Sequence[tuple[bytes, float]]) -> np.ndarray:
        """:meth:`receive` of several chunks, in order, each with its own
        receive time, in one pass: the same rows, and the clock gets the
        same bound from every chunk (the last sample each one completed), at
        the cost of one call instead of one per chunk."""
        if not chunks:
            return np.empty((0, 4))
        per_pass = _ARRIVALS_KEPT // 2
        if len(chunks) > per_pass:
            return np.concatenate(
                [
                    self.receive_chunks(chunks[start : start + per_pass])
                    for start in range(0, len(chunks), per_pass)
                ]
            )
        offset = self.parser.bytes_fed
        for data, receive_s in chunks:
            offset += len(data)
            self._arrivals.append((offset, float(receive_s)))
        data = chunks[0][0] if len(chunks) == 1 else b"".join(d for d, _ in chunks)
        frames = self.parser.feed(data)
        ends = self.parser.sample_ends
        if ends:
            while len(self._arrivals) > 1 and self._arrivals[0][0] < ends[0]:
                self._arrivals.popleft()  # chunks before this feed's first sample
        return self._rows(frames, float(chunks[-1][1]), self._arrival_bounds)

    def _arrival_bounds(self, start: int, n: int) -> tuple[tuple[int, float], ...]:
        """(k - start, receive time) for the last of samples start..n-1 of
        the last feed that each kept chunk completed: the chunk that held
        that frame's last byte arrived by then (earlier samples of the same
        chunk give looser bounds)."""
        ends = self.parser.sample_ends
        n = min(n, len(ends))
        bounds: dict[int, float] = {}
        j = start
        for chunk_end, chunk_s in self._arrivals:
            while j < n and ends[j] <= chunk_end:
                j += 1
            if j > start:
                k = j - 1 - start
                bounds[k] = min(bounds.get(k, math.inf), chunk_s)
            if j >= n:
                break
        return tuple(bounds.items())

    def port_closed(self, receive_s: float) -> np.ndarray:
        """The port closed or vanished: the rows of what is left in the
        parser; the first sample after the port returns is marked."""
        rows = self._rows(self.parser.flush(), receive_s)
        self._arrivals.clear()
        self._after_gap = True
        self.port_outages += 1
        return rows

    def start_tare(self, samples: int) -> Tare:
        if samples < 1:
            raise TareError(f"tare needs at least 1 sample, got {samples}")
        self.tare = Tare(samples)
        return self.tare

    def set_calibration(self, calibration: ForceCalibration) -> None:
        self.calibration = calibration

    @property
    def lost(self) -> int:
        """Samples lost: counted from the device's numbering, plus those
        estimated from the clock across restarts and port outages."""
        return self.unwrap.lost + self.estimated_lost

    # ------------------------------------------------------------------

    def _rows(
        self,
        frames: list,
        receive_s: float,
        bounds_of: Callable[[int, int], tuple[tuple[int, float], ...]] | None = None,
    ) -> np.ndarray:
        samples = [s for s in map(self.unwrap.push, frames) if s is not None]
        if not samples:
            return np.empty((0, 4))
        n = len(samples)
        index = np.empty(n, dtype=np.int64)
        t_us = np.empty(n, dtype=np.int64)
        counts = np.empty(n, dtype=np.int64)
        lost = np.zeros(n, dtype=bool)
        stamps = np.empty(n)
        start = 0
        for k, sample in enumerate(samples):
            if sample.restart and k > start:
                stamps[start:k] = self._stamp(t_us[start:k], receive_s)
                start = k
            if sample.restart:
                self.clock.reset()
            t_us[k] = sample.t_us
            counts[k] = sample.value
            gap = sample.lost > 0 or sample.restart or (self._after_gap and k == 0)
            if gap:
                self.gaps += 1
            lost[k] = gap and (self._last_index is not None or k > 0)
            if sample.restart:
                # How many samples the clock says are missing (the device's
                # own count says nothing here).
                behind = n - 1 - k  # samples after this one in the chunk
                self._shift += self._missing_by_clock(receive_s, behind)
            index[k] = sample.index + self._shift
        self._after_gap = False
        # The clock's bounds of the last stretch, each sample at the chunk
        # that carried it (its first sample too: a burst's newest frame,
        # confirmed only now but carried by an earlier chunk).
        arrived = bounds_of(start, n) if bounds_of is not None else ()
        stamps[start:] = self._stamp(t_us[start:], receive_s, arrived)

        force = self.calibration.to_newtons(counts)
        flags = np.where(ForceCalibration.at_rail(counts), int(ForceFlag.SATURATED), 0)
        flags |= np.where(lost, int(ForceFlag.SAMPLES_LOST), 0)
        self.samples += n
        self.saturated += int(np.count_nonzero(flags & ForceFlag.SATURATED))
        self._last_index = int(index[-1])
        self._last_stamp = float(stamps[-1])
        if self.tare is not None and not self.tare.done:
            self._add_to_tare(counts)
        table = np.empty((n, 4))
        table[:, 0] = index
        table[:, 1] = stamps
        table[:, 2] = force
        table[:, 3] = flags
        return table

    def _stamp(
        self, t_us: np.ndarray, receive_s: float, arrived: tuple[tuple[int, float], ...] = ()
    ) -> np.ndarray:
        return self.clock.stamp(t_us, receive_s, arrived) if len(t_us) else np.empty(0)

    def _missing_by_clock(self, receive_s: float, behind: int) -> int:
        if self._last_stamp is None:
            return 0
        # This sample was taken no later than receive - latency - the samples after it.
        latest = receive_s - self.latency_s - behind * _PERIOD_S
        missing = math.floor((latest - self._last_stamp) / _PERIOD_S) - 1
        missing = max(0, missing)
        self.estimated_lost += missing
        return missing

    def _add_to_tare(self, counts: np.ndarray) -> None:
        tare = self.tare
        assert tare is not None
        take = counts[: tare.samples - len(tare.values)]
        if ForceCalibration.at_rail(take).any():
            tare.error = (
                "a sample was saturated (ADC at 0 or 1023 counts): unload the plate"
                " or check the amplifier's range, then tare again"
            )
            return
        gross = dataclasses.replace(self.calibration, zero_n=0.0).to_newtons(take)
        tare.values.extend(gross.tolist())
        if len(tare.values) >= tare.samples:
            tare.zero_n = float(np.mean(tare.values))
            self.calibration = dataclasses.replace(self.calibration, zero_n=tare.zero_n)
