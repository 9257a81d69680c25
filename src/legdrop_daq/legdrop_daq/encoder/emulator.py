"""An emulated AS5311, bit-accurate on its pins and behind the SPI transfer.

The chip follows a motion ``position_m(t)`` (any callable of time in seconds:
a test motion, later the simulator's hip height) the way the datasheet says
(:mod:`legdrop_daq.encoder.as5311`):

- it samples the strip internally at about 10.4 kHz; a read latches the value
  of the last internal sample, and the absolute output follows the magnet at
  most at 2.3 m/s (slew-limited from one internal sample to the next);
- D11..D0 is the position inside the 2.0 mm pole pair, rounded to the nearest
  of 4096 counts; the status bits come from ``status`` (OCF = 0 until
  ``ready_after_s``); COF holds the last good position, as the chip does;
- CLK low when CSn falls gives the field magnitude instead of the position;
- every sent bit can be flipped with probability ``bit_error_rate``.

Two ways in, the same chip behind both:

- pins (:meth:`EmulatedChip.set_csn`, :meth:`~EmulatedChip.set_clk`,
  :meth:`~EmulatedChip.do`), for the GPIO bit-banging backend and for
  :func:`spi_master_transfer`, a model of an SPI host clocking the pins edge
  by edge. DO goes high at CSn falling, the first falling CLK edge latches,
  each later rising edge shifts out the next bit, valid 413 ns after the
  edge (read earlier, DO still shows the previous bit). Timing violations
  (CLK edge less than 500 ns after CSn, a clock faster than 1 MHz) are
  counted in :attr:`EmulatedChip.timing_violations`;
- :class:`EmulatedSpi`, the transfer interface of the encoder backends
  (:mod:`legdrop_daq.encoder.backends`) as spidev in a given SPI mode, fast
  enough for 8 kHz: its frames are what :func:`spi_master_transfer` gives
  (tested bit for bit), built from :func:`legdrop_daq.encoder.as5311.sampled_bits`.

:class:`NullTransfer` (backend ``null``) answers every read with one frame
of a chip at rest and costs nothing: what the sampler costs by itself.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from legdrop_daq.encoder import as5311

__all__ = [
    "ChipStatus",
    "EmulatedChip",
    "EmulatedSpi",
    "NullTransfer",
    "SineMotion",
    "spi_master_transfer",
]

#: slack on the timing checks: edge times are sums of half periods on a
#: monotonic clock that counts from boot, whose float spacing after days of
#: uptime is tens of picoseconds (far below the chip's 500 ns limits)
EDGE_SLACK_S = 1e-9


@dataclass(frozen=True)
class ChipStatus:
    """The status bits of the word (OCF is overridden to 0 before ready_after_s)."""

    ocf: bool = True
    cof: bool = False
    lin: bool = False
    mag_inc: bool = False
    mag_dec: bool = False


GOOD = ChipStatus()


@dataclass(frozen=True)
class SineMotion:
    """position_m(t) = offset_m + amplitude_m * sin(2 pi frequency_hz t): a test motion
    that can cross a process boundary (picklable)."""

    amplitude_m: float = 0.006
    frequency_hz: float = 0.04
    offset_m: float = 0.0

    def __call__(self, t: float) -> float:
        return self.offset_m + self.amplitude_m * math.sin(2.0 * math.pi * self.frequency_hz * t)

    def max_speed_mps(self) -> float:
        return abs(2.0 * math.pi * self.frequency_hz * self.amplitude_m)


class TrajectoryMotion:
    """position_m(t) interpolated (linearly) in a sampled trajectory, held at its
    ends: for driving the chip with a simulated drop sequence.

    ``t_s`` (increasing) and ``position_m`` are the trajectory, ``start_s`` the
    time of the motion's clock at which the trajectory's t = 0 falls. Plain
    arrays, so it crosses a process boundary (picklable). Sample the
    trajectory densely (e.g. 50 kHz): linear interpolation then errs by
    (dt^2 / 8) |y''|, a fraction of a count for the accelerations of a drop.
    """

    def __init__(self, t_s: np.ndarray, position_m: np.ndarray, start_s: float = 0.0) -> None:
        t = np.asarray(t_s, dtype=np.float64)
        y = np.asarray(position_m, dtype=np.float64)
        if t.ndim != 1 or t.shape != y.shape or len(t) < 2:
            raise ValueError("a trajectory needs matching 1-D t_s and position_m of 2+ samples")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y)) and np.all(np.diff(t) > 0)):
            raise ValueError("a trajectory needs finite values and strictly increasing t_s")
        self.t_s, self.position_m, self.start_s = t, y, float(start_s)
        # Sampled at a steady rate (as write_trajectory does): the sample
        # index is arithmetic, ten times faster than np.interp's search.
        step = (t[-1] - t[0]) / (len(t) - 1)
        self._step = step if np.allclose(np.diff(t), step, rtol=1e-9, atol=0.0) else 0.0
        self._values = y.tolist() if self._step else []
        self._origin = float(start_s) + float(t[0])

    @classmethod
    def from_file(cls, path: str, start_s: float = 0.0) -> TrajectoryMotion:
        """Read a trajectory from an .npz file with arrays ``t_s`` and ``position_m``."""
        try:
            with np.load(path) as data:
                return cls(data["t_s"], data["position_m"], start_s)
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"emulated trajectory {path}: {exc}") from None

    def __call__(self, t: float) -> float:
        if not self._step:
            return float(np.interp(t - self.start_s, self.t_s, self.position_m))
        x = (t - self._origin) / self._step
        values = self._values
        if x <= 0.0:
            return values[0]
        i = int(x)
        if i >= len(values) - 1:
            return values[-1]
        return values[i] + (values[i + 1] - values[i]) * (x - i)

    def max_speed_mps(self) -> float:
        return float(np.max(np.abs(np.diff(self.position_m) / np.diff(self.t_s))))


class EmulatedChip:
    """One emulated AS5311 (see the module docstring)."""

    def __init__(
        self,
        position_m: Callable[[float], float],
        *,
        clock: Callable[[], float] = time.monotonic,
        status: ChipStatus | Callable[[float], ChipStatus] = GOOD,
        magnitude: int | Callable[[float], int] = 2000,
        ready_after_s: float = 0.0,
        internal_rate_hz: float = as5311.INTERNAL_RATE_HZ,
        max_speed_mps: float = as5311.MAX_TRACKING_SPEED_MPS,
        bit_error_rate: float = 0.0,
        seed: int | None = None,
    ) -> None:
        self.position_m = position_m
        self.clock = clock
        self._status = status
        self._magnitude = magnitude
        self.internal_rate_hz = internal_rate_hz
        self.max_step_m = max_speed_mps / internal_rate_hz
        self.bit_error_rate = bit_error_rate
        self._rng = np.random.default_rng(seed)
        self.start_s = clock()
        self.ready_at_s = self.start_s + ready_after_s
        self._sample_n: int | None = None  # internal sample number of _output_m
        self._output_m = 0.0
        self._last_good_counts = 0
        # pins
        self._csn = 1
        self._clk = 1
        self._csn_fell_at = -math.inf
        self._clk_at_csn = 1
        self._last_edge_at = -math.inf
        self._last_rise_at = -math.inf
        self._latched: int | None = None
        self._frame: list[int] = []
        self._shifted = 0
        self.timing_violations = 0
        self.reads = 0

    # -- what the chip measures -------------------------------------------

    def _track(self, t: float) -> float:
        """The absolute output at time t: the last internal sample, slew-limited."""
        n = math.floor(t * self.internal_rate_hz)
        if self._sample_n is None or n - self._sample_n > 1000 or n < self._sample_n:
            self._sample_n = n
            self._output_m = self.position_m(n / self.internal_rate_hz)
            return self._output_m
        while self._sample_n < n:
            self._sample_n += 1
            target = self.position_m(self._sample_n / self.internal_rate_hz)
            step = min(max(target - self._output_m, -self.max_step_m), self.max_step_m)
            self._output_m += step
        return self._output_m

    def status_at(self, t: float) -> ChipStatus:
        status = self._status(t) if callable(self._status) else self._status
        if t < self.ready_at_s and status.ocf:
            status = ChipStatus(False, status.cof, status.lin, status.mag_inc, status.mag_dec)
        return status

    def counts_at(self, t: float) -> int:
        """D11..D0 of a position read latched at t (0..4095)."""
        frac = (self._track(t) % as5311.POLE_PAIR_M) / as5311.METRES_PER_COUNT
        return round(frac) % as5311.COUNTS_PER_POLE_PAIR

    def word_at(self, t: float, *, magnitude: bool = False) -> int:
        """The 18-bit word the chip latches at time t."""
        status = self.status_at(t)
        if magnitude:
            m = self._magnitude(t) if callable(self._magnitude) else self._magnitude
            value = int(m)
        else:
            value = self.counts_at(t)
            if status.cof:
                value = self._last_good_counts  # "the absolute output maintains the last valid"
            else:
                self._last_good_counts = value
        self.reads += 1
        return as5311.encode_word(
            value, ocf=status.ocf, cof=status.cof, lin=status.lin,
            mag_inc=status.mag_inc, mag_dec=status.mag_dec,
        )  # fmt: skip

    def _sent_bits(self, word: int) -> list[int]:
        """The bits DO shows after each shift: D11 .. parity, then low (no daisy chain)."""
        bits = [(word >> (as5311.WORD_BITS - 1 - i)) & 1 for i in range(as5311.WORD_BITS)]
        if self.bit_error_rate > 0.0:
            flips = self._rng.random(len(bits)) < self.bit_error_rate
            bits = [b ^ int(f) for b, f in zip(bits, flips, strict=True)]
        return bits

    # -- pins ---------------------------------------------------------------

    def set_csn(self, level: int, t: float | None = None) -> None:
        t = self.clock() if t is None else t
        level = int(bool(level))
        if level == self._csn:
            return
        self._csn = level
        if level == 0:
            self._csn_fell_at = t
            self._clk_at_csn = self._clk
            self._latched = None
            self._shifted = 0
        else:
            self._latched = None

    def set_clk(self, level: int, t: float | None = None) -> None:
        t = self.clock() if t is None else t
        level = int(bool(level))
        if level == self._clk:
            return
        if self._csn == 0 and t - self._last_edge_at < 0.5 / as5311.MAX_CLOCK_HZ - EDGE_SLACK_S:
            self.timing_violations += 1  # clock faster than 1 MHz
        self._clk = level
        self._last_edge_at = t
        if self._csn:
            return
        if level == 0 and self._latched is None:
            if t - self._csn_fell_at < as5311.CSN_TO_CLOCK_S - EDGE_SLACK_S:
                self.timing_violations += 1
            self._latched = self.word_at(t, magnitude=self._clk_at_csn == 0)
            self._frame = self._sent_bits(self._latched)
        elif level == 1 and self._latched is not None:
            self._shifted += 1
            self._last_rise_at = t

    def do(self, t: float | None = None) -> int:
        """The level on DO at time t (a released, pulled-up line reads 1)."""
        t = self.clock() if t is None else t
        if self._csn:
            return 1
        shifted = self._shifted
        if shifted and t - self._last_rise_at < as5311.DATA_VALID_S:
            shifted -= 1  # the new bit is not valid yet
        if shifted == 0:
            return 1  # DO goes high when CSn falls
        if shifted <= len(self._frame):
            return self._frame[shifted - 1]
        return 0


def spi_master_transfer(
    chip: EmulatedChip,
    mode: int,
    nbits: int,
    *,
    clock_hz: float = as5311.MAX_CLOCK_HZ,
    t0: float | None = None,
    drive_csn: bool = True,
) -> int:
    """An SPI host clocking ``nbits`` in ``mode`` on the chip's pins, edge by edge.

    The host puts the clock at its idle level (CPOL) half a clock period
    before it drives CSn low, and the first edge comes half a period after
    CSn. Returns the sampled bits as an integer, MSB first. With
    ``drive_csn=False`` the host leaves CSn alone (a GPIO line drives it,
    SPI_NO_CS): if CSn is already low and the clock was not at CPOL, the
    chip saw the wrong clock level at CSn falling, as real hardware would.
    """
    cpol, cpha = (mode >> 1) & 1, mode & 1
    half = 0.5 / clock_hz
    t = chip.clock() if t0 is None else t0
    chip.set_clk(cpol, t - half)
    if drive_csn:
        chip.set_csn(0, t)
    frame = 0
    for _ in range(nbits):
        for leading in (True, False):
            t += half
            level = (1 - cpol) if leading else cpol
            if leading != bool(cpha):
                frame = (frame << 1) | chip.do(t)
            chip.set_clk(level, t)
    if drive_csn:
        chip.set_csn(1, t + half)
    return frame


class EmulatedSpi:
    """The emulated chip as a spidev bus in SPI ``mode`` (the transfer interface).

    A position read in a mode whose clock idles high; a magnitude read is a
    transfer in :func:`~legdrop_daq.encoder.as5311.magnitude_mode`.
    """

    def __init__(self, chip: EmulatedChip, mode: int = 2, nbytes: int = 3) -> None:
        if as5311.clock_idles_low(mode):
            raise ValueError(
                f"SPI mode {mode} idles the clock low: the AS5311 would send its field"
                " magnitude instead of the position; use mode 2 (or 3)"
            )
        self.chip = chip
        self.mode = mode
        self.nbytes = nbytes
        self.device = "emulated AS5311"
        self._maps = {
            m: as5311.sampled_bits(m, 8 * nbytes) for m in (mode, as5311.magnitude_mode(mode))
        }
        # Without bit errors a frame is a fixed map of the word's bits: two
        # tables of 512 (the word's upper and lower nine bits) per mode.
        self._tables = {m: _frame_tables(seen) for m, seen in self._maps.items()}

    def frame_format(self, magnitude: bool = False) -> as5311.FrameFormat:
        mode = as5311.magnitude_mode(self.mode) if magnitude else self.mode
        return as5311.frame_format(mode, self.nbytes)

    def read(self, magnitude: bool = False) -> bytes:
        mode = as5311.magnitude_mode(self.mode) if magnitude else self.mode
        t = self.chip.clock()
        word = self.chip.word_at(t, magnitude=magnitude)
        if self.chip.bit_error_rate <= 0.0:
            lead, high, low = self._tables[mode]
            return (lead | high[word >> 9] | low[word & 0x1FF]).to_bytes(self.nbytes, "big")
        bits = self.chip._sent_bits(word)
        frame = 0
        n = len(bits)
        for seen in self._maps[mode]:
            bit = 1 if seen == as5311.LEAD else (bits[seen - 1] if seen <= n else 0)
            frame = (frame << 1) | bit
        return frame.to_bytes(self.nbytes, "big")

    def close(self) -> None:
        pass

    def __enter__(self) -> EmulatedSpi:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _frame_tables(seen: tuple[int, ...]) -> tuple[int, list[int], list[int]]:
    """The frame of a word, as (leading bits, table of the upper nine bits, of the lower nine).

    ``seen`` is :func:`legdrop_daq.encoder.as5311.sampled_bits` of the mode:
    frame bit p (MSB first) is the lead's high level, word bit k, or low.
    """
    n = len(seen)
    lead = 0
    place: dict[int, list[int]] = {}  # word bit k (1 = D11 first) -> frame bit positions
    for p, k in enumerate(seen):
        shift = n - 1 - p
        if k == as5311.LEAD:
            lead |= 1 << shift
        elif k <= as5311.WORD_BITS:
            place.setdefault(k, []).append(shift)

    def table(ks: range) -> list[int]:
        # ks: the word bits, most significant first, that index the table
        out = []
        for value in range(1 << len(ks)):
            frame = 0
            for i, k in enumerate(ks):
                if value >> (len(ks) - 1 - i) & 1:
                    for shift in place.get(k, ()):
                        frame |= 1 << shift
            out.append(frame)
        return out

    half = as5311.WORD_BITS // 2
    return lead, table(range(1, half + 1)), table(range(half + 1, as5311.WORD_BITS + 1))


class NullTransfer:
    """A transfer that costs nothing: one valid frame of a chip at rest, every read.

    For measuring the sampler's own cost per sample apart from the chip's
    (bench/encoder_rate.py). The frames are the emulated chip's at
    ``position_m`` in SPI ``mode``, made once when the transfer opens.
    """

    def __init__(self, mode: int = 2, position_m: float = 0.0, nbytes: int = 3) -> None:
        spi = EmulatedSpi(EmulatedChip(lambda t: position_m, ready_after_s=0.0), mode, nbytes)
        self.mode = mode
        self.device = "null transfer (no chip)"
        self._frames = {m: spi.read(magnitude=m) for m in (False, True)}
        self._formats = {m: spi.frame_format(m) for m in (False, True)}
        self._position = self._frames[False]

    def frame_format(self, magnitude: bool = False) -> as5311.FrameFormat:
        return self._formats[magnitude]

    def read(self, magnitude: bool = False) -> bytes:
        return self._frames[True] if magnitude else self._position

    def close(self) -> None:
        pass
