"""The encoder's clock across a contact and the tracker's drift, on a
sample-and-hold clock written here (its rate, phase and constant drift
known) read at 8 kHz over analytic flight parabolas, and what a short
stretch says of its rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legdrop_analysis.clock_tracker import ClockEstimate, EncoderClockTracker
from legdrop_analysis.contact_clock import MOVED, across_contact
from legdrop_analysis.encoder_clock import NOT_READ, ClockSettings, measure_clock

STAMP0 = 1.7e9
G = 9.81
LSB_M = 2e-3 / 4096
NOISE_M = 0.6e-6
#: an AS5311 clock 4 % slow moving to 4 % fast over a 30 s recording
F0 = 0.96 * 10.4e3
DRIFT = 0.08 * 10.4e3 / 30.0  # Hz per second
SETTINGS = ClockSettings()


class HoldClock:
    """An internal clock at ``f0`` Hz at its sample ``t0`` whose rate
    changes by ``drift`` Hz a second; a read returns its latest sample."""

    def __init__(self, f0: float, drift: float, t0: float) -> None:
        self.f0, self.drift, self.t0 = f0, drift, t0

    def rate(self, t: float) -> float:
        return self.f0 + self.drift * (t - self.t0)

    def latest(self, t: np.ndarray) -> np.ndarray:
        d = np.asarray(t, dtype=np.float64) - self.t0
        k = np.floor(d * (self.f0 + 0.5 * self.drift * d))
        return self.t0 + 2.0 * k / (self.f0 + np.sqrt(self.f0**2 + 2.0 * self.drift * k))


def hip(t: np.ndarray, t_td: float, t_lo: float, v_td: float = 1.66, v_lo: float = 1.2):
    """The hip (m): falling onto the plate at ``t_td``, pressed in a half
    sine until ``t_lo``, flying up after it."""
    t = np.asarray(t, dtype=np.float64)
    before = 0.3 - v_td * (t - t_td) - 0.5 * G * (t - t_td) ** 2
    inside = 0.3 - 0.07 * np.sin(math.pi * np.clip((t - t_td) / (t_lo - t_td), 0.0, 1.0))
    after = 0.3 + v_lo * (t - t_lo) - 0.5 * G * (t - t_lo) ** 2
    return np.where(t < t_td, before, np.where(t > t_lo, after, inside))


def reads(clock: HoldClock, t0: float, t1: float, motion, *, seed: int = 0):
    """8 kHz reads in [t0, t1): (stamps, heights with noise and counts, true sample times)."""
    rng = np.random.default_rng(seed)
    t = np.arange(math.ceil(t0 * 8000), math.ceil(t1 * 8000)) / 8000.0 + 11e-6
    t = t[(t >= t0) & (t < t1)]
    ts = clock.latest(t)
    y = np.floor((motion(ts) + rng.normal(0.0, NOISE_M, len(ts))) / LSB_M) * LSB_M
    return STAMP0 + t, y, STAMP0 + ts


T_TD, T_LO = 0.30, 0.41  # a 110 ms contact
AFTER = (T_LO + 0.002, T_LO + 0.015)  # the flight after the analysis reads


def before_clock(clock: HoldClock, *, drift: float, drift_std: float, rate_std: float = 0.02):
    """The tracker's clock for the contact: a true sample at touch-down, the
    true rate there, the drift as given."""
    phase = float(clock.latest(np.array([T_TD]))[0])
    return ClockEstimate(
        True, clock.rate(phase), rate_std, STAMP0 + phase, 0.3e-6, "auto: 3 flight(s)",
        flights=3, drift_hz_per_s=drift, drift_std_hz_per_s=drift_std,
    )  # fmt: skip


def motion(t):
    return hip(t, T_TD, T_LO)


def timing_errors(estimate: ClockEstimate, clock: HoldClock) -> tuple[np.ndarray, np.ndarray]:
    """Each read inside the contact: (sample time error, s; whether the clock is sure of it)."""
    t, _, truth = reads(clock, T_TD, T_LO, motion)
    return estimate.sample_times(t) - truth, estimate.sure(t, 2.0)


@pytest.mark.parametrize(
    ("drift", "drift_std"),
    [(1.1 * DRIFT, 0.2 * DRIFT), (0.0, DRIFT)],
    ids=["drift known to 10 %", "drift unknown, bounded"],
)
def test_the_flight_after_pins_a_drifting_clock_inside_the_contact(drift, drift_std):
    clock = HoldClock(F0, DRIFT, t0=0.0123e-3)
    before = before_clock(clock, drift=drift, drift_std=drift_std)
    t, y, _ = reads(clock, *AFTER, motion, seed=1)
    pinned = across_contact(before, t, y, SETTINGS)
    assert pinned.source.endswith(", across the contact"), pinned.source
    assert pinned.warning is None
    error, sure = timing_errors(pinned, clock)
    # The reads it is sure of are each on their own internal sample, within
    # two of its stated standard uncertainties (13 ms of flight at 8 kHz
    # against a 10 kHz clock tell its phase to a uniform spread of 20 us).
    assert sure.mean() > 0.5
    assert pinned.time_std_s < 6e-6
    worst = np.abs(error[sure]).max()
    assert worst <= 2 * pinned.time_std_s, (worst, pinned.time_std_s)
    assert abs(pinned.drift_hz_per_s - DRIFT) <= 3 * pinned.drift_std_hz_per_s, (
        pinned.drift_hz_per_s, pinned.drift_std_hz_per_s,
    )  # fmt: skip
    if drift == 0.0:  # (the clock before alone is 17 us off at lift-off)
        unpinned, _ = timing_errors(before, clock)
        assert worst < 0.6 * np.abs(unpinned[sure]).max(), (worst, np.abs(unpinned[sure]).max())


def test_a_flight_after_that_disagrees_with_the_clock_before_is_said():
    # the tracker claims a steady clock to 0.02 Hz; the clock drifts
    clock = HoldClock(F0, DRIFT, t0=0.0123e-3)
    before = before_clock(clock, drift=0.0, drift_std=0.0)
    t, y, _ = reads(clock, *AFTER, motion, seed=1)
    moved = across_contact(before, t, y, SETTINGS)
    assert moved.source.endswith(MOVED), moved.source
    assert "moved within the contact" in moved.warning
    assert moved.phase_s == before.phase_s and moved.drift_hz_per_s == 0.0


def test_a_count_not_sure_across_the_contact_is_said():
    clock = HoldClock(F0, DRIFT, t0=0.0123e-3)
    before = before_clock(clock, drift=0.0, drift_std=10 * DRIFT)
    t, y, _ = reads(clock, *AFTER, motion, seed=1)
    moved = across_contact(before, t, y, SETTINGS)
    assert moved.source.endswith(MOVED), moved.source
    assert "cannot be counted across the contact" in moved.warning


@pytest.mark.parametrize(
    "after",
    [(AFTER[0], AFTER[0] + 0.004), (AFTER[0], AFTER[0])],
    ids=["4 ms of flight after", "no flight after"],
)
def test_a_flight_after_too_short_or_absent_leaves_the_clock_before(after):
    clock = HoldClock(F0, DRIFT, t0=0.0123e-3)
    before = before_clock(clock, drift=DRIFT, drift_std=0.1 * DRIFT)
    t, y, _ = reads(clock, *after, motion, seed=1)
    kept = across_contact(before, t, y, SETTINGS)
    assert ", flight after not read (" in kept.source, kept.source
    assert (kept.phase_s, kept.rate_hz, kept.drift_hz_per_s) == (
        before.phase_s, before.rate_hz, before.drift_hz_per_s,
    )  # fmt: skip


def test_a_steady_clock_is_not_pulled_by_one_short_noisy_flight():
    clock = HoldClock(F0, 0.0, t0=0.0123e-3)
    # tracked over many flights: its rate to 1 mHz, the tracker's random walk
    steady = before_clock(clock, drift=0.0, drift_std=0.0, rate_std=1e-3)
    steady = ClockEstimate(**{**steady.__dict__, "rate_walk_hz2_per_s": (1e-6 * F0) ** 2})
    t, y, _ = reads(clock, AFTER[0], AFTER[0] + 0.007, motion, seed=3)
    pinned = across_contact(steady, t, y, SETTINGS)
    assert pinned.source.endswith(", across the contact"), pinned.source
    inside = STAMP0 + np.linspace(T_TD, T_LO, 500)
    moved = np.abs(pinned.sample_times(inside) - steady.sample_times(inside))
    # (at most a read or two on a sample instant moves to its neighbour)
    assert np.count_nonzero(moved > 1e-9) <= 2
    slip = 0.5 * abs(pinned.drift_hz_per_s) * (T_LO - T_TD) ** 2 / F0
    assert slip < 0.02e-6, slip
    error, sure = timing_errors(pinned, clock)
    assert np.abs(error[sure]).max() < 0.5e-6


def bouncing(clock: HoldClock, n: int, seed: int = 0):
    """``n`` flights of 0.35 s (up and down), each followed by a 110 ms
    contact: each flight's reads."""
    flights = []
    for i in range(n):
        t_lo = 0.05 + i * 0.46  # the flight starts at a lift-off at 1.7 m/s
        t_td = t_lo + 2 * 1.7 / G

        def up(t, t_lo=t_lo):
            return 0.3 + 1.7 * (t - t_lo) - 0.5 * G * (t - t_lo) ** 2

        flights.append(reads(clock, t_lo + 0.002, t_td - 0.002, up, seed=seed + i)[:2])
    return flights


