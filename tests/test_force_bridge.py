"""The bridge's core: frames in, rows of legdrop/force/samples out."""

from __future__ import annotations

import numpy as np
import pytest

from legdrop_daq.contract import FLAGS, FORCE, INDEX, STAMP, VALUE, ForceFlag
from legdrop_daq.force_bridge import ForceBridge, TareError
from legdrop_daq.force_channel import ForceCalibration
from legdrop_daq.force_protocol import SYNC, TYPE_SAMPLE, TYPE_STATUS, encode_frame

CAL = ForceCalibration(newtons_per_volt=50.0, zero_n=2.0)  # 0.244 N per count


def frames(seqs, counts, t0_us=1_000_000):
    return b"".join(
        encode_frame(TYPE_SAMPLE, s, t0_us + 1000 * (s - seqs[0]), c)
        for s, c in zip(seqs, counts, strict=True)
    )


def feed(bridge, data, receive_s=100.0):
    """All of data's frames, received at receive_s. (A frame is decided
    once the sync word after it is there: a last one makes it come now.)"""
    rows = bridge.receive(data + SYNC, receive_s)
    return np.vstack([rows, bridge.port_closed(receive_s)])


def test_counts_become_newtons_of_the_calibration_and_rails_are_flagged():
    bridge = ForceBridge(CAL)
    counts = [0, 1, 512, 1022, 1023]
    table = feed(bridge, frames(list(range(5)), counts))
    FORCE.check(table)
    # By hand: counts * 50 N/V * 5 V / 1024 - 2 N
    assert table[:, VALUE] == pytest.approx(
        [-2.0, 50 * 5 / 1024 - 2, 123.0, 1022 * 50 * 5 / 1024 - 2, 1023 * 50 * 5 / 1024 - 2]
    )
    assert table[:, FLAGS].tolist() == [2, 0, 0, 0, 2]
    assert table[:, INDEX].tolist() == [0, 1, 2, 3, 4]
    assert bridge.saturated == 2


def test_a_gap_in_seq_is_a_gap_in_the_index_and_flags_the_next_sample():
    bridge = ForceBridge(CAL)
    seqs = [10, 11, 12, 15, 16]
    data = frames(seqs, [100] * 5)
    table = feed(bridge, data)
    assert table[:, INDEX].tolist() == seqs
    assert table[:, FLAGS].tolist() == [0, 0, 0, int(ForceFlag.SAMPLES_LOST), 0]
    assert bridge.lost == 2 and bridge.gaps == 1


def test_stamps_follow_device_time_and_lie_before_the_receive_time():
    bridge = ForceBridge(CAL)
    table = feed(bridge, frames(list(range(20)), [300] * 20), receive_s=500.0)
    assert np.allclose(np.diff(table[:, STAMP]), 1e-3)
    # The last sample: taken its frame's latency before it arrived.
    assert table[-1, STAMP] == pytest.approx(500.0 - bridge.latency_s)


def test_a_bursts_newest_frame_is_bounded_by_the_chunk_it_arrived_in():
    # Whole frames in bursts every 3 to 5 ms, each written the moment its
    # newest frame is off the wire (no latency beyond the frame's own). The
    # parser confirms that newest frame only with the next burst's sync word;
    # its stamp must still come from the burst that carried it, or every
    # stamp would be late by up to a burst interval.
    rng = np.random.default_rng(3)
    bridge = ForceBridge(CAL)
    latency = bridge.latency_s
    host0 = 50.0  # host time of device time 0 of the stream
    t_us = np.arange(0, 20_000_000, 1000)  # 20 s of samples
    sent, rows = 0, []
    now = host0 + 0.01
    while sent < len(t_us):
        now += rng.uniform(3e-3, 5e-3)
        due = int(np.searchsorted(t_us, (now - host0 - latency) * 1e6, side="right"))
        if due > sent:
            data = b"".join(
                encode_frame(TYPE_SAMPLE, k & 0xFFFF, int(t_us[k]), 200) for k in range(sent, due)
            )
            rows.append(bridge.receive(data, now))
            sent = due
    table = np.vstack(rows)
    truth = host0 + t_us[table[:, INDEX].astype(int)] * 1e-6
    error = table[:, STAMP] - truth
    settled = table[:, STAMP] > host0 + 5.0
    assert np.all(error[settled] > -1e-6)  # never before the sample was taken
    assert np.percentile(error[settled], 99) < 20e-6  # (up to a burst interval if bounded late)


