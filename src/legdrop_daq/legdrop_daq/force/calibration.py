"""The force channel: Arduino Uno 10-bit ADC and the calibration to newtons.

One place for the conversion between ADC counts and newtons, used by the
serial bridge (counts -> newtons), the Arduino stand-ins and the simulator's
sensor model (newtons -> counts, so that simulated forces carry the same
quantisation and saturation as the bench's).

The Uno converts an input voltage V against its reference V_ref into
counts = floor(1024 V / V_ref), clipped to 0..1023 (ATmega328P datasheet,
ADC section). The calibration maps counts to the vertical force:

    force_n = newtons_per_volt * counts * V_ref / 1024 - zero_n

``zero_n`` is what the bridge's tare sets. A sample at 0 or 1023 counts is
at a rail: the force may lie beyond it (the contract's SATURATED flag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ADC_BITS = 10
#: Highest ADC reading.
ADC_MAX_COUNT = 2**ADC_BITS - 1
#: The Uno's default ADC reference (AVcc).
UNO_DEFAULT_REFERENCE_V = 5.0


@dataclass(frozen=True)
class ForceCalibration:
    """Counts to newtons: ``newtons_per_volt * counts * V_ref / 1024 - zero_n``."""

    newtons_per_volt: float
    zero_n: float = 0.0
    adc_reference_v: float = UNO_DEFAULT_REFERENCE_V

    def __post_init__(self) -> None:
        for name in ("newtons_per_volt", "zero_n", "adc_reference_v"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"force calibration: {name} must be finite")
        if self.newtons_per_volt == 0.0:
            raise ValueError("force calibration: newtons_per_volt must not be 0")
        if self.adc_reference_v <= 0.0:
            raise ValueError("force calibration: adc_reference_v must be > 0")

    @property
    def newtons_per_count(self) -> float:
        return self.newtons_per_volt * self.adc_reference_v / (ADC_MAX_COUNT + 1)

    def to_newtons(self, counts: np.ndarray | float) -> np.ndarray:
        """Force in newtons of ADC ``counts``."""
        return np.asarray(counts, dtype=np.float64) * self.newtons_per_count - self.zero_n

    def to_counts(self, force_n: np.ndarray | float) -> np.ndarray:
        """The ADC reading (int64, 0..1023) that a true force produces."""
        volts = (np.asarray(force_n, dtype=np.float64) + self.zero_n) / self.newtons_per_volt
        counts = np.floor(volts * (ADC_MAX_COUNT + 1) / self.adc_reference_v)
        return np.clip(counts, 0, ADC_MAX_COUNT).astype(np.int64)

    @staticmethod
    def at_rail(counts: np.ndarray | int) -> np.ndarray:
        """True where a reading sits at 0 or 1023 counts (saturated)."""
        c = np.asarray(counts)
        return (c <= 0) | (c >= ADC_MAX_COUNT)