def test_the_tracker_measures_a_constant_drift_from_consecutive_flights():
    clock = HoldClock(F0, DRIFT, t0=0.0123e-3)
    tracker = EncoderClockTracker()
    for t, y in bouncing(clock, 5):
        tracker.observe(t, y)
    assert tracker.drift_std_hz_per_s < 0.2 * DRIFT
    assert abs(tracker.drift_hz_per_s - DRIFT) <= 3 * tracker.drift_std_hz_per_s, (
        tracker.drift_hz_per_s, tracker.drift_std_hz_per_s,
    )  # fmt: skip
    at = STAMP0 + 0.05 + 5 * 0.46 - 0.11
    estimate = tracker.estimate(at)
    true_rate = clock.rate(estimate.phase_s - STAMP0)
    assert abs(estimate.rate_hz - true_rate) <= 3 * estimate.rate_std_hz, (
        estimate.rate_hz, true_rate, estimate.rate_std_hz,
    )  # fmt: skip


def test_a_steady_clock_shows_no_drift():
    tracker = EncoderClockTracker()
    for t, y in bouncing(HoldClock(F0, 0.0, t0=0.0123e-3), 5):
        tracker.observe(t, y)
    assert tracker.losses == 0
    assert tracker.drift_hz_per_s == 0.0


