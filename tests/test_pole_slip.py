"""No silent pole-pair slip: read stalls at the highest speeds of a drop, and the analysis.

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

The analysis (legdrop_analysis.pole_slip) then takes a whole-pole step at a
flagged read in the flight out against the flight parabola, and says so; a
flagged read in the contact it cannot check, and says that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, feed, sample

from legdrop_analysis.drop_result import WARN
from legdrop_analysis.pole_slip import repair_pole_steps
from legdrop_analysis.segmentation import DropAnalyser
from legdrop_analysis.settings import AnalysisSettings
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


# -- the analysis: a whole-pole step against the flight parabola -------------------


def flight(t: np.ndarray) -> np.ndarray:
    return 0.4 - 1.2 * t - 0.5 * G * t * t


def test_a_whole_pole_step_in_flight_is_taken_out():
    t = np.arange(400) / 8000.0
    truth = flight(t)
    y = truth + np.where(t >= t[200], 2 * as5311.POLE_PAIR_M, 0.0)
    y += np.random.default_rng(3).normal(0.0, 2e-6, len(t))
    repaired, notes = repair_pole_steps(t, y, np.array([t[200]]), flight_end=1.0)
    assert np.abs(repaired - truth).max() < 1e-5
    assert len(notes) == 1 and "+4 mm" in notes[0] and "repaired" in notes[0]


def test_a_stall_that_did_not_slip_is_left_alone_in_silence():
    t = np.arange(400) / 8000.0
    repaired, notes = repair_pole_steps(t, flight(t), np.array([t[200]]), flight_end=1.0)
    assert np.array_equal(repaired, flight(t)) and notes == []


def test_a_doubt_the_flight_cannot_check_is_said_and_a_stray_step_is_not_repaired():
    t = np.arange(400) / 8000.0
    y = flight(t)
    _, notes = repair_pole_steps(t, y, np.array([t[200]]), flight_end=t[205])  # no flight after
    assert len(notes) == 1 and "may be a pole pair (2 mm) off" in notes[0]
    odd = y + np.where(t >= t[200], 1.0e-3, 0.0)
    kept, notes = repair_pole_steps(t, odd, np.array([t[200]]), flight_end=1.0)
    assert np.array_equal(kept, odd) and "no whole number of pole pairs" in notes[0]


def stalled(encoder: np.ndarray, seq, at: float, length: float, slip_m: float) -> np.ndarray:
    """The encoder table as a read stall leaves it: the reads of the stall come
    at its end, 20 us apart (their values the motion's then), the first one
    flagged as the reader flags a doubt, and everything after it ``slip_m`` off."""
    table = encoder.copy()
    t = table[:, 1]
    at += Sensors().stamp0  # stamps: sequence time plus the sensors' stamp origin
    inside = np.flatnonzero((t >= at) & (t < at + length))
    t[inside] = at + length + 20e-6 * np.arange(len(inside))
    y, _ = seq.evaluate(t[inside] - Sensors().stamp0)
    table[inside, 2] = y
    table[inside[0], 3] = int(as5311.JUMP_FLAG)
    table[inside[0] :, 2] += slip_m
    return table


@pytest.mark.parametrize("slip_pairs", [1, -1, 0])
def test_the_analysis_repairs_a_slip_in_the_flight_before_touch_down(slip_pairs):
    seq = drop_sequence(Leg(k=4000.0, d=20.0), drops=1, bounces=0)
    encoder, force = sample(seq, Sensors())
    t_td = seq.truths[0].t_td
    # in the flight the contact's analysis fits its touch-down to
    table = stalled(encoder, seq, t_td - 0.008, 0.001, slip_pairs * as5311.POLE_PAIR_M)
    (result,) = [r for r in feed(DropAnalyser(AnalysisSettings()), table, force) if not r.bounce]
    assert result.figures["e_effective_j"] == pytest.approx(seq.truths[0].energy, rel=0.01)
    repaired = [w for w in result.warnings if "repaired against the flight parabola" in w]
    assert len(repaired) == (1 if slip_pairs else 0), result.warnings


def test_the_analysis_says_when_a_slip_in_the_contact_cannot_be_checked():
    seq = drop_sequence(Leg(k=4000.0, d=20.0), drops=1, bounces=0)
    encoder, force = sample(seq, Sensors())
    t_td = seq.truths[0].t_td
    table = stalled(encoder, seq, t_td + 0.01, 0.008, as5311.POLE_PAIR_M)
    (result,) = [r for r in feed(DropAnalyser(AnalysisSettings()), table, force) if not r.bounce]
    assert result.level == WARN
    assert any("may be a pole pair (2 mm) off" in w for w in result.warnings), result.warnings