def test_a_wake_gathered_with_what_came_after_it_keeps_the_stamps_and_the_rows():
    # The serial reader's way (force.serial_link): woken by a burst, it reads
    # it at once, waits GATHER and reads what came meanwhile, stamped then
    # (late for those bursts by up to GATHER), and hands both chunks over in
    # one call. The rows are those of one call per burst; the stamps as
    # close to the truth: the first chunk of each wake keeps a tight bound.
    gather = 4e-3
    rng = np.random.default_rng(5)
    host0 = 50.0
    t_us = np.arange(0, 20_000_000, 1000)
    per_burst, bursts = ForceBridge(CAL), []
    latency = per_burst.latency_s
    sent, now = 0, host0 + 0.01
    while sent < len(t_us):
        now += rng.uniform(1e-3, 4e-3)  # the emulated bench's stand-in
        due = int(np.searchsorted(t_us, (now - host0 - latency) * 1e6, side="right"))
        if due > sent:
            data = b"".join(
                encode_frame(TYPE_SAMPLE, k & 0xFFFF, int(t_us[k]), 200 + k % 50)
                for k in range(sent, due)
            )
            bursts.append((data, now))
            sent = due
    expected = np.vstack([per_burst.receive(data, at) for data, at in bursts])

    gathered, rows, b = ForceBridge(CAL), [], 0
    while b < len(bursts):
        woken = bursts[b][1]
        chunks = [bursts[b]]
        b += 1
        late = b
        while b < len(bursts) and bursts[b][1] <= woken + gather:
            b += 1
        if b > late:
            chunks.append((b"".join(d for d, _ in bursts[late:b]), woken + gather + 50e-6))
        rows.append(gathered.receive_chunks(chunks))
    table = np.vstack(rows)
    assert len(rows) < 0.7 * len(bursts)
    np.testing.assert_array_equal(
        table[:, [INDEX, VALUE, FLAGS]], expected[:, [INDEX, VALUE, FLAGS]]
    )
    truth = host0 + t_us[table[:, INDEX].astype(int)] * 1e-6
    error = table[:, STAMP] - truth
    settled = table[:, STAMP] > host0 + 5.0
    assert np.all(error[settled] > -1e-6)
    assert np.percentile(error[settled], 99) < 20e-6
    assert np.abs(error[settled]).max() < 50e-6


def test_after_the_port_was_away_the_first_sample_is_flagged():
    bridge = ForceBridge(CAL)
    first = feed(bridge, frames(list(range(10)), [200] * 10), 10.0)  # then the port closed
    # The device kept running: its numbering says exactly what was lost.
    after = feed(
        bridge, frames(list(range(3010, 3020)), [200] * 10, t0_us=1_000_000 + 3_010_000), 13.02
    )
    assert after[0, INDEX] == 3010
    assert after[0, FLAGS] == ForceFlag.SAMPLES_LOST
    assert np.all(after[1:, FLAGS] == 0)
    assert after[0, STAMP] - first[-1, STAMP] == pytest.approx(3.001, abs=1e-6)
    assert bridge.lost == 3000


def test_a_device_restart_estimates_the_lost_samples_from_the_clock():
    bridge = ForceBridge(CAL)
    before = feed(bridge, frames(list(range(500, 520)), [200] * 20, t0_us=9_000_000), 50.0)
    # The Uno reset (its port was opened again): seq and micros() from 0, 2 s later.
    after = feed(bridge, frames(list(range(30)), [210] * 30, t0_us=1_000), 52.0)
    assert after[0, FLAGS] == ForceFlag.SAMPLES_LOST
    assert np.all(np.diff(after[:, INDEX]) == 1)
    # 2 s between the last frames' arrivals, less the 29 ms of the new ones.
    missing = after[0, INDEX] - before[-1, INDEX] - 1
    assert missing == pytest.approx(2000 - 30, abs=2)
    assert after[0, STAMP] > before[-1, STAMP]
    assert bridge.unwrap.restarts == 1


def test_status_frames_report_overruns_and_carry_no_sample():
    bridge = ForceBridge(CAL)
    data = frames([0, 1, 2], [5, 5, 5]) + encode_frame(TYPE_STATUS, 2, 1_002_300, 7)
    data += encode_frame(TYPE_SAMPLE, 3, 1_003_000, 5)
    table = feed(bridge, data)
    assert table[:, INDEX].tolist() == [0, 1, 2, 3]
    assert bridge.unwrap.overruns == 7


def test_tare_takes_the_mean_of_the_next_samples_as_zero():
    bridge = ForceBridge(CAL)
    tare = bridge.start_tare(4)
    feed(bridge, frames([0, 1, 2, 3, 4, 5], [400, 402, 404, 406, 999, 999]))
    assert tare.done and not tare.error
    assert tare.zero_n == pytest.approx(403 * 50 * 5 / 1024)
    table = feed(bridge, frames([6, 7], [403, 403], t0_us=1_006_000))
    assert table[:, VALUE] == pytest.approx([0.0, 0.0])


def test_tare_refuses_saturated_samples():
    bridge = ForceBridge(CAL)
    tare = bridge.start_tare(3)
    feed(bridge, frames([0, 1, 2], [1023, 500, 500]))
    assert tare.done and "saturated" in tare.error
    assert bridge.calibration.zero_n == CAL.zero_n
    with pytest.raises(TareError):
        bridge.start_tare(0)
