"""AS5311: the word, the SPI frame, the emulated chip's pins, pole-pair unwrapping."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from legdrop_daq import as5311
from legdrop_daq.as5311_emulator import (
    ChipStatus,
    EmulatedChip,
    EmulatedSpi,
    SineMotion,
    spi_master_transfer,
)
from legdrop_daq.contract import EncoderFlag as F

# The word as DESIGN.md 1 lists it, MSB first.
FIELDS = ["D11", "D10", "D9", "D8", "D7", "D6", "D5", "D4", "D3", "D2", "D1", "D0",
          "OCF", "COF", "LIN", "MagINC", "MagDEC", "PAR"]  # fmt: skip


def word_bits(counts: int, *status: int) -> list[int]:
    """The 18 bits of a word, built one by one from the datasheet's order;
    ``status`` = OCF, COF, LIN, MagINC, MagDEC (default 1, 0, 0, 0, 0)."""
    ocf, cof, lin, inc, dec = [*status, *(1, 0, 0, 0, 0)[len(status) :]]
    bits = [(counts >> (11 - i)) & 1 for i in range(12)] + [ocf, cof, lin, inc, dec]
    parity = sum(bits) % 2  # makes the number of ones even
    return [*bits, parity]


def to_int(bits: list[int]) -> int:
    value = 0
    for b in bits:
        value = (value << 1) | b
    return value


def to_bytes(bits: list[int]) -> bytes:
    assert len(bits) % 8 == 0
    return to_int(bits).to_bytes(len(bits) // 8, "big")


@pytest.mark.parametrize("status", list(itertools.product((0, 1), repeat=5)))
def test_every_status_combination_decodes_to_the_contract_flags(status):
    ocf, cof, lin, inc, dec = status
    expected = F(0)
    expected |= F.OFFSET_NOT_READY if not ocf else F(0)
    expected |= F.CORDIC_OVERFLOW if cof else F(0)
    expected |= F.LINEARITY_ALARM if lin else F(0)
    expected |= F.FIELD_TOO_STRONG if inc else F(0)
    expected |= F.FIELD_TOO_WEAK if dec else F(0)
    for counts in (0, 1, 2047, 2048, 2730, 4095):
        reading = as5311.decode(to_int(word_bits(counts, *status)))
        assert reading.counts == counts
        assert reading.flags == expected
        assert reading.valid == (ocf == 1 and cof == 0 and lin == 0)
        assert as5311.encode_word(
            counts, ocf=bool(ocf), cof=bool(cof), lin=bool(lin), mag_inc=bool(inc),
            mag_dec=bool(dec),
        ) == to_int(word_bits(counts, *status))  # fmt: skip


def test_any_single_flipped_bit_is_a_parity_error_and_nothing_else():
    good = word_bits(0b101100111010, 1, 0, 1)
    for i in range(18):
        bad = list(good)
        bad[i] ^= 1
        reading = as5311.decode(to_int(bad))
        assert reading.flags == F.PARITY_ERROR, FIELDS[i]
        assert not reading.valid


def test_vectorised_decoding_agrees_with_decode_for_all_2_to_the_18_words():
    words = np.arange(1 << 18)
    counts, flags = as5311.decode_words(words)
    for w in range(0, 1 << 18, 97):  # a spread of words through the scalar path
        reading = as5311.decode(w)
        assert (counts[w], flags[w]) == (reading.counts, int(reading.flags))
    parity_errors = (flags & F.PARITY_ERROR) != 0
    assert parity_errors.sum() == (1 << 17)  # half the words have odd parity
    assert np.all(flags[parity_errors] == F.PARITY_ERROR)


def test_magnet_state_follows_the_red_yellow_green_table():
    def state(**bits):
        return as5311.decode(as5311.encode_word(100, **bits)).magnet

    assert state() is as5311.MagnetState.OK
    assert state(mag_dec=True) is as5311.MagnetState.OK  # moving away: dynamic
    assert state(mag_inc=True) is as5311.MagnetState.OK  # moving closer: dynamic
    assert state(mag_inc=True, mag_dec=True) is as5311.MagnetState.WARN  # yellow
    assert state(mag_inc=True, mag_dec=True, lin=True) is as5311.MagnetState.ERROR  # red
    assert state(cof=True) is as5311.MagnetState.ERROR


def test_a_magnitude_read_carries_the_magnitude_not_a_position():
    reading = as5311.decode(as5311.encode_word(1500), magnitude=True)
    assert (reading.magnitude, reading.counts) == (1500, None)


# --------------------------------------------------------------------------
# Frames: the bits an SPI host samples


@pytest.mark.parametrize("mode", [2, 3, 1])
def test_frames_with_one_leading_bit_give_the_word_at_shift_5(mode):
    rng = np.random.default_rng(mode)
    for _ in range(200):
        word = word_bits(int(rng.integers(4096)), *rng.integers(0, 2, 5).tolist())
        trailing = rng.integers(0, 2, 5).tolist()  # whatever DO does after the word
        frame = to_bytes([1, *word, *trailing])
        assert as5311.word_from_bytes(frame, mode) == to_int(word)
        fmt = as5311.frame_format(mode)
        assert (fmt.shift, fmt.lead) == (5, 1)
        assert fmt.lead_ok(int.from_bytes(frame, "big"))


def test_mode_0_samples_the_leading_high_twice_and_shifts_by_4():
    word = word_bits(3000, 1, 0, 1)
    frame = to_bytes([1, 1, *word, 0, 1, 0, 1])
    assert as5311.word_from_bytes(frame, 0) == to_int(word)
    assert as5311.frame_format(0).shift == 4


def test_a_do_line_stuck_low_or_floating_high_never_reads_as_good():
    fmt = as5311.frame_format(2)
    for frame in (0x000000, 0xFFFFFF):
        reading = as5311.decode(fmt.word(frame))
        bad = not fmt.lead_ok(frame) or not reading.valid
        assert bad, hex(frame)
    # floating high: all ones is even parity, but COF, LIN, MagINC and MagDEC say red
    assert as5311.decode(fmt.word(0xFFFFFF)).magnet is as5311.MagnetState.ERROR


@pytest.mark.parametrize("mode", [0, 1, 2, 3])
def test_the_emulated_pins_clocked_edge_by_edge_match_the_derived_frame_format(mode):
    rng = np.random.default_rng(10 + mode)
    magnitude = as5311.clock_idles_low(mode)
    position_mode = as5311.magnitude_mode(mode) if magnitude else mode
    for _ in range(100):
        pos = float(rng.uniform(0, 0.02))
        t = float(rng.uniform(0, 100))
        status = ChipStatus(*(bool(b) for b in rng.integers(0, 2, 5)))
        chip = EmulatedChip(lambda _t, p=pos: p, clock=lambda t=t: t, status=status, magnitude=1234)
        frame = spi_master_transfer(chip, mode, 24, t0=t)
        assert chip.timing_violations == 0
        # the fast path of the emulated spidev gives the same bits
        fast = EmulatedSpi(
            EmulatedChip(lambda _t, p=pos: p, clock=lambda t=t: t, status=status, magnitude=1234),
            position_mode,
        )
        assert int.from_bytes(fast.read(magnitude=magnitude), "big") == frame
        fmt = as5311.frame_format(mode)
        assert fmt.lead_ok(frame)
        reading = as5311.decode(fmt.word(frame), magnitude=magnitude)
        bits = word_bits(0, *(int(b) for b in (status.ocf, status.cof, status.lin,
                                              status.mag_inc, status.mag_dec)))  # fmt: skip
        assert reading.flags == as5311.decode(to_int(bits)).flags
        if magnitude:
            assert reading.magnitude == 1234
        elif not status.cof:
            assert reading.counts == round((pos % 0.002) / as5311.METRES_PER_COUNT) % 4096


def test_the_emulated_chip_counts_a_clock_edge_too_soon_after_csn():
    chip = EmulatedChip(lambda t: 0.001, clock=lambda: 0.0)
    spi_master_transfer(chip, 2, 24, clock_hz=4e6, t0=1.0)  # 125 ns after CSn
    assert chip.timing_violations > 0


def test_reading_do_before_it_is_valid_sees_the_previous_bit():
    chip = EmulatedChip(lambda t: 0.0, clock=lambda: 0.0)  # counts 0: D11 = 0
    chip.set_clk(1, 0.0)
    chip.set_csn(0, 1e-6)
    chip.set_clk(0, 2e-6)  # latch
    chip.set_clk(1, 3e-6)  # shift out D11
    assert chip.do(3e-6 + 100e-9) == 1  # still the high level from CSn
    assert chip.do(3e-6 + 500e-9) == 0  # D11


def test_the_emulated_chip_updates_at_its_internal_rate_and_follows_at_most_2_3_m_per_s():
    t = [0.0]
    chip = EmulatedChip(lambda s: 10.0 * s, clock=lambda: t[0])  # 10 m/s: too fast to follow
    chip.counts_at(0.0)
    a, b = chip.counts_at(1.0e-6), chip.counts_at(90.0e-6)  # same internal sample
    assert a == b
    # after 100 internal samples the output moved 100 * 2.3 m/s / 10.4 kHz, not 10 m/s * 9.6 ms
    ten_ms = 100 / as5311.INTERNAL_RATE_HZ
    moved = chip._track(ten_ms + 1e-9)
    assert moved == pytest.approx(100 * as5311.MAX_TRACKING_SPEED_MPS / as5311.INTERNAL_RATE_HZ)


def test_offset_compensation_is_reported_unfinished_until_ready():
    chip = EmulatedChip(lambda t: 0.0005, clock=lambda: 0.0, ready_after_s=0.02)
    assert as5311.decode(chip.word_at(0.01)).flags == F.OFFSET_NOT_READY
    assert as5311.decode(chip.word_at(0.03)).flags == 0


def test_cordic_overflow_holds_the_last_valid_position():
    status = {"now": ChipStatus()}
    pos = {"now": 0.0005}
    chip = EmulatedChip(lambda t: pos["now"], clock=lambda: 0.0, status=lambda t: status["now"])
    good = as5311.decode(chip.word_at(0.0))
    status["now"], pos["now"] = ChipStatus(cof=True), 0.0015
    held = as5311.decode(chip.word_at(1.0))
    assert held.counts == good.counts == 1024
    assert held.flags == F.CORDIC_OVERFLOW


# --------------------------------------------------------------------------
# Unwrapping


def counts_of(position_m: np.ndarray, noise: np.ndarray) -> np.ndarray:
    return np.round(position_m / as5311.METRES_PER_COUNT + noise).astype(np.int64) % 4096


def test_unwrapping_across_thousands_of_wraps_at_2_3_m_per_s_with_noise():
    rate = 8000.0
    t = np.arange(int(6.0 * rate)) / rate
    # up and down at up to 2.3 m/s: 2.3 * 6 / pi * 2 = 8.8 m of travel, ~4400 pole pairs
    amplitude = 2.3 / (2 * np.pi * 0.25)
    true = amplitude * np.sin(2 * np.pi * 0.25 * t)
    rng = np.random.default_rng(1)
    counts = counts_of(true, rng.normal(0.0, 2.0, len(t)))
    unwrapper = as5311.Unwrapper()
    strips = [
        unwrapper.push(counts[i : i + 80], t[i : i + 80], np.ones(80, bool))
        for i in range(0, len(t), 80)
    ]
    strip = np.concatenate([s for s, _ in strips]) * as5311.METRES_PER_COUNT
    jumps = np.concatenate([j for _, j in strips])
    wraps = np.abs(np.diff(np.floor(true / as5311.POLE_PAIR_M))).sum()
    assert wraps > 4000
    assert not jumps.any()
    offset = strip[0] - true[0]
    assert abs(offset) < as5311.POLE_PAIR_M
    error = strip - true - offset
    assert np.abs(error).max() < 10 * as5311.METRES_PER_COUNT  # 2-count noise, 5 sigma


def test_invalid_reads_are_skipped_without_losing_the_count():
    rate = 8000.0
    t = np.arange(8000) / rate
    true = 1.5 * t  # 1.5 m/s
    counts = counts_of(true, np.zeros(len(t)))
    valid = np.ones(len(t), bool)
    valid[1000:1003] = False  # three bad reads: 0.56 mm of travel across them
    strip, jumps = as5311.Unwrapper().push(counts, t, valid)
    assert np.isnan(strip[1000:1003]).all()
    good = np.flatnonzero(valid)
    error = strip[good] * as5311.METRES_PER_COUNT - true[good]
    assert np.ptp(error) < 2 * as5311.METRES_PER_COUNT
    assert not jumps.any()


@pytest.mark.parametrize("jump_mm", [0.5, 0.8, -0.6, 1.2])
def test_a_step_the_chip_cannot_make_is_flagged_not_absorbed(jump_mm):
    t = np.arange(100) / 8000.0
    true = np.where(np.arange(100) < 50, 0.0003, 0.0003 + jump_mm * 1e-3)
    _, jumps = as5311.Unwrapper().push(counts_of(true, np.zeros(100)), t, np.ones(100, bool))
    assert jumps.tolist() == [i == 50 for i in range(100)]


def test_a_jump_that_aliases_to_a_possible_step_cannot_be_seen():
    # 1.9 mm between two reads looks like -0.1 mm: the limit the docstring states
    t = np.arange(10) / 8000.0
    true = np.where(np.arange(10) < 5, 0.0003, 0.0003 + 1.9e-3)
    _, jumps = as5311.Unwrapper().push(counts_of(true, np.zeros(10)), t, np.ones(10, bool))
    assert not jumps.any()


def falling(t: np.ndarray, v0: float = -1.0) -> np.ndarray:
    """Hip height in free fall from 0.4 m with initial velocity v0 (m/s)."""
    return 0.4 + v0 * t - 0.5 * 9.81 * t * t


@pytest.mark.parametrize("stall_s", [0.002, 0.005, 0.010])
def test_a_stall_in_free_fall_keeps_the_count_by_predicting_the_travel(stall_s):
    # 1.0 .. 1.3 m/s: a 10 ms stall is 12 mm of travel, six pole pairs
    t = np.arange(400) / 8000.0
    t = np.concatenate((t[:200], t[200:] + stall_s))
    true = falling(t)
    rng = np.random.default_rng(2)
    unwrapper = as5311.Unwrapper()
    strip, jumps = unwrapper.push(counts_of(true, rng.normal(0.0, 1.2, len(t))), t,
                                  np.ones(len(t), bool))  # fmt: skip
    error = strip * as5311.METRES_PER_COUNT - true
    error -= error[0]
    assert np.abs(error).max() < 8 * as5311.METRES_PER_COUNT  # no pole pair lost
    # From about 6 ms on a touch-down during the stall could have put it a pole
    # pair off: the read is flagged for the analysis to check (tests/test_pole_slip.py).
    assert jumps.tolist() == [i == 200 and stall_s > 0.0055 for i in range(400)]
    assert unwrapper.predicted == 1


def test_a_stall_across_two_blocks_predicts_from_the_earlier_block():
    t = np.arange(300) / 8000.0
    t[150:] += 0.006
    true = falling(t, v0=-1.5)
    counts = counts_of(true, np.zeros(len(t)))
    unwrapper = as5311.Unwrapper()
    first, _ = unwrapper.push(counts[:150], t[:150], np.ones(150, bool))
    second, jumps = unwrapper.push(counts[150:], t[150:], np.ones(150, bool))
    strip = np.concatenate((first, second)) * as5311.METRES_PER_COUNT
    assert np.abs(strip - true - (strip[0] - true[0])).max() < 3 * as5311.METRES_PER_COUNT
    assert jumps.tolist() == [i == 0 for i in range(150)]  # 6 ms: flagged for the analysis


def test_after_a_stall_a_read_far_from_the_prediction_is_flagged():
    t = np.arange(300) / 8000.0
    t[150:] += 0.002
    true = falling(t)
    true[150:] += 0.7e-3  # a 0.7 mm jump that 10 g over the 2 ms stall cannot explain
    _, jumps = as5311.Unwrapper().push(counts_of(true, np.zeros(300)), t, np.ones(300, bool))
    assert jumps.tolist() == [i == 150 for i in range(300)]


def test_reads_caught_up_in_a_burst_are_not_flagged_for_the_chips_own_step():
    # After a stall the missed reads come 10 us apart; the chip's output still
    # moves a whole internal period (96 us) of travel between two of them.
    internal = np.arange(200) / as5311.INTERNAL_RATE_HZ
    held = falling(internal, v0=-1.2)  # what the chip outputs, one value per period
    t = np.concatenate((np.arange(20) / 8000.0, 0.0045 + np.arange(30) * 10e-6))
    k = np.searchsorted(internal, t, side="right") - 1
    _, jumps = as5311.Unwrapper().push(counts_of(held[k], np.zeros(len(t))), t,
                                       np.ones(len(t), bool))  # fmt: skip
    assert not jumps.any()


def test_sine_motion_is_a_picklable_callable():
    import pickle

    motion = pickle.loads(pickle.dumps(SineMotion(0.01, 2.0, 0.5)))
    assert motion(0.125) == pytest.approx(0.5 + 0.01)
