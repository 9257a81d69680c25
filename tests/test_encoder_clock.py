"""The encoder's internal clock found in the data (legdrop_analysis.encoder_clock,
clock_tracker), on drops whose sensor model is written here and in
tests/analytic_drops.py (not the simulator's): whether positions are
internal samples, the clock's rate and phase, a drifting clock followed
over a recording, and the energies with the analysis told nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from analytic_drops import (
    G,
    Leg,
    Sensors,
    drop_sequence,
    feed,
    internal_sample_times,
    sample,
    slow_press_sequence,
)

from legdrop_analysis.clock_tracker import EncoderClockTracker
from legdrop_analysis.encoder_clock import measure_clock
from legdrop_analysis.segmentation import WARN, AnalysisSettings, DropAnalyser, SettingsError
from legdrop_daq.contract import STAMP, VALUE

STAMP0 = 1.7e9
NOMINAL = 10.4e3
RATES = {"10.4 kHz": NOMINAL, "8 % slow": 0.92 * NOMINAL, "8 % fast": 1.08 * NOMINAL}
CLEAN = dict(encoder_noise_m=0.0, encoder_lsb_m=0.0, force_noise_n=0.0, force_lsb_n=0.0)


def _flight(rate_hz: float, *, jitter_s: float = 0.0, phase_s: float = 23e-6, seed: int = 1):
    """Reads of a 14 cm free fall (0.6 um noise, 0.49 um counts): the last
    0.15 s before touch-down, and the true sample time of each read."""
    rng = np.random.default_rng(seed)
    t_read = np.sort(np.arange(0.0, 0.169, 1 / 8000) + rng.normal(0, jitter_s, 1352))
    sensors = Sensors(encoder_internal_rate_hz=rate_hz, encoder_internal_phase_s=phase_s)
    t_sample = internal_sample_times(t_read, sensors) if rate_hz else t_read
    y = 0.4 - 0.5 * G * t_sample**2 + rng.normal(0, 0.6e-6, len(t_read))
    y = np.floor(y / (2e-3 / 4096)) * (2e-3 / 4096)
    return STAMP0 + t_read, y, STAMP0 + t_sample


def _phase_error(phase_s: float, t_sample: np.ndarray, rate_hz: float) -> float:
    """How far a found internal sample time lies from the true clock's
    nearest sample (s)."""
    k = int(np.argmin(np.abs(t_sample - phase_s)))
    d = phase_s - t_sample[k]
    period = 1 / rate_hz
    return d - round(d / period) * period


@pytest.mark.parametrize("rate", RATES.values(), ids=RATES.keys())
@pytest.mark.parametrize("jitter_s", [0.0, 3e-6], ids=["reads on time", "reads jitter 3 us"])
def test_a_flight_shows_the_hold_its_rate_and_phase(rate, jitter_s):
    t, y, t_sample = _flight(rate, jitter_s=jitter_s)
    seg = measure_clock(t, y)
    assert seg.hold is True, seg.reason
    # The rate and the phase are bounded by the lattices that assign the
    # reads alike (a uniform spread: sqrt(3) standard uncertainties).
    assert abs(seg.rate_hz - rate) <= math.sqrt(3) * seg.rate_std_hz + 1e-3
    assert abs(_phase_error(seg.phase_s, t_sample, rate)) <= (
        math.sqrt(3) * seg.phase_std_s + 0.3e-6  # (stamps near 1.7e9 s: 0.24 us steps)
    )
    assert seg.noise_m == pytest.approx(0.6e-6, rel=0.25)
    # the worst case: reads on time at 8 kHz against exactly 10.4 kHz repeat
    # every 10 reads, which leaves the phase a tenth of a period to lie in
    # (and the stamps' 0.24 us steps either side)
    assert seg.phase_std_s <= (0.1 / rate + 0.5e-6) / math.sqrt(12) * 1.05


def test_reads_without_a_hold_are_said_to_have_none():
    t, y, _ = _flight(0.0)
    seg = measure_clock(t, y)
    assert seg.hold is False
    assert seg.noise_m == pytest.approx(0.6e-6, rel=0.25)


def test_a_slow_motion_cannot_tell():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.5, 1 / 8000)
    sensors = Sensors(encoder_internal_rate_hz=NOMINAL)
    y = 0.3 - 0.02 * internal_sample_times(t, sensors) + rng.normal(0, 0.6e-6, len(t))
    seg = measure_clock(STAMP0 + t, y)
    assert seg.hold is None and "faster than" in seg.reason


def test_a_forced_rate_is_kept_and_the_phase_found():
    t, y, t_sample = _flight(0.95 * NOMINAL, jitter_s=3e-6)
    seg = measure_clock(t, y, rate_hz=0.95 * NOMINAL)
    assert seg.hold is True and seg.rate_hz == pytest.approx(0.95 * NOMINAL, rel=1e-12)
    assert abs(_phase_error(seg.phase_s, t_sample, 0.95 * NOMINAL)) <= (
        math.sqrt(3) * seg.phase_std_s + 0.3e-6
    )


def _campaign(leg: Leg, sensors: Sensors, *, drops: int = 4, bounces: int = 1, seed: int = 0):
    seq = drop_sequence(leg, drops=drops, bounces=bounces)
    encoder, force = sample(seq, sensors, np.random.default_rng(seed))
    return seq, encoder, force


def test_the_tracker_follows_a_drifting_clock_across_a_recording():
    # 95 % of nominal, drifting by 2 ppm a second: 60 ppm over the recording,
    # ten times what one flight pins the rate to
    rate0, drift = 0.95 * NOMINAL, 2e-6
    sensors = Sensors(encoder_internal_rate_hz=rate0, encoder_internal_drift_per_s=drift)
    seq, encoder, force = _campaign(Leg(k=2000.0, d=10.0, f0=1.5), sensors, drops=10)
    analyser = DropAnalyser(AnalysisSettings())
    results = feed(analyser, encoder, force)
    assert len(results) == len(seq.truths)
    for result in results:
        f = result.figures
        t = f["t_touch_down_s"] - STAMP0
        true_rate = rate0 * (1 + drift * (t - sensors.encoder_internal_phase_s))
        assert f["encoder_clock_from"].startswith("auto: "), f["encoder_clock_from"]
        assert (
            abs(f["encoder_internal_rate_hz"] - true_rate)
            <= 3 * f["encoder_internal_rate_std_hz"] + 0.01
        ), (t, f["encoder_internal_rate_hz"], true_rate)
        # the phase at touch-down, against the true clock's samples there
        near = np.linspace(t - 0.01, t, 200)
        samples = internal_sample_times(near, sensors) + STAMP0
        error = _phase_error(f["encoder_clock_phase_s"], samples, true_rate)
        assert abs(error) <= 3 * f["encoder_clock_phase_std_s"] + 0.3e-6, (t, error)
    tracker = analyser.timing.clock
    assert tracker.losses == 0 and tracker.connected + tracker.skipped == len(results)
    # the phase-connected flights pin the rate far better than one does
    assert (
        results[-1].figures["encoder_internal_rate_std_hz"]
        < 0.2 * (results[0].figures["encoder_internal_rate_std_hz"])
    )


def _energy_errors(leg: Leg, sensors: Sensors, **settings):
    seq, encoder, force = _campaign(leg, sensors)
    results = feed(DropAnalyser(AnalysisSettings(**settings)), encoder, force)
    first = [r for r in results if r.bounce == 0]
    truths = [tr for tr in seq.truths if tr.bounce == 0]
    assert len(first) == len(truths), [r.message for r in results]
    got = np.array([r.figures["e_effective_j"] for r in first])
    true = np.array([tr.energy for tr in truths])
    return got - true, true, first


LEGS = {
    "friction": Leg(k=2000.0, f0=1.5),
    "viscous": Leg(k=2000.0, d=10.0, f0=0.5),
    "strongly damped": Leg(k=2000.0, d=30.0, f0=1.5),
}
ENCODERS = {"no hold": 0.0, **RATES}


@pytest.mark.parametrize("leg", LEGS.values(), ids=LEGS.keys())
@pytest.mark.parametrize("rate", ENCODERS.values(), ids=ENCODERS.keys())
def test_told_nothing_every_first_contact_is_right_whatever_the_encoders_clock(leg, rate):
    # noise-free, massless foot (a point mass on its leg), a force that steps
    # at touch-down; the truth from the energy balance of the mass
    sensors = Sensors(encoder_internal_rate_hz=rate, **CLEAN)
    errors, true, first = _energy_errors(leg, sensors)
    assert np.all(np.abs(errors) <= np.maximum(0.01 * true, 1.5e-3)), errors
    for r in first:
        assert r.level != WARN, r.message
        expected = "auto: no sample-and-hold" if rate == 0 else "auto: "
        assert r.figures["encoder_clock_from"].startswith(expected)


def test_the_first_slow_press_without_a_flight_says_so():
    # lowered by hand at 3 cm/s from the start: no motion fast enough to
    # read the clock from before the first contact
    seq = slow_press_sequence(Leg(k=2000.0, d=10.0, f0=1.5), presses=1)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(4))
    (result,) = feed(DropAnalyser(AnalysisSettings()), encoder, force)
    assert result.level == WARN
    assert "internal clock is not measured yet" in result.message
    assert result.figures["encoder_clock_from"].startswith("assumed")
    # the positions' time is then uncertain by a uniform age over a period
    assert result.figures["encoder_clock_phase_std_s"] == pytest.approx(1 / NOMINAL / math.sqrt(12))


def test_forced_and_none_are_said():
    sensors = Sensors(encoder_internal_rate_hz=NOMINAL)
    _, encoder, force = _campaign(Leg(k=2000.0, d=10.0), sensors, drops=1, bounces=0)
    (forced,) = feed(
        DropAnalyser(AnalysisSettings(encoder_internal_rate_hz=NOMINAL)), encoder, force
    )
    assert forced.figures["encoder_clock_from"] == "forced: 1 flight(s)"
    assert forced.figures["encoder_internal_rate_hz"] == NOMINAL
    (none,) = feed(DropAnalyser(AnalysisSettings(encoder_internal_rate_hz=0)), encoder, force)
    assert none.figures["encoder_clock_from"] == "none"
    assert none.figures["encoder_internal_rate_hz"] is None


@pytest.mark.parametrize(
    ("value", "expected"),
    [("auto", "auto"), ("AUTO", "auto"), (9900, 9900.0), ("9900.5", 9900.5), (0, 0.0)],
)
def test_the_setting_takes_auto_or_a_number(value, expected):
    assert AnalysisSettings(encoder_internal_rate_hz=value).encoder_internal_rate_hz == expected


@pytest.mark.parametrize("value", ["fast", -1.0, True, math.nan])
def test_a_bad_rate_setting_is_named(value):
    with pytest.raises(SettingsError, match="encoder_internal_rate_hz"):
        AnalysisSettings(encoder_internal_rate_hz=value)


def test_the_node_parameter_is_a_string_or_a_number():
    from legdrop_analysis.nodes.analysis_node import _PARAMETERS, settings_from_parameters

    values = {name: default for name, (default, _, _) in _PARAMETERS.items()}
    assert values["encoder_internal_rate_hz"] == "auto"
    for given, expected in (("auto", "auto"), (9900, 9900.0), (9900.0, 9900.0), (0, 0.0)):
        values["encoder_internal_rate_hz"] = given
        assert settings_from_parameters(values).encoder_internal_rate_hz == expected
    for bad in (True, [1.0], "fast"):
        values["encoder_internal_rate_hz"] = bad
        with pytest.raises(ValueError, match="encoder_internal_rate_hz"):
            settings_from_parameters(values)


def test_the_command_line_takes_auto_or_a_number_and_refuses_the_rest(capsys):
    from legdrop_analysis.analyze import build_parser, main, settings_from

    parser = build_parser()
    for given, expected in (("auto", "auto"), ("9900", 9900.0), ("0", 0.0)):
        args = parser.parse_args(["bag", "--encoder-internal-rate-hz", given])
        assert settings_from(args).encoder_internal_rate_hz == expected
    assert settings_from(parser.parse_args(["bag"])).encoder_internal_rate_hz == "auto"
    assert main(["bag", "--encoder-internal-rate-hz", "fast"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "encoder_internal_rate_hz" in err[0]


def test_a_tracker_reset_by_a_new_setting_starts_afresh():
    tracker = EncoderClockTracker("auto")
    t, y, _ = _flight(NOMINAL)
    tracker.observe(t, y)
    assert tracker.estimate(float(t[-1])).source == "auto: 1 flight(s)"
    forced = EncoderClockTracker(0.0)
    assert forced.observe(t, y) is None
    assert forced.estimate(float(t[-1])).source == "none"


def test_stamps_and_values_of_the_sensor_model_are_consistent():
    # the sensor model itself: a read returns the latest sample not after it
    sensors = Sensors(encoder_internal_rate_hz=9000.0, encoder_internal_drift_per_s=1e-5)
    t = np.linspace(0.0, 50.0, 100001)
    s = internal_sample_times(t, sensors)
    assert np.all(s <= t + 1e-12) and np.all(t - s < 1 / 9000 * 1.001)
    seq = drop_sequence(Leg(), drops=1, bounces=0)
    encoder, _ = sample(seq, sensors)
    assert np.all(np.diff(encoder[:, STAMP]) > 0) and np.isfinite(encoder[:, VALUE]).all()
