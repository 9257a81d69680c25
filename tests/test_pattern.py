"""The test pattern generator: batches without drift, loss or overlap."""

from __future__ import annotations

import math

import numpy as np

from legdrop_daq.contract import ENCODER, FORCE
from legdrop_sim.pattern import PatternSource, encoder_pattern, force_pattern


def test_batches_cover_every_index_once_whatever_the_tick_times():
    source = PatternSource(ENCODER, 8000.0, t0=50.0)
    rng = np.random.default_rng(3)
    now, tables = 50.0, []
    for _ in range(500):
        now += rng.uniform(0.0, 0.03)  # late and early timer ticks
        tables.append(source.due(now))
    index = np.concatenate([t[:, 0] for t in tables])
    assert np.array_equal(index, np.arange(len(index)))
    assert len(index) == math.floor((now - 50.0) * 8000.0) + 1


def test_limit_stops_the_stream_at_exactly_that_many_samples():
    source = PatternSource(FORCE, 1000.0, t0=0.0)
    assert len(source.due(10.0, limit=3000)) == 3000
    assert len(source.due(20.0, limit=3000)) == 0


def test_tables_follow_the_contract_and_the_documented_pattern():
    source = PatternSource(ENCODER, 8000.0, t0=7.0)
    table = source.table(990, 1010)
    ENCODER.check(table)
    assert np.array_equal(table[:, 1], 7.0 + np.arange(990, 1010) / 8000.0)
    # position 0.30 + 0.02 sin(2 pi 0.5 t): at t = 0.125 s (index 1000) sin(pi/8)
    assert table[10, 2] == 0.30 + 0.02 * math.sin(math.pi / 8.0)
    assert table[9, 3] == 64.0  # index 999: LATE
    assert np.count_nonzero(table[:, 3]) == 1


def test_force_pattern_is_a_half_wave_on_an_offset_with_saturation_marks():
    index = np.arange(0, 2000)
    force, flags = force_pattern(index, 1000.0)
    assert force.min() == 4.0  # the negative half wave is cut
    assert math.isclose(force.max(), 24.0)  # 4 + 20 at t = 0.5 s
    assert np.flatnonzero(flags).tolist() == [499, 999, 1499, 1999]
    position, _ = encoder_pattern(index, 8000.0)
    assert position[0] == 0.30
