"""legdrop/contact's rows (legdrop_analysis.live_contact) against closed-form drops.

The live work loop is fed batch by batch, as the node gets the streams,
and compared with the drops' true compression and force (tests/
analytic_drops.py), not with the analysis's own loops.
"""

from __future__ import annotations

import numpy as np
import pytest
from analytic_drops import Leg, Sensors, batches, drop_sequence, sample

from legdrop_analysis.live_contact import ContactRows, LiveContact, RowBudget
from legdrop_analysis.segmentation import AnalysisSettings, DropAnalyser
from legdrop_analysis.work_loop import loop_area

SENSORS = Sensors()


def stream(encoder, force, period_s=0.01):
    """Feed the analyser and the live contact batch by batch: (results, contacts),
    contacts a list of (stamp, compression, rate, force) arrays, one per contact."""
    analyser, live = DropAnalyser(AnalysisSettings()), LiveContact()
    enc, frc = batches(encoder, 8000.0, period_s), batches(force, 1000.0, period_s)
    order = sorted([(b[-1, 1], 0, i) for i, b in enumerate(enc)]
                   + [(b[-1, 1], 1, i) for i, b in enumerate(frc)])  # fmt: skip
    results, rows = [], []
    for _, which, i in order:
        results += analyser.add_encoder(enc[i]) if which == 0 else analyser.add_force(frc[i])
        got = live.update(analyser)
        if got is not None:
            rows.append(np.column_stack((got.stamp_s, got.compression_m, got.rate_mps,
                                         got.force_n)))  # fmt: skip
    results += analyser.finish()
    table = np.concatenate(rows)
    cuts = np.flatnonzero(np.diff(table[:, 0]) > 0.01) + 1  # contacts are > 10 ms apart
    return results, np.split(table, cuts)


@pytest.fixture(scope="module")
def drops():
    seq = drop_sequence(Leg(k=2000.0, d=10.0, f0=1.5), drops=2, bounces=1)
    encoder, force = sample(seq, SENSORS, np.random.default_rng(3))
    return seq, encoder, force


def test_every_contact_streams_its_loop_close_to_the_true_one(drops):
    seq, encoder, force = drops
    results, contacts = stream(encoder, force)
    assert len(contacts) == len(results) == len(seq.truths) == 4
    for rows, truth, result in zip(contacts, seq.truths, results, strict=True):
        t = rows[:, 0] - SENSORS.stamp0
        y, f_true = seq.evaluate(t)
        y_td, _ = seq.evaluate(np.array([truth.t_td]))
        c_true = y_td[0] - y
        # from touch-down (compression 0 there) at the force rate
        assert rows[0, 1] == 0.0
        assert t[0] == pytest.approx(truth.t_td, abs=1e-4)
        assert np.all(np.diff(t[1:]) == pytest.approx(1e-3, abs=1e-6))
        # to the last sample in contact: before lift-off, not long before
        t_lo = result.figures["t_lift_off_s"] - SENSORS.stamp0
        assert t_lo - 3e-3 < t[-1] <= t_lo
        assert np.max(np.abs(rows[:, 1] - c_true)) < 0.15e-3
        assert np.max(rows[:, 1]) == pytest.approx(truth.c_max, abs=0.1e-3)
        assert np.max(np.abs(rows[3:, 3] - f_true[3:])) < 0.3
        # its area is the dissipated energy, to 2 % (the final loop's is
        # within 0.2 %: tests/test_analysis_core.py)
        assert loop_area(rows[:, 1], rows[:, 3]) == pytest.approx(truth.energy, rel=0.02)
        # the rate: compressing before maximum compression, extending after
        k = int(np.argmax(rows[:, 1]))
        assert np.all(rows[2 : k - 2, 2] > 0) and np.all(rows[k + 2 : -2, 2] < 0)


def test_the_rows_do_not_depend_on_how_the_streams_are_batched(drops):
    _, encoder, force = drops
    _, ten = stream(encoder, force, period_s=0.01)
    _, three = stream(encoder, force, period_s=0.003)
    assert len(ten) == len(three)
    for a, b in zip(ten, three, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_a_reset_of_the_analysis_drops_the_open_contact(drops):
    _, encoder, force = drops
    analyser, live = DropAnalyser(AnalysisSettings()), LiveContact()
    cut = np.searchsorted(force[:, 1], SENSORS.stamp0 + 0.49)  # in the first contact
    for table in batches(encoder[encoder[:, 1] < force[cut, 1]], 8000.0):
        analyser.add_encoder(table)
    analyser.add_force(force[:cut])
    assert live.update(analyser) is not None  # streaming the first contact
    analyser.reset("a test")
    assert live.update(analyser) is None


def test_rows_faster_than_real_time_are_thinned_evenly_and_counted():
    def rows(n, t0):
        t = t0 + np.arange(n) * 1e-3
        return ContactRows(t, t * 0.0, t * 0.0, t * 0.0)

    budget = RowBudget(rate_hz=1100.0, burst=200)
    # real time: batches of 10 rows every 10 ms all pass
    passed = sum(len(budget.thin(rows(10, k * 0.01), now_s=k * 0.01)) for k in range(300))
    assert passed == 3000 and budget.thinned == 0
    # four times faster: 40 rows every 10 ms, about a quarter kept once the burst is spent
    kept = [budget.thin(rows(40, 3 + k * 0.04), now_s=3 + k * 0.01) for k in range(300)]
    late = kept[100:]
    assert sum(len(r) for r in late) == pytest.approx(11 * 200, rel=0.05)
    assert budget.thinned == 12000 - sum(len(r) for r in kept)
    spacing = np.diff(late[50].stamp_s)
    assert spacing.max() - spacing.min() <= 1e-3 + 1e-12  # evenly spread
