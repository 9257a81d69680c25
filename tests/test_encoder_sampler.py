"""The sampler process, its ring, the clock map and the slots-to-batch pipeline."""

from __future__ import annotations

import time

import numpy as np
import pytest

from legdrop_daq import as5311
from legdrop_daq.contract import ENCODER, FLAGS, INDEX, STAMP, VALUE
from legdrop_daq.contract import EncoderFlag as F
from legdrop_daq.encoder_backends import BackendConfig, EncoderHardwareError
from legdrop_daq.encoder_sampler import SLOT_DTYPE, Sampler, SamplerConfig
from legdrop_daq.encoder_stream import ClockMap, EncoderPipeline

EMULATED = BackendConfig(backend="emulated")


def drain_for(sampler: Sampler, seconds: float) -> np.ndarray:
    parts = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.01)
        parts.append(sampler.drain())
    return np.concatenate(parts)


def test_sampler_writes_consecutive_samples_until_stopped_and_nothing_after():
    sampler = Sampler(SamplerConfig(backend=EMULATED, rate_hz=4000.0))
    try:
        slots = drain_for(sampler, 0.5)
        result = sampler.stop()
        rest = sampler.drain()
        assert len(sampler.drain()) == 0
    finally:
        sampler.close()
    everything = np.concatenate([slots, rest])
    index = everything["index"].astype(np.int64)
    assert index[0] == 0
    assert np.all(np.diff(index) == 1)  # no gap, nothing twice
    assert result == {"samples": len(everything), "skipped": 0, "error": ""}
    assert np.all(np.diff(everything["t_ns"]) > 0)  # each its own read time
    words, lead_ok = sampler.info.position_format.words(everything["frame"])
    assert lead_ok.all()
    assert np.all(as5311.decode_words(words)[1] == 0)
    # the reads follow the deadlines (no assertion on lateness: the machine is shared)
    deadline = sampler.info.t0_ns + index * sampler.info.period_ns
    assert np.all(everything["t_ns"] >= deadline - 1000)


def test_a_backend_that_cannot_open_stops_the_sampler_with_its_message():
    config = SamplerConfig(backend=BackendConfig(backend="spidev", bus=9, device=3))
    with pytest.raises(EncoderHardwareError, match=r"no SPI device /dev/spidev9\.3"):
        Sampler(config)


def test_a_ring_left_undrained_too_long_loses_the_oldest_samples_as_an_index_gap():
    sampler = Sampler(SamplerConfig(backend=EMULATED, rate_hz=8000.0, ring_s=0.0))
    try:
        time.sleep(0.4)  # 3200 samples into 1024 slots
        slots = sampler.drain()
        sampler.stop()
    finally:
        sampler.close()
    index = slots["index"].astype(np.int64)
    assert index[0] > 0
    assert len(slots) <= 1024
    assert np.all(np.diff(index) == 1)
    assert sampler.lost == index[0]  # overwritten before the drain: a gap before it
    pipeline = EncoderPipeline(sampler.info.position_format, t0_ns=0, period_ns=125e3)
    clock = ClockMap()
    clock.update(0, 0, 0)
    pipeline.process(slots, clock)
    assert pipeline.stats.lost == index[0]


# --------------------------------------------------------------------------
# Clock map


def test_clock_map_follows_small_drift_slowly_and_steps_at_a_jump():
    clock = ClockMap(step_s=1e-3, gain=0.1, max_slew=500e-6)
    clock.update(10_000_000_000, 1_000, 1_000)
    assert clock.to_node_s(1_000) == pytest.approx(10.0)
    # 20 us off after 10 ms: moves by at most 500 ppm * 10 ms = 5 us, here 10 % = 2 us
    clock.update(10_010_020_000, 10_001_000, 10_001_000)
    assert clock.offset_ns - (10_000_000_000 - 1_000) == 2_000
    # a reading whose bracket is wide was interrupted: ignored
    assert clock.update(99_000_000_000, 20_000_000, 20_200_000) is None
    assert clock.offset_ns - (10_000_000_000 - 1_000) == 2_000
    # the ROS clock was set 2 s ahead
    step = clock.update(12_030_000_000, 30_001_000, 30_001_000)
    assert step == pytest.approx(2e9 - 2_000, abs=10)
    assert clock.to_node_s(30_001_000) == pytest.approx(12.03)


# --------------------------------------------------------------------------
# Pipeline


def frame_of(word: int) -> int:
    """A mode-2 frame: the leading high bit, the word, 5 bits after."""
    return (1 << 23) | (word << 5) | 0b10101


def slots_of(index, counts, *, t0_ns=5_000_000, period_ns=125_000, words=None, late=()):
    slots = np.zeros(len(index), dtype=SLOT_DTYPE)
    slots["index"] = index
    slots["t_ns"] = t0_ns + np.asarray(index) * period_ns + 3_000
    if words is None:
        words = [as5311.encode_word(int(c)) for c in counts]
    slots["frame"] = [frame_of(w) for w in words]
    slots["flags"] = [int(F.LATE) if i in late else 0 for i in range(len(index))]
    return slots


