"""Stream health bookkeeping: counts, gaps, duplicates, order, flags, rate."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_analysis.stream_health import StreamHealth
from legdrop_daq.contract import ENCODER, FORCE, EncoderFlag


def batch(indices, rate=8000.0, t0=100.0, flags=None) -> np.ndarray:
    idx = np.asarray(indices, dtype=float)
    table = np.zeros((len(idx), 4))
    table[:, 0] = idx
    table[:, 1] = t0 + idx / rate
    table[:, 2] = 0.25
    if flags is not None:
        table[:, 3] = flags
    return table


def test_contiguous_batches_are_intact_and_the_rate_comes_from_the_stamps():
    health = StreamHealth(ENCODER)
    for start in range(0, 8000, 80):
        health.update(batch(range(start, start + 80)))
    assert health.samples == 8000
    assert health.batches == 100
    assert health.gaps == health.missing == health.duplicates == health.out_of_order == 0
    assert health.intact
    # 7999 sample periods over 7999/8000 s
    assert health.rate_hz == pytest.approx(8000.0, rel=1e-12)


def test_rate_uses_stamps_not_the_sample_count():
    health = StreamHealth(FORCE)
    health.update(batch(range(10), rate=1000.0))
    health.update(batch(range(20, 30), rate=1000.0))  # 10 lost
    assert health.rate_hz == pytest.approx(1000.0)
    assert health.samples == 20


def test_gap_inside_and_between_batches_counts_missing_samples():
    health = StreamHealth(ENCODER)
    health.update(batch([0, 1, 2, 5, 6]))  # 3, 4 missing
    health.update(batch([10, 11]))  # 7, 8, 9 missing
    assert health.gaps == 2
    assert health.missing == 5
    assert not health.intact


def test_repeated_batch_counts_duplicates_and_out_of_order():
    health = StreamHealth(ENCODER)
    health.update(batch(range(4)))
    health.update(batch(range(3, 6)))  # 3 repeats the last one
    assert health.duplicates == 1
    health.update(batch([1, 2, 6]))  # late 1 and 2
    assert health.out_of_order == 2
    assert health.gaps == 0  # 6 follows 5: the late samples do not open a gap
    assert health.last_index == 6
    assert not health.intact


def test_flagged_samples_are_counted_per_bit():
    flags = [0, int(EncoderFlag.LATE), int(EncoderFlag.LATE | EncoderFlag.PARITY_ERROR), 0]
    health = StreamHealth(ENCODER)
    health.update(batch(range(4), flags=flags))
    assert health.flagged == 2
    assert health.flag_counts == {"LATE": 2, "PARITY_ERROR": 1}
    assert health.intact  # flagged samples are delivered samples


def test_rejected_batch_is_counted_and_its_reason_kept():
    health = StreamHealth(ENCODER)
    health.update(batch(range(4)))
    health.reject("legdrop/encoder/samples batch: data holds 3 values")
    assert health.rejected_batches == 1
    assert "data holds 3 values" in health.summary()["last_error"]
    assert "REJECTED 1" in health.line()
    assert not health.intact


def test_stamps_that_do_not_increase_are_counted():
    health = StreamHealth(ENCODER)
    table = batch(range(4))
    table[2, 1] = table[1, 1]
    health.update(table)
    assert health.stamps_not_increasing == 1
    assert not health.intact


def test_nothing_received_is_not_intact_and_has_no_rate():
    health = StreamHealth(ENCODER)
    health.update(np.empty((0, 4)))
    assert health.batches == 1
    assert health.rate_hz is None
    assert not health.intact


def test_update_says_which_samples_are_new_and_logs_gaps_with_their_stamps():
    health = StreamHealth(ENCODER)
    assert health.update(batch([0, 1, 2])).tolist() == [True, True, True]
    fresh = health.update(batch([2, 3, 1, 6, 7]))  # duplicate, new, late, gap of 2, new
    assert fresh.tolist() == [False, True, False, True, True]
    (gap,) = health.gap_log
    assert gap.missing == 2
    assert gap.stamp_before == pytest.approx(100.0 + 1 / 8000)  # the row before it, sample 1
    assert gap.stamp_after == pytest.approx(100.0 + 6 / 8000)


def test_sample_series_keeps_good_new_samples_in_order_and_forgets_old_ones():
    from legdrop_analysis.stream_assembly import SampleSeries

    series = SampleSeries(ENCODER, capacity=4)
    series.add(batch([0, 1, 2, 3]))
    table = batch([3, 4, 5, 6, 7], flags=[0, 0, int(EncoderFlag.PARITY_ERROR), 0, 0])
    table[2, 2] = float("nan")  # a parity error carries no position
    table[4, 1] = table[3, 1]  # sample 7 stamped like sample 6: not increasing
    table[3, 3] = float(EncoderFlag.LATE)  # a late read keeps its value: used
    series.add(table)
    assert (series.t - 100.0).tolist() == pytest.approx([i / 8000 for i in (0, 1, 2, 3, 4, 6)])
    assert series.dropped_stamps == 1
    assert series.health.duplicates == 1
    assert series.losses(100.0, 101.0).flagged == 1
    series.trim(100.0 + 2.5 / 8000)
    assert len(series) == 3
    t, v = series.window(100.0, 100.0 + 3 / 8000)
    assert len(t) == 1 and v[0] == 0.25


class _RowByRow(StreamHealth):
    """The bookkeeping without its shortcut for batches in order."""

    def _update_in_order(self, table: np.ndarray) -> bool:
        return False


class _Counted(StreamHealth):
    """The bookkeeping as it is, counting the batches its shortcut took."""

    shortcuts = 0

    def _update_in_order(self, table: np.ndarray) -> bool:
        taken = super()._update_in_order(table)
        self.shortcuts += taken
        return taken


def test_batches_in_order_are_counted_as_the_row_by_row_bookkeeping_counts_them():
    rng = np.random.default_rng(11)
    fast, slow = _Counted(ENCODER), _RowByRow(ENCODER)
    nxt, t = 0, 50.0
    for _ in range(400):
        n = int(rng.integers(1, 90))
        idx = np.arange(nxt, nxt + n, dtype=float)
        stamps = t + np.cumsum(rng.uniform(0.5, 2.0, n)) / 8000.0
        flags = np.zeros(n)
        kind = rng.random()
        if kind < 0.1:  # a gap inside or before the batch
            idx[int(rng.integers(0, n)) :] += int(rng.integers(1, 5))
        elif kind < 0.15 and n > 2:  # a duplicate, a sample out of order
            idx[1] = idx[0]
            idx[-1] -= 2
        elif kind < 0.2:  # a stamp that does not rise
            stamps[int(rng.integers(0, n))] -= 0.01
        elif kind < 0.25:
            flags[int(rng.integers(0, n))] = int(EncoderFlag.LATE)
        elif kind < 0.3 and n > 3:  # indices that start and end right, not one by one
            idx[1], idx[2] = idx[2], idx[1]
        table = np.column_stack((idx, stamps, np.zeros(n), flags))
        new_fast, new_slow = fast.update(table), slow.update(table)
        assert np.array_equal(new_fast, new_slow)
        assert _figures(fast) == _figures(slow)
        nxt, t = int(idx.max()) + 1, float(stamps.max())
    assert 200 < fast.shortcuts < 390  # both kinds of batch were fed


def _figures(health: StreamHealth) -> dict:
    figures = dict(vars(health))
    figures["gap_log"] = list(health.gap_log)
    figures.pop("stream")
    figures.pop("shortcuts", None)
    figures.pop("last_in_order")
    return figures


def test_a_series_keeps_what_the_row_by_row_bookkeeping_keeps():
    from legdrop_analysis.stream_assembly import SampleSeries

    rng = np.random.default_rng(5)
    fast = SampleSeries(ENCODER, capacity=64, doubt_flags=int(EncoderFlag.LINEARITY_ALARM))
    slow = SampleSeries(ENCODER, capacity=64, doubt_flags=int(EncoderFlag.LINEARITY_ALARM))
    fast.health, slow.health = _Counted(ENCODER), _RowByRow(ENCODER)
    nxt, t = 0, 10.0
    for _ in range(300):
        n = int(rng.integers(1, 60))
        idx = np.arange(nxt, nxt + n, dtype=float)
        stamps = t + np.cumsum(rng.uniform(0.5, 2.0, n)) / 8000.0
        values = rng.normal(0.0, 1e-3, n)
        flags = np.zeros(n)
        kind = rng.random()
        if kind < 0.08:
            idx[int(rng.integers(0, n)) :] += 3  # a gap
        elif kind < 0.12 and n > 2:
            idx[1] = idx[0]  # a duplicate
        elif kind < 0.18:  # a stamp back: below the newest kept, not below the last index's
            stamps[0] = t - 5e-4
        elif kind < 0.24:
            row = int(rng.integers(0, n))
            flags[row] = int(EncoderFlag.PARITY_ERROR)  # unusable
            values[row] = np.nan
        elif kind < 0.3:
            flags[int(rng.integers(0, n))] = int(EncoderFlag.LINEARITY_ALARM)  # a doubt
        elif kind < 0.36 and n > 1:
            # the newest sample's stamp below the one before: the next batch may
            # follow it (for the stream's health) and still not pass the series'
            # newest kept stamp
            stamps[-1] = stamps[-2] - 2e-4
        table = np.column_stack((idx, stamps, values, flags))
        assert fast.add(table) == slow.add(table)
        if rng.random() < 0.05:
            cut = float(stamps[0])
            fast.trim(cut)
            slow.trim(cut)
        nxt, t = int(idx.max()) + 1, float(stamps[-1])
    assert np.array_equal(fast.t, slow.t) and np.array_equal(fast.v, slow.v)
    assert fast.dropped_stamps == slow.dropped_stamps
    assert fast.losses(-np.inf, np.inf) == slow.losses(-np.inf, np.inf)
    assert np.array_equal(fast.doubts(-np.inf, np.inf), slow.doubts(-np.inf, np.inf))
    assert 150 < fast.health.shortcuts < 290  # both kinds of batch were fed
