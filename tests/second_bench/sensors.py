"""The two sensor channels, written from the parts' datasheets and DESIGN.md 4.

Encoder (ams AS5311 read by the Pi at 8 kHz, stamped at the read):

- reads at exactly ``read_rate_hz`` from the first read; each row's stamp
  is its read time;
- without a sample-and-hold (``internal_rate_hz`` 0) a read gives the hip
  height at the read; with one, the chip samples on its own clock and a read
  returns the latest internal sample: the hip height at that sample's time,
  which lies up to one internal period before the read. The internal clock
  runs at ``internal_rate_hz`` at the first read and, for a drift, changes
  linearly to ``internal_rate_end_hz`` at the last (its phase is then
  quadratic in time, inverted in closed form);
- the chip's noise (``noise_m`` RMS, one draw per internal sample, so that
  reads of one sample repeat it) and its counts (``lsb_m`` = 2 mm / 4096):
  position = floor((hip + zero_m) / lsb) * lsb; ``zero_m`` puts the
  encoder's zero where a bench would, not at the plate.

Force (Arduino Uno at 1 kHz, over USB to the host):

- conversions at exactly ``rate_hz`` from the first; the value is the true
  plate force at the conversion plus analogue noise (``noise_n`` RMS);
- the amplifier gives ``zero_v`` + F / ``newtons_per_volt`` volts; the 10-bit
  ADC reads floor(1024 V / 5 V), clipped to 0..1023 (ATmega328P datasheet),
  and the host turns counts back into newtons with the nominal calibration;
  a reading at 0 or 1023 counts is at a rail: flag 2 (saturated);
- the stamp is the conversion time plus ``lag_s`` (what the USB path leaves
  after the host's clock mapping).

Lost samples: a gap of rows removed (the device index jumps over them);
the first force sample after a gap carries flag 1 (DESIGN.md 4).

Tables are N x 4 float64: index, stamp_s, value, flags. Plain numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

LOST_BEFORE = 1  # force flag: samples lost before this one
SATURATED = 2  # force flag: ADC at a rail


@dataclass(frozen=True)
class EncoderModel:
    read_rate_hz: float = 8000.0
    internal_rate_hz: float = 10.4e3  # 0 = no sample-and-hold
    internal_rate_end_hz: float | None = None  # None = no drift
    internal_phase: float = 0.37  # of an internal period, at the first read
    lsb_m: float = 2.0e-3 / 4096
    noise_m: float = 0.0
    zero_m: float = -0.0873
    start_s: float = 0.0  # first read, on the generator's clock

    def read_times(self, t_end: float) -> np.ndarray:
        n = math.floor((t_end - self.start_s) * self.read_rate_hz)
        return self.start_s + np.arange(n) / self.read_rate_hz

    def value_times(self, reads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(time of the position each read returns, internal sample number)."""
        if not self.internal_rate_hz:
            return reads, np.arange(len(reads))
        f0 = self.internal_rate_hz
        f1 = self.internal_rate_end_hz if self.internal_rate_end_hz is not None else f0
        span = max(float(reads[-1] - reads[0]), 1e-9)
        a = (f1 - f0) / (2.0 * span)  # phase(tau) = phase0 + f0 tau + a tau^2
        tau = reads - reads[0]
        phase = self.internal_phase + f0 * tau + a * tau * tau
        sample = np.floor(phase)
        dphase = sample - self.internal_phase
        # tau of phase = sample, the root of a tau^2 + f0 tau - dphase = 0 near dphase / f0
        tau_sample = 2.0 * dphase / (f0 + np.sqrt(f0 * f0 + 4.0 * a * dphase))
        return reads[0] + tau_sample, sample.astype(np.int64)


@dataclass(frozen=True)
class ForceModel:
    rate_hz: float = 1000.0
    noise_n: float = 0.0
    newtons_per_volt: float = 20.0
    zero_v: float = 0.5
    reference_v: float = 5.0
    bits: int = 10
    lag_s: float = 0.0
    start_s: float = 0.00041  # first conversion, on the generator's clock

    def counts(self, force_n: np.ndarray) -> np.ndarray:
        volts = self.zero_v + np.asarray(force_n, dtype=float) / self.newtons_per_volt
        top = 2**self.bits
        return np.clip(np.floor(volts * top / self.reference_v), 0, top - 1)

    def newtons(self, counts: np.ndarray) -> np.ndarray:
        volts = counts * self.reference_v / 2**self.bits
        return (volts - self.zero_v) * self.newtons_per_volt


