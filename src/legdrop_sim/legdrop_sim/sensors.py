"""Sensor models: what the encoder node and the force bridge would publish.

AS5311 (:class:`EncoderModel`, figures from :mod:`legdrop_daq.as5311`):
the chip samples the strip at its internal rate (about 10.4 kHz) and a read
returns its latest internal sample, so a read at 8 kHz sees a position up to
one internal period old. Each internal sample carries white noise (0.6 um
RMS by default) and is quantised to 0.488 um counts; the chip outputs the
12-bit count inside the current 2 mm pole pair. The reader unwraps the
12-bit words, assuming less than half a pole pair of travel between reads,
starting from the true pole pair (the node's zero). Motion faster than the
chip's tracking limit (2.3 m/s) makes the output lag (it follows at the
limit) and the sample is flagged CORDIC_OVERFLOW: the datasheet does not
say which status bit reports over-speed, so this is the simulator's choice,
one the reader treats as invalid like any COF. Optional random parity
errors give flagged samples without a value (NaN).

Force channel (:class:`ForceModel`): the amplifier turns newtons into volts
with its gain and offset (a :class:`ForceCalibration`, the true transfer),
white noise is added, the Uno's 10-bit ADC quantises and clips at its
rails, and the bridge converts counts back to newtons with its calibration
(by default the true one). Samples at a rail are flagged SATURATED.

Each effect can be switched off (noise 0, ``quantise=False``, speed limit
``inf``). The samplers are stateful so that a long campaign can be sampled
in pieces, in time order, with the same result as in one go.

No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from legdrop_daq import as5311
from legdrop_daq.contract import EncoderFlag, ForceFlag
from legdrop_daq.force_channel import ForceCalibration

_HALF = as5311.COUNTS_PER_POLE_PAIR // 2


@dataclass(frozen=True)
class EncoderModel:
    """The AS5311 and its reader (each effect switchable, see the module doc)."""

    noise_m: float = 0.6e-6
    quantise: bool = True
    internal_rate_hz: float = as5311.INTERNAL_RATE_HZ  # 0 = reads see the position at read time
    speed_limit_mps: float = as5311.MAX_TRACKING_SPEED_MPS  # inf = no limit
    parity_error_rate: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_m", "internal_rate_hz", "parity_error_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"encoder model: {name} must be a finite number >= 0, got {value}")
        if not self.speed_limit_mps > 0.0:
            raise ValueError("encoder model: speed_limit_mps must be > 0 (inf = off)")
        if self.parity_error_rate >= 1.0:
            raise ValueError("encoder model: parity_error_rate must be < 1")


@dataclass(frozen=True)
class ForceModel:
    """Amplifier, Uno ADC and the bridge's calibration (see the module doc).

    Default amplifier: 20 N/V (0..5 V spans about 100 N: room for a foot's
    impact spike above the 6 body weights of a damped stance) and 0.25 V at
    zero force (5 N), so that the ringing just below zero is not cut off.
    """

    amplifier: ForceCalibration = field(
        default_factory=lambda: ForceCalibration(newtons_per_volt=20.0, zero_n=5.0)
    )
    bridge: ForceCalibration | None = None  # None = the amplifier's true calibration
    noise_n: float = 0.03
    quantise: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_n) and self.noise_n >= 0.0):
            raise ValueError(
                f"force model: noise_n must be a finite number >= 0, got {self.noise_n}"
            )

    @property
    def calibration(self) -> ForceCalibration:
        return self.bridge or self.amplifier

    def read(self, force_n: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(force_n, flags) that the bridge publishes for true forces ``force_n``."""
        force = np.asarray(force_n, dtype=np.float64)
        if self.noise_n > 0.0:
            force = force + rng.normal(0.0, self.noise_n, force.shape)
        amp = self.amplifier
        if self.quantise:
            counts = amp.to_counts(force)
            value = self.calibration.to_newtons(counts)
            saturated = ForceCalibration.at_rail(counts)
        else:
            low, high = amp.to_newtons(0), amp.to_newtons(1023 + 1)
            value = np.clip(force, low, high)
            saturated = (force <= low) | (force >= high)
            if self.bridge is not None:  # the bridge's view of the amplifier's volts
                value = (value + amp.zero_n) / amp.newtons_per_volt
                value = value * self.bridge.newtons_per_volt - self.bridge.zero_n
        flags = np.where(saturated, float(ForceFlag.SATURATED), 0.0)
        return value, flags