def fast_stretch(clock: HoldClock):
    """30 ms of the fall onto the plate."""
    return reads(clock, T_TD - 0.03, T_TD, motion, seed=2)


def test_a_stretch_read_at_the_right_tracked_clock_is_read():
    clock = HoldClock(F0, 0.0, t0=0.0123e-3)
    t, y, truth = fast_stretch(clock)
    seg = measure_clock(t, y, rate_hz=F0, prior=(STAMP0 + clock.t0, F0), settings=SETTINGS)
    assert seg.hold is True, seg.reason
    d = (seg.phase_s - truth[-1]) * F0
    assert abs(d - round(d)) / F0 <= 3 * seg.phase_std_s + 0.3e-6


@pytest.mark.parametrize("rate_error", [0.01, -0.02])
def test_a_stretch_read_at_a_wrong_tracked_lattice_is_refused(rate_error):
    clock = HoldClock(F0, 0.0, t0=0.0123e-3)
    t, y, _ = fast_stretch(clock)
    wrong = F0 * (1 + rate_error)  # 3 to 6 periods slipped over the stretch
    seg = measure_clock(t, y, rate_hz=wrong, prior=(STAMP0 + clock.t0, wrong), settings=SETTINGS)
    assert seg.hold is None and seg.reason == NOT_READ, (seg.hold, seg.reason)


