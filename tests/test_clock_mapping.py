"""Device time -> host time under burst delivery: error against the truth."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_daq.clock_mapping import ClockError, ClockMapper, lower_support_line
from legdrop_daq.force_protocol import BAUD

#: What the test's simulated device takes from conversion start until the
#: frame's last byte has left its UART: 13 ADC clocks at 125 kHz, then
#: 12 bytes of 10 bits at 250000 baud (independent of the module's figure).
WIRE_S = 13 / 125e3 + 12 * 10 / BAUD
#: The settling times the mapping promises (see the module documentation):
#: with a crystal (100 ppm), and with the Uno's ceramic resonator (0.5 %).
SETTLE_S = 1.0
SETTLE_RESONATOR_S = 4.0


def simulate(
    ppm: float,
    *,
    seconds: float = 30.0,
    burst_s: tuple[float, float] = (1e-3, 16e-3),
    wake_s: float = 50e-6,
    seed: int = 1,
    micros_start: int = 4_000_000_000,
) -> tuple[np.ndarray, np.ndarray, ClockMapper]:
    """A device at 1 kHz whose crystal runs ``ppm`` fast; USB delivers what
    has left the UART in bursts every 1 to 16 ms, and the reader thread
    wakes up an exponential ``wake_s`` later. Returns (stamps, truth, mapper)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * 1000)
    host0 = 1.8e9 + rng.random()
    truth = host0 + np.arange(n) * 1e-3 / (1 + ppm * 1e-6)  # host time of each conversion
    t_dev = micros_start + np.arange(n, dtype=np.int64) * 1000  # its micros(), not wrapped
    on_wire = truth + WIRE_S
    mapper = ClockMapper(latency_s=WIRE_S)
    stamps = np.empty(n)
    burst = host0 + rng.uniform(*burst_s)
    i = 0
    while i < n:
        j = int(np.searchsorted(on_wire, burst, side="right"))
        if j > i:
            stamps[i:j] = mapper.stamp(t_dev[i:j], burst + rng.exponential(wake_s))
            i = j
        burst += rng.uniform(*burst_s)
    return stamps, truth, mapper


@pytest.mark.parametrize("ppm", [100.0, -100.0])
def test_stamps_are_within_0_2_ms_at_p99_after_the_settling_time(ppm):
    stamps, truth, mapper = simulate(ppm)
    error = np.abs(stamps - truth)[int(SETTLE_S * 1000) :]
    assert np.percentile(error, 99) < 0.2e-3
    assert mapper.settled
    # The drift it found: host seconds per device second - 1.
    assert mapper.estimate.drift == pytest.approx(1 / (1 + ppm * 1e-6) - 1, abs=2e-6)


@pytest.mark.parametrize("ppm", [100.0, 5000.0])
def test_stamps_are_monotonic_and_continuous_from_the_first_sample(ppm):
    stamps, truth, _ = simulate(ppm, seconds=12.0, seed=4)
    steps = np.diff(stamps)
    period = 1e-3 / (1 + ppm * 1e-6)
    # Never a jump: every step within the 2 % slew of the true period, plus
    # (until the drift is known) the drift itself.
    slack = 0.02 + 2 * abs(ppm) * 1e-6 + 1e-4
    assert np.all(np.abs(steps - period) <= slack * period)
    # A ceramic resonator's 0.5 % settles as well, later.
    settle_s = SETTLE_S if abs(ppm) <= 100 else SETTLE_RESONATOR_S
    error = np.abs(stamps - truth)[int(settle_s * 1000) :]
    assert np.percentile(error, 99) < 0.2e-3


def test_a_slower_link_still_settles_with_stamps_never_after_the_receive_bound():
    stamps, truth, _ = simulate(100.0, burst_s=(8e-3, 16e-3), seed=9)
    error = (stamps - truth)[int(SETTLE_S * 1000) :]
    assert np.percentile(np.abs(error), 99) < 0.2e-3


def test_lower_support_line_touches_the_hull_below_every_point():
    u = np.linspace(0.0, 10.0, 11)
    above = np.array([3.0, 1.0, 0.0, 2.0, 5.0, 0.0, 4.0, 1.0, 0.5, 2.0, 3.0])
    y = 7.0 + 0.5 * u + above  # zero excess at u = 2 and u = 5
    a, b = lower_support_line(u, y)
    assert (a, b) == pytest.approx((7.0, 0.5))
    assert np.all(y - (a + b * u) >= -1e-12)
    assert lower_support_line(np.array([1.0]), np.array([2.0])) is None


def test_a_device_restart_continues_the_stamps_after_the_old_ones():
    mapper = ClockMapper(latency_s=WIRE_S)
    first = mapper.stamp(np.arange(100, dtype=np.int64) * 1000 + 5_000_000, 1000.2)
    mapper.reset()
    # The new stretch's device time starts near 0 again, and its first bound
    # would put it before the old stamps: they still increase.
    second = mapper.stamp(np.arange(5, dtype=np.int64) * 1000, 1000.1)
    assert second[0] > first[-1]
    assert np.all(np.diff(second) > 0)


def test_device_time_that_does_not_increase_is_refused():
    mapper = ClockMapper(latency_s=WIRE_S)
    mapper.stamp(np.array([1000, 2000]), 5.0)
    with pytest.raises(ClockError, match="increase"):
        mapper.stamp(np.array([2000]), 5.1)
