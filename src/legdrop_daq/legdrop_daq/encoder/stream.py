"""From the sampler's ring slots to the contract's encoder batch, without ROS.

:class:`EncoderPipeline` turns drained slots (index, read time on
CLOCK_MONOTONIC, raw frame, sampler flags) into the N x 4 table of
legdrop/encoder/samples: it finds the word in each frame
(:class:`~legdrop_daq.encoder.as5311.FrameFormat`), decodes it, unwraps pole pairs,
applies the zero offset and direction, and stamps each sample on the node's
clock through a :class:`ClockMap`. :class:`EncoderStats` keeps the figures
the node's diagnostics report.

Position: ``direction * (strip_m - zero_offset_m)``, where ``strip_m`` is the
unwrapped position of the magnet along the strip, counted from the start of
the pole pair it was in at start-up. A read that is not valid (parity or
framing error, COF, OCF = 0) carries NaN, flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from legdrop_daq.contract import FLAGS, INDEX, STAMP, VALUE, EncoderFlag
from legdrop_daq.encoder import as5311

__all__ = ["ClockMap", "EncoderPipeline", "EncoderStats", "PeriodFigures"]

#: The least step between two stamps (float64 resolves 0.24 us at 1.8e9 s).
_MIN_STAMP_STEP_S = 1e-6


class ClockMap:
    """CLOCK_MONOTONIC nanoseconds -> seconds on the node's ROS clock.

    ``update(ros_ns, mono_before_ns, mono_after_ns)`` takes one reading of the
    node clock bracketed by two monotonic reads (a reading whose bracket is
    wider than ``max_bracket_ns`` was interrupted and is ignored). The offset
    ros - monotonic is set by the first reading and then follows later ones
    by a fraction ``gain`` of the difference, at most ``max_slew`` (a rate,
    500 ppm like NTP's), so measurement noise does not reach the stamps; a
    difference above ``step_s`` (the ROS clock was set, or sim time jumped)
    is taken at once and reported.
    """

    def __init__(
        self,
        *,
        step_s: float = 1e-3,
        gain: float = 0.05,
        max_slew: float = 500e-6,
        max_bracket_ns: int = 50_000,
    ) -> None:
        self.offset_ns: int | None = None
        self.step_ns = int(step_s * 1e9)
        self.gain = gain
        self.max_slew = max_slew
        self.max_bracket_ns = max_bracket_ns
        self._last_mono: int | None = None
        self.steps = 0

    def start(self, readings: list[tuple[int, int, int]]) -> None:
        """Set the offset from the reading with the narrowest bracket of several."""
        ros_ns, before, after = min(readings, key=lambda r: r[2] - r[1])
        self.offset_ns = None
        self.update(ros_ns, before, after)

    def update(self, ros_ns: int, mono_before_ns: int, mono_after_ns: int) -> int | None:
        """Account for one reading; the step in ns if the offset jumped, else None."""
        if mono_after_ns - mono_before_ns > self.max_bracket_ns and self.offset_ns is not None:
            return None
        mono = (mono_before_ns + mono_after_ns) // 2
        measured = ros_ns - mono
        if self.offset_ns is None:
            self.offset_ns = measured
            self._last_mono = mono
            return None
        error = measured - self.offset_ns
        elapsed = max(0, mono - self._last_mono) if self._last_mono is not None else 0
        self._last_mono = mono
        if abs(error) > self.step_ns:
            self.offset_ns = measured
            self.steps += 1
            return error
        limit = self.max_slew * elapsed
        self.offset_ns += int(max(-limit, min(limit, error * self.gain)))
        return None

    def to_node_s(self, mono_ns: np.ndarray | int) -> np.ndarray:
        if self.offset_ns is None:
            raise RuntimeError("ClockMap: no reading of the node clock yet")
        return (np.asarray(mono_ns, dtype=np.int64) + self.offset_ns) * 1e-9


@dataclass
class PeriodFigures:
    """One diagnostics period's figures (see :meth:`EncoderStats.period`)."""

    samples: int
    rate_hz: float
    late: int
    lost: int
    parity_errors: int
    flag_counts: dict[str, int]
    unwrap_jumps: int
    jitter_us: tuple[float, float, float]  # p50, p99, max of read time - deadline
    magnet: as5311.MagnetState


@dataclass
class EncoderStats:
    """Running counts (since start) and the current period's samples."""

    samples: int = 0
    late: int = 0
    lost: int = 0
    parity_errors: int = 0
    unwrap_jumps: int = 0
    flag_counts: dict[str, int] = field(default_factory=dict)
    _lateness: list[np.ndarray] = field(default_factory=list)
    _stamps: list[np.ndarray] = field(default_factory=list)
    _flags: list[np.ndarray] = field(default_factory=list)
    _lost: int = 0
    _jumps: int = 0

    def add(
        self, stamps: np.ndarray, flags: np.ndarray, lateness_ns: np.ndarray, lost: int, jumps: int
    ) -> None:
        self.samples += len(stamps)
        self.late += int(np.count_nonzero(flags & int(EncoderFlag.LATE)))
        self.parity_errors += int(np.count_nonzero(flags & int(EncoderFlag.PARITY_ERROR)))
        for flag in EncoderFlag:
            n = int(np.count_nonzero(flags & int(flag)))
            if n:
                name = str(flag.name).lower()
                self.flag_counts[name] = self.flag_counts.get(name, 0) + n
        self.lost += lost
        self._lost += lost
        self.unwrap_jumps += jumps
        self._jumps += jumps
        self._lateness.append(lateness_ns)
        self._stamps.append(stamps)
        self._flags.append(flags)

    def period(self) -> PeriodFigures:
        """The figures of the samples since the last call, and start a new period."""
        stamps = np.concatenate(self._stamps) if self._stamps else np.empty(0)
        flags = np.concatenate(self._flags) if self._flags else np.empty(0, dtype=np.int64)
        late_ns = np.concatenate(self._lateness) if self._lateness else np.empty(0)
        n = len(stamps)
        rate = (n - 1) / (stamps[-1] - stamps[0]) if n > 1 and stamps[-1] > stamps[0] else 0.0
        if n:
            p50, p99, top = np.percentile(late_ns, [50, 99, 100]) / 1e3
            jitter = (float(p50), float(p99), float(top))
        else:
            jitter = (math.nan, math.nan, math.nan)
        magnet = as5311.MagnetState.OK
        for value in np.unique(flags):
            state = as5311.magnet_state(int(value))
            if state is as5311.MagnetState.ERROR:
                magnet = state
                break
            if state is as5311.MagnetState.WARN:
                magnet = state
        counts = {}
        for flag in EncoderFlag:
            k = int(np.count_nonzero(flags & int(flag)))
            if k:
                counts[str(flag.name).lower()] = k
        figures = PeriodFigures(
            samples=n,
            rate_hz=float(rate),
            late=int(np.count_nonzero(flags & int(EncoderFlag.LATE))),
            lost=self._lost,
            parity_errors=int(np.count_nonzero(flags & int(EncoderFlag.PARITY_ERROR))),
            flag_counts=counts,
            unwrap_jumps=self._jumps,
            jitter_us=jitter,
            magnet=magnet,
        )
        self._stamps.clear()
        self._flags.clear()
        self._lateness.clear()
        self._lost = 0
        self._jumps = 0
        return figures


class EncoderPipeline:
    """Drained ring slots -> contract table, keeping the unwrapping state."""

    def __init__(
        self,
        frame_format: as5311.FrameFormat,
        *,
        t0_ns: int,
        period_ns: float,
        zero_offset_m: float = 0.0,
        direction: int = 1,
        unwrapper: as5311.Unwrapper | None = None,
    ) -> None:
        if direction not in (1, -1):
            raise ValueError(f"direction must be 1 or -1, got {direction!r}")
        self.frame_format = frame_format
        self.t0_ns = t0_ns
        self.period_ns = period_ns
        self.zero_offset_m = float(zero_offset_m)
        self.direction = direction
        self.unwrapper = unwrapper or as5311.Unwrapper()
        self.stats = EncoderStats()
        self.next_index = 0
        self.last_strip_m: float | None = None
        self.last_stamp_s = -math.inf

    def process(self, slots: np.ndarray, clock: ClockMap) -> np.ndarray:
        """The N x 4 table (index, stamp_s, position_m, flags) of ``slots``."""
        n = len(slots)
        table = np.empty((n, 4))
        if not n:
            return table
        index = slots["index"].astype(np.int64)
        t_ns = slots["t_ns"].astype(np.int64)
        words, lead_ok = self.frame_format.words(slots["frame"])
        counts, flags = as5311.decode_words(words)
        flags = np.where(lead_ok, flags, int(EncoderFlag.PARITY_ERROR))
        flags |= slots["flags"].astype(np.int64) & int(EncoderFlag.LATE)
        valid = (flags & int(as5311.INVALID_FLAGS)) == 0
        strip, jump = self.unwrapper.push(counts, t_ns * 1e-9, valid)
        # The health figures (the magnet's state, the flag counts) are the
        # chip's: a wrap count in doubt after a host's stall is counted as an
        # unwrap jump, not as the chip's linearity alarm whose bit it shares.
        chip_flags = flags.copy()
        flags |= np.where(jump, int(as5311.JUMP_FLAG), 0)
        strip_m = strip * as5311.METRES_PER_COUNT
        if valid.any():
            self.last_strip_m = float(strip_m[np.flatnonzero(valid)[-1]])
        table[:, INDEX] = index
        table[:, STAMP] = self._increasing(clock.to_node_s(t_ns))
        table[:, VALUE] = self.direction * (strip_m - self.zero_offset_m)
        table[:, FLAGS] = flags
        expected = np.concatenate(([self.next_index], index[:-1] + 1))
        lost = int(np.clip(index - expected, 0, None).sum())
        self.next_index = int(index[-1]) + 1
        deadlines = self.t0_ns + np.round(index * self.period_ns).astype(np.int64)
        self.stats.add(table[:, STAMP], chip_flags, t_ns - deadlines, lost, int(jump.sum()))
        return table

    def _increasing(self, stamps: np.ndarray) -> np.ndarray:
        """Stamps that rise from sample to sample.

        Reads caught up after a stall can be a few microseconds apart, and a
        correction of the clock offset between two batches (at most 500 ppm
        of 10 ms, 5 us) could then put a stamp at or before the previous one.
        Such a stamp is moved to 1 us after the previous one.
        """
        prev = np.concatenate(([self.last_stamp_s], stamps))
        if not np.all(np.diff(prev) > 0):
            step = np.arange(len(prev)) * _MIN_STAMP_STEP_S
            prev = np.maximum.accumulate(prev - step) + step
            stamps = prev[1:]
        self.last_stamp_s = float(stamps[-1])
        return stamps

    def zero_here(self) -> float | None:
        """Make the latest valid position the zero; the new zero_offset_m (None: no read yet)."""
        if self.last_strip_m is None:
            return None
        self.zero_offset_m = self.last_strip_m
        return self.zero_offset_m
