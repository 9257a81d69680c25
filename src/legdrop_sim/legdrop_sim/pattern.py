"""A test pattern for the two full-rate streams.

Not a physical model (that is the leg model's job): a signal generator whose
every value is a known function of the sample index, so that whoever receives
the streams can check each sample that crossed the wire.

- encoder: position_m = 0.30 + 0.02 sin(2 pi 0.5 Hz t), t = index / 8000 Hz;
  every 1000th sample (index % 1000 == 999) carries the LATE flag;
- force: force_n = 4.0 + 20.0 max(0, sin(2 pi 0.5 Hz t)), t = index / 1000 Hz;
  every 500th sample (index % 500 == 499) carries the SATURATED flag.

Stamps are ``t0 + index / rate_hz``, with t0 the clock reading at the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from legdrop_daq.contract import ENCODER, FORCE, BatchStream, EncoderFlag, ForceFlag

PATTERN_FREQUENCY_HZ = 0.5


def encoder_pattern(index: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(position_m, flags) of the encoder test pattern at ``index``."""
    t = np.asarray(index, dtype=np.float64) / rate_hz
    position = 0.30 + 0.02 * np.sin(2.0 * math.pi * PATTERN_FREQUENCY_HZ * t)
    flags = np.where(np.asarray(index) % 1000 == 999, float(EncoderFlag.LATE), 0.0)
    return position, flags


def force_pattern(index: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(force_n, flags) of the force test pattern at ``index``."""
    t = np.asarray(index, dtype=np.float64) / rate_hz
    force = 4.0 + 20.0 * np.maximum(0.0, np.sin(2.0 * math.pi * PATTERN_FREQUENCY_HZ * t))
    flags = np.where(np.asarray(index) % 500 == 499, float(ForceFlag.SATURATED), 0.0)
    return force, flags


@dataclass
class PatternSource:
    """Cuts the pattern of one stream into batches as time goes on."""

    stream: BatchStream
    rate_hz: float
    t0: float
    next_index: int = 0

    def pattern(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.stream is ENCODER:
            return encoder_pattern(index, self.rate_hz)
        if self.stream is FORCE:
            return force_pattern(index, self.rate_hz)
        raise ValueError(f"no test pattern for stream {self.stream.name!r}")

    def table(self, start: int, stop: int) -> np.ndarray:
        """The N x 4 batch table of samples ``start`` .. ``stop - 1``."""
        index = np.arange(start, stop, dtype=np.int64)
        values, flags = self.pattern(index)
        out = np.empty((len(index), 4))
        out[:, 0] = index
        out[:, 1] = self.t0 + index / self.rate_hz
        out[:, 2] = values
        out[:, 3] = flags
        return out

    def due(self, now: float, limit: int | None = None) -> np.ndarray:
        """The samples whose time has come by ``now`` and not yet been taken.

        ``limit`` caps the total number of samples (None = no cap).
        """
        stop = max(self.next_index, math.floor((now - self.t0) * self.rate_hz) + 1)
        if limit is not None:
            stop = min(stop, limit)
        table = self.table(self.next_index, stop)
        self.next_index = max(self.next_index, stop)
        return table