class EncoderSampler:
    """Reads the encoder at given times, in time order, piece by piece.

    Pieces read in turn give exactly what one read of all the times gives:
    the last internal sample of a piece (its noise, its lag) carries over.
    """

    def __init__(self, model: EncoderModel, rng: np.random.Generator) -> None:
        self.model = model
        rate = model.internal_rate_hz
        self.phase_s = float(rng.uniform(0.0, 1.0 / rate)) if rate > 0 else 0.0
        # one stream each, so that reading in pieces draws the same numbers
        self._noise_rng, self._parity_rng = rng.spawn(2)
        self._word: int | None = None  # last good 12-bit word read
        self._count = 0  # the reader's unwrapped count at that word
        # last internal sample: (k, chip output without noise, with noise, too fast)
        self._last: tuple[int, float, float, bool] | None = None

    def read(
        self, position: Callable[[np.ndarray], np.ndarray], t_read: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(position_m, flags) of reads at times ``t_read`` (ascending, after earlier calls)."""
        model = self.model
        t_read = np.asarray(t_read, dtype=np.float64)
        n = len(t_read)
        if n == 0:
            return np.empty(0), np.empty(0)
        flags = np.zeros(n, dtype=np.int64)
        rate = model.internal_rate_hz
        if rate > 0.0:
            k = np.floor((t_read - self.phase_s) * rate).astype(np.int64)
            value, fast = self._internal(position, k, rate)
            flags[fast] |= int(EncoderFlag.CORDIC_OVERFLOW)
        else:
            value = position(t_read) + self._noise(n)
        bad = np.zeros(n, dtype=bool)
        if model.parity_error_rate > 0.0:
            bad = self._parity_rng.random(n) < model.parity_error_rate
            flags[bad] |= int(EncoderFlag.PARITY_ERROR)
        if model.quantise:
            counts = np.floor(value / as5311.METRES_PER_COUNT).astype(np.int64)
            out = np.full(n, np.nan)
            out[~bad] = self._unwrap(counts[~bad])  # the reader skips a bad word
            value = out
        else:
            value = np.where(bad, np.nan, value)
        return value, flags.astype(np.float64)

    def _noise(self, n: int) -> np.ndarray:
        if self.model.noise_m == 0.0:
            return np.zeros(n)
        return self._noise_rng.normal(0.0, self.model.noise_m, n)

    def _internal(
        self, position: Callable[[np.ndarray], np.ndarray], k: np.ndarray, rate: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noisy chip output of the internal samples ``k`` that reads see, and
        whether each was too fast to follow (moving beyond the limit, or the
        output still lagging behind the strip)."""
        limit = self.model.speed_limit_mps / rate  # largest step the output follows
        if self._last is None:
            first = int(k[0]) - 1
            anchor = float(position(np.array([self.phase_s + first / rate]))[0])
            self._last = (first, anchor, anchor, anchor, False)
        k_last, true_last, out_last, noisy_last, fast_last = self._last
        ks = np.arange(k_last + 1, int(k[-1]) + 1)
        true = position(self.phase_s + ks / rate)
        out = true.copy()
        fast = np.zeros(len(ks), dtype=bool)
        if len(ks) and math.isfinite(limit):
            steps = np.diff(np.concatenate(([true_last], true)))
            if out_last != true_last or (np.abs(steps) > limit).any():
                last = out_last
                for i in range(len(ks)):  # slew-limited: only where it matters
                    d = true[i] - last
                    if abs(d) > limit:
                        out[i] = last + math.copysign(limit, d)
                        fast[i] = True
                    last = out[i]
        noisy = out + self._noise(len(ks))
        if len(ks):
            self._last = (int(ks[-1]), float(true[-1]), float(out[-1]), float(noisy[-1]),
                          bool(fast[-1]))  # fmt: skip
        idx = k - k_last
        all_noisy = np.concatenate(([noisy_last], noisy))
        all_fast = np.concatenate(([fast_last], fast))
        return all_noisy[idx], all_fast[idx]

    def _unwrap(self, counts: np.ndarray) -> np.ndarray:
        if not len(counts):
            return np.empty(0)
        words = np.mod(counts, as5311.COUNTS_PER_POLE_PAIR)
        if self._word is None:
            self._word = int(words[0])
            self._count = int(counts[0])  # the true pole pair: the node's zero
        prev = np.concatenate(([self._word], words[:-1]))
        delta = np.mod(words - prev + _HALF, as5311.COUNTS_PER_POLE_PAIR) - _HALF
        unwrapped = self._count + np.cumsum(delta)
        self._word = int(words[-1])
        self._count = int(unwrapped[-1])
        return unwrapped * as5311.METRES_PER_COUNT
