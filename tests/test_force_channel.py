"""Counts <-> newtons of the force channel."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_daq.force_channel import ADC_MAX_COUNT, ForceCalibration


def test_counts_to_newtons_by_hand():
    cal = ForceCalibration(newtons_per_volt=20.0, zero_n=1.5, adc_reference_v=5.0)
    # 512 counts = 2.5 V = 50 N, minus the 1.5 N zero
    assert cal.to_newtons(512) == pytest.approx(48.5)
    assert cal.newtons_per_count == pytest.approx(20.0 * 5.0 / 1024)


def test_to_counts_is_the_adc_of_the_force_and_inverts_within_one_count():
    cal = ForceCalibration(newtons_per_volt=40.0, zero_n=-2.0)
    force = np.linspace(5.0, 150.0, 1000)
    counts = cal.to_counts(force)
    back = cal.to_newtons(counts)
    assert np.all(back <= force + 1e-9)
    assert np.all(force - back < cal.newtons_per_count + 1e-9)


def test_forces_beyond_the_rails_clip_and_are_flagged():
    cal = ForceCalibration(newtons_per_volt=40.0)
    counts = cal.to_counts([-10.0, 0.0, 100.0, 1e6])
    assert counts.tolist()[0] == 0
    assert counts.tolist()[-1] == ADC_MAX_COUNT
    assert cal.at_rail(counts).tolist() == [True, True, False, True]


@pytest.mark.parametrize(
    "kwargs",
    [{"newtons_per_volt": 0.0}, {"newtons_per_volt": float("nan")},
     {"newtons_per_volt": 1.0, "adc_reference_v": 0.0}],
)  # fmt: skip
def test_bad_calibration_is_refused(kwargs):
    with pytest.raises(ValueError, match="force calibration"):
        ForceCalibration(**kwargs)
