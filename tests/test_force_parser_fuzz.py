"""The force frame parser against generated damage: every intact frame out, nothing else.

Hypothesis builds a stream (sample frames at 1 kHz with status frames
between them, starting anywhere in seq and micros() so that both wrap),
damages frames of it the ways a USB serial link does (bits flipped, bytes
lost, a frame cut short, bytes inserted, garbage with stray sync words or
well-formed frames of another stream after a frame), and splits it into
chunks anywhere. The oracle is the stream itself: a frame is intact when its
own 12 bytes are in the damaged stream, in a row, where it was put. The
parser must deliver exactly the intact frames, in order.

Two patterns are left out, because the bytes are the same as those of a
damaged stream and no parser can tell which was sent (the module
documentation of legdrop_daq.force.protocol gives their rates):

- an intact frame whose CRC byte is 0xA5, followed by a frame that lost its
  first byte: the two overlap by one byte, and the same bytes are a frame
  that lost a byte of its value, its CRC by chance right, before an intact
  one;
- an intact frame followed by garbage, where the bytes before the next sync
  word complete the frame's first bytes into another CRC-valid frame: the
  same bytes are a frame with bytes inserted into its value field.

Damage that CRC-8 cannot see (four or more bits flipped in one frame's
value and CRC) is not generated: one to three flipped bits are always caught.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from legdrop_daq.force.calibration import ADC_MAX_COUNT
from legdrop_daq.force.protocol import (
    FRAME_SIZE,
    SYNC,
    TYPE_SAMPLE,
    TYPE_STATUS,
    Frame,
    FrameParser,
    crc8,
    encode_frame,
)

DAMAGE = ("flip", "drop", "cut", "insert", "garbage", "sync_garbage", "foreign_frame")


@st.composite
def streams(draw: st.DrawFn) -> tuple[list[Frame], list[tuple[str, int, tuple[int, ...]]]]:
    """A frame stream and the damage to do to it: (kind, frame number, parameters)."""
    n = draw(st.integers(8, 80))
    seq0 = draw(st.integers(0, 65535))
    t0 = draw(st.integers(0, 2**32 - 1))
    values = draw(st.lists(st.integers(0, ADC_MAX_COUNT), min_size=n, max_size=n))
    status_after = draw(st.sets(st.integers(0, n - 1), max_size=n // 3))
    frames = []
    for k in range(n):
        t = (t0 + 1000 * k) % 2**32
        frames.append(Frame(TYPE_SAMPLE, (seq0 + k) % 65536, t, values[k]))
        if k in status_after:
            lag = draw(st.integers(0, 900))
            frames.append(
                Frame(TYPE_STATUS, (seq0 + k) % 65536, (t + lag) % 2**32, draw(st.integers(0, 9)))
            )
    # keep the first two and the last two frames whole: the stream locks on them
    victims = draw(
        st.lists(st.integers(2, len(frames) - 3), max_size=len(frames) // 4, unique=True)
    )
    damage = []
    for i in victims:
        kind = draw(st.sampled_from(DAMAGE))
        if kind == "flip":
            bits = draw(st.lists(st.integers(0, 8 * FRAME_SIZE - 1), min_size=1, max_size=3,
                                 unique=True))  # fmt: skip
            damage.append((kind, i, tuple(bits)))
        elif kind == "drop":
            where = draw(st.lists(st.integers(0, FRAME_SIZE - 1), min_size=1, max_size=3,
                                  unique=True))  # fmt: skip
            damage.append((kind, i, tuple(where)))
        elif kind == "cut":
            damage.append((kind, i, (draw(st.integers(1, FRAME_SIZE - 1)),)))
        elif kind == "insert":
            at = draw(st.integers(1, FRAME_SIZE - 1))
            junk = draw(st.lists(st.integers(0, 255), min_size=1, max_size=3))
            damage.append((kind, i, (at, *junk)))
        else:
            junk = draw(st.lists(st.integers(0, 255), min_size=0, max_size=40))
            if kind == "sync_garbage":
                at = draw(st.integers(0, len(junk)))
                junk[at:at] = list(SYNC)
            elif kind == "foreign_frame":
                at = draw(st.integers(0, len(junk)))
                seq, t_us = draw(st.integers(0, 65535)), draw(st.integers(0, 2**32 - 1))
                junk[at:at] = list(encode_frame(TYPE_SAMPLE, seq, t_us, draw(st.integers(0, 1023))))
            damage.append((kind, i, tuple(junk)))
    return frames, damage


def damaged_stream(frames: list[Frame], damage: list) -> tuple[bytes, list[int]]:
    """The damaged bytes and the offset of each frame's segment in them."""
    by_frame = {i: (kind, params) for kind, i, params in damage}
    out = bytearray()
    starts = []
    for i, frame in enumerate(frames):
        raw = bytearray(encode_frame(*frame))
        kind, params = by_frame.get(i, ("none", ()))
        after = b""
        if kind == "flip":
            for b in params:
                raw[b // 8] ^= 1 << (b % 8)
        elif kind == "drop":
            for j in sorted(params, reverse=True):
                del raw[j]
        elif kind == "cut":
            raw = raw[: params[0]]
        elif kind == "insert":
            at, *junk = params
            raw[at:at] = bytes(junk)
        elif kind in ("garbage", "sync_garbage", "foreign_frame"):
            after = bytes(params)
        starts.append(len(out))
        out += raw + after
    return bytes(out), starts


def intact_frames(frames: list[Frame], data: bytes, starts: list[int]) -> list[tuple[Frame, int]]:
    """Each frame whose own 12 bytes are in ``data`` in a row, about where it
    was put (from its segment to the end of the next), with their offset."""
    found: list[tuple[Frame, int]] = []
    bounds = [*starts, len(data), len(data)]
    for i, frame in enumerate(frames):
        at = data.find(encode_frame(*frame), bounds[i], bounds[i + 2] + FRAME_SIZE)
        if at >= 0 and (not found or at > found[-1][1]):
            found.append((frame, at))
    return found


def ambiguous(data: bytes, frame: Frame, at: int, intact: list[tuple[Frame, int]]) -> bool:
    """The two patterns of the module doc that are byte for byte a damaged stream."""
    end = at + FRAME_SIZE
    # 1. overlapped by the next intact frame: the CRC byte 0xA5 is its first byte
    if any(other_at == end - 1 for _, other_at in intact):
        return True
    # 2. garbage after it whose last bytes before the next sync word complete
    #    the frame's first bytes into another valid frame
    if end + 2 > len(data) or data[end : end + 2] == SYNC:
        return False
    q = data.find(SYNC, end + 1, end + 34)
    if q < 0:
        return False
    for j in (9, 10):  # the insertion would have begun at the value's first or second byte
        other = data[at + 2 : at + j] + data[q - (FRAME_SIZE - j) : q]
        in_range = frame.frame_type == TYPE_STATUS or other[7] | other[8] << 8 <= ADC_MAX_COUNT
        if other != data[at + 2 : end] and crc8(other) == 0 and in_range:
            return True
    return False


def parse(data: bytes, chunks: list[int]) -> list[Frame]:
    parser = FrameParser()
    out: list[Frame] = []
    pos = 0
    for size in chunks:
        out += parser.feed(data[pos : pos + size])
        pos += size
    out += parser.feed(data[pos:])
    out += parser.flush()
    return out


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(streams(), st.lists(st.integers(1, 40), max_size=200))
def test_every_intact_frame_comes_out_and_nothing_else(stream, chunks):
    frames, damage = stream
    data, starts = damaged_stream(frames, damage)
    intact = intact_frames(frames, data, starts)
    expected = [f for f, at in intact if not ambiguous(data, f, at, intact)]
    got = parse(data, chunks)
    # nothing damaged and nothing foreign: every delivered frame is an intact one
    assert len(set(got)) == len(got), "a frame delivered twice"
    assert set(got) <= {f for f, _ in intact}, set(got) - {f for f, _ in intact}
    # every intact frame, in order (the ambiguous ones may or may not be)
    delivered = iter(got)
    for frame in expected:
        assert frame in delivered, f"intact {frame} not delivered"


@settings(max_examples=200, deadline=None)
@given(st.integers(2, 40), st.integers(0, 65535), st.integers(0, 2**32 - 1),
       st.lists(st.integers(1, 30), max_size=100))  # fmt: skip
def test_a_clean_stream_with_status_frames_comes_out_whole_at_every_split(n, seq0, t0, chunks):
    frames = []
    for k in range(n):
        t = (t0 + 1000 * k) % 2**32
        frames += [Frame(TYPE_SAMPLE, (seq0 + k) % 65536, t, k % 1024),
                   Frame(TYPE_STATUS, (seq0 + k) % 65536, (t + 500) % 2**32, k)]  # fmt: skip
    data = b"".join(encode_frame(*f) for f in frames)
    assert parse(data, chunks) == frames