def test_reads_near_an_internal_sample_instant_are_not_sure():
    clock = ClockEstimate(True, 10e3, 0.0, STAMP0, 2e-6, "test")
    t = STAMP0 + np.array([1e-6, 3e-6, 5e-6, 50e-6, 95e-6, 97e-6, 99.5e-6, 103e-6])
    assert clock.sure(t, 2.0).tolist() == [False, False, True, True, True, False, False, False]
    plain = ClockEstimate(False, 0.0, 0.0, math.nan, math.nan, "none")
    assert plain.sure(t, 2.0).all()


def test_a_read_in_doubt_is_put_at_the_sample_its_neighbours_agree_with():
    # A 10 kHz hold whose true samples lie 0.5 us after the phase the clock
    # states (known to 0.5 us): a read 0.3 us after a stated instant truly
    # holds the sample before it, a period earlier, 0.17 mm higher at 1.7 m/s.
    true_phase, period = STAMP0 + 0.5e-6, 1e-4
    clock = ClockEstimate(True, 1e4, 0.0, STAMP0, 0.5e-6, "test")
    t = STAMP0 + np.arange(-12, 13) * 125e-6 + 0.3e-6
    truth = true_phase + np.floor((t - true_phase) / period) * period
    y = -1.7 * (truth - STAMP0) - 0.5 * 9.81 * (truth - STAMP0) ** 2
    stated = clock.sample_times(t)
    assert (np.abs(stated - truth) > 0.5 * period).sum() == 7  # a period late
    assert (~clock.sure(t, 2.0)).sum() == 7
    at, known = clock.resolved_times(t, y, 2.0)
    inner = slice(4, -4)  # (three sure reads either side of each in doubt)
    assert known[inner].all()
    assert np.abs(at - truth)[inner].max() < 1e-6  # (the phase's 0.5 us)
    # too few sure neighbours: not known, left at the stated sample
    assert not known[-1] and at[-1] == stated[-1]


def test_a_read_a_clock_off_beyond_its_uncertainty_put_a_period_off_is_put_right():
    # The clock claims its phase to 0.1 us but is 2 us early (a drift not
    # known yet): reads 0.5 to 1.5 us after a stated instant truly hold the
    # sample before it, a period earlier; the clock is sure of them.
    true_phase, period = STAMP0 + 2e-6, 1e-4
    clock = ClockEstimate(True, 1e4, 0.0, STAMP0, 0.1e-6, "test")
    t = STAMP0 + np.arange(-12, 13) * 125e-6 + 1e-6
    truth = true_phase + np.floor((t - true_phase) / period) * period
    y = -1.7 * (truth - STAMP0) - 0.5 * 9.81 * (truth - STAMP0) ** 2
    wrong = np.abs(clock.sample_times(t) - truth) > 0.5 * period
    assert wrong.sum() == 7 and clock.sure(t, 2.0)[wrong].all()
    at, known = clock.resolved_times(t, y, 2.0)
    inner = slice(4, -4)
    assert known.all()
    assert np.abs(at - truth)[inner].max() < 3e-6  # (the clock's 2 us)


def test_a_short_stretch_states_a_rate_uncertainty_that_holds_the_true_rate():
    # 25 ms of fall (the shortest flight read whole): the lattices that
    # assign its reads alike reach further than 1e-4 of the period; each
    # true rate lies within the uniform spread's bound of sqrt(3) stated
    # standard uncertainties
    for i in range(12):
        rate = 10.4e3 * (0.95 + 0.01 * i)
        clock = HoldClock(rate, 0.0, t0=1e-6 * (7 + 13 * i))
        t, y, _ = reads(clock, T_TD - 0.025, T_TD, motion, seed=i)
        seg = measure_clock(t, y, settings=SETTINGS)
        assert seg.hold is True, seg.reason
        assert abs(seg.rate_hz - rate) <= math.sqrt(3) * seg.rate_std_hz, (
            rate, seg.rate_hz, seg.rate_std_hz,
        )  # fmt: skip