def encoder_table(
    model: EncoderModel,
    hip: Callable[[np.ndarray], np.ndarray],
    t_end: float,
    *,
    stamp0: float,
    rng: np.random.Generator,
    gaps: tuple[tuple[float, float], ...] = (),
) -> np.ndarray:
    """The encoder's rows up to ``t_end`` for hip height ``hip(t)`` (m)."""
    reads = model.read_times(t_end)
    t_value, sample = model.value_times(reads)
    first, last = int(sample[0]), int(sample[-1])
    noise = rng.normal(0.0, model.noise_m, last - first + 1) if model.noise_m else None
    unique, where = np.unique(sample, return_index=True)
    y = hip(t_value[where])
    if noise is not None:
        y = y + noise[unique - first]
    counts = np.floor((y + model.zero_m) / model.lsb_m)
    position = (counts * model.lsb_m)[np.searchsorted(unique, sample)]
    table = np.column_stack((np.arange(len(reads)), stamp0 + reads, position, np.zeros(len(reads))))
    return _remove(table, reads, gaps, flag=0)


def force_table(
    model: ForceModel,
    force: Callable[[np.ndarray], np.ndarray],
    t_end: float,
    *,
    stamp0: float,
    rng: np.random.Generator,
    gaps: tuple[tuple[float, float], ...] = (),
) -> np.ndarray:
    """The force channel's rows up to ``t_end`` for the plate force ``force(t)`` (N)."""
    n = math.floor((t_end - model.start_s) * model.rate_hz)
    t = model.start_s + np.arange(n) / model.rate_hz
    value = force(t)
    if model.noise_n:
        value = value + rng.normal(0.0, model.noise_n, n)
    counts = model.counts(value)
    flags = np.where((counts <= 0) | (counts >= 2**model.bits - 1), float(SATURATED), 0.0)
    table = np.column_stack((np.arange(n), stamp0 + t + model.lag_s, model.newtons(counts), flags))
    return _remove(table, t, gaps, flag=LOST_BEFORE)


def _remove(table: np.ndarray, t: np.ndarray, gaps, *, flag: int) -> np.ndarray:
    """``table`` without the rows whose time ``t`` falls in a gap (start_s, length_s);
    the first row after each gap gets ``flag`` set."""
    keep = np.ones(len(t), dtype=bool)
    for start, length in gaps:
        lost = (t >= start) & (t < start + length)
        keep &= ~lost
        after = np.flatnonzero(t >= start + length)
        if flag and lost.any() and len(after):
            k = int(after[0])
            table[k, 3] = float(int(table[k, 3]) | flag)
    return table[keep]


NOMINAL_INTERNAL_HZ = 10.4e3
#: The encoder timing models the checks run: (internal rate at the first
#: read, at the last; 0 = no sample-and-hold). "drift": the chip's clock
#: runs 4 % slow at the start and 4 % fast at the end of the recording.
TIMINGS = {
    "no_hold": (0.0, None),
    "10.4kHz": (NOMINAL_INTERNAL_HZ, None),
    "slow8": (NOMINAL_INTERNAL_HZ * 0.92, None),
    "fast8": (NOMINAL_INTERNAL_HZ * 1.08, None),
    "drift": (NOMINAL_INTERNAL_HZ * 0.96, NOMINAL_INTERNAL_HZ * 1.04),
}
#: The sensors' noise when "noisy": force 0.15 N RMS (the amplifier and ADC), encoder 0.6 um RMS.
FORCE_NOISE_N = 0.15
ENCODER_NOISE_M = 0.6e-6


def sensors(
    timing: str, *, noisy: bool, lag_s: float = 0.0, phase: float = 0.37
) -> tuple[EncoderModel, ForceModel]:
    """The (encoder, force) models of a named timing, noise-free or noisy."""
    start, end = TIMINGS[timing]
    encoder = EncoderModel(
        internal_rate_hz=start,
        internal_rate_end_hz=end,
        internal_phase=phase,
        noise_m=ENCODER_NOISE_M if noisy else 0.0,
    )
    return encoder, ForceModel(noise_n=FORCE_NOISE_N if noisy else 0.0, lag_s=lag_s)
