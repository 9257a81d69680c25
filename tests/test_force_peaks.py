"""legdrop/force/wrench keeps the peaks: legdrop_daq.force.peaks on plain arrays."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_daq.force.peaks import PeakKeeper


def rows(t, f):
    t = np.asarray(t, dtype=float)
    out = np.zeros((len(t), 4))
    out[:, 0] = np.arange(len(t))
    out[:, 1] = t
    out[:, 2] = f
    return out


def test_each_window_gives_its_sample_of_largest_magnitude_at_its_stamp():
    # 1 kHz samples, 100 Hz windows: [0, 10) ms, [10, 20) ms, ...
    t = 1000.0 + np.arange(30) * 1e-3
    f = np.zeros(30)
    f[3], f[7] = 5.0, -8.0  # window 1: the negative one is larger
    f[12] = 21.8  # window 2: a 1 ms impact
    f[25] = 3.0
    keeper = PeakKeeper(100.0)
    out = keeper.add(rows(t, f)) + keeper.flush()
    assert out == [(t[7], -8.0), (t[12], 21.8), (t[25], 3.0)]


def test_the_peaks_do_not_depend_on_how_the_samples_are_batched():
    rng = np.random.default_rng(2)
    t = 50.0 + np.arange(2000) * 1e-3 + rng.normal(0, 20e-6, 2000)
    f = rng.normal(0, 1, 2000) + 40.0 * np.exp(-(((t - 50.8) / 0.004) ** 2))
    table = rows(t, f)
    whole = PeakKeeper(100.0)
    reference = whole.add(table) + whole.flush()
    cuts = np.sort(rng.choice(np.arange(1, 2000), 150, replace=False))
    pieces = PeakKeeper(100.0)
    got = []
    for part in np.split(table, cuts):
        got += pieces.add(part)
    got += pieces.flush()
    assert got == reference
    assert len(reference) == 200  # 2 s of 100 Hz windows
    # the impact's peak is there, not a neighbour's mean
    assert max(v for _, v in reference) == pytest.approx(f.max())


def test_at_the_sample_rate_every_sample_passes_and_non_finite_ones_do_not():
    t = np.arange(5) * 1e-3
    f = np.array([1.0, np.nan, 3.0, -4.0, 5.0])
    keeper = PeakKeeper(1000.0)
    assert keeper.add(rows(t, f)) == [(0.0, 1.0), (0.002, 3.0), (0.003, -4.0), (0.004, 5.0)]
    assert keeper.flush() == []


def test_a_paused_stream_flushes_its_last_window_only_once_it_is_over():
    keeper = PeakKeeper(100.0)
    assert keeper.add(rows([2.001, 2.004], [1.0, 2.0])) == []
    assert keeper.flush(before_s=2.005) == []  # the window runs to 2.010
    assert keeper.flush(before_s=2.010) == [(2.004, 2.0)]
    assert keeper.flush() == []


def test_a_rate_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="> 0"):
        PeakKeeper(0.0)
