"""Sensor models (legdrop_sim.sensors) against the AS5311 and Uno ADC facts of legdrop_daq."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legdrop_daq import as5311
from legdrop_daq.contract import EncoderFlag, ForceFlag
from legdrop_daq.force_channel import ADC_MAX_COUNT, ForceCalibration
from legdrop_sim.sensors import EncoderModel, EncoderSampler, ForceModel

MPC = as5311.METRES_PER_COUNT
RATE = 8000.0


def read(model: EncoderModel, position, seconds: float, seed: int = 0, pieces: int = 1):
    sampler = EncoderSampler(model, np.random.default_rng(seed))
    t = np.arange(round(seconds * RATE)) / RATE
    values, flags = [], []
    for chunk in np.array_split(t, pieces):
        v, f = sampler.read(position, chunk)
        values.append(v)
        flags.append(f)
    return t, np.concatenate(values), np.concatenate(flags), sampler


def test_counts_of_0_488_um_wrap_every_2_mm_and_unwrap_across_many_pole_pairs():
    # 50 mm of travel back and forth: 25 pole pairs each way
    model = EncoderModel(noise_m=0.0, internal_rate_hz=0.0)
    position = lambda t: 0.30 + 0.025 * np.sin(2 * math.pi * 0.5 * t)  # noqa: E731
    t, value, flags, _ = read(model, position, 2.0)
    expected = np.floor(position(t) / MPC) * MPC  # the count below the true position
    np.testing.assert_allclose(value, expected, rtol=0, atol=1e-12)
    assert pytest.approx(0.488e-6, rel=1e-3) == MPC
    assert not flags.any()


def test_a_read_returns_the_chips_latest_internal_sample():
    model = EncoderModel(noise_m=0.0)
    v = 0.5  # m/s
    position = lambda t: 0.1 + v * t  # noqa: E731
    t, value, _, sampler = read(model, position, 0.05)
    rate = as5311.INTERNAL_RATE_HZ
    t_internal = sampler.phase_s + np.floor((t - sampler.phase_s) * rate) / rate
    np.testing.assert_allclose(value, np.floor(position(t_internal) / MPC) * MPC, atol=1e-12)
    lag = position(t) - value
    assert lag.max() <= v / rate + MPC + 1e-12  # at most one internal period and one count
    assert lag.min() >= 0.0


def test_noise_is_0_6_um_rms_per_internal_sample():
    model = EncoderModel(noise_m=0.6e-6, quantise=False)
    _, value, _, _ = read(model, lambda t: np.full(len(t), 0.2), 10.0, seed=3)
    # reads share an internal sample now and then; the spread is still the chip's
    assert np.std(value - 0.2) == pytest.approx(0.6e-6, rel=0.03)


def test_motion_faster_than_2_3_m_per_s_is_flagged_and_lags():
    model = EncoderModel(noise_m=0.0, quantise=False)

    # a ramp at 3 m/s for 10 ms, standing still before and after
    def position(t):
        return 0.5 - 3.0 * np.clip(t - 0.01, 0.0, 0.01)

    t, value, flags, _ = read(model, position, 0.04)
    fast = (flags.astype(int) & int(EncoderFlag.CORDIC_OVERFLOW)) != 0
    assert fast[(t > 0.0105) & (t < 0.0195)].all()
    assert not fast[t < 0.0099].any()
    # the output follows at the chip's limit, so it ends behind and then catches up
    lag = value - position(t)
    assert lag.max() == pytest.approx(0.7 * 0.01, rel=0.05)  # (3 - 2.3) m/s for 10 ms
    assert not fast[t > 0.035].any() and abs(lag[-1]) < 1e-12
    # just below the limit nothing is flagged
    t, value, flags, _ = read(model, lambda t: 0.5 - 2.2 * t, 0.02)
    assert not flags.any()


def test_reading_in_pieces_gives_what_reading_in_one_go_gives():
    model = EncoderModel(parity_error_rate=0.01)
    position = lambda t: 0.3 - 2.5 * np.clip(t - 0.1, 0, 0.05)  # noqa: E731 (over-speed too)
    _, one, f_one, _ = read(model, position, 0.3, seed=7)
    _, many, f_many, _ = read(model, position, 0.3, seed=7, pieces=37)
    np.testing.assert_array_equal(f_one, f_many)
    np.testing.assert_array_equal(np.isnan(one), np.isnan(many))
    np.testing.assert_allclose(one[~np.isnan(one)], many[~np.isnan(many)], rtol=0, atol=0)


def test_parity_errors_are_flagged_without_a_value_and_do_not_break_the_unwrap():
    model = EncoderModel(noise_m=0.0, internal_rate_hz=0.0, parity_error_rate=0.05)
    position = lambda t: 0.3 + 0.01 * t  # noqa: E731 (5 pole pairs in 1 s)
    t, value, flags, _ = read(model, position, 1.0, seed=2)
    bad = flags == float(EncoderFlag.PARITY_ERROR)
    assert bad.mean() == pytest.approx(0.05, abs=0.01)
    assert np.isnan(value[bad]).all()
    np.testing.assert_allclose(value[~bad], np.floor(position(t[~bad]) / MPC) * MPC, atol=1e-12)


def test_force_channel_quantises_with_the_bridge_calibration_and_flags_the_rails():
    cal = ForceCalibration(newtons_per_volt=20.0, zero_n=5.0)
    model = ForceModel(amplifier=cal, noise_n=0.0)
    force = np.linspace(-20.0, 120.0, 3001)
    value, flags = model.read(force, np.random.default_rng(0))
    counts = np.clip(np.floor((force + 5.0) / 20.0 * 1024 / 5.0), 0, ADC_MAX_COUNT)
    np.testing.assert_allclose(value, counts * 20.0 * 5.0 / 1024 - 5.0, atol=1e-12)
    rail = (counts == 0) | (counts == ADC_MAX_COUNT)
    np.testing.assert_array_equal(flags == float(ForceFlag.SATURATED), rail)
    assert value.min() == pytest.approx(-5.0) and value.max() < 95.0


def test_force_noise_and_a_miscalibrated_bridge():
    amplifier = ForceCalibration(newtons_per_volt=20.0, zero_n=5.0)
    model = ForceModel(amplifier=amplifier, noise_n=0.5, quantise=False)
    value, _ = model.read(np.full(100000, 10.0), np.random.default_rng(1))
    assert np.std(value) == pytest.approx(0.5, rel=0.02)
    assert np.mean(value) == pytest.approx(10.0, abs=0.01)
    # the bridge believes 10 % more gain than the amplifier has: it reads 10 % high
    bridge = ForceCalibration(newtons_per_volt=22.0, zero_n=5.5)
    wrong = ForceModel(amplifier=amplifier, bridge=bridge, noise_n=0.0, quantise=False)
    value, _ = wrong.read(np.array([10.0]), np.random.default_rng(1))
    assert value[0] == pytest.approx(11.0)
