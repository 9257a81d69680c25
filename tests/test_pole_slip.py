"""No silent pole-pair slip: read stalls at the highest speeds of a drop.

The emulated AS5311 follows a drop written out here (a free fall from rest
to 2.2 m/s, near the chip's 2.3 m/s tracking limit, then a spring-and-gravity
contact), read at 8 kHz as the sampler reads it: on deadlines, and after a
stall all the missed deadlines at once, 20 us apart. Stalls of 1 to 40 ms
are put in the flight just before touch-down, across it, and in the contact.
After every stall the unwrapped position must be the chip's own output (no
pole pair lost), or the read after the stall must be flagged; a flight stall
of up to 20 ms must unwrap right (flagged from about 5 ms on: a touch-down
could have come during it, which the analysis, knowing where it was, checks),
and a stall of up to 3 ms must not be flagged.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from legdrop_daq.encoder import as5311
from legdrop_daq.encoder.emulator import EmulatedChip

G = 9.81
FALL_M = 0.25  # to 2.21 m/s
OMEGA = 2 * math.pi * 6.0  # contact: about 80 ms
T_TD = math.sqrt(2 * FALL_M / G)
V_TD = -G * T_TD
Y0 = 0.5


def drop(t: float) -> float:
    """Hip height (m) of the drop at time t (s)."""
    if t < T_TD:
        return Y0 - 0.5 * G * t * t
    tau = t - T_TD
    y_td = Y0 - FALL_M
    return y_td + V_TD / OMEGA * math.sin(OMEGA * tau) - G / OMEGA**2 * (1 - math.cos(OMEGA * tau))


def read_times(n: int, stall_at: float, stall_s: float) -> np.ndarray:
    """Deadlines at 8 kHz; after the stall the reads behind time come at once,
    20 us apart, until the loop is on time again (as the sampler reads)."""
    t = np.arange(n) / 8000.0
    now = 0.0
    for k in range(n):
        if stall_at <= t[k] < stall_at + stall_s:
            now = max(now, stall_at + stall_s)
        t[k] = now = max(t[k], now + 20e-6) if k else t[k]
    return t


def unwrap(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, as5311.Unwrapper]:
    chip = EmulatedChip(drop, clock=lambda: 0.0)
    held = np.array([chip._track(x) for x in t])  # what the chip outputs at each read
    counts = np.array([chip.counts_at(x) for x in t])
    unwrapper = as5311.Unwrapper()
    parts = [
        unwrapper.push(counts[i : i + 80], t[i : i + 80], np.ones(len(counts[i : i + 80]), bool))
        for i in range(0, len(t), 80)
    ]
    strip = np.concatenate([p[0] for p in parts]) * as5311.METRES_PER_COUNT
    flags = np.concatenate([p[1] for p in parts])
    return strip, flags, held, unwrapper


STALLS = [
    # (stall start relative to touch-down, s; length, s)
    *[(-0.045, d) for d in (0.001, 0.003, 0.006, 0.010, 0.020, 0.040)],  # flight, ~2 m/s
    *[(-0.004, d) for d in (0.003, 0.006, 0.010, 0.020, 0.040)],  # across touch-down
    *[(0.002, d) for d in (0.001, 0.003, 0.006, 0.010, 0.020)],  # contact, 2 m/s and slowing
]


@pytest.mark.parametrize(("start", "length"), STALLS)
def test_a_stall_unwraps_right_or_its_read_is_flagged(start, length):
    n = round((T_TD + 0.12) * 8000)
    t = read_times(n, T_TD + start, length)
    strip, flags, held, _ = unwrap(t)
    error = strip - held
    error -= error[0]  # the unwrapped origin: the pole pair the magnet started in
    slipped = np.abs(error) > 0.25 * as5311.POLE_PAIR_M
    first_slip = int(np.argmax(slipped)) if slipped.any() else None
    if first_slip is not None:
        # a slip only where a read is flagged at or before it, after the stall began
        stall_start = int(np.searchsorted(t, T_TD + start))
        assert flags[stall_start : first_slip + 1].any(), (
            f"silent slip of {error[first_slip] * 1e3:+.3f} mm at read {first_slip}"
        )
    else:
        assert np.abs(error).max() < 12 * as5311.METRES_PER_COUNT
    if start < -0.03 and length <= 0.020:  # in flight: the fall predicts it
        assert first_slip is None
    if length <= 0.003:  # too short for a pole pair to be in doubt
        assert not flags.any()
