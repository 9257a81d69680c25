"""The force serial protocol: frames, the parser on damaged streams, unwrapping."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from legdrop_daq import force_protocol as fp
from legdrop_daq.force_channel import ADC_MAX_COUNT
from legdrop_daq.force_protocol import (
    FRAME_SIZE,
    SYNC,
    TYPE_SAMPLE,
    TYPE_STATUS,
    Frame,
    FrameParser,
    FrameUnwrapper,
    ProtocolError,
    crc8,
    encode_frame,
)

ROOT = Path(__file__).resolve().parents[1]
HEADER = ROOT / "src" / "legdrop_daq" / "firmware" / "force_daq" / "force_protocol.h"


def crc8_bitwise(data: bytes) -> int:
    """CRC-8, polynomial 0x07, init 0, MSB first, written out bit by bit
    from the definition (independent of the table in the module)."""
    reg = 0
    for byte in data:
        for bit in range(7, -1, -1):
            top = (reg >> 7) & 1
            reg = (reg << 1) & 0xFF
            if top ^ ((byte >> bit) & 1):
                reg ^= 0x07
    return reg


def sample_stream(n: int, seq0: int = 0, t0: int = 0, status_every: int = 0) -> list[Frame]:
    frames = []
    for k in range(n):
        seq, t = (seq0 + k) % 65536, (t0 + 1000 * k) % 2**32
        frames.append(Frame(TYPE_SAMPLE, seq, t, (37 * k + 11) % 1024))
        if status_every and k % status_every == status_every - 1:
            frames.append(Frame(TYPE_STATUS, seq, (t + 300) % 2**32, 0))
    return frames


def wire(frames: list[Frame]) -> bytes:
    return b"".join(encode_frame(*f) for f in frames)


def parse_all(data: bytes, chunks: list[int] | None = None) -> tuple[list[Frame], FrameParser]:
    parser = FrameParser()
    out: list[Frame] = []
    start = 0
    for size in chunks or [len(data)]:
        out += parser.feed(data[start : start + size])
        start += size
    out += parser.feed(data[start:])
    out += parser.flush()
    return out, parser


# --------------------------------------------------------------------------
# Frames and the firmware's header


def test_crc8_is_the_catalogue_crc8_smbus():
    assert crc8(b"123456789") == 0xF4  # the catalogue's check value
    rng = np.random.default_rng(1)
    for _ in range(200):
        data = rng.integers(0, 256, rng.integers(1, 20)).astype(np.uint8).tobytes()
        assert crc8(data) == crc8_bitwise(data)


def test_encode_frame_lays_out_the_fields_of_design_section_5():
    frame = encode_frame(TYPE_SAMPLE, 0x1234, 0xDEADBEEF, 1023)
    assert frame[:2] == b"\xa5\x5a"
    assert frame[2] == 0x01
    assert frame[3:5] == b"\x34\x12"
    assert frame[5:9] == b"\xef\xbe\xad\xde"
    assert frame[9:11] == b"\xff\x03"
    assert frame[11] == crc8_bitwise(frame[2:11])
    assert len(frame) == 12


def test_encode_frame_wraps_seq_and_time_and_refuses_bad_values():
    assert encode_frame(1, 65536 + 5, 2**32 + 7, 0) == encode_frame(1, 5, 7, 0)
    assert encode_frame(2, 0, 0, 65535)[9:11] == b"\xff\xff"
    with pytest.raises(ProtocolError, match=r"outside 0\.\.1023"):
        encode_frame(TYPE_SAMPLE, 0, 0, 1024)
    with pytest.raises(ProtocolError, match="frame type"):
        encode_frame(3, 0, 0, 0)


def test_every_one_two_and_three_bit_error_fails_the_crc():
    frame = encode_frame(TYPE_SAMPLE, 4321, 987654321, 512)
    body = int.from_bytes(frame[2:], "big")  # bytes 2..11: what the CRC covers
    bits = 8 * (FRAME_SIZE - 2)
    for k in (1, 2, 3):
        for flips in itertools.combinations(range(bits), k):
            damaged = body
            for b in flips:
                damaged ^= 1 << b
            assert crc8(damaged.to_bytes(FRAME_SIZE - 2, "big")) != 0, flips


def header_defines() -> dict[str, int]:
    text = HEADER.read_text()
    defines = {}
    for name, value in re.findall(r"^#define[ \t]+(LEGDROP_\w+)[ \t]+(\S+)", text, re.MULTILINE):
        defines[name] = int(value.rstrip("UL"), 0)
    return defines


def test_firmware_header_agrees_with_the_protocol_module():
    defines = header_defines()
    expected = {
        "LEGDROP_SYNC0": fp.SYNC0,
        "LEGDROP_SYNC1": fp.SYNC1,
        "LEGDROP_FRAME_SIZE": fp.FRAME_SIZE,
        "LEGDROP_TYPE_SAMPLE": fp.TYPE_SAMPLE,
        "LEGDROP_TYPE_STATUS": fp.TYPE_STATUS,
        "LEGDROP_CRC8_POLY": fp.CRC8_POLY,
        "LEGDROP_CRC8_INIT": fp.CRC8_INIT,
        "LEGDROP_BAUD": fp.BAUD,
        "LEGDROP_SAMPLE_PERIOD_US": fp.SAMPLE_PERIOD_US,
        "LEGDROP_STATUS_PERIOD_US": fp.STATUS_PERIOD_US,
        "LEGDROP_RING_SIZE": fp.RING_SIZE,
        "LEGDROP_ADC_MAX": ADC_MAX_COUNT,
    }
    assert defines == expected
    assert fp.RING_SIZE & (fp.RING_SIZE - 1) == 0, "the ring index masks need a power of two"


# --------------------------------------------------------------------------
# The parser on clean streams


def test_parser_returns_every_frame_of_a_clean_stream_split_anywhere():
    frames = sample_stream(40, seq0=65530, t0=2**32 - 15_000, status_every=7)
    data = wire(frames)
    rng = np.random.default_rng(3)
    for _ in range(20):
        chunks = list(rng.integers(0, 30, 200))
        out, parser = parse_all(data, chunks)
        assert out == frames
        assert (parser.crc_errors, parser.bytes_skipped, parser.resyncs) == (0, 0, 0)
    out, _ = parse_all(data, [1] * len(data))
    assert out == frames


def test_parser_holds_a_frame_until_the_next_byte_and_flush_releases_it():
    frames = sample_stream(3)
    data = wire(frames)
    parser = FrameParser()
    assert parser.feed(data[:12]) == []  # the first frame waits for its successor to lock
    assert parser.feed(data[12:25]) == []  # the second waits for the sync word after it
    assert parser.feed(data[25:26]) == frames[:2]
    assert parser.feed(data[26:]) == []
    assert parser.flush() == frames[2:]
    assert parser.pending_bytes() == 0


def test_parser_locks_after_leading_garbage_and_counts_one_resync():
    frames = sample_stream(10, seq0=100, t0=5_000_000)
    junk = bytes(range(0x10, 0x30))
    out, parser = parse_all(junk + wire(frames)[5:])  # opened mid-frame as well
    assert out == frames[1:]
    assert parser.bytes_skipped == len(junk) + 7
    assert parser.resyncs == 1


def test_a_device_restart_relocks_and_delivers_the_first_frame_after_it():
    before = sample_stream(20, seq0=3000, t0=9_000_000)
    after = sample_stream(20, seq0=0, t0=1_200)
    out, parser = parse_all(wire(before) + wire(after))
    assert out == before + after
    assert parser.discontinuities == 1
    assert parser.bytes_skipped == 0


# --------------------------------------------------------------------------
# Damage


def shifted_frame_passing_crc() -> tuple[list[Frame], bytes]:
    """A stream in which one frame loses its low value byte and the CRC
    check alone passes it: its CRC byte is then the next frame's 0xA5, and
    its value (old high byte, old CRC byte) is in range."""
    for k in range(300_000):
        victim = Frame(TYPE_SAMPLE, (k + 3) % 65536, 1000 * k + 3000, (k * 7919) % 1024)
        raw = encode_frame(*victim)
        damaged = raw[:9] + raw[10:]  # v_lo lost
        if crc8(damaged[2:11] + SYNC[:1]) == 0 and damaged[10] <= 3:
            frames = sample_stream(6, seq0=k, t0=1000 * k)
            frames[3] = victim
            return frames, wire(frames[:3]) + damaged + wire(frames[4:])
    raise AssertionError("no collision found")


def test_a_frame_shifted_by_a_lost_byte_is_refused_though_its_crc_passes():
    frames, data = shifted_frame_passing_crc()
    # What CRC-8 alone would accept at the victim's place:
    naive = data[36:48]
    assert naive[:2] == SYNC and crc8(naive[2:]) == 0 and naive[11] == 0xA5
    out, parser = parse_all(data)
    assert out == frames[:3] + frames[4:]
    assert parser.bytes_skipped == 11
    assert parser.resyncs == 1
    assert parser.rejected == 1


def test_a_well_formed_frame_inside_garbage_is_not_delivered():
    frames = sample_stream(12, seq0=500, t0=700_000)
    stray = encode_frame(TYPE_SAMPLE, 123, 456_789, 1000)  # valid CRC, wrong place in the stream
    data = wire(frames[:6]) + b"\x00\x17" + stray + b"\x99" + wire(frames[6:])
    out, parser = parse_all(data)
    assert out == frames
    assert parser.bytes_skipped == 15
    assert parser.resyncs == 1


def test_a_frame_cut_short_before_the_next_one_is_skipped():
    frames = sample_stream(12, seq0=40_000, t0=123_456)
    for keep in range(1, 12):
        data = wire(frames[:5]) + encode_frame(*frames[5])[:keep] + wire(frames[6:])
        out, parser = parse_all(data)
        assert out == frames[:5] + frames[6:], keep
        assert parser.bytes_skipped == keep
        assert parser.resyncs == 1


def damage_stream(rng: np.random.Generator, n: int) -> tuple[bytes, list[Frame], list[int]]:
    """A sample stream (with status frames) damaged in the ways a USB serial
    link damages it. Returns the bytes, the frames whose own 12 bytes are
    there intact (in order) and their offsets in the bytes."""
    frames = sample_stream(n, seq0=65_000, t0=2**32 - 3_000_000, status_every=250)
    out = bytearray()
    placed: list[tuple[Frame, int]] = []  # each frame and where its segment starts
    for i, frame in enumerate(frames):
        raw = bytearray(encode_frame(*frame))
        # Keep the first and last frames whole: they lock and end the stream.
        kind = rng.choice(["none", "flip", "drop", "cut", "garbage", "insert"],
                          p=[0.82, 0.04, 0.04, 0.03, 0.05, 0.02])  # fmt: skip
        if i < 2 or i >= len(frames) - 3:
            kind = "none"
        if kind == "flip":
            for b in rng.choice(FRAME_SIZE * 8, rng.integers(1, 4), replace=False):
                raw[b // 8] ^= 1 << (b % 8)
        elif kind == "drop":
            for j in sorted(rng.choice(FRAME_SIZE, rng.integers(1, 4), replace=False))[::-1]:
                del raw[j]
        elif kind == "cut":
            raw = raw[: rng.integers(1, FRAME_SIZE)]
        elif kind == "insert":
            j = int(rng.integers(1, FRAME_SIZE))
            raw[j:j] = rng.integers(0, 256, rng.integers(1, 4)).astype(np.uint8).tobytes()
        # The refused case (module docs): a frame ending in 0xA5 followed by
        # 0x5A that starts no frame. Do not build it.
        if out and out[-1] == 0xA5 and raw[:1] == b"\x5a":
            raw = bytearray(encode_frame(*frame))
            kind = "none"
        placed.append((frame, len(out)))
        out += raw
        if kind == "garbage":
            junk = bytearray(rng.integers(0, 256, rng.integers(1, 40)).astype(np.uint8).tobytes())
            if junk[:1] == b"\x5a" and out[-1] == 0xA5:
                junk[0] = 0x00
            what = rng.choice(["plain", "sync", "frame"])
            j = int(rng.integers(0, len(junk)))
            if what == "sync":
                junk[j:j] = SYNC
            elif what == "frame":  # well-formed, but not of this stream
                seq, t_us, value = (int(rng.integers(0, m)) for m in (65536, 2**32, 1024))
                junk[j:j] = encode_frame(TYPE_SAMPLE, seq, t_us, value)
            out += junk
    data = bytes(out)
    # Intact: the frame's own 12 bytes are there, in a row, about where it
    # was put. (Damage can leave them whole: bytes inserted after the first
    # byte that end in 0xA5; a CRC byte lost where the next frame's 0xA5
    # follows; a frame cut after its sync word and the next one's lost.)
    intact, offsets = [], []
    starts = [0] + [start for _, start in placed] + [len(data)]
    for i, (frame, _) in enumerate(placed):
        at = data.find(encode_frame(*frame), starts[i], starts[i + 2] + FRAME_SIZE)
        if at >= 0 and (not offsets or at > offsets[-1]):
            intact.append(frame)
            offsets.append(at)
    # Two frames that overlap (the first one's CRC byte lost where the next
    # one's 0xA5 follows) are not both intact: the first is the refused case.
    keep = [a + FRAME_SIZE <= b for a, b in itertools.pairwise(offsets)] + [True]
    keep = [k and not refused(data, f, o) for f, o, k in zip(intact, offsets, keep, strict=True)]
    intact = [f for f, k in zip(intact, keep, strict=True) if k]
    offsets = [o for o, k in zip(offsets, keep, strict=True) if k]
    return data, intact, offsets


def refused(data: bytes, frame: Frame, at: int) -> bool:
    """The parser's rule 5 (module docs) for an intact frame at ``at``: with
    no sync word right after it, a frame is refused whose bytes 2..8 with the
    2 or 3 bytes before the next sync word (up to 32 bytes on) make another
    valid frame (for a sample frame: its value in range)."""
    end = at + FRAME_SIZE
    if end + 2 > len(data) or data[end : end + 2] == SYNC:
        return False
    limit = ADC_MAX_COUNT if frame.frame_type == TYPE_SAMPLE else 0xFFFF
    q = data.find(SYNC, end + 1, end + 34)
    for j in (9, 10):
        other = data[at + 2 : at + j] + data[q - (FRAME_SIZE - j) : q]
        valid = q >= 0 and crc8_bitwise(other) == 0 and other[7] | other[8] << 8 <= limit
        if valid and other != data[at + 2 : end]:
            return True
    return False


def expected_crc_errors(data: bytes, offsets: list[int]) -> int:
    """Sync-word positions outside the intact frames whose 12 bytes fail the
    CRC (the definition of the counter)."""
    covered = np.zeros(len(data) + 1, bool)
    for o in offsets:
        covered[o : o + FRAME_SIZE] = True
    count = 0
    for m in re.finditer(re.escape(SYNC), data):  # (sync words cannot overlap)
        q = m.start()
        if not covered[q] and q + FRAME_SIZE <= len(data):
            count += crc8(data[q + 2 : q + FRAME_SIZE]) != 0
    return count


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_parser_delivers_exactly_the_intact_frames_of_a_damaged_stream(seed):
    rng = np.random.default_rng(seed)
    data, intact, offsets = damage_stream(rng, 6000)
    chunks = list(rng.integers(1, 64, len(data) // 16))
    out, parser = parse_all(data, chunks)
    assert len(intact) < 0.9 * 6024  # 6000 samples and 24 status frames, a tenth damaged
    assert out == intact  # every intact frame, in order, and nothing else
    assert parser.bytes_skipped == len(data) - FRAME_SIZE * len(intact)
    resyncs = sum(1 for a, b in itertools.pairwise(offsets) if b != a + FRAME_SIZE)
    assert parser.resyncs == resyncs + (offsets[0] != 0)
    assert parser.crc_errors == expected_crc_errors(data, offsets)
    assert parser.pending_bytes() == 0
    assert parser.discontinuities == 0


def test_damage_of_every_kind_in_one_place_leaves_the_neighbours_intact():
    frames = sample_stream(30, seq0=10, t0=10_000)
    victims = [encode_frame(*f) for f in frames]
    data = (
        wire(frames[:3])
        + victims[3][:7] + victims[4][1:]  # cut, then the next one lost its first byte
        + b"\xa5\x5a\x01\x00"  # a stray sync with a type byte
        + wire(frames[5:8])
        + bytes(b ^ 0x10 if j == 6 else b for j, b in enumerate(victims[8]))  # a flipped bit
        + wire(frames[9:])
    )  # fmt: skip
    out, parser = parse_all(data, [5] * (len(data) // 5))
    assert out == frames[:3] + frames[5:8] + frames[9:]
    assert parser.resyncs == 2
    assert parser.bytes_skipped == 7 + 11 + 4 + 12


# --------------------------------------------------------------------------
# Unwrapping


def test_unwrapper_counts_through_the_seq_and_micros_wraps():
    frames = sample_stream(5000, seq0=65_000, t0=2**32 - 2_000_000)
    unwrap = FrameUnwrapper()
    samples = [unwrap.push(f) for f in frames]
    index = np.array([s.index for s in samples])
    t_us = np.array([s.t_us for s in samples], dtype=np.int64)
    assert np.all(np.diff(index) == 1)
    assert np.all(np.diff(t_us) == 1000)
    assert index[0] == 65_000 and index[-1] == 65_000 + 4999
    assert t_us[-1] == 2**32 - 2_000_000 + 4999 * 1000  # past the 32-bit wrap
    assert unwrap.gaps == unwrap.lost == unwrap.restarts == 0


def test_unwrapper_counts_gaps_even_longer_than_the_seq_range():
    unwrap = FrameUnwrapper()
    first = Frame(TYPE_SAMPLE, 10, 50_000, 1)
    unwrap.push(first)
    second = unwrap.push(Frame(TYPE_SAMPLE, 13, 53_000, 2))
    assert (second.index, second.lost) == (13, 2)
    far = 3 * 65536 + 5  # 196.6 s later: seq alone cannot tell
    third = unwrap.push(Frame(TYPE_SAMPLE, (13 + far) % 65536, 53_000 + far * 1000, 3))
    assert third.index == 13 + far
    assert third.t_us == 53_000 + far * 1000
    assert third.lost == far - 1
    assert (unwrap.gaps, unwrap.lost) == (2, 2 + far - 1)


def test_unwrapper_marks_a_device_restart_and_keeps_counting_up():
    unwrap = FrameUnwrapper()
    for f in sample_stream(10, seq0=700, t0=8_000_000):
        last = unwrap.push(f)
    assert unwrap.push(Frame(TYPE_STATUS, 709, 8_009_400, 3)) is None
    assert unwrap.overruns == 3
    restart = unwrap.push(Frame(TYPE_SAMPLE, 0, 1_100, 5))
    assert restart.restart and restart.index == last.index + 1
    assert restart.t_us > last.t_us
    nxt = unwrap.push(Frame(TYPE_SAMPLE, 1, 2_100, 5))
    assert (nxt.index, nxt.t_us - restart.t_us, nxt.restart) == (restart.index + 1, 1000, False)
    assert unwrap.restarts == 1 and unwrap.overruns == 0