def test_pipeline_builds_the_contract_table_with_zero_direction_and_clock():
    clock = ClockMap()
    clock.update(1_700_000_000_000_000_000, 0, 0)
    pipeline = EncoderPipeline(
        as5311.frame_format(2), t0_ns=5_000_000, period_ns=125_000,
        zero_offset_m=0.001, direction=-1,
    )  # fmt: skip
    counts = [4000, 4090, 10, 100]  # crosses a pole-pair boundary upwards
    table = pipeline.process(slots_of([0, 1, 2, 3], counts, late=(2,)), clock)
    ENCODER.check(table)
    assert table[:, INDEX].tolist() == [0, 1, 2, 3]
    assert table[:, STAMP] == pytest.approx(1.7e9 + (5e-3 + np.arange(4) * 125e-6 + 3e-6))
    strip = np.array([4000, 4090, 4096 + 10, 4096 + 100]) * as5311.METRES_PER_COUNT
    assert table[:, VALUE] == pytest.approx(-(strip - 0.001))
    assert table[:, FLAGS].tolist() == [0, 0, int(F.LATE), 0]
    assert pipeline.stats.late == 1
    assert pipeline.stats.period().jitter_us[0] == pytest.approx(3.0)


def test_pipeline_gives_nan_for_invalid_reads_and_keeps_lin_reads_flagged():
    clock = ClockMap()
    clock.update(0, 0, 0)
    pipeline = EncoderPipeline(as5311.frame_format(2), t0_ns=0, period_ns=125_000)
    words = [
        as5311.encode_word(100),
        as5311.encode_word(101) ^ 1,  # parity error
        as5311.encode_word(102, cof=True),
        as5311.encode_word(103, ocf=False),
        as5311.encode_word(104, lin=True),
        as5311.encode_word(105, mag_inc=True, mag_dec=True),
    ]
    table = pipeline.process(slots_of(range(6), None, words=words), clock)
    ENCODER.check(table)  # NaN only in flagged samples
    assert np.isnan(table[1:4, VALUE]).all()
    assert table[4, VALUE] == pytest.approx(104 * as5311.METRES_PER_COUNT)
    assert table[:, FLAGS].tolist() == [
        0, int(F.PARITY_ERROR), int(F.CORDIC_OVERFLOW), int(F.OFFSET_NOT_READY),
        int(F.LINEARITY_ALARM), int(F.FIELD_TOO_STRONG | F.FIELD_TOO_WEAK),
    ]  # fmt: skip
    assert pipeline.stats.period().magnet is as5311.MagnetState.ERROR  # COF


def test_pipeline_flags_a_frame_whose_leading_bit_is_low():
    clock = ClockMap()
    clock.update(0, 0, 0)
    pipeline = EncoderPipeline(as5311.frame_format(2), t0_ns=0, period_ns=125_000)
    slots = slots_of([0], [300])
    slots["frame"] &= ~np.uint32(1 << 23)
    table = pipeline.process(slots, clock)
    assert table[0, FLAGS] == F.PARITY_ERROR and np.isnan(table[0, VALUE])


def test_pipeline_counts_index_gaps_as_lost_and_zero_here_makes_position_zero():
    clock = ClockMap()
    clock.update(0, 0, 0)
    pipeline = EncoderPipeline(as5311.frame_format(2), t0_ns=0, period_ns=125_000)
    pipeline.process(slots_of([0, 1, 2], [50, 51, 52]), clock)
    table = pipeline.process(slots_of([6, 7], [60, 61]), clock)
    assert pipeline.stats.lost == 3
    assert pipeline.zero_here() == pytest.approx(61 * as5311.METRES_PER_COUNT)
    table = pipeline.process(slots_of([8], [61]), clock)
    assert table[0, VALUE] == pytest.approx(0.0)


def test_stamps_keep_rising_when_the_clock_offset_moves_back_between_batches():
    clock = ClockMap(gain=1.0, max_slew=1.0)
    clock.update(1_700_000_000_000_000_000, 0, 0)
    pipeline = EncoderPipeline(as5311.frame_format(2), t0_ns=0, period_ns=125_000)
    # caught-up reads 5 us apart, then the offset moves back (by 10 us: the slew limit)
    first = slots_of([0, 1], [10, 10], t0_ns=0, period_ns=5_000)
    a = pipeline.process(first, clock)
    clock.update(1_700_000_000_000_000_000 - 20_000, 10_000, 10_000)
    assert clock.offset_ns == 1_700_000_000_000_000_000 - 10_000
    b = pipeline.process(slots_of([2, 3], [10, 10], t0_ns=0, period_ns=5_000), clock)
    stamps = np.concatenate([a[:, STAMP], b[:, STAMP]])
    assert np.all(np.diff(stamps) > 0)
    assert b[0, STAMP] == pytest.approx(a[-1, STAMP] + 1e-6, abs=3e-7)


def test_a_cpu_that_does_not_exist_is_a_warning_not_a_failure():
    sampler = Sampler(SamplerConfig(backend=EMULATED, cpu=4096))
    try:
        assert any("cannot pin the sampler to CPU 4096" in w for w in sampler.info.warnings)
        assert len(drain_for(sampler, 0.1)) > 0
    finally:
        sampler.close()
