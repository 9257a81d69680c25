"""Drops whose samples are incomplete say so and stay out of the composition.

A contact (from the flight before touch-down to lift-off and the
look-ahead) that lost samples, or holds flagged unusable or out-of-order
ones, is WARN with what and how many milliseconds; the composition, the
envelopes and the plots leave it out unless told to take it in (setting
include_flagged, ``legdrop-analyze --include-flagged``), and each
composition row says how many it left out and why. Tables and bags from
tests/analytic_drops.py, the simulator for the slow drop that loses 2.1 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, drop_sequence, feed, sample
from bag_tools import write_bag

from legdrop_analysis.composition import compose
from legdrop_analysis.segmentation import WARN, AnalysisSettings, DropAnalyser
from legdrop_daq.contract import FLAGS, STAMP, Condition, EncoderFlag
from legdrop_sim.campaign import simulate_campaign

STAMP0 = 1.7e9
BIN = Path(sys.executable).parent
LEG = Leg(k=2000.0, d=10.0, f0=1.5)
CONDITION = Condition(setup="hydraulic", drop="free", mass_kg=0.408, height_m=0.14)


@pytest.fixture(scope="module")
def drops():
    """Four free drops without a bounce: the truths and the two tables."""
    seq = drop_sequence(LEG, drops=4, bounces=0)
    encoder, force = sample(seq, Sensors(), np.random.default_rng(7))
    return seq, encoder, force


def _inside(table: np.ndarray, truth, start: float, length_s: float) -> np.ndarray:
    """Rows of ``table`` in ``length_s`` from ``start`` (a fraction of the
    contact, 0 = touch-down, 1 = lift-off)."""
    t = table[:, STAMP] - STAMP0
    t0 = truth.t_td + start * (truth.t_lo - truth.t_td)
    return (t >= t0) & (t < t0 + length_s)


def _analyse(encoder, force, **settings):
    analyser = DropAnalyser(AnalysisSettings(setup="hydraulic", **settings))
    analyser.set_condition(CONDITION)
    return feed(analyser, encoder, force)


def test_a_contact_that_lost_40_ms_of_force_is_warned_and_left_out(drops):
    seq, encoder, force = drops
    cut = ~_inside(force, seq.truths[1], 0.2, 0.040)
    results = _analyse(encoder, force[cut])
    assert len(results) == 4
    hit = results[1]
    assert hit.level == WARN
    assert "force 40 lost in 1 gap(s) (40.0 ms)" in hit.message
    assert hit.figures["samples_complete"] is False
    assert hit.figures["force_lost_ms"] == pytest.approx(40.0)
    assert all(r.figures["samples_complete"] for i, r in enumerate(results) if i != 1)
    (row,) = compose(results)
    assert row.e_effective.n == 3
    assert row.as_dict()["left_out_n"] == 1
    assert "drop 2 (free): force 40 lost" in row.as_dict()["left_out_why"][0]
    # the mean is that of the other three drops
    others = [results[i].figures["e_effective_j"] for i in (0, 2, 3)]
    assert row.e_effective.mean == pytest.approx(np.mean(others))
    # told to take it in
    (taken,) = compose(results, include_flagged=True)
    assert taken.e_effective.n == 4 and taken.left_out == []


def test_a_contact_that_lost_10_ms_of_encoder_is_warned(drops):
    seq, encoder, force = drops
    cut = ~_inside(encoder, seq.truths[2], 0.3, 0.010)
    results = _analyse(encoder[cut], force)
    hit = results[2]
    assert hit.level == WARN
    assert "encoder 80 lost in 1 gap(s) (10.0 ms)" in hit.message
    assert hit.figures["encoder_lost_ms"] == pytest.approx(10.0)
    assert compose(results)[0].e_effective.n == 3


def test_flagged_and_out_of_order_samples_count_too(drops):
    seq, encoder, force = drops
    encoder = encoder.copy()
    encoder[_inside(encoder, seq.truths[0], 0.5, 0.010), FLAGS] = float(EncoderFlag.PARITY_ERROR)
    # a force batch that came twice during the third contact
    again = _inside(force, seq.truths[2], 0.1, 0.010)
    index = int(np.flatnonzero(again)[-1]) + 1
    force = np.concatenate((force[:index], force[again], force[index:]))
    results = _analyse(encoder, force)
    assert "encoder 80 flagged unusable (10.0 ms)" in results[0].message
    assert "force 10 repeated or out of order" in results[2].message
    assert not results[0].figures["samples_complete"] and not results[2].figures["samples_complete"]
    assert results[1].figures["samples_complete"] and results[3].figures["samples_complete"]
    row = compose(results)[0]
    assert row.e_effective.n == 2 and len(row.left_out) == 2


def test_a_loss_in_the_flight_just_before_touch_down_counts(drops):
    # the onset fit reads the last flight samples: losing 5 ms of them matters
    seq, encoder, force = drops
    t = encoder[:, STAMP] - STAMP0
    td = seq.truths[3].t_td
    cut = ~((t > td - 0.007) & (t < td - 0.002))
    results = _analyse(encoder[cut], force)
    assert "encoder 40 lost" in results[3].message
    # far from any contact (the hold before a drop) nothing is said
    cut = ~((t > seq.truths[3].t_td - 0.3) & (t < seq.truths[3].t_td - 0.29))
    results = _analyse(encoder[cut], force)
    assert all(r.figures["samples_complete"] for r in results)


def test_the_setting_keeps_the_drop_in_and_says_so(drops):
    seq, encoder, force = drops
    cut = ~_inside(force, seq.truths[1], 0.2, 0.040)
    results = _analyse(encoder, force[cut], include_flagged=True)
    assert "kept in the composition" in results[1].message
    assert results[1].level == WARN  # WARN either way


def test_a_slow_drop_that_lost_2_1_s_of_force_stays_out_of_e_cfriction():
    # The loss seen on a busy machine: 2.1 s of the force stream inside a
    # slow drop of the simulated bench; the other slow drops make E_cfriction.
    free = simulate_campaign("spring_only", "free", trials=2, height_m=0.14, seed=1)
    slow = simulate_campaign("spring_only", "slow", trials=3, height_m=None, seed=2)
    shift = free.duration_s + 1.0
    results = []
    analyser = DropAnalyser(AnalysisSettings(setup="spring_only"))
    results += feed(analyser, free.encoder_table(STAMP0), free.force_table(STAMP0))
    truth = slow.drops[1]
    encoder, force = slow.encoder_table(STAMP0 + shift), slow.force_table(STAMP0 + shift)
    t = force[:, STAMP] - STAMP0 - shift
    t0 = truth.t_touch_down_s + 0.3
    lost = (t >= t0) & (t < t0 + 2.1)
    index_shift = int(free.force_table(STAMP0)[-1, 0]) + 1
    encoder[:, 0] += int(free.encoder_table(STAMP0)[-1, 0]) + 1
    force[:, 0] += index_shift
    analyser.set_condition(slow.condition)
    results += feed(analyser, encoder, force[~lost])
    slow_results = [r for r in results if r.figures["mode"] == "slow" and r.bounce == 0]
    assert len(slow_results) == 3
    hit = slow_results[1]
    assert hit.level == WARN and "force 2100 lost in 1 gap(s) (2100.0 ms)" in hit.message
    (row,) = compose(results)
    assert row.e_cfriction.n == 2 and row.as_dict()["left_out_n"] == 1
    # E_cfriction from the two whole slow drops, against the simulator's truth
    friction = np.mean([d.e_cfriction_j for d in free.drops])
    assert row.e_cfriction.mean == pytest.approx(friction, abs=2e-3)
    (taken,) = compose(results, include_flagged=True)
    assert taken.e_cfriction.n == 3


def _legdrop_analyze(*args: str) -> dict:
    done = subprocess.run(
        [str(BIN / "legdrop-analyze"), *args, "--json"],
        capture_output=True, text=True, env=dict(os.environ), timeout=180, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_legdrop_analyze_leaves_out_a_bag_drop_that_lost_force_unless_told(
    drops, tmp_path, storage
):
    seq, encoder, force = drops
    cut = ~_inside(force, seq.truths[1], 0.2, 0.040)
    path = write_bag(tmp_path / "lost", encoder, force[cut], condition=CONDITION, storage=storage)
    out = _legdrop_analyze(str(path))
    (row,) = out["composition"]
    assert row["e_effective_n"] == 3 and row["left_out_n"] == 1
    assert "40.0 ms" in row["left_out_why"][0]
    drop = out["drops"][1]
    assert drop["level"] == "WARN" and drop["samples_complete"] is False
    assert drop["force_lost_ms"] == pytest.approx(40.0)
    taken = _legdrop_analyze(str(path), "--include-flagged")
    assert taken["composition"][0]["e_effective_n"] == 4
    assert taken["composition"][0]["left_out_n"] == 0
